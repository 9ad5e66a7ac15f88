"""Fixed planning maps for the execution-layer tests (planner, trajopt, MPC)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from wmnav_plan.planning.gridmap import GridMap

RES = 0.05
"""Cell size of the test maps, metres."""
INFLATION = 0.23
"""Robot radius 0.18 m + a 0.05 m margin, metres (fixed maps for the planner, trajopt and MPC
tests: independent of OccupancyConfig's margin)."""


def inflate(raw: np.ndarray, radius: float, res: float = RES) -> np.ndarray:
    """Cells whose centre is within `radius` metres of a raw obstacle cell's centre."""
    return ndimage.distance_transform_edt(~raw) * res <= radius


def two_rooms(res: float = RES) -> GridMap:
    """10 x 8 m: outer walls, a dividing wall at x = 5.0-5.2 m with a 0.9 m door
    (y 3.0-3.9 m), a table (1.5-2.7, 1.8-2.6) and a sofa (6.5-8.5, 5.2-6.0), inflated
    by 0.23 m. Origin (0, 0)."""
    h, w = int(round(8.0 / res)), int(round(10.0 / res))
    raw = np.zeros((h, w), dtype=bool)
    yy, xx = (np.mgrid[0:h, 0:w] + 0.5) * res

    def box(x0: float, x1: float, y0: float, y1: float) -> None:
        raw[(xx >= x0) & (xx <= x1) & (yy >= y0) & (yy <= y1)] = True

    box(0.0, 0.1, 0.0, 8.0)
    box(9.9, 10.0, 0.0, 8.0)
    box(0.0, 10.0, 0.0, 0.1)
    box(0.0, 10.0, 7.9, 8.0)
    box(5.0, 5.2, 0.0, 3.0)
    box(5.0, 5.2, 3.9, 8.0)
    box(1.5, 2.7, 1.8, 2.6)
    box(6.5, 8.5, 5.2, 6.0)
    return GridMap(inflate(raw, INFLATION, res), res, (0.0, 0.0))


def walled_goal_map(res: float = RES) -> GridMap:
    """two_rooms with the door closed."""
    g = two_rooms(res)
    blocked = g.blocked.copy()
    yy, xx = (np.mgrid[0 : blocked.shape[0], 0 : blocked.shape[1]] + 0.5) * res
    blocked[(xx >= 5.0 - INFLATION) & (xx <= 5.2 + INFLATION)] = True
    return GridMap(blocked, res, (0.0, 0.0))
