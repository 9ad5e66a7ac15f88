"""Free-space bookkeeping for furnishing one room of a generated house.

Pieces are axis-aligned (yaw a multiple of pi/2) and described against a wall in "wall
coordinates": `a` along the wall (world x for the south/north walls, world y for east/west)
and `n` the distance from the wall into the room, inside the room's floor rectangle inset by
half the wall thickness. A piece against a wall has its back to the wall and its front
(local -y) facing into the room.

Rules a new piece must meet (`Placer.ok`): its footprint stays in the room, overlaps no
other footprint, enters no keep-clear zone (every door has one: door width plus 0.15 m each
side, `door_clearance` deep; pieces that need access add front or side zones), leaves no
gap of 0.38-0.55 m to a wall or another piece (wide enough for the robot's centre cells, too
narrow to be a passage), and keeps the room traversable: on a raster of the room, the
robot's navigable space stays in one piece that reaches every door.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .floorplan import Rect

if TYPE_CHECKING:
    from .generator_config import GeneratorConfig

SIDE_YAW = (-math.pi, -math.pi / 2.0, 0.0, math.pi / 2.0)
"""Yaw (radians) of a piece against side 0..3 (south, east, north, west) facing into the room."""

GAP = 0.02
"""Minimum gap between two footprints, metres."""

_NARROW = (0.38, 0.55)
"""Gaps between a footprint and another one or a wall in this range (metres) are refused:
wide enough for the robot's centre cells, too narrow to be a passage, they make pockets."""



@dataclass(frozen=True)
class Item:
    """A placed piece of furniture (becomes a model.HouseObject)."""

    category: str
    """A model.GOAL_CATEGORIES or DISTRACTOR_CATEGORIES name."""
    center: tuple[float, float, float]
    """Bounding-box centre, world metres."""
    size: tuple[float, float, float]
    """Extent along the local x, y, z axes, metres."""
    yaw: float
    """Local x axis from world +x, radians CCW."""
    source_type: str
    """Descriptive type, e.g. "double_bed"."""


def gap_between(a: Rect, b: Rect) -> float:
    """Clear distance between two boxes, metres (0 when they touch or overlap)."""
    dx = max(b.x0 - a.x1, a.x0 - b.x1, 0.0)
    dy = max(b.y0 - a.y1, a.y0 - b.y1, 0.0)
    return math.hypot(dx, dy)


def make_item(cat: str, box: Rect, size: tuple[float, float, float], yaw: float, src: str, z0: float = 0.0) -> Item:
    """An item filling a footprint box, standing at height z0 (metres)."""
    cx, cy = box.center
    return Item(cat, (round(cx, 4), round(cy, 4), round(z0 + size[2] / 2.0, 4)), size, yaw, src)


