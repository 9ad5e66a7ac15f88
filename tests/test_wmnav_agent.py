"""The WMNav agent's decisions on synthetic panoramas with a scripted VLM (no simulator):
the preset table, direction choice through the CVM, goal clusters and the stop rule,
turn-around, the goal stage's entry and exit, the shared detector, fallbacks."""

from __future__ import annotations

import json
import math
from dataclasses import FrozenInstanceError, replace

import numpy as np
import pytest
from test_navigability import make_view

from wmnav_plan.control.drive import ExecutionReport, PolarAction
from wmnav_plan.interfaces import CameraSpec, Panorama, Pose2D, VLMReply
from wmnav_plan.vocabulary import PANORAMA_HEADINGS_DEG
from wmnav_plan.perception.occupancy import OccupancyMap
from wmnav_plan.policy.frontier import nearest_frontier
from wmnav_plan.policy.goal_memory import GoalMemory, GoalMemoryConfig, in_success_region, line_of_sight
from wmnav_plan.policy.presets import PAPER_TABLE2, WMNAV_PRESETS, build_agent, wmnav_config

SPEC = CameraSpec(width=160, height=120)
ANGLES = [int(a) for a in PANORAMA_HEADINGS_DEG]


# -- the preset table ----------------------------------------------------------------------
def test_presets_are_the_papers_table_2_rows():
    table = {p: (c.memory, c.subtask, c.two_stage) for p, c in WMNAV_PRESETS.items()}
    assert table == {
        "a": ("none", False, False),        # no memory, no SD, no TAP
        "b": ("none", True, False),         # no memory + SD
        "c": ("text_image", True, False),   # text-image memory + SD
        "d": ("cvm", False, False),         # CVM
        "e": ("cvm", True, False),          # CVM + SD
        "f": ("cvm", True, True),           # CVM + SD + TAP (WMNav)
        "g": ("cvm", True, True),           # f + our additions
    }
    assert all(WMNAV_PRESETS[p].frontier_weight == 0 for p in "abcdef")
    assert WMNAV_PRESETS["g"].frontier_weight > 0
    assert set(PAPER_TABLE2) == set("abcdef") and PAPER_TABLE2["f"] == (72.2, 33.3)


def test_preset_configs_are_independent_copies():
    a = wmnav_config("f")
    with pytest.raises(FrozenInstanceError):  # configs are frozen: a change is a replace()
        a.cvm = replace(a.cvm, effective_range=1.0)
    assert a == WMNAV_PRESETS["f"] and a.cvm is not WMNAV_PRESETS["f"].cvm


# -- a scripted VLM and a stack without a simulator ------------------------------------------
class ScriptedVLM:
    """Replies from per-task functions of (request, call index); records every request."""

    name = "scripted"

    def __init__(self, **tasks) -> None:
        self.tasks = tasks
        self.requests = []

    def complete(self, request):
        n = sum(r.task == request.task for r in self.requests)
        self.requests.append(request)
        answer = self.tasks[request.task](request, n)
        return VLMReply(answer if isinstance(answer, str) else json.dumps(answer))

    def count(self, task: str) -> int:
        return sum(r.task == task for r in self.requests)


def predict(scores_per_call):
    """A predict script: the k-th call gets scores_per_call[min(k, last)]."""
    def reply(_req, k):
        s = scores_per_call[min(k, len(scores_per_call) - 1)]
        return {"directions": [{"angle": a, "score": v, "explanation": f"view {a}"} for a, v in zip(ANGLES, s)]}
    return reply


def always(value):
    return lambda _req, _k: value


def wall_box(heading_deg: float, d: float) -> tuple[float, float, float, float, float]:
    """An axis-aligned 2 m high box across the view at `heading_deg` (a multiple of 30 deg
    near an axis is enough for these tests), `d` metres ahead."""
    c, s = math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg))
    if abs(c) >= abs(s):
        x = math.copysign(d, c)
        return (min(x, x + math.copysign(0.3, c)), -6.0, max(x, x + math.copysign(0.3, c)), 6.0, 2.0)
    y = math.copysign(d, s)
    return (-6.0, min(y, y + math.copysign(0.3, s)), 6.0, max(y, y + math.copysign(0.3, s)), 2.0)


class FakeStack:
    """NavStack's surface for an agent: a fixed panorama, a pose that moves by the executed
    action when `move` is set, an empty occupancy map, and a log of the actions."""

    def __init__(self, walls=None, pose=Pose2D(0.0, 0.0, 0.0), move=False, stuck=False) -> None:
        """walls: per view, the distance of a wall across it (None: open floor)."""
        walls = walls or [None] * 6
        self.views = tuple(make_view(SPEC, math.radians(h), **({} if w is None else {"boxes": (wall_box(h, w),)}))
                           for h, w in zip(PANORAMA_HEADINGS_DEG, walls))
        self.pose = pose
        self.move = move
        self.stuck = stuck
        self.occupancy = OccupancyMap()
        self.actions: list[PolarAction] = []
        self.walled: list[tuple[float, float, float]] = []
        """(x, y, radius) discs the executor cannot plan into (`reachable` is False there)."""

    def observe(self) -> Panorama:
        return Panorama(self.views, 0.0)

    def reachable(self, points) -> np.ndarray:
        pts = np.asarray(points, float).reshape(-1, 2)
        return np.array([all(math.hypot(x - cx, y - cy) > r for cx, cy, r in self.walled) for x, y in pts], bool)

    def nearest_frontier(self):
        return nearest_frontier(self.occupancy, self.pose.x, self.pose.y)

    def execute(self, action: PolarAction) -> ExecutionReport:
        self.actions.append(action)
        p = self.pose
        a = p.yaw + action.theta
        goal = (p.x + action.r * math.cos(a), p.y + action.r * math.sin(a))
        if self.move:
            self.pose = Pose2D(goal[0], goal[1], a)
        rep = ExecutionReport("fake", action, goal, reached=True, reason="reached")
        if not self.stuck:  # the report says it drove there (the pose moves only with `move`)
            rep.executed = [(0.0, p.x, p.y, p.yaw), (1.0, goal[0], goal[1], a)]
        return rep


