"""Reading a semantic label image the way a recogniser would read the picture: which objects
and rooms are in view and how much of each, whether there is floor to move on, and where the
goal is (if it is in view). Only the label ids and their `SemanticLabel`s are used.

Image conventions: (row v, column u), v down; fractions are of the pixels of the image (or
region) read. A pixel of kind "door" (a closed door leaf) blocks like a wall; "robot",
"ceiling" and background pixels count for nothing but the total.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from wmnav_plan.interfaces import SemanticLabel


@dataclass(frozen=True)
class ReadingConfig:
    """Thresholds of scene reading."""

    goal_min_frac: float = 0.002
    """The goal counts as visible from this fraction of the image's pixels (0.2%)."""
    goal_min_pixels: int = 20
    """... and at least this many pixels (guards tiny images and patches)."""
    object_min_frac: float = 0.005
    """An object category counts as seen from this fraction of the image."""
    room_min_frac: float = 0.03
    """A room type counts as seen from this fraction of the image in floor pixels: what is
    visibly there (a plain wall, or a sliver of floor through a doorway, tells a camera
    nothing of the room type)."""
    lower_part: float = 0.5
    """The "lower part" where floor means a way on: this bottom fraction of the rows."""
    bottom_band: float = 0.15
    """The bottom band whose floor tells the room the robot stands in: this fraction of rows."""


@dataclass(frozen=True)
class SceneReading:
    """What one image (or tile, or patch) shows."""

    goal: str
    """The goal category looked for."""
    width: int
    """Image width, pixels."""
    height: int
    """Image height, pixels."""
    object_frac: dict[str, float] = field(default_factory=dict)
    """Object category -> fraction of the image (categories above object_min_frac)."""
    instance_frac: dict[str, float] = field(default_factory=dict)
    """Object instance -> fraction of the image (every instance in view)."""
    room_frac: dict[str, float] = field(default_factory=dict)
    """Room type -> fraction of floor pixels of that room type (above room_min_frac)."""
    bottom_room_frac: dict[str, float] = field(default_factory=dict)
    """Room type -> fraction of the bottom band's pixels that are its floor (where the robot
    stands)."""
    enclosed: float = 0.0
    """Share of columns whose floor, followed upwards from the bottom, ends at a wall, door or
    object (the room is seen to its boundary that way); columns without floor at the bottom
    count as enclosed."""
    floor_room_frac: dict[str, float] = field(default_factory=dict)
    """Room type -> fraction of floor pixels of that room type (any amount)."""
    floor_frac: float = 0.0
    """Fraction of floor pixels (any room, or none)."""
    wall_frac: float = 0.0
    """Fraction of wall (and closed door) pixels."""
    lower_floor_frac: float = 0.0
    """Fraction of floor among the pixels of the lower part (a way on)."""
    lower_blocker: str | None = None
    """What covers most of the lower part when it is not floor: "wall" or an object category."""
    current_room: str | None = None
    """Room type of most floor in the bottom band (the room in front of the robot)."""
    goal_pixels: int = 0
    """Number of goal-category pixels."""
    goal_visible: bool = False
    """The goal is in view (enough pixels)."""
    goal_bottom: float = 0.0
    """Row of the goal's lowest pixel as a fraction of the height (1 = bottom edge; 0 if none)."""
    goal_center: tuple[float, float] | None = None
    """Centroid (u, v) of the goal pixels, in pixels; None when none are in view."""
    goal_base: float = 0.0
    """Where the goal meets the floor, as a fraction of the height (1 = at or below the
    bottom edge; 0 if no goal): per goal column, the first floor row below the goal's lowest
    pixel (the image bottom when no floor follows), the median over the columns. For an object
    on the floor this is its lowest pixel; for one on a wall or a stand (a TV) the floor line
    below it, at about the same distance. Lower = closer."""

    @property
    def goal_frac(self) -> float:
        """Fraction of the image covered by the goal."""
        return self.goal_pixels / max(1, self.width * self.height)

    @property
    def other_rooms(self) -> dict[str, float]:
        """Room types in view other than the current room (seen through a doorway)."""
        return {r: f for r, f in self.room_frac.items() if r != self.current_room}

    @property
    def dominant_room(self) -> str | None:
        """The room type with most floor in view (else most floor + wall), or None."""
        if self.floor_room_frac:
            return max(self.floor_room_frac, key=self.floor_room_frac.__getitem__)
        if self.room_frac:
            return max(self.room_frac, key=self.room_frac.__getitem__)
        return None

    def with_goal_visible(self, visible: bool) -> SceneReading:
        """A copy that claims the goal is (or is not) in view; a claimed sighting without goal
        pixels has no geometry (a hallucination)."""
        if visible == self.goal_visible:
            return self
        return replace(self, goal_visible=visible)


