"""The WMNav agent step by step, on synthetic panoramas with a scripted VLM (no simulator):
what each VLM request carries, the step record, the text-image memory, the configs the agent
runs with, and the geometry of its decisions away from the origin (the pose enters every
distance and bearing)."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from test_navigability import make_view
from test_wmnav_agent import (ANGLES, SPEC, FakeStack, ScriptedVLM, agent_for, always, central_marker,
                              explore_first, goal_scripts, one_frontier_stack, predict)

from wmnav_plan.control.drive import PolarAction
from wmnav_plan.interfaces import Pose2D, SemanticLabel
from wmnav_plan.perception.navigability import NavigabilityConfig
from wmnav_plan.perception.occupancy import OccupancyMap
from wmnav_plan.policy.goal_memory import GoalMemoryConfig
from wmnav_plan.policy.presets import build_agent, wmnav_config
from wmnav_plan.policy.proposer import ProposerConfig
from wmnav_plan.policy.trajectory_map import trajectory_map_image
from wmnav_plan.policy.wmnav import WMNavConfig
from wmnav_plan.world_model.cvm import CVMConfig

BED = 7


class ReportingStack(FakeStack):
    """FakeStack with NavStack's `reports` (every execution report so far) and a semantic
    image on every view (label ids 1..6 for the views' walls or floor, BED for a bed)."""

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self.reports = []
        self.views = tuple(replace(v, semantic=np.full(v.depth.shape, i + 1, np.int32),
                                   labels={i + 1: SemanticLabel("structure", "floor", f"floor|{i}")})
                           for i, v in enumerate(self.views))

    def execute(self, action):
        rep = super().execute(action)
        self.reports.append(rep)
        return rep


def with_bed(stack: FakeStack, view: int, rows=slice(20, 60), cols=slice(60, 100)) -> None:
    """Label a patch of `view`'s semantic image as a bed."""
    v = stack.views[view]
    sem = (np.zeros(v.depth.shape, np.int32) if v.semantic is None else v.semantic.copy())
    sem[rows, cols] = BED
    labels = {**v.labels, BED: SemanticLabel("object", "bed", "bed|1")}
    stack.views = stack.views[:view] + (replace(v, semantic=sem, labels=labels),) + stack.views[view + 1:]


def built(preset: str, vlm, stack, detector: str = "vlm", **over):
    """An agent built from a preset's config with `over` replaced (every part built from it)."""
    agent = build_agent("wmnav", vlm, detector=detector, wmnav=replace(wmnav_config(preset), **over))
    agent.reset("bed", stack)
    return agent


def requests(vlm: ScriptedVLM, task: str) -> list:
    return [r for r in vlm.requests if r.task == task]


# -- what the VLM is shown -------------------------------------------------------------------
def test_each_request_shows_the_view_it_is_about_with_its_labels():
    """PredictVLM: one mosaic of all six views, with the semantic mosaic and every view's
    labels (what the offline VLM reads); PlanVLM: the chosen view itself; ReasonVLM: the
    chosen view with the markers drawn, one per candidate, and the view's labels."""
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "look behind the red door", "goal_flag": False}))
    stack = ReportingStack()
    rec = agent_for("f", vlm, stack).step()
    (pred,) = requests(vlm, "predict")
    assert len(pred.images) == 1
    mosaic = pred.images[0]
    assert mosaic.rgb.shape[1] == WMNavConfig().mosaic_width and mosaic.semantic is not None
    assert mosaic.semantic.shape == mosaic.rgb.shape[:2]
    assert set(mosaic.labels) == set(range(1, 7)) and mosaic.markers == ()
    assert {int(i) for i in np.unique(mosaic.semantic)} >= set(range(1, 7))  # every view in it

    view = stack.views[rec.direction]
    (plan,) = requests(vlm, "plan")
    assert len(plan.images) == 1
    assert np.array_equal(plan.images[0].rgb, view.rgb) and plan.images[0].semantic is view.semantic
    assert plan.images[0].labels == view.labels and plan.images[0].markers == ()

    (act,) = requests(vlm, "explore_action")
    img = act.images[0]
    assert len(act.images) == 1 and img.semantic is view.semantic and img.labels == view.labels
    assert img.rgb.shape == view.rgb.shape and not np.array_equal(img.rgb, view.rgb)  # markers drawn
    assert sorted(m.number for m in img.markers) == sorted(c["number"] for c in rec.candidates)
    assert "look behind the red door" in act.prompt  # the subtask PlanVLM just set


def test_the_stop_vlm_sees_the_chosen_view():
    vlm = ScriptedVLM(predict=predict([[1, 1, 9, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}), stop=always({"stop": False}))
    stack = ReportingStack()
    rec = agent_for("e", vlm, stack).step()
    (stop,) = requests(vlm, "stop")
    assert rec.direction == 2 and len(stop.images) == 1
    assert np.array_equal(stop.images[0].rgb, stack.views[2].rgb) and stop.images[0].semantic is stack.views[2].semantic


def test_plan_prompts_carry_the_explanation_and_the_previous_subtask():
    """The first plan asks for a first subtask; later ones carry the previous subtask; each
    carries PredictVLM's explanation of the chosen direction."""
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=lambda req, k: {"subtask": f"subtask number {k}", "goal_flag": False})
    agent = agent_for("f", vlm, ReportingStack())
    agent.step()
    agent.step()
    first, second = requests(vlm, "plan")
    assert "view 90" in first.prompt and "view 90" in second.prompt
    assert "subtask number" not in first.prompt and "subtask number 0" in second.prompt
    assert agent.subtask == "subtask number 1"


