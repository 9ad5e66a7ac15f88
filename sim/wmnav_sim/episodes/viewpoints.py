"""View points of a goal instance: where to stand to have reached and seen it.

Candidates are the instance's goal-region cells (navigable, connected to the start, within
1.0 m of its footprint and `in_sight` of it; see `measures`). They are thinned on a square lattice of `spacing`
metres aligned with the grid origin: per lattice square, the cell nearest its centre. Each
candidate gets an `iou`: the fraction of sample points (every ~5 cm) on the footprint
outline that are visible from it in 2-D, meaning the outline edge faces the view point
(a convex box hides its own far side) and the straight segment to the point crosses no
`sight_obstacles` cell (walls, and furniture at least as tall as the object or the eye). Candidates with
iou 0 are dropped; if more than `cap` remain, `cap` of them are taken evenly spread in
angle around the object. All world frame, metres and radians.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from wmnav_plan.interfaces import CameraSpec

from wmnav_sim.house.model import House, HouseObject
from wmnav_sim.house.navgrid import NavGrid, build_navgrid, solid_pieces

from .model import ViewPoint



def _hits(grid: NavGrid, obstacles: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """bool, shaped like xs: the world points (xs, ys) that fall in an `obstacles` cell or off
    the grid."""
    i, j = grid.frame.cells(xs, ys)
    h, w = grid.shape
    inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
    hit = ~inside
    hit[inside] = obstacles[i[inside], j[inside]]
    return hit

def outline_samples(obj: HouseObject, spacing: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Points on the footprint outline (N, 2) and their edge's outward unit normal (N, 2),
    world metres; about one point per `spacing` metres, at least two per edge."""
    corners = obj.footprint()  # CCW
    pts, normals = [], []
    for k in range(len(corners)):
        (ax, ay), (bx, by) = corners[k], corners[(k + 1) % len(corners)]
        length = math.hypot(bx - ax, by - ay)
        if length <= 1e-9:
            continue
        n = max(2, int(math.ceil(length / spacing)))
        t = (np.arange(n) + 0.5) / n
        pts.append(np.stack([ax + t * (bx - ax), ay + t * (by - ay)], axis=1))
        normals.append(np.tile([(by - ay) / length, -(bx - ax) / length], (n, 1)))  # right normal of a CCW edge
    return np.concatenate(pts), np.concatenate(normals)


