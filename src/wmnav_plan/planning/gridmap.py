"""The 2-D planning grid: which robot-centre positions are forbidden.

Frames and units: world metres (x, y). Cell (i, j) is row i along +y and column j along +x;
its centre is ``origin + ((j + 0.5) * res, (i + 0.5) * res)`` and it covers the half-open
square ``[x0 + j res, x0 + (j+1) res) x [y0 + i res, y0 + (i+1) res)``. ``blocked`` already
contains the obstacles inflated by the robot radius plus a margin, so a point is a valid robot
centre exactly when its cell is free. Everything outside the grid counts as blocked.

Unknown cells are the caller's choice. Recommended for exploration goals (targets beyond
what has been observed): unknown = free (optimistic) and replan as the map grows; a path
that later turns out to cross an obstacle is replaced at the next replan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from wmnav_plan.grid import GridFrame

FINE_SUBDIVISION = 4
"""Sub-cells per cell edge of the conservative point-validity grid (see `GridMap.safe_fine`)."""


@dataclass(eq=False)
class GridMap:
    """An occupancy grid for planning a round robot's centre. Treat it as immutable: derived
    layers (clearance, components, safe_fine) are computed on first use and cached."""

    blocked: np.ndarray
    """bool (H, W); True = the robot centre may not be in this cell (inflated obstacles)."""
    resolution: float
    """Cell edge length, metres/cell."""
    origin: tuple[float, float] = (0.0, 0.0)
    """World (x, y) of the lower-left corner of cell (0, 0), metres."""
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        blocked = np.asarray(self.blocked)
        if blocked.ndim != 2 or blocked.size == 0:
            raise ValueError(f"blocked must be a non-empty 2-D array, got shape {blocked.shape}")
        if not self.resolution > 0.0:
            raise ValueError(f"resolution must be > 0 m/cell, got {self.resolution}")
        self.blocked = blocked.astype(bool, copy=False)
        self.origin = (float(self.origin[0]), float(self.origin[1]))
        self._frame = GridFrame(self.origin, float(self.resolution))

    # ----------------------------------------------------------------- geometry
    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) in cells."""
        return self.blocked.shape  # type: ignore[return-value]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the grid in world metres."""
        h, w = self.shape
        x0, y0 = self.origin
        return (x0, y0, x0 + w * self.resolution, y0 + h * self.resolution)

    @property
    def frame(self) -> GridFrame:
        """The grid's placement in the world."""
        return self._frame

    def to_cell(self, x: float, y: float) -> tuple[int, int]:
        """Cell (i, j) containing world point (x, y); may lie outside the grid."""
        return self._frame.to_cell(x, y)

    def to_world(self, i: int, j: int) -> tuple[float, float]:
        """World (x, y) of the centre of cell (i, j), metres."""
        return self._frame.to_world(i, j)

    def in_bounds(self, i: int, j: int) -> bool:
        h, w = self.shape
        return 0 <= i < h and 0 <= j < w

    def is_valid(self, x: float, y: float) -> bool:
        """True when (x, y) lies inside the grid in a free cell."""
        i, j = self.to_cell(x, y)
        return self.in_bounds(i, j) and not self.blocked[i, j]

    def points_valid(self, xy: np.ndarray) -> np.ndarray:
        """Vectorised `is_valid` for world points (M, 2) -> bool (M,)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        i, j = self._frame.cells(xy[:, 0], xy[:, 1])
        h, w = self.shape
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        out = np.zeros(len(xy), dtype=bool)
        out[inside] = ~self.blocked[i[inside], j[inside]]
        return out

    # ------------------------------------------------------------- clearance
    def clearance(self) -> np.ndarray:
        """float (H, W): metres from each cell centre to the nearest blocked cell centre
        (the grid's outside counts as blocked); 0 on blocked cells. Cached."""
        if "clearance" not in self._cache:
            padded = np.pad(~self.blocked, 1, constant_values=False)
            edt = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
            self._cache["clearance"] = edt * self.resolution
        return self._cache["clearance"]

    def free_square(self) -> np.ndarray:
        """uint8 (H, W): for each cell, the chessboard distance in cells to the nearest blocked
        cell or the grid's outside (0 on blocked cells), clipped at 255. Every cell less
        than that many cells away in both axes is free: a free cell with value d is the
        centre of a free axis-aligned square of half-width (d - 0.5) * resolution. Cached."""
        if "free_square" not in self._cache:
            padded = np.pad(~self.blocked, 1, constant_values=False)
            cdt = ndimage.distance_transform_cdt(padded, metric="chessboard")[1:-1, 1:-1]
            self._cache["free_square"] = np.minimum(cdt, 255).astype(np.uint8)
        return self._cache["free_square"]

    def clearance_at(self, x: float, y: float) -> float:
        """Conservative lower bound, metres, on the distance from (x, y) to the nearest
        blocked cell region (or the grid edge); negative inside or next to obstacles."""
        i, j = self.to_cell(x, y)
        if not self.in_bounds(i, j) or self.blocked[i, j]:
            return -self.resolution
        cx, cy = self.to_world(i, j)
        centre = float(self.clearance()[i, j])
        return centre - self.resolution * math.sqrt(0.5) - math.hypot(x - cx, y - cy)

    # --------------------------------------------------------- reachability
    def free_components(self) -> np.ndarray:
        """int (H, W): 4-connected components of free cells (0 = blocked). Cached.

        4-connectivity is exact for continuous motion: a robot centre can only pass from a
        cell to a diagonal neighbour through their shared corner, which also touches the two
        other cells."""
        if "components" not in self._cache:
            labels, _ = ndimage.label(~self.blocked)
            self._cache["components"] = labels
        return self._cache["components"]

    def nearest_free_cell(self, x: float, y: float, mask: np.ndarray | None = None) -> tuple[int, int] | None:
        """The free cell (restricted to ``mask`` if given) whose centre is nearest to (x, y);
        None when there is none. Ties go to the first cell in row-major order.

        Searched in square windows around the point's (clamped) cell, doubling in size until
        the nearest centre found is nearer than anything outside the window can be: a few
        hundred cells near the point, not a distance transform of the whole grid (which took
        5-15 ms on a house-sized grid, several times per plan)."""
        h, w = self.shape
        i, j = self.to_cell(x, y)
        i, j = min(max(i, 0), h - 1), min(max(j, 0), w - 1)
        if not self.blocked[i, j] and (mask is None or mask[i, j]):
            return (i, j)
        res, (ox, oy) = self.resolution, self.origin
        r = 4
        while True:
            i0, i1, j0, j1 = max(i - r, 0), min(i + r + 1, h), max(j - r, 0), min(j + r + 1, w)
            allowed = ~self.blocked[i0:i1, j0:j1]
            if mask is not None:
                allowed &= mask[i0:i1, j0:j1]
            whole = i0 == 0 and j0 == 0 and i1 == h and j1 == w
            sub_i, sub_j = np.nonzero(allowed)
            if len(sub_i):
                cx = ox + (sub_j + j0 + 0.5) * res
                cy = oy + (sub_i + i0 + 0.5) * res
                d2 = (cx - x) ** 2 + (cy - y) ** 2
                k = int(np.argmin(d2))
                # distance from the point to the nearest window side with cells beyond it
                sides = [x - (ox + j0 * res) if j0 > 0 else math.inf, (ox + j1 * res) - x if j1 < w else math.inf,
                         y - (oy + i0 * res) if i0 > 0 else math.inf, (oy + i1 * res) - y if i1 < h else math.inf]
                if whole or d2[k] < min(sides) ** 2:
                    return (int(sub_i[k] + i0), int(sub_j[k] + j0))
            elif whole:
                return None
            r *= 2

    # -------------------------------------------------- conservative checking
    def safe_fine(self) -> np.ndarray:
        """bool (4H + 1, 4W + 1): sub-cells of size res/4 in which every point p has its
        axis-aligned square of half-width res/4 inside free cells. Cached.

        A segment sampled at spacing <= res/2 whose samples all fall in safe sub-cells is
        entirely inside free cells (each point of it is within res/4 of a sample), which makes
        discrete motion checking exact. Cell centres of free cells are always safe. The last
        row and column are padding (False) so that the upper grid edge indexes safely."""
        if "safe_fine" not in self._cache:
            k = FINE_SUBDIVISION
            free = np.pad(~self.blocked, 1, constant_values=False)
            h, w = self.shape
            out = np.zeros((k * h + 1, k * w + 1), dtype=bool)
            for mi in range(k):
                di = -1 if mi == 0 else (1 if mi == k - 1 else 0)
                for mj in range(k):
                    dj = -1 if mj == 0 else (1 if mj == k - 1 else 0)
                    ok = free[1:-1, 1:-1].copy()
                    if di:
                        ok &= free[1 + di : h + 1 + di, 1:-1]
                    if dj:
                        ok &= free[1:-1, 1 + dj : w + 1 + dj]
                    if di and dj:
                        ok &= free[1 + di : h + 1 + di, 1 + dj : w + 1 + dj]
                    out[mi : k * h : k, mj : k * w : k] = ok
            self._cache["safe_fine"] = out
        return self._cache["safe_fine"]

    def safe_points(self, xy: np.ndarray) -> np.ndarray:
        """bool (M,): whether each world point (M, 2) lies in a safe sub-cell (`safe_fine`)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        fine = self.safe_fine()
        inv = FINE_SUBDIVISION / self.resolution
        fj = np.floor((xy[:, 0] - self.origin[0]) * inv).astype(np.int64)
        fi = np.floor((xy[:, 1] - self.origin[1]) * inv).astype(np.int64)
        inside = (fi >= 0) & (fi < fine.shape[0]) & (fj >= 0) & (fj < fine.shape[1])
        out = np.zeros(len(xy), dtype=bool)
        out[inside] = fine[fi[inside], fj[inside]]
        return out

    def segment_free(self, p: np.ndarray, q: np.ndarray) -> bool:
        """True when every point of the segment p -> q (world metres) lies in a free cell
        inside the grid. Exact: the segment is cut at every grid-line crossing and the cell
        of each piece's midpoint is looked up."""
        p = np.asarray(p, dtype=float)
        q = np.asarray(q, dtype=float)
        ts = [np.array([0.0, 1.0])]
        for axis in (0, 1):
            a = (p[axis] - self.origin[axis]) / self.resolution
            b = (q[axis] - self.origin[axis]) / self.resolution
            if a != b:
                lines = np.arange(math.floor(min(a, b)) + 1, math.ceil(max(a, b)))
                ts.append((lines - a) / (b - a))
        t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
        mids = 0.5 * (t[:-1] + t[1:]) if len(t) > 1 else t
        pts = p + mids[:, None] * (q - p)
        return bool(self.points_valid(np.vstack([pts, p, q])).all())
