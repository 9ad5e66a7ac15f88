"""House -> pybullet bodies, with a table of what each body is.

Every call takes an explicit `client` (pybullet physicsClientId); nothing touches the default
client, so several worlds coexist in one process. All bodies are static (mass 0).

What is built (world frame: x-y horizontal, z up, metres; floor at z = 0):
- a ground box (collision only, top at z = 0) under the whole house for the wheels;
- one visual-only floor mesh per room (its polygon, triangulated with a constrained Delaunay
  triangulation so non-convex rooms work), 1 mm above the ground so floor pixels carry the
  room; written as OBJ files into `mesh_dir` (the EGL renderer cannot draw meshes given as
  vertex lists, TinyRenderer draws both);
- one body per wall face: boxes of half the wall thickness on the face's room side, split at
  the openings, with a lintel above each opening up to the wall height;
- a visual-only ceiling slab at the wall height;
- one multibody per object, built from its category proxy (`furniture.proxy_parts`), so a
  segmentation mask gives one id per instance.

Colours are drawn from numpy.random.default_rng([seed, crc32(id)]) per room/object, so the
same house and seed always look the same, and an object's colour does not depend on the rest
of the house.
"""

from __future__ import annotations

import logging
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p
import shapely
from shapely.geometry import Polygon

from wmnav_plan.interfaces import SemanticLabel

from ..house.model import House, HouseError, HouseObject, Wall
from .footprints import wall_pieces, wall_side
from .furniture import Part, proxy_parts

log = logging.getLogger(__name__)

FLOOR_PALETTE: dict[str, tuple[tuple[float, float, float], ...]] = {
    "bedroom": ((0.62, 0.46, 0.30), (0.70, 0.62, 0.52), (0.55, 0.50, 0.58)),
    "bathroom": ((0.82, 0.84, 0.86), (0.70, 0.76, 0.80), (0.88, 0.86, 0.80)),
    "kitchen": ((0.75, 0.72, 0.66), (0.55, 0.55, 0.55), (0.80, 0.70, 0.58)),
    "living_room": ((0.58, 0.40, 0.25), (0.66, 0.54, 0.40), (0.48, 0.36, 0.26)),
    "dining_room": ((0.60, 0.44, 0.28), (0.72, 0.66, 0.58)),
    "hallway": ((0.64, 0.60, 0.54), (0.50, 0.44, 0.38)),
}
"""Floor base colours per room type."""

WALL_PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.93, 0.91, 0.86), (0.86, 0.88, 0.90), (0.90, 0.86, 0.80), (0.82, 0.86, 0.80), (0.92, 0.84, 0.84),
)
"""Wall paint base colours (one per room)."""

FLOOR_Z = 0.001
"""Height of the floor meshes above the ground box, metres (avoids z-fighting)."""


@dataclass
class BuiltWorld:
    """The bodies of one built house in one pybullet client."""

    house: House
    client: int
    """pybullet physicsClientId the bodies live in."""
    labels: dict[int, SemanticLabel] = field(default_factory=dict)
    """pybullet body id -> what it is."""
    ground: int = -1
    floors: dict[str, int] = field(default_factory=dict)
    """room id -> floor body."""
    walls: dict[str, int] = field(default_factory=dict)
    """wall face id -> body."""
    objects: dict[str, int] = field(default_factory=dict)
    """object id -> body."""
    ceiling: int = -1
    colors: dict[int, tuple[tuple[float, float, float, float], ...]] = field(default_factory=dict)
    """body id -> colours of its parts (for the record and determinism checks)."""

    @property
    def obstacles(self) -> frozenset[int]:
        """Bodies a contact with counts: walls and furniture."""
        return frozenset(self.walls.values()) | frozenset(self.objects.values())


def _rng(seed: int, key: str) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(key.encode())])


def _jitter(rng: np.random.Generator, palette, jitter: float = 0.04) -> tuple[float, float, float, float]:
    base = np.asarray(palette[int(rng.integers(len(palette)))])
    c = np.clip(base + rng.uniform(-jitter, jitter, 3), 0, 1)
    return float(c[0]), float(c[1]), float(c[2]), 1.0


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) quaternion of a rotation by `yaw` radians about +z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


