"""Small hand-built houses for tests, benchmarks and examples.

Three rooms: an L-shaped (non-convex) living room, a bedroom east of it and a bathroom in
the L's notch, joined by two doors; one or more objects of every goal category and a few
distractors. World metres, yaw radians CCW from +x.
"""

from __future__ import annotations

import math

from ..house.validate import validate_house
from ..house.model import Door, House, HouseObject, Room, Wall

Pt = tuple[float, float]


def _on_segment(q: Pt, a: Pt, b: Pt, tol: float = 1e-6) -> bool:
    cross = (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0])
    dot = (q[0] - a[0]) * (b[0] - a[0]) + (q[1] - a[1]) * (b[1] - a[1])
    return abs(cross) <= tol and -tol <= dot <= math.dist(a, b) ** 2 + tol


def walls_for(rooms: tuple[Room, ...], doors: tuple[Door, ...]) -> tuple[Wall, ...]:
    """One wall face per room polygon edge, with an opening wherever a door lies on it."""
    walls = []
    for room in rooms:
        n = len(room.polygon)
        for k in range(n):
            a, b = room.polygon[k], room.polygon[(k + 1) % n]
            length = math.dist(a, b)
            ux, uy = (b[0] - a[0]) / length, (b[1] - a[1]) / length
            openings = []
            for d in doors:
                if room.id in d.rooms and _on_segment(d.p0, a, b) and _on_segment(d.p1, a, b):
                    s0 = (d.p0[0] - a[0]) * ux + (d.p0[1] - a[1]) * uy
                    s1 = (d.p1[0] - a[0]) * ux + (d.p1[1] - a[1]) * uy
                    openings.append((min(s0, s1), max(s0, s1), d.height))
            walls.append(Wall(f"{room.id}_w{k}", room.id, a, b, tuple(sorted(openings))))
    return tuple(walls)


def demo_house() -> House:
    """The demo house (about 10 x 7 m)."""
    rooms = (
        Room("living", "living_room", ((0, 0), (6, 0), (6, 4), (3, 4), (3, 7), (0, 7))),
        Room("bed", "bedroom", ((6, 0), (10, 0), (10, 4), (6, 4))),
        Room("bath", "bathroom", ((3, 4), (6, 4), (6, 7), (3, 7))),
    )
    doors = (
        Door("d_living_bed", ("living", "bed"), (6.0, 1.5), (6.0, 2.5), 2.1),
        Door("d_living_bath", ("living", "bath"), (4.0, 4.0), (5.0, 4.0), 2.1),
    )
    q = math.pi / 2
    objects = (
        HouseObject("sofa_0", "sofa", (2.0, 0.5, 0.425), (2.0, 0.9, 0.85), math.pi, "living"),
        HouseObject("tv_0", "tv_monitor", (1.5, 6.8, 0.5), (1.2, 0.3, 1.0), 0.0, "living"),
        HouseObject("table_0", "table", (4.5, 2.0, 0.375), (1.2, 0.8, 0.75), 0.0, "living"),
        HouseObject("chair_0", "chair", (4.5, 3.0, 0.45), (0.5, 0.5, 0.9), 0.0, "living"),
        HouseObject("chair_1", "chair", (3.5, 2.0, 0.45), (0.5, 0.5, 0.9), q, "living"),
        HouseObject("plant_0", "plant", (0.4, 3.6, 0.55), (0.5, 0.5, 1.1), 0.0, "living"),
        HouseObject("shelf_0", "shelf", (0.2, 5.5, 0.9), (0.8, 0.3, 1.8), q, "living"),
        HouseObject("bed_0", "bed", (8.95, 2.0, 0.5), (1.6, 2.0, 1.0), -q, "bed"),
        HouseObject("dresser_0", "dresser", (7.2, 3.72, 0.45), (1.0, 0.45, 0.9), 0.0, "bed"),
        HouseObject("toilet_0", "toilet", (5.3, 6.6, 0.4), (0.4, 0.7, 0.8), 0.0, "bath"),
        HouseObject("cabinet_0", "cabinet", (3.25, 5.5, 0.4), (0.5, 0.4, 0.8), q, "bath"),
    )
    house = House("demo", rooms, walls_for(rooms, doors), doors, objects, start=(4.5, 0.9, 0.0),
                  source={"generator": {"name": "demo_house"}})
    validate_house(house)
    return house


def box_house(width: float = 6.0, depth: float = 5.0, objects: tuple[HouseObject, ...] = (),
              room_type: str = "living_room", start: tuple[float, float, float] | None = None,
              house_id: str = "box") -> House:
    """One rectangular room [0, width] x [0, depth] (metres) with the given objects; the start
    defaults to the room centre facing +x."""
    room = Room("r0", room_type, ((0.0, 0.0), (width, 0.0), (width, depth), (0.0, depth)))
    house = House(house_id, (room,), walls_for((room,), ()), (), tuple(objects),
                  start=start or (width / 2.0, depth / 2.0, 0.0), source={"generator": {"name": "box_house"}})
    validate_house(house)
    return house
