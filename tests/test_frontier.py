"""Frontiers of the occupancy map: the nearest reachable group, and the best group per heading
by the way the path to it leaves the robot."""

import math

import numpy as np
import pytest
from scipy import ndimage

from wmnav_plan.perception.occupancy import OccupancyConfig, OccupancyMap
from wmnav_plan.policy.frontier import frontier_reachable, frontier_sectors, nearest_frontier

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


# -- the building blocks against their definitions, on an off-origin, non-square map ---------
from wmnav_plan.policy.frontier import frontier_mask, path_distances, reach_mask  # noqa: E402

ORIGIN = (1.3, -2.7)


def random_map(seed: int = 0, shape=(37, 52)) -> OccupancyMap:
    rng = np.random.default_rng(seed)
    state = rng.choice(np.array([-1, 0, 1], np.int8), size=shape, p=[0.35, 0.6, 0.05])
    return OccupancyMap.from_layout(state, ORIGIN)


def test_frontier_mask_is_known_free_cells_with_an_unknown_4_neighbour():
    for seed in range(3):
        occ = random_map(seed)
        s, infl = occ.state, occ.inflated
        h, w = s.shape
        ref = np.zeros((h, w), bool)
        for i in range(h):
            for j in range(w):
                if s[i, j] != 0 or infl[i, j]:
                    continue
                ref[i, j] = any(0 <= a < h and 0 <= b < w and s[a, b] < 0
                                for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)))
        assert np.array_equal(frontier_mask(occ), ref)


@pytest.mark.parametrize("i0, j0", [(5, 40), (0, 0), (36, 51), (20, 0)])
def test_reach_mask_is_free_cells_and_unknown_ones_within_the_blind_radius(i0, j0):
    occ = random_map(1)
    s, infl = occ.state, occ.inflated
    radius = 0.5  # 10 cells: cells exactly 10 away count
    ii, jj = np.mgrid[:s.shape[0], :s.shape[1]]
    near = np.hypot(ii - i0, jj - j0) <= 10 + 1e-9
    ref = ~infl & ((s == 0) | (near & (s < 0)))
    ref[i0, j0] = True  # the robot's own cell, whatever the map says
    assert np.array_equal(reach_mask(occ, i0, j0, radius), ref)


def test_reach_mask_from_off_the_grid_adds_no_cell():
    occ = random_map(1)
    base = ~occ.inflated & (occ.state == 0)
    h, w = occ.shape
    for i0, j0 in ((-1, 10), (10, -1), (h, 10), (10, w)):
        got = reach_mask(occ, i0, j0, 0.0)
        assert np.array_equal(got, base)


def bfs(free: np.ndarray, start) -> np.ndarray:
    from collections import deque

    h, w = free.shape
    dist = np.full((h, w), np.inf)
    dist[start] = 0
    q = deque([start])
    while q:
        i, j = q.popleft()
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if 0 <= a < h and 0 <= b < w and free[a, b] and dist[a, b] == np.inf:
                    dist[a, b] = dist[i, j] + 1
                    q.append((a, b))
    return dist


def test_path_distances_are_8_connected_steps():
    rng = np.random.default_rng(3)
    free = rng.random((23, 31)) < 0.7
    for start in ((11, 15), (0, 0), (22, 30), (0, 17)):
        free[start] = True
        assert np.array_equal(path_distances(free, start), bfs(free, start))
    for start in ((-1, 3), (3, -1), (23, 3), (3, 31)):
        assert np.all(np.isinf(path_distances(free, start)))


# -- nearest_frontier ------------------------------------------------------------------------
def open_room(frontier_cells, shape=(60, 80), origin=ORIGIN) -> OccupancyMap:
    """Known free floor everywhere except unknown cells just beyond `frontier_cells`'
    column/row: each (i, j) listed becomes free with an unknown cell at (i, j + 1)."""
    state = np.zeros(shape, np.int8)
    for i, j in frontier_cells:
        state[i, j + 1] = -1
    return OccupancyMap.from_layout(state, origin)