# -- floors ------------------------------------------------------------------------------
def triangulate(polygon: Polygon) -> list[tuple[tuple[float, float], ...]]:
    """Triangles (CCW seen from above) covering a simple polygon, possibly non-convex."""
    tris = shapely.constrained_delaunay_triangles(polygon)
    out = []
    for t in getattr(tris, "geoms", [tris]):
        if t.is_empty or t.area <= 1e-12:
            continue
        pts = list(t.exterior.coords)[:3]
        (x0, y0), (x1, y1), (x2, y2) = pts
        if (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0) < 0:
            pts = [pts[0], pts[2], pts[1]]
        out.append(tuple((float(x), float(y)) for x, y in pts))
    return out


def write_floor_obj(path: Path, polygon: Polygon, z: float) -> None:
    """Write the triangulated polygon at height z as a Wavefront OBJ (normals +z)."""
    lines = ["# wmnav floor", "vn 0 0 1"]
    tris = triangulate(polygon)
    if not tris:
        raise HouseError(f"floor polygon cannot be triangulated ({polygon.wkt[:80]})")
    for k, tri in enumerate(tris):
        for x, y in tri:
            lines.append(f"v {x:.6f} {y:.6f} {z:.6f}")
        lines.append(f"f {3 * k + 1}//1 {3 * k + 2}//1 {3 * k + 3}//1")
    path.write_text("\n".join(lines) + "\n")


def _static_body(client: int, col: int, vis: int, pos, orn=(0.0, 0.0, 0.0, 1.0)) -> int:
    """A fixed body of the house (mass 0) as a plain rigid body, not a multibody.

    Bullet updates every multibody's bounds at every physics step, fixed or not; a static
    rigid body costs far less. Measured in generated house 0 (105 static bodies + the robot):
    a physics step took 131 us with multibodies, 33 us with the robot alone."""
    return p.createMultiBody(0.0, col, vis, list(pos), list(orn), useMaximalCoordinates=True, physicsClientId=client)


def _compound_body(client: int, parts: list[Part], pos, orn, collide: bool = True) -> int:
    """One static multibody from primitive parts (object frame at `pos`, `orn`)."""
    types = {"box": p.GEOM_BOX, "cylinder": p.GEOM_CYLINDER, "sphere": p.GEOM_SPHERE}
    kw = dict(
        shapeTypes=[types[q.shape] for q in parts],
        halfExtents=[list(q.half_extents) for q in parts],
        radii=[q.radius for q in parts],
        lengths=[q.length for q in parts],
    )
    positions = [list(q.pos) for q in parts]
    vis = p.createVisualShapeArray(**kw, rgbaColors=[list(q.rgba) for q in parts], visualFramePositions=positions,
                                   physicsClientId=client)
    col = -1
    if collide:
        col = p.createCollisionShapeArray(**kw, collisionFramePositions=positions, physicsClientId=client)
    if vis < 0 or (collide and col < 0):
        raise RuntimeError("pybullet could not create a compound shape")
    return _static_body(client, col, vis, pos, orn)


def _build_wall(client: int, house: House, wall: Wall, rgba) -> tuple[int, list[Part]] | None:
    length = wall.length
    ux, uy = (wall.p1[0] - wall.p0[0]) / length, (wall.p1[1] - wall.p0[1]) / length
    side = wall_side(wall, house)
    q = house.wall_thickness / 4.0                      # half of the face's thickness (t/2)
    parts = [Part("box", ((s1 - s0) / 2.0, q, (z1 - z0) / 2.0), ((s0 + s1) / 2.0 - length / 2.0, side * q, (z0 + z1) / 2.0),
                  rgba) for s0, s1, z0, z1 in wall_pieces(wall, house.wall_height)]
    if not parts:
        return None
    mid = ((wall.p0[0] + wall.p1[0]) / 2.0, (wall.p0[1] + wall.p1[1]) / 2.0, 0.0)
    return _compound_body(client, parts, mid, yaw_quaternion(math.atan2(uy, ux))), parts


