"""The VLMnav-style baseline's decisions on a synthetic forward view with a scripted VLM (no
simulator): the shared VLM detector (GoalVLM on its one view each step), the shared stop rule,
dropping a target the VLM does not confirm, and VLMnav's own stop vote as the option."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from test_navigability import make_view
from test_wmnav_agent import SPEC, FakeStack, ScriptedVLM, always, central_marker, explore_first, wall_box

from wmnav_plan.interfaces import Pose2D
from wmnav_plan.policy.baselines import VLMnavAgent, VLMnavConfig
from wmnav_plan.policy.presets import build_agent


class ForwardStack(FakeStack):
    """FakeStack with a robot whose forward capture is a wall `wall` metres ahead (None: open
    floor), in the robot's frame wherever the pose is."""

    def __init__(self, wall: float | None = 3.0, **kw) -> None:
        super().__init__(**kw)
        self.robot = self
        self.wall = wall

    def capture(self, yaw_offset: float, scale: int = 1):
        assert yaw_offset == 0.0 and scale == 1  # VLMnav looks ahead only, at full size
        return make_view(SPEC, 0.0, **({} if self.wall is None else {"boxes": (wall_box(0.0, self.wall),)}))


def vlmnav(vlm, stack, **over) -> VLMnavAgent:
    agent = build_agent("vlmnav", vlm)
    if over:
        agent = VLMnavAgent(replace(agent.config, **over), agent.vlm)
    agent.reset("bed", stack)
    return agent


def test_build_agent_gives_vlmnav_the_comparisons_detector():
    vlm = ScriptedVLM()
    assert build_agent("vlmnav", vlm).config.detector == "vlm"
    assert build_agent("vlmnav", vlm, detector="semantic").config.detector == "semantic"
    assert not build_agent("vlmnav", vlm).config.stop_vote
    with pytest.raises(ValueError, match="needs a VLM"):
        VLMnavAgent(VLMnavConfig(), None)


def test_goal_seen_ahead_is_located_approached_and_stopped_at_inside_the_region():
    vlm = ScriptedVLM(goal_action=central_marker, explore_action=explore_first)
    stack = ForwardStack(wall=3.0)
    agent = vlmnav(vlm, stack)
    rec = agent.step()  # GoalVLM on the forward view: the bed at the wall 3 m ahead
    assert rec.stage == "goal" and rec.goal_flag and not rec.stop
    gx, gy = rec.goal_point
    assert gx == pytest.approx(3.0, abs=0.1) and abs(gy) < 0.2
    a = stack.actions[-1]  # seen only from afar: to the standoff distance, straight ahead
    assert a.r == pytest.approx(math.hypot(gx, gy) - agent.config.goal.standoff, abs=1e-6)
    assert abs(a.theta) < 0.1
    assert vlm.count("explore_action") == 0 and vlm.count("stop") == 0
    stack.pose, stack.wall = Pose2D(gx - 1.2, gy, 0.0), 1.2  # arrived 1.2 m short: look again
    rec = agent.step()
    assert not rec.stop and vlm.count("goal_action") == 2
    stack.pose, stack.wall = Pose2D(gx - 0.6, gy, 0.0), 0.6  # 0.6 m short: inside the region
    rec = agent.step()
    assert rec.stop and rec.stop_reason == "in_success_region"
    assert vlm.count("stop") == 0 and vlm.count("explore_action") == 0


def test_no_goal_in_view_explores_with_the_vlms_marker():
    vlm = ScriptedVLM(goal_action=always({"action": 0, "reason": "no bed"}), explore_action=explore_first)
    stack = ForwardStack(wall=None)
    agent = vlmnav(vlm, stack)
    rec = agent.step()
    assert rec.stage == "explore" and not rec.stop and rec.choice == 1
    assert vlm.count("goal_action") == 1 and vlm.count("explore_action") == 1
    assert agent.goals.clusters == []


def test_a_near_target_the_vlm_does_not_confirm_is_dropped_a_far_one_is_kept():
    def goal(req, k):
        return central_marker(req, k) if k == 0 else {"action": 0, "reason": "no bed here"}
    vlm = ScriptedVLM(goal_action=goal, explore_action=explore_first)
    stack = ForwardStack(wall=3.0)
    agent = vlmnav(vlm, stack)
    agent.step()
    assert len(agent.goals.clusters) == 1
    agent.step()  # "not there" from 3 m (beyond look_distance): the far target is kept
    assert len(agent.goals.clusters) == 1 and agent.goals.dropped == 0
    gx, gy = agent.goals.target.point
    stack.pose, stack.wall = Pose2D(gx - 1.3, gy, 0.0), 1.3  # near, looking at it: dropped
    rec = agent.step()
    assert agent.goals.clusters == [] and agent.goals.dropped == 1
    assert rec.stage == "explore" and not rec.stop
    a = stack.actions[-1]  # explores: the wall 1.3 m ahead leaves no marker, so it turns around
    assert a.r == 0.0 and a.theta == pytest.approx(math.pi)


def test_the_stop_vote_option_is_vlmnavs_own_rule():
    vlm = ScriptedVLM(stop=lambda _r, k: {"stop": k >= 1, "reason": "script"}, explore_action=explore_first)
    stack = ForwardStack(wall=None)
    agent = vlmnav(vlm, stack, stop_vote=True)
    rec = agent.step()
    assert not rec.stop and vlm.count("stop") == 1 and vlm.count("explore_action") == 1
    rec = agent.step()
    assert rec.stop and rec.stop_reason == "stop_vlm"
    assert vlm.count("goal_action") == 0 and len(stack.actions) == 1