def agent_for(preset, vlm, stack, detector="vlm", **over):
    a = build_agent("wmnav", vlm, preset=preset, detector=detector)
    if over:
        a.config = replace(a.config, **over)
    a.reset("bed", stack)
    return a


def explore_first(req, _k):
    return {"action": 1, "reason": "first marker"}


def bearing_deg(action: PolarAction) -> float:
    return math.degrees(action.theta) % 360


def in_view(action: PolarAction, heading_deg: float, half=0.75 * 79) -> bool:
    return abs((bearing_deg(action) - heading_deg + 180) % 360 - 180) <= half


# -- direction choice ------------------------------------------------------------------------
def test_direction_follows_the_cvm_where_raw_scores_disagree():
    """Step 1 scores direction 0 at 2 and 3 at 8; step 2 scores 0 at 8 and 3 at 7. The CVM
    keeps direction 0 at 2 (min fusion), so WMNav (d) goes to 3; without memory (a) to 0."""
    scores = [[2, 1, 1, 8, 1, 1], [8, 1, 1, 7, 1, 1]]
    chosen = {}
    for preset in ("d", "a"):
        vlm = ScriptedVLM(predict=predict(scores), explore_action=explore_first, stop=always({"stop": False}))
        stack = FakeStack()
        agent = agent_for(preset, vlm, stack)
        agent.step()
        rec = agent.step()
        chosen[preset] = rec.direction
        assert in_view(stack.actions[-1], ANGLES[rec.direction])
        if preset == "d":
            # (the disc the robot stands on and the way it drove are visited: 0 in the read-back)
            assert rec.cvm_values[0] == pytest.approx(2.0, abs=0.3)
            assert rec.cvm_values[3] > rec.cvm_values[0] + 2.0
    assert chosen == {"d": 3, "a": 0}


def test_a_direction_showing_the_goal_is_chosen_after_earlier_low_scores():
    scores = [[0, 0, 5, 0, 0, 0], [0, 10, 5, 0, 0, 0]]
    vlm = ScriptedVLM(predict=predict(scores), explore_action=explore_first, stop=always({"stop": False}),
                      plan=always({"subtask": "go to the bed", "goal_flag": False}))
    agent = agent_for("e", vlm, FakeStack())
    assert agent.step().direction == 2
    rec = agent.step()
    assert rec.direction == 1 and rec.cvm_values[1] == pytest.approx(10.0)


def test_every_direction_blocked_takes_the_raw_best():
    vlm = ScriptedVLM(predict=predict([[1, 2, 6, 3, 1, 1]]), explore_action=explore_first,
                      stop=always({"stop": False}))
    stack = FakeStack(walls=[0.3] * 6)  # a wall right in front of every view: no navigable area
    rec = agent_for("d", vlm, stack).step()
    assert rec.direction == 2
    assert rec.stage == "explore"


def test_memory_none_masks_directions_without_floor():
    vlm = ScriptedVLM(predict=predict([[9, 1, 1, 1, 1, 5]]), explore_action=explore_first,
                      stop=always({"stop": False}))
    stack = FakeStack(walls=[0.3, None, None, None, None, None])
    assert agent_for("a", vlm, stack).step().direction == 5


# -- exploration stage -----------------------------------------------------------------------
def test_turn_around_proposes_on_a_view_facing_away():
    """ReasonVLM answers 0 on the chosen view: the move is proposed on the best view at least
    120 degrees away (a rotation in place would see the same six directions again)."""
    def explore(req, k):
        return {"action": 0 if k == 0 else 1, "reason": "script"}
    vlm = ScriptedVLM(predict=predict([[9, 8, 1, 1, 1, 1]]), explore_action=explore, stop=always({"stop": False}))
    stack = FakeStack()
    agent = agent_for("d", vlm, stack)
    agent.since_turnaround = 5
    rec = agent.step()
    assert rec.turned_around and vlm.count("explore_action") == 2
    assert rec.direction in (2, 3, 4)  # >= 120 deg from direction 0 (30 deg): 150, 210, 270
    assert stack.actions[-1].r > 0.5 and in_view(stack.actions[-1], ANGLES[rec.direction])
    assert abs((bearing_deg(stack.actions[-1]) - 30 + 180) % 360 - 180) > 60


