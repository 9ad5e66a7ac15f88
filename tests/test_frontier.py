"""Frontiers of the occupancy map: the nearest reachable group, and the best group per heading
by the way the path to it leaves the robot."""

import math

import numpy as np

from wmnav_plan.perception.occupancy import OccupancyMap
from wmnav_plan.policy.frontier import frontier_sectors, nearest_frontier

HEADINGS = [math.radians(a) for a in (30, 90, 150, 210, 270, 330)]


def two_rooms(door: bool) -> OccupancyMap:
    """5 cm cells, world [-5, 5] m both ways. The robot's room: known floor x in [-2, 0],
    y in [-2, 2], walled all round; a wall at x = 0 with a door at y in [1.2, 2.0] (if
    `door`). Beyond the wall: known floor x in [0, 2], its far side x = 2 next to unknown
    space: the only frontier, ahead of the robot at (-0.5, -1.5) facing +x (bearing ~30
    degrees)."""
    state = np.full((200, 200), -1, np.int8)

    def cells(x0, x1, y0, y1):
        return slice(int((y0 + 5) / 0.05), int((y1 + 5) / 0.05)), slice(int((x0 + 5) / 0.05), int((x1 + 5) / 0.05))

    state[cells(-2.1, 2.0, -2.1, 2.1)] = 1
    state[cells(-2.0, -0.05, -2.0, 2.0)] = 0
    state[cells(0.05, 2.0, -2.0, 2.0)] = 0
    if door:
        state[cells(-0.05, 0.05, 1.0, 2.0)] = 0
    return OccupancyMap.from_layout(state, (-5.0, -5.0))


def test_a_frontier_no_path_reaches_counts_nothing():
    occ = two_rooms(door=False)
    assert np.all(frontier_sectors(occ, -0.5, -1.5, 0.0, HEADINGS, 40, 5.0) == 0.0)
    assert nearest_frontier(occ, -0.5, -1.5) is None


def test_a_frontier_counts_in_the_heading_its_path_leaves_by():
    """At 30 degrees by straight bearing, but the path runs up to the door in the wall's far
    end: it counts for the 90-degree heading, by its path length (> 4 m, not the 2.5 m
    straight line)."""
    occ = two_rooms(door=True)
    f = frontier_sectors(occ, -0.5, -1.5, 0.0, HEADINGS, 40, 5.0)
    assert int(np.argmax(f)) == 1 and np.count_nonzero(f) == 1
    assert f[1] < math.exp(-4.0 / 5.0)
    # facing the door (robot yaw 90 degrees) the same path leaves about straight ahead
    g = frontier_sectors(occ, -0.5, -1.5, math.pi / 2, HEADINGS, 40, 5.0)
    assert int(np.argmax(g)) in (0, 5) and np.count_nonzero(g) == 1
    assert nearest_frontier(occ, -0.5, -1.5) is not None


def test_a_frontier_near_a_dead_end_is_ignored():
    occ = two_rooms(door=True)
    kept = frontier_sectors(occ, -0.5, -1.5, 0.0, HEADINGS, 40, 5.0, ignore=[(1.9, 4.0)], ignore_radius=1.0)
    assert np.count_nonzero(kept) == 1
    f = frontier_sectors(occ, -0.5, -1.5, 0.0, HEADINGS, 40, 5.0, ignore=[(1.9, 0.0)], ignore_radius=1.0)
    assert np.all(f == 0.0)
