"""Import ProcTHOR house JSON (the ProcTHOR-10K format) into the `House` model.

Frames. ProcTHOR/Unity is y-up, left-handed, (x, z) horizontal. Unity (x, y, z) maps to our
(x, z, y): swapping two axes turns it into our right-handed z-up frame without mirroring.

Rotations. Unity rotation.y = t degrees turns an object clockwise seen from above: its local
+x points along our (cos t, -sin t), its local +z (Unity forward) along (sin t, cos t). The
assets' *front* is their Unity +z side: in the 60 shared houses every Bed, Sofa, Toilet,
ArmChair, Dresser, Fridge, Television and Painting has its local -z side within 5 cm of a
wall line (floor furniture 0.025 m from it, wall-hung items 0.005 m), while the opposite sign
of t would put the +z side there for every object at 90/270 degrees. Our front is local -y,
so our local x = -unity x, our local y = -unity z and yaw = pi - radians(t), wrapped to
(-pi, pi]. The agent's heading (Unity forward) is pi/2 - radians(t).

Sizes. assets.json gives the box [x, y, z] in Unity local axes (width, height, depth); ours is
(sx, sy, sz) = (x, z, y). `position` is the box centre: floor objects have position.y =
size_y/2 and stand 0.025 m off the wall whatever their depth; with these axes all 556 floor
objects at 90/270 degrees lie inside their room without overlaps (335 would poke out with
the axes swapped).

Doors. boundingBox min.x..max.x is the hole span along wall0 from wall0's first base vertex
(with that reading 223 of 227 doors have no furniture within 0.5 m either side, against 144
measured from wall1's). A door becomes an opening (top = boundingBox.max.y) on both referenced
wall faces and a `Door`; all doors are open holes, windows solid wall. Walls keep their
ProcTHOR ids; "wall|exterior|..." faces get room_id None.

Objects. CATEGORY_MAP gives the category; an unlisted type becomes "other" and is reported.
Wall-hung objects (paintings, TVs) keep their real height, so they block a robot only if they
reach below its height. Objects whose largest extent is below `min_object_extent` (clutter on
receptacles, e.g. cups in full ProcTHOR-10K houses; none in the shared houses) are dropped.
An object whose back enters a wall face (wall_thickness/2 deep) is moved out along its front.

Reachability (`navgrid.build_navgrid`): an off-grid start snaps to the nearest navigable cell
within `start_snap_radius`, else to the nearest cell of the largest component; goal objects with no navigable cell of the start's component
within `goal_reach_distance` of their footprint are removed (repeated until stable, since a
removed object frees space); a house left without a reachable goal raises NoReachableGoalError
(a HouseError).
"""

from __future__ import annotations

import json
import logging
import math
from collections import Counter
from dataclasses import dataclass, field, replace
from functools import lru_cache
from importlib.resources import files
from typing import Any

import numpy as np
from shapely.geometry import Point as ShapelyPoint
from shapely.geometry import Polygon

from wmnav_plan.interfaces import RobotSpec

from .model import Door, House, HouseError, HouseObject, NoReachableGoalError, Point, Room, Wall
from .navgrid import NavGrid, build_navgrid
from .validate import validate_house

logger = logging.getLogger(__name__)

ROOM_TYPE_MAP: dict[str, str] = {
    "bedroom": "bedroom", "bathroom": "bathroom", "kitchen": "kitchen", "livingroom": "living_room",
    "diningroom": "dining_room", "hallway": "hallway", "corridor": "hallway", "hall": "hallway",
}
"""ProcTHOR roomType, lower-cased without spaces/underscores -> our room type."""

CATEGORY_MAP: dict[str, str] = {
    "Bed": "bed", "Toilet": "toilet", "Sofa": "sofa", "Television": "tv_monitor",
    "Chair": "chair", "ArmChair": "chair", "HousePlant": "plant",
    "DiningTable": "table", "CoffeeTable": "table", "SideTable": "table", "Desk": "desk",
    "Dresser": "dresser", "Fridge": "fridge", "ShelvingUnit": "shelf", "CounterTop": "counter",
    "TVStand": "cabinet",
    **{t: "other" for t in (
        "Painting", "GarbageCan", "GarbageBag", "Plunger", "Box", "BaseballBat", "BasketBall",
        "Boots", "Stool", "DogBed", "Cart", "LaundryHamper", "FloorLamp", "WashingMachine",
        "ClothesDryer", "Safe", "RoomDecor", "Ottoman", "Footstool", "VacuumCleaner", "Statue",
        "Vase", "DeskLamp", "Laptop", "Desktop", "Microwave", "Sink", "Toaster", "CoffeeMachine",
        "Dumbbell", "TeddyBear", "TennisRacket", "ShowerCurtain", "Blinds", "Pillow", "Book",
    )},
}
"""ProcTHOR objectType -> our category; types listed as "other" are deliberately so (types
not listed at all also become "other" but are reported as unmapped)."""