def test_nearest_frontier_needs_min_size_cells_and_takes_the_groups_central_cell():
    # a group of exactly 8 unknown cells in a column (frontier: their left and right
    # neighbours, and the ends)
    occ = open_room([(i, 60) for i in range(30, 38)])
    fr = frontier_mask(occ)
    assert fr.sum() >= 8
    got = nearest_frontier(occ, *occ.to_world(33, 20))
    assert got is not None
    cells = np.argwhere(fr)
    c = cells.mean(axis=0)
    ci = cells[np.argmin(np.sum((cells - c) ** 2, axis=1))]
    assert got == pytest.approx(occ.to_world(int(ci[0]), int(ci[1])))
    assert nearest_frontier(occ, *occ.to_world(33, 20), min_size=int(fr.sum()) + 1) is None


def test_nearest_frontier_skips_groups_closer_than_min_distance_and_small_ones():
    state = np.zeros((60, 80), np.int8)
    state[10, 10] = -1                 # a one-cell unknown hole: a 4-cell frontier group (small)
    state[30:34, 22] = -1              # 4 unknown cells next to the robot: closer than min_distance
    state[20:40, 70] = -1              # a long wall of unknown 2.4 m away
    occ = OccupancyMap.from_layout(state, ORIGIN)
    robot = occ.to_world(32, 20)       # 0.05 m from the near group
    got = nearest_frontier(occ, *robot)
    gi, gj = occ.to_cell(*got)
    assert 68 <= gj <= 71 and 20 <= gi <= 40
    got = nearest_frontier(occ, *robot, min_distance=0.05)  # the near group now counts
    gi, gj = occ.to_cell(*got)
    assert gj < 25


def test_nearest_frontier_groups_diagonal_cells():
    """A staircase of unknown cells (touching only at corners) is one frontier group."""
    state = np.zeros((60, 80), np.int8)
    for k in range(12):
        state[20 + k, 50 + k] = -1
    occ = OccupancyMap.from_layout(state, ORIGIN)
    n = int(frontier_mask(occ).sum())  # all its frontier cells, in one group
    assert n > 20 and nearest_frontier(occ, *occ.to_world(25, 20), min_size=n) is not None


# -- frontier_sectors ------------------------------------------------------------------------
def sectors_room() -> OccupancyMap:
    """Known floor 3 x 4 m (60 x 80 cells) off the origin; unknown beyond a gap in its
    east wall (rows 25-44: 20 frontier cells) and its north wall (columns 10-69: 60 cells)."""
    state = np.ones((62, 82), np.int8)
    state[1:61, 1:81] = 0
    state[26:46, 81] = -1       # east: a 1 m gap onto unknown
    state[61, 11:71] = -1       # north: a 3 m gap onto unknown
    return OccupancyMap.from_layout(state, ORIGIN)


def test_frontier_sectors_value_each_group_by_size_and_path_distance():
    occ = sectors_room()
    fr = frontier_mask(occ)
    east = fr[:, 75:].sum()
    north = fr[55:, :75].sum()
    x, y = occ.to_world(21, 41)  # robot cell (21, 41), facing +x
    got = frontier_sectors(occ, x, y, 0.0, HEADINGS_0, 40, 5.0, coarsen=1)
    ei, ej = np.argwhere(fr[:, 75:])[:, 0], np.argwhere(fr[:, 75:])[:, 1] + 75
    d_east = np.min(np.hypot(ei - 21, ej - 41)) * occ.resolution
    ni, nj = np.argwhere(fr[55:, :75])[:, 0] + 55, np.argwhere(fr[55:, :75])[:, 1]
    d_north = np.min(np.hypot(ni - 21, nj - 41)) * occ.resolution
    # the east gap: ahead (heading 0); the north one: to the left (heading 90)
    assert got[0] == pytest.approx(min(1.0, east / 40) * math.exp(-d_east / 5.0), rel=0.06)
    assert got[1] == pytest.approx(min(1.0, north / 40) * math.exp(-d_north / 5.0), rel=0.06)
    assert got[2] == got[3] == 0.0
    assert east < 40 <= north


