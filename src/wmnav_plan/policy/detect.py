"""Goal detection shared by every agent, so that comparisons isolate exploration.

Two settings (DETECTORS), one for all agents of a comparison:
- "vlm": the VLM's own goal reading, as WMNav uses it: the goal is seen in a direction when
  PredictVLM scores it 10, and located by GoalVLM choosing the dense-ray marker at the goal;
  a reply of 0 means "not really there". Beyond WMNav (which takes the marker's end point,
  where the ray meets the first obstacle), GoalVLM also boxes the goal and the box's depth
  locates it: a TV on the wall behind a sofa is at the wall, not at the sofa's front; of the
  depth in the box, the goal's own range band (`goal_band`), not what stands before it. With
  no floor free in front of the robot (no marker to offer), a marker-free look (prompt
  goal_look) confirms and boxes it.
- "semantic": the simulator's perfect camera detector: goal-category pixels of the semantic
  image (>= min_pixels at 320 x 240, scaled by image area), located with depth and the pose
  estimate (median of their points, within max_range). Only a simulator provides it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmnav_plan.interfaces import CameraView, Panorama, Pose2D, VLMImage
from wmnav_plan.perception.depth import unproject
from wmnav_plan.vlm.prompts import BOX_SCALE


from .markers import draw_markers
from .proposer import ActionProposer, Candidate


DETECTORS = ("vlm", "semantic")
"""How every agent notices and locates the goal (one setting for all, so comparisons isolate
exploration): "vlm" = the VLM's own goal reading (PredictVLM's 10 and GoalVLM's marker, as
WMNav uses); "semantic" = the simulator's perfect camera detector (goal pixels + depth)."""


@dataclass(frozen=True)
class DetectorConfig:
    """The semantic detector's thresholds."""

    min_pixels: int = 40
    """Fewest goal pixels in a view for a detection (at 320 x 240; scaled by image area)."""
    max_range: float = 4.5
    """Ignore detections farther than this, metres (depth is clipped at 5 m)."""


def goal_pixels(view: CameraView, category: str) -> np.ndarray:
    """bool (H, W): pixels labelled as an object of `category`."""
    if view.semantic is None:
        return np.zeros(view.depth.shape, dtype=bool)
    ids = [k for k, lab in view.labels.items() if lab.kind == "object" and lab.category == category]
    return np.isin(view.semantic, ids) if ids else np.zeros(view.depth.shape, dtype=bool)


def locate_in_view(view: CameraView, pose: Pose2D, category: str,
                   config: DetectorConfig | None = None) -> tuple[float, float] | None:
    """World (x, y) of the goal seen in one view by the semantic detector, or None."""
    cfg = config or DetectorConfig()
    mask = goal_pixels(view, category)
    need = cfg.min_pixels * (mask.size / (320 * 240))
    if mask.sum() < max(need, 4):
        return None
    pts = unproject(view, pose)
    keep = mask[pts.v, pts.u] & pts.hit
    if keep.sum() < 4:
        return None
    xy = np.median(pts.world[keep, :2], axis=0)
    if float(np.hypot(xy[0] - pose.x, xy[1] - pose.y)) > cfg.max_range:
        return None
    return float(xy[0]), float(xy[1])


def locate_goal(pano: Panorama | list[CameraView], pose: Pose2D, category: str,
                config: DetectorConfig | None = None) -> tuple[float, float] | None:
    """World (x, y) of the nearest goal the semantic detector sees in any view, or None."""
    views = pano.views if isinstance(pano, Panorama) else pano
    best, best_d = None, np.inf
    for view in views:
        xy = locate_in_view(view, pose, category, config)
        if xy is not None and (d := float(np.hypot(xy[0] - pose.x, xy[1] - pose.y))) < best_d:
            best, best_d = xy, d
    return best


def semantic_views(pano: Panorama, pose: Pose2D, category: str,
                   config: DetectorConfig | None = None) -> dict[int, tuple[float, float]]:
    """View index -> located goal point, for every view where the semantic detector sees it."""
    out = {}
    for i, view in enumerate(pano.views):
        xy = locate_in_view(view, pose, category, config)
        if xy is not None:
            out[i] = xy
    return out