def visibility(grid: NavGrid, obstacles: np.ndarray, viewer: tuple[float, float],
               points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """bool (N,): which outline points are visible from `viewer` (world x, y): the edge
    faces the viewer and the segment to the point, up to half a cell before it, stays off
    `obstacles` (bool (H, W); outside the grid counts as an obstacle)."""
    vx, vy = viewer
    facing = (vx - points[:, 0]) * normals[:, 0] + (vy - points[:, 1]) * normals[:, 1] > 0.0
    if not facing.any():
        return facing
    p = points[facing]
    lengths = np.hypot(p[:, 0] - vx, p[:, 1] - vy)
    step = grid.resolution / 2.0
    n = max(2, int(math.ceil(float(lengths.max()) / step)) + 1)
    # per point, parameters from the viewer to half a cell short of the point
    t_end = np.clip(1.0 - (0.5 * grid.resolution) / np.maximum(lengths, 1e-9), 0.0, 1.0)
    t = np.linspace(0.0, 1.0, n)[None, :] * t_end[:, None]
    sx = vx + t * (p[:, 0:1] - vx)
    sy = vy + t * (p[:, 1:2] - vy)
    out = facing.copy()
    out[facing] = ~_hits(grid, obstacles, sx, sy).any(axis=1)
    return out


def structure_mask(house: House, grid: NavGrid) -> np.ndarray:
    """bool (H, W) on `grid`: cells that are not free in the house without its furniture
    (walls and everything off the room floors). `grid` must come from `build_navgrid` with
    its default margin."""
    bare = build_navgrid(replace(house, objects=()), grid.resolution, grid.robot_radius)
    if bare.shape != grid.shape or not np.allclose(bare.origin, grid.origin):
        raise ValueError("grid was not built by build_navgrid with the default margin")
    return ~bare.free


def sight_obstacles(grid: NavGrid, structure: np.ndarray, house: House, obj: HouseObject,
                    eye_height: float = CameraSpec().height_m) -> np.ndarray:
    """bool (H, W): cells that hide `obj` from a camera `eye_height` metres up, in 2-D:
    `structure` (walls, off-floor) plus the footprints of other objects standing below eye
    height (bottom < eye_height) whose top reaches min(top of obj, eye_height), so a TV on a
    low cabinet is seen over it; never obj's own footprint."""
    cover = min(obj.z_range[1], eye_height)
    occ = np.zeros(grid.shape, dtype=np.uint8)
    for o in house.objects:
        if o.id != obj.id and o.z_range[0] < eye_height and o.z_range[1] >= cover:
            grid.fill_polygon(occ, o.footprint())
    own = np.zeros(grid.shape, dtype=np.uint8)
    grid.fill_polygon(own, obj.footprint())
    return (structure | (occ == 1)) & (own == 0)


def wall_segments(house: House) -> np.ndarray:
    """float (M, 4): the solid pieces of the house's walls (`navgrid.solid_pieces`: not the
    door openings) as centre-line segments (x0, y0, x1, y1), each extended by half the wall
    thickness beyond the wall's own ends (not at an opening's edge), where the rasterised
    walls leave the outer square of a corner open."""
    half_t = house.wall_thickness / 2.0
    out = []
    for wall in house.walls:
        length = wall.length
        if length <= 1e-9:
            continue
        ux, uy = (wall.p1[0] - wall.p0[0]) / length, (wall.p1[1] - wall.p0[1]) / length
        for (ax, ay), (bx, by) in solid_pieces(wall):
            if math.hypot(ax - wall.p0[0], ay - wall.p0[1]) < 1e-9:
                ax, ay = ax - ux * half_t, ay - uy * half_t
            if math.hypot(bx - wall.p1[0], by - wall.p1[1]) < 1e-9:
                bx, by = bx + ux * half_t, by + uy * half_t
            out.append((ax, ay, bx, by))
    return np.array(out, dtype=float).reshape(-1, 4)


def crosses_walls(walls: np.ndarray, x0, y0, x1, y1) -> np.ndarray:
    """bool, shaped like x0: whether the segment (x0, y0) -> (x1, y1) meets one of `walls`
    (`wall_segments`, (M, 4)); touching counts, so a line through the point where two walls
    meet is stopped by them."""
    x0, y0, x1, y1 = (np.asarray(v, dtype=float)[..., None] for v in (x0, y0, x1, y1))
    if len(walls) == 0:
        return np.zeros(np.shape(x0)[:-1], dtype=bool)
    ax, ay, bx, by = walls[:, 0], walls[:, 1], walls[:, 2], walls[:, 3]
    eps = 1e-12

    def orient(px, py, qx, qy, rx, ry):
        return (qx - px) * (ry - py) - (qy - py) * (rx - px)

    d1, d2 = orient(ax, ay, bx, by, x0, y0), orient(ax, ay, bx, by, x1, y1)
    d3, d4 = orient(x0, y0, x1, y1, ax, ay), orient(x0, y0, x1, y1, bx, by)
    boxes = ((np.minimum(x0, x1) <= np.maximum(ax, bx) + eps) & (np.minimum(ax, bx) <= np.maximum(x0, x1) + eps)
             & (np.minimum(y0, y1) <= np.maximum(ay, by) + eps) & (np.minimum(ay, by) <= np.maximum(y0, y1) + eps))
    meet = (d1 * d2 <= eps) & (d3 * d4 <= eps) & boxes
    return meet.any(axis=-1)


def in_sight(grid: NavGrid, obj: HouseObject, cells: np.ndarray, obstacles: np.ndarray,
             walls: np.ndarray | None = None) -> np.ndarray:
    """bool (H, W): the True cells of `cells` from whose centre the straight segment to the
    nearest point of the object's footprint, up to half a cell before it, crosses no
    `obstacles` cell (`sight_obstacles`; outside the grid counts as an obstacle) and, with
    `walls` (`wall_segments`), meets no wall's centre line. This keeps cells behind a wall
    from counting as near the object. The raster alone let sight through the corner of two
    walls when the object stood in it: the object's own footprint, which `sight_obstacles`
    leaves out, covers the corner's inner wall cells, and its outer square is open
    (ProcTHOR h0000: a sofa in a corner of the living room counted as in sight from 214 cells
    of the bedroom behind the corner's walls, and its episode's start-to-goal distance was
    1.78 m for about 8 m)."""
    out = np.zeros(grid.shape, dtype=bool)
    ii, jj = np.nonzero(cells)
    if len(ii) == 0:
        return out
    res = grid.resolution
    x, y = grid.frame.centres(ii, jj)
    # nearest footprint point, in the object's frame: clamp to the box
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    dx, dy = x - obj.center[0], y - obj.center[1]
    u = np.clip(c * dx + s * dy, -obj.size[0] / 2.0, obj.size[0] / 2.0)
    v = np.clip(-s * dx + c * dy, -obj.size[1] / 2.0, obj.size[1] / 2.0)
    px, py = obj.center[0] + c * u - s * v, obj.center[1] + s * u + c * v
    lengths = np.hypot(px - x, py - y)
    n = max(2, int(math.ceil(float(lengths.max()) / (res / 2.0))) + 1)
    t_end = np.clip(1.0 - (0.5 * res) / np.maximum(lengths, 1e-9), 0.0, 1.0)
    t = np.linspace(0.0, 1.0, n)[None, :] * t_end[:, None]
    hit = _hits(grid, obstacles, x[:, None] + t * (px - x)[:, None], y[:, None] + t * (py - y)[:, None])
    seen = ~hit.any(axis=1)
    if walls is not None and len(walls):
        seen &= ~crosses_walls(walls, x, y, px, py)
    out[ii, jj] = seen
    return out


def _lattice_candidates(grid: NavGrid, region: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of one region cell per lattice square (nearest its centre)."""
    ii, jj = np.nonzero(region)
    if len(ii) == 0:
        return ii, jj
    x = (jj + 0.5) * grid.resolution  # relative to the grid origin
    y = (ii + 0.5) * grid.resolution
    bx, by = np.floor(x / spacing).astype(np.int64), np.floor(y / spacing).astype(np.int64)
    d = np.hypot(x - (bx + 0.5) * spacing, y - (by + 0.5) * spacing)
    bin_id = by * (int(bx.max()) + 1) + bx
    order = np.lexsort((ii * grid.shape[1] + jj, d, bin_id))
    first = np.ones(len(order), dtype=bool)
    first[1:] = bin_id[order][1:] != bin_id[order][:-1]
    keep = order[first]
    return ii[keep], jj[keep]


def sample_view_points(grid: NavGrid, obj: HouseObject, region: np.ndarray, obstacles: np.ndarray,
                       spacing: float = 0.25, cap: int = 50) -> tuple[ViewPoint, ...]:
    """View points of one instance from its goal region (bool (H, W)) with its
    `sight_obstacles`, see module docstring. Sorted by angle around the object centre."""
    ci, cj = _lattice_candidates(grid, region, spacing)
    if len(ci) == 0:
        return ()
    pts, normals = outline_samples(obj)
    cx, cy = obj.center[0], obj.center[1]
    found = []
    for i, j in zip(ci.tolist(), cj.tolist()):
        x, y = grid.to_world(i, j)
        iou = float(np.mean(visibility(grid, obstacles, (x, y), pts, normals)))
        if iou > 0.0:
            found.append((math.atan2(y - cy, x - cx), x, y, iou))
    found.sort()
    if len(found) > cap:
        picks = np.unique(np.round(np.linspace(0, len(found) - 1, cap)).astype(int))
        found = [found[k] for k in picks]
    return tuple(ViewPoint(x=x, y=y, yaw=math.atan2(cy - y, cx - x), iou=iou) for _a, x, y, iou in found)
