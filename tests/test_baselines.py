"""The baselines' decisions (policy.baselines) on synthetic panoramas with a scripted VLM and
a fake stack (no simulator): the random agent's seeded choice among proposer candidates,
the frontier agent's move towards the nearest frontier, VLMnav's stop vote, marker choice,
fallback and turn-around, and the shared goal detection and stop rule."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from test_navigability import make_view
from test_wmnav_agent import ANGLES, SPEC, FakeStack, ScriptedVLM, always, in_view, predict, wall_box
from test_wmnav_steps import START, ReportingStack, semantic_bed_stack

from wmnav_plan.control.drive import PolarAction
from wmnav_plan.interfaces import Pose2D, SemanticLabel
from wmnav_plan.perception.navigability import compute_navigability
from wmnav_plan.perception.occupancy import OccupancyMap
from wmnav_plan.policy.baselines import (
    FrontierAgent, FrontierConfig, RandomAgent, RandomConfig, VLMnavAgent, VLMnavConfig,
)
from wmnav_plan.policy.goal_memory import GoalMemoryConfig
from wmnav_plan.policy.presets import build_agent
from wmnav_plan.policy.proposer import ProposerConfig
from wmnav_plan.policy.records import StopReason
from wmnav_plan.vlm.client import VLMClient
from wmnav_plan.vocabulary import GOAL_NAMES


def random_agent(stack, seed=0, detector="semantic", vlm=None, **cfg):
    a = RandomAgent(RandomConfig(seed=seed, detector=detector, **cfg), VLMClient(vlm) if vlm else None)
    a.reset("bed", stack)
    return a


def frontier_agent(stack, detector="semantic", vlm=None, **cfg):
    a = FrontierAgent(FrontierConfig(detector=detector, **cfg), VLMClient(vlm) if vlm else None)
    a.reset("bed", stack)
    return a


# -- construction ----------------------------------------------------------------------------
def test_an_unknown_detector_or_a_missing_vlm_is_refused():
    with pytest.raises(ValueError, match="detector"):
        RandomAgent(RandomConfig(detector="oracle"))
    with pytest.raises(ValueError, match="needs a VLM"):
        FrontierAgent(FrontierConfig(detector="vlm"), None)
    with pytest.raises(ValueError, match="unknown goal category"):
        RandomAgent(RandomConfig(detector="semantic")).reset("unicorn", FakeStack())


def test_build_agent_gives_each_baseline_its_detector_and_seed():
    vlm = ScriptedVLM()
    r = build_agent("random", vlm, seed=7, detector="semantic")
    assert type(r) is RandomAgent and r.config.seed == 7 and r.detector == "semantic" and r.vlm is None
    f = build_agent("frontier", vlm, detector="vlm")
    assert type(f) is FrontierAgent and f.detector == "vlm" and f.vlm.backend is vlm
    assert build_agent("frontier", None, detector="semantic").vlm is None
    v = build_agent("vlmnav", vlm)
    assert type(v) is VLMnavAgent and v.vlm.backend is vlm
    with pytest.raises(ValueError, match="needs a VLM"):
        build_agent("random", None, detector="vlm")
    assert build_agent("random", vlm, detector="vlm").vlm.backend is vlm
    assert build_agent("frontier", vlm, detector="semantic").vlm is None  # a VLM only for the vlm detector
    assert build_agent("random", vlm, detector="semantic").vlm is None
    with pytest.raises(ValueError, match="unknown agent 'greedy'; known: wmnav, vlmnav, frontier, random"):
        build_agent("greedy", vlm)
    with pytest.raises(ValueError, match="unknown detector 'oracle'; known: vlm, semantic"):
        build_agent("random", vlm, detector="oracle")


def test_which_agents_call_a_vlm():
    from wmnav_plan.policy.presets import needs_vlm

    for agent in ("wmnav", "vlmnav"):
        assert needs_vlm(agent, "vlm") and needs_vlm(agent, "semantic")
    for agent in ("frontier", "random"):
        assert needs_vlm(agent, "vlm") and not needs_vlm(agent, "semantic")
    assert needs_vlm("frontier") and not needs_vlm("unknown", "semantic")


def test_an_unknown_preset_names_the_known_ones():
    from wmnav_plan.policy.presets import wmnav_config

    with pytest.raises(ValueError, match="unknown preset 'z'; known: a, b, c, d, e, f, g"):
        wmnav_config("z")
    assert wmnav_config() == wmnav_config("f")


def test_build_agent_gives_wmnav_its_preset_or_config_with_the_detector():
    from dataclasses import replace

    from wmnav_plan.policy.presets import WMNAV_PRESETS, wmnav_config
    from wmnav_plan.policy.wmnav import WMNavAgent

    vlm = ScriptedVLM()
    a = build_agent("wmnav", vlm, preset="b", detector="semantic")
    assert type(a) is WMNavAgent and a.config == replace(WMNAV_PRESETS["b"], detector="semantic") and a.vlm.backend is vlm
    assert build_agent("wmnav", vlm).config == WMNAV_PRESETS["f"]
    own = replace(wmnav_config("d"), frontier_weight=0.3)
    assert build_agent("wmnav", vlm, preset="a", wmnav=own).config == own  # the config wins over the preset
    with pytest.raises(ValueError, match="wmnav agent with the semantic detector needs a VLM"):
        build_agent("wmnav", None, detector="semantic")


# -- the random agent ------------------------------------------------------------------------
def test_random_moves_to_a_candidate_of_the_view_it_picks_and_records_it():
    stack = FakeStack(pose=Pose2D(1.0, 2.0, 0.5))
    agent = random_agent(stack)
    rec = agent.step()
    assert rec.step == 0 and rec.pose_est == (1.0, 2.0, 0.5) and not rec.stop
    assert rec.direction in range(6) and rec.choice >= 1
    (a,) = stack.actions
    assert rec.action == (a.r, a.theta)
    assert ProposerConfig.min_length < a.r <= ProposerConfig.max_length + 1e-9
    assert in_view(a, ANGLES[rec.direction])  # a ray of the chosen view
    assert rec.execution["reached"] and rec.execution["executor"] == "fake"
    assert agent.step().step == 1


def test_random_choices_follow_the_seed_and_restart_with_the_episode():
    def actions(seed, steps=4, agent=None):
        stack = FakeStack()
        agent = agent or random_agent(stack, seed=seed)
        agent.reset("bed", stack)
        for _ in range(steps):
            agent.step()
        return [(a.r, a.theta) for a in stack.actions]

    a0 = random_agent(FakeStack(), seed=0)
    first = actions(0, agent=a0)
    assert actions(0, agent=a0) == first == actions(0)  # reset restarts the agent's own stream
    assert any(actions(s) != first for s in (1, 2, 3))


def test_random_picks_only_moves_the_executor_can_plan_to():
    stack = FakeStack()
    stack.walled = [(0.0, 0.0, 10.0)]  # every end point unplannable
    rec = random_agent(stack).step()
    (a,) = stack.actions
    assert (a.r, a.theta) == (0.0, math.pi) and rec.choice is None  # turns around instead
    for seed in range(6):  # a disc walled off to the right: every move it takes ends outside
        stack = FakeStack()
        stack.walled = [(0.0, -10.0, 10.0)]
        agent = random_agent(stack, seed=seed)
        for _ in range(3):
            agent.step()
        ends = [(a.r * math.cos(a.theta), a.r * math.sin(a.theta)) for a in stack.actions]
        assert all(a.r > 0 for a in stack.actions) and stack.reachable(ends).all()
    # without the filter some of these seeds' first moves end in the disc
    stack = FakeStack()
    stack.walled = [(0.0, -10.0, 10.0)]
    free_ends = []
    for seed in range(6):
        agent = random_agent(FakeStack(), seed=seed)
        agent.step()
        a = agent.stack.actions[0]
        free_ends.append((a.r * math.cos(a.theta), a.r * math.sin(a.theta)))
    assert not stack.reachable(free_ends).all()


def test_random_turns_around_when_no_view_offers_a_move():
    stack = FakeStack(walls=[0.3] * 6)
    rec = random_agent(stack).step()
    assert stack.actions == [PolarAction(0.0, math.pi)] and rec.direction is None and rec.choice is None


def test_random_approaches_a_seen_goal_and_stops_in_the_success_region():
    stack = semantic_bed_stack(2.5)
    agent = random_agent(stack)
    rec = agent.step()
    assert rec.stage == "goal" and rec.goal_flag and rec.goal_views == [1]
    gx, gy = rec.goal_point
    assert (gx, gy) == pytest.approx((3.0, 0.5), abs=0.1) and agent.goal_point == rec.goal_point
    (a,) = stack.actions  # straight at the target (view 1, 90 deg), short of it
    assert a.theta == pytest.approx(math.atan2(gy - START.y, gx - START.x), abs=0.05)
    assert 0.5 < a.r < math.hypot(gx - START.x, gy - START.y) and rec.direction is None
    assert len(rec.goal_clusters) == 1
    stack.pose, stack.views = Pose2D(gx, gy - 0.6, math.pi / 2), semantic_bed_stack(0.6).views
    rec = agent.step()
    assert rec.stop and rec.stop_reason == StopReason.IN_SUCCESS_REGION
    assert len(stack.actions) == 1 and rec.action is None  # a stop executes nothing


def test_an_approach_without_progress_counts_as_failed():
    """The robot does not move (FakeStack without `move`): the next step judges the
    approach to the target a failure; a target that stays out of sight is dropped at the limit."""
    stack = semantic_bed_stack(2.5)
    agent = random_agent(stack, goal=GoalMemoryConfig(max_failed_approaches=2))
    agent.step()
    t = agent.goals.target
    assert t.failed_approaches == 0 and agent.approaching == (t.id, pytest.approx(math.hypot(t.point[0] - START.x, t.point[1] - START.y)))
    agent.step()
    assert t.failed_approaches == 1
    agent.step()
    assert agent.goals.clusters == [] and agent.goals.given_up  # given up after the second failure


def test_without_a_goal_in_sight_there_is_no_target():
    agent = random_agent(ReportingStack(pose=START))
    rec = agent.step()
    assert agent.goal_point is None and rec.stage == "explore" and not rec.goal_flag and rec.goal_point is None


def test_the_semantic_detector_drops_a_near_target_the_facing_view_does_not_show():
    """1.5 m from a remembered target (beyond the blind range) the view facing it shows no
    bed: the target is dropped; from 0.6 m (the camera's blind range) it is kept."""
    for d, kept in ((1.5, 0), (0.6, 1)):
        stack = ReportingStack(pose=START)
        agent = random_agent(stack)
        agent.goals.add((START.x, START.y + d), 0, seen_from=(START.x, START.y + d - 1.0))
        agent.step()
        assert len(agent.goals.clusters) == kept, d


# -- the frontier agent ----------------------------------------------------------------------
CORRIDOR = (3.0, -2.0)
"""Where the corridor's axis starts (world x, y): off the origin, so that every distance and
bearing is taken from the robot's own place."""


def corridor(length: float) -> OccupancyMap:
    """A map at 5 cm: free floor from x = -1 to x = `length` between walls at y = +-0.6,
    unknown beyond x = `length` (the frontier there), all shifted by CORRIDOR."""
    res = 0.05
    state = np.full((60, 200), -1, np.int8)  # y from -1.5, x from -2
    x = np.arange(200) * res - 2.0 + res / 2
    y = np.arange(60) * res - 1.5 + res / 2
    inside = (np.abs(y)[:, None] < 0.6) & (x[None, :] > -1.0) & (x[None, :] < length)
    state[inside] = 0
    state[(np.abs(np.abs(y) - 0.65) < 0.05)[:, None] & (x[None, :] < length)] = 1
    state[:, (x > -1.1) & (x < -1.0)] = 1
    return OccupancyMap.from_layout(state, (CORRIDOR[0] - 2.0, CORRIDOR[1] - 1.5))


@pytest.mark.parametrize("length, yaw", [(5.0, 0.0), (5.0, math.pi / 2), (1.2, -0.4)])
def test_frontier_goes_towards_the_nearest_frontier_at_most_max_step(length, yaw):
    stack = ReportingStack(pose=Pose2D(*CORRIDOR, yaw))
    stack.occupancy = corridor(length)
    rec = frontier_agent(stack).step()
    (a,) = stack.actions
    assert a.theta == pytest.approx(-yaw, abs=0.1)  # along the corridor (+x), from the heading
    assert a.r == pytest.approx(min(length, FrontierConfig.max_step), abs=0.1)
    assert rec.goal_point is None and rec.action == (a.r, a.theta)
    assert a.approach  # a target chosen on the map: the executor may drive a detour to it


def test_frontier_max_step_is_its_config():
    stack = ReportingStack(pose=Pose2D(*CORRIDOR, 0.0))
    stack.occupancy = corridor(5.0)
    frontier_agent(stack, max_step=0.9).step()
    assert stack.actions[0].r == pytest.approx(0.9)


def test_frontier_without_a_frontier_turns_a_quarter():
    stack = ReportingStack(pose=START)
    frontier_agent(stack).step()  # the fake stack's map is empty: no frontier
    assert stack.actions == [PolarAction(0.0, math.pi / 2)]


def test_frontier_heads_for_a_seen_goal_before_the_frontier_and_stops_at_it():
    stack = semantic_bed_stack(2.5)
    agent = frontier_agent(stack)
    rec = agent.step()
    (a,) = stack.actions
    gx, gy = rec.goal_point
    assert a.theta == pytest.approx(math.atan2(gy - START.y, gx - START.x), abs=0.05)
    stack.pose, stack.views = Pose2D(gx, gy - 0.6, math.pi / 2), semantic_bed_stack(0.6).views
    rec = agent.step()
    assert rec.stop and rec.stop_reason == StopReason.IN_SUCCESS_REGION and len(stack.actions) == 1


# -- the shared VLM detector -------------------------------------------------------------------
def test_the_vlm_detector_asks_goalvlm_on_the_first_view_scored_10_and_approaches():
    vlm = ScriptedVLM(predict=predict([[1, 10, 1, 10, 1, 1]]), goal_action=always({"action": 2, "reason": "bed"}))
    stack = ReportingStack(walls=[None, 3.0, None, 2.0, None, None], pose=Pose2D(0.0, 0.0, 0.0))
    agent = random_agent(stack, detector="vlm", vlm=vlm)
    rec = agent.step()
    assert rec.scores == [1.0, 10.0, 1.0, 10.0, 1.0, 1.0] and rec.goal_views == [1, 3]
    assert vlm.count("predict") == 1 and vlm.count("goal_action") == 1
    assert rec.goal_located_by == "marker" and rec.choice == 2
    gx, gy = rec.goal_point
    assert 2.9 < gy < 3.1  # on the wall 3 m along view 1 (90 deg), not view 3's at 2 m
    assert stack.actions[0].theta == pytest.approx(math.atan2(gy, gx), abs=0.05)


def test_the_vlm_detector_without_a_10_asks_no_goalvlm():
    vlm = ScriptedVLM(predict=predict([[1, 9, 1, 1, 1, 1]]), goal_action=always({"action": 1, "reason": "?"}))
    rec = random_agent(ReportingStack(), detector="vlm", vlm=vlm).step()
    assert vlm.count("goal_action") == 0 and rec.goal_views == [] and rec.goal_point is None


def test_the_vlm_detector_looks_at_a_near_target_and_drops_it_when_goalvlm_says_not_there():
    """Within the look distance of the target, GoalVLM is asked on the view facing it even
    when PredictVLM scores no view 10; its 0 drops the target."""
    vlm = ScriptedVLM(predict=predict([[1, 1, 1, 1, 1, 1]]), goal_action=always({"action": 0, "reason": "no bed"}))
    stack = ReportingStack(walls=[None, None, None, 3.0, None, None], pose=START)
    agent = random_agent(stack, detector="vlm", vlm=vlm)
    agent.goals.add((START.x, START.y - 1.5), 0, seen_from=(START.x, START.y - 0.5))  # at 270 deg: view 4
    agent.step()
    (req,) = [r for r in vlm.requests if r.task == "goal_action"]
    assert req.images[0].rgb.shape == stack.views[4].rgb.shape
    assert agent.goals.clusters == [] and agent.goal_point is None


def test_the_vlm_detector_adds_a_sighting_of_the_facing_view():
    stack = ReportingStack(walls=[None, 1.5, None, None, None, None], pose=START)
    view = stack.views[1]
    proposer = random_agent(stack).proposer
    cands = proposer.propose_goal(compute_navigability(view, RandomConfig().navigability), view, START)
    ahead = min(cands, key=lambda c: abs(c.theta - math.pi / 2)).number  # the marker straight at it
    vlm = ScriptedVLM(predict=predict([[1, 1, 1, 1, 1, 1]]), goal_action=always({"action": ahead, "reason": "bed"}))
    agent = random_agent(stack, detector="vlm", vlm=vlm)
    t = agent.goals.add((START.x, START.y + 1.5), 0, seen_from=(START.x, START.y))
    rec = agent.step()
    assert vlm.count("goal_action") == 1 and rec.goal_located_by == "marker" and rec.choice == ahead
    assert agent.goals.clusters == [t] and len(t.points) == 2


# -- VLMnav ------------------------------------------------------------------------------------
def vlmnav(stack, vlm, wall: float | None = None, **cfg):
    """VLMnav on `stack`, its robot's forward view open floor, or a wall `wall` metres ahead;
    the semantic detector by default (no goal in these views: the marker choice is what is
    tested here; tests/test_vlmnav.py has the shared detector on the forward view)."""
    forward = make_view(SPEC, 0.0, **({} if wall is None else {"boxes": (wall_box(0.0, wall),)}))
    stack.robot = SimpleNamespace(capture=lambda yaw=0.0: forward)
    a = VLMnavAgent(VLMnavConfig(**{"detector": "semantic", **cfg}), VLMClient(vlm))
    a.reset("bed", stack)
    return a


def test_vlmnav_stops_on_the_stop_vote_without_moving():
    vlm = ScriptedVLM(stop=always({"stop": True, "reason": "the bed is here"}), explore_action=always({"action": 1}))
    stack = FakeStack()
    rec = vlmnav(stack, vlm, stop_vote=True).step()
    assert rec.stop and rec.stop_reason == StopReason.STOP_VLM and stack.actions == []
    assert vlm.count("explore_action") == 0
    (req,) = vlm.requests
    assert len(req.images) == 1 and req.images[0].caption == "forward"


@pytest.mark.parametrize("choice", [1, 2])
def test_vlmnav_executes_the_chosen_marker_of_the_forward_view(choice):
    vlm = ScriptedVLM(stop=always({"stop": False, "reason": "no"}),
                      explore_action=always({"action": choice, "reason": "that way"}))
    stack = FakeStack()
    agent = vlmnav(stack, vlm)
    rec = agent.step()
    assert rec.choice == choice and not rec.stop
    (req,) = [r for r in vlm.requests if r.task == "explore_action"]
    markers = req.images[0].markers
    assert [m.number for m in markers] == list(range(1, len(markers) + 1))  # no 0 before the cooldown
    (a,) = stack.actions
    assert in_view(a, 0.0) and a.r > ProposerConfig.min_length
    view = stack.robot.capture(0.0)
    cands = agent.proposer.propose_exploration(compute_navigability(view, agent.config.navigability), view,
                                               stack.pose, explored=stack.occupancy)
    c = next(c for c in cands if c.number == choice)
    assert (a.r, a.theta) == (c.r, c.theta)
    assert rec.execution is not None and not agent.stack.occupancy.state.size == 0  # the view was mapped


def test_vlmnav_falls_back_to_a_short_forward_move_and_turns_around_on_0():
    vlm = ScriptedVLM(stop=always({"stop": False}), explore_action=always("I cannot tell"))
    stack = FakeStack()
    rec = vlmnav(stack, vlm).step()
    assert stack.actions == [PolarAction(VLMnavConfig.fallback_move, 0.0)] and rec.choice == -1
    vlm = ScriptedVLM(stop=always({"stop": False}), explore_action=lambda _r, k: {"action": 0 if k == 3 else 1})
    stack = FakeStack()
    agent = vlmnav(stack, vlm)
    for _ in range(4):
        agent.step()
    zeros = [any(m.number == 0 for m in r.images[0].markers) for r in vlm.requests if r.task == "explore_action"]
    assert zeros == [False, False, False, True]  # offered after the cooldown (3 steps)
    assert stack.actions[-1] == PolarAction(0.0, math.pi) and agent.since_turnaround == 0
    agent.step()
    assert agent.since_turnaround == 1 and stack.actions[-1] != PolarAction(0.0, math.pi)


def test_vlmnav_turns_around_unasked_when_nothing_is_ahead():
    vlm = ScriptedVLM(stop=always({"stop": False}), explore_action=always({"action": 1}))
    stack = FakeStack()
    agent = vlmnav(stack, vlm, wall=0.3)
    agent.since_turnaround = 2
    agent.step()
    assert stack.actions == [PolarAction(0.0, math.pi)] and vlm.count("explore_action") == 0
    assert agent.since_turnaround == 0


def test_vlmnav_asks_about_the_goal_by_name():
    vlm = ScriptedVLM(stop=always({"stop": False}), explore_action=always({"action": 1}))
    vlmnav(FakeStack(), vlm, stop_vote=True).step()
    assert {r.task for r in vlm.requests} == {"stop", "explore_action"}
    for r in vlm.requests:
        assert GOAL_NAMES["bed"] in r.prompt


# -- each agent uses its own config -------------------------------------------------------------
def no_floor():
    """A navigability config under which no pixel is floor (no move is ever offered)."""
    from wmnav_plan.perception.navigability import NavigabilityConfig

    return NavigabilityConfig(floor_tolerance=0.0)


def test_the_random_agent_uses_its_proposer_navigability_and_detector_configs():
    stack = FakeStack()
    random_agent(stack, proposer=ProposerConfig(max_length=1.2)).step()
    assert 0.75 < stack.actions[0].r <= 1.2  # (1.7 by default on open floor)
    stack = FakeStack()
    random_agent(stack, navigability=no_floor()).step()
    assert stack.actions == [PolarAction(0.0, math.pi)]  # nothing is floor: no candidate anywhere
    from wmnav_plan.policy.detect import DetectorConfig

    stack = semantic_bed_stack(2.5)
    rec = random_agent(stack, semantic=DetectorConfig(min_pixels=100_000)).step()
    assert rec.goal_views == [] and rec.goal_point is None


def test_the_frontier_agent_uses_its_goal_and_detector_configs():
    from wmnav_plan.policy.detect import DetectorConfig

    stack = semantic_bed_stack(2.5)
    agent = frontier_agent(stack, semantic=DetectorConfig(min_pixels=100_000))
    assert agent.step().goal_views == []
    stack = semantic_bed_stack(2.5)
    agent = frontier_agent(stack, goal=GoalMemoryConfig(max_failed_approaches=1))
    agent.step()
    agent.step()  # no progress (the fake robot does not move): one failure is the limit
    assert agent.goals.given_up and agent.goals.clusters == []


def test_a_baseline_counts_its_steps_and_times_its_moves():
    import time

    agent = random_agent(FakeStack())
    t0 = time.perf_counter()
    recs = [agent.step() for _ in range(3)]
    outer = time.perf_counter() - t0
    assert [r.step for r in recs] == [0, 1, 2]
    assert all(0.0 <= r.timing["execute"] <= outer for r in recs)


def test_a_sighting_is_placed_with_its_range_and_step():
    stack = semantic_bed_stack(2.5)
    agent = random_agent(stack)
    agent.step()
    agent.step()
    t = agent.goals.target
    assert t.best_range == pytest.approx(math.dist(t.point, (START.x, START.y)), abs=0.2)  # seen from 2.5 m, not 1 m
    assert t.last_step == 2 and len(t.points) == 2  # the second step's sighting (steps count from 1 here)


@pytest.mark.parametrize("detector", ["semantic", "vlm"])
def test_a_look_that_misses_the_target_drops_only_what_lies_in_that_view(detector):
    """Near the target (off both axes of the robot), the view facing it sees no goal: the
    target goes; a cluster 75 degrees off that view's heading, and (vlm) one beyond the depth
    limit plus merge_radius, stay; one in the view within that range goes too."""
    vlm = ScriptedVLM(predict=predict([[1, 1, 1, 1, 1, 1]]), goal_action=always({"action": 0, "reason": "none"}))
    stack = ReportingStack(walls=[None, None, None, None, 4.0, None], pose=START)
    agent = random_agent(stack, detector=detector, vlm=vlm if detector == "vlm" else None)
    face = math.radians(270)  # view 4
    d = 1.5

    def at(r, off_deg):
        a = face + math.radians(off_deg)
        return START.x + r * math.cos(a), START.y + r * math.sin(a)

    target = agent.goals.add(at(d, 10.0), 0, seen_from=at(d - 1.0, 10.0))
    beside = agent.goals.add(at(2.0, 75.0), 0, seen_from=(START.x, START.y))
    far_in = agent.goals.add(at(5.5, -10.0), 0, seen_from=(START.x, START.y))
    beyond = agent.goals.add(at(6.6, -10.0), 0, seen_from=(START.x, START.y))
    assert agent.goals.target is target
    agent.step()
    kept = agent.goals.clusters
    assert target not in kept and beside in kept
    if detector == "vlm":
        assert far_in not in kept and beyond in kept


def test_the_vlm_detector_shows_predictvlm_the_mosaic():
    from wmnav_plan.policy.wmnav import MOSAIC_WIDTH

    vlm = ScriptedVLM(predict=predict([[1, 1, 1, 1, 1, 1]]))
    random_agent(ReportingStack(), detector="vlm", vlm=vlm).step()
    (req,) = vlm.requests
    assert len(req.images) == 1 and req.images[0].rgb.shape[1] == MOSAIC_WIDTH


def test_vlmnav_shows_the_forward_view_with_its_labels_and_the_markers_drawn():
    calls = []
    vlm = ScriptedVLM(stop=always({"stop": False}), explore_action=always({"action": 1}))
    stack = ReportingStack()
    agent = vlmnav(stack, vlm, stop_vote=True)
    forward = stack.robot.capture(0.0)
    forward = type(forward)(np.full_like(forward.rgb, 90), forward.depth, forward.yaw_offset, forward.spec,
                            semantic=np.ones(forward.depth.shape, np.int32),
                            labels={1: SemanticLabel("structure", "floor", "floor|0")})
    stack.robot = SimpleNamespace(capture=lambda yaw: calls.append(yaw) or forward)
    agent.step()
    assert calls == [0.0]
    stop, act = vlm.requests
    for req in (stop, act):
        (img,) = req.images
        assert img.semantic is forward.semantic and img.labels == forward.labels
    assert np.array_equal(stop.images[0].rgb, forward.rgb) and stop.images[0].markers == ()
    assert not np.array_equal(act.images[0].rgb, forward.rgb) and act.images[0].markers  # markers drawn on it
    assert act.images[0].caption == "action markers" and stop.images[0].caption == "forward"
    assert agent.config.proposer == VLMnavConfig().proposer and agent.goal_config == GoalMemoryConfig()


def test_vlmnav_uses_its_proposer_and_navigability_configs():
    from dataclasses import replace

    vlm = ScriptedVLM(stop=always({"stop": False}), explore_action=always({"action": 1}))
    stack = FakeStack()
    stack.robot = SimpleNamespace(capture=lambda yaw=0.0: make_view(SPEC, 0.0))
    agent = VLMnavAgent(VLMnavConfig(proposer=ProposerConfig(max_length=1.2), detector="semantic"), VLMClient(vlm))
    agent.reset("bed", stack)
    agent.step()
    assert 0.75 < stack.actions[0].r <= 1.2  # (1.7 by default on open floor)
    stack = FakeStack()
    stack.robot = SimpleNamespace(capture=lambda yaw=0.0: make_view(SPEC, 0.0))
    agent = VLMnavAgent(replace(VLMnavConfig(detector="semantic"), navigability=no_floor()), VLMClient(vlm))
    agent.reset("bed", stack)
    agent.step()
    assert stack.actions == [PolarAction(0.0, math.pi)] and vlm.count("explore_action") == 1  # (the first agent's)