HEADINGS_0 = [0.0, math.pi / 2, math.pi, -math.pi / 2]


def test_frontier_sectors_count_a_group_after_an_unreachable_or_ignored_one():
    occ = sectors_room()
    state = occ.state.copy()
    state[1:20, 81] = -1                         # a second east gap, below the first...
    state[1:61, 70] = 1                          # ...behind a wall the robot cannot pass
    state[25:46, 70] = 0                         # (a door in it to the first gap)
    state[20, 70:82] = 1                         # (the second gap's pocket sealed off)
    occ = OccupancyMap.from_layout(state, ORIGIN)
    labels, n = ndimage.label(frontier_mask(occ), structure=np.ones((3, 3), int))
    assert n == 3 and labels[10, 80] == 1  # the pocket's frontier is the first group
    x, y = occ.to_world(50, 30)
    got = frontier_sectors(occ, x, y, 0.0, HEADINGS_0, 40, 5.0, coarsen=1)
    assert got[0] > 0 and got[1] > 0
    east = occ.to_world(35, 81)
    ignored = frontier_sectors(occ, x, y, 0.0, HEADINGS_0, 40, 5.0, coarsen=1, ignore=[east], ignore_radius=0.6)
    assert ignored[1] == pytest.approx(got[1]) and ignored[0] < got[0]
    # an ignore point level with the gap but 3 m beyond it, and one at 0.5 m without a radius
    for ignore, radius in (([(east[0] + 3.0, east[1])], 0.6), ([(east[0] - 0.5, east[1])], None)):
        kw = {} if radius is None else {"ignore_radius": radius}
        kept = frontier_sectors(occ, x, y, 0.0, HEADINGS_0, 40, 5.0, coarsen=1, ignore=ignore, **kw)
        assert kept == pytest.approx(got)


def test_frontier_sectors_off_the_grid_and_on_its_edges():
    occ = sectors_room()
    h, w = occ.shape
    for i, j in ((-1, 40), (30, -1), (h, 40), (30, w)):
        assert np.all(frontier_sectors(occ, *occ.to_world(i, j), 0.0, HEADINGS_0, 40, 5.0) == 0.0)
    state = occ.state.copy()
    state[0, :] = 0
    state[:, 0] = 0
    edge = OccupancyMap.from_layout(state, ORIGIN)
    for i, j in ((0, 40), (30, 0)):
        assert np.any(frontier_sectors(edge, *edge.to_world(i, j), 0.0, HEADINGS_0, 40, 5.0) > 0)


def test_frontier_sectors_respect_a_one_cell_wall_on_the_maps_own_cells():
    """coarsen=1 plans on the map's cells: a one-cell thick wall with no gap hides what is
    behind it (coarser cells may merge a thin wall with the floor beside it: the map's
    inflated obstacles are several cells thick, so that does not happen on a real map)."""
    state = np.zeros((40, 41), np.int8)
    state[:, 21] = 1
    state[10:30, 40] = -1
    occ = OccupancyMap.from_layout(state, ORIGIN, OccupancyConfig(robot_radius=0.0, inflation_margin=0.0))
    assert not occ.inflated[:, 20].any()
    x, y = occ.to_world(20, 5)
    assert np.all(frontier_sectors(occ, x, y, 0.0, HEADINGS_0, 40, 5.0, coarsen=1) == 0.0)