def test_moves_the_executor_cannot_plan_to_are_not_offered():
    """Half of the chosen view's moves end where the planning grid walls the robot off: only
    the others are offered (renumbered 1..n); with none left the agent turns around to a view
    facing away instead of picking an unplannable move again."""
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=explore_first, stop=always({"stop": False}))
    stack = FakeStack()
    agent = agent_for("d", vlm, stack)
    rec = agent.step()
    all_cands = [c for c in rec.candidates if c["number"] >= 1]
    assert len(all_cands) >= 2
    ends = [(c["r"] * math.cos(c["theta"]), c["r"] * math.sin(c["theta"])) for c in all_cands]
    left = [e for e, c in zip(ends, all_cands) if c["theta"] > math.radians(90)]  # CCW of the view's centre
    assert left and len(left) < len(ends)
    stack.walled = [(x, y, 0.05) for x, y in left]
    rec = agent.step()
    offered = [c for c in rec.candidates if c["number"] >= 1]
    assert [c["number"] for c in offered] == list(range(1, len(offered) + 1))
    assert len(offered) == len(ends) - len(left) and all(c["theta"] <= math.radians(90) for c in offered)
    a = stack.actions[-1]
    assert stack.reachable([(a.r * math.cos(a.theta), a.r * math.sin(a.theta))])[0]
    stack.walled = [(x, y, 0.05) for x, y in ends]  # every move of the view walled off
    rec = agent.step()
    assert rec.turned_around and rec.direction not in (0, 1, 2)
    a = stack.actions[-1]
    assert a.r > 0.5 and stack.reachable([(a.r * math.cos(a.theta), a.r * math.sin(a.theta))])[0]


def test_unparsable_explore_reply_is_the_fallback_forward_move():
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), explore_action=always("no idea, sorry"),
                      stop=always({"stop": False}))
    stack = FakeStack()
    agent_for("d", vlm, stack).step()
    a = stack.actions[-1]
    assert a.r == pytest.approx(0.2) and a.theta == pytest.approx(math.radians(90)) and not a.approach


# -- goal stage and stop ---------------------------------------------------------------------
def goal_scripts(goal_reply):
    return dict(predict=predict([[1, 10, 1, 1, 1, 1]]), explore_action=explore_first,
                plan=always({"subtask": "go to the bed", "goal_flag": True}), goal_action=goal_reply)


def test_goal_stage_locates_a_cluster_and_approaches_it():
    vlm = ScriptedVLM(**goal_scripts(always({"action": 3, "reason": "at the bed"})))
    stack = FakeStack(walls=[None, 3.0, None, None, None, None])
    agent = agent_for("f", vlm, stack)
    rec = agent.step()
    assert rec.stage == "goal" and rec.goal_flag and len(rec.goal_clusters) == 1
    gx, gy = rec.goal_point
    c3 = next(c for c in rec.candidates if c["number"] == 3)  # the goal point is marker 3's end point
    assert (gx, gy) == pytest.approx((c3["r"] * math.cos(c3["theta"]), c3["r"] * math.sin(c3["theta"])))
    assert 2.9 < gy < 3.1  # on the wall 3 m along +y (direction 90)
    a = stack.actions[-1]  # seen only from afar: approached to the standoff distance first
    assert a.r == pytest.approx(math.hypot(gx, gy) - agent.config.goal.standoff) and not rec.stop
    assert a.approach  # the executor may drive a detour to a located goal, not for an exploration move


def test_goal_reply_zero_clears_the_flag_and_drops_clusters_in_view():
    def goal(req, k):
        return {"action": 3 if k == 0 else 0, "reason": "script"}
    vlm = ScriptedVLM(**goal_scripts(goal))
    stack = FakeStack(walls=[None, 3.0, None, None, None, None])
    agent = agent_for("f", vlm, stack)
    agent.step()
    assert len(agent.goals.clusters) == 1
    rec = agent.step()  # GoalVLM now says "not really there" on the same view
    assert not rec.goal_flag and rec.stage == "explore"
    assert agent.goals.clusters == [] and agent.goals.dropped == 1
    assert vlm.count("explore_action") == 1


def central_marker(req, _k):
    """GoalVLM: the marker nearest the image's centre column; "it is there" (1) to the
    marker-free look."""
    img = req.images[0]
    if not img.markers:
        return {"action": 1, "reason": "the bed is there"}
    m = min((m for m in img.markers if m.number >= 1), key=lambda m: abs(m.u - img.rgb.shape[1] / 2))
    return {"action": m.number, "reason": "at the bed"}


def test_stop_only_inside_the_success_region_on_a_fresh_sighting():
    vlm = ScriptedVLM(**goal_scripts(central_marker))
    stack = FakeStack(walls=[None, 3.0, None, None, None, None])
    agent = agent_for("f", vlm, stack)
    rec = agent.step()  # located 3 m along +y, and approached
    assert not rec.stop and rec.stage == "goal"
    gx, gy = rec.goal_point
    assert gy == pytest.approx(3.0, abs=0.1)
    # the robot arrives 1.2 m short: it looks again (a fresh sighting) but is outside the region
    stack.pose = Pose2D(gx, gy - 1.2, 0.0)
    stack.views = FakeStack(walls=[None, 1.2, None, None, None, None]).views
    rec = agent.step()
    assert not rec.stop and vlm.count("goal_action") == 2
    assert not in_success_region(agent.goals, stack.pose, stack.occupancy)
    # 0.6 m short, the fresh sighting puts it inside the success region: stop
    stack.pose = Pose2D(gx, gy - 0.6, 0.0)
    stack.views = FakeStack(walls=[None, 0.6, None, None, None, None]).views
    rec = agent.step()
    assert rec.stop and rec.stop_reason == "in_success_region"
    # that close the camera sees no floor before the bed: no markers to ask about, so GoalVLM
    # is asked the marker-free look; its "there" (no box: nothing new located) and the close
    # sighting from 1.2 m are what the stop rests on
    assert vlm.count("goal_action") == 3 and vlm.count("explore_action") == 0
    assert "no moves are marked" in vlm.requests[-1].prompt and vlm.requests[-1].images[0].markers == ()
    assert len(agent.goals.clusters) == 1 and len(agent.goals.clusters[0].points) == 2


