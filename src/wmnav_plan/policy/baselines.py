"""Baselines on the same robot, stack and execution layer as WMNav.

- `RandomAgent`: a random exploration candidate of a random panorama view each step.
- `FrontierAgent`: classic frontier exploration: go to the nearest frontier of the occupancy
  map (by path over known free cells).
- Both stop with a VLM-free goal detector (policy.detect: goal pixels of the semantic camera
  located with depth): head for the detected goal, stop within d_thres of it.
- `VLMnavAgent` (VLMnav-style): a single forward view, the one-stage proposer's markers,
  the VLM picks one (0 = turn around), and a VLM stop vote each step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from wmnav_plan.control.drive import PolarAction
from wmnav_plan.interfaces import VLMImage, wrap_angle
from wmnav_plan.perception.navigability import NavigabilityConfig, compute_navigability
from wmnav_plan.vocabulary import GOAL_NAMES
from wmnav_plan.vlm.client import VLMClient
from wmnav_plan.vlm.parsing import FALLBACK_MOVE

from .detect import DetectorConfig, locate_goal
from .frontier import nearest_frontier
from .markers import draw_markers
from .proposer import ActionProposer, ProposerConfig
from .records import StepRecord, StopReason, summarise_execution
from .stack import NavStack


class _Base:
    """Shared episode state and the detector-driven goal approach."""

    name = "base"
    d_thres = 1.0

    def reset(self, goal_category: str, stack: NavStack) -> None:
        if goal_category not in GOAL_NAMES:
            raise ValueError(f"unknown goal category {goal_category!r}; known: {', '.join(GOAL_NAMES)}")
        self.goal, self.stack, self.k = goal_category, stack, 0
        self.goal_point: tuple[float, float] | None = None

    def _begin(self) -> StepRecord:
        rec = StepRecord(self.k)
        self.k += 1
        p = self.stack.pose
        rec.pose_est = (p.x, p.y, p.yaw)
        return rec

    def _execute(self, rec: StepRecord, action: PolarAction) -> StepRecord:
        t = time.perf_counter()
        rec.action = (action.r, action.theta)
        rec.execution = summarise_execution(self.stack.execute(action))
        rec.timing["execute"] = time.perf_counter() - t
        return rec

    def _towards_detection(self, rec: StepRecord, pano, detector: DetectorConfig) -> PolarAction | None:
        """Stop at / head for a detected goal; None when nothing is detected."""
        pose = self.stack.pose
        g = locate_goal(pano, pose, self.goal, detector)
        if g is not None:
            self.goal_point = g
        if self.goal_point is None:
            return None
        g = self.goal_point
        rec.stage, rec.goal_flag, rec.goal_point = "goal", True, g
        d = math.hypot(g[0] - pose.x, g[1] - pose.y)
        if d <= self.d_thres:
            rec.stop, rec.stop_reason = True, StopReason.WITHIN_D_THRES
            return None
        return PolarAction(d, wrap_angle(math.atan2(g[1] - pose.y, g[0] - pose.x) - pose.yaw))


@dataclass
class RandomConfig:
    seed: int = 0
    """Seed of the agent's own choices."""
    d_thres: float = 1.0
    """Stop this close to a detected goal, metres."""
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    proposer: ProposerConfig = field(default_factory=ProposerConfig)
    navigability: NavigabilityConfig = field(default_factory=NavigabilityConfig)


class RandomAgent(_Base):
    name = "random"

    def __init__(self, config: RandomConfig | None = None) -> None:
        self.config = config or RandomConfig()
        self.d_thres = self.config.d_thres
        self.proposer = ActionProposer(self.config.proposer)

    def reset(self, goal_category: str, stack: NavStack) -> None:
        super().reset(goal_category, stack)
        self.rng = np.random.default_rng(self.config.seed)

    def step(self) -> StepRecord:
        rec = self._begin()
        pano = self.stack.observe()
        action = self._towards_detection(rec, pano, self.config.detector)
        if rec.stop:
            return rec
        if action is None:
            pose = self.stack.pose
            order = self.rng.permutation(len(pano.views))
            for i in order:
                nav = compute_navigability(pano.views[i], self.config.navigability)
                cands = [c for c in self.proposer.propose_exploration(nav, pano.views[i], pose)
                         if not c.is_turn_around]
                if cands:
                    c = cands[int(self.rng.integers(len(cands)))]
                    rec.direction, rec.choice = int(i), c.number
                    action = PolarAction(c.r, c.theta)
                    break
            else:
                action = PolarAction(0.0, math.pi)
        return self._execute(rec, action)


