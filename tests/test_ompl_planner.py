"""OMPL planner, grid map helpers and grid shortest paths."""

from __future__ import annotations

import heapq
import logging
import math
import threading
from dataclasses import replace

import numpy as np
import pytest
from exec_maps import RES, inflate, two_rooms, walled_goal_map

from wmnav_plan.planning.grid_search import shortest_path, shortest_path_length
from wmnav_plan.planning.gridmap import GridMap
from wmnav_plan.planning.ompl_planner import OMPLPlanner, PlannerConfig

log = logging.getLogger(__name__)

START = (1.0, 1.0)
GOAL = (9.0, 7.0)


@pytest.fixture(scope="module")
def rooms() -> GridMap:
    return two_rooms()


@pytest.fixture(scope="module")
def optimum(rooms: GridMap) -> float:
    return shortest_path_length(rooms, START, GOAL)


def assert_collision_free(grid: GridMap, path: np.ndarray, skip_first: int = 0) -> None:
    """Every point and every segment (sampled at res/10 and checked exactly) in free cells."""
    pts = path[skip_first:]
    assert grid.points_valid(pts).all()
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(int(math.ceil(np.hypot(*(b - a)) / (0.1 * grid.resolution))), 1)
        s = np.linspace(0, 1, n + 1)[:, None]
        assert grid.points_valid(a + s * (b - a)).all(), f"segment {a} -> {b} crosses a blocked cell"
        assert grid.segment_free(a, b)


# ------------------------------------------------------------------ GridMap
def test_gridmap_cells_and_clearance() -> None:
    blocked = np.zeros((10, 20), dtype=bool)
    blocked[:, 10] = True
    g = GridMap(blocked, 0.1, (-1.0, 2.0))
    assert g.to_cell(-0.95, 2.05) == (0, 0)
    assert g.to_world(0, 0) == pytest.approx((-0.95, 2.05))
    assert g.to_cell(*g.to_world(7, 13)) == (7, 13)
    assert not g.is_valid(0.05, 2.5)  # column 10
    assert g.is_valid(0.25, 2.5)
    assert not g.is_valid(-1.01, 2.5) and not g.is_valid(0.0, 3.01)  # outside
    c = g.clearance()
    assert c[5, 10] == 0.0
    assert c[5, 7] == pytest.approx(0.3)
    assert c[5, 0] == pytest.approx(0.1)  # the outside counts as blocked
    lb = g.clearance_at(-0.25, 2.55)  # cell (5, 7) centre
    assert 0.0 < lb < 0.3 - 0.05 + 1e-9  # a lower bound of the true 0.25 m to the cell edge


def test_clearance_matches_brute_force_and_clearance_at_bounds_it() -> None:
    """On a random map (origin off zero): clearance is each free centre's distance to the
    nearest blocked centre or the first centre outside the grid; clearance_at never exceeds a
    point's true distance to the blocked squares and the grid's edge, is within a quarter cell
    of it at cell centres, and is negative in blocked cells and outside."""
    rng = np.random.default_rng(5)
    h, w, res = 14, 19, 0.1
    blocked = rng.random((h, w)) < 0.15
    g = GridMap(blocked, res, origin=(-0.7, 1.3))
    x0, y0 = g.origin
    bi, bj = np.nonzero(np.pad(blocked, 1, constant_values=True))  # padded: the outside ring
    c = g.clearance()
    assert c.shape == (h, w)
    for i in range(h):
        for j in range(w):
            want = 0.0 if blocked[i, j] else res * float(np.min(np.hypot(bi - 1 - i, bj - 1 - j)))
            assert c[i, j] == pytest.approx(want, abs=1e-9), (i, j)
    sq_i, sq_j = np.nonzero(blocked)

    def true_distance(x: float, y: float) -> float:
        dx = np.maximum(np.maximum(x0 + sq_j * res - x, x - (x0 + (sq_j + 1) * res)), 0.0)
        dy = np.maximum(np.maximum(y0 + sq_i * res - y, y - (y0 + (sq_i + 1) * res)), 0.0)
        xmin, ymin, xmax, ymax = g.bounds
        return min(float(np.min(np.hypot(dx, dy))), x - xmin, xmax - x, y - ymin, ymax - y)

    for x, y in rng.uniform((x0, y0), (x0 + w * res, y0 + h * res), size=(300, 2)):
        lb, i, j = g.clearance_at(x, y), *g.to_cell(x, y)
        if blocked[i, j]:
            assert lb < 0.0
        else:
            assert lb <= true_distance(x, y) + 1e-12, (x, y)
    for i, j in zip(*np.nonzero(~blocked)):
        x, y = g.to_world(int(i), int(j))
        assert true_distance(x, y) - 0.25 * res <= g.clearance_at(x, y) <= true_distance(x, y) + 1e-12
    assert g.clearance_at(x0 - 0.05, y0 + 0.5) < 0.0 and g.clearance_at(x0 + 0.5, y0 + h * res + 0.01) < 0.0