def test_no_stop_when_the_marker_free_look_does_not_see_the_goal():
    """As above, but at 0.6 m the marker-free look answers "not really there": inside the
    region by the map, yet no stop (the look is what confirms a stop with no floor in view),
    and the target is not dropped by that look (what hides the floor may hide it)."""
    def goal(req, k):
        return {"action": 0, "reason": "no bed"} if not req.images[0].markers else central_marker(req, k)
    vlm = ScriptedVLM(**goal_scripts(goal))
    stack = FakeStack(walls=[None, 3.0, None, None, None, None])
    agent = agent_for("f", vlm, stack)
    gx, gy = agent.step().goal_point
    stack.pose = Pose2D(gx, gy - 1.2, 0.0)
    stack.views = FakeStack(walls=[None, 1.2, None, None, None, None]).views
    agent.step()
    stack.pose = Pose2D(gx, gy - 0.6, 0.0)
    stack.views = FakeStack(walls=[None, 0.6, None, None, None, None]).views
    rec = agent.step()
    assert in_success_region(agent.goals, stack.pose, stack.occupancy)
    assert not rec.stop and rec.goal_unconfirmed and len(agent.goals.clusters) == 1


def test_a_wrong_far_sighting_is_not_stopped_at():
    """Located wrongly from afar: near the point (within verify_distance, beyond
    blind_distance), the fresh look does not see the goal there (GoalVLM answers 0), so the
    cluster is dropped instead of approached and stopped at."""
    def goal(req, k):
        return central_marker(req, k) if k == 0 else {"action": 0, "reason": "no bed here"}
    vlm = ScriptedVLM(**goal_scripts(goal))
    stack = FakeStack(walls=[None, 3.0, None, None, None, None])
    agent = agent_for("f", vlm, stack)
    gx, gy = agent.step().goal_point
    stack.pose = Pose2D(gx, gy - 1.5, 0.0)
    rec = agent.step()
    assert not rec.stop and agent.goals.clusters == [] and agent.goals.dropped == 1


def test_a_miss_from_within_the_blind_distance_keeps_the_target_but_does_not_stop():
    """0.5 m from a target seen from close by, a look that misses it does not drop it at once
    (the pitched camera may not show all of it), but no stop rests on it: each such look
    counts as a failed approach, and the second gives the target up (a hallucinated goal on
    the floor is not stopped at)."""
    def goal(req, k):
        return central_marker(req, k) if k == 0 else {"action": 0, "reason": "no bed here", "box": [0, 0, 0, 0]}
    vlm = ScriptedVLM(**goal_scripts(goal))
    agent = agent_for("f", vlm, FakeStack(walls=[None, 1.8, None, None, None, None]))
    gx, gy = agent.step().goal_point  # seen from 1.8 m: close
    agent.stack.pose = Pose2D(gx, gy - 0.5, 0.0)
    rec = agent.step()
    assert not rec.stop and rec.goal_unconfirmed and agent.goals.dropped == 0
    rec = agent.step()
    assert not rec.stop and agent.goals.dropped == 1 and agent.goals.is_given_up((gx, gy))


def test_a_high_object_is_looked_at_from_beyond_where_it_leaves_the_image():
    """A TV whose lower edge is 1.4 m up leaves the top of the default camera's image within
    ~1.7 m: the approach stops short of that to look again, and a miss closer in keeps it."""
    from wmnav_plan.policy.goal_memory import approach_move

    spec = CameraSpec()
    blind = spec.out_of_view_below(1.4)
    assert 1.5 < blind < 2.0 and spec.out_of_view_below(0.5) == 0.0
    mem = GoalMemory(GoalMemoryConfig())
    c = mem.add((4.0, 0.0), 0, seen_from=(0.0, 0.0), blind_range=blind)
    assert mem.look_distance(c) == pytest.approx(blind + mem.config.blind_margin + mem.config.arrive_slack)
    r, theta, d = approach_move(mem, Pose2D(0.0, 0.0, 0.0))
    assert d == pytest.approx(4.0) and r == pytest.approx(4.0 - blind - mem.config.blind_margin)
    # that approach ends 0.1 m short of its end point (the executor's tolerance): the look from
    # there is close, and the final approach follows (at exactly the look distance it was
    # "far", and the next approach a move of a few centimetres, again and again)
    end = Pose2D(4.0 - blind - mem.config.blind_margin - 0.1, 0.0, 0.0)
    mem.add((4.0, 0.0), 1, seen_from=(end.x, end.y), blind_range=blind)
    r, theta, d = approach_move(mem, end)
    assert r == pytest.approx(d - mem.config.approach_gap) and r > 1.0
    assert mem.near_blind(Pose2D(4.0 - 0.9 * blind, 0.0, 0.0))
    assert not mem.near_blind(Pose2D(4.0 - 1.1 * blind, 0.0, 0.0))


def test_success_region_needs_line_of_sight():
    occ = OccupancyMap.from_layout(np.zeros((80, 80), np.int8), (-2.0, -2.0))
    mem = GoalMemory(GoalMemoryConfig())
    mem.add((0.7, 0.0), step=0)
    assert in_success_region(mem, Pose2D(0.0, 0.0, 0.0), occ)
    state = np.zeros((80, 80), np.int8)
    state[30:50, 46:48] = 1  # a wall between the robot (cell 40, 40) and the goal point (cell 40, 54)
    occ = OccupancyMap.from_layout(state, (-2.0, -2.0))
    assert not in_success_region(mem, Pose2D(0.0, 0.0, 0.0), occ)