def test_frontier_sectors_group_diagonal_cells():
    """A staircase of unknown cells (touching only at corners): its frontier cells touch only
    at corners too, and make one group (counted by its size, not cell by cell)."""
    state = np.zeros((60, 80), np.int8)
    for k in range(20):
        state[20 + k, 50 + k] = -1
    occ = OccupancyMap.from_layout(state, ORIGIN)
    fr = frontier_mask(occ)
    x, y = occ.to_world(30, 30)
    got = frontier_sectors(occ, x, y, 0.0, HEADINGS_0, 100, 5.0)
    cells = np.argwhere(fr)
    d = np.min(np.hypot(cells[:, 0] - 30, cells[:, 1] - 30)) * occ.resolution
    assert max(got) == pytest.approx(len(cells) / 100 * math.exp(-d / 5.0), rel=0.05)


def test_nearest_frontier_defaults_take_a_group_of_eight_a_metre_away():
    """A 1 x 3 strip of unknown cells has 8 frontier cells (min_size's default counts it);
    1 m away it is beyond min_distance's default 0.5 m."""
    state = np.zeros((60, 80), np.int8)
    state[30, 40:43] = -1
    occ = OccupancyMap.from_layout(state, ORIGIN)
    assert int(frontier_mask(occ).sum()) == 8
    got = nearest_frontier(occ, *occ.to_world(30, 20))
    assert got is not None and occ.to_cell(*got)[1] in range(39, 44)


def test_nearest_frontier_goes_on_past_a_group_too_close_and_judges_groups_by_their_nearest_cell():
    state = np.zeros((60, 80), np.int8)
    state[3, 17:20] = -1      # label 1 (first in raster order): 0.05 m from a robot at (2, 18)
    state[10:50, 30] = -1     # a long group: its first cell far, its nearest 0.6 m from (45, 18)
    state[44:48, 50] = -1     # a small one 1.6 m from (45, 18), its first cell the nearest
    occ = OccupancyMap.from_layout(state, ORIGIN)
    got = nearest_frontier(occ, *occ.to_world(2, 18), min_size=4)
    assert got is not None and occ.to_cell(*got)[1] > 25  # not the too-close group: the next ones
    got = nearest_frontier(occ, *occ.to_world(45, 18), min_size=4)
    gi, gj = occ.to_cell(*got)
    assert gj in range(28, 33)


def test_frontier_sectors_value_a_later_small_group_by_its_own_cells():
    """Two gaps: a 3 m one in the south wall (its frontier cells come first in raster order:
    group 1) and a 0.6 m one in the east wall (group 2): the east one counts its own cells."""
    state = np.ones((62, 82), np.int8)
    state[1:61, 1:81] = 0
    state[0, 11:71] = -1        # the south wall's 3 m gap: the first frontier cells in raster order
    state[40:52, 81] = -1       # a 0.6 m gap in the east wall
    # sized for a 0.23 m inflation radius (robot 0.18 + one cell of margin)
    occ = OccupancyMap.from_layout(state, ORIGIN, OccupancyConfig(inflation_margin=0.05))
    fr = frontier_mask(occ)
    labels = ndimage.label(fr, structure=np.ones((3, 3), int))[0]
    east_cells = np.argwhere(fr[:, 75:]) + [0, 75]
    assert labels[tuple(east_cells[0])] == 2 and len(east_cells) < 40
    x, y = occ.to_world(45, 60)
    got = frontier_sectors(occ, x, y, 0.0, HEADINGS_0, 40, 5.0, coarsen=1)
    d = np.min(np.hypot(east_cells[:, 0] - 45, east_cells[:, 1] - 60)) * occ.resolution
    assert got[0] == pytest.approx(len(east_cells) / 40 * math.exp(-d / 5.0), rel=0.06)


