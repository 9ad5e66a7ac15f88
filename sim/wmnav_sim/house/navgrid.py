"""Ground-truth navigable space of a house, for checks, episodes and metrics (never for the agent).

The house is rasterised top-down at `resolution` metres per cell. A cell is *free* when its
centre is on a room floor and not inside a wall or an object that blocks the robot (an object
whose bottom is below the robot's height). A cell is *navigable* when it is free and its
centre is more than the robot radius from every non-free cell, i.e. the robot's centre can be
there. Geodesic distances are shortest paths between navigable cell centres over a
16-neighbour grid (moves (1,0), (1,1), (2,1) and their symmetries, each allowed only when the
cells it passes through are navigable). Against the exact any-angle distance in free space
this overestimates by at most 1/cos(13.3 deg) - 1 = 2.8% (the widest angle between two move
directions is 26.6 deg), plus half a cell at each end.

Cells are indexed (row i, column j) with i along +y and j along +x: cell (i, j) has its centre
at (x0 + (j + 0.5) res, y0 + (i + 0.5) res).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import shapely
from scipy import ndimage
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import Polygon

from wmnav_plan.grid import GridFrame
from wmnav_plan.interfaces import RobotSpec

from .model import House, HouseObject

# 16-neighbour moves (di, dj) with the intermediate cells the straight segment crosses.
_MOVES: list[tuple[int, int, list[tuple[int, int]]]] = []
for _di, _dj in [(0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1)]:
    if abs(_di) + abs(_dj) == 1:
        _via: list[tuple[int, int]] = []
    elif abs(_di) == 1 and abs(_dj) == 1:
        _via = [(_di, 0), (0, _dj)]
    elif abs(_dj) == 2:
        _via = [(0, _dj // 2), (_di, _dj // 2)]
    else:
        _via = [(_di // 2, 0), (_di // 2, _dj)]
    _MOVES.append((_di, _dj, _via))


@dataclass
class NavGrid:
    resolution: float
    """Cell size, metres."""
    origin: tuple[float, float]
    """World (x, y) of the grid's lower-left corner, metres."""
    free: np.ndarray
    """bool (H, W): floor not covered by a wall or blocking object."""
    navigable: np.ndarray
    """bool (H, W): the robot's centre may be at this cell's centre."""
    robot_radius: float
    _graph: csr_matrix | None = field(default=None, repr=False)
    _index: np.ndarray | None = field(default=None, repr=False)
    _labels: np.ndarray | None = field(default=None, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    def __post_init__(self) -> None:
        self.frame = GridFrame((float(self.origin[0]), float(self.origin[1])), float(self.resolution))
        """The grid's placement in the world (wmnav_plan.grid)."""

    def to_cell(self, x: float, y: float) -> tuple[int, int]:
        return self.frame.to_cell(x, y)

    def to_world(self, i: int, j: int) -> tuple[float, float]:
        return self.frame.to_world(i, j)

    def in_bounds(self, i: int, j: int) -> bool:
        return 0 <= i < self.shape[0] and 0 <= j < self.shape[1]

    def is_navigable(self, x: float, y: float) -> bool:
        i, j = self.to_cell(x, y)
        return self.in_bounds(i, j) and bool(self.navigable[i, j])

    # -- connectivity -------------------------------------------------------------------
    def component_labels(self) -> np.ndarray:
        """int (H, W): 8-connected component id of each navigable cell (0 = not navigable)."""
        if self._labels is None:
            self._labels, _ = ndimage.label(self.navigable, structure=np.ones((3, 3), dtype=int))
        return self._labels

    def component_at(self, x: float, y: float) -> int:
        i, j = self.to_cell(x, y)
        return int(self.component_labels()[i, j]) if self.in_bounds(i, j) else 0

    def component_mask(self, x: float, y: float) -> np.ndarray:
        """bool (H, W): navigable cells connected to (x, y) (all False if it is not navigable)."""
        c = self.component_at(x, y)
        return self.component_labels() == c if c else np.zeros(self.shape, dtype=bool)

    def nearest_navigable(self, x: float, y: float, max_dist: float = 1.0) -> tuple[float, float] | None:
        """Centre of the navigable cell nearest to (x, y) within max_dist metres, or None."""
        i, j = self.to_cell(x, y)
        r = int(math.ceil(max_dist / self.resolution))
        i0, i1, j0, j1 = max(i - r, 0), min(i + r + 1, self.shape[0]), max(j - r, 0), min(j + r + 1, self.shape[1])
        if i0 >= i1 or j0 >= j1:
            return None
        ii, jj = np.nonzero(self.navigable[i0:i1, j0:j1])
        if len(ii) == 0:
            return None
        d2 = (ii + i0 - i) ** 2 + (jj + j0 - j) ** 2
        k = int(np.argmin(d2))
        if math.sqrt(d2[k]) * self.resolution > max_dist:
            return None
        return self.to_world(int(ii[k] + i0), int(jj[k] + j0))

    # -- geodesic distance --------------------------------------------------------------
    def _build_graph(self) -> None:
        nav = self.navigable
        h, w = nav.shape
        index = -np.ones((h, w), dtype=np.int64)
        ii, jj = np.nonzero(nav)
        index[ii, jj] = np.arange(len(ii))
        rows, cols, vals = [], [], []
        pad = 2
        p = np.zeros((h + 2 * pad, w + 2 * pad), dtype=bool)
        p[pad:-pad, pad:-pad] = nav
        for di, dj, via in _MOVES:
            ok = nav.copy()
            ok &= p[pad + di:pad + di + h, pad + dj:pad + dj + w]
            for vi, vj in via:
                ok &= p[pad + vi:pad + vi + h, pad + vj:pad + vj + w]
            si, sj = np.nonzero(ok)
            rows.append(index[si, sj])
            cols.append(index[si + di, sj + dj])
            vals.append(np.full(len(si), math.hypot(di, dj) * self.resolution))
        r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        n = len(ii)
        g = coo_matrix((np.concatenate([v, v]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(n, n))
        self._graph = g.tocsr()
        self._index = index

    def distance_field(self, sources: np.ndarray | list[tuple[float, float]]) -> np.ndarray:
        """Geodesic distance (metres) from the nearest source to every cell; inf where
        unreachable or not navigable. `sources` is a bool (H, W) mask or world (x, y) points
        (points off the navigable grid are ignored)."""
        if self._graph is None:
            self._build_graph()
        assert self._index is not None and self._graph is not None
        if isinstance(sources, np.ndarray) and sources.dtype == bool:
            src = self._index[sources & self.navigable]
        else:
            cells = [self.to_cell(x, y) for x, y in sources]
            src = np.array([self._index[i, j] for i, j in cells if self.in_bounds(i, j) and self.navigable[i, j]],
                           dtype=np.int64)
        out = np.full(self.shape, np.inf)
        if len(src) == 0:
            return out
        d = dijkstra(self._graph, directed=True, indices=np.unique(src), min_only=True)
        out[self.navigable] = d
        return out

    def geodesic(self, a: tuple[float, float], b: tuple[float, float]) -> float:
        """Geodesic distance between two world points (inf if either is off the navigable
        grid or they are not connected)."""
        field_ = self.distance_field([b])
        i, j = self.to_cell(*a)
        return float(field_[i, j]) if self.in_bounds(i, j) else math.inf

    def within_of_object(self, obj: HouseObject, dist: float) -> np.ndarray:
        """bool (H, W): navigable cells whose centre is within `dist` metres of the object's
        footprint (its bounding box seen from above)."""
        mask = np.zeros(self.shape, dtype=np.uint8)
        self.fill_polygon(mask, obj.footprint())
        d = cv2.distanceTransform((1 - mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * self.resolution
        return (d <= dist) & self.navigable

    def fill_polygon(self, mask: np.ndarray, poly, value: int = 1) -> None:
        """Set the cells of `mask` whose centres lie in a world polygon or on its boundary.

        (Exact point-in-polygon on the cell centres: cv2.fillPoly also fills the cells its
        edges touch, which grew every shape by up to a cell, more on the +x side.)"""
        pts = np.asarray(poly, dtype=float)
        if len(pts) < 3:
            return
        res, (ox, oy) = self.resolution, self.origin
        h, w = mask.shape[:2]
        eps = 1e-9
        j0 = max(int(math.ceil((pts[:, 0].min() - ox) / res - 0.5 - eps)), 0)
        j1 = min(int(math.floor((pts[:, 0].max() - ox) / res - 0.5 + eps)), w - 1)
        i0 = max(int(math.ceil((pts[:, 1].min() - oy) / res - 0.5 - eps)), 0)
        i1 = min(int(math.floor((pts[:, 1].max() - oy) / res - 0.5 + eps)), h - 1)
        if j0 > j1 or i0 > i1:
            return
        x = ox + (np.arange(j0, j1 + 1) + 0.5) * res
        y = oy + (np.arange(i0, i1 + 1) + 0.5) * res
        inside = shapely.intersects_xy(Polygon(pts), x[None, :], y[:, None])
        mask[i0:i1 + 1, j0:j1 + 1][inside] = value


def blocks_robot(obj: HouseObject, robot_height: float) -> bool:
    """Whether an object is an obstacle for a robot of this height (its bottom is below it)."""
    return obj.z_range[0] < robot_height


def build_navgrid(house: House, resolution: float = 0.05, robot_radius: float = RobotSpec().radius,
                  robot_height: float = RobotSpec().height, margin: float = 0.5) -> NavGrid:
    """Rasterise a house into free and navigable cells (see module docstring)."""
    xmin, ymin, xmax, ymax = house.bounds()
    x0, y0 = xmin - margin, ymin - margin
    w = int(math.ceil((xmax - xmin + 2 * margin) / resolution))
    h = int(math.ceil((ymax - ymin + 2 * margin) / resolution))
    grid = NavGrid(resolution, (x0, y0), np.zeros((h, w), dtype=bool), np.zeros((h, w), dtype=bool), robot_radius)
    floor = np.zeros((h, w), dtype=np.uint8)
    for r in house.rooms:
        grid.fill_polygon(floor, r.polygon)
    blocked = np.zeros((h, w), dtype=np.uint8)
    half_t = house.wall_thickness / 2.0
    for wall in house.walls:
        for a, b in solid_pieces(wall):
            _fill_segment(blocked, grid, a, b, half_t)
    for o in house.objects:
        if blocks_robot(o, robot_height):
            grid.fill_polygon(blocked, o.footprint())
    free = (floor == 1) & (blocked == 0)
    dist = cv2.distanceTransform(free.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * resolution
    # distanceTransform gives the distance from a cell centre to the nearest non-free cell
    # centre; the obstacle's edge is half a cell nearer.
    grid.free = free
    grid.navigable = free & (dist - 0.5 * resolution > robot_radius)
    return grid


def solid_pieces(wall) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The parts of a wall segment below robot height that are not door openings."""
    length = wall.length
    if length <= 0:
        return []
    ux, uy = (wall.p1[0] - wall.p0[0]) / length, (wall.p1[1] - wall.p0[1]) / length
    cuts = sorted((max(0.0, s0), min(length, s1)) for s0, s1, _top in wall.openings)
    pieces, s = [], 0.0
    for s0, s1 in cuts:
        if s0 > s:
            pieces.append((s, s0))
        s = max(s, s1)
    if s < length:
        pieces.append((s, length))
    return [((wall.p0[0] + ux * a, wall.p0[1] + uy * a), (wall.p0[0] + ux * b, wall.p0[1] + uy * b)) for a, b in pieces]


def _fill_segment(mask: np.ndarray, grid: NavGrid, a, b, half_t: float) -> None:
    """Fill the rectangle of half-width half_t around segment a-b (square ends)."""
    ax, ay = a
    bx, by = b
    length = math.hypot(bx - ax, by - ay)
    if length <= 1e-9:
        return
    ux, uy = (bx - ax) / length, (by - ay) / length
    nx, ny = -uy * half_t, ux * half_t
    poly = [(ax + nx, ay + ny), (bx + nx, by + ny), (bx - nx, by - ny), (ax - nx, ay - ny)]
    grid.fill_polygon(mask, poly)