@dataclass
class FrontierConfig:
    d_thres: float = 1.0
    """Stop this close to a detected goal, metres."""
    max_step: float = 4.0
    """Longest move towards a frontier per decision, metres (the map is refreshed after it)."""
    detector: DetectorConfig = field(default_factory=DetectorConfig)


class FrontierAgent(_Base):
    name = "frontier"

    def __init__(self, config: FrontierConfig | None = None) -> None:
        self.config = config or FrontierConfig()
        self.d_thres = self.config.d_thres

    def step(self) -> StepRecord:
        rec = self._begin()
        pano = self.stack.observe()
        action = self._towards_detection(rec, pano, self.config.detector)
        if rec.stop:
            return rec
        if action is None:
            pose = self.stack.pose
            f = nearest_frontier(self.stack.occupancy, pose.x, pose.y)
            if f is None:
                action = PolarAction(0.0, math.pi / 2)
            else:
                d = math.hypot(f[0] - pose.x, f[1] - pose.y)
                rec.goal_point = None
                action = PolarAction(min(d, self.config.max_step),
                                     wrap_angle(math.atan2(f[1] - pose.y, f[0] - pose.x) - pose.yaw))
        return self._execute(rec, action)


@dataclass
class VLMnavConfig:
    proposer: ProposerConfig = field(default_factory=ProposerConfig)
    navigability: NavigabilityConfig = field(default_factory=NavigabilityConfig)
    fallback_move: float = 0.2
    """Forward move when the action reply cannot be parsed, metres."""


class VLMnavAgent(_Base):
    """VLMnav-style: forward view only, one-stage proposer, VLM action choice and stop vote."""

    name = "vlmnav"

    def __init__(self, config: VLMnavConfig, vlm: VLMClient) -> None:
        self.config = config
        self.vlm = vlm
        self.proposer = ActionProposer(config.proposer)

    def reset(self, goal_category: str, stack: NavStack) -> None:
        super().reset(goal_category, stack)
        self.since_turnaround = 0

    def step(self) -> StepRecord:
        rec = self._begin()
        view = self.stack.robot.capture(0.0)
        pose = self.stack.pose
        self.stack.occupancy.integrate(view, pose)
        img = VLMImage(view.rgb, view.semantic, view.labels, (), "forward")
        stop = self.vlm.ask(rec, "stop", "stop", [img], goal=self.goal, subtask=GOAL_NAMES[self.goal])
        if stop.stop:
            rec.stop, rec.stop_reason = True, StopReason.STOP_VLM
            return rec
        nav = compute_navigability(view, self.config.navigability)
        cands = self.proposer.propose_exploration(nav, view, pose, explored=self.stack.occupancy,
                                                  steps_since_turnaround=self.since_turnaround)
        real = [c for c in cands if not c.is_turn_around]
        self.since_turnaround += 1
        if not real:
            self.since_turnaround = 0
            return self._execute(rec, PolarAction(0.0, math.pi))
        rgb, markers = draw_markers(view.rgb, cands, turn_around=len(real) < len(cands))
        act = self.vlm.ask(rec, "explore_action", "explore_action",
                           [VLMImage(rgb, view.semantic, view.labels, markers, "action markers")],
                           n_markers=len(real), goal=self.goal, subtask=GOAL_NAMES[self.goal])
        rec.choice = act.action
        if act.action == FALLBACK_MOVE:
            action = PolarAction(self.config.fallback_move, 0.0)
        elif act.action == 0:
            self.since_turnaround = 0
            action = PolarAction(0.0, math.pi)
        else:
            c = next(c for c in real if c.number == act.action)
            action = PolarAction(c.r, c.theta)
        return self._execute(rec, action)