def pocket(gap: float = 0.5) -> OccupancyMap:
    """5 cm cells, world [-4, 4] m both ways, unknown but for: a room of known floor x, y in
    [-1, 1] walled all round, its east wall open over `gap` metres about y = 0; beyond the
    opening a known corridor x in [1.05, 3], y in [-0.5, 0.5], unknown space on its three
    other sides (its frontier). The robot's room has no frontier of its own. At 0.5 m the
    map's inflation (robot radius 0.18 + 0.10) closes the opening; radius + 0.03 leaves two
    cells of it open."""
    state = np.full((160, 160), -1, np.int8)

    def cells(x0, x1, y0, y1):
        return (slice(int(round((y0 + 4) / 0.05)), int(round((y1 + 4) / 0.05))),
                slice(int(round((x0 + 4) / 0.05)), int(round((x1 + 4) / 0.05))))

    state[cells(-1.05, 1.05, -1.05, 1.05)] = 1
    state[cells(-1.0, 1.0, -1.0, 1.0)] = 0
    state[cells(1.0, 1.05, -0.5 * gap, 0.5 * gap)] = 0
    state[cells(1.05, 3.0, -0.5, 0.5)] = 0
    return OccupancyMap.from_layout(state, (-4.0, -4.0), OccupancyConfig(stride=1))


def narrow_pocket(width: float = 1.5) -> OccupancyMap:
    """pocket(), but the corridor beyond the opening (x in [1.05, 2.5]) is `width` metres
    across and walled along both sides; only its far end (x = 2.5) opens on unknown space.
    At 1.5 m its frontier is 18 cells on the map inflated as configured, 22 on radius + 0.03."""
    state = pocket().state.copy()
    state[state == 0] = -1
    state[state == 1] = -1

    def cells(x0, x1, y0, y1):
        return (slice(int(round((y0 + 4) / 0.05)), int(round((y1 + 4) / 0.05))),
                slice(int(round((x0 + 4) / 0.05)), int(round((x1 + 4) / 0.05))))

    state[cells(-1.05, 1.05, -1.05, 1.05)] = 1
    state[cells(-1.0, 1.0, -1.0, 1.0)] = 0
    state[cells(1.0, 2.5, -0.5 * width - 0.05, 0.5 * width + 0.05)] = 1
    state[cells(1.0, 1.05, -0.25, 0.25)] = 0
    state[cells(1.05, 2.5, -0.5 * width, 0.5 * width)] = 0
    return OccupancyMap.from_layout(state, (-4.0, -4.0), OccupancyConfig(stride=1))


def test_a_frontier_beyond_an_opening_the_inflation_closes_is_not_reachable_until_it_is_inflated_less():
    occ = pocket()
    assert occ.inflation_margin == pytest.approx(0.10)
    assert frontier_reachable(occ, 0.0, 0.0, 20) is False
    assert frontier_reachable(occ, 2.0, 0.0, 20) is True  # from the corridor it is
    occ.set_inflation_margin(0.03)
    assert occ.inflation_margin == pytest.approx(0.03)
    assert frontier_reachable(occ, 0.0, 0.0, 20) is True
    occ.set_inflation_margin(None)
    assert frontier_reachable(occ, 0.0, 0.0, 20) is False
    assert frontier_reachable(pocket(gap=0.8), 0.0, 0.0, 20) is True  # a door's width stays open
    with pytest.raises(ValueError, match="margin"):
        occ.set_inflation_margin(-0.01)


def test_no_frontier_left_or_only_small_ones_is_none_not_enclosed():
    occ = pocket()
    assert frontier_reachable(occ, 0.0, 0.0, 10_000) is None
    known = OccupancyMap.from_layout(np.where(occ.state < 0, 1, occ.state).astype(np.int8), occ.origin,
                                     OccupancyConfig(stride=1))
    assert frontier_reachable(known, 0.0, 0.0, 20) is None
    assert frontier_reachable(OccupancyMap(), 0.0, 0.0, 20) is None


def test_the_inflated_layer_follows_the_margin_set():
    occ = pocket()
    i, j = occ.to_cell(1.025, 0.0)  # the middle of the opening
    assert occ.inflated[i, j]
    occ.set_inflation_margin(0.03)
    assert not occ.inflated[i, j]
    assert np.array_equal(occ.inflated, occ.inflated_unknown_edge(0.0, presumed=False, margin=0.03))
    occ.set_inflation_margin(None)
    assert occ.inflated[i, j]