BOX_NEAR_PERCENTILE = 25.0
"""A goal box is located at its nearest quarter of depth points (the object's near side: the
far part of a box holds the object's back and what shows behind it)."""


BOX_LOW_PERCENTILE = 10.0
"""The height of a boxed object's lower edge: this percentile of its points' heights."""


@dataclass(frozen=True)
class BoxFix:
    """Where a VLM's box puts the object."""

    point: tuple[float, float]
    """World (x, y) of the object's near side, metres; with `far`, the point at the depth
    limit along the box's bearing (the object is beyond it)."""
    low: float
    """Height of its lower edge above the floor, metres (BOX_LOW_PERCENTILE of its points;
    nan with `far`)."""
    far: bool = False
    """The box is mostly beyond the depth limit: its bearing is known, its range is not."""
    span: tuple[tuple[float, float], tuple[float, float]] | None = None
    """The object's visible width on the floor plane: the two ends (world x, y) of its
    surface points above the floor along their main horizontal axis (`surface_span`), or
    None (too few points, or a span too long to be one object)."""


def box_point(view: CameraView, pose: Pose2D, box: tuple[int, int, int, int], scale: int,
              min_points: int = 4) -> BoxFix | None:
    """Where the object in a VLM's box (left, top, right, bottom on a 0..scale grid of the
    image) is: the median of the depth points of the box's pixels on the goal's range band
    (`goal_band`: not what stands in front of it) that lie within the band's
    BOX_NEAR_PERCENTILE-th percentile of range from the robot, and the height of its lower
    edge. When the box holds fewer than `min_points` depth returns, or fewer returns than
    pixels outside the depth range (their true range is unknown: a TV beyond the 5 m limit
    would be put at the wall beside it, a leaf nearer than the minimum anywhere closer): a
    `far` fix along the box's bearing when most of those pixels are beyond the limit, else
    None."""
    u0, v0, u1, v1 = _box_pixels(box, view, scale)
    pts = unproject(view, pose)
    inside = pts.hit & (pts.u >= u0) & (pts.u < u1) & (pts.v >= v0) & (pts.v < v1)
    d = view.depth[v0:v1, u0:u1]
    too_far = (d >= view.spec.max_depth - 1e-3) | ~np.isfinite(d)
    too_near = d <= view.spec.min_depth + 1e-3
    if inside.sum() < max(min_points, int(too_far.sum() + too_near.sum())):  # mostly out of the depth range
        if too_far.sum() <= too_near.sum():
            return None
        bearing = pose.yaw + view.yaw_offset - math.atan(((u0 + u1) / 2 - 0.5 - view.spec.cx) / view.spec.fx)
        r = view.spec.max_depth
        return BoxFix((pose.x + r * math.cos(bearing), pose.y + r * math.sin(bearing)), math.nan, far=True)
    xyz = pts.world[inside]
    rng = np.hypot(xyz[:, 0] - pose.x, xyz[:, 1] - pose.y)
    band = goal_band(rng, pts.v[inside], v0, v1)
    xyz, rng = xyz[band], rng[band]
    p = np.median(xyz[rng <= np.percentile(rng, BOX_NEAR_PERCENTILE), :2], axis=0)
    return BoxFix((float(p[0]), float(p[1])), float(np.percentile(xyz[:, 2], BOX_LOW_PERCENTILE)),
                  span=surface_span(xyz))


SPAN_PERCENTILE = 10.0
"""A box's span runs from this percentile to 100 minus it of its points along their main
horizontal axis (a stray point at the box's edge does not stretch it)."""
SPAN_MIN_HEIGHT = 0.1
"""Only points at least this high count for the span (the floor before a chair, in its box,
is not the chair), metres."""
SPAN_MAX = 2.5
"""A longer span is not taken as one object's width (a bed is ~2 m long), metres."""