def split_tiles(image: np.ndarray, rows: int, cols: int) -> list[np.ndarray]:
    """The rows x cols equal tiles of a mosaic, row-major. Raises ValueError when the image is
    smaller than the grid."""
    h, w = image.shape[:2]
    th, tw = h // rows, w // cols
    if th < 1 or tw < 1:
        raise ValueError(f"a {w}x{h} image cannot hold a {rows}x{cols} mosaic")
    return [image[r * th:(r + 1) * th, c * tw:(c + 1) * tw] for r in range(rows) for c in range(cols)]


def _id_counts(region: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ids present, pixel count of each); bincount for small non-negative ids (fast)."""
    flat = region.ravel()
    if flat.size and flat.min() >= 0 and flat.max() < 1 << 16:
        counts = np.bincount(flat)
        ids = np.flatnonzero(counts)
        return ids, counts[ids]
    return np.unique(flat, return_counts=True)


def _goal_ids(labels: dict[int, SemanticLabel], goal: str) -> list[int]:
    return [i for i, lab in labels.items() if lab.kind == "object" and lab.category == goal]


def _blocker_name(lab: SemanticLabel) -> str | None:
    if lab.kind in ("wall", "door"):
        return "wall"
    if lab.kind == "object":
        return lab.category or "object"
    return None


def read_scene(semantic: np.ndarray, labels: dict[int, SemanticLabel], goal: str,
               config: ReadingConfig | None = None) -> SceneReading:
    """Read a semantic image (int label ids; ids missing from `labels` count as background)."""
    cfg = config or ReadingConfig()
    sem = np.asarray(semantic)
    if sem.ndim != 2 or sem.size == 0:
        raise ValueError(f"a semantic image must be a non-empty 2-D array, got shape {sem.shape}")
    h, w = sem.shape
    n = float(h * w)
    ids, counts = _id_counts(sem)

    objects: dict[str, float] = {}
    instances: dict[str, float] = {}
    rooms: dict[str, float] = {}
    floor_rooms: dict[str, float] = {}
    floor = wall = 0.0
    for i, c in zip(ids.tolist(), counts.tolist()):
        lab = labels.get(i)
        if i == 0 or lab is None:
            continue
        f = c / n
        if lab.kind == "object":
            cat = lab.category or "other"
            objects[cat] = objects.get(cat, 0.0) + f
            if lab.instance is not None:
                instances[lab.instance] = instances.get(lab.instance, 0.0) + f
        elif lab.kind == "floor":
            floor += f
            if lab.room_type:
                floor_rooms[lab.room_type] = floor_rooms.get(lab.room_type, 0.0) + f
                rooms[lab.room_type] = rooms.get(lab.room_type, 0.0) + f
        elif lab.kind in ("wall", "door"):
            wall += f

    lower = sem[int(round(h * (1.0 - cfg.lower_part))):]
    lower_floor, blocker = _lower_part(lower, labels)
    band = sem[min(h - 1, int(round(h * (1.0 - cfg.bottom_band)))):]
    bottom = _floor_room_fractions(band, labels)
    current = max(bottom, key=bottom.__getitem__) if bottom else None

    gmask = np.isin(sem, _goal_ids(labels, goal))
    gpix = int(gmask.sum())
    gbottom, center, base = 0.0, None, 0.0
    if gpix:
        vs, us = np.nonzero(gmask)
        gbottom = (float(vs.max()) + 1.0) / h
        center = (float(us.mean()), float(vs.mean()))
        base = float(np.median(floor_line_below(sem, gmask, labels)[1])) / h
    visible = gpix >= cfg.goal_min_pixels and gpix >= cfg.goal_min_frac * n
    return SceneReading(
        goal=goal, width=w, height=h,
        object_frac={k: v for k, v in objects.items() if v >= cfg.object_min_frac},
        instance_frac=instances,
        room_frac={k: v for k, v in rooms.items() if v >= cfg.room_min_frac},
        floor_room_frac=floor_rooms, floor_frac=floor, wall_frac=wall,
        lower_floor_frac=lower_floor, lower_blocker=blocker, current_room=current,
        bottom_room_frac=bottom, enclosed=_enclosed(sem, labels),
        goal_pixels=gpix, goal_visible=visible, goal_bottom=gbottom, goal_center=center, goal_base=base,
    )


def floor_line_below(sem: np.ndarray, gmask: np.ndarray, labels: dict[int, SemanticLabel]) -> tuple[np.ndarray, np.ndarray]:
    """(columns, rows): for each column holding goal pixels, the first floor row below the
    goal's lowest pixel there (the height when no floor follows): where the goal, or what it
    stands or hangs on, meets the floor."""
    h = sem.shape[0]
    cols = np.flatnonzero(gmask.any(axis=0))
    low = h - 1 - np.argmax(gmask[::-1, cols], axis=0)  # lowest goal row per column
    floor_ids = [i for i, lab in labels.items() if lab.kind == "floor"]
    below = np.isin(sem[:, cols], floor_ids) & (np.arange(h)[:, None] > low[None, :])
    return cols, np.where(below.any(axis=0), np.argmax(below, axis=0), h)


def _lower_part(lower: np.ndarray, labels: dict[int, SemanticLabel]) -> tuple[float, str | None]:
    """(floor fraction, name of the largest non-floor thing) of the lower part."""
    if lower.size == 0:
        return 0.0, None
    ids, counts = _id_counts(lower)
    floor = 0
    blockers: dict[str, int] = {}
    for i, c in zip(ids.tolist(), counts.tolist()):
        lab = labels.get(i)
        if lab is None or i == 0:
            continue
        if lab.kind == "floor":
            floor += c
        elif (name := _blocker_name(lab)) is not None:
            blockers[name] = blockers.get(name, 0) + c
    blocker = max(blockers, key=blockers.__getitem__) if blockers else None
    return floor / lower.size, blocker


def _floor_room_fractions(region: np.ndarray, labels: dict[int, SemanticLabel]) -> dict[str, float]:
    """Room type -> fraction of the region's pixels that are its floor."""
    ids, counts = _id_counts(region)
    out: dict[str, float] = {}
    n = max(1, region.size)
    for i, c in zip(ids.tolist(), counts.tolist()):
        lab = labels.get(i)
        if lab is not None and lab.kind == "floor" and lab.room_type:
            out[lab.room_type] = out.get(lab.room_type, 0.0) + c / n
    return out