def test_turn_around_marker_only_when_offered():
    """The turn-around marker (number 0) is drawn only when the proposer offers it."""
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    agent = agent_for("f", vlm, ReportingStack())
    rec = agent.step()  # a fresh episode: no turn-around for turn_around_cooldown steps
    assert 0 not in [m.number for m in requests(vlm, "explore_action")[-1].images[0].markers]
    assert all(c["number"] > 0 for c in rec.candidates)
    agent.since_turnaround = 3
    rec = agent.step()
    assert 0 in [m.number for m in requests(vlm, "explore_action")[-1].images[0].markers]
    assert rec.candidates[0]["number"] == 0 and rec.candidates[0]["theta"] == pytest.approx(math.pi)


# -- the step record -------------------------------------------------------------------------
def test_the_step_record_numbers_steps_and_logs_pose_action_and_execution():
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    stack = ReportingStack(pose=Pose2D(2.0, -1.0, 0.3), move=True)
    agent = agent_for("f", vlm, stack)
    recs = []
    for _ in range(3):
        start = stack.pose
        recs.append(agent.step())
        assert recs[-1].pose_est == (start.x, start.y, start.yaw)
        a = stack.actions[-1]
        assert recs[-1].action == (a.r, a.theta)
        assert recs[-1].execution["reached"] is True
    assert [r.step for r in recs] == [0, 1, 2] and agent.k == 3


def test_the_step_record_times_each_stage_within_the_step():
    """Consistency of the per-stage timings the eval rows and bench/step_cost.py sum up (no
    bound on how long anything takes): every stage of the step is there, none negative, and
    together they are no longer than the step."""
    vlm = ScriptedVLM(**goal_scripts(always({"action": 3, "reason": "at the bed"})))
    agent = agent_for("f", vlm, ReportingStack(walls=[None, 3.0, None, None, None, None]))
    t0 = time.perf_counter()
    rec = agent.step()
    wall = time.perf_counter() - t0
    assert set(rec.timing) == {"observe", "predict", "verify", "plan", "act", "execute"}
    assert all(0.0 <= s <= wall for s in rec.timing.values()) and sum(rec.timing.values()) <= wall
    # a stop in the goal stage, and one by the stop VLM: the stages up to the stop
    vlm = ScriptedVLM(predict=predict([[1, 10, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "go to the bed", "goal_flag": True}), stop=always({"stop": True}))
    t0 = time.perf_counter()
    rec = agent_for("e", vlm, ReportingStack()).step()
    wall = time.perf_counter() - t0
    assert rec.stop and set(rec.timing) == {"observe", "predict", "plan", "act"}
    assert all(0.0 <= s <= wall for s in rec.timing.values())


def test_without_subtasks_the_flag_is_the_chosen_view_showing_the_goal():
    for scores, flag in (([1, 10, 1, 1, 1, 1], True), ([1, 9, 1, 1, 1, 1], False)):
        vlm = ScriptedVLM(predict=predict([scores]), explore_action=explore_first, stop=always({"stop": False}))
        rec = agent_for("d", vlm, ReportingStack()).step()
        assert rec.direction == 1 and rec.goal_flag is flag and rec.subtask == "bed"


# -- text-image memory (preset c) ------------------------------------------------------------
def test_text_image_memory_sends_the_history_and_the_travelled_path():
    """Preset c: PredictVLM gets the mosaic and a top-down map of the path so far (drawn from
    the executed paths and the earlier steps' places), and the last history_steps steps as
    text: where the robot went, with the score and explanation of that direction."""
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1], [1, 1, 8, 1, 1, 1], [1, 1, 1, 7, 1, 1]]),
                      explore_action=explore_first, plan=always({"subtask": "explore", "goal_flag": False}),
                      stop=always({"stop": False}))
    stack = ReportingStack(pose=Pose2D(1.0, 2.0, 0.0), move=True)
    agent = agent_for("c", vlm, stack, history_steps=2)
    places = []
    for _ in range(3):
        places.append((stack.pose.x, stack.pose.y))
        agent.step()
    reqs = requests(vlm, "predict")
    assert all(len(r.images) == 2 for r in reqs)
    first, second, third = (r.prompt for r in reqs)
    assert "went towards" not in first
    assert "went towards 90 degrees (score 9): view 90" in second
    assert "went towards 90 degrees" in third and "went towards 150 degrees (score 8): view 150" in third
    # the map of the third step: the executed paths of the first two moves, the places of
    # the earlier steps, the pose now
    path = [(x, y) for rep in stack.reports[:2] for _, x, y, _ in rep.executed] + [places[2]]
    pose = Pose2D(*places[2], stack.reports[1].executed[-1][3])
    trail = [(1, *places[0]), (2, *places[1])]
    expected = trajectory_map_image(stack.occupancy, pose, path, trail, agent.config.trajectory_map)
    assert np.array_equal(reqs[2].images[1].rgb, expected.rgb)
    assert not np.array_equal(reqs[2].images[1].rgb, reqs[0].images[1].rgb)
    assert f"{agent.config.trajectory_map.span_m:g} m" in first
    # only the last history_steps entries
    agent.step()
    fourth = requests(vlm, "predict")[3].prompt
    assert "went towards 90 degrees" not in fourth and "went towards 210 degrees (score 7)" in fourth


