"""The WMNav agent: PredictVLM as a world model, the curiosity value map as memory, PlanVLM's
subtasks, the two-stage action proposer - each decision executed on the robot.

One `step()`: panorama -> PredictVLM scores six directions -> memory picks a direction (CVM:
fusion and read-back as the paper describes, world_model.cvm; none: the raw scores;
text-image: the scores of a prompt that carries the history and a top-down map of the
travelled path, policy.trajectory_map) -> near a located goal, a second look at it (and the
stop, once it is inside the success region) -> PlanVLM turns the chosen view, the previous
subtask and the explanation into a new subtask and a goal flag -> with the flag, the goal
detector locates the goal (detector "vlm": GoalVLM picks the dense-ray marker on it, as WMNav;
"semantic": the camera's goal pixels) into per-instance clusters (policy.goal_memory) and the
robot approaches the target cluster; without it, ReasonVLM picks an exploration marker (0 =
turn around: the move is then proposed on the best view facing away, so the robot really
turns).
Ablations (paper Table 2, policy.presets): memory none/text_image/cvm; subtask decomposition
off (no PlanVLM: the flag is the detector's sighting in the chosen direction, the subtask the
bare goal); two-stage proposer off (exploration markers only; a stopping VLM decides each step
whether to stop). Beyond the paper (preset g): `frontier_weight` adds the unexplored share of
each direction's area (the explored layer of the occupancy map) to the CVM read-back.
Beyond the paper in every CVM preset (d-g), each with its own setting: directions whose
read-backs are within `tie_tolerance` of the best (read-backs below `tie_floor` counting as
that floor) are tied and the frontier term decides (when everything around has been scored
low or visited, the raw score alone sent the robot back and forth); the frontier term
weighs each frontier group by the path to it and counts it for the heading that path leaves
by (policy.frontier.frontier_sectors); a goal GoalVLM boxes beyond the depth limit keeps 10
along its bearing in the CVM (`far_goal_span`); visited paths and dead ends read 0
(world_model.cvm). Beyond the paper in every preset: exploration moves that would end where
the robot stood at the start of one of the last `revisit_steps` steps are not offered, nor
are moves the executor cannot plan to from where the robot stands (NavStack.reachable: the
planner's start and goal checks on the occupancy map; without them a robot whose map walls
it into a pocket picks the same unplannable moves step after step, never moving), nor moves
to where a move from here already got nowhere (the executor's plan failed there, or it would
not drive the long detour it found); and a turn-around with no move on any view facing away
takes a move on a view beside the chosen one, and with none there a move towards the nearest
reachable frontier of the occupancy map (`map_fallback`), before turning in place (which
faces the same world directions again).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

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
from .detect import DETECTORS, DetectorConfig, semantic_views, sighting_blind_range, vlm_locate
from .frontier import frontier_sectors
from .goal_memory import GoalMemory, GoalMemoryConfig, approach_move, facing_view, in_success_region
from .proposer import ActionProposer, Candidate, ProposerConfig
from .records import StepRecord, StopReason, summarise_execution
from .stack import NavStack
from .trajectory_map import TrajectoryMapConfig, trajectory_map_image

MEMORIES = ("none", "text_image", "cvm")
MOSAIC_WIDTH = 960
"""Default width of PredictVLM's mosaic, pixels."""


