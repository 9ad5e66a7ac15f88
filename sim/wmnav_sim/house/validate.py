"""The structural checks every house must pass (ours, generated or imported)."""

from __future__ import annotations

from shapely.geometry import Polygon

from .model import DISTRACTOR_CATEGORIES, GOAL_CATEGORIES, ROOM_TYPES, House, HouseError


def validate_house(house: House) -> None:
    """Structural checks every house must pass; raises HouseError with the first problem."""
    if not house.rooms:
        raise HouseError(f"house {house.id}: no rooms")
    ids = [r.id for r in house.rooms]
    if len(set(ids)) != len(ids):
        raise HouseError(f"house {house.id}: duplicate room ids")
    for r in house.rooms:
        if r.type not in ROOM_TYPES:
            raise HouseError(f"house {house.id}: room {r.id} has unknown type {r.type!r} (known: {', '.join(ROOM_TYPES)})")
        if len(r.polygon) < 3 or not Polygon(r.polygon).is_valid or Polygon(r.polygon).area <= 0.0:
            raise HouseError(f"house {house.id}: room {r.id} has an invalid floor polygon")
    room_ids = set(ids)
    for w in house.walls:
        if w.room_id is not None and w.room_id not in room_ids:
            raise HouseError(f"house {house.id}: wall {w.id} refers to unknown room {w.room_id!r}")
        if w.length <= 0.0:
            raise HouseError(f"house {house.id}: wall {w.id} has zero length")
        for s0, s1, top in w.openings:
            if not (0.0 <= s0 < s1 <= w.length + 1e-6) or top <= 0.0:
                raise HouseError(f"house {house.id}: wall {w.id} has an opening outside the wall ({s0:.2f}-{s1:.2f} m)")
    for dr in house.doors:
        for rid in dr.rooms:
            if rid is not None and rid not in room_ids:
                raise HouseError(f"house {house.id}: door {dr.id} refers to unknown room {rid!r}")
    oids = [o.id for o in house.objects]
    if len(set(oids)) != len(oids):
        raise HouseError(f"house {house.id}: duplicate object ids")
    known = set(GOAL_CATEGORIES) | set(DISTRACTOR_CATEGORIES)
    for o in house.objects:
        if o.category not in known:
            raise HouseError(f"house {house.id}: object {o.id} has unknown category {o.category!r}")
        if min(o.size) <= 0.0:
            raise HouseError(f"house {house.id}: object {o.id} has a non-positive size")
    if house.wall_height <= 0.0 or house.wall_thickness <= 0.0:
        raise HouseError(f"house {house.id}: wall height and thickness must be positive")