# -- the configs the agent runs with ---------------------------------------------------------
def test_the_agent_uses_its_proposer_cvm_and_navigability_configs():
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    agent = built("f", vlm, ReportingStack(), proposer=ProposerConfig(max_length=1.0),
                  cvm=CVMConfig(initial_value=7.0))
    rec = agent.step()
    assert rec.candidates and max(c["r"] for c in rec.candidates) <= 1.0 + 1e-9
    assert agent.cvm.value_at(-15.0, 15.0) == 7.0  # far from anything seen: the initial value
    # navigability: a 0.15 m high slab 1 m along view 1 is floor within the default 0.2 m
    # floor tolerance (moves over it on offer), an obstacle with 0.05 m (no move that way:
    # the robot turns around)
    slab = (-6.0, 1.0, 6.0, 1.3, 0.15)
    free = []
    for nav in (NavigabilityConfig(), NavigabilityConfig(floor_tolerance=0.05)):
        stack = ReportingStack()
        stack.views = stack.views[:1] + (replace(stack.views[1], depth=make_view(SPEC, math.radians(90),
                                                                                 boxes=(slab,)).depth),) \
            + stack.views[2:]
        vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                          plan=always({"subtask": "explore", "goal_flag": False}))
        rec = built("f", vlm, stack, navigability=nav).step()
        free.append((rec.turned_around, rec.direction))
    assert free == [(False, 1), (True, 3)]


def test_the_agents_goal_config_sets_the_stop_distance():
    """A target seen from close by, 1.5 m away: outside the default success region, inside
    one of success_distance 2.5."""
    stopped = []
    for goal in (GoalMemoryConfig(), GoalMemoryConfig(success_distance=2.5)):
        vlm = ScriptedVLM(**goal_scripts(central_marker))
        agent = built("f", vlm, ReportingStack(walls=[None, 1.5, None, None, None, None]), goal=goal)
        assert not agent.step().stop  # located 1.5 m along +y, from 1.5 m, and approached
        stopped.append(agent.step().stop)  # the robot did not move: a second look
    assert stopped == [False, True]


# -- config and episode validation -----------------------------------------------------------
def test_invalid_configs_and_goals_name_what_is_wrong():
    with pytest.raises(ValueError, match="memory"):
        WMNavConfig(memory="graph")
    with pytest.raises(ValueError, match="detector"):
        WMNavConfig(detector="lidar")
    for w in (-0.01, 1.01, 2.0):
        with pytest.raises(ValueError, match="frontier_weight"):
            WMNavConfig(frontier_weight=w)
    assert WMNavConfig(frontier_weight=1.0).frontier_weight == 1.0
    vlm = ScriptedVLM()
    with pytest.raises(ValueError, match="unicorn.*bed"):
        build_agent("wmnav", vlm, preset="f").reset("unicorn", ReportingStack())


# -- exploration: turn-around and its cooldown, the chosen marker, no move at all -------------
def test_the_move_is_the_chosen_markers():
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=always({"action": 2, "reason": "x"}),
                      plan=always({"subtask": "explore", "goal_flag": False}))
    stack = ReportingStack()
    rec = agent_for("f", vlm, stack).step()
    c2 = next(c for c in rec.candidates if c["number"] == 2)
    assert rec.choice == 2 and stack.actions[-1] == PolarAction(c2["r"], c2["theta"])


@pytest.mark.parametrize("preset", ["d", "a"])
def test_turn_around_takes_the_best_view_facing_away(preset):
    """ReasonVLM answers 0: of the views at least 120 degrees from the chosen one (30 deg:
    150, 210 and 270), the best by read-back (CVM) or raw score (no memory) gets the move."""
    def explore(req, k):
        return {"action": 0 if k == 0 else 1, "reason": "script"}
    vlm = ScriptedVLM(predict=predict([[9, 8, 1, 1, 5, 1]]), explore_action=explore, stop=always({"stop": False}))
    stack = ReportingStack()
    agent = agent_for(preset, vlm, stack)
    agent.since_turnaround = 5
    rec = agent.step()
    assert rec.turned_around and rec.direction == 4