@dataclass(frozen=True)
class WMNavConfig:
    """The WMNav agent and its ablations (paper Table 2 rows are presets in policy.presets)."""

    memory: str = "cvm"
    """"none", "text_image" or "cvm"."""
    subtask: bool = True
    """Subtask decomposition with PlanVLM."""
    two_stage: bool = True
    """Two-stage action proposer (goal stage with GoalVLM); off: a stopping VLM."""
    detector: str = "vlm"
    """How the goal is noticed and located: "vlm" (PredictVLM's 10 + GoalVLM's marker, the
    paper's) or "semantic" (the simulator's perfect camera detector); see policy.detect."""
    goal: GoalMemoryConfig = field(default_factory=GoalMemoryConfig)
    """Goal clusters and the stop rule (stop only inside the success region)."""
    fallback_move: float = 0.2
    """Forward move when ReasonVLM's reply cannot be parsed, metres (WMNav's)."""
    frontier_weight: float = 0.0
    """Beyond the paper (preset g): weight of the frontier term in the direction choice:
    value = (1 - w) CVM read-back + w 10 F, F in [0, 1] the best frontier of the occupancy map
    (known free floor next to unknown space) whose path leaves the robot within the
    direction's sector, weighted by its size and path distance (0 = the paper's read-back
    alone)."""
    seen_reads_zero: bool = False
    """Beyond the paper, off in every preset: the read-back counts the cells of the occupancy
    map's explored layer (floor looked at from within its explored_range, WMNav's explored
    rays) as 0 unless the goal was seen there: a room looked round from inside without the goal
    reads 0 from every side, where the predictor's commonsense score for it ("TV monitors are
    possible in bedrooms") would keep drawing the robot back in. Measured on preset g (30 + 30
    episodes, bench/results/variants_20261222b): SR / SPL 0.90 / 0.51 and 0.87 / 0.43 with it,
    0.90 / 0.53 and 0.93 / 0.46 without, so it stays off."""
    frontier_range: float = 5.0
    """Distance scale of the frontier term: a frontier d metres away by path counts
    exp(-d / this)."""
    frontier_full_cells: int = 40
    """A frontier group of this many cells counts in full; smaller ones in proportion."""
    tie_tolerance: float = 0.5
    """CVM presets: directions whose read-back is within this of the best one's count as
    equally curious, and among them the one facing the best frontier of the occupancy map
    (the frontier term below, its explored layer) wins; then the higher score. Without it,
    when every read-back has fallen to 0 (all around seen, scored low or visited) the raw
    score alone decides and the agent goes back and forth between two places that each see
    the other as the best of poor choices (0 = exact ties only)."""
    tie_floor: float = 1.0
    """CVM presets: read-backs below this count as this in the tie (a direction whose area is
    almost all seen and scored low reads a fraction above 0 from the few new cells a fresh
    look adds: without the floor that fraction beat the frontier term and the agent went back
    into a room it had just left), 0 = no floor."""
    far_goal_span: float = 4.0
    """A goal boxed beyond the depth limit: the CVM holds 10 along its bearing from 1 m short
    of the limit to this far beyond it, metres (beyond the paper: its goal-visible 10 covers
    only the view's navigable area)."""
    far_goal_radius: float = 0.7
    """... in discs of this radius, metres."""
    dead_end_radius: float = 1.0
    """A move that got nowhere marks this much around its goal point visited, and frontiers
    there are ignored (beyond the paper, for every CVM preset), metres."""
    history_steps: int = 5
    """Earlier steps written into the text-image memory prompt."""
    mosaic_width: int = MOSAIC_WIDTH
    """Width of PredictVLM's mosaic, pixels (MOSAIC_WIDTH)."""
    cvm: CVMConfig = field(default_factory=CVMConfig)
    proposer: ProposerConfig = field(default_factory=ProposerConfig)
    navigability: NavigabilityConfig = field(default_factory=NavigabilityConfig)
    trajectory_map: TrajectoryMapConfig = field(default_factory=TrajectoryMapConfig)
    """The text-image memory's second image (the travelled path on a top-down map)."""
    semantic_detector: DetectorConfig = field(default_factory=DetectorConfig)
    """Thresholds of the semantic detector (used with detector "semantic")."""
    revisit_steps: int = 2
    """Exploration moves do not end where the robot stood at the start of any of the last
    this-many decision steps (within revisit_radius), unless no other move is left: a view's
    markers alone sent the robot into a room it had just left and back out, each time the
    "way into the room" (beyond the paper, every preset; 0 = off)."""
    revisit_radius: float = 0.6
    """... within this distance of such a place, metres."""
    turn_around_min_gap_deg: float = 120.0
    """Turn-around: the move is proposed on the best view at least this far from the view
    it abandons, degrees."""
    map_fallback: bool = True
    """With no move on any view, the robot goes towards the nearest frontier of the
    occupancy map it can reach (NavStack.nearest_frontier: on the map inflated as the
    executor plans, so once it has stood still a while also through gaps the configured
    inflation closes; at most the proposer's max_length, detours allowed), unless a move from
    here towards it already got nowhere, before turning in place (beyond the paper, every
    preset).
    A marker must be drawn where its end meets the floor in the image, which the camera
    sees from 0.88 m out, and WMNav's moves are 0.66 x the free distance and longer than
    0.75 m: between a fridge and a kitchen island 0.64 m apart, no view had one, and the
    robot turned in place for 39 steps (ProcTHOR h0033, episode 28 of episode seed 1)."""

    def __post_init__(self) -> None:
        if self.memory not in MEMORIES:
            raise ValueError(f"memory must be one of {MEMORIES}, got {self.memory!r}")
        if self.detector not in DETECTORS:
            raise ValueError(f"detector must be one of {DETECTORS}, got {self.detector!r}")
        if not 0.0 <= self.frontier_weight <= 1.0:
            raise ValueError(f"frontier_weight must be in [0, 1], got {self.frontier_weight}")


