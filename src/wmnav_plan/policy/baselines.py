"""Baselines on the same robot, stack and execution layer as WMNav.

- `RandomAgent`: a random exploration candidate of a random panorama view each step, among
  the moves the executor can plan to (as WMNav's).
- `FrontierAgent`: classic frontier exploration: go to the nearest frontier of the occupancy
  map (by path over known free cells).
- Both notice and locate the goal with the detector shared by every agent of a comparison
  (policy.detect): "vlm" - PredictVLM on the panorama mosaic each step, and GoalVLM's
  dense-ray marker on a view it scores 10, exactly the reading WMNav uses; "semantic" - the
  simulator's perfect camera detector. Sightings go into per-instance goal clusters and the
  robot approaches the target until it is inside the success region (policy.goal_memory),
  the same stop rule as WMNav. Moves are capped at the proposer's max_length (1.7 m, WMNav's),
  the same for every agent.
- `VLMnavAgent` (VLMnav-style): a single forward view, the one-stage proposer's markers,
  the VLM picks one (0 = turn around); the goal noticed on that view by the shared detector
  and stopped at by the same rule (VLMnav's own stop vote each step is an option).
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

from .detect import DETECTORS, DetectorConfig, locate_in_view, semantic_views, sighting_blind_range, vlm_locate
from .markers import draw_markers
from .goal_memory import GoalMemory, GoalMemoryConfig, approach_move, facing_view, in_success_region, in_view
from .proposer import ActionProposer, ProposerConfig
from .records import StepRecord, StopReason, summarise_execution
from .stack import NavStack
from .wmnav import MOSAIC_WIDTH, mosaic_image


class _Base:
    """Shared episode state and the goal detection / approach of the baselines."""

    name = "base"

    def __init__(self, detector: str, goal: GoalMemoryConfig, semantic: DetectorConfig,
                 vlm: VLMClient | None, proposer: ActionProposer, navigability: NavigabilityConfig) -> None:
        if detector not in DETECTORS:
            raise ValueError(f"detector must be one of {DETECTORS}, got {detector!r}")
        if detector == "vlm" and vlm is None:
            raise ValueError(f"the {self.name} agent with the vlm detector needs a VLM")
        self.detector, self.goal_config, self.semantic, self.vlm = detector, goal, semantic, vlm
        self.proposer, self.navigability = proposer, navigability

    def reset(self, goal_category: str, stack: NavStack) -> None:
        if goal_category not in GOAL_NAMES:
            raise ValueError(f"unknown goal category {goal_category!r}; known: {', '.join(GOAL_NAMES)}")
        self.goal, self.stack, self.k = goal_category, stack, 0
        self.goals = GoalMemory(self.goal_config)
        self.approaching: tuple[int, float] | None = None
        """(cluster id, distance at the start) of the last move's approach."""

    @property
    def goal_point(self) -> tuple[float, float] | None:
        t = self.goals.target
        return None if t is None else t.point

    def _begin(self) -> StepRecord:
        rec = StepRecord(self.k)
        self.k += 1
        p = self.stack.pose
        rec.pose_est = (p.x, p.y, p.yaw)
        return rec

    def _execute(self, rec: StepRecord, action: PolarAction) -> StepRecord:
        t = time.perf_counter()
        rec.action = (action.r, action.theta)
        rec.goal_clusters = self.goals.summary()
        rec.execution = summarise_execution(self.stack.execute(action))
        rec.timing["execute"] = time.perf_counter() - t
        return rec

    def _towards_detection(self, rec: StepRecord, pano) -> PolarAction | None:
        """Detect the goal (the shared detector); stop inside the success region of the
        target cluster on a fresh sighting, or head for the target; None when there is none.
        Near the target (GoalMemory.look_distance) the view facing it is the one looked at."""
        pose = self.stack.pose
        self._end_approach(pose)
        target = self.goals.target
        facing = None
        if target is not None and math.hypot(target.point[0] - pose.x, target.point[1] - pose.y) <= self.goals.look_distance(target):
            facing = facing_view([v.yaw_offset for v in pano.views], pose, target.point)
        if self.detector == "semantic":
            located = semantic_views(pano, pose, self.goal, self.semantic)
            rec.goal_views = sorted(located)
            for xy in located.values():
                self.goals.add(xy, self.k, seen_from=(pose.x, pose.y))
            if facing is not None and facing not in located and not self.goals.near_blind(pose):
                v = pano.views[facing]
                self.goals.reject_in_view(pose, v.yaw_offset, 0.5 * math.radians(v.spec.hfov_deg),
                                          self.semantic.max_range)
        else:
            self._vlm_detect(rec, pano, pose, facing)
        return self._approach_target(rec, pose)

    def _end_approach(self, pose) -> None:
        """Book the last move's approach (GoalMemory.approach_ended)."""
        if self.approaching is not None:
            self.goals.approach_ended(*self.approaching, pose, self.stack.occupancy)
        self.approaching = None

    def _approach_target(self, rec: StepRecord, pose) -> PolarAction | None:
        """After detection: stop inside the success region of the target, or the move
        towards it; None without a target."""
        target = self.goals.target
        if target is None:
            return None
        rec.stage, rec.goal_flag, rec.goal_point = "goal", True, target.point
        if in_success_region(self.goals, pose, self.stack.occupancy):
            rec.stop, rec.stop_reason = True, StopReason.IN_SUCCESS_REGION
            return None
        r, theta, d = approach_move(self.goals, pose, self.stack.occupancy)
        self.approaching = (target.id, d)
        return PolarAction(r, theta, approach=True)

    def _locate_in(self, rec: StepRecord, view, pose, reject: bool) -> None:
        """GoalVLM on one view (`vlm_locate`): a located point joins the goal clusters; a reply
        of "not really there" drops the clusters in the view when `reject` (the view was
        looked at for a target) and the robot is not too close to see the floor before it."""
        nav = compute_navigability(view, self.navigability)
        look = vlm_locate(self.vlm, rec, self.proposer, view, nav, pose, self.goal)
        if look.rejects and reject and not self.goals.near_blind(pose):
            self.goals.reject_in_view(pose, view.yaw_offset, 0.5 * math.radians(view.spec.hfov_deg),
                                      view.spec.max_depth + self.goal_config.merge_radius)
        elif look.point is not None:
            self.goals.add(look.point, self.k, seen_from=(pose.x, pose.y), blind_range=sighting_blind_range(rec, view),
                           span=look.span)

    def _vlm_detect(self, rec: StepRecord, pano, pose, facing: int | None) -> None:
        """PredictVLM on the mosaic; GoalVLM on the view facing a near target (`facing`), else
        on the first view PredictVLM scores 10."""
        pred = self.vlm.ask(rec, "predict", "predict", [mosaic_image(pano, MOSAIC_WIDTH)], goal=self.goal)
        angles = sorted(pred.scores)
        scores = [float(pred.scores[a]) for a in angles]
        rec.scores = scores
        rec.goal_views = [i for i, s in enumerate(scores) if s >= 10]
        i = facing if facing is not None else (rec.goal_views[0] if rec.goal_views else None)
        if i is not None:
            self._locate_in(rec, pano.views[i], pose, reject=True)