def _enclosed(sem: np.ndarray, labels: dict[int, SemanticLabel]) -> float:
    """SceneReading.enclosed: per column, the floor run from the bottom up ends at a wall,
    door or object (not at background: open space beyond the rendered scene)."""
    h, w = sem.shape
    floor_ids = [i for i, lab in labels.items() if lab.kind == "floor"]
    bound_ids = [i for i, lab in labels.items() if lab.kind in ("wall", "door", "object")]
    is_floor = np.isin(sem, floor_ids)
    # rows above the floor run that starts at the bottom: the first non-floor row from below
    run_top = h - np.argmin(is_floor[::-1], axis=0)  # index of the first non-floor row above the run
    all_floor = is_floor.all(axis=0)
    cols = np.arange(w)
    above = np.clip(run_top - 1, 0, h - 1)
    hit = np.isin(sem[above, cols], bound_ids)
    no_floor_at_bottom = ~is_floor[h - 1]
    bounded = (no_floor_at_bottom | hit) & ~all_floor
    return float(bounded.mean()) if w else 0.0


def read_patch(semantic: np.ndarray, labels: dict[int, SemanticLabel], goal: str, u: float, v: float,
               radius: int, config: ReadingConfig | None = None) -> SceneReading:
    """Read the square patch of half-size `radius` pixels around (u, v), clipped to the image.
    Raises ValueError when (u, v) lies outside the image."""
    sem = np.asarray(semantic)
    h, w = sem.shape[:2]
    if not (0 <= u < w and 0 <= v < h):
        raise ValueError(f"point ({u:.1f}, {v:.1f}) outside the {w}x{h} image")
    cu, cv_ = int(u), int(v)
    patch = sem[max(0, cv_ - radius):cv_ + radius + 1, max(0, cu - radius):cu + radius + 1]
    cfg = replace(config or ReadingConfig(), goal_min_pixels=1, goal_min_frac=0.0, room_min_frac=0.0,
                  object_min_frac=0.0)
    return read_scene(patch, labels, goal, cfg)