def test_line_of_sight_looks_over_low_furniture_but_not_through_a_wall():
    """A goal point 0.75 m ahead behind a 0.3 m deep obstacle (a TV on its stand, seen from
    the robot's way in): a 0.5 m stand leaves the goal in sight (the camera at 0.88 m sees
    over it), a wall of the same footprint does not; cells mapped from real views."""
    from test_occupancy import SMALL, Scene, omap, view_of

    for top, visible in ((0.5, True), (2.5, False)):
        scene = Scene(None, [(0.3, -0.6, 0.6, 0.6, top)])
        occ = omap()
        for x in (-1.5, -1.0):
            occ.integrate(view_of(scene, SMALL, Pose2D(x, 0.0, 0.0)), Pose2D(x, 0.0, 0.0))
        i, j = occ.to_cell(0.32, 0.0)
        assert occ.state[i, j] == 1 and occ.top_heights[i, j] == pytest.approx(min(top, 0.98), abs=0.06)
        mem = GoalMemory(GoalMemoryConfig())
        mem.add((0.75, 0.0), step=0, seen_from=(0.0, 0.0))
        assert in_success_region(mem, Pose2D(0.0, 0.0, 0.0), occ) is visible


def test_an_approach_that_gets_no_closer_fails_also_within_the_stop_distance():
    """Standing 0.6 m from a target it may not stop at (its line of sight blocked), the
    robot is sent moves too short to drive: each such approach counts as failed, so the
    target is given up instead of approached until the episode runs out."""
    mem = GoalMemory(GoalMemoryConfig(max_failed_approaches=2))
    c = mem.add((0.6, 0.0), 0, seen_from=(0.0, 0.0))
    mem.approach_ended(c.id, 0.6, Pose2D(0.01, 0.0, 0.0))
    assert c.failed_approaches == 1
    mem.approach_ended(c.id, 0.59, Pose2D(0.02, 0.0, 0.0))
    assert mem.clusters == [] and mem.is_given_up((0.6, 0.0))
    mem = GoalMemory()
    c = mem.add((2.0, 0.0), 0, seen_from=(0.0, 0.0))
    mem.approach_ended(c.id, 2.0, Pose2D(1.3, 0.0, 0.0))  # 0.7 m away, 1.3 m closer: a good approach
    assert c.failed_approaches == 0


def test_a_final_approach_into_furniture_ends_where_the_robot_can_stand():
    """The target at (2.0, 0) seen from close by, a block of furniture from x = 1.0 to 1.7 m
    across the straight approach (whose end point, 0.55 m short of the target, lies inside
    it): the move ends instead at a reachable cell nearest by path within the stop distance,
    with the target in sight; with the way clear the straight approach is kept."""
    from wmnav_plan.policy.goal_memory import REACH_MARGIN, approach_move

    state = np.zeros((80, 100), np.int8)  # 5 cm cells, origin (-1, -2): x -1..4, y -2..2
    state[30:50, 40:54] = 1  # x 1.0-1.7, y -0.5-0.5
    occ = OccupancyMap.from_layout(state, (-1.0, -2.0))
    mem = GoalMemory(GoalMemoryConfig())
    mem.add((2.0, 0.0), 0, seen_from=(0.2, 0.0))
    pose = Pose2D(0.0, 0.0, 0.3)
    r0, th0, d = approach_move(mem, pose)
    r, th, d1 = approach_move(mem, pose, occ)
    assert d1 == d and (r, th) != (r0, th0)
    ex, ey = pose.x + r * math.cos(pose.yaw + th), pose.y + r * math.sin(pose.yaw + th)
    i, j = occ.to_cell(ex, ey)
    assert not occ.inflated[i, j] and ex > 1.7  # beside or behind the block, not in it
    assert math.hypot(ex - 2.0, ey) <= mem.config.stop_distance - REACH_MARGIN + 1e-9
    clear = OccupancyMap.from_layout(np.zeros((80, 100), np.int8), (-1.0, -2.0))
    assert approach_move(mem, pose, clear) == pytest.approx((r0, th0, d))


def test_line_of_sight_ignores_the_object_itself():
    def blocked(xs, ys):
        return xs > 0.9
    assert line_of_sight(blocked, 0, 0, 1.0, 0, clearance=0.3, step=0.01)
    assert not line_of_sight(blocked, 0, 0, 1.5, 0, clearance=0.3, step=0.01)


def _sofa_and_tv_wall_view():
    """Heading 0: a sofa (0.8 m high) from x = 1.0 to 1.8 m, and the wall with the TV at
    x = 2.5 m behind it, seen above the sofa in the top of the image."""
    return make_view(SPEC, 0.0, boxes=((1.0, -0.8, 1.8, 0.8, 0.8), wall_box(0.0, 2.5)))