def test_safe_fine_is_its_definition() -> None:
    """Each res/4 sub-cell is safe exactly when the square of half-width res/4 around each of
    its points lies in free cells inside the grid (the grid's outside is blocked); the extra
    last row and column are False. Brute force over a random map and safe_points at sub-cell
    centres."""
    rng = np.random.default_rng(8)
    h, w, res = 9, 11, 0.2
    blocked = rng.random((h, w)) < 0.2
    g = GridMap(blocked, res, origin=(0.3, -0.4))
    free = np.pad(~blocked, 1, constant_values=False)  # index + 1
    fine = g.safe_fine()
    k = 4
    assert fine.shape == (k * h + 1, k * w + 1) and not fine[-1].any() and not fine[:, -1].any()
    want = np.zeros_like(fine)
    for fi in range(k * h):
        for fj in range(k * w):
            rows = range((fi - 1) // k, -(-(fi + 2) // k))  # cells met by [fi - 1, fi + 2) sub-cells
            cols = range((fj - 1) // k, -(-(fj + 2) // k))
            want[fi, fj] = all(free[r + 1, c + 1] for r in rows for c in cols)
    assert np.array_equal(fine, want)
    fi, fj = np.mgrid[0 : k * h, 0 : k * w]
    pts = np.stack([0.3 + (fj.ravel() + 0.5) * res / k, -0.4 + (fi.ravel() + 0.5) * res / k], axis=1)
    assert np.array_equal(g.safe_points(pts), want[:-1, :-1].ravel())
    # everything beyond the grid on any side is unsafe and invalid (1-8 sub-cells out, the
    # other coordinate anywhere along the grid)
    q = res / k
    xmin, ymin, xmax, ymax = g.bounds
    out = [(x, y) for d in range(1, 9) for x in np.arange(xmin, xmax, q) for y in (ymin - d * q + 0.01, ymax + d * q - 0.01)]
    out += [(x, y) for d in range(1, 9) for y in np.arange(ymin, ymax, q) for x in (xmin - d * q + 0.01, xmax + d * q - 0.01)]
    out = np.asarray(out)
    assert not g.safe_points(out).any() and not g.points_valid(out).any()
    assert not any(g.is_valid(x, y) for x, y in out)


def test_gridmap_validation() -> None:
    for bad in (np.zeros(5, dtype=bool), np.zeros((0, 3), dtype=bool)):
        with pytest.raises(ValueError, match="non-empty 2-D"):
            GridMap(bad, 0.1)
    with pytest.raises(ValueError, match="resolution"):
        GridMap(np.zeros((2, 2), dtype=bool), 0.0)
    assert GridMap(np.zeros((1, 1), dtype=bool), 0.1).is_valid(0.05, 0.05)  # a one-cell grid


def test_segment_free_is_exact_at_corners() -> None:
    blocked = np.zeros((4, 4), dtype=bool)
    blocked[2, 2] = True  # cell [0.2, 0.3) x [0.2, 0.3) at 0.1 m
    g = GridMap(blocked, 0.1)
    # x + y = 0.41 clips the corner (0.2, 0.2) with a 1.4 cm chord; x + y = 0.39 misses it.
    clip_a, clip_b = np.array([0.05, 0.36]), np.array([0.36, 0.05])
    assert not g.segment_free(clip_a, clip_b)
    s = np.linspace(0.0, 1.0, 18)[:, None]  # 2.6 cm sampling misses the chord
    assert g.points_valid(clip_a + s * (clip_b - clip_a)).all()
    assert g.segment_free(np.array([0.05, 0.34]), np.array([0.34, 0.05]))
    assert g.segment_free(np.array([0.05, 0.05]), np.array([0.35, 0.15]))


# -------------------------------------------------------------- grid search
def test_grid_search_matches_hand_optimum() -> None:
    """Wall x in [4.75, 5.45) with a door y in [3.25, 3.75): the taut string crosses the door
    diagonally, touching only its upper-right corner: |(1,1)-(5.45,3.75)| + |(5.45,3.75)-(9,7)|."""
    h, w = 160, 200
    blocked = np.zeros((h, w), dtype=bool)
    blocked[:, 95:109] = True
    blocked[65:75, 95:109] = False
    g = GridMap(blocked, RES)
    hand = math.hypot(4.45, 2.75) + math.hypot(3.55, 3.25)
    res = shortest_path(g, (1.0, 1.0), (9.0, 7.0))
    assert res.length >= hand - 1e-9  # cannot beat the true optimum
    assert res.length <= hand * 1.002
    assert res.raw_length > res.length
    assert_collision_free(g, res.path)


def test_grid_search_straight_line_of_sight() -> None:
    g = two_rooms()
    res = shortest_path(g, (1.0, 1.0), (3.0, 1.6))
    assert res.found and np.allclose(res.path, [(1.0, 1.0), (3.0, 1.6)])
    assert res.length == res.raw_length == pytest.approx(math.hypot(2.0, 0.6))
    with pytest.raises(ValueError, match="goal"):
        shortest_path(g, (1.0, 1.0), (2.1, 2.2))


def test_grid_search_unreachable() -> None:
    assert math.isinf(shortest_path_length(walled_goal_map(), START, (8.0, 2.0)))
    res = shortest_path(walled_goal_map(), START, (8.0, 2.0))
    assert not res.found and res.path.shape == (0, 2) and math.isinf(res.raw_length)
    with pytest.raises(ValueError, match="free cell"):
        shortest_path_length(two_rooms(), START, (2.1, 2.2))  # inside the table
    with pytest.raises(ValueError, match="start"):
        shortest_path(two_rooms(), (2.1, 2.2), START)


def cell_path_length(free: np.ndarray, src: tuple[int, int], dst: tuple[int, int], res: float) -> float:
    """Reference: Dijkstra over cell centres, 8-connected, a diagonal step only when the whole
    2x2 block it crosses is free; metres."""
    h, w = free.shape
    dist = {src: 0.0}
    heap = [(0.0, src)]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if (i, j) == dst:
            return d
        if d > dist[(i, j)]:
            continue
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if (di, dj) == (0, 0) or not (0 <= a < h and 0 <= b < w) or not free[a, b]:
                    continue
                if di and dj and not (free[i, b] and free[a, j]):
                    continue
                nd = d + (math.sqrt(2.0) if di and dj else 1.0) * res
                if nd < dist.get((a, b), math.inf):
                    dist[(a, b)] = nd
                    heapq.heappush(heap, (nd, (a, b)))
    return math.inf


def test_grid_search_raw_length_is_the_8_connected_cell_optimum() -> None:
    """Start and goal at cell centres in a walled room with an L-shaped wall and a block: the
    raw length is exactly the 8-connected no-corner-cutting cell distance; the smoothed path
    starts and ends at the exact points, is shorter and is taut (no vertex can be skipped)."""
    h, w, res = 40, 50, 0.1
    blocked = np.zeros((h, w), dtype=bool)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True  # outer walls
    blocked[5:30, 20] = True  # the L: a vertical wall ...
    blocked[29, 8:21] = True  # ... and its foot
    blocked[12:18, 30:38] = True  # a block
    blocked[8, 40] = blocked[9, 41] = True  # two cells touching at a corner only
    g = GridMap(blocked, res, (-1.0, 0.5))
    cells = [((10, 10), (10, 30)), ((33, 3), (3, 45)), ((20, 25), (20, 45)), ((3, 25), (35, 12)), ((3, 41), (14, 40))]
    for src, dst in cells:
        start, goal = g.to_world(*src), g.to_world(*dst)
        got = shortest_path(g, start, goal)
        assert got.raw_length == pytest.approx(cell_path_length(~blocked, src, dst, res), abs=1e-9), (src, dst)
        assert np.array_equal(got.path[0], start) and np.array_equal(got.path[-1], goal)
        assert got.length <= got.raw_length
        assert_collision_free(g, got.path)
        for k in range(1, len(got.path) - 1):
            assert not g.segment_free(got.path[k - 1], got.path[k + 1]), (src, dst, k)
    # a one-cell corridor turning right after the first cell and right before the last: every
    # cell of the path counts, the first and last two included
    corridor = np.ones((12, 12), dtype=bool)
    for i, j in [(3, 2), *((2, j) for j in range(2, 11)), *((i, 10) for i in range(3, 10)),
                 *((9, j) for j in range(3, 10)), (8, 3)]:
        corridor[i, j] = False
    g = GridMap(corridor, res)
    got = shortest_path(g, g.to_world(3, 2), g.to_world(8, 3))
    assert got.raw_length == pytest.approx(cell_path_length(~corridor, (3, 2), (8, 3), res), abs=1e-9)
    # three cells round a corner, the end points off the centres (no line of sight past it)
    s, e = np.array([0.28, 0.38]), np.array([0.38, 0.28])
    got = shortest_path(g, tuple(s), tuple(e))
    corner = np.array(g.to_world(2, 2))
    assert got.raw_length == pytest.approx(np.hypot(*(corner - s)) + np.hypot(*(e - corner)), abs=1e-9)


def test_grid_search_never_steps_through_a_thin_wall_or_a_diagonal_seam() -> None:
    """A one-cell wall with a door at its far end, and a one-cell staircase wall (8-connected
    cells touching only at corners): the search goes round both, to the door."""
    h, w = 80, 80
    for kind in ("straight", "staircase"):
        blocked = np.zeros((h, w), dtype=bool)
        if kind == "straight":
            blocked[:, 40] = True
        else:
            for k in range(w):
                blocked[k, k] = True  # the diagonal i == j
        blocked[h - 4:, :] = False  # the door: the top four rows are open
        g = GridMap(blocked, RES)
        start, goal = (1.0, 3.03), (3.02, 1.0)  # on either side, far from the door (no corner on the line)
        res = shortest_path(g, start, goal)
        assert res.found and np.max(res.path[:, 1]) > (h - 4) * RES, kind  # through the door
        assert_collision_free(g, res.path)
        assert res.length > 2 * ((h - 4) * RES - 3.0), kind


def test_grid_search_raw_path_is_an_8_connected_cell_path() -> None:
    """The unsmoothed path's length lies between the smoothed one and its 8-connected bound
    (diagonal steps cost sqrt(2) cells, no more)."""
    h, w = 120, 120
    blocked = np.zeros((h, w), dtype=bool)
    blocked[20:100, 60] = True
    g = GridMap(blocked, RES)
    res = shortest_path(g, (0.5, 3.0), (5.5, 2.6))
    assert res.length < res.raw_length <= res.length * (math.sqrt(2) * 0.5 + 0.5) * 1.09 + 2 * RES
    octile = lambda a, b: (max(abs(a[0] - b[0]), abs(a[1] - b[1])) + (math.sqrt(2) - 1)  # noqa: E731
                           * min(abs(a[0] - b[0]), abs(a[1] - b[1])))
    corner_top, corner_bottom = (3.0, 5.05), (3.0, 0.95)
    bound = min(octile((0.5, 3.0), c) + octile(c, (5.5, 2.6)) for c in (corner_top, corner_bottom))
    assert res.raw_length <= bound + 4 * RES


def test_grid_search_hugs_a_round_obstacle_near_the_analytic_optimum() -> None:
    """Start and goal 3 m either side of a disc of radius 1 m: tangent, arc, tangent."""
    h, w = 160, 200
    ii, jj = np.mgrid[0:h, 0:w]
    cx, cy, r = 5.0, 4.0, 1.0
    blocked = np.hypot((jj + 0.5) * RES - cx, (ii + 0.5) * RES - cy) < r
    g = GridMap(blocked, RES)
    d = 3.0
    res = shortest_path(g, (cx - d, cy), (cx + d, cy))
    optimum = 2 * math.sqrt(d * d - r * r) + r * (math.pi - 2 * math.acos(r / d))
    assert optimum * 0.99 <= res.length <= optimum * 1.01
    assert len(res.path) > 4  # it follows the arc with several vertices
    assert_collision_free(g, res.path)


def test_nearest_free_cell_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    blocked = rng.random((30, 40)) < 0.7
    g = GridMap(blocked, 0.1, origin=(-1.0, 2.0))
    free_i, free_j = np.nonzero(~blocked)
    cx, cy = -1.0 + (free_j + 0.5) * 0.1, 2.0 + (free_i + 0.5) * 0.1
    for x, y in rng.uniform((-1.5, 1.5), (3.5, 5.5), size=(200, 2)):  # inside and outside the grid
        got = g.nearest_free_cell(float(x), float(y))
        d = np.hypot(cx - x, cy - y)
        gx, gy = g.to_world(*got)
        assert not blocked[got] and math.hypot(gx - x, gy - y) == pytest.approx(float(d.min()), abs=1e-9), (x, y)
    mask = np.zeros_like(blocked)
    mask[:, 20:] = True
    got = g.nearest_free_cell(-0.95, 2.05, mask=mask)
    assert got[1] >= 20 and not blocked[got]
    assert GridMap(np.ones((3, 3), dtype=bool), 0.1).nearest_free_cell(0.1, 0.1) is None
    # free cells far from the point (the search window grows until nothing outside can be nearer)
    sparse = np.ones((120, 90), dtype=bool)
    sparse[[3, 117, 60], [4, 80, 89]] = False
    g = GridMap(sparse, 0.05)
    fi, fj = np.nonzero(~sparse)
    for x, y in rng.uniform((-0.5, -0.5), (5.0, 6.5), size=(100, 2)):
        got = g.nearest_free_cell(float(x), float(y))
        d = np.hypot((fj + 0.5) * 0.05 - x, (fi + 0.5) * 0.05 - y)
        assert got == (int(fi[np.argmin(d)]), int(fj[np.argmin(d)])), (x, y)


# ------------------------------------------------------------------- OMPL
def test_rrtconnect_path_collision_free_and_near_optimal(rooms: GridMap, optimum: float) -> None:
    planner = OMPLPlanner(PlannerConfig(seed=7))
    r = planner.plan(rooms, START, GOAL)
    assert r.status == "ok" and r.success
    assert np.allclose(r.path[0], START) and np.allclose(r.path[-1], GOAL)
    assert r.goal_used == GOAL
    spacing = np.hypot(*np.diff(r.path, axis=0).T)
    assert spacing.max() <= planner.config.interpolation_spacing + 1e-9
    assert r.length == pytest.approx(float(spacing.sum()))
    assert_collision_free(rooms, r.path)
    assert r.length <= 1.1 * optimum, (r.length, optimum)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_rrtconnect_ratio_over_seeds(rooms: GridMap, optimum: float, seed: int) -> None:
    r = OMPLPlanner(PlannerConfig(seed=seed)).plan(rooms, START, GOAL)
    assert r.success
    assert optimum * 0.999 <= r.length <= 1.1 * optimum


def test_benchmark_rrtconnect_two_rooms(rooms: GridMap, optimum: float) -> None:
    """Figures for the report (run with -o log_cli=true --log-cli-level=INFO)."""
    ms, ratio = [], []
    for seed in range(1, 21):
        r = OMPLPlanner(PlannerConfig(seed=seed)).plan(rooms, START, GOAL)
        assert r.success
        ms.append(r.solve_ms)
        ratio.append(r.length / optimum)
    log.info("OMPL rrtconnect two_rooms: solve ms median %.2f p99 %.2f; length/optimum median %.4f max %.4f "
             "(optimum %.3f m)", np.median(ms), np.percentile(ms, 99), np.median(ratio), np.max(ratio), optimum)
    assert np.median(ratio) <= 1.05 and np.max(ratio) <= 1.1


@pytest.mark.parametrize("name", ["rrtstar", "informed_rrtstar"])
def test_optimal_planners(rooms: GridMap, optimum: float, name: str) -> None:
    """A valid path whatever the load (the quality reached in 0.2 s depends on the machine:
    bench/timing_checks.py measures it)."""
    r = OMPLPlanner(PlannerConfig(planner=name, time_budget=0.2, seed=3)).plan(rooms, START, GOAL)
    assert r.success and r.status == "ok"
    assert np.allclose(r.path[0], START) and np.allclose(r.path[-1], GOAL)
    assert_collision_free(rooms, r.path)
    assert r.length >= 0.999 * optimum


def test_deterministic_with_seed(rooms: GridMap) -> None:
    a = OMPLPlanner(PlannerConfig(seed=11, attempts=1)).plan(rooms, START, GOAL)
    b = OMPLPlanner(PlannerConfig(seed=11, attempts=1)).plan(rooms, START, GOAL)
    assert np.array_equal(a.path, b.path)
    others = [OMPLPlanner(PlannerConfig(seed=s, attempts=1)).plan(rooms, START, GOAL).waypoints for s in (12, 13, 14)]
    assert any(o.shape != a.waypoints.shape or not np.allclose(o, a.waypoints) for o in others)


def test_direct_line_of_sight_skips_sampling(rooms: GridMap) -> None:
    r = OMPLPlanner().plan(rooms, (1.0, 4.0), (4.0, 6.0))
    assert r.status == "ok" and len(r.waypoints) == 2
    assert r.length == pytest.approx(math.hypot(3.0, 2.0))


def test_goal_in_collision_snaps_to_nearest_free_cell(rooms: GridMap) -> None:
    goal = (2.1, 2.5)  # inside the inflated table
    r = OMPLPlanner().plan(rooms, START, goal)
    assert r.status == "goal_snapped" and r.goal_snapped
    assert rooms.is_valid(*r.goal_used)
    free_i, free_j = np.nonzero(~rooms.blocked)
    cx = (free_j + 0.5) * RES
    cy = (free_i + 0.5) * RES
    nearest = float(np.min(np.hypot(cx - goal[0], cy - goal[1])))
    assert math.hypot(r.goal_used[0] - goal[0], r.goal_used[1] - goal[1]) == pytest.approx(nearest)
    assert f"goal snapped {nearest:.3f} m" in r.detail
    assert np.allclose(r.path[-1], r.goal_used)
    assert_collision_free(rooms, r.path)


def test_goal_snaps_only_to_reachable_side() -> None:
    g = walled_goal_map()
    goal = (5.35, 2.0)  # in the closed wall, nearer the (unreachable) right room
    r = OMPLPlanner(PlannerConfig(goal_snap_radius=1.0)).plan(g, START, goal)
    assert r.status == "goal_snapped"
    assert r.goal_used[0] < 5.0  # snapped to the start's side
    far = OMPLPlanner(PlannerConfig(goal_snap_radius=0.3)).plan(g, START, goal)
    assert far.status == "no_path" and not far.success and far.path.shape == (0, 2)


def test_walled_off_goal_is_no_path() -> None:
    r = OMPLPlanner().plan(walled_goal_map(), START, (8.0, 2.0))  # 3 m beyond the closed door
    assert r.status == "no_path" and math.isinf(r.length) and "walled off" in r.detail


def test_walled_off_goal_near_the_wall_snaps_to_the_start_side() -> None:
    """A free goal just beyond a wall (a TV's foot behind a sofa, the far side of a wall seen
    over furniture) is approached as near as the start's side allows."""
    g = walled_goal_map()
    r = OMPLPlanner(PlannerConfig(goal_snap_radius=1.0)).plan(g, START, (5.6, 2.0))
    assert r.status == "goal_snapped" and r.goal_used[0] < 5.0
    assert_collision_free(g, r.path)


def test_start_in_inflation_escapes(rooms: GridMap) -> None:
    start = (1.0, 0.25)  # inside the bottom wall's inflation
    assert not rooms.is_valid(*start)
    r = OMPLPlanner().plan(rooms, start, GOAL)
    assert r.status == "start_escaped" and r.start_escaped
    assert np.allclose(r.path[0], start)
    assert rooms.is_valid(*r.start_used)
    d = math.hypot(r.start_used[0] - start[0], r.start_used[1] - start[1])
    assert d < 0.15 and f"start escaped {d:.3f} m" in r.detail
    esc = int(np.argmin(np.hypot(*(r.path - np.asarray(r.start_used)).T)))
    assert_collision_free(rooms, r.path, skip_first=esc)


def _neck(x0: float = 0.7, y0: float = -1.3):
    """A 4 x 3 m free grid with a blocked band (an inflated thin wall) across it at y = y0 +
    1.0 .. 1.2, and the robot standing in the band: the nearest free cell is below it (a 1 m
    pocket closed on every other side), the open part of the room above it slightly farther."""
    res = 0.05
    blocked = np.zeros((60, 80), dtype=bool)
    blocked[0, :] = blocked[-1, :] = True
    blocked[:, 0] = blocked[:, -1] = True
    blocked[20:24, :] = True  # y0 + 1.00 .. 1.20
    return GridMap(blocked, res, (x0, y0)), (x0 + 2.0, y0 + 1.06)


@pytest.mark.parametrize("origin", [(0.7, -1.3), (-3.2, 4.1)])
def test_a_start_in_collision_escapes_into_the_goals_component(origin) -> None:
    grid, start = _neck(*origin)
    x0, y0 = origin
    assert not grid.is_valid(*start)
    below = grid.nearest_free_cell(*start)
    assert grid.to_world(*below)[1] < y0 + 1.0  # the nearest free cell is in the pocket below
    goal = (x0 + 3.0, y0 + 2.5)  # in the open part above
    r = OMPLPlanner().plan(grid, start, goal)
    assert r.status == "start_escaped" and r.success
    assert r.start_used[1] > y0 + 1.2 and np.allclose(r.path[-1], goal)
    # a goal in the pocket: the nearest free cell, as before
    r = OMPLPlanner().plan(grid, start, (x0 + 1.0, y0 + 0.5))
    assert r.status == "start_escaped" and r.start_used[1] < y0 + 1.0
    # the goal's component beyond the escape radius: the nearest cell, and the goal walled off
    r = OMPLPlanner(PlannerConfig(start_escape_radius=0.12)).plan(grid, start, goal)
    assert r.status == "no_path" and "walled off" in r.detail


def test_start_deep_in_obstacle_or_outside_is_invalid(rooms: GridMap) -> None:
    planner = OMPLPlanner(PlannerConfig(start_escape_radius=0.5))
    assert planner.plan(rooms, (2.1, 2.2), GOAL).status == "start_invalid"
    assert planner.plan(rooms, (-1.0, 2.0), GOAL).status == "start_invalid"


def _zigzag() -> GridMap:
    """10 x 10 m: nine walls with 10 cm gaps at alternate ends (a path of ~90 m)."""
    h, w = 200, 200
    blocked = np.zeros((h, w), dtype=bool)
    for k, col in enumerate(range(20, 200, 20)):
        blocked[:, col : col + 2] = True
        gap = slice(1, 3) if k % 2 == 0 else slice(h - 3, h - 1)
        blocked[gap, col : col + 2] = False
    return GridMap(blocked, RES)


def test_timeout_status_when_budget_too_small() -> None:
    """A narrow zig-zag that RRTConnect cannot solve in 1 ms (or 50 iterations) reports
    "timeout", not a path, without the grid fallback."""
    g = _zigzag()
    for cfg in (PlannerConfig(time_budget=0.001, attempts=1, grid_fallback=False, max_iterations=0),
                PlannerConfig(max_iterations=50, grid_fallback=False)):
        r = OMPLPlanner(cfg).plan(g, (0.5, 5.0), (9.5, 5.0))
        assert r.status == "timeout" and not r.success and r.fallback == ""
        assert r.path.shape == (0, 2) and math.isinf(r.length) and r.goal_used == (9.5, 5.0)
        assert math.isfinite(r.solve_ms) and r.solve_ms >= 0.0 and "rrtconnect" in r.detail
    assert "50 iterations" in r.detail


def test_grid_fallback_plans_what_rrtconnect_misses() -> None:
    """The zig-zag within 50 iterations: the grid's shortest path instead, collision-free,
    from the exact start to the exact goal, and said so."""
    g = _zigzag()
    r = OMPLPlanner(PlannerConfig(max_iterations=50)).plan(g, (0.5, 5.0), (9.5, 5.0))
    assert r.success and r.status == "ok" and r.fallback == "grid" and "grid path" in r.detail
    np.testing.assert_allclose(r.path[0], (0.5, 5.0))
    np.testing.assert_allclose(r.path[-1], (9.5, 5.0))
    assert all(g.segment_free(a, b) for a, b in zip(r.path[:-1], r.path[1:]))
    optimum = shortest_path_length(g, (0.5, 5.0), (9.5, 5.0))
    assert optimum <= r.length <= 1.05 * optimum


def test_attempts_stop_by_iterations_not_by_the_clock() -> None:
    """The same problem gives the same path whatever the time budget (a guard only), and
    under a busy machine (a thread spinning beside it)."""
    g = _zigzag()
    cfg = PlannerConfig(max_iterations=3000, grid_fallback=False)
    paths = []
    for budget in (5.0, 50.0):
        paths.append(OMPLPlanner(replace(cfg, time_budget=budget)).plan(g, (0.5, 1.0), (3.5, 9.0)))
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            sum(range(1000))

    busy = [threading.Thread(target=spin) for _ in range(2)]
    for t in busy:
        t.start()
    try:
        paths.append(OMPLPlanner(cfg).plan(g, (0.5, 1.0), (3.5, 9.0)))
    finally:
        stop.set()
        for t in busy:
            t.join()
    assert len({r.status for r in paths}) == 1
    for r in paths[1:]:
        np.testing.assert_array_equal(r.path, paths[0].path)
    # the count, not the clock, ends an attempt: 50 iterations give up on the whole zig-zag
    # long before a 50 s budget would
    r = OMPLPlanner(PlannerConfig(max_iterations=50, time_budget=50.0, attempts=1, grid_fallback=False)).plan(
        g, (0.5, 5.0), (9.5, 5.0))
    assert r.status == "timeout" and r.solve_ms < 5000.0


def test_max_iterations_is_validated() -> None:
    for bad in (-1, 2.5, True, "10"):
        with pytest.raises(ValueError, match="max_iterations"):
            PlannerConfig(max_iterations=bad)


def test_start_at_and_beyond_the_grid_edges() -> None:
    """An open 4 x 3 m grid: a start on its lower or left edge is planned from; a start just
    beyond any edge (within the escape radius of a free cell) is invalid, not escaped; a grid
    without a free cell has no valid start."""
    g = GridMap(np.zeros((60, 80), dtype=bool), RES)
    planner = OMPLPlanner(PlannerConfig(start_escape_radius=0.5))
    for start in ((1.0, 0.0), (0.0, 1.0)):
        assert planner.plan(g, start, (3.0, 2.0)).success, start
    for start in ((-0.05, 1.0), (4.0, 1.0), (1.0, -0.05), (1.0, 3.0), (4.02, 3.02)):
        r = planner.plan(g, start, (3.0, 2.0))
        assert r.status == "start_invalid" and "outside" in r.detail, start
    r = planner.plan(GridMap(np.ones((5, 5), dtype=bool), RES), (0.1, 0.1), (0.2, 0.2))
    assert r.status == "start_invalid" and "no free cell" in r.detail


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="planner"):
        PlannerConfig(planner="prm")
    with pytest.raises(ValueError, match="seed"):
        PlannerConfig(seed=0)
    with pytest.raises(ValueError, match="attempts"):
        PlannerConfig(attempts=0)
    for name in ("time_budget", "validity_resolution", "interpolation_spacing"):
        with pytest.raises(ValueError, match=name):
            PlannerConfig(**{name: 0.0})
    with pytest.raises(ValueError, match="ompl_log_level.*warn"):
        PlannerConfig(ompl_log_level="loud")


def test_plans_on_a_grid_placed_off_the_origin(rooms: GridMap, optimum: float) -> None:
    """The same rooms with their origin at (-3, 2): OMPL's state space, its validity lookup
    and the start state all follow the grid's placement."""
    shifted = GridMap(rooms.blocked, rooms.resolution, (-3.0, 2.0))
    start, goal = (START[0] - 3.0, START[1] + 2.0), (GOAL[0] - 3.0, GOAL[1] + 2.0)
    r = OMPLPlanner(PlannerConfig(seed=7)).plan(shifted, start, goal)
    assert r.status == "ok" and np.allclose(r.path[0], start) and np.allclose(r.path[-1], goal)
    assert_collision_free(shifted, r.path)
    assert r.length <= 1.3 * optimum


def test_motion_checks_stay_within_half_a_cell_whatever_the_setting() -> None:
    """validity_resolution = 1 m on a map of one-cell walls: motions are still checked at
    res/2 at most, so no returned segment crosses a wall."""
    h, w = 80, 80
    blocked = np.zeros((h, w), dtype=bool)
    blocked[:, 20] = blocked[:, 40] = blocked[:, 60] = True
    blocked[:4, 20] = blocked[-4:, 40] = blocked[:4, 60] = False  # doors at alternate ends
    g = GridMap(blocked, RES)
    for seed in (1, 2, 3):
        r = OMPLPlanner(PlannerConfig(validity_resolution=1.0, seed=seed, attempts=1)).plan(g, (0.5, 2.0), (3.5, 2.0))
        assert r.success
        assert_collision_free(g, r.path)


# ------------------------------------------------------- skipping motion checks
def test_free_square_is_the_chessboard_distance_to_blocked_or_outside() -> None:
    rng = np.random.default_rng(4)
    blocked = rng.random((23, 31)) < 0.06
    g = GridMap(blocked, RES)
    fs = g.free_square()
    bi, bj = np.nonzero(blocked)
    h, w = blocked.shape
    for i in range(h):
        for j in range(w):
            outside = min(i + 1, j + 1, h - i, w - j)  # the outside is blocked
            inside = int(np.max(np.abs(np.stack([bi - i, bj - j])), axis=0).min()) if len(bi) else outside
            assert fs[i, j] == (0 if blocked[i, j] else min(outside, inside)), (i, j)


def _default_and_skipping(grid: GridMap):
    """A SpaceInformation with OMPL's default motion validator and a skipping validator, both
    over the planner's point check on `grid`."""
    from ompl import base as ob

    from wmnav_plan.planning.gridmap import FINE_SUBDIVISION
    from wmnav_plan.planning.ompl_planner import _SkippingMotionValidator, grid_state_space

    space = grid_state_space(grid, PlannerConfig().validity_resolution)
    fine = grid.safe_fine()
    rows, flat, inv = fine.shape[1], fine.astype(np.uint8).tobytes(), FINE_SUBDIVISION / grid.resolution
    ox, oy = grid.origin
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda st: flat[int((st[1] - oy) * inv) * rows + int((st[0] - ox) * inv)] == 1)
    si.setup()
    return space, si, _SkippingMotionValidator(si, space, grid, flat, inv)