def test_turn_around_cooldown_counts_the_steps_since():
    """After a turn-around it is offered again only after turn_around_cooldown (3) steps:
    the move proposed on the view facing away does not count as a step."""
    def explore(req, k):
        return {"action": 0 if k == 0 else 1, "reason": "script"}
    vlm = ScriptedVLM(predict=predict([[9, 8, 1, 1, 5, 1]]), explore_action=explore, stop=always({"stop": False}))
    agent = agent_for("d", vlm, ReportingStack())
    agent.since_turnaround = 5
    offered = []
    for _ in range(5):
        rec = agent.step()
        first = [r for r in vlm.requests if r.task == "explore_action"][-1 if not rec.turned_around else -2]
        offered.append(any(m.number == 0 for m in first.images[0].markers))
    assert offered == [True, False, False, False, True]


def test_no_move_on_any_view_turns_in_place():
    vlm = ScriptedVLM(predict=predict([[1, 2, 6, 3, 1, 1]]), explore_action=explore_first,
                      stop=always({"stop": False}))
    stack = ReportingStack(walls=[0.3] * 6)  # a wall right in front of every view
    rec = agent_for("d", vlm, stack).step()
    assert rec.turned_around and rec.choice == 0 and rec.candidates == []
    assert stack.actions[-1] == PolarAction(0.0, math.pi) and vlm.count("explore_action") == 0


def test_with_no_move_on_any_view_the_robot_heads_for_the_nearest_frontier_of_the_map():
    """Walls 0.55 m away all round: no view has a marker (WMNav's moves are longer than
    0.75 m). With a frontier on the map (x = +2, the robot at the origin facing +y) the move
    goes towards it, detours allowed; with map_fallback off the robot turns in place."""
    stack = one_frontier_stack()
    stack.views = ReportingStack(walls=[0.55] * 6).views
    vlm = ScriptedVLM(predict=predict([[1, 2, 6, 3, 1, 1]]), explore_action=explore_first,
                      stop=always({"stop": False}))
    stack.pose = Pose2D(0.0, 0.0, math.pi / 2)
    rec = agent_for("d", vlm, stack).step()
    a = stack.actions[-1]
    assert rec.map_move and rec.candidates == [] and a.approach
    assert rec.execution["fallbacks"] == {"map_move": 1}
    assert a.r == pytest.approx(1.7) and a.theta == pytest.approx(-math.pi / 2, abs=0.15)
    off = one_frontier_stack()
    off.views = stack.views
    rec = built("d", vlm, off, map_fallback=False).step()
    assert not rec.map_move and off.actions[-1] == PolarAction(0.0, math.pi)
    assert "map_move" not in rec.execution["fallbacks"]


def test_a_map_move_that_got_nowhere_is_not_made_again_from_there():
    """As above, but the robot does not move (the report drives nowhere): the next step does
    not head for the same frontier again, it turns in place."""
    stack = one_frontier_stack()
    stack.views = ReportingStack(walls=[0.55] * 6).views
    stack.stuck = True
    stack.pose = Pose2D(0.0, 0.0, math.pi / 2)
    vlm = ScriptedVLM(predict=predict([[1, 2, 6, 3, 1, 1]] * 2), explore_action=explore_first,
                      stop=always({"stop": False}))
    agent = agent_for("d", vlm, stack)
    assert agent.step().map_move and stack.actions[-1].r == pytest.approx(1.7)
    rec = agent.step()
    assert not rec.map_move and stack.actions[-1] == PolarAction(0.0, math.pi)


def test_with_no_move_facing_away_the_view_beside_the_chosen_one_gets_it():
    """Only moves ending 70-110 deg from the heading can be planned (the 90 deg view, beside
    the chosen 150 deg one, not 120 deg away from it): the move is proposed there instead of
    a turn in place, which would face the same world directions again (generated 49: 30
    turns in a row)."""
    class Narrow(ReportingStack):
        def reachable(self, points):
            b = np.degrees(np.arctan2(points[:, 1] - self.pose.y, points[:, 0] - self.pose.x) - self.pose.yaw)
            return np.abs((b + 180.0) % 360.0 - 180.0 - 90.0) <= 20.0

    vlm = ScriptedVLM(predict=predict([[1, 2, 6, 3, 1, 1]]), explore_action=explore_first,
                      stop=always({"stop": False}))
    stack = Narrow()
    rec = agent_for("d", vlm, stack).step()
    assert rec.turned_around and rec.direction == 1 and rec.candidates
    assert stack.actions[-1].r > 0.5 and vlm.count("explore_action") == 1


def test_explored_rays_are_marked_from_the_occupancy_maps_explored_layer():
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    stack = ReportingStack()
    state = np.zeros((200, 200), np.int8)
    stack.occupancy = OccupancyMap.from_layout(state, (-5.0, -5.0))
    stack.occupancy.explored[:] = True  # everything around has been seen up close
    rec = agent_for("f", vlm, stack).step()
    assert rec.candidates and all(c["explored"] for c in rec.candidates)
    stack.occupancy.explored[:] = False
    rec = agent_for("f", vlm, stack).step()
    assert rec.candidates and not any(c["explored"] for c in rec.candidates)


def test_ties_go_to_the_first_direction():
    vlm = ScriptedVLM(predict=predict([[5, 5, 5, 5, 5, 5]]), explore_action=explore_first,
                      stop=always({"stop": False}))
    assert agent_for("a", vlm, ReportingStack()).step().direction == 0


