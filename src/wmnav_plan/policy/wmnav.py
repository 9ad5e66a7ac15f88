"""The WMNav agent: PredictVLM as a world model, the curiosity value map as memory, PlanVLM's
subtasks, the two-stage action proposer — each decision executed on the robot.

One `step()`: panorama -> PredictVLM scores six directions -> memory picks a direction (CVM:
min-fusion and read-back; none: the raw scores; text-image: the scores of a prompt that
carries the history and a map of the path so far) -> PlanVLM turns the chosen view, the previous
subtask and the explanation into a new subtask and a goal flag -> with the flag, GoalVLM
picks the dense-ray marker on the goal and the robot heads for the mean located goal point,
stopping within d_thres; without it, ReasonVLM picks an exploration marker (0 = turn around).
Ablations: memory none/text_image/cvm; subtask decomposition off (no PlanVLM: the flag is
PredictVLM's 10 for the chosen direction, the subtask the bare goal); two-stage proposer off
(exploration markers only; a stopping VLM decides each step whether to stop).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from wmnav_plan.control.drive import PolarAction
from wmnav_plan.interfaces import CameraView, Panorama, VLMImage, wrap_angle
from wmnav_plan.perception.navigability import NavigabilityConfig, compute_navigability
from wmnav_plan.vlm.client import VLMClient
from wmnav_plan.vlm.parsing import FALLBACK_MOVE
from wmnav_plan.viz.mosaic import panorama_mosaic, semantic_mosaic
from wmnav_plan.vocabulary import GOAL_NAMES
from wmnav_plan.world_model.cvm import CuriosityValueMap, CVMConfig

from .markers import draw_markers
from .proposer import ActionProposer, Candidate, ProposerConfig
from .records import StepRecord, StopReason, summarise_execution
from .stack import NavStack
from .trajectory_map import TrajectoryMapConfig, trajectory_map_image

MEMORIES = ("none", "text_image", "cvm")


@dataclass
class WMNavConfig:
    """The WMNav agent and its ablations (paper Table 2 rows are presets in policy.presets)."""

    memory: str = "cvm"
    """"none", "text_image" or "cvm"."""
    subtask: bool = True
    """Subtask decomposition with PlanVLM."""
    two_stage: bool = True
    """Two-stage action proposer (goal stage with GoalVLM); off: a stopping VLM."""
    d_thres: float = 1.0
    """Stop when the pose estimate is this close to the located goal, metres (paper: 1.0)."""
    approach_stop: float = 1.6
    """Also stop when a goal-stage move reached the free point nearest the located goal and
    the goal is within approach_stop x d_thres (the goal sits behind furniture or on a wall)."""
    fallback_move: float = 0.2
    """Forward move when ReasonVLM's reply cannot be parsed, metres (WMNav's)."""
    frontier_weight: float = 0.0
    """Beyond the paper (preset g): weight of the unexplored share of a direction's area in
    the direction choice, read from the occupancy map's explored layer (0 = the paper's
    read-back alone)."""
    history_steps: int = 5
    """Earlier steps written into the text-image memory prompt."""
    mosaic_width: int = 960
    """Width of PredictVLM's mosaic, pixels."""
    cvm: CVMConfig = field(default_factory=CVMConfig)
    proposer: ProposerConfig = field(default_factory=ProposerConfig)
    navigability: NavigabilityConfig = field(default_factory=NavigabilityConfig)
    trajectory_map: TrajectoryMapConfig = field(default_factory=TrajectoryMapConfig)
    """The text-image memory's second image (the travelled path on a top-down map)."""

    def __post_init__(self) -> None:
        if self.memory not in MEMORIES:
            raise ValueError(f"memory must be one of {MEMORIES}, got {self.memory!r}")


def _image(view: CameraView, rgb: np.ndarray | None = None, markers=(), caption: str = "") -> VLMImage:
    return VLMImage(view.rgb if rgb is None else rgb, view.semantic, view.labels, tuple(markers), caption)


def _mosaic_image(pano: Panorama, width: int) -> VLMImage:
    labels = {}
    for v in pano.views:
        labels.update(v.labels)
    sem = semantic_mosaic(pano, width) if all(v.semantic is not None for v in pano.views) else None
    return VLMImage(panorama_mosaic(pano, width=width), sem, labels, (), "mosaic")