class Placer:
    """Free-space bookkeeping for one room."""

    def __init__(self, rect: Rect, doors: list[tuple[int, float, float]], cfg: GeneratorConfig,
                 rng: np.random.Generator) -> None:
        self.r = rect.inset(cfg.wall_thickness / 2.0)
        self.rng = rng
        self.cfg = cfg
        self.boxes: list[Rect] = []
        self.zones: list[Rect] = [self.box(s, lo - 0.15, hi + 0.15, -0.2, cfg.door_clearance) for s, lo, hi in doors]
        self.items: list[Item] = []
        # Coarse raster of the room for the traversability check (cell centres inside self.r).
        self.res = cfg.grid_resolution
        self.shape = (max(1, int(self.r.h / self.res)), max(1, int(self.r.w / self.res)))
        self.blocked = np.zeros(self.shape, dtype=bool)
        self.door_cells = [self._cells(self.box(s, lo, hi, 0.0, cfg.door_clearance)) for s, lo, hi in doors]

    # -- geometry in wall coordinates ------------------------------------------------------
    def box(self, side: int, a0: float, a1: float, n0: float, n1: float) -> Rect:
        r = self.r
        if side == 0:
            return Rect(a0, r.y0 + n0, a1, r.y0 + n1)
        if side == 1:
            return Rect(r.x1 - n1, a0, r.x1 - n0, a1)
        if side == 2:
            return Rect(a0, r.y1 - n1, a1, r.y1 - n0)
        return Rect(r.x0 + n0, a0, r.x0 + n1, a1)

    def span(self, side: int) -> tuple[float, float]:
        return (self.r.x0, self.r.x1) if side in (0, 2) else (self.r.y0, self.r.y1)

    def across(self, side: int) -> float:
        """Room depth perpendicular to a side, metres."""
        return self.r.h if side in (0, 2) else self.r.w

    def along_of(self, side: int, b: Rect) -> tuple[float, float, float]:
        """(a0, a1, n0) of a world box in this side's wall coordinates."""
        r = self.r
        if side == 0:
            return b.x0, b.x1, b.y0 - r.y0
        if side == 1:
            return b.y0, b.y1, r.x1 - b.x1
        if side == 2:
            return b.x0, b.x1, r.y1 - b.y1
        return b.y0, b.y1, b.x0 - r.x0

    # -- checks ----------------------------------------------------------------------------
    def ok(self, boxes: list[Rect], zones: list[Rect]) -> bool:
        """Whether new footprints and their keep-clear zones fit with what is placed (inside
        the room, no overlaps, no footprint in a zone, no narrow gaps)."""
        r = self.r
        for k, b in enumerate(boxes):
            if not r.contains(b):
                return False
            if any(b.intersects(o.expand(GAP)) for o in self.boxes):
                return False
            if any(b.intersects(z) for z in self.zones) or any(b.intersects(z) for z in zones):
                return False
            if any(b.intersects(o) for o in boxes[k + 1:]):
                return False
            if any(_NARROW[0] < g < _NARROW[1] for g in (b.x0 - r.x0, r.x1 - b.x1, b.y0 - r.y0, r.y1 - b.y1)):
                return False
            if any(_NARROW[0] < gap_between(b, o) < _NARROW[1] for o in self.boxes + boxes[k + 1:]):
                return False
        if any(z.intersects(o) for z in zones for o in self.boxes):
            return False
        return self.traversable(boxes)

    def _cells(self, b: Rect) -> tuple[slice, slice]:
        """Raster cells whose centres lie in a box."""
        r, res = self.r, self.res
        i0 = max(0, math.ceil((b.y0 - r.y0) / res - 0.5))
        i1 = min(self.shape[0], math.floor((b.y1 - r.y0) / res - 0.5) + 1)
        j0 = max(0, math.ceil((b.x0 - r.x0) / res - 0.5))
        j1 = min(self.shape[1], math.floor((b.x1 - r.x0) / res - 0.5) + 1)
        return slice(i0, max(i0, i1)), slice(j0, max(j0, j1))

    def traversable(self, boxes: list[Rect]) -> bool:
        """Whether, with these footprints added, the robot's navigable space in the room
        (walls closed, doors as reachable targets) stays in one piece: the largest connected
        part holds >= 95% of it and reaches every door's keep-clear zone."""
        blocked = self.blocked.copy()
        for b in boxes:
            blocked[self._cells(b)] = True
        free = np.zeros((self.shape[0] + 2, self.shape[1] + 2), dtype=np.uint8)
        free[1:-1, 1:-1] = ~blocked
        dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1] * self.res
        nav = (dist - 0.5 * self.res > self.cfg.robot_radius).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(nav, connectivity=8)
        if n <= 1:
            return False
        areas = stats[1:, cv2.CC_STAT_AREA]
        main = 1 + int(np.argmax(areas))
        if areas[main - 1] < 0.95 * areas.sum():
            return False
        return all(np.any(labels[c] == main) for c in self.door_cells)

    def commit(self, boxes: list[Rect], zones: list[Rect], items: list[Item]) -> None:
        for b in boxes:
            self.blocked[self._cells(b)] = True
        self.boxes += boxes
        self.zones += zones
        self.items += items

    def positions(self, side: int, along: float, prefer: str = "any", n_random: int = 4, margin: float = 0.0) -> list[float]:
        """Candidate a0 values for a piece `along` metres long on a side, in trial order,
        keeping `margin` metres from the side's ends. prefer: "any" (shuffled), "corner"
        (ends, then next to pieces already on this wall), "center", "adjacent" (next to
        pieces on this wall first), "adjacent_only"."""
        lo, hi = self.span(side)
        lo, hi = lo + margin, hi - margin
        if hi - lo < along:
            return []
        corners = [lo, hi - along]
        adjacent = []
        for b in self.boxes:
            a0, a1, n0 = self.along_of(side, b)
            if abs(n0) < 0.05:
                adjacent += [a1 + GAP, a0 - along - GAP]
        adjacent = [a for a in adjacent if lo <= a <= hi - along]
        centre = [(lo + hi - along) / 2.0]
        rand = [float(x) for x in self.rng.uniform(lo, hi - along, n_random)]
        def shuffled(v: list[float]) -> list[float]:
            return [v[int(k)] for k in self.rng.permutation(len(v))]

        if prefer == "corner":
            return shuffled(corners) + shuffled(adjacent)
        if prefer == "center":
            return centre + rand
        if prefer == "adjacent":
            return shuffled(adjacent) + shuffled(corners) + rand
        if prefer == "adjacent_only":
            return shuffled(adjacent)
        return shuffled(corners + centre + adjacent + rand)

    def sides(self, exclude: tuple[int, ...] = ()) -> list[int]:
        return [int(s) for s in self.rng.permutation(4) if int(s) not in exclude]

    # -- generic placements ----------------------------------------------------------------
    def on_wall(self, cat: str, size: tuple[float, float, float], src: str, *, front: float = 0.6,
                lateral: float = 0.0, prefer: str = "any", sides: list[int] | None = None,
                margin: float = 0.0) -> tuple[int, Rect] | None:
        """Put a piece against a wall facing into the room, `front` metres kept clear in front
        of it (widened by `lateral` each side) and at least `margin` from the room's corners;
        returns (side, footprint) or None."""
        sx, sy, _ = size
        sides = sides if sides is not None else self.sides()
        cands = [(side, a0) for side in sides for a0 in self.positions(side, sx, prefer, margin=margin)]
        if prefer == "adjacent":  # next to a piece on any wall before anything else
            first = [(side, a0) for side in sides for a0 in self.positions(side, sx, "adjacent_only", margin=margin)]
            cands = first + cands
        for side, a0 in cands:
            b = self.box(side, a0, a0 + sx, 0.0, sy)
            zones = [self.box(side, a0 - lateral, a0 + sx + lateral, sy, sy + front)] if front > 0 else []
            if self.ok([b], zones):
                self.commit([b], zones, [make_item(cat, b, size, SIDE_YAW[side], src)])
                return side, b
        return None

    def in_open(self, parts: list[tuple[Rect, Item]], clear: float, tries: int = 30, near_centre: bool = False) -> bool:
        """Place a group (footprints relative to its origin) away from walls, `clear` metres
        free all round; returns whether it was placed."""
        x0 = min(b.x0 for b, _ in parts)
        y0 = min(b.y0 for b, _ in parts)
        x1 = max(b.x1 for b, _ in parts)
        y1 = max(b.y1 for b, _ in parts)
        r = self.r
        lo_x, hi_x = r.x0 + clear - x0, r.x1 - clear - x1
        lo_y, hi_y = r.y0 + clear - y0, r.y1 - clear - y1
        if lo_x > hi_x or lo_y > hi_y:
            return False
        cx, cy = (lo_x + hi_x) / 2.0, (lo_y + hi_y) / 2.0
        for k in range(tries):
            if near_centre and k == 0:
                dx, dy = cx, cy
            elif near_centre:
                dx = float(np.clip(self.rng.normal(cx, 0.25 * (hi_x - lo_x) + 0.05), lo_x, hi_x))
                dy = float(np.clip(self.rng.normal(cy, 0.25 * (hi_y - lo_y) + 0.05), lo_y, hi_y))
            else:
                dx, dy = float(self.rng.uniform(lo_x, hi_x)), float(self.rng.uniform(lo_y, hi_y))
            b = Rect(x0 + dx, y0 + dy, x1 + dx, y1 + dy)
            c = b.expand(clear)
            ring = [Rect(c.x0, c.y0, c.x1, b.y0), Rect(c.x0, b.y1, c.x1, c.y1),
                    Rect(c.x0, b.y0, b.x0, b.y1), Rect(b.x1, b.y0, c.x1, b.y1)]
            if self.ok([b], ring):
                items = [replace(it, center=(round(it.center[0] + dx, 4), round(it.center[1] + dy, 4), it.center[2]))
                         for _, it in parts]
                self.commit([b], ring, items)
                return True
        return False