# -- no way back, off the origin ---------------------------------------------------------------
def test_moves_back_are_judged_from_where_the_robot_is():
    from wmnav_plan.policy.proposer import Candidate

    vlm = ScriptedVLM(predict=predict([[5, 5, 5, 5, 5, 5]]), explore_action=explore_first)
    agent = agent_for("f", vlm, ReportingStack(), revisit_steps=1)
    pose = Pose2D(3.0, -2.0, math.pi / 2)  # facing +y
    back = Candidate(1, 1.0, math.pi, 10.0, 50.0, True, 1.0)         # ends at (3, -3)
    side = Candidate(2, 1.5, -math.pi / 2, 60.0, 50.0, False, 2.0)   # ends at (4.5, -2)
    agent.stood = [(3.0, -3.0), (3.0, -2.0)]
    assert [c.theta for c in agent._not_back([back, side], pose)] == [side.theta]
    agent.stood = [(-3.0, 3.0), (3.0, -2.0)]  # the mirror image of (3, -3) is no place it stood
    assert agent._not_back([back, side], pose) == [back, side]
    agent.stood = [(3.0, -3.0), (-3.0, -2.0), (3.0, -2.0)]  # (3, -3) is two steps back: beyond 1
    assert agent._not_back([back, side], pose) == [back, side]
    two = agent_for("f", vlm, ReportingStack(), revisit_steps=2)
    two.stood = [(3.0, -3.0), (9.0, 9.0), (8.0, 8.0), (3.0, -2.0)]  # three steps back: beyond 2
    assert two._not_back([back, side], pose) == [back, side]
    two.stood = [(9.0, 9.0), (3.0, -3.0), (8.0, 8.0), (3.0, -2.0)]
    assert [c.number for c in two._not_back([back, side], pose)] == [1]