def surface_span(xyz: np.ndarray, min_points: int = 8) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The horizontal extent of the goal's surface points `xyz` (N, 3 world; the box's range
    band): the ends of the SPAN_PERCENTILE..(100 - SPAN_PERCENTILE) stretch of the points
    above SPAN_MIN_HEIGHT along their main horizontal axis, or None with fewer than
    `min_points` such points or a stretch longer than SPAN_MAX. A box points at one object,
    and an object is wider than the one point that locates it: a TV 1.3-1.7 m wide on a wall
    is within Habitat's success distance from beside its end, 0.9 m from its located middle
    (ProcTHOR episode 33)."""
    pts = xyz[xyz[:, 2] >= SPAN_MIN_HEIGHT, :2]
    if len(pts) < min_points:
        return None
    mean = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - mean, full_matrices=False)
    axis = vt[0]
    t = (pts - mean) @ axis
    lo, hi = np.percentile(t, [SPAN_PERCENTILE, 100.0 - SPAN_PERCENTILE])
    if hi - lo > SPAN_MAX:
        return None
    a, b = mean + lo * axis, mean + hi * axis
    return (float(a[0]), float(a[1])), (float(b[0]), float(b[1]))


BAND_GAP = 0.2
"""Box points split into range bands where no more than BAND_SPARSE of them lie within this
many metres of range: something in front of the goal (a bin before a chair) is one band, the
goal another, metres."""
BAND_SPARSE = 0.005
"""... a range bin (BAND_GAP / 2 wide) holding at most this share of the box's points counts
as empty."""
BAND_TOP = 0.1
"""The goal's band reaches into this top share of the box's rows (a box is drawn tight
around the goal; 0.25 let a dresser 0.2 m lower than the plant behind it count as the goal:
generated house 1407914241, stopped at the dresser, outside the plant's success region)."""
BAND_MIN_SHARE = 0.2
"""... and holds at least this share of the box's points: a door jamb at the edge of a box
drawn around a plant seen through the doorway (generated house 3677149159: the jamb 0.3 m
nearer, 12 % of the points, full height) is in front of the goal, not the goal."""


def goal_band(rng: np.ndarray, rows: np.ndarray, v0: int, v1: int) -> np.ndarray:
    """bool mask of the box points (ranges `rng` from the robot, image rows `rows`, box rows
    v0..v1) on the goal: the nearest range band (bands split at gaps of BAND_GAP, see there)
    that reaches into the top BAND_TOP of the box and holds BAND_MIN_SHARE of its points. The
    box is drawn around the goal, so the goal reaches its top and fills much of it; what
    stands in front of the goal and hides its lower part does not reach the top (it shows
    below the goal's top), and a thin thing before it (a door jamb at the box's edge) holds
    few of its points. A continuous surface (a bed seen along its length, the
    floor before a chair) is one band, so its near side is kept. All points when no band
    qualifies."""
    if len(rng) == 0:
        return np.ones(0, bool)
    width = 0.5 * BAND_GAP
    edges = np.arange(float(rng.min()), float(rng.max()) + width + 1e-9, width)
    counts, _ = np.histogram(rng, bins=edges)
    empty = counts <= BAND_SPARSE * len(rng)
    label = np.zeros(len(counts), np.int64)
    band, run = 0, 0
    for k in range(len(counts)):  # a run of >= 2 empty bins (BAND_GAP) ends a band
        run = run + 1 if empty[k] else 0
        if run == 2:
            band += 1
        label[k] = band
    which = label[np.clip(np.searchsorted(edges, rng, side="right") - 1, 0, len(counts) - 1)]
    top = v0 + BAND_TOP * (v1 - v0)
    for b in range(band + 1):
        mask = which == b
        if mask.sum() >= BAND_MIN_SHARE * len(rng) and rows[mask].min() <= top:
            return mask
    return np.ones(len(rng), bool)


@dataclass(frozen=True)
class GoalLook:
    """What one look of GoalVLM at a view found (`vlm_locate`)."""

    point: tuple[float, float] | None
    """The goal's world (x, y), metres; None when not located this time."""
    chosen: Candidate | None
    """The marker GoalVLM chose (None: "not really there", or no marker offered)."""
    candidates: list[Candidate]
    """The dense-ray markers offered (none when no floor in front of the robot is free)."""
    present: bool
    """GoalVLM says the goal is in the view: it chose a marker, or (no marker to offer) it
    answered the marker-free look with 1."""
    span: tuple[tuple[float, float], tuple[float, float]] | None = None
    """The located object's visible width (BoxFix.span) when the box located it."""

    @property
    def rejects(self) -> bool:
        """GoalVLM says "not really there" to markers on free floor: the view's clusters may be
        dropped. A "no" to the marker-free look drops nothing: with no floor in front of the
        robot free, what blocks it may hide the object."""
        return not self.present and bool(self.candidates)


def vlm_locate(vlm, rec, proposer: ActionProposer, view: CameraView, nav, pose: Pose2D,
               goal: str) -> GoalLook:
    """GoalVLM on one view: dense-ray markers, the VLM picks the one at the goal and boxes the
    goal. The point is the box's depth (`box_point`) when the reply has a usable box, else the
    marker's end point (where its ray meets the first obstacle: for a goal behind furniture,
    the furniture's front, short of the goal by the furniture's depth) when that lies at the
    box (or there is no box); else None (the goal is there, but not located this time). With
    no floor free in front of the robot there are no markers (WMNav then has nothing to ask):
    GoalVLM is asked the marker-free look (template goal_look: 1 = there, with its box; 0 =
    not really there; parsed as a goal_action of one marker), so that a goal standing behind
    other furniture (a TV on a stand), approached to where the stand hides the floor, is still
    confirmed and located, and a stop there is confirmed by a look (beyond WMNav)."""
    rec.goal_located_by, rec.goal_low, rec.goal_far_point = "", None, None
    cands = proposer.propose_goal(nav, view, pose)
    if cands:
        rgb, markers = draw_markers(view.rgb, cands)
        act = vlm.ask(rec, "goal_action", "goal_action",
                      [VLMImage(rgb, view.semantic, view.labels, tuple(markers), "goal markers")],
                      n_markers=len(cands), goal=goal)
        chosen = next((c for c in cands if c.number == act.action), None)
        present = chosen is not None
    else:
        act = vlm.ask(rec, "goal_action", "goal_look",
                      [VLMImage(view.rgb, view.semantic, view.labels, (), "goal look")], n_markers=1, goal=goal)
        chosen, present = None, act.action == 1
    rec.choice = act.action
    if not present:
        return GoalLook(None, None, cands, False)
    fix = box_point(view, pose, act.box, BOX_SCALE) if act.box is not None else None
    rec.goal_box = list(act.box) if act.box is not None else None
    if fix is not None and fix.far:  # seen, but farther than depth reaches: a bearing, no point
        rec.goal_located_by, rec.goal_far_point = "far", fix.point
        return GoalLook(None, chosen, cands, True)
    if fix is not None:
        rec.goal_located_by = "box"
        rec.goal_low = fix.low
        return GoalLook(fix.point, chosen, cands, True, fix.span)
    if chosen is None or (act.box is not None and not _near_box(chosen, act.box, view)):
        return GoalLook(None, chosen, cands, True)  # boxed away from every marker and out of depth range
    rec.goal_located_by = "marker"
    return GoalLook(chosen.endpoint(pose), chosen, cands, True)


BOX_MARGIN = 0.1
"""A marker locates a boxed goal whose depth is unusable only when its end point lies within
the box grown by this fraction of the image width on every side."""


def _box_pixels(box: tuple[int, int, int, int], view: CameraView, scale: int) -> tuple[int, int, int, int]:
    """Pixel bounds (u0, v0, u1, v1), end-exclusive and at least one pixel wide, of a box on a
    0..scale grid of the view's image."""
    h, w = view.depth.shape
    u0, v0 = int(box[0] * w / scale), int(box[1] * h / scale)
    return u0, v0, max(u0 + 1, int(math.ceil(box[2] * w / scale))), max(v0 + 1, int(math.ceil(box[3] * h / scale)))


def _near_box(c: Candidate, box: tuple[int, int, int, int], view: CameraView) -> bool:
    u0, v0, u1, v1 = _box_pixels(box, view, BOX_SCALE)
    m = BOX_MARGIN * view.depth.shape[1]
    return u0 - m <= c.u <= u1 + m and v0 - m <= c.v <= v1 + m


def sighting_blind_range(rec, view: CameraView) -> float:
    """GoalCluster.blind_range of the sighting `vlm_locate` just recorded in `rec`: within it
    the boxed object is above the image (CameraSpec.out_of_view_below of its lower edge); 0
    for a sighting not located by a box."""
    if rec.goal_located_by != "box" or rec.goal_low is None:
        return 0.0
    return view.spec.out_of_view_below(rec.goal_low)