def goal_distances(semantic: np.ndarray, labels: dict[int, SemanticLabel], goal: str,
                   points: list[tuple[float, float]]) -> list[float]:
    """Pixel distance from each (u, v) to the goal: to the nearest goal pixel or point of the
    floor line below it (`floor_line_below`; a ray ends there under a TV on a wall); inf when
    the goal is not in view. Raises ValueError for a point outside the image."""
    sem = np.asarray(semantic)
    gmask = np.isin(sem, _goal_ids(labels, goal))
    h, w = sem.shape[:2]
    for u, v in points:
        if not (0 <= u < w and 0 <= v < h):
            raise ValueError(f"point ({u:.1f}, {v:.1f}) outside the {w}x{h} image")
    if not gmask.any():
        return [float("inf")] * len(points)
    target = gmask.copy()
    cols, rows = floor_line_below(sem, gmask, labels)
    keep = rows < h
    target[rows[keep], cols[keep]] = True
    dist = cv2.distanceTransform(np.where(target, 0, 255).astype(np.uint8), cv2.DIST_L2, 5)
    return [float(dist[int(v), int(u)]) for u, v in points]


def goal_box(semantic: np.ndarray, labels: dict[int, SemanticLabel], goal: str, near: tuple[float, float],
             scale: int) -> tuple[int, int, int, int] | None:
    """The box of the goal instance in view whose pixels (or the floor line below them) come
    nearest to the image point `near` (u, v): (left, top, right, bottom) on a 0..scale grid of
    both axes; None when no goal is in view. What a VLM asked to box "the goal you mean" gives."""
    sem = np.asarray(semantic)
    h, w = sem.shape[:2]
    best = None
    for k in _goal_ids(labels, goal):
        mask = sem == k
        if not mask.any():
            continue
        target = mask.copy()
        cols, rows = floor_line_below(sem, mask, labels)
        keep = rows < h
        target[rows[keep], cols[keep]] = True
        vv, uu = np.nonzero(target)
        d = float(np.min(np.hypot(uu - near[0], vv - near[1])))
        if best is None or d < best[0]:
            best = (d, mask)
    if best is None:
        return None
    vv, uu = np.nonzero(best[1])
    box = (uu.min() / w, vv.min() / h, (uu.max() + 1) / w, (vv.max() + 1) / h)
    return tuple(int(round(scale * x)) for x in box)  # type: ignore[return-value]