@pytest.mark.parametrize("origin", [(0.0, 0.0), (-3.37, 1.21)])
def test_skipping_motion_checks_answer_as_omplss_default_validator(origin) -> None:
    """Random motions on a cluttered map, many grazing obstacles: the same answer as OMPL's
    DiscreteMotionValidator for every one, and the same segment count."""
    rng = np.random.default_rng(11)
    raw = np.zeros((120, 160), dtype=bool)
    for _ in range(40):
        i, j = rng.integers(0, 120), rng.integers(0, 160)
        raw[i:i + rng.integers(1, 12), j:j + rng.integers(1, 12)] = True
    g = GridMap(inflate(raw, 0.1), RES, origin)
    space, si, skipping = _default_and_skipping(g)
    x0, y0, x1, y1 = g.bounds
    a, b = space.allocState(), space.allocState()
    free_pts = np.array([g.to_world(i, j) for i, j in np.argwhere(~g.blocked)])
    answers = {True: 0, False: 0}
    for k in range(8000):
        p = free_pts[rng.integers(len(free_pts))] + rng.uniform(-0.5 * RES, 0.5 * RES, 2)
        length = rng.choice([0.02, 0.3, 1.0, 3.0]) * rng.random()
        # half of them along an axis, where a vouched radius has the least slack
        th = rng.uniform(0, 2 * math.pi) if k % 2 else 0.5 * math.pi * rng.integers(4)
        q = p + length * np.array([math.cos(th), math.sin(th)])
        a[0], a[1] = float(np.clip(p[0], x0, x1 - 1e-6)), float(np.clip(p[1], y0, y1 - 1e-6))
        b[0], b[1] = float(np.clip(q[0], x0, x1 - 1e-6)), float(np.clip(q[1], y0, y1 - 1e-6))
        dx, dy = b[0] - a[0], b[1] - a[1]
        assert math.ceil(math.sqrt(dx * dx + dy * dy) / space.getLongestValidSegmentLength()) == \
            space.validSegmentCount(a, b)
        want = si.checkMotion(a, b)
        assert skipping.checkMotion(a, b) == want, (k, a[0], a[1], b[0], b[1])
        answers[want] += 1
    assert min(answers.values()) > 1000  # both answers well exercised


def test_plans_are_the_same_point_for_point_with_omplss_default_validator(rooms: GridMap) -> None:
    """The whole plan (attempts, simplification) is unchanged by the skipping validator."""
    rng = np.random.default_rng(3)
    free_pts = np.array([rooms.to_world(i, j) for i, j in np.argwhere(~rooms.blocked)])
    fast, slow = OMPLPlanner(PlannerConfig()), OMPLPlanner(PlannerConfig(skip_vouched_points=False))
    planned = 0
    for _ in range(12):
        s, g = free_pts[rng.integers(len(free_pts), size=2)]
        if rooms.segment_free(s, g):
            continue
        a, b = fast.plan(rooms, tuple(s), tuple(g)), slow.plan(rooms, tuple(s), tuple(g))
        assert a.status == b.status and np.array_equal(a.waypoints, b.waypoints)
        planned += a.success
    assert planned >= 5
