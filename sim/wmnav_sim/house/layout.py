"""Doors and walls for the procedural house generator, on a plan of room rectangles.

Doors are put on shared sides long enough for a door plus jambs: a spanning tree over rooms
(Kruskal on weights that prefer hallway and public-room connections and avoid doors between
bedrooms; bathrooms are attached as leaves by their best door whenever the other rooms
connect without them), plus a few extra doors between public rooms. Walls are one face per room side segment; segments are split where the neighbour
changes, and both faces of a shared segment have the same p0/p1 and the same openings.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .floorplan import EPS, PUBLIC, Rect, plan_rects, room_types, snap, transform
from .model import Door, Wall

if TYPE_CHECKING:
    from .generator_config import GeneratorConfig


@dataclass(frozen=True)
class RoomPlan:
    id: str
    """Room id, e.g. "room_3"."""
    type: str
    """One of model.ROOM_TYPES."""
    rect: Rect
    """Floor rectangle up to the wall centre lines, world metres."""


@dataclass(frozen=True)
class SharedSide:
    """The segment two rooms share, on the wall centre line."""

    a: int
    """Index of the room below (for a segment along x) or left of (along y) the segment."""
    b: int
    """Index of the room on the other side."""
    vertical: bool
    """True for a segment along y (at constant x), False for one along x."""
    at: float
    """The constant coordinate (x if vertical, else y), metres."""
    lo: float
    """Start of the segment along its axis, metres (p0)."""
    hi: float
    """End of the segment along its axis, metres (p1)."""

    @property
    def length(self) -> float:
        return self.hi - self.lo

    def point(self, s: float) -> tuple[float, float]:
        """World point at s metres from p0."""
        return (self.at, self.lo + s) if self.vertical else (self.lo + s, self.at)

    def side_of(self, room: int) -> int:
        """Side index of this segment in `room`'s rectangle (see SIDES)."""
        first = room == self.a
        if self.vertical:
            return 1 if first else 3
        return 2 if first else 0


SIDES = ("south", "east", "north", "west")
"""Side indices of a room rectangle: 0 at y0, 1 at x1, 2 at y1, 3 at x0."""


@dataclass(frozen=True)
class DoorPlan:
    """A door opening on a shared side."""

    side: int
    """Index into Layout.shared."""
    s0: float
    """Opening start, metres from the shared segment's p0."""
    s1: float
    """Opening end, metres from p0."""


@dataclass
class Layout:
    """Rooms, the sides they share and the doors, before furnishing."""

    rooms: list[RoomPlan]
    """Rooms; their index is used everywhere below."""
    shared: list[SharedSide]
    """Every segment shared by two rooms."""
    doors: list[DoorPlan]
    """Door openings, at most one per shared side."""

    def door_intervals(self, room: int) -> list[tuple[int, float, float]]:
        """Doors of a room as (side index, lo, hi): world coordinate range along that side."""
        out = []
        for d in self.doors:
            sh = self.shared[d.side]
            if room in (sh.a, sh.b):
                out.append((sh.side_of(room), sh.lo + d.s0, sh.lo + d.s1))
        return out

    def build_doors(self, height: float) -> tuple[Door, ...]:
        out = []
        for k, d in enumerate(self.doors):
            sh = self.shared[d.side]
            out.append(Door(f"door_{k}", (self.rooms[sh.a].id, self.rooms[sh.b].id),
                            sh.point(d.s0), sh.point(d.s1), height))
        return tuple(out)

    def build_walls(self, door_height: float) -> tuple[Wall, ...]:
        """One face per room side segment; shared segments get a face for each room."""
        openings: dict[int, tuple[tuple[float, float, float], ...]] = {}
        for d in self.doors:
            openings[d.side] = openings.get(d.side, ()) + ((d.s0, d.s1, door_height),)
        walls: list[Wall] = []
        for ri, room in enumerate(self.rooms):
            r = room.rect
            sides = [(False, r.y0, r.x0, r.x1), (True, r.x1, r.y0, r.y1), (False, r.y1, r.x0, r.x1),
                     (True, r.x0, r.y0, r.y1)]
            for side, (vertical, at, lo, hi) in enumerate(sides):
                pieces: list[tuple[float, float, int | None]] = []
                for k, sh in enumerate(self.shared):
                    if ri in (sh.a, sh.b) and sh.side_of(ri) == side:
                        pieces.append((sh.lo, sh.hi, k))
                pieces.sort()
                s = lo
                full: list[tuple[float, float, int | None]] = []
                for a, b, k in pieces:
                    if a > s + EPS:
                        full.append((s, a, None))
                    full.append((a, b, k))
                    s = max(s, b)
                if hi > s + EPS:
                    full.append((s, hi, None))
                for a, b, k in full:
                    p0 = (at, a) if vertical else (a, at)
                    p1 = (at, b) if vertical else (b, at)
                    walls.append(Wall(f"wall_{len(walls)}", room.id, p0, p1, openings.get(k, ()) if k is not None else ()))
        return tuple(walls)


