"""The one `House` model used by the generator, the ProcTHOR importer, the pybullet builder,
the top-down picture and the episode tools.

Frame: world x-y horizontal, z up, metres. Headings/yaws are radians, counter-clockwise
from +x (so yaw 0 looks along +x, pi/2 along +y). Polygons are lists of (x, y) vertices,
either orientation. The floor is at z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from wmnav_plan.errors import UserError
from wmnav_plan.vocabulary import GOAL_CATEGORIES, ROOM_TYPES

DISTRACTOR_CATEGORIES: tuple[str, ...] = (
    "table", "cabinet", "fridge", "shelf", "dresser", "counter", "desk", "other",
)
"""Non-goal furniture categories; "other" collects anything an importer cannot map."""

Point = tuple[float, float]


class HouseError(UserError):
    """A house that cannot be used; the message names what is wrong."""


class NoReachableGoalError(HouseError):
    """A well-formed house in which no goal object can be reached from the start (the ProcTHOR
    importer's verdict): a batch skips it rather than stopping."""


@dataclass(frozen=True)
class Room:
    id: str
    """Unique room id within the house."""
    type: str
    """One of ROOM_TYPES."""
    polygon: tuple[Point, ...]
    """Floor polygon, world x-y metres (>= 3 vertices, simple)."""


@dataclass(frozen=True)
class Wall:
    """One face of a wall: the side of a wall segment that belongs to `room_id`.

    Two rooms sharing a wall each have their own face on the same segment; the builder gives
    each face half the wall thickness on its room's side, so pixels of a wall carry the type
    of the room they are seen from.
    """

    id: str
    room_id: str | None
    """Room on whose side this face is; None for a face seen only from outside."""
    p0: Point
    """Segment start, world x-y metres (on the wall's centre line)."""
    p1: Point
    """Segment end, world x-y metres."""
    openings: tuple[tuple[float, float, float], ...] = ()
    """Door holes as (s_start, s_end, top_z): metres along the segment from p0, and the
    height of the hole's top above the floor."""

    @property
    def length(self) -> float:
        return math.dist(self.p0, self.p1)


@dataclass(frozen=True)
class Door:
    id: str
    rooms: tuple[str, str | None]
    """The two rooms the door joins (second None for a door to the outside)."""
    p0: Point
    """One end of the opening on the wall centre line, world x-y metres."""
    p1: Point
    """The other end; |p1 - p0| is the clear width (>= 0.9 m for a usable door)."""
    height: float = 2.1
    """Top of the opening above the floor, metres."""

    @property
    def width(self) -> float:
        return math.dist(self.p0, self.p1)


@dataclass(frozen=True)
class HouseObject:
    id: str
    """Instance id, unique within the house (e.g. "bed_0", or ProcTHOR's object id)."""
    category: str
    """A GOAL_CATEGORIES or DISTRACTOR_CATEGORIES name."""
    center: tuple[float, float, float]
    """Centre of the bounding box, world metres (z up; z - size[2]/2 is its bottom)."""
    size: tuple[float, float, float]
    """Bounding-box extent along the object's local x, y and z axes, metres."""
    yaw: float = 0.0
    """Rotation of the local x axis from world +x, radians CCW. A category's front faces
    its local -y side (headboard at +y for a bed, back at +y for a sofa or chair, a TV screen
    facing -y)."""
    room_id: str | None = None
    """Room the object stands in, if known."""
    source_type: str = ""
    """The type name it came from (e.g. ProcTHOR's "ArmChair"), for the record."""

    @property
    def is_goal(self) -> bool:
        return self.category in GOAL_CATEGORIES

    def footprint(self) -> tuple[Point, ...]:
        """Corners of the bounding box seen from above, world x-y metres, CCW."""
        cx, cy, _ = self.center
        hx, hy = self.size[0] / 2.0, self.size[1] / 2.0
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        corners = ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
        return tuple((cx + c * u - s * v, cy + s * u + c * v) for u, v in corners)

    @property
    def z_range(self) -> tuple[float, float]:
        return self.center[2] - self.size[2] / 2.0, self.center[2] + self.size[2] / 2.0


@dataclass(frozen=True)
class House:
    id: str
    rooms: tuple[Room, ...]
    walls: tuple[Wall, ...]
    doors: tuple[Door, ...]
    objects: tuple[HouseObject, ...]
    start: tuple[float, float, float]
    """A navigable start pose (x, y, yaw) in world metres/radians. The valid start region is
    the navigable free space connected to it (see `wmnav_sim.house.navgrid`)."""
    wall_height: float = 2.7
    """Height of walls and ceiling, metres."""
    wall_thickness: float = 0.1
    """Full thickness of a wall between two rooms, metres."""
    source: dict[str, Any] = field(default_factory=dict)
    """Where the house came from: {"generator": {"seed": ..., ...}} or {"procthor": path}."""

    def room(self, room_id: str) -> Room:
        for r in self.rooms:
            if r.id == room_id:
                return r
        raise HouseError(f"house {self.id}: no room {room_id!r}")

    def objects_of(self, category: str) -> tuple[HouseObject, ...]:
        return tuple(o for o in self.objects if o.category == category)

    def goal_categories(self) -> tuple[str, ...]:
        """Goal categories with at least one instance, in GOAL_CATEGORIES order."""
        present = {o.category for o in self.objects}
        return tuple(c for c in GOAL_CATEGORIES if c in present)

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over all room polygons, metres."""
        xs = [p[0] for r in self.rooms for p in r.polygon]
        ys = [p[1] for r in self.rooms for p in r.polygon]
        return min(xs), min(ys), max(xs), max(ys)
