"""Top-down footprints of what the physics world builds (pure geometry: shapely, no pybullet).

`builder` makes each wall face from `wall_pieces` on the side `wall_side` gives, and each
object from its category proxy, every part of which lies inside the object's bounding box.
`PhysicsFootprints` turns the same geometry into 2-D obstacles a robot of a given height can
touch: wall pieces that start below its height (boxes of half the wall thickness on the face's
room side) and the box footprints of objects whose bottom is below it (a superset of the
proxy's parts). The episode generator checks starts against it, so a start the ground-truth
grid accepts (cell centres, half a cell of rasterisation error) never overlaps the physics.
"""

from __future__ import annotations

import math

import shapely
from shapely.geometry import Point, Polygon

from ..house.model import House, Wall
from ..house.navgrid import blocks_robot


# -- walls -------------------------------------------------------------------------------
def wall_side(wall: Wall, house: House) -> float:
    """+1 if the face's room is on the left of p0->p1 (CCW normal), else -1. For a face with
    no room, the side that is not inside any room."""
    (x0, y0), (x1, y1) = wall.p0, wall.p1
    length = wall.length
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    nx, ny = -uy, ux
    mx, my = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    d = max(0.02, house.wall_thickness)
    left, right = Point(mx + nx * d, my + ny * d), Point(mx - nx * d, my - ny * d)
    if wall.room_id is not None:
        poly = Polygon(house.room(wall.room_id).polygon)
        return 1.0 if poly.distance(left) <= poly.distance(right) else -1.0
    polys = [Polygon(r.polygon) for r in house.rooms]
    in_left = any(pg.contains(left) for pg in polys)
    in_right = any(pg.contains(right) for pg in polys)
    return -1.0 if in_left and not in_right else 1.0


def wall_pieces(wall: Wall, height: float) -> list[tuple[float, float, float, float]]:
    """Solid parts of a wall face as (s0, s1, z0, z1): metres along p0->p1 and heights."""
    length = wall.length
    holes = sorted((max(0.0, s0), min(length, s1), min(top, height)) for s0, s1, top in wall.openings if s1 > s0)
    merged: list[list[float]] = []
    for s0, s1, top in holes:
        if merged and s0 <= merged[-1][1] + 1e-9:
            merged[-1][1] = max(merged[-1][1], s1)
            merged[-1][2] = min(merged[-1][2], top)   # conservative lintel where holes overlap
        else:
            merged.append([s0, s1, top])
    pieces, s = [], 0.0
    for s0, s1, top in merged:
        if s0 > s + 1e-6:
            pieces.append((s, s0, 0.0, height))
        if top < height - 1e-6:
            pieces.append((s0, s1, top, height))
        s = max(s, s1)
    if s < length - 1e-6:
        pieces.append((s, length, 0.0, height))
    return pieces


def wall_face_polygons(house: House, wall: Wall, robot_height: float) -> list[Polygon]:
    """Top-down rectangles of the physics boxes of one wall face that reach below
    `robot_height` (the builder's boxes: `wall_pieces` along p0->p1, half the wall thickness
    deep on the `wall_side` side)."""
    length = wall.length
    if length <= 1e-6:
        return []
    ux, uy = (wall.p1[0] - wall.p0[0]) / length, (wall.p1[1] - wall.p0[1]) / length
    depth = wall_side(wall, house) * house.wall_thickness / 2.0
    nx, ny = -uy * depth, ux * depth
    out = []
    for s0, s1, z0, _z1 in wall_pieces(wall, house.wall_height):
        if z0 >= robot_height:
            continue
        ax, ay = wall.p0[0] + ux * s0, wall.p0[1] + uy * s0
        bx, by = wall.p0[0] + ux * s1, wall.p0[1] + uy * s1
        out.append(Polygon([(ax, ay), (bx, by), (bx + nx, by + ny), (ax + nx, ay + ny)]))
    return out


class PhysicsFootprints:
    """The physics obstacles of a house seen from above, for a robot of `robot_height`."""

    def __init__(self, house: House, robot_height: float) -> None:
        self.names: list[str] = []
        polys: list[Polygon] = []
        for wall in house.walls:
            for poly in wall_face_polygons(house, wall, robot_height):
                self.names.append(wall.id)
                polys.append(poly)
        for o in house.objects:
            if blocks_robot(o, robot_height):
                self.names.append(o.id)
                polys.append(Polygon(o.footprint()))
        self.polygons = polys
        self._tree = shapely.STRtree(polys)

    def overlapping(self, x: float, y: float, radius: float) -> list[str]:
        """Ids of the walls and objects a disc of `radius` (metres) centred at (x, y) touches
        or enters, sorted."""
        hits = self._tree.query(Point(x, y), predicate="dwithin", distance=radius)
        return sorted({self.names[int(k)] for k in hits})

    def clearance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest obstacle footprint, metres (inf if none)."""
        if not self.polygons:
            return math.inf
        k = self._tree.nearest(Point(x, y))
        return float(self.polygons[int(k)].distance(Point(x, y)))