def test_a_goal_box_is_located_by_its_depth_not_by_the_marker_in_front_of_it():
    from wmnav_plan.perception.navigability import compute_navigability
    from wmnav_plan.policy.detect import box_point, vlm_locate
    from wmnav_plan.policy.proposer import ActionProposer, ProposerConfig
    from wmnav_plan.policy.records import StepRecord
    from wmnav_plan.vlm.client import VLMClient

    view, pose = _sofa_and_tv_wall_view(), Pose2D(1.0, 2.0, 0.5)
    fix = box_point(view, pose, (300, 50, 700, 300), 1000)  # the wall above the sofa
    (x, y), low = fix.point, fix.low
    assert 0.8 <= low <= 1.3  # the box's lower edge: the wall just above the sofa's back
    ahead = (x - pose.x) * math.cos(pose.yaw) + (y - pose.y) * math.sin(pose.yaw)
    assert ahead == pytest.approx(2.5, abs=0.1)
    assert box_point(view, pose, (0, 990, 5, 1000), 1000) is None  # too few depth returns
    close = make_view(SPEC, 0.0, boxes=((0.3, -0.8, 0.6, 0.8, 2.0),))  # closer than the 0.5 m minimum
    assert box_point(close, pose, (300, 50, 700, 300), 1000) is None  # its range is unknown
    far = make_view(SPEC, 0.0, boxes=((7.0, -0.8, 7.3, 0.8, 2.0),))  # beyond the 5 m limit
    beyond = box_point(far, pose, (450, 200, 550, 400), 1000)  # a bearing at the limit, no range
    assert beyond.far and math.hypot(beyond.point[0] - pose.x, beyond.point[1] - pose.y) == pytest.approx(5.0)
    assert math.atan2(beyond.point[1] - pose.y, beyond.point[0] - pose.x) == pytest.approx(pose.yaw, abs=0.05)
    open_top = make_view(SPEC, 0.0, boxes=((1.0, -0.8, 1.8, 0.8, 0.8),))  # the sofa alone: no depth above it
    for box, expect in (([300, 50, 700, 300], "box"), ([0, 0, 0, 0], "marker"), ([0, 0, 40, 40], None)):
        if expect is None:
            view = open_top
        nav = compute_navigability(view)
        vlm = VLMClient(ScriptedVLM(goal_action=always({"action": 1, "reason": "at the TV", "box": box})))
        rec = StepRecord(0)
        look = vlm_locate(vlm, rec, ActionProposer(ProposerConfig()), view, nav, pose, "tv_monitor")
        point, chosen, cands = look.point, look.chosen, look.candidates
        assert chosen is not None and cands
        if expect is None:  # boxed far from the marker, the box beyond the depth: a bearing, no point
            assert point is None and rec.goal_located_by == "far" and rec.goal_far_point is not None
            continue
        assert rec.goal_located_by == expect
        d = math.hypot(point[0] - pose.x, point[1] - pose.y)
        if expect == "box":
            assert d == pytest.approx(2.5, abs=0.3)
        else:  # the marker's ray ends at the sofa's front
            assert d < 1.3


def test_a_goal_beyond_the_depth_limit_keeps_its_bearing_in_the_cvm():
    """GoalVLM boxes the goal where depth reads only the 5 m limit: no cluster, but the CVM
    holds 10 along that bearing beyond the limit (the way there keeps reading high)."""
    vlm = ScriptedVLM(**goal_scripts(always({"action": 1, "reason": "far off", "box": [400, 0, 600, 150]})))
    agent = agent_for("f", vlm, FakeStack())  # open floor: the top of every view reads the limit
    agent.cvm._values[:] = 0.0  # everything the CVM holds is low before the goal is seen
    rec = agent.step()
    assert rec.goal_located_by == "far" and agent.goals.clusters == []
    fx, fy = rec.goal_far_point
    bearing = math.atan2(fy, fx)
    assert abs(math.degrees(bearing) - ANGLES[1]) < 10  # the view PredictVLM scored 10
    for r in (5.0, 7.0):
        assert agent.cvm.value_at(r * math.cos(bearing), r * math.sin(bearing)) == 10.0
    assert agent.cvm.value_at(7.0 * math.cos(bearing + 1.0), 7.0 * math.sin(bearing + 1.0)) == 0.0


def test_goal_clusters_keep_instances_apart():
    mem = GoalMemory(GoalMemoryConfig(merge_radius=1.0))
    mem.add((0.0, 3.0), step=1)
    mem.add((0.2, 3.1), step=2)
    mem.add((3.0, 0.0), step=3)   # a second chair 4 m away: its own cluster
    assert len(mem.clusters) == 2
    assert mem.clusters[0].point == pytest.approx((0.1, 3.05))
    assert mem.target.point == pytest.approx((3.0, 0.0))  # the latest confirmed
    # the robot looks at the second chair and the VLM says it is not there: it is dropped
    assert mem.reject_in_view(Pose2D(0.0, 0.0, 0.0), 0.0, math.radians(39.5), 5.0) == 1
    assert mem.target.point == pytest.approx((0.1, 3.05))
    # failed approaches drop a cluster at the limit
    t = mem.target
    assert not mem.approach_failed(t) and mem.approach_failed(t)
    assert mem.target is None and mem.dropped == 2


def test_a_failed_approach_is_counted_and_gives_up():
    """The robot cannot get close (it does not move): after max_failed_approaches the target
    is dropped and the agent explores again."""
    def goal(req, k):
        return {"action": 3 if k == 0 else 0, "reason": "script"}
    scripts = goal_scripts(goal)
    scripts["predict"] = predict([[1, 10, 1, 1, 1, 1], [1, 1, 1, 1, 1, 1]])
    scripts["plan"] = lambda req, k: {"subtask": "go to the bed", "goal_flag": k == 0}
    vlm = ScriptedVLM(**scripts)
    stack = FakeStack(walls=[None, 3.0, None, None, None, None])
    agent = agent_for("f", vlm, stack)
    agent.step()
    recs = [agent.step() for _ in range(3)]
    assert recs[0].stage == "goal" and not recs[0].goal_flag  # approaching without a fresh sighting
    assert agent.goals.target is None and agent.goals.dropped == 1
    assert recs[-1].stage == "explore"