@dataclass(frozen=True)
class RandomConfig:
    seed: int = 0
    """Seed of the agent's own choices."""
    detector: str = "vlm"
    """The shared goal detector: "vlm" or "semantic" (policy.detect)."""
    goal: GoalMemoryConfig = field(default_factory=GoalMemoryConfig)
    """Goal clusters and the stop rule (as WMNav's)."""
    semantic: DetectorConfig = field(default_factory=DetectorConfig)
    """Thresholds of the semantic detector."""
    proposer: ProposerConfig = field(default_factory=ProposerConfig)
    navigability: NavigabilityConfig = field(default_factory=NavigabilityConfig)


class RandomAgent(_Base):
    name = "random"

    def __init__(self, config: RandomConfig | None = None, vlm: VLMClient | None = None) -> None:
        self.config = c = config or RandomConfig()
        super().__init__(c.detector, c.goal, c.semantic, vlm, ActionProposer(c.proposer), c.navigability)

    def reset(self, goal_category: str, stack: NavStack) -> None:
        super().reset(goal_category, stack)
        self.rng = np.random.default_rng(self.config.seed)

    def step(self) -> StepRecord:
        rec = self._begin()
        pano = self.stack.observe()
        action = self._towards_detection(rec, pano)
        if rec.stop:
            return rec
        if action is None:
            pose = self.stack.pose
            order = self.rng.permutation(len(pano.views))
            for i in order:
                nav = compute_navigability(pano.views[i], self.config.navigability)
                cands = [c for c in self.proposer.propose_exploration(nav, pano.views[i], pose)
                         if not c.is_turn_around]
                if cands:  # only moves the executor can plan to (as WMNav's: NavStack.reachable)
                    cands = [c for c, ok in zip(cands, self.stack.reachable(
                        np.array([c.endpoint(pose) for c in cands]))) if ok]
                if cands:
                    c = cands[int(self.rng.integers(len(cands)))]
                    rec.direction, rec.choice = int(i), c.number
                    action = PolarAction(c.r, c.theta)
                    break
            else:
                action = PolarAction(0.0, math.pi)
        return self._execute(rec, action)


@dataclass(frozen=True)
class FrontierConfig:
    max_step: float = ProposerConfig.max_length
    """Longest move towards a frontier per decision, metres (the same cap as every agent's
    exploration moves: the proposer's max_length, WMNav's 1.7 m)."""
    detector: str = "vlm"
    """The shared goal detector: "vlm" or "semantic" (policy.detect)."""
    goal: GoalMemoryConfig = field(default_factory=GoalMemoryConfig)
    """Goal clusters and the stop rule (as WMNav's)."""
    semantic: DetectorConfig = field(default_factory=DetectorConfig)
    """Thresholds of the semantic detector."""
    proposer: ProposerConfig = field(default_factory=ProposerConfig)
    """Only for the vlm detector's goal-stage markers."""
    navigability: NavigabilityConfig = field(default_factory=NavigabilityConfig)