def build_house(house: House, client: int, mesh_dir: Path, seed: int = 0) -> BuiltWorld:
    """Create all bodies of `house` in pybullet client `client`; floor meshes go to
    `mesh_dir` (must exist and outlive the client's use of them). Raises HouseError for a
    house that cannot be built."""
    if not house.rooms:
        raise HouseError(f"house {house.id}: no rooms to build")
    world = BuiltWorld(house=house, client=client)
    xmin, ymin, xmax, ymax = house.bounds()
    cx, cy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0
    hx, hy = (xmax - xmin) / 2.0 + 5.0, (ymax - ymin) / 2.0 + 5.0

    # No visual shape: the floor meshes cover every pixel the ground could show (measured: no
    # pixel of depth or label changed in 72 views of 4 houses), and drawing it under them cost
    # ~10 ms of a 320x240 view's ~55 ms (TinyRenderer), with EGL z-fighting to guard against.
    ground_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, 0.05], physicsClientId=client)
    world.ground = _static_body(client, ground_col, -1, (cx, cy, -0.05))
    p.changeDynamics(world.ground, -1, lateralFriction=1.0, physicsClientId=client)

    for k, room in enumerate(house.rooms):
        rng = _rng(seed, "room:" + room.id)
        rgba = _jitter(rng, FLOOR_PALETTE.get(room.type, FLOOR_PALETTE["hallway"]))
        path = Path(mesh_dir) / f"floor_{k:03d}.obj"
        write_floor_obj(path, Polygon(room.polygon), FLOOR_Z)
        vis = p.createVisualShape(p.GEOM_MESH, fileName=str(path), rgbaColor=list(rgba), physicsClientId=client)
        if vis < 0:
            raise HouseError(f"house {house.id}: floor mesh of room {room.id} failed to load")
        body = _static_body(client, -1, vis, (0.0, 0.0, 0.0))
        world.floors[room.id] = body
        world.labels[body] = SemanticLabel("floor", room_type=room.type)
        world.colors[body] = (rgba,)

    paint = {r.id: _jitter(_rng(seed, "wall:" + r.id), WALL_PALETTE, 0.03) for r in house.rooms}
    for wall in house.walls:
        if wall.length <= 1e-6:
            continue
        rgba = paint.get(wall.room_id, (0.8, 0.8, 0.8, 1.0)) if wall.room_id else (0.8, 0.8, 0.8, 1.0)
        built = _build_wall(client, house, wall, rgba)
        if built is None:
            continue
        body, _ = built
        world.walls[wall.id] = body
        room_type = house.room(wall.room_id).type if wall.room_id else None
        world.labels[body] = SemanticLabel("wall", room_type=room_type)
        world.colors[body] = (rgba,)

    ceil_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[hx - 4.5, hy - 4.5, 0.025], rgbaColor=[0.95, 0.95, 0.93, 1],
                                   physicsClientId=client)
    world.ceiling = _static_body(client, -1, ceil_vis, (cx, cy, house.wall_height + 0.025))
    world.labels[world.ceiling] = SemanticLabel("ceiling")

    room_types = {r.id: r.type for r in house.rooms}
    for obj in house.objects:
        body, parts = build_object(client, obj, seed)
        world.objects[obj.id] = body
        world.labels[body] = SemanticLabel("object", category=obj.category, instance=obj.id,
                                           room_type=room_types.get(obj.room_id) if obj.room_id else None)
        world.colors[body] = tuple(q.rgba for q in parts)
    log.debug("built house %s: %d floors, %d wall faces, %d objects", house.id, len(world.floors), len(world.walls),
              len(world.objects))
    return world


def build_object(client: int, obj: HouseObject, seed: int = 0) -> tuple[int, list[Part]]:
    """One furniture proxy as a static multibody at the object's pose; returns (body, parts)."""
    parts = proxy_parts(obj.category, obj.size, _rng(seed, "object:" + obj.id))
    if not parts:
        raise HouseError(f"object {obj.id}: no geometry for size {obj.size}")
    return _compound_body(client, parts, obj.center, yaw_quaternion(obj.yaw)), parts


__all__ = ["BuiltWorld", "build_house", "build_object", "triangulate", "wall_pieces", "wall_side", "yaw_quaternion"]