def test_a_goal_given_up_as_out_of_reach_is_not_taken_up_again():
    mem = GoalMemory(GoalMemoryConfig(max_failed_approaches=2))
    c = mem.add((3.0, 0.0), 0, seen_from=(0.0, 0.0))
    assert not mem.approach_failed(c) and mem.approach_failed(c)  # the second failure gives up
    assert mem.clusters == [] and mem.is_given_up((3.2, 0.1))
    assert mem.add((3.2, 0.1), 1, seen_from=(0.0, 0.0)) is None and mem.clusters == []
    other = mem.add((0.0, 3.0), 2, seen_from=(0.0, 0.0))  # another instance still counts
    assert other is not None and mem.target is other
    pose = Pose2D(0.0, 0.0, 0.0)
    assert mem.given_up_in_view(pose, 0.0, math.radians(40), 5.0)
    assert not mem.given_up_in_view(pose, math.pi / 2, math.radians(40), 5.0)


def test_semantic_detector_flags_the_goal_without_the_vlms_flag():
    """With the semantic detector the goal flag comes from the camera's goal pixels."""
    from wmnav_plan.interfaces import SemanticLabel

    vlm = ScriptedVLM(predict=predict([[1, 1, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    stack = FakeStack(walls=[None, 2.0, None, None, None, None])
    v = stack.views[1]
    sem = np.zeros(v.depth.shape, np.int32)
    sem[20:60, 60:100] = 7  # the bed on the wall ahead of view 1
    stack.views = stack.views[:1] + (replace(v, semantic=sem, labels={7: SemanticLabel("object", "bed", "bed|1")}),) \
        + stack.views[2:]
    agent = agent_for("f", vlm, stack, detector="semantic")
    rec = agent.step()
    assert rec.goal_views == [1] and rec.direction == 1 and rec.goal_flag and rec.stage == "goal"
    assert vlm.count("goal_action") == 0 and len(agent.goals.clusters) == 1


def test_presets_without_the_proposer_ask_the_stop_vlm():
    vlm = ScriptedVLM(predict=predict([[1, 10, 1, 1, 1, 1]]), explore_action=explore_first,
                      plan=always({"subtask": "go to the bed", "goal_flag": True}),
                      stop=always({"stop": True, "reason": "close"}))
    rec = agent_for("e", vlm, FakeStack()).step()
    assert rec.stop and rec.stop_reason == "stop_vlm" and vlm.count("goal_action") == 0


# -- preset g: the frontier term in the direction choice -------------------------------------
def one_frontier_stack() -> FakeStack:
    """Known floor for x, y in [-2, 2], walled at y = -2, y = +2 and x = -2: the only
    frontier is at x = +2 (directions 0 and 5, 30 and 330 degrees)."""
    stack = FakeStack()
    state = np.full((200, 200), -1, np.int8)  # 10 x 10 m around the robot, unknown
    state[60:140, 60:140] = 0
    state[58:60, 58:142] = state[140:142, 58:142] = 1
    state[58:142, 58:60] = 1
    stack.occupancy = OccupancyMap.from_layout(state, (-5.0, -5.0))
    return stack


def test_preset_g_prefers_the_direction_of_a_frontier_on_equal_scores():
    vlm = ScriptedVLM(predict=predict([[5, 5, 5, 5, 5, 5]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    stack = one_frontier_stack()
    for preset in ("g", "f"):
        agent = agent_for(preset, vlm, stack)
        rec = agent.step()
        assert rec.direction in (0, 5)  # towards x = +2
        assert rec.frontier_values[rec.direction] > 0.3 and rec.frontier_values[2] == 0.0
        if preset == "g":  # the frontier term is in the read-back
            assert rec.cvm_values[rec.direction] > rec.cvm_values[2] + 1.0
        else:  # the paper's read-back alone is equal everywhere: the frontier breaks the tie
            assert len(set(np.round(rec.cvm_values, 3))) == 1


@pytest.mark.parametrize("second, tolerance, expected", [(6, 1.5, {0, 5}), (6, 0.0, {3}), (8, 1.5, {3})])
def test_read_backs_within_the_tolerance_are_tied_and_a_clearly_better_one_wins(second, tolerance, expected):
    """Preset f: direction 3 (away from the only frontier) scored 6 among 5s ties with them
    within a tolerance of 1.5 and the frontier decides; with exact ties only, or scored 8,
    direction 3 wins whatever the frontier says."""
    vlm = ScriptedVLM(predict=predict([[5, 5, 5, second, 5, 5]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    rec = agent_for("f", vlm, one_frontier_stack(), tie_tolerance=tolerance).step()
    assert rec.direction in expected


@pytest.mark.parametrize("floor, expected", [(1.0, {0, 5}), (0.0, {3})])
def test_read_backs_below_the_floor_count_as_equally_explored(floor, expected):
    """Preset f, everything scored low: direction 3 (away from the only frontier) reads 0.8
    against 0s, more than the tolerance above them. Below the floor of 1 all count as seen
    and the frontier decides; without a floor the 0.8 wins."""
    vlm = ScriptedVLM(predict=predict([[0, 0, 0, 0.8, 0, 0]]), explore_action=explore_first,
                      plan=always({"subtask": "explore", "goal_flag": False}))
    rec = agent_for("f", vlm, one_frontier_stack(), tie_floor=floor).step()
    assert rec.cvm_values[3] > rec.cvm_values[0] + 0.5
    assert rec.direction in expected


def test_the_driven_path_is_visited_and_reads_zero():
    vlm = ScriptedVLM(predict=predict([[5, 9, 5, 5, 5, 5]]), explore_action=explore_first,
                      stop=always({"stop": False}))
    stack = FakeStack(move=True)
    agent = agent_for("d", vlm, stack)
    agent.step()
    a = stack.actions[-1]
    assert a.r > 1.0
    assert agent.cvm.value_at(0.0, 0.0) == 0.0  # the start, and the way driven
    mid = (0.5 * a.r * math.cos(a.theta), 0.5 * a.r * math.sin(a.theta))
    assert agent.cvm.value_at(*mid) == 0.0


def test_a_move_that_gets_nowhere_marks_a_dead_end():
    vlm = ScriptedVLM(predict=predict([[5, 9, 5, 5, 5, 5]]), explore_action=explore_first,
                      stop=always({"stop": False}))
    stack = FakeStack(stuck=True)
    agent = agent_for("d", vlm, stack)
    first = agent.step()
    assert len(agent.dead_ends) == 1
    gx, gy = agent.dead_ends[0]
    assert agent.cvm.value_at(gx, gy) == 0.0
    second = agent.step()  # the same scores: the dead end's direction now reads lower
    assert second.cvm_values[first.direction] < first.cvm_values[first.direction]


@pytest.mark.parametrize("preset", ["a", "f"])
def test_a_move_that_got_nowhere_is_not_offered_again_from_there(preset):
    vlm = ScriptedVLM(predict=predict([[5, 9, 5, 5, 5, 5]]), explore_action=explore_first,
                      stop=always({"stop": False}), plan=always({"subtask": "explore", "goal_flag": False}))
    stack = FakeStack(stuck=True)  # nothing is driven, the pose stays
    agent = agent_for(preset, vlm, stack)
    agent.step()
    agent.step()
    first, second = stack.actions[-2:]
    assert len(agent.failed_moves) == 2
    ends = [(a.r * math.cos(a.theta), a.r * math.sin(a.theta)) for a in (first, second)]
    assert math.dist(*ends) > agent.config.revisit_radius  # not the same marker again


def test_failed_moves_are_judged_from_where_they_started():
    from wmnav_plan.policy.proposer import Candidate

    vlm = ScriptedVLM(predict=predict([[5, 5, 5, 5, 5, 5]]), explore_action=explore_first)
    agent = agent_for("f", vlm, FakeStack())
    pose = Pose2D(1.0, 0.0, 0.0)
    turn = Candidate(0, 0.0, math.pi, 0.0, 0.0, False, 0.0)
    ahead = Candidate(1, 1.5, 0.0, 10.0, 50.0, True, 1.5)            # ends at (2.5, 0)
    side = Candidate(2, 1.5, math.pi / 2, 60.0, 50.0, False, 2.0)    # ends at (1, 1.5)
    agent.failed_moves = [((1.2, 0.1), (2.6, 0.2))]  # tried from about here, to about there
    out = agent._not_failed([turn, ahead, side], pose)
    assert [c.number for c in out] == [0, 1] and out[1].theta == side.theta
    assert agent._not_failed([turn, ahead], pose) == [turn]  # none left: only the turn-around
    agent.failed_moves = [((5.0, 5.0), (2.6, 0.2))]  # tried from elsewhere: may be tried from here
    assert agent._not_failed([turn, ahead, side], pose) == [turn, ahead, side]


# -- no way back to where the robot just stood -----------------------------------------------
def test_exploration_moves_back_to_where_the_robot_just_stood_are_not_offered():
    from wmnav_plan.policy.proposer import Candidate

    vlm = ScriptedVLM(predict=predict([[5, 5, 5, 5, 5, 5]]), explore_action=explore_first)
    agent = agent_for("f", vlm, FakeStack())
    pose = Pose2D(1.0, 0.0, 0.0)
    agent.stood = [(5.0, 5.0), (0.0, 0.0), (1.0, 0.0)]  # the last entry: this step's own start
    turn = Candidate(0, 0.0, math.pi, 0.0, 0.0, False, 0.0)
    back = Candidate(1, 1.0, math.pi, 10.0, 50.0, True, 1.0)          # ends at (0, 0)
    side = Candidate(2, 1.5, math.pi / 2, 60.0, 50.0, False, 2.0)     # ends at (1, 1.5)
    out = agent._not_back([turn, back, side], pose)
    assert [c.number for c in out] == [0, 1] and out[1].theta == side.theta
    # nothing else left: every move stays on offer
    assert agent._not_back([turn, back], pose) == [turn, back]
    # beyond revisit_steps the old place may be gone to again
    agent.stood = [(0.0, 0.0), (3.0, 3.0), (4.0, 4.0), (1.0, 0.0)]
    assert agent._not_back([turn, back, side], pose) == [turn, back, side]
    off = agent_for("f", vlm, FakeStack(), revisit_steps=0)
    off.stood = [(0.0, 0.0), (1.0, 0.0)]
    assert off._not_back([turn, back, side], pose) == [turn, back, side]
