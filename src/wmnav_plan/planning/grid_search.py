"""Grid shortest paths: the reference ("optimal") length for planner benchmarks.

Dijkstra on the 8-connected free cells (a diagonal move only when both cells it cuts past
are free, so no corner squeezing), followed by any-angle smoothing: greedy string pulling
with exact line-of-sight checks (`GridMap.segment_free`) and vertex tightening (each corner
vertex slides toward its neighbours' chord until it grazes a blocked cell). The result is a collision-free
polyline from the exact start point to the exact goal point, world metres; its length is
within about 1 % of the true Euclidean optimum in the planner's free space.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from wmnav_plan.grid import densify, polyline_length
from wmnav_plan.planning.gridmap import GridMap


@dataclass
class GridPath:
    """A grid-search result."""

    path: np.ndarray
    """(M, 2) world metres, start first; empty (0, 2) when unreachable."""
    length: float
    """Polyline length, metres; inf when unreachable."""
    raw_length: float
    """Length of the unsmoothed 8-connected cell path (with the end points), metres."""

    @property
    def found(self) -> bool:
        return math.isfinite(self.length)


def _graph(grid: GridMap):
    """Sparse 8-connected graph over all cells of a grid map; edge weights in metres."""
    return _graph_of(~grid.blocked, grid.resolution)


def _graph_of(free: np.ndarray, res: float):
    """Sparse 8-connected graph over the cells of a bool (H, W) `free` mask of cells `res`
    metres wide; edges only between free cells, weights in metres."""
    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, wts = [], [], []

    def add(a: np.ndarray, b: np.ndarray, ok: np.ndarray, cost: float) -> None:
        rows.append(a[ok])
        cols.append(b[ok])
        wts.append(np.full(int(ok.sum()), cost))

    # right, up, up-right, up-left (the graph is made symmetric below)
    add(idx[:, :-1], idx[:, 1:], free[:, :-1] & free[:, 1:], res)
    add(idx[:-1, :], idx[1:, :], free[:-1, :] & free[1:, :], res)
    diag = math.sqrt(2.0) * res
    ok_ur = free[:-1, :-1] & free[1:, 1:] & free[1:, :-1] & free[:-1, 1:]
    add(idx[:-1, :-1], idx[1:, 1:], ok_ur, diag)
    add(idx[:-1, 1:], idx[1:, :-1], ok_ur, diag)  # same 2x2 block must be free
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    d = np.concatenate(wts)
    n = h * w
    return coo_matrix((np.concatenate([d, d]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(n, n)).tocsr()


def _string_pull(grid: GridMap, pts: np.ndarray) -> np.ndarray:
    """Greedy any-angle shortcutting of a polyline with exact line-of-sight."""
    out = [pts[0]]
    anchor = 0
    n = len(pts)
    while anchor < n - 1:
        nxt = anchor + 1
        j = nxt + 1
        while j < n and grid.segment_free(pts[anchor], pts[j]):
            nxt = j
            j += 1
        out.append(pts[nxt])
        anchor = nxt
    return np.asarray(out)


def _tighten(grid: GridMap, pts: np.ndarray, passes: int = 20, tol: float = 1e-4) -> np.ndarray:
    """Elastic-band tightening: each interior vertex slides toward the chord of its
    neighbours as far as line-of-sight allows (bisection), for up to `passes` sweeps or until
    the length improves by less than `tol` metres in a sweep."""
    pts = pts.copy()
    last = polyline_length(pts)
    for _ in range(passes):
        for k in range(1, len(pts) - 1):
            a, v, b = pts[k - 1], pts[k], pts[k + 1]
            ab = b - a
            denom = float(ab @ ab)
            target = a + (float((v - a) @ ab) / denom) * ab if denom > 0 else a
            if grid.segment_free(a, target) and grid.segment_free(target, b):
                pts[k] = target
                continue
            lo, hi = 0.0, 1.0
            for _ in range(10):
                mid = 0.5 * (lo + hi)
                c = v + mid * (target - v)
                if grid.segment_free(a, c) and grid.segment_free(c, b):
                    lo = mid
                else:
                    hi = mid
            pts[k] = v + lo * (target - v)
        now = polyline_length(pts)
        if last - now < tol:
            break
        last = now
    return pts


def _refine(grid: GridMap, pts: np.ndarray, spacing: float, rounds: int = 3, tol: float = 1e-4) -> np.ndarray:
    """Rounds of densify (vertices every `spacing` metres) -> tighten -> string pull."""
    best = pts
    for _ in range(rounds):
        cand = _string_pull(grid, _tighten(grid, densify(best, spacing)))
        if polyline_length(best) - polyline_length(cand) < tol:
            return cand if polyline_length(cand) < polyline_length(best) else best
        best = cand
    return best


def cell_distances(free: np.ndarray, resolution: float, start: tuple[int, int],
                   limit: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Path distances over a bool (H, W) `free` mask from cell `start` (row, col): the same
    8-connected moves as `shortest_path` (no corner cutting), metres, (H, W), inf where
    unreachable or beyond `limit` metres; and each cell's predecessor on its path as a flat
    index (negative for none)."""
    h, w = free.shape
    dist, pred = dijkstra(_graph_of(free, resolution), directed=False, indices=start[0] * w + start[1],
                          return_predecessors=True, limit=limit)
    return dist.reshape(h, w), pred.reshape(h, w)


