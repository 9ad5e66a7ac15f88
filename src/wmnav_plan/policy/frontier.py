"""Frontiers of the occupancy map: free cells next to unknown ones, grouped; the nearest
reachable group by path distance over free cells (classic frontier exploration), and the
best reachable group per heading by the way a path to it leaves the robot (WMNav's
direction choice)."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from wmnav_plan.interfaces import wrap_angle
from wmnav_plan.perception.occupancy import OccupancyMap
from wmnav_plan.planning.grid_search import cell_distances

BLIND_RADIUS = 1.2
"""Paths from the robot may also run over unknown (not occupied) cells this close to it,
metres: the floor under and just around a pitched camera is never seen."""


def frontier_mask(occ: OccupancyMap) -> np.ndarray:
    """bool (H, W): known-free, non-inflated cells with an unknown 4-neighbour."""
    free = (occ.state == 0) & ~occ.inflated
    unknown = occ.state < 0
    near_unknown = ndimage.binary_dilation(unknown, structure=ndimage.generate_binary_structure(2, 1))
    return free & near_unknown


def reach_mask(occ: OccupancyMap, i0: int, j0: int, blind_radius: float) -> np.ndarray:
    """bool (H, W): where paths from cell (i0, j0) may run: known free, non-inflated cells,
    and not-occupied cells within blind_radius metres of it (the floor under and just around
    a pitched camera is never seen)."""
    ii, jj = np.ogrid[:occ.shape[0], :occ.shape[1]]
    near = (ii - i0) ** 2 + (jj - j0) ** 2 <= (blind_radius / occ.resolution) ** 2
    free = ~occ.inflated & ((occ.state == 0) | (near & (occ.state < 0)))
    if 0 <= i0 < occ.shape[0] and 0 <= j0 < occ.shape[1]:
        free[i0, j0] = True
    return free


def path_distances(free: np.ndarray, start: tuple[int, int], max_iter: int = 2000) -> np.ndarray:
    """8-connected wavefront steps (in cells) from `start` over `free` (inf = unreachable)."""
    dist = np.full(free.shape, np.inf)
    if not (0 <= start[0] < free.shape[0] and 0 <= start[1] < free.shape[1]):
        return dist
    front = np.zeros(free.shape, dtype=bool)
    front[start] = True
    reached = front.copy()
    dist[start] = 0.0
    st = np.ones((3, 3), dtype=bool)
    for k in range(1, max_iter):
        grown = ndimage.binary_dilation(front, structure=st) & free & ~reached
        if not grown.any():
            break
        dist[grown] = k
        reached |= grown
        front = grown
    return dist


def nearest_frontier(occ: OccupancyMap, x: float, y: float, min_size: int = 8,
                     min_distance: float = 0.5, blind_radius: float = BLIND_RADIUS) -> tuple[float, float] | None:
    """World (x, y) of the centre cell of the nearest frontier group (>= min_size cells) at
    least min_distance metres away by path, or None when none is reachable. Paths run over
    known free cells, and over not-occupied cells within blind_radius of the robot (the floor
    under and just around a pitched camera is never seen)."""
    fr = frontier_mask(occ)
    if not fr.any():
        return None
    labels, n = ndimage.label(fr, structure=np.ones((3, 3), dtype=int))
    i0, j0 = occ.to_cell(x, y)
    dist = path_distances(reach_mask(occ, i0, j0, blind_radius), (i0, j0)) * occ.resolution
    best, best_d = None, np.inf
    for k in range(1, n + 1):
        cells = np.argwhere(labels == k)
        if len(cells) < min_size:
            continue
        d = dist[cells[:, 0], cells[:, 1]]
        ok = np.isfinite(d) & (d >= min_distance)
        if not ok.any():
            continue
        m = int(np.argmin(np.where(ok, d, np.inf)))
        if d[m] < best_d:
            best_d = float(d[m])
            # aim at the group's cell nearest to its centroid, so the robot faces the unknown
            c = cells.mean(axis=0)
            ci = cells[int(np.argmin(np.sum((cells - c) ** 2, axis=1)))]
            best = occ.to_world(int(ci[0]), int(ci[1]))
    return best


def frontier_sectors(occ: OccupancyMap, x: float, y: float, yaw: float, headings, full_cells: int,
                     scale: float, lead: float = 1.5, blind_radius: float = BLIND_RADIUS,
                     ignore=(), ignore_radius: float = 0.0, coarsen: int = 2) -> np.ndarray:
    """(K,) per robot-frame heading (radians): the best frontier group whose path from the
    robot leaves it in that heading's sector (the nearest heading to the bearing of the
    path's point `lead` metres out, or of the group when nearer): min(1, cells / full_cells)
    x exp(-path distance / scale). Groups no path reaches count nothing (a frontier seen
    through a wall or a window is not a way on), nor groups whose centroid lies within
    ignore_radius of an `ignore` point (world x, y: dead ends). Paths run on cells
    `coarsen` times the map's (one is free where any of its map cells may be driven:
    inflated obstacles are several map cells thick, so none is crossed), for speed."""
    out = np.zeros(len(headings))
    if occ.state.size == 0:
        return out
    fr = frontier_mask(occ)
    labels, n = ndimage.label(fr, structure=np.ones((3, 3), int))
    if n == 0:
        return out
    i0, j0 = occ.to_cell(x, y)
    h, w = occ.shape
    if not (0 <= i0 < h and 0 <= j0 < w):
        return out
    f, res = max(1, int(coarsen)), occ.resolution
    hc, wc = -(-h // f), -(-w // f)
    pad = np.zeros((hc * f, wc * f), bool)
    pad[:h, :w] = reach_mask(occ, i0, j0, blind_radius)
    free = pad.reshape(hc, f, wc, f).any(axis=(1, 3))
    free[i0 // f, j0 // f] = True
    dist, pred = cell_distances(free, res * f, (i0 // f, j0 // f), limit=4.0 * scale)
    heads = np.asarray(headings, float)
    ci, cj = np.nonzero(fr)
    lab = labels[ci, cj]
    order = np.argsort(lab, kind="stable")
    ci, cj, lab = ci[order], cj[order], lab[order]
    starts = np.searchsorted(lab, np.arange(1, n + 1))
    ends = np.searchsorted(lab, np.arange(1, n + 1), side="right")
    for a, b in zip(starts, ends):
        gi, gj = ci[a:b], cj[a:b]
        d = dist[gi // f, gj // f]
        if not np.isfinite(d).any():
            continue
        gx = occ.origin[0] + (gj.mean() + 0.5) * res
        gy = occ.origin[1] + (gi.mean() + 0.5) * res
        if any(math.hypot(gx - px, gy - py) <= ignore_radius for px, py in ignore):
            continue
        m = int(np.argmin(d))
        value = min(1.0, (b - a) / full_cells) * math.exp(-float(d[m]) / scale)
        c = int(gi[m] // f) * wc + int(gj[m] // f)
        while dist.flat[c] > lead and pred.flat[c] >= 0:  # walk back to `lead` from the robot
            c = int(pred.flat[c])
        lx = occ.origin[0] + (c % wc + 0.5) * res * f
        ly = occ.origin[1] + (c // wc + 0.5) * res * f
        bearing = math.atan2(ly - y, lx - x) - yaw
        k = int(np.argmin(np.abs([wrap_angle(t - bearing) for t in heads])))
        out[k] = max(out[k], value)
    return out


def frontier_reachable(occ: OccupancyMap, x: float, y: float, min_size: int,
                       blind_radius: float = BLIND_RADIUS) -> bool | None:
    """Whether a frontier group of at least min_size cells lies in the robot's connected
    part of reach_mask (the paths nearest_frontier allows) from world (x, y); None when the
    map has no such group at all (nothing is left to explore, or no view yet)."""
    if occ.state.size == 0:
        return None
    labels, n = ndimage.label(frontier_mask(occ), structure=np.ones((3, 3), int))
    if n == 0:
        return None
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    big = sizes >= min_size
    big[0] = False
    if not big.any():
        return None
    i0, j0 = occ.to_cell(x, y)
    h, w = occ.shape
    if not (0 <= i0 < h and 0 <= j0 < w):
        return True  # off the map: the map cannot tell, so it does not count as enclosed
    parts, _ = ndimage.label(reach_mask(occ, i0, j0, blind_radius), structure=np.ones((3, 3), int))
    mine = parts == parts[i0, j0]
    return bool(np.any(big[labels[mine]]))