def _image(view: CameraView, rgb: np.ndarray | None = None, markers=(), caption: str = "") -> VLMImage:
    return VLMImage(view.rgb if rgb is None else rgb, view.semantic, view.labels, tuple(markers), caption)


def mosaic_image(pano: Panorama, width: int) -> VLMImage:
    """PredictVLM's image: the labelled 2x3 mosaic of a panorama (with its semantic mosaic)."""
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
        self.goals = GoalMemory(self.config.goal)
        self.approaching: tuple[int, float] | None = None
        """(cluster id, distance at the start) of the last move's approach (None: explored)."""
        self.since_turnaround = 0
        self.stood: list[tuple[float, float]] = []
        """The pose estimate's (x, y) at the start of each decision step so far."""
        self.dead_ends: list[tuple[float, float]] = []
        """Goal points of moves that got nowhere (CVM presets: marked visited, frontiers there
        ignored)."""
        self.failed_moves: list[tuple[tuple[float, float], tuple[float, float]]] = []
        """(start, goal point) of each move that got nowhere: not offered again from there."""
        self.history: list[str] = []
        self.trail: list[tuple[int, float, float]] = []
        """(step number, x, y) of the pose estimate at each text-image memory step."""
        p = stack.pose
        self.cvm = CuriosityValueMap(self.config.cvm, centre=(p.x, p.y))

    @property
    def goal_point(self) -> tuple[float, float] | None:
        """The target goal cluster's point, world metres, or None."""
        t = self.goals.target
        return None if t is None else t.point

    # ------------------------------------------------------------------ one step
    def step(self) -> StepRecord:
        cfg, stack = self.config, self.stack
        rec = StepRecord(self.k)
        self.k += 1
        t = time.perf_counter()
        pano = stack.observe()
        pose = stack.pose
        rec.pose_est = (pose.x, pose.y, pose.yaw)
        self.stood.append((pose.x, pose.y))
        rec.timing["observe"] = time.perf_counter() - t

        t = time.perf_counter()
        navs = [compute_navigability(v, cfg.navigability) for v in pano.views]
        best, scores, explanations, located = self._predict(rec, pano, navs)
        rec.timing["predict"] = time.perf_counter() - t
        view, nav = pano.views[best], navs[best]
        rec.direction = best
        verified = False
        if cfg.two_stage:
            t = time.perf_counter()
            verified = self._verify(rec, pano, navs, located)
            rec.timing["verify"] = time.perf_counter() - t
            if rec.stop:
                return rec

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
            self.goal_flag = plan.goal_flag if cfg.detector == "vlm" else best in located
        else:
            self.subtask = f"{GOAL_NAMES[self.goal]}"
            self.goal_flag = best in rec.goal_views
        rec.subtask, rec.goal_flag = self.subtask, self.goal_flag
        rec.timing["plan"] = time.perf_counter() - t

        t = time.perf_counter()
        action = None
        if cfg.two_stage:
            if self.goal_flag and not verified:
                rec.stage = "goal"
                self._goal_stage(rec, view, nav, located.get(best))
            action = self._approach(rec)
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
            action = self._explore(rec, pano, navs, best)
        rec.timing["act"] = time.perf_counter() - t
        rec.goal_clusters = self.goals.summary()

        t = time.perf_counter()
        rec.action = (action.r, action.theta)
        rep = stack.execute(action)
        if rec.map_move:  # counted with the execution's fallbacks, so episode rows show it
            rep.count_fallback("map_move")
        rec.execution = summarise_execution(rep)
        nowhere = action.r >= 0.5 and rep.path_length < 0.2  # a move that got nowhere: not that way again
        if nowhere:
            self.dead_ends.append(rep.goal)
            self.failed_moves.append(((pose.x, pose.y), rep.goal))
        if cfg.memory == "cvm":  # regions visited (and found without the goal) get 0
            path = [(e[1], e[2]) for e in rep.executed] or [(stack.pose.x, stack.pose.y)]
            self.cvm.mark_visited([(pose.x, pose.y)] + path)
            if nowhere:
                self.cvm.mark_visited([rep.goal], radius=cfg.dead_end_radius)
        rec.timing["execute"] = time.perf_counter() - t
        return rec

    # ---------------------------------------------------------------- stages
    def _verify(self, rec: StepRecord, pano: Panorama, navs, located: dict) -> bool:
        """Near the target (within GoalMemory.look_distance), look at it again: the goal detector on
        the view facing it gives a fresh sighting (or drops the clusters in that view), and
        the robot stops if the target is then inside the success region. Also counts the
        previous move towards a target as a failed approach when it ended outside the stop
        distance. Returns whether a look was taken."""
        pose = self.stack.pose
        if self.approaching is not None:
            self.goals.approach_ended(*self.approaching, pose, self.stack.occupancy)
        self.approaching = None
        target = self.goals.target
        if target is None:
            return False
        gx, gy = target.point
        if math.hypot(gx - pose.x, gy - pose.y) > self.goals.look_distance(target):
            return False
        i = facing_view([v.yaw_offset for v in pano.views], pose, (gx, gy))
        rec.stage, rec.goal_flag = "goal", True
        confirmed = self._goal_stage(rec, pano.views[i], navs[i], located.get(i))
        t = self.goals.target
        if t is not None:
            rec.goal_point = t.point
            if in_success_region(self.goals, pose, self.stack.occupancy):
                # a look from inside the region that does not find the goal (it should: a low
                # object is in view there) stops nothing, and counts as a failed approach: a
                # target that was a misreading is given up instead of stopped at
                if confirmed or math.hypot(t.point[0] - pose.x, t.point[1] - pose.y) < t.blind_range:
                    rec.stop, rec.stop_reason = True, StopReason.IN_SUCCESS_REGION
                    rec.goal_clusters = self.goals.summary()
                else:
                    rec.goal_unconfirmed = True
                    self.goals.approach_failed(t, (pose.x, pose.y))
        return True

    def _predict(self, rec: StepRecord, pano: Panorama, navs) -> tuple[int, list[float], list[str], dict]:
        """PredictVLM's scores, the memory's direction choice, and the goal sightings of the
        detector: (best direction, scores, explanations, {direction: located point} for the
        semantic detector - empty for "vlm", which locates in the goal stage)."""
        cfg = self.config
        images = [mosaic_image(pano, cfg.mosaic_width)]
        if cfg.memory == "text_image":
            history = "\n".join(self.history[-cfg.history_steps:]) or "This is the first step."
            pose = self.stack.pose
            path = [(x, y) for rep in self.stack.reports for _, x, y, _ in rep.executed] + [(pose.x, pose.y)]
            images.append(trajectory_map_image(self.stack.occupancy, pose, path, self.trail, cfg.trajectory_map))
            self.trail.append((self.k, pose.x, pose.y))
            pred = self.vlm.ask(rec, "predict", "predict_text_image", images, goal=self.goal, history=history,
                                map_span=f"{cfg.trajectory_map.span_m:g}")
        else:
            pred = self.vlm.ask(rec, "predict", "predict", images, goal=self.goal)
        angles = sorted(pred.scores)
        scores = [float(pred.scores[a]) for a in angles]
        explanations = [pred.explanations.get(a, "") for a in angles]
        rec.scores, rec.explanations = scores, explanations
        pose = self.stack.pose
        located: dict[int, tuple[float, float]] = {}
        if cfg.detector == "semantic":
            located = {i: xy for i, xy in semantic_views(pano, pose, self.goal, cfg.semantic_detector).items()
                       if not self.goals.is_given_up(xy)}
            rec.goal_views = sorted(located)
        else:  # a view that shows a goal given up as out of reach is not a goal view
            rec.goal_views = [i for i, s in enumerate(scores) if s >= cfg.cvm.goal_score
                              and not self.goals.given_up_in_view(pose, pano.views[i].yaw_offset,
                                                                  0.5 * math.radians(pano.views[i].spec.hfov_deg),
                                                                  pano.views[i].spec.max_depth + cfg.goal.merge_radius)]
        free = np.array([bool(np.any(n.bin_free > 0)) for n in navs])
        frontier = np.zeros(len(scores))
        if cfg.memory == "cvm":
            areas = self.cvm.areas(navs, pose)
            seen = [i in rec.goal_views for i in range(len(scores))]
            self.cvm.update(areas, scores, goal_visible=seen)
            values = np.asarray(self.cvm.read(areas, self._seen_in(areas) if cfg.seen_reads_zero else None), float)
            frontier = self._frontier_term(pano, pose)
            rec.frontier_values = [float(v) for v in frontier]
            if cfg.frontier_weight > 0:
                values = ((1.0 - cfg.frontier_weight) * values
                          + cfg.frontier_weight * cfg.cvm.goal_score * frontier)
            rec.cvm_values = [float(v) for v in values]
            free = free & areas.nonempty
        else:
            values = np.asarray(scores, float)
        if rec.goal_views:  # a direction showing the goal is taken (CVM: it reads 10 anyway)
            cand = rec.goal_views
        elif free.any():
            cand = [int(i) for i in np.flatnonzero(free)]
        else:  # every direction blocked: the raw best
            cand = list(range(len(scores)))
        tol = cfg.tie_tolerance if cfg.memory == "cvm" and not rec.goal_views else 0.0
        floor = cfg.tie_floor if tol > 0 else -math.inf
        tied = np.maximum(values, floor)
        top = max(tied[i] for i in cand)
        best = max(cand, key=lambda i: (tied[i] >= top - tol - 1e-9, frontier[i], values[i], scores[i], -i))
        if cfg.memory == "text_image":
            self.history.append(f"Step {self.k}: went towards {angles[best]} degrees (score {scores[best]:g}): "
                                f"{explanations[best] or 'no explanation'}")
        return best, scores, explanations, located

    def _seen_in(self, areas) -> np.ndarray | None:
        """bool over the CVM window of `areas`: the cells in the occupancy map's explored
        layer (None before the map has a view)."""
        occ = self.stack.occupancy
        i0, i1, j0, j1 = areas.window
        if occ.state.size == 0 or i1 <= i0 or j1 <= j0:
            return None
        ii, jj = np.mgrid[i0:i1, j0:j1]
        xs, ys = self.cvm.frame.centres(ii.ravel(), jj.ravel())
        oi, oj = occ.cells(xs, ys)
        h, w = occ.shape
        inb = (oi >= 0) & (oi < h) & (oj >= 0) & (oj < w)
        out = np.zeros(oi.shape, bool)
        out[inb] = occ.explored[oi[inb], oj[inb]]
        return out.reshape(ii.shape)

    def _frontier_term(self, pano: Panorama, pose) -> np.ndarray:
        """(K,) per direction, the best frontier group of the occupancy map a path leaves the
        robot towards in that direction's sector (policy.frontier.frontier_sectors):
        min(1, cells / frontier_full_cells) x exp(-path distance / frontier_range); 0 without
        one. By path, not by straight bearing: a frontier behind a wall drew the robot to
        the wall's side, and from there back (generated house 6, 19 turn-backs)."""
        cfg = self.config
        return frontier_sectors(self.stack.occupancy, pose.x, pose.y, pose.yaw,
                                [v.yaw_offset for v in pano.views], cfg.frontier_full_cells,
                                cfg.frontier_range, ignore=self.dead_ends, ignore_radius=cfg.dead_end_radius)

    def _goal_stage(self, rec: StepRecord, view: CameraView, nav, located: tuple[float, float] | None) -> bool:
        """Locate the goal in `view` into the goal clusters. GoalVLM's "not really there" (a
        reply of 0 with markers offered), or the camera detector seeing nothing there, from
        beyond blind_distance of the target, drops the clusters in that view and clears the
        flag (closer, the pitched camera may not show the object: a TV on a wall is above
        its view); with no markers to offer (no free floor in view) GoalVLM's marker-free look
        confirms and locates, and its "no" drops nothing (policy.detect.GoalLook). Returns
        whether the look confirms the goal is there; the camera detector always confirms (it
        does not misread)."""
        pose, gcfg = self.stack.pose, self.config.goal
        half = 0.5 * math.radians(view.spec.hfov_deg)
        if self.config.detector == "semantic":
            point, confirmed, span = located, True, None
            rec.goal_located_by = "camera" if point is not None else ""
            if point is None and not self.goals.near_blind(pose):
                self.goals.reject_in_view(pose, view.yaw_offset, half, self.config.semantic_detector.max_range)
        else:
            look = vlm_locate(self.vlm, rec, self.proposer, view, nav, pose, self.goal)
            rec.candidates = [_cand(c) for c in look.candidates]
            point, confirmed, span = look.point, look.present, look.span
            if look.rejects and not self.goals.near_blind(pose):
                self.goals.reject_in_view(pose, view.yaw_offset, half, view.spec.max_depth + gcfg.merge_radius)
        if point is None:
            self.goal_flag = rec.goal_flag = False
            if rec.goal_located_by == "far" and self.config.memory == "cvm":
                self._paint_far(pose, rec.goal_far_point)
            return confirmed
        cluster = self.goals.add(point, self.k, seen_from=(pose.x, pose.y),
                                 blind_range=sighting_blind_range(rec, view), span=span)
        if cluster is None:  # at a goal given up as out of reach
            self.goal_flag = rec.goal_flag = False
            return confirmed
        self.cvm.reset_disc(*cluster.point)
        return confirmed

    def _paint_far(self, pose, at: tuple[float, float]) -> None:
        """The goal is in view beyond the depth limit (at `at` or farther along that bearing):
        the CVM holds 10 along that line from the limit on (far_goal_span metres, discs of
        far_goal_radius), so the way there still reads high once the robot has moved and the
        goal is out of sight (the view's own area ends at effective_range and is soon visited)."""
        cfg = self.config
        d = math.hypot(at[0] - pose.x, at[1] - pose.y)
        if d <= 0:
            return
        ux, uy = (at[0] - pose.x) / d, (at[1] - pose.y) / d
        for s in np.arange(-1.0, cfg.far_goal_span + 1e-9, cfg.far_goal_radius):
            self.cvm.reset_disc(at[0] + s * ux, at[1] + s * uy, cfg.far_goal_radius)

    def _approach(self, rec: StepRecord) -> PolarAction | None:
        """A move towards the target goal cluster (policy.goal_memory.approach_move); None
        when there is none. The stop comes only from `_verify`."""
        pose = self.stack.pose
        move = approach_move(self.goals, pose, self.stack.occupancy)
        if move is None:
            return None
        r, theta, d = move
        rec.stage, rec.goal_point = "goal", self.goals.target.point
        self.approaching = (self.goals.target.id, d)
        return PolarAction(r, theta, approach=True)

    def _explore(self, rec: StepRecord, pano: Panorama, navs, best: int) -> PolarAction:
        """ReasonVLM's move on the chosen view; on a turn-around (reply 0, or no move to
        offer) the move is proposed on the best view facing away instead, and with none there
        on the best of the two views beside the chosen one; only with no move in any view does
        the robot turn in place. Beyond WMNav: turning in place towards the views facing away
        and proposing again on the same world directions, the robot had turned 30 times in a
        row in a bedroom seen to its walls, while the view beside the chosen one offered a move
        out (generated 49)."""
        action = self._explore_view(rec, pano.views[best], navs[best])
        if action is not None:
            return action
        rec.turned_around = True
        self.since_turnaround = 0
        gap = math.radians(self.config.turn_around_min_gap_deg)
        away = [i for i, v in enumerate(pano.views)
                if abs(wrap_angle(v.yaw_offset - pano.views[best].yaw_offset)) >= gap - 1e-9]
        beside = [i for i in range(len(pano.views)) if i != best and i not in away]
        values = rec.cvm_values or rec.scores or [0.0] * len(pano.views)
        for i in sorted(away, key=lambda i: -values[i]) + sorted(beside, key=lambda i: -values[i]):
            action = self._explore_view(rec, pano.views[i], navs[i], allow_turn=False)
            if action is not None:
                rec.direction = i
                return action
        action = self._map_move(rec) if self.config.map_fallback else None
        return action if action is not None else PolarAction(0.0, math.pi)

    def _map_move(self, rec: StepRecord) -> PolarAction | None:
        """A move towards the nearest frontier of the occupancy map the robot can reach
        (WMNavConfig.map_fallback), at most the proposer's max_length, detours allowed; None
        without one, or when a move from here towards it already got nowhere."""
        p = self.stack.pose
        target = self.stack.nearest_frontier()
        if target is None:
            return None
        d = math.hypot(target[0] - p.x, target[1] - p.y)
        action = PolarAction(min(d, self.config.proposer.max_length),
                             wrap_angle(math.atan2(target[1] - p.y, target[0] - p.x) - p.yaw), approach=True)
        gx, gy = action.goal_from(p)
        rad = self.config.revisit_radius
        if any(math.hypot(x - gx, y - gy) <= rad for x, y in self._failed_from(p)):
            return None
        rec.map_move = True
        return action

    def _explore_view(self, rec: StepRecord, view: CameraView, nav, allow_turn: bool = True) -> PolarAction | None:
        """ReasonVLM on one view; None for a turn-around (or no candidate)."""
        cfg, pose = self.config, self.stack.pose
        cands = self.proposer.propose_exploration(nav, view, pose, explored=self.stack.occupancy,
                                                  steps_since_turnaround=self.since_turnaround if allow_turn else -1)
        cands = self._reachable(self._not_failed(self._not_back(cands, pose), pose), pose)
        rec.candidates = [_cand(c) for c in cands]
        real = [c for c in cands if not c.is_turn_around]
        turn = len(real) < len(cands)
        if allow_turn:
            self.since_turnaround += 1
        if not real:
            rec.choice = 0
            return None
        rgb, markers = draw_markers(view.rgb, cands, turn_around=turn)
        act = self.vlm.ask(rec, "explore_action", "explore_action", [_image(view, rgb, markers, "action markers")],
                           n_markers=len(real), goal=self.goal, subtask=self.subtask or GOAL_NAMES[self.goal])
        rec.choice = act.action
        if act.action == FALLBACK_MOVE:
            return PolarAction(cfg.fallback_move, view.yaw_offset)
        if act.action == 0:
            return None
        chosen = next(c for c in real if c.number == act.action)
        return PolarAction(chosen.r, chosen.theta)


    def _not_back(self, cands: list, pose) -> list:
        """`cands` without the moves that end where the robot stood at the start of one of
        the last revisit_steps steps (this one excluded), renumbered 1..n; all of them when
        that would leave no move."""
        cfg = self.config
        back = self.stood[-1 - cfg.revisit_steps:-1] if cfg.revisit_steps > 0 else []
        keep = self._ending_away(cands, pose, back)
        return cands if not back or not any(keep) else _renumbered(cands, keep)

    def _not_failed(self, cands: list, pose) -> list:
        """`cands` without the moves that end within revisit_radius of the goal of a move that
        got nowhere from within revisit_radius of the pose (the executor found no path it
        would drive, or the robot was blocked), renumbered 1..n; possibly none. Without it the
        same view offers the same marker step after step and the robot stands still to the
        end (a goal point just past a doorway whose gap the inflated map has closed)."""
        keep = self._ending_away(cands, pose, self._failed_from(pose))
        return cands if all(keep) else _renumbered(cands, keep)

    def _failed_from(self, pose) -> list[tuple[float, float]]:
        """The goal points of the moves that got nowhere from within revisit_radius of `pose`."""
        rad = self.config.revisit_radius
        return [g for s, g in self.failed_moves if math.hypot(s[0] - pose.x, s[1] - pose.y) <= rad]

    def _ending_away(self, cands: list, pose, points: list[tuple[float, float]]) -> list[bool]:
        """Per candidate that is not the turn-around: its end point lies farther than
        revisit_radius from every one of `points`."""
        rad = self.config.revisit_radius

        def away(c) -> bool:
            x, y = c.endpoint(pose)
            return all(math.hypot(x - px, y - py) > rad for px, py in points)

        return [away(c) for c in cands if not c.is_turn_around]

    def _reachable(self, cands: list, pose) -> list:
        """`cands` without the moves whose end point the executor cannot plan to
        (NavStack.reachable), renumbered 1..n; possibly none."""
        real = [c for c in cands if not c.is_turn_around]
        if not real:
            return cands
        keep = self.stack.reachable(np.array([c.endpoint(pose) for c in real]))
        return cands if keep.all() else _renumbered(cands, keep)


def _renumbered(cands: list, keep) -> list:
    """The turn-around candidate (number 0) if any, then the real candidates for which `keep`
    is True, renumbered 1..n."""
    turn = [c for c in cands if c.is_turn_around]
    real = [c for c, k in zip([c for c in cands if not c.is_turn_around], keep) if k]
    return turn + [replace(c, number=n) for n, c in enumerate(real, 1)]


def _cand(c: Candidate) -> dict:
    return {"number": c.number, "r": c.r, "theta": c.theta, "u": c.u, "v": c.v, "explored": c.explored,
            "free": c.free}