def shortest_path(grid: GridMap, start: tuple[float, float], goal: tuple[float, float],
                  refine: bool = True) -> GridPath:
    """Shortest collision-free path between two valid world points (metres); without
    `refine`, only string-pulled (both ways), no vertex tightening: a few per cent longer
    around corners, and tens of times cheaper in narrow passages.

    Raises ValueError when start or goal is not a valid (free-cell) point."""
    for name, p in (("start", start), ("goal", goal)):
        if not grid.is_valid(*p):
            raise ValueError(f"{name} {p} is not in a free cell of the grid")
    s = np.asarray(start, dtype=float)
    g = np.asarray(goal, dtype=float)
    if grid.segment_free(s, g):
        d = float(np.hypot(*(g - s)))
        return GridPath(np.stack([s, g]), d, d)
    h, w = grid.shape
    si, sj = grid.to_cell(*start)
    gi, gj = grid.to_cell(*goal)
    src, dst = si * w + sj, gi * w + gj
    if grid.free_components()[si, sj] != grid.free_components()[gi, gj]:
        return GridPath(np.zeros((0, 2)), math.inf, math.inf)
    dist, pred = dijkstra(_graph(grid), directed=False, indices=src, return_predecessors=True)
    if not math.isfinite(dist[dst]):
        return GridPath(np.zeros((0, 2)), math.inf, math.inf)
    cells = [dst]
    while cells[-1] != src:
        cells.append(int(pred[cells[-1]]))
    cells.reverse()
    ci = np.asarray(cells) // w
    cj = np.asarray(cells) % w
    centres = np.stack(
        [grid.origin[0] + (cj + 0.5) * grid.resolution, grid.origin[1] + (ci + 0.5) * grid.resolution], axis=1
    )
    # Exact end points replace the first and last cell centres (both lie in those cells).
    pts = np.vstack([s, centres[1:-1], g]) if len(centres) > 2 else np.stack([s, g])
    raw = polyline_length(pts)
    smooth = _string_pull(grid, pts)
    smooth = _string_pull(grid, smooth[::-1])[::-1]  # a backward pass removes leftovers
    if refine:
        smooth = _refine(grid, smooth, 2.0 * grid.resolution)
    return GridPath(smooth, polyline_length(smooth), raw)


def shortest_path_length(grid: GridMap, start: tuple[float, float], goal: tuple[float, float]) -> float:
    """Length, metres, of `shortest_path` (inf when the goal is unreachable)."""
    return shortest_path(grid, start, goal).length
