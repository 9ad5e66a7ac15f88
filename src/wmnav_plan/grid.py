"""The one placement of a square-cell grid in the world, shared by every map (occupancy, the
curiosity value map, the planning grid, the simulator's navigable grid), and the one polyline
helper.

Cell (i, j) has row i along +y and column j along +x; it covers the half-open square
[x0 + j res, x0 + (j + 1) res) x [y0 + i res, y0 + (i + 1) res) and its centre is
(x0 + (j + 0.5) res, y0 + (i + 0.5) res), world metres, with (x0, y0) the grid's origin (the
lower-left corner of cell (0, 0)) and res its resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GridFrame:
    origin: tuple[float, float]
    """World (x, y) of the lower-left corner of cell (0, 0), metres."""
    resolution: float
    """Cell side, metres."""

    def to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row i, column j) of the cell containing world (x, y); may be out of bounds."""
        return (int(math.floor((y - self.origin[1]) / self.resolution)),
                int(math.floor((x - self.origin[0]) / self.resolution)))

    def to_world(self, i: int, j: int) -> tuple[float, float]:
        """World (x, y) of the centre of cell (i, j), metres."""
        return self.origin[0] + (j + 0.5) * self.resolution, self.origin[1] + (i + 0.5) * self.resolution

    def cells(self, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised to_cell: int64 arrays (i, j) of world coordinate arrays."""
        return (np.floor((np.asarray(ys) - self.origin[1]) / self.resolution).astype(np.int64),
                np.floor((np.asarray(xs) - self.origin[0]) / self.resolution).astype(np.int64))

    def centres(self, ii: np.ndarray, jj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised to_world: float arrays (x, y) of the centres of cells (ii, jj)."""
        return (self.origin[0] + (np.asarray(jj) + 0.5) * self.resolution,
                self.origin[1] + (np.asarray(ii) + 0.5) * self.resolution)


def densify(path: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline (M, 2) with points inserted so that no gap exceeds `spacing` metres; the
    vertices are kept. Each segment a -> b of length L gets n = max(ceil(L / spacing), 1)
    steps at a + (k / n)(b - a), k = 1..n."""
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(path) < 2:
        return path.copy()
    seg = np.diff(path, axis=0)
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / spacing).astype(np.int64), 1)
    idx = np.repeat(np.arange(len(seg)), n)
    k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + 1
    frac = k * np.repeat(1.0 / n, n)  # k * (1/n), as numpy.linspace computes it
    frac[k == np.repeat(n, n)] = 1.0
    return np.vstack([path[:1], path[idx] + frac[:, None] * seg[idx]])


def nearest_on_segment(xs, ys, a: tuple[float, float], b: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """For world points (xs, ys) (arrays or scalars), the nearest points (cx, cy) of the
    segment a -> b (a itself when the segment has no length), arrays of their shape."""
    px, py = np.asarray(xs, float), np.asarray(ys, float)
    (ax, ay), (bx, by) = a, b
    dx, dy = bx - ax, by - ay
    n2 = dx * dx + dy * dy
    t = np.clip(((px - ax) * dx + (py - ay) * dy) / n2, 0.0, 1.0) if n2 > 1e-12 else np.zeros(px.shape)
    return ax + t * dx, ay + t * dy


def polyline_length(path: np.ndarray) -> float:
    """Length of a polyline (M, 2), metres (0 for fewer than two points)."""
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(path) < 2:
        return 0.0
    return float(np.sum(np.hypot(*np.diff(path, axis=0).T)))


class Gridded:
    """What a map placed by a GridFrame offers (cell <-> world lookups), for maps that get
    their frame only when they first see the world: `_frame` is None until then, and the
    lookups raise RuntimeError saying what to do first (`_no_frame_yet`)."""

    _frame: GridFrame | None = None
    _no_frame_yet = "add data first"

    @property
    def frame(self) -> GridFrame:
        """The grid's placement in the world."""
        if self._frame is None:
            raise RuntimeError(f"{type(self).__name__} has no extent yet: {self._no_frame_yet}")
        return self._frame

    @property
    def origin(self) -> tuple[float, float]:
        """World (x, y) of the lower-left corner, metres."""
        return self.frame.origin

    def to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row i, column j) of the cell containing world (x, y); may be out of bounds."""
        return self.frame.to_cell(x, y)

    def to_world(self, i: int, j: int) -> tuple[float, float]:
        """World (x, y) of the centre of cell (i, j), metres."""
        return self.frame.to_world(i, j)

    def cells(self, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised to_cell: int64 arrays (i, j), possibly out of bounds."""
        return self.frame.cells(xs, ys)
