"""Room rectangles for the procedural house generator: the room-type mix and the plan.

All rooms are axis-aligned rectangles in world metres (x-y, z up) with coordinates on a
5 cm grid, so that rooms sharing a side share it exactly. Two schemes:

- up to `hallway_min_rooms - 1` rooms: a treemap (a slicing tree that splits a rectangular
  footprint in proportion to the rooms' areas, chosen for acceptable room shapes);
- more rooms: a public zone (living room, kitchen, dining room, a treemap) at one end of a
  hallway, with bedrooms and bathrooms in two strips along both sides of it.

The plan is then rotated by a multiple of 90 degrees and possibly mirrored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:
    from .generator_config import GeneratorConfig

GRID = 0.05
"""Layout grid, metres: room corners are multiples of it."""

EPS = 1e-6
"""Tolerance for comparing layout coordinates, metres."""

PUBLIC = ("living_room", "kitchen", "dining_room")
"""Room types of the public zone."""

def snap(v: float) -> float:
    """Round a coordinate to the layout grid (metres)."""
    return round(round(v / GRID) * GRID, 4)


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x0, x1] x [y0, y1], world metres."""

    x0: float
    """Left edge (least x), metres."""
    y0: float
    """Bottom edge (least y), metres."""
    x1: float
    """Right edge (greatest x), metres."""
    y1: float
    """Top edge (greatest y), metres."""

    @property
    def w(self) -> float:
        return self.x1 - self.x0

    @property
    def h(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return self.w * self.h

    @property
    def center(self) -> tuple[float, float]:
        return (self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0

    def polygon(self) -> tuple[tuple[float, float], ...]:
        """Corners, counter-clockwise from (x0, y0)."""
        return ((self.x0, self.y0), (self.x1, self.y0), (self.x1, self.y1), (self.x0, self.y1))

    def inset(self, d: float) -> Rect:
        return Rect(self.x0 + d, self.y0 + d, self.x1 - d, self.y1 - d)

    def expand(self, d: float) -> Rect:
        return Rect(self.x0 - d, self.y0 - d, self.x1 + d, self.y1 + d)

    def intersects(self, o: Rect, eps: float = EPS) -> bool:
        """Whether the interiors overlap (touching edges do not count)."""
        return self.x0 < o.x1 - eps and o.x0 < self.x1 - eps and self.y0 < o.y1 - eps and o.y0 < self.y1 - eps

    def contains(self, o: Rect, eps: float = EPS) -> bool:
        return o.x0 >= self.x0 - eps and o.x1 <= self.x1 + eps and o.y0 >= self.y0 - eps and o.y1 <= self.y1 + eps


# -- room types ---------------------------------------------------------------------------
def room_types(n: int, rng: np.random.Generator, hallway_min_rooms: int) -> list[str]:
    """A plausible mix of room types for an n-room house (n >= 1)."""
    if n == 1:
        return ["living_room" if rng.random() < 0.6 else "bedroom"]
    if n == 2:
        return ["living_room", str(rng.choice(["bedroom", "bedroom", "kitchen", "bathroom"]))]
    if n == 3:
        return ["living_room", "bedroom", "bathroom"] if rng.random() < 0.6 else ["living_room", "kitchen", "bedroom"]
    types = ["living_room", "kitchen", "bedroom", "bathroom"]
    if n >= hallway_min_rooms:
        types.insert(0, "hallway")
    while len(types) < n:
        beds, baths = types.count("bedroom"), types.count("bathroom")
        if "dining_room" not in types and rng.random() < 0.6:
            types.append("dining_room")
        elif baths < math.ceil(beds / 2.0) and rng.random() < 0.7:
            types.append("bathroom")
        else:
            types.append("bedroom")
    return types


# -- rectangles ---------------------------------------------------------------------------
def _leaf_score(t: str, w: float, h: float, cfg: GeneratorConfig) -> float:
    """<= 1 when a w x h room of type t has an acceptable shape; larger is worse."""
    short, long_ = min(w, h), max(w, h)
    if short <= 0:
        return math.inf
    if t == "hallway":
        return cfg.hallway_width[0] / short
    return max(long_ / short / cfg.max_aspect, cfg.min_room_side[t] / short)


def _best_tree(w: float, h: float, items: tuple[tuple[int, float], ...], types: list[str],
               cfg: GeneratorConfig) -> tuple[float, tuple]:
    """The slicing tree over items (in order) that minimises the worst room-shape score of a
    w x h rectangle: (score, tree) with tree = (index,) or (k, vertical_cut, left, right)."""
    if len(items) == 1:
        return _leaf_score(types[items[0][0]], w, h, cfg), (items[0][0],)
    total = sum(a for _, a in items)
    best: tuple[float, tuple] = (math.inf, ())
    acc = 0.0
    for k in range(1, len(items)):
        acc += items[k - 1][1]
        frac = acc / total
        for vertical in ((True, False) if w >= h else (False, True)):
            if vertical:
                s1, t1 = _best_tree(w * frac, h, items[:k], types, cfg)
                s2, t2 = _best_tree(w * (1 - frac), h, items[k:], types, cfg)
            else:
                s1, t1 = _best_tree(w, h * frac, items[:k], types, cfg)
                s2, t2 = _best_tree(w, h * (1 - frac), items[k:], types, cfg)
            score = max(s1, s2)
            if score < best[0] - 1e-9:
                best = (score, (k, vertical, t1, t2))
    return best


def _treemap(x0: float, y0: float, order: list[int], types: list[str], rng: np.random.Generator,
             cfg: GeneratorConfig, out: dict[int, Rect], height: float | None = None,
             accept: Callable[[dict[int, Rect]], bool] | None = None, tries: int = 60) -> None:
    """Lay rooms `order` out in one rectangle with its lower-left corner at (x0, y0) (or its
    lower-right corner, when `height` is given), keeping their order, with the best-shaped
    slicing tree, into `out`.

    Room areas are drawn from cfg.room_area, and the rectangle's aspect ratio (for a given
    height: its width, within -20/+40% of area/height) among a few values; draws are tried
    until one gives acceptable room shapes and passes `accept` (else the best-shaped one seen
    is used). Which part goes to the low side of each cut is drawn at random."""
    if height is None:
        shapes = [("aspect", float(a)) for a in np.linspace(0.5, 2.0, 16)]
    else:
        shapes = [("width", float(f)) for f in np.linspace(0.8, 1.4, 13)]
    best: tuple[float, dict[int, Rect]] | None = None
    for _ in range(tries):
        areas = {i: float(rng.uniform(*cfg.room_area[types[i]])) for i in order}
        items = tuple((i, areas[i]) for i in order)
        total = sum(areas.values())
        kind, v = shapes[int(rng.integers(len(shapes)))]
        w, h = (math.sqrt(total * v), math.sqrt(total / v)) if kind == "aspect" else (total / height * v, height)
        score, tree = _best_tree(w, h, items, types, cfg)
        w, h = snap(w), snap(h)
        rect = Rect(x0 - w, y0, x0, y0 + h) if height is not None else Rect(x0, y0, x0 + w, y0 + h)
        trial: dict[int, Rect] = {}
        _apply_tree(rect, tree, areas, rng, trial)
        if accept is not None and not accept(trial):
            score += 1.0
        if best is None or score < best[0]:
            best = (score, trial)
        if score <= 0.97:
            break
    assert best is not None
    out.update(best[1])


def _tree_area(tree: tuple, areas: dict[int, float]) -> float:
    return areas[tree[0]] if len(tree) == 1 else _tree_area(tree[2], areas) + _tree_area(tree[3], areas)


def _apply_tree(rect: Rect, tree: tuple, areas: dict[int, float], rng: np.random.Generator,
                out: dict[int, Rect]) -> None:
    if len(tree) == 1:
        out[tree[0]] = rect
        return
    _, vertical, first, second = tree
    a1, a2 = _tree_area(first, areas), _tree_area(second, areas)
    if rng.random() < 0.5:
        first, second, a1, a2 = second, first, a2, a1
    frac = a1 / (a1 + a2)
    if vertical:
        cut = snap(rect.x0 + frac * rect.w)
        _apply_tree(Rect(rect.x0, rect.y0, cut, rect.y1), first, areas, rng, out)
        _apply_tree(Rect(cut, rect.y0, rect.x1, rect.y1), second, areas, rng, out)
    else:
        cut = snap(rect.y0 + frac * rect.h)
        _apply_tree(Rect(rect.x0, rect.y0, rect.x1, cut), first, areas, rng, out)
        _apply_tree(Rect(rect.x0, cut, rect.x1, rect.y1), second, areas, rng, out)


def _order(types: list[str], idx: list[int], rng: np.random.Generator) -> list[int]:
    """Public rooms first (kitchen next to dining), then bedrooms each followed by bathrooms."""
    pub = [i for i in idx if types[i] in PUBLIC]
    order = {"living_room": 0, "dining_room": 1, "kitchen": 2}
    pub.sort(key=lambda i: order[types[i]])
    if rng.random() < 0.5:
        pub.reverse()
    beds = [i for i in idx if types[i] == "bedroom"]
    baths = [i for i in idx if types[i] == "bathroom"]
    priv: list[int] = []
    while beds or baths:
        if beds:
            priv.append(beds.pop(0))
        if baths and (not beds or rng.random() < 0.6):
            priv.append(baths.pop(0))
    return pub + priv


def plan_rects(types: list[str], rng: np.random.Generator, cfg: GeneratorConfig) -> list[Rect]:
    areas = [float(rng.uniform(*cfg.room_area[t])) if t != "hallway" else 0.0 for t in types]
    idx = list(range(len(types)))
    out: dict[int, Rect] = {}
    if "hallway" not in types:
        _treemap(0.0, 0.0, _order(types, idx, rng), types, rng, cfg, out)
        return [out[i] for i in idx]
    hall = types.index("hallway")
    hw = snap(float(rng.uniform(*cfg.hallway_width)))
    priv = _order(types, [i for i in idx if types[i] not in PUBLIC and i != hall], rng)
    pub = _order(types, [i for i in idx if types[i] in PUBLIC], rng)
    depth = [snap(float(rng.uniform(*cfg.strip_depth))), snap(float(rng.uniform(*cfg.strip_depth)))]
    strips: list[list[tuple[int, float]]] = [[], []]
    length = [0.0, 0.0]
    for i in priv:
        s = 0 if length[0] <= length[1] else 1
        w = snap(max(areas[i] / depth[s], cfg.min_room_side[types[i]]))
        strips[s].append((i, w))
        length[s] += w
    hall_len = max(length)
    for s in (0, 1):
        if strips[s] and hall_len - length[s] < cfg.max_notch:
            i, w = strips[s][-1]
            strips[s][-1] = (i, round(w + hall_len - length[s], 4))
    y_hall = depth[0]
    for s in (0, 1):
        x = 0.0
        for i, w in strips[s]:
            x1 = round(x + w, 4)
            out[i] = Rect(x, 0.0, x1, y_hall) if s == 0 else Rect(x, round(y_hall + hw, 4), x1, round(y_hall + hw + depth[1], 4))
            x = x1
    y0 = 0.0 if strips[0] else y_hall
    y1 = round(y_hall + hw + depth[1], 4) if strips[1] else round(y_hall + hw, 4)
    out[hall] = Rect(0.0, y_hall, round(hall_len, 4), round(y_hall + hw, 4))
    # The public zone spans the wing's full height, left of x = 0 (its width is chosen
    # there); one public room must have the hallway's whole end for a door.
    hall_rect = out[hall]

    def hall_end_ok(rects: dict[int, Rect]) -> bool:
        need = cfg.door_width + 2.0 * cfg.door_jamb
        return any(abs(r.x1 - hall_rect.x0) < EPS and min(r.y1, hall_rect.y1) - max(r.y0, hall_rect.y0) >= need - EPS
                   for r in rects.values())

    _treemap(0.0, y0, pub, types, rng, cfg, out, height=round(y1 - y0, 4), accept=hall_end_ok)
    return [out[i] for i in idx]


def transform(rects: list[Rect], rng: np.random.Generator) -> list[Rect]:
    """Rotate by k * 90 degrees, maybe mirror, and move the lower-left corner to (0, 0)."""
    k = int(rng.integers(0, 4))
    mirror = bool(rng.random() < 0.5)

    def tf(x: float, y: float) -> tuple[float, float]:
        if mirror:
            x = -x
        for _ in range(k):
            x, y = -y, x
        return x, y

    moved = []
    for r in rects:
        xa, ya = tf(r.x0, r.y0)
        xb, yb = tf(r.x1, r.y1)
        moved.append((min(xa, xb), min(ya, yb), max(xa, xb), max(ya, yb)))
    mx = min(m[0] for m in moved)
    my = min(m[1] for m in moved)
    return [Rect(round(a - mx, 4) + 0.0, round(b - my, 4) + 0.0, round(c - mx, 4) + 0.0, round(d - my, 4) + 0.0)
            for a, b, c, d in moved]