@dataclass
class ImportConfig:
    """Settings of the ProcTHOR importer."""

    wall_thickness: float = 0.05
    """Full wall thickness given to the House, metres. ProcTHOR floor furniture stands with its
    back 0.025 m from the wall line, so 0.05 m walls touch it without overlapping."""
    min_object_extent: float = 0.2
    """Objects whose largest box extent is below this are dropped as clutter, metres."""
    resolution: float = 0.05
    """Nav-grid cell size for the reachability checks, metres."""
    robot_radius: float = RobotSpec().radius
    """Robot radius for the reachability checks, metres."""
    robot_height: float = RobotSpec().height
    """Robot height, metres: objects whose bottom is above it do not block."""
    goal_reach_distance: float = 1.0
    """A goal object is reachable when a navigable cell of the start's component lies within
    this distance of its footprint, metres."""
    start_snap_radius: float = 0.5
    """An off-grid start first snaps to the nearest navigable cell within this radius (keeping
    the region ProcTHOR meant), else to the nearest cell of the largest component, metres; 0
    always uses the largest component."""
    min_door_width: float = 0.9
    """Doors narrower than this are reported (not removed), metres."""
    span_tolerance: float = 0.02
    """How far a door span may overshoot its wall before it is an error (it is clipped),
    metres."""


@dataclass
class ImportReport:
    """What the importer changed or noticed in one house (ids are ProcTHOR ids)."""

    house_id: str
    """Id given to the imported house."""
    unmapped_types: dict[str, int] = field(default_factory=dict)
    """objectType -> count of objects of a type not in CATEGORY_MAP, imported as "other"."""
    dropped_small: list[str] = field(default_factory=list)
    """Objects dropped as clutter smaller than min_object_extent, as "id (objectType)"."""
    tilted: list[str] = field(default_factory=list)
    """Objects with a rotation about x or z, imported with their yaw only."""
    pushed_out: int = 0
    """Objects moved out of a wall face (at most wall_thickness/2), usually wall-hung items."""
    clipped_doors: list[str] = field(default_factory=list)
    """Doors whose span overshot its wall by less than span_tolerance and was clipped."""
    narrow_doors: list[tuple[str, float]] = field(default_factory=list)
    """(door id, width m) of doors narrower than min_door_width."""
    outside_doors: int = 0
    """Doors to the outside, kept closed (no hole, no Door): there is no floor beyond them."""
    windows: int = 0
    """Windows, kept as solid wall."""
    start_snapped: tuple[Point, Point] | None = None
    """(given start, snapped start), world x-y metres, when the given start was not navigable."""
    removed_unreachable: list[str] = field(default_factory=list)
    """Goal objects removed as unreachable from the start, as "id (category)"."""
    unreachable_rooms: list[str] = field(default_factory=list)
    """Rooms with no navigable cell connected to the start, as "id (type)"."""
    reachable_area: float = 0.0
    """Navigable area connected to the start, m^2."""

    def repairs(self) -> list[str]:
        """One line per change the importer made to the house."""
        (ax, ay), (bx, by) = self.start_snapped or ((0.0, 0.0), (0.0, 0.0))
        return [text for cond, text in (
            (self.unmapped_types, "unmapped types -> other: "
             + ", ".join(f"{t} x{n}" for t, n in sorted(self.unmapped_types.items()))),
            (self.dropped_small, f"dropped {len(self.dropped_small)} small objects: " + ", ".join(self.dropped_small)),
            (self.tilted, "tilt ignored: " + ", ".join(self.tilted)),
            (self.clipped_doors, "door span clipped: " + ", ".join(self.clipped_doors)),
            (self.start_snapped, f"start snapped {math.hypot(bx - ax, by - ay):.2f} m"),
            (self.removed_unreachable, "removed unreachable goals: " + ", ".join(self.removed_unreachable)),
        ) if cond]

    def warnings(self) -> list[str]:
        """One line per problem noticed but left as it is."""
        return [text for cond, text in (
            (self.narrow_doors, "narrow doors: " + ", ".join(f"{d} {w:.2f} m" for d, w in self.narrow_doors)),
            (self.unreachable_rooms, "unreachable rooms: " + ", ".join(self.unreachable_rooms)),
        ) if cond]

    @property
    def clean(self) -> bool:
        return not self.repairs() and not self.warnings()