class FrontierAgent(_Base):
    name = "frontier"

    def __init__(self, config: FrontierConfig | None = None, vlm: VLMClient | None = None) -> None:
        self.config = c = config or FrontierConfig()
        super().__init__(c.detector, c.goal, c.semantic, vlm, ActionProposer(c.proposer), c.navigability)

    def step(self) -> StepRecord:
        rec = self._begin()
        pano = self.stack.observe()
        action = self._towards_detection(rec, pano)
        if rec.stop:
            return rec
        if action is None:
            pose = self.stack.pose
            f = self.stack.nearest_frontier()
            if f is None:
                action = PolarAction(0.0, math.pi / 2)
            else:
                d = math.hypot(f[0] - pose.x, f[1] - pose.y)
                rec.goal_point = None
                action = PolarAction(min(d, self.config.max_step),  # a map target: detours allowed
                                     wrap_angle(math.atan2(f[1] - pose.y, f[0] - pose.x) - pose.yaw), approach=True)
        return self._execute(rec, action)


@dataclass(frozen=True)
class VLMnavConfig:
    proposer: ProposerConfig = field(default_factory=ProposerConfig)
    navigability: NavigabilityConfig = field(default_factory=NavigabilityConfig)
    fallback_move: float = 0.2
    """Forward move when the action reply cannot be parsed, metres."""
    detector: str = "vlm"
    """The shared goal detector, on the forward view: "vlm" - GoalVLM's dense-ray marker (the
    reading WMNav and the other baselines use once PredictVLM scores a direction 10; VLMnav
    has one view, so GoalVLM is asked on it each step, and its "not really there" drops a
    target only when the robot looks at it from near), or "semantic" (policy.detect)."""
    goal: GoalMemoryConfig = field(default_factory=GoalMemoryConfig)
    """Goal clusters and the stop rule (as every agent's)."""
    semantic: DetectorConfig = field(default_factory=DetectorConfig)
    """Thresholds of the semantic detector."""
    stop_vote: bool = False
    """VLMnav's own rule instead of the shared detector: the VLM votes each step whether to
    stop here (prompts/stop.txt) and the episode ends on a yes. Off in comparisons: it
    measures the stop prompt as much as exploration."""


class VLMnavAgent(_Base):
    """VLMnav-style: forward view only, one-stage proposer, VLM action choice; the goal seen,
    located and stopped at with the shared detector and stop rule (or VLMnav's own stop
    vote: VLMnavConfig.stop_vote)."""

    name = "vlmnav"

    def __init__(self, config: VLMnavConfig, vlm: VLMClient) -> None:
        self.config = c = config
        super().__init__(c.detector, c.goal, c.semantic, vlm, ActionProposer(c.proposer), c.navigability)
        if vlm is None:
            raise ValueError("the vlmnav agent needs a VLM (it picks its moves)")

    def reset(self, goal_category: str, stack: NavStack) -> None:
        super().reset(goal_category, stack)
        self.since_turnaround = 0

    def step(self) -> StepRecord:
        rec = self._begin()
        view = self.stack.robot.capture(0.0)
        pose = self.stack.pose
        self.stack.occupancy.integrate(view, pose)
        if self.config.stop_vote:
            stop = self.vlm.ask(rec, "stop", "stop", [VLMImage(view.rgb, view.semantic, view.labels, (), "forward")],
                                goal=self.goal, subtask=GOAL_NAMES[self.goal])
            if stop.stop:
                rec.stop, rec.stop_reason = True, StopReason.STOP_VLM
                return rec
        else:
            action = self._detect_forward(rec, view, pose)
            if rec.stop:
                return rec
            if action is not None:
                return self._execute(rec, action)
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

    def _detect_forward(self, rec: StepRecord, view, pose) -> PolarAction | None:
        """The shared detector on the forward view, then the approach or the stop
        (`_approach_target`)."""
        self._end_approach(pose)
        target = self.goals.target
        half_fov = 0.5 * math.radians(view.spec.hfov_deg)
        looking = target is not None and in_view(target.point, pose, view.yaw_offset, half_fov,
                                                 self.goals.look_distance(target))
        if self.detector == "semantic":
            xy = locate_in_view(view, pose, self.goal, self.semantic)
            rec.goal_views = [0] if xy is not None else []
            if xy is not None:
                self.goals.add(xy, self.k, seen_from=(pose.x, pose.y))
            elif looking and not self.goals.near_blind(pose):
                self.goals.reject_in_view(pose, view.yaw_offset, half_fov, self.semantic.max_range)
        else:
            self._locate_in(rec, view, pose, reject=looking)
        return self._approach_target(rec, pose)