def _shared_sides(rects: list[Rect]) -> list[SharedSide]:
    out = []
    for i in range(len(rects)):
        for j in range(i + 1, len(rects)):
            a, b = rects[i], rects[j]
            for first, second in ((a, b), (b, a)):
                lo_i, hi_i = (i, j) if first is a else (j, i)
                if abs(first.x1 - second.x0) < EPS:
                    lo, hi = max(first.y0, second.y0), min(first.y1, second.y1)
                    if hi - lo > EPS:
                        out.append((lo_i, hi_i, True, first.x1, lo, hi))
                if abs(first.y1 - second.y0) < EPS:
                    lo, hi = max(first.x0, second.x0), min(first.x1, second.x1)
                    if hi - lo > EPS:
                        out.append((lo_i, hi_i, False, first.y1, lo, hi))
    # Store with `a` the room below/left of the segment, so side_of() is a lookup.
    return [SharedSide(a, b, v, at, lo, hi) for a, b, v, at, lo, hi in out]


_PAIR_WEIGHT = {
    frozenset(("living_room", "kitchen")): 1.5, frozenset(("living_room", "dining_room")): 1.2,
    frozenset(("kitchen", "dining_room")): 1.2, frozenset(("living_room", "bedroom")): 3.0,
    frozenset(("living_room", "bathroom")): 3.5, frozenset(("bedroom", "bathroom")): 3.0,
    frozenset(("bedroom",)): 6.0, frozenset(("bathroom",)): 9.0,
}


def _weight(t1: str, t2: str) -> float:
    if "hallway" in (t1, t2):
        return 1.0
    return _PAIR_WEIGHT.get(frozenset((t1, t2)), 5.0)


def _choose_doors(rooms: list[RoomPlan], shared: list[SharedSide], rng: np.random.Generator,
                  cfg: GeneratorConfig) -> list[DoorPlan] | None:
    need = cfg.door_width + 2.0 * cfg.door_jamb
    cand = [k for k, sh in enumerate(shared) if sh.length >= need - EPS]
    weights = {k: _weight(rooms[shared[k].a].type, rooms[shared[k].b].type) + float(rng.random())
               - 0.1 * min(shared[k].length, 4.0) for k in cand}
    parent = list(range(len(rooms)))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    def kruskal(edges: list[int]) -> list[int]:
        out = []
        for k in sorted(edges, key=lambda k: (weights[k], k)):
            ra, rb = find(shared[k].a), find(shared[k].b)
            if ra != rb:
                parent[ra] = rb
                out.append(k)
        return out

    # Bathrooms are leaves when the other rooms connect among themselves: a tree over the
    # other rooms first, then each bathroom's best door.
    bath = {i for i, r in enumerate(rooms) if r.type == "bathroom"}
    chosen = kruskal([k for k in cand if shared[k].a not in bath and shared[k].b not in bath])
    if len(chosen) == len(rooms) - len(bath) - 1:
        for i in sorted(bath):
            own = [k for k in cand if i in (shared[k].a, shared[k].b)
                   and (shared[k].b if shared[k].a == i else shared[k].a) not in bath]
            if own:
                k = min(own, key=lambda k: (weights[k], k))
                parent[find(shared[k].a)] = find(shared[k].b)
                chosen.append(k)
    chosen += kruskal(cand)  # joins whatever is still apart (bathrooms with no other way)
    if len(chosen) != len(rooms) - 1:
        return None
    for k in cand:
        types = {rooms[shared[k].a].type, rooms[shared[k].b].type}
        if k not in chosen and types <= set(PUBLIC) | {"hallway"} and rng.random() < cfg.extra_door_prob:
            chosen.append(k)
    doors = []
    for k in sorted(chosen):
        length = shared[k].length
        lo = cfg.door_jamb
        hi = max(lo, length - cfg.door_jamb - cfg.door_width)
        u = float(rng.random())
        if u < 0.3:
            s0 = lo + float(rng.uniform(0.0, 0.3))
        elif u < 0.6:
            s0 = hi - float(rng.uniform(0.0, 0.3))
        else:
            s0 = float(rng.uniform(lo, hi))
        s0 = min(max(snap(s0), lo), hi)
        s0 = round(s0, 4)
        doors.append(DoorPlan(k, s0, round(s0 + cfg.door_width, 4)))
    return doors


def plan_layout(n: int, rng: np.random.Generator, cfg: GeneratorConfig) -> Layout | None:
    """A layout for n rooms, or None when this draw gives a room that is too narrow or
    rooms that cannot all be joined by doors (the caller retries with another draw)."""
    types = room_types(n, rng, cfg.hallway_min_rooms)
    rects = transform(plan_rects(types, rng, cfg), rng)
    for t, r in zip(types, rects):
        short, long_ = min(r.w, r.h), max(r.w, r.h)
        if t == "hallway":
            if short < cfg.hallway_width[0] - EPS:
                return None
            continue
        if short < cfg.min_room_side[t] - EPS or long_ / short > cfg.max_aspect:
            return None
    rooms = [RoomPlan(f"room_{i}", t, r) for i, (t, r) in enumerate(zip(types, rects))]
    shared = _shared_sides(rects)
    doors = _choose_doors(rooms, shared, rng, cfg)
    if doors is None:
        return None
    return Layout(rooms, shared, doors)