@lru_cache(maxsize=1)
def bundled_assets() -> dict[str, Any]:
    """ProcTHOR's assetId -> {"objectType", "size": [x, y, z] (Unity axes, metres)} table,
    shipped with wmnav_sim (from ProcTHOR's asset database, Apache-2.0). Do not modify it."""
    return json.loads((files("wmnav_sim") / "data" / "procthor_assets.json").read_text())


def _get(d: Any, key: str, what: str) -> Any:
    if not isinstance(d, dict):
        raise HouseError(f"{what}: expected an object, got {type(d).__name__}")
    if key not in d:
        raise HouseError(f"{what}: missing key {key!r}")
    return d[key]


def _list(v: Any, what: str) -> list[Any]:
    if not isinstance(v, list):
        raise HouseError(f"{what}: expected a list, got {type(v).__name__}")
    return v


def _num(v: Any, what: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise HouseError(f"{what}: expected a number, got {v!r}") from None
    if not math.isfinite(x):
        raise HouseError(f"{what}: non-finite value {v!r}")
    return x


def _xyz(v: Any, what: str) -> tuple[float, float, float]:
    """A Unity {"x", "y", "z"} dict, as floats in Unity order."""
    return tuple(_num(_get(v, k, what), f"{what}.{k}") for k in ("x", "y", "z"))  # type: ignore[return-value]


def _polygon(pts: Any, what: str) -> tuple[Point, ...]:
    if not isinstance(pts, list) or len(pts) < 3:
        raise HouseError(f"{what}: needs a list of at least 3 vertices")
    poly = tuple((x, z) for x, _y, z in (_xyz(p, f"{what} vertex {k}") for k, p in enumerate(pts)))
    shape = Polygon(poly)
    if not shape.is_valid or shape.area <= 0.0:
        raise HouseError(f"{what}: not a simple polygon with positive area")
    return poly


def _rooms(d: dict[str, Any]) -> list[Room]:
    rooms = []
    for k, r in enumerate(_list(_get(d, "rooms", "house"), "house rooms")):
        rid = str(_get(r, "id", f"room #{k}"))
        rtype = str(_get(r, "roomType", f"room {rid}"))
        ours = ROOM_TYPE_MAP.get(rtype.lower().replace(" ", "").replace("_", ""))
        if ours is None:
            raise HouseError(f"room {rid}: unsupported roomType {rtype!r} (known: {', '.join(sorted(ROOM_TYPE_MAP))})")
        rooms.append(Room(rid, ours, _polygon(_get(r, "floorPolygon", f"room {rid}"), f"room {rid} floorPolygon")))
    if not rooms:
        raise HouseError("house has no rooms")
    return rooms


def _walls(d: dict[str, Any], room_ids: set[str]) -> tuple[dict[str, Wall], float]:
    """Wall faces by ProcTHOR id (no openings yet) and the wall height (metres)."""
    walls: dict[str, Wall] = {}
    height = 0.0
    for k, w in enumerate(_list(_get(d, "walls", "house"), "house walls")):
        wid = str(_get(w, "id", f"wall #{k}"))
        if wid in walls:
            raise HouseError(f"wall {wid}: duplicate id")
        pts = [_xyz(p, f"wall {wid} polygon") for p in _list(_get(w, "polygon", f"wall {wid}"), f"wall {wid} polygon")]
        if len(pts) < 4:
            raise HouseError(f"wall {wid}: polygon needs 4 vertices, has {len(pts)}")
        y0 = min(p[1] for p in pts)
        base = [(p[0], p[2]) for p in pts if p[1] - y0 < 1e-6]
        top = max(p[1] for p in pts)
        if len(base) != 2 or top - y0 <= 0.0 or math.dist(*base) <= 1e-6:
            raise HouseError(f"wall {wid}: polygon is not a vertical rectangle on the floor")
        exterior = wid.split("|")[1:2] == ["exterior"]
        room = None if exterior else str(_get(w, "roomId", f"wall {wid}"))
        if room is not None and room not in room_ids:
            raise HouseError(f"wall {wid}: roomId {room!r} is not a room of the house")
        walls[wid] = Wall(wid, room, base[0], base[1])
        height = max(height, top - y0)
    if not walls:
        raise HouseError("house has no walls")
    return walls, height


def _span_on(wall: Wall, a: Point, b: Point, what: str) -> tuple[float, float]:
    """Arc-length span of segment a-b projected on a wall (metres from p0), checked collinear."""
    length = wall.length
    ux, uy = (wall.p1[0] - wall.p0[0]) / length, (wall.p1[1] - wall.p0[1]) / length
    spans = []
    for px, py in (a, b):
        rx, ry = px - wall.p0[0], py - wall.p0[1]
        if abs(rx * uy - ry * ux) > 0.02:
            raise HouseError(f"{what}: does not lie on wall {wall.id}")
        spans.append(rx * ux + ry * uy)
    return min(spans), max(spans)


def _doors(d: dict[str, Any], walls: dict[str, Wall], cfg: ImportConfig,
           report: ImportReport) -> tuple[list[Door], dict[str, Wall]]:
    doors: list[Door] = []
    holes: dict[str, list[tuple[float, float, float]]] = {}
    for k, x in enumerate(_list(d.get("doors", []), "house doors")):
        did = str(_get(x, "id", f"door #{k}"))
        what = f"door {did}"
        w0, w1 = (walls.get(str(_get(x, key, what))) for key in ("wall0", "wall1"))
        if w0 is None or w1 is None:
            raise HouseError(f"{what}: refers to unknown wall {x['wall0'] if w0 is None else x['wall1']!r}")
        bb = _get(x, "boundingBox", what)
        s0, _, _ = _xyz(_get(bb, "min", f"{what} boundingBox"), f"{what} boundingBox.min")
        s1, top, _ = _xyz(_get(bb, "max", f"{what} boundingBox"), f"{what} boundingBox.max")
        length = w0.length
        if not (-cfg.span_tolerance <= s0 < s1 <= length + cfg.span_tolerance) or top <= 0.0:
            raise HouseError(f"{what}: hole {s0:.2f}-{s1:.2f} m (top {top:.2f} m) does not fit wall {w0.id} "
                             f"of length {length:.2f} m")
        if s0 < 0.0 or s1 > length:
            report.clipped_doors.append(did)
            s0, s1 = max(s0, 0.0), min(s1, length)
        ux, uy = (w0.p1[0] - w0.p0[0]) / length, (w0.p1[1] - w0.p0[1]) / length
        a = (w0.p0[0] + ux * s0, w0.p0[1] + uy * s0)
        b = (w0.p0[0] + ux * s1, w0.p0[1] + uy * s1)
        room0 = str(_get(x, "room0", what))
        room1 = str(_get(x, "room1", what))
        outside = w1.room_id is None or room1 == room0
        report.outside_doors += outside
        if outside:
            # a front door: the house has no floor beyond it, and a robot driving out would
            # explore the void around the house; it stays closed (solid wall, no Door)
            continue
        for wall in {w0.id: w0, w1.id: w1}.values():
            t0, t1 = _span_on(wall, a, b, what)
            holes.setdefault(wall.id, []).append((max(t0, 0.0), min(t1, wall.length), top))
        door = Door(did, (room0, room1), a, b, top)
        if door.width < cfg.min_door_width:
            report.narrow_doors.append((did, door.width))
        doors.append(door)
    out = {wid: replace(w, openings=tuple(sorted(holes[wid]))) if wid in holes else w for wid, w in walls.items()}
    report.windows = len(_list(d.get("windows", []), "house windows"))
    return doors, out


def _flatten(objs: Any, what: str) -> list[dict[str, Any]]:
    """ProcTHOR objects with their `children` (objects on receptacles) flattened."""
    if not isinstance(objs, list):
        raise HouseError(f"{what}: expected a list of objects")
    out = []
    for o in objs:
        out.append(o)
        if isinstance(o, dict) and o.get("children"):
            out.extend(_flatten(o["children"], f"children of object {o.get('id')}"))
    return out


def _objects(d: dict[str, Any], assets: dict[str, Any], rooms: list[Room], cfg: ImportConfig,
             report: ImportReport) -> list[HouseObject]:
    room_shapes = [(r.id, Polygon(r.polygon)) for r in rooms]
    unmapped: Counter[str] = Counter()
    out: list[HouseObject] = []
    for k, o in enumerate(_flatten(d.get("objects", []), "house objects")):
        oid = str(_get(o, "id", f"object #{k}"))
        what = f"object {oid}"
        if any(x.id == oid for x in out):
            raise HouseError(f"{what}: duplicate id")
        asset_id = str(_get(o, "assetId", what))
        entry = assets.get(asset_id)
        if entry is None:
            raise HouseError(f"{what}: unknown assetId {asset_id!r} (not in the ProcTHOR asset table)")
        otype = str(_get(entry, "objectType", f"asset {asset_id}"))
        size = _get(entry, "size", f"asset {asset_id}")
        if not (isinstance(size, list) and len(size) == 3):
            raise HouseError(f"asset {asset_id}: size must be [x, y, z], got {size!r}")
        ux, uy, uz = (_num(s, f"asset {asset_id} size") for s in size)
        if min(ux, uy, uz) <= 0.0:
            raise HouseError(f"asset {asset_id}: non-positive size {size!r}")
        if max(ux, uy, uz) < cfg.min_object_extent:
            report.dropped_small.append(f"{oid} ({otype})")
            continue
        px, py, pz = _xyz(_get(o, "position", what), f"{what} position")
        rx, ry, rz = _xyz(o.get("rotation", {"x": 0, "y": 0, "z": 0}), f"{what} rotation")
        if abs(math.remainder(rx, 360.0)) > 1.0 or abs(math.remainder(rz, 360.0)) > 1.0:
            report.tilted.append(oid)
        category = CATEGORY_MAP.get(otype)
        if category is None:
            unmapped[otype] += 1
            category = "other"
        here = ShapelyPoint(px, pz)
        room_id = next((rid for rid, shape in room_shapes if shape.covers(here)), None)
        out.append(HouseObject(oid, category, (px, pz, py), (ux, uz, uy),
                               math.remainder(math.pi - math.radians(ry), 2.0 * math.pi), room_id, otype))
    report.unmapped_types = dict(unmapped)
    return out


def _push_out(obj: HouseObject, walls: list[Wall], half_t: float) -> HouseObject:
    """Move an object along its front until its back no longer enters a wall face."""
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    back = (-s, c)  # local +y in the world: the back side
    cx, cy, cz = obj.center
    need = 0.0
    for w in walls:
        ux, uy = (w.p1[0] - w.p0[0]) / w.length, (w.p1[1] - w.p0[1]) / w.length
        if abs(ux * back[0] + uy * back[1]) > 0.02:  # back side not parallel to the wall
            continue
        along = (cx - w.p0[0]) * ux + (cy - w.p0[1]) * uy
        if not (0.0 <= along <= w.length):
            continue
        gap = (w.p0[0] - cx) * back[0] + (w.p0[1] - cy) * back[1] - obj.size[1] / 2.0
        if -1e-3 <= gap < half_t - 1e-4:
            need = max(need, half_t - gap)
    if need == 0.0:
        return obj
    return replace(obj, center=(cx - back[0] * need, cy - back[1] * need, cz))


def _start(d: dict[str, Any]) -> tuple[float, float, float]:
    agent = _get(_get(d, "metadata", "house"), "agent", "metadata")
    x, _, z = _xyz(_get(agent, "position", "metadata.agent"), "metadata.agent position")
    ry = _num(_get(_get(agent, "rotation", "metadata.agent"), "y", "metadata.agent rotation"),
              "metadata.agent rotation.y")
    return x, z, math.remainder(math.pi / 2.0 - math.radians(ry), 2.0 * math.pi)


def _grid(house: House, cfg: ImportConfig) -> NavGrid:
    return build_navgrid(house, cfg.resolution, cfg.robot_radius, cfg.robot_height)


def _snap_start(house: House, grid: NavGrid, given: tuple[float, float, float], radius: float,
                report: ImportReport) -> tuple[float, float, float]:
    labels = grid.component_labels()
    if labels.max() == 0:
        raise HouseError(f"house {house.id}: no navigable space for a robot of radius {grid.robot_radius} m")
    if grid.is_navigable(given[0], given[1]):
        return given
    near = grid.nearest_navigable(given[0], given[1], radius) if radius > 0.0 else None
    if near is not None:
        x, y = near
    else:
        counts = np.bincount(labels.ravel())
        counts[0] = 0
        ii, jj = np.nonzero(labels == int(np.argmax(counts)))
        ti, tj = grid.to_cell(given[0], given[1])
        k = int(np.argmin((ii - ti) ** 2 + (jj - tj) ** 2))
        x, y = grid.to_world(int(ii[k]), int(jj[k]))
    report.start_snapped = ((given[0], given[1]), (x, y))
    return x, y, given[2]


def _check_reachability(house: House, cfg: ImportConfig, report: ImportReport) -> House:
    grid = _grid(house, cfg)
    house = replace(house, start=_snap_start(house, grid, house.start, cfg.start_snap_radius, report))
    n_goals = sum(o.is_goal for o in house.objects)
    while True:
        comp = grid.component_mask(house.start[0], house.start[1])
        lost = {o.id for o in house.objects
                if o.is_goal and not (grid.within_of_object(o, cfg.goal_reach_distance) & comp).any()}
        if not lost:
            break
        report.removed_unreachable += [f"{o.id} ({o.category})" for o in house.objects if o.id in lost]
        house = replace(house, objects=tuple(o for o in house.objects if o.id not in lost))
        grid = _grid(house, cfg)  # removed objects free space: check the rest again
    if not any(o.is_goal for o in house.objects):
        why = ("it has no object of a goal category" if n_goals == 0 else
               f"none of its {n_goals} goal objects has a navigable cell within {cfg.goal_reach_distance} m "
               f"in the start's component ({', '.join(report.removed_unreachable)})")
        raise NoReachableGoalError(f"house {house.id}: no reachable goal object: {why}")
    for r in house.rooms:
        mask = np.zeros(grid.shape, dtype=np.uint8)
        grid.fill_polygon(mask, r.polygon)
        if not (comp & (mask == 1)).any():
            report.unreachable_rooms.append(f"{r.id} ({r.type})")
    report.reachable_area = float(comp.sum()) * cfg.resolution ** 2
    return house


def import_procthor_with_report(d: dict[str, Any], house_id: str = "procthor", source_path: str | None = None, *,
                                assets: dict[str, Any] | None = None,
                                config: ImportConfig | None = None) -> tuple[House, ImportReport]:
    """Import a ProcTHOR house dict; returns the House and what was repaired. Raises
    HouseError (naming the element) for bad input or a house with no reachable goal."""
    cfg = config or ImportConfig()
    table = bundled_assets() if assets is None else assets
    report = ImportReport(house_id)
    if not isinstance(d, dict):
        raise HouseError("ProcTHOR house JSON must be an object")
    rooms = _rooms(d)
    walls, height = _walls(d, {r.id for r in rooms})
    doors, walls = _doors(d, walls, cfg, report)
    objects = _objects(d, table, rooms, cfg, report)
    wall_list = list(walls.values())
    moved = [_push_out(o, wall_list, cfg.wall_thickness / 2.0) for o in objects]
    report.pushed_out = sum(a is not b for a, b in zip(objects, moved))
    start = _start(d)
    source: dict[str, Any] = {"procthor": source_path}
    if "roomSpecId" in d["metadata"]:
        source["room_spec"] = str(d["metadata"]["roomSpecId"])
    house = House(house_id, tuple(rooms), tuple(wall_list), tuple(doors), tuple(moved),
                  start=start, wall_height=height, wall_thickness=cfg.wall_thickness,
                  source=source)
    validate_house(house)
    house = _check_reachability(house, cfg, report)
    for line in report.repairs() + report.warnings():
        logger.info("house %s: %s", house_id, line)
    return house, report


def import_procthor(d: dict[str, Any], house_id: str = "procthor", source_path: str | None = None, *,
                    assets: dict[str, Any] | None = None, config: ImportConfig | None = None) -> House:
    """Import a ProcTHOR house dict into a House (see the module docstring); raises HouseError."""
    return import_procthor_with_report(d, house_id, source_path, assets=assets, config=config)[0]