# -- the CVM: goal views, given-up goals, dead ends, the frontier term -------------------------
def test_preset_g_mixes_the_read_back_and_the_frontier_term_by_its_weight():
    vlm = ScriptedVLM(predict=predict([[5, 2, 7, 5, 3, 5]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    f = agent_for("f", vlm, one_frontier_stack()).step()
    g_agent = agent_for("g", vlm, one_frontier_stack())
    g = g_agent.step()
    w = g_agent.config.frontier_weight
    assert 0 < w < 1 and max(g.frontier_values) > 0.3
    expected = [(1 - w) * v + w * 10.0 * fr for v, fr in zip(f.cvm_values, f.frontier_values)]
    assert g.cvm_values == pytest.approx(expected, abs=1e-6)


def test_a_frontier_at_a_dead_end_counts_nothing():
    vlm = ScriptedVLM(predict=predict([[5, 5, 5, 5, 5, 5]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    agent = agent_for("f", vlm, one_frontier_stack())
    agent.dead_ends = [(2.0, 0.6)]  # within dead_end_radius (1 m) of the only frontier's middle
    rec = agent.step()
    assert rec.frontier_values == [0.0] * 6


class PartStack(ReportingStack):
    """Each move drives only the first `part` metres of the way, along an L (half along x,
    then along y) when `bend`."""

    def __init__(self, part: float, bend: bool = False, **k) -> None:
        super().__init__(**k)
        self.part, self.bend = part, bend

    def execute(self, action):
        from wmnav_plan.control.drive import ExecutionReport

        self.actions.append(action)
        p = self.pose
        a = p.yaw + action.theta
        goal = (p.x + action.r * math.cos(a), p.y + action.r * math.sin(a))
        if self.bend:
            corner = (p.x + 0.5 * self.part, p.y)
            end = (corner[0], corner[1] + 0.5 * self.part)
            pts = [(p.x, p.y), corner, end]
        else:
            end = (p.x + self.part * math.cos(a), p.y + self.part * math.sin(a))
            pts = [(p.x, p.y), end]
        rep = ExecutionReport("fake", action, goal, reached=False, reason="blocked")
        rep.executed = [(float(i), x, y, a) for i, (x, y) in enumerate(pts)]
        self.reports.append(rep)
        return rep


@pytest.mark.parametrize("part, dead", [(0.0, True), (0.15, True), (0.6, False)])
def test_a_move_that_got_nowhere_marks_its_goal_visited_within_the_dead_end_radius(part, dead):
    vlm = ScriptedVLM(predict=predict([[5, 9, 5, 5, 5, 5]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    stack = PartStack(part, pose=Pose2D(2.0, 1.0, 0.0))
    agent = agent_for("f", vlm, stack)
    agent.step()
    gx, gy = stack.reports[-1].goal
    assert stack.actions[-1].r >= 1.0
    assert (agent.dead_ends == [(gx, gy)]) is dead
    # the goal point's surroundings: 0.9 m beyond it (away from the robot), within the radius
    a = math.atan2(gy - 1.0, gx - 2.0)
    beyond = agent.cvm.value_at(gx + 0.9 * math.cos(a), gy + 0.9 * math.sin(a))
    assert (beyond == 0.0) is dead


def test_the_executed_path_is_visited_as_driven():
    """The CVM marks the executed path (an L here), not the straight line to its end."""
    vlm = ScriptedVLM(predict=predict([[5, 9, 5, 5, 5, 5]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    stack = PartStack(3.0, bend=True, pose=Pose2D(2.0, 1.0, 0.0))
    agent = agent_for("f", vlm, stack)
    agent.step()
    assert agent.cvm.value_at(3.5, 1.0) == 0.0  # the corner of the L
    assert agent.cvm.value_at(3.5, 2.5) == 0.0  # its end


# -- the goal stage and the stop, off the origin ---------------------------------------------
START = Pose2D(3.0, -2.0, 0.0)


def test_stop_inside_the_success_region_away_from_the_origin():
    vlm = ScriptedVLM(**goal_scripts(central_marker))
    stack = ReportingStack(walls=[None, 3.0, None, None, None, None], pose=START)
    agent = agent_for("f", vlm, stack)
    rec = agent.step()
    gx, gy = rec.goal_point
    assert (gx, gy) == pytest.approx((3.0, 1.0), abs=0.1)
    assert agent.goals.clusters[0].last_step == agent.k  # the step that saw it
    stack.pose = Pose2D(gx, gy - 1.2, 0.0)  # 1.2 m short: a look (within verify_distance), no stop
    stack.views = ReportingStack(walls=[None, 1.2, None, None, None, None]).views
    rec = agent.step()
    assert not rec.stop and vlm.count("goal_action") == 2 and rec.stage == "goal"
    assert rec.goal_point == agent.goals.target.point
    stack.pose = Pose2D(gx, gy - 0.6, 0.0)
    stack.views = ReportingStack(walls=[None, 0.6, None, None, None, None]).views
    rec = agent.step()
    assert rec.stop and rec.stop_reason == "in_success_region"
    assert rec.stage == "goal"
    assert rec.goal_point == agent.goals.target.point and len(rec.goal_clusters) == 1


@pytest.mark.parametrize("offset, stops", [((-0.4, 0.0), True), ((-0.495, -0.495), False)])
def test_an_unconfirmed_look_stops_only_within_the_targets_blind_range(offset, stops):
    """Inside the success region, a look that does not find the target (GoalVLM: 0) stops
    only when the robot is within the target's blind range (it is above the image there);
    beyond it the look counts as a failed approach."""
    vlm = ScriptedVLM(**goal_scripts(always({"action": 0, "reason": "not here"})))
    gx, gy = 3.0, 2.0
    stack = ReportingStack(pose=Pose2D(gx + offset[0], gy + offset[1], 0.0))
    agent = agent_for("f", vlm, stack)
    t = agent.goals.add((gx, gy), 0, seen_from=(gx - 1.0, gy), blind_range=0.5)
    rec = agent.step()
    assert vlm.count("goal_action") == 1 and rec.stop is stops
    assert rec.goal_unconfirmed is (not stops) and t.failed_approaches == (0 if stops else 1)


def semantic_bed_stack(d: float, pose: Pose2D = START) -> ReportingStack:
    """A wall `d` metres along view 1 (90 deg) with a bed on it, the camera's labels."""
    stack = ReportingStack(walls=[None, d, None, None, None, None], pose=pose)
    with_bed(stack, 1)
    return stack


def test_semantic_detector_approaches_looks_again_and_stops():
    vlm = ScriptedVLM(predict=predict([[1, 1, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    stack = semantic_bed_stack(2.5)
    agent = agent_for("f", vlm, stack, detector="semantic")
    rec = agent.step()
    assert rec.goal_views == [1] and rec.goal_located_by == "camera" and len(agent.goals.clusters) == 1
    gx, gy = agent.goals.target.point
    assert (gx, gy) == pytest.approx((3.0, 0.5), abs=0.1)
    # 1.2 m short (beyond blind_distance): the look adds a sighting, the target stays
    stack.pose, stack.views = Pose2D(gx, gy - 1.2, 0.0), semantic_bed_stack(1.2).views
    rec = agent.step()
    assert not rec.stop and len(agent.goals.clusters) == 1 and len(agent.goals.target.points) == 2
    stack.pose, stack.views = Pose2D(gx, gy - 0.6, 0.0), semantic_bed_stack(0.6).views
    rec = agent.step()
    assert rec.stop and rec.stop_reason == "in_success_region" and vlm.count("goal_action") == 0


def test_semantic_detector_drops_a_target_it_no_longer_sees_but_not_one_beside_the_view():
    """1.5 m from the target (beyond blind_distance) the camera sees nothing where it was:
    the clusters in that view are dropped, one 75 degrees off the view's heading is not;
    0.6 m from it (within blind_distance) nothing is dropped."""
    vlm = ScriptedVLM(predict=predict([[1, 1, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    for d, kept in ((1.5, 1), (0.6, 2)):
        stack = ReportingStack(pose=START)  # no bed in any view
        agent = agent_for("f", vlm, stack, detector="semantic")
        beside = agent.goals.add((START.x + 2.0 * math.cos(math.radians(15)), START.y + 2.0 * math.sin(math.radians(15))),
                                 0, seen_from=(START.x, START.y))
        target = agent.goals.add((START.x, START.y + d), 1, seen_from=(START.x, START.y + d - 1.0))
        assert agent.goals.target is target
        rec = agent.step()
        assert len(agent.goals.clusters) == kept and beside in agent.goals.clusters
        assert rec.goal_located_by == "" and rec.goal_flag is False


def test_semantic_detector_uses_its_config_and_ignores_given_up_goals():
    from wmnav_plan.policy.detect import DetectorConfig

    vlm = ScriptedVLM(predict=predict([[1, 1, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    agent = agent_for("f", vlm, semantic_bed_stack(2.5), detector="semantic",
                      semantic_detector=DetectorConfig(min_pixels=100_000))
    assert agent.step().goal_views == []
    agent = agent_for("f", vlm, semantic_bed_stack(2.5), detector="semantic")
    agent.goals.given_up = [(3.0, 0.5)]
    rec = agent.step()
    assert rec.goal_views == [] and agent.goals.clusters == []


@pytest.mark.parametrize("bearing_deg, rng, excluded", [
    (0, 3.0, True), (30, 3.0, True), (50, 3.0, False), (0, 5.5, True), (0, 6.5, False)])
def test_a_view_showing_a_given_up_goal_is_not_a_goal_view(bearing_deg, rng, excluded):
    """PredictVLM scores view 1 (90 deg) 10; a goal given up at `bearing_deg` off that view's
    heading and `rng` metres away makes it no goal view when it lies in the view (within
    half the FoV, 39.5 deg, and the depth limit plus merge_radius, 6 m). A view that is no
    goal view keeps its low read-back in the CVM (it is not raised to 10)."""
    pose = Pose2D(3.0, -2.0, 0.4)
    vlm = ScriptedVLM(predict=predict([[1, 2, 1, 1, 1, 1], [1, 10, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    agent = agent_for("f", vlm, ReportingStack(pose=pose))
    agent.step()
    a = pose.yaw + math.radians(90 + bearing_deg)
    agent.goals.given_up = [(pose.x + rng * math.cos(a), pose.y + rng * math.sin(a))]
    rec = agent.step()
    assert (1 not in rec.goal_views) is excluded
    assert (rec.cvm_values[1] < 5.0) is excluded


def test_goalvlm_not_there_drops_clusters_out_to_the_depth_limit_and_merge_radius():
    vlm = ScriptedVLM(**goal_scripts(always({"action": 0, "reason": "no bed"})))
    agent = agent_for("f", vlm, ReportingStack(pose=START))
    agent.goals.add((START.x, START.y + 5.5), 0, seen_from=(START.x, START.y))  # in view 1, 5.5 m
    rec = agent.step()
    assert agent.goals.clusters == [] and rec.goal_flag is False


def test_a_sighting_at_a_given_up_goal_clears_the_flag():
    vlm = ScriptedVLM(**goal_scripts(central_marker))
    agent = agent_for("f", vlm, ReportingStack(walls=[None, 3.0, None, None, None, None], pose=START))
    agent.goals.given_up = [(3.0, 1.0)]  # where the central marker ends
    rec = agent.step()
    assert agent.goals.clusters == [] and rec.goal_flag is False and rec.stage == "explore"


def test_a_high_goal_boxed_by_goalvlm_keeps_its_blind_range():
    """GoalVLM boxes the top of a wall 2 m away (a TV above the camera's view from close
    by): the cluster knows within what range it is out of view."""
    vlm = ScriptedVLM(**goal_scripts(always({"action": 3, "reason": "the TV", "box": [400, 0, 600, 150]})))
    agent = agent_for("f", vlm, ReportingStack(walls=[None, 2.0, None, None, None, None], pose=START))
    rec = agent.step()
    (c,) = agent.goals.clusters
    assert rec.goal_located_by == "box" and rec.goal_low > 1.0
    assert c.blind_range == pytest.approx(SPEC.out_of_view_below(rec.goal_low)) and c.blind_range > 1.0


def test_a_goal_beyond_the_depth_limit_is_painted_along_its_bearing_from_the_robot():
    """As test_wmnav_agent's far-goal test, away from the origin and turned: the CVM holds 10
    along the bearing from 1 m short of the limit to far_goal_span beyond it, in a band of
    discs of far_goal_radius (0.7 m) - continuous, and no wider."""
    pose = Pose2D(6.0, -1.0, 0.5)
    vlm = ScriptedVLM(**goal_scripts(always({"action": 1, "reason": "far off", "box": [400, 0, 600, 150]})))
    agent = agent_for("f", vlm, ReportingStack(pose=pose))
    agent.cvm._values[:] = 0.0
    rec = agent.step()
    assert rec.goal_located_by == "far"
    fx, fy = rec.goal_far_point
    b = math.atan2(fy - pose.y, fx - pose.x)
    assert abs(math.degrees(b - pose.yaw) - ANGLES[1]) < 10

    def at(r, lateral=0.0):
        return agent.cvm.value_at(pose.x + r * math.cos(b) - lateral * math.sin(b),
                                  pose.y + r * math.sin(b) + lateral * math.cos(b))
    assert all(at(r) == 10.0 for r in np.arange(3.5, 9.5, 0.1))
    assert at(3.3, 0.55) == 0.0 and at(10.0) == 0.0  # (the view's own area, raised to 10, ends at 3 m)
    assert at(4.5, 0.6) == 10.0  # between two discs
    assert at(6.1, 0.85) == 0.0  # beside a disc


# -- second round of survivors ---------------------------------------------------------------
def test_the_first_plan_is_asked_for_a_first_subtask():
    from wmnav_plan.vlm.prompts import render

    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "go on", "goal_flag": False}))
    agent = agent_for("f", vlm, ReportingStack())
    agent.step()
    agent.step()
    first, second = requests(vlm, "plan")
    assert first.prompt == render("plan_first", goal="bed", explanation="view 90")
    assert second.prompt == render("plan", goal="bed", explanation="view 90", previous_subtask="go on")


def test_a_fresh_episode_offers_the_turn_around_after_the_cooldown():
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    agent = agent_for("f", vlm, ReportingStack())
    offered = []
    for _ in range(4):
        agent.step()
        offered.append(any(m.number == 0 for m in requests(vlm, "explore_action")[-1].images[0].markers))
    assert offered == [False, False, False, True]


def test_a_one_metre_move_that_got_nowhere_is_a_dead_end():
    vlm = ScriptedVLM(predict=predict([[5, 9, 5, 5, 5, 5]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    stack = PartStack(0.0, pose=Pose2D(2.0, 1.0, 0.0))
    agent = built("f", vlm, stack, proposer=ProposerConfig(max_length=1.0))
    agent.step()
    assert stack.actions[-1].r == pytest.approx(1.0) and agent.dead_ends == [stack.reports[-1].goal]


def test_a_target_far_to_the_side_is_not_looked_at_again():
    """The target 3 m away along x (0.2 m along y): beyond look_distance, no second look."""
    vlm = ScriptedVLM(predict=predict([[1, 1, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}), goal_action=central_marker)
    agent = agent_for("f", vlm, ReportingStack(pose=START))
    agent.goals.add((START.x + 3.0, START.y + 0.2), 0, seen_from=(START.x + 2.0, START.y))
    rec = agent.step()
    assert vlm.count("goal_action") == 0 and rec.stage == "goal"  # approached, not looked at


def test_text_image_memory_uses_its_map_config_and_mosaic_width():
    from wmnav_plan.policy.trajectory_map import TrajectoryMapConfig

    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}), stop=always({"stop": False}))
    cfg = TrajectoryMapConfig(span_m=6.0)
    stack = ReportingStack(pose=Pose2D(1.0, 2.0, 0.0))
    agent = agent_for("c", vlm, stack, trajectory_map=cfg, mosaic_width=480)
    agent.step()
    (req,) = requests(vlm, "predict")
    expected = trajectory_map_image(stack.occupancy, Pose2D(1.0, 2.0, 0.0), [(1.0, 2.0)], [], cfg)
    assert np.array_equal(req.images[1].rgb, expected.rgb) and "6 m" in req.prompt
    assert req.images[0].rgb.shape[1] == 480 and req.images[0].semantic.shape[1] == 480


def test_explanations_missing_from_the_reply_are_empty():
    def reply(_req, _k):
        return {"directions": [{"angle": a, "score": 5, **({"explanation": f"view {a}"} if a != 90 else {})}
                               for a in ANGLES]}
    vlm = ScriptedVLM(predict=reply, explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    rec = agent_for("f", vlm, ReportingStack()).step()
    assert rec.explanations[1] == "" and rec.explanations[0] == "view 30"


def test_a_view_with_floor_only_within_a_metre_is_not_blocked():
    """Preset a masks directions without floor; floor up to a wall 0.95 m away is floor."""
    vlm = ScriptedVLM(predict=predict([[1, 1, 9, 1, 5, 1]]), explore_action=explore_first,
                      stop=always({"stop": False}))
    stack = ReportingStack(walls=[0.3, 0.3, 0.95, 0.3, 3.0, 0.3])
    agent_for("a", vlm, stack).step()
    (stop,) = requests(vlm, "stop")
    assert stop.images[0].semantic is stack.views[2].semantic


def test_moves_back_need_both_coordinates_to_match():
    from wmnav_plan.policy.proposer import Candidate

    vlm = ScriptedVLM(predict=predict([[5, 5, 5, 5, 5, 5]]), explore_action=explore_first)
    agent = agent_for("f", vlm, ReportingStack(), revisit_steps=1)
    pose = Pose2D(3.0, -2.0, math.pi / 2)
    back = Candidate(1, 1.0, math.pi, 10.0, 50.0, True, 1.0)         # ends at (3, -3)
    side = Candidate(2, 1.5, -math.pi / 2, 60.0, 50.0, False, 2.0)   # ends at (4.5, -2)
    agent.stood = [(4.5, 5.0), (3.0, -2.0)]  # same x as the side move's end, 7 m off in y
    assert agent._not_back([back, side], pose) == [back, side]