class WMNavAgent:
    name = "wmnav"

    def __init__(self, config: WMNavConfig, vlm: VLMClient) -> None:
        self.config = config
        self.vlm = vlm
        self.proposer = ActionProposer(config.proposer)

    # ------------------------------------------------------------------ episode state
    def reset(self, goal_category: str, stack: NavStack) -> None:
        if goal_category not in GOAL_NAMES:
            raise ValueError(f"unknown goal category {goal_category!r}; known: {', '.join(GOAL_NAMES)}")
        self.goal = goal_category
        self.stack = stack
        self.k = 0
        self.subtask = ""
        self.goal_flag = False
        self.goal_points: list[tuple[float, float]] = []
        self.since_turnaround = 0
        self.history: list[str] = []
        self.prev_image: VLMImage | None = None
        self.trail: list[tuple[int, float, float]] = []
        """(step number, x, y) of the pose estimate at each text-image memory step."""
        self.approached = False
        """The last goal-stage move reached the free point nearest the located goal."""
        p = stack.pose
        self.cvm = CuriosityValueMap(self.config.cvm, centre=(p.x, p.y))

    @property
    def goal_point(self) -> tuple[float, float] | None:
        if not self.goal_points:
            return None
        a = np.mean(np.array(self.goal_points), axis=0)
        return float(a[0]), float(a[1])

    # ------------------------------------------------------------------ one step
    def step(self) -> StepRecord:
        cfg, stack = self.config, self.stack
        rec = StepRecord(self.k)
        self.k += 1
        t = time.perf_counter()
        pano = stack.observe()
        pose = stack.pose
        rec.pose_est = (pose.x, pose.y, pose.yaw)
        rec.timing["observe"] = time.perf_counter() - t
        if self._at_goal(rec):
            return rec

        t = time.perf_counter()
        navs = [compute_navigability(v, cfg.navigability) for v in pano.views]
        best, scores, explanations = self._predict(rec, pano, navs)
        rec.timing["predict"] = time.perf_counter() - t
        view, nav = pano.views[best], navs[best]
        rec.direction = best

        t = time.perf_counter()
        if cfg.subtask:
            template = "plan" if self.subtask else "plan_first"
            fields = {"explanation": explanations[best] or "none"}
            if self.subtask:
                fields["previous_subtask"] = self.subtask
            plan = self.vlm.ask(rec, "plan", template, [_image(view, caption=f"direction {best}")],
                                goal=self.goal, **fields)
            if plan.subtask:
                self.subtask = plan.subtask
            self.goal_flag = plan.goal_flag
        else:
            self.subtask = f"{GOAL_NAMES[self.goal]}"
            self.goal_flag = scores[best] >= 10
        rec.subtask, rec.goal_flag = self.subtask, self.goal_flag
        rec.timing["plan"] = time.perf_counter() - t

        t = time.perf_counter()
        action = None
        if cfg.two_stage and self.goal_flag:
            rec.stage = "goal"
            action = self._goal_stage(rec, view, nav)
            if rec.stop:
                rec.timing["act"] = time.perf_counter() - t
                return rec
        if action is None:
            rec.stage = "explore"
            if not cfg.two_stage:
                stop = self.vlm.ask(rec, "stop", "stop", [_image(view, caption="stop check")], goal=self.goal,
                                    subtask=self.subtask)
                if stop.stop:
                    rec.stop, rec.stop_reason = True, StopReason.STOP_VLM
                    rec.timing["act"] = time.perf_counter() - t
                    return rec
            action = self._explore(rec, view, nav)
        rec.timing["act"] = time.perf_counter() - t
        self.prev_image = _image(view, caption="previous chosen view")

        t = time.perf_counter()
        rec.action = (action.r, action.theta)
        rep = stack.execute(action)
        rec.execution = summarise_execution(rep)
        self.approached = rec.stage == "goal" and rep.reached
        rec.timing["execute"] = time.perf_counter() - t
        return rec

    # ---------------------------------------------------------------- stages
    def _at_goal(self, rec: StepRecord) -> bool:
        g = self.goal_point
        if g is None or not self.config.two_stage:
            return False
        p = self.stack.pose
        rec.goal_point = g
        d = math.hypot(g[0] - p.x, g[1] - p.y)
        if d <= self.config.d_thres:
            rec.stage, rec.stop, rec.stop_reason, rec.goal_flag = "goal", True, StopReason.WITHIN_D_THRES, True
            return True
        if self.approached and d <= self.config.approach_stop * self.config.d_thres:
            # the executor reached the free point nearest the goal point: no closer is possible
            rec.stage, rec.stop, rec.stop_reason, rec.goal_flag = "goal", True, StopReason.CLOSEST_REACHABLE, True
            return True
        return False

    def _predict(self, rec: StepRecord, pano: Panorama, navs) -> tuple[int, list[float], list[str]]:
        cfg = self.config
        images = [_mosaic_image(pano, cfg.mosaic_width)]
        if cfg.memory == "text_image":
            history = "\n".join(self.history[-cfg.history_steps:]) or "This is the first step."
            pose = self.stack.pose
            path = [(x, y) for rep in self.stack.reports for _, x, y, _ in rep.executed] + [(pose.x, pose.y)]
            images.append(trajectory_map_image(self.stack.occupancy, pose, path, self.trail, cfg.trajectory_map))
            self.trail.append((self.k, pose.x, pose.y))
            pred = self.vlm.ask(rec, "predict", "predict_text_image", images, goal=self.goal, history=history,
                                map_span=f"{cfg.trajectory_map.span_m:g}")
        else:
            pred = self.vlm.ask(rec, "predict", "predict", images, goal=self.goal, memory_text="")
        angles = sorted(pred.scores)
        scores = [float(pred.scores[a]) for a in angles]
        explanations = [pred.explanations.get(a, "") for a in angles]
        rec.scores, rec.explanations = scores, explanations
        if cfg.memory == "cvm":
            areas = self.cvm.areas(navs, self.stack.pose)
            self.cvm.update(areas, scores)
            values = self.cvm.read(areas)
            rec.cvm_values = [float(v) for v in values]
            try:
                best = self.cvm.best_direction(areas)
            except ValueError:  # every direction blocked: take the raw best
                best = int(np.argmax(scores))
        else:
            free = [bool(np.any(n.bin_free > 0)) for n in navs]
            masked = [s if f else -1.0 for s, f in zip(scores, free)]
            best = int(np.argmax(masked))
        if cfg.memory == "text_image":
            self.history.append(f"Step {self.k}: went towards {angles[best]} degrees (score {scores[best]:g}): "
                                f"{explanations[best] or 'no explanation'}")
        return best, scores, explanations

    def _goal_stage(self, rec: StepRecord, view: CameraView, nav) -> PolarAction | None:
        pose = self.stack.pose
        cands = self.proposer.propose_goal(nav, view, pose)
        rec.candidates = [_cand(c) for c in cands]
        if not cands:
            self.goal_flag = False
            return None
        rgb, markers = draw_markers(view.rgb, cands)
        act = self.vlm.ask(rec, "goal_action", "goal_action", [_image(view, rgb, markers, "goal markers")],
                           n_markers=len(cands), goal=self.goal)
        rec.choice = act.action
        chosen = next((c for c in cands if c.number == act.action), None)
        if chosen is None:  # 0: the goal is not really there
            self.goal_flag = False
            rec.goal_flag = False
            return None
        self.goal_points.append(chosen.endpoint(pose))
        g = self.goal_point
        assert g is not None
        rec.goal_point = g
        self.cvm.reset_disc(g[0], g[1])
        d = math.hypot(g[0] - pose.x, g[1] - pose.y)
        if d <= self.config.d_thres:
            rec.stop, rec.stop_reason = True, StopReason.WITHIN_D_THRES
            return None
        return PolarAction(d, wrap_angle(math.atan2(g[1] - pose.y, g[0] - pose.x) - pose.yaw))

    def _explore(self, rec: StepRecord, view: CameraView, nav) -> PolarAction:
        cfg, pose = self.config, self.stack.pose
        cands = self.proposer.propose_exploration(nav, view, pose, explored=self.stack.occupancy,
                                                  steps_since_turnaround=self.since_turnaround)
        rec.candidates = [_cand(c) for c in cands]
        real = [c for c in cands if not c.is_turn_around]
        turn = len(real) < len(cands)
        self.since_turnaround += 1
        if not real:
            rec.choice = 0
            self.since_turnaround = 0
            return PolarAction(0.0, math.pi)
        rgb, markers = draw_markers(view.rgb, cands, turn_around=turn)
        act = self.vlm.ask(rec, "explore_action", "explore_action", [_image(view, rgb, markers, "action markers")],
                           n_markers=len(real), goal=self.goal, subtask=self.subtask or GOAL_NAMES[self.goal])
        rec.choice = act.action
        if act.action == FALLBACK_MOVE:
            return PolarAction(cfg.fallback_move, view.yaw_offset)
        if act.action == 0:
            self.since_turnaround = 0
            return PolarAction(0.0, math.pi)
        chosen = next(c for c in real if c.number == act.action)
        return PolarAction(chosen.r, chosen.theta)


def _cand(c: Candidate) -> dict:
    return {"number": c.number, "r": c.r, "theta": c.theta, "u": c.u, "v": c.v, "explored": c.explored,
            "free": c.free}
