"""The parts of trajectory optimisation that decide without a solve (planning.trajopt): the
post-solve check that turns a solver's answer into a status, the reference timing, the trust
radii, the interval count and the trajectory's sampling. Trajectories here are built by
hand; test_trajopt.py solves."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from wmnav_plan.planning.gridmap import GridMap
from wmnav_plan.planning.trajopt import (
    Trajectory, TrajectoryOptimizer, TrajOptConfig, rk4_numpy, time_parametrize, unicycle_rk4,
)

RES = 0.05


def open_grid(blocked_box: tuple[float, float, float, float] | None = None) -> GridMap:
    """10 x 10 m from the origin, free but for an optional blocked box (x0, y0, x1, y1)."""
    b = np.zeros((200, 200), bool)
    if blocked_box is not None:
        x0, y0, x1, y1 = blocked_box
        b[int(round(y0 / RES)):int(round(y1 / RES)), int(round(x0 / RES)):int(round(x1 / RES))] = True
    return GridMap(b, RES, (0.0, 0.0))


def optimizer(**cfg) -> TrajectoryOptimizer:
    """A small optimizer (N = 2: its NLP builds in milliseconds); only its config and
    `_check` / `_radii` are used here."""
    return TrajectoryOptimizer(TrajOptConfig(n_intervals=2, max_intervals=2, **cfg))


def drive(controls, x0=(1.0, 1.0, 0.0, 0.0, 0.0), dt=0.5, substeps=2) -> Trajectory:
    """A trajectory whose knots are the exact integration of `controls` ((N, 2) a, alpha)
    from x0: the dynamics hold by construction."""
    u = np.asarray(controls, float)
    s = [np.asarray(x0, float)]
    for k in range(len(u)):
        s.append(rk4_numpy(s[-1], u[k], np.array([dt]), substeps)[0])
    n = len(u)
    return Trajectory(times=np.linspace(0.0, n * dt, n + 1), states=np.array(s), controls=u, substeps=substeps)


# a straight drive along +x from rest to rest: v 0, 0.2, 0.4, 0.2, 0 (m/s), 0.4 m
STRAIGHT = [(0.4, 0.0), (0.4, 0.0), (-0.4, 0.0), (-0.4, 0.0)]


def check(opt, grid, traj, radius=0.1, success=True, ref=None, mradius=None):
    """Run the post-solve check with the knots themselves as the reference (or `ref`) and
    every trust radius `radius` (the midpoints' `mradius`)."""
    n = len(traj.controls)
    ref = traj.states[:, :2].copy() if ref is None else np.asarray(ref, float)
    mids = rk4_numpy(traj.states[:-1], traj.controls, np.full(n, traj.duration / n / 2), 1)[:, :2]
    opt._check(grid, traj, ref, np.full(n + 1, radius), mids, np.full(n, radius if mradius is None else mradius), success)
    return traj


def test_a_consistent_trajectory_is_ok_and_only_the_solvers_word_makes_it_suboptimal():
    opt, grid = optimizer(), open_grid()
    t = check(opt, grid, drive(STRAIGHT))
    assert t.status == "ok" and t.usable and t.collision_samples == 0
    assert set(t.violations) == {"v", "omega", "a", "alpha", "dynamics", "trust", "goal", "v_end", "omega_end"}
    assert max(t.violations.values()) < 1e-9
    t = check(opt, grid, drive(STRAIGHT), success=False)
    assert t.status == "suboptimal" and t.usable


@pytest.mark.parametrize("limit, group, excess", [
    (dict(v_max=0.35), "v", 0.05), (dict(accel_max=0.3), "a", 0.1),
])
def test_a_limit_broken_beyond_the_tolerance_is_infeasible_whatever_the_solver_says(limit, group, excess):
    t = check(optimizer(**limit), open_grid(), drive(STRAIGHT))
    assert t.status == "infeasible" and not t.usable
    assert t.violations[group] == pytest.approx(excess)


def test_turn_rate_and_its_acceleration_are_checked_both_ways():
    turn = [(0.0, 0.6), (0.0, 0.6), (0.0, -0.6), (0.0, -0.6)]  # omega 0, 0.3, 0.6, 0.3, 0
    for u in (turn, [(a, -al) for a, al in turn]):  # left and right
        t = check(optimizer(omega_max=0.5), open_grid(), drive(u))
        assert t.status == "infeasible" and t.violations["omega"] == pytest.approx(0.1)
        t = check(optimizer(alpha_max=0.5), open_grid(), drive(u))
        assert t.status == "infeasible" and t.violations["alpha"] == pytest.approx(0.1)
        assert check(optimizer(omega_max=0.6, alpha_max=0.6), open_grid(), drive(u)).status == "ok"


def test_every_knot_after_the_start_is_checked():
    """A turn rate above the limit at knot 1 only (the start knot is the given state)."""
    t = check(optimizer(omega_max=0.25), open_grid(), drive([(0.0, 0.6), (0.0, -0.6), (0.0, 0.0), (0.0, 0.0)]))
    assert t.states[1, 4] == pytest.approx(0.3) and np.allclose(t.states[2:, 4], 0.0)
    assert t.status == "infeasible" and t.violations["omega"] == pytest.approx(0.05)


def test_backing_up_beyond_v_rev_is_infeasible():
    back = [(-0.4, 0.0), (-0.4, 0.0), (0.4, 0.0), (0.4, 0.0)]  # v 0, -0.2, -0.4, -0.2, 0
    assert check(optimizer(), open_grid(), drive(back)).violations["v"] == pytest.approx(0.4)  # v_rev 0
    t = check(optimizer(v_rev=0.3), open_grid(), drive(back))
    assert t.status == "infeasible" and t.violations["v"] == pytest.approx(0.1)
    assert check(optimizer(v_rev=0.4), open_grid(), drive(back)).status == "ok"


def test_knots_that_do_not_follow_the_dynamics_are_infeasible():
    t = drive(STRAIGHT)
    t.states[2, 1] += 0.01  # knot 2 jumps 1 cm sideways
    t = check(optimizer(), open_grid(), t)
    assert t.status == "infeasible" and t.violations["dynamics"] == pytest.approx(0.01, rel=1e-3)


def test_a_violation_within_the_check_tolerance_is_accepted():
    opt = optimizer()
    tol = opt.config.check_tol
    for jump, status in ((0.5 * tol, "ok"), (2.0 * tol, "infeasible")):
        t = drive(STRAIGHT)
        t.states[2, 1] += jump
        assert check(opt, open_grid(), t, ref=drive(STRAIGHT).states[:, :2]).status == status, jump


def test_leaving_the_trust_discs_is_infeasible_at_knots_and_at_midpoints():
    t = drive(STRAIGHT)
    ref = t.states[:, :2] + [0.0, 0.05]  # every reference knot 5 cm to the left (the last one too)
    ref[-1] = t.states[-1, :2]
    res = check(optimizer(), open_grid(), drive(STRAIGHT), radius=0.04, ref=ref)
    assert res.status == "infeasible" and res.violations["trust"] == pytest.approx(0.01)
    assert check(optimizer(), open_grid(), drive(STRAIGHT), radius=0.06, ref=ref).status == "ok"
    # knot discs wide enough, the midpoints' discs (around the true midpoints) of zero radius
    res = check(optimizer(), open_grid(), drive(STRAIGHT), radius=0.1, mradius=-0.02)
    assert res.status == "infeasible" and res.violations["trust"] == pytest.approx(0.02)


def test_ending_away_from_the_goal_or_still_moving_is_infeasible():
    t = drive(STRAIGHT)
    ref = t.states[:, :2].copy()
    ref[-1] += (0.0, 0.03)
    res = check(optimizer(), open_grid(), drive(STRAIGHT), ref=ref)
    assert res.status == "infeasible" and res.violations["goal"] == pytest.approx(0.03)
    moving = check(optimizer(), open_grid(), drive([(0.4, 0.0)] * 4))  # still speeding up at the end
    assert moving.status == "infeasible" and moving.violations["v_end"] == pytest.approx(0.8)
    spinning = check(optimizer(), open_grid(), drive([(0.0, -0.2)] * 4))
    assert spinning.status == "infeasible" and spinning.violations["omega_end"] == pytest.approx(0.4)


def test_a_trajectory_through_a_blocked_cell_is_a_collision():
    """The straight drive from x = 1.0 to 1.4 crosses a box at x 1.2-1.25; starting inside a
    blocked cell (the robot leaves it) is no collision."""
    t = check(optimizer(), open_grid((1.2, 0.9, 1.25, 1.1)), drive(STRAIGHT))
    assert t.status == "collision" and not t.usable and t.collision_samples >= 1
    dense = t.sample(np.arange(0.0, t.duration + 1e-9, optimizer().config.check_dt))
    x, eps = dense[:, 0], 1e-6  # every sample in the box, and no other
    assert np.sum((x > 1.2 + eps) & (x < 1.25 - eps)) <= t.collision_samples <= np.sum((x > 1.2 - eps) & (x < 1.25 + eps))
    assert check(optimizer(), open_grid((0.9, 0.9, 1.05, 1.1)), drive(STRAIGHT)).status == "ok"
    # a broken limit is reported before a collision
    assert check(optimizer(v_max=0.3), open_grid((1.2, 0.9, 1.25, 1.1)), drive(STRAIGHT)).status == "infeasible"


def test_a_trajectory_that_never_leaves_a_blocked_start_is_no_collision():
    """Only samples after the robot first reaches free space count: a short move inside the
    blocked area it started in (an inflated cell by a wall) has none."""
    t = check(optimizer(), open_grid((0.5, 0.5, 2.0, 1.5)), drive(STRAIGHT))
    assert t.collision_samples == 0 and t.status == "ok"


def test_the_dense_check_uses_check_dt():
    """A one-cell (5 cm) wall is found by a fine check and missed by one of 1 s (samples at
    x = 1.0, 1.2, 1.4)."""
    grid = open_grid((1.1, 0.9, 1.15, 1.1))
    assert check(optimizer(check_dt=0.01), grid, drive(STRAIGHT)).status == "collision"
    assert check(optimizer(check_dt=1.0), grid, drive(STRAIGHT)).status == "ok"


# -- trust radii and interval count -----------------------------------------------------------
def test_trust_radii_are_the_clearance_less_the_margin_within_their_bounds():
    grid = open_grid((5.0, 0.0, 10.0, 10.0))  # blocked from x = 5
    pts = np.array([[4.97, 5.0], [4.8, 5.0], [4.0, 5.0], [1.0, 5.0]])
    clear = np.array([grid.clearance_at(x, y) for x, y in pts])
    assert clear[0] < 0.02 < clear[1] < 0.3 < clear[2]
    r = optimizer()._radii(grid, pts)
    assert r == pytest.approx([0.02, clear[1], 0.3, 0.3])
    r = optimizer(clearance_margin=0.05, trust_radius_min=0.03, trust_radius_max=0.5)._radii(grid, pts)
    assert clear[1] - 0.05 > 0.03 and r == pytest.approx([0.03, clear[1] - 0.05, 0.5, 0.5])


def test_the_interval_count_is_a_multiple_of_n_intervals_up_to_the_cap():
    opt = TrajectoryOptimizer(TrajOptConfig(n_intervals=2, max_intervals=6, max_dt=0.5))
    assert [opt.intervals_for(d) for d in (0.1, 1.0, 1.01, 2.0, 2.5, 3.0, 3.01, 100.0)] == [2, 2, 4, 4, 6, 6, 6, 6]
    assert opt.last_nlp_ms == 0.0  # no solve yet
    with pytest.raises(ValueError, match="need 2 <= n_intervals <= max_intervals, got 1, 2"):
        TrajectoryOptimizer(TrajOptConfig(n_intervals=1, max_intervals=2))
    with pytest.raises(ValueError):
        TrajectoryOptimizer(TrajOptConfig(n_intervals=4, max_intervals=2))


# -- sampling -----------------------------------------------------------------------------------
def test_sampling_is_exact_for_constant_acceleration_and_clipped_to_the_duration():
    """Along a straight line x(t) = x0 + v0 t + a t^2 / 2 inside each interval (RK4 is exact
    for it); before 0 and after the end the knots hold."""
    t = drive(STRAIGHT)
    s = t.sample(np.array([-1.0, 0.0, 0.25, 0.75, 1.3, 2.0, 5.0]))
    x = [1.0, 1.0, 1.0 + 0.5 * 0.4 * 0.25**2, 1.0 + 0.05 + 0.2 * 0.25 + 0.5 * 0.4 * 0.25**2,
         1.0 + 0.2 + 0.4 * 0.3 - 0.5 * 0.4 * 0.3**2, 1.4, 1.4]
    v = [0.0, 0.0, 0.1, 0.3, 0.4 - 0.4 * 0.3, 0.0, 0.0]
    assert s[:, 0] == pytest.approx(x, abs=1e-12) and s[:, 3] == pytest.approx(v, abs=1e-12)
    assert np.allclose(s[:, [1, 2, 4]], [1.0, 0.0, 0.0])
    assert t.sample(1.3).shape == (1, 5)
    assert t.duration == 2.0 and drive(STRAIGHT, dt=0.25).duration == 1.0


def test_rk4_follows_an_arc_at_constant_speed_and_turn_rate():
    v, w, h = 0.5, 1.0, 0.4
    x0 = np.array([[0.0, 0.0, 0.3, v, w], [1.0, -1.0, -2.0, v, -w]])
    got = rk4_numpy(x0, np.zeros((2, 2)), np.full(2, h), 2)
    for g, (px, py, th, _, om) in zip(got, x0):
        exact = (px + v / om * (math.sin(th + om * h) - math.sin(th)), py - v / om * (math.cos(th + om * h) - math.cos(th)))
        assert g[:2] == pytest.approx(exact, abs=1e-5) and g[2] == pytest.approx(th + om * h)
        assert g[3:] == pytest.approx([v, om])
    assert rk4_numpy(x0[0], np.array([0.2, -0.1]), np.array([h]), 1)[0, 3:] == pytest.approx([v + 0.2 * h, w - 0.1 * h])


# -- the reference timing ----------------------------------------------------------------------
def test_a_straight_reference_is_the_trapezoid_of_the_limits():
    """2 m from rest to rest at v_max 0.5, accel 1: 0.5 s up, 3.5 s cruise, 0.5 s down; at
    accel 0.5: 1 s up (0.25 m), 3 s cruise, 1 s down."""
    assert time_parametrize(np.array([[0.0, 0.0], [2.0, 0.0]]), 0.0, 0.0, 0.5, 1.5, 0.5)[0][-1] == pytest.approx(5.0)
    ts, xy, yaw = time_parametrize(np.array([[0.0, 0.0], [2.0, 0.0]]), 0.0, 0.0, 0.5, 1.5, 1.0)
    assert ts[0] == 0.0 and ts[-1] == pytest.approx(4.5) and np.all(np.diff(ts) > 0)
    assert xy[0] == pytest.approx([0.0, 0.0]) and xy[-1] == pytest.approx([2.0, 0.0])
    assert len(ts) == len(xy) == len(yaw) and np.allclose(yaw, 0.0)  # no turn: no extra point
    # x(t) of the trapezoid at a few times
    for t_q, x_q in ((0.5, 0.125), (2.0, 0.875), (4.0, 2.0 - 0.125)):
        assert np.interp(t_q, ts, xy[:, 0]) == pytest.approx(x_q, abs=0.01)


@pytest.mark.parametrize("v0, total", [(0.5, 0.5 + (2.0 - 0.125) / 0.5), (0.8, 0.5 + (2.0 - 0.125) / 0.5),
                                       (-0.3, 4.5), (0.25, 0.25 + 0.5 + (2.0 - 0.09375 - 0.125) / 0.5)])
def test_the_start_speed_is_kept_within_zero_and_v_max(v0, total):
    """2 m to rest at v_max 0.5, accel 1 from a start speed: from v_max only the 0.5 s, 0.125 m
    braking and the cruise; from 0.25 m/s 0.25 s and 0.09375 m up to v_max first; a start
    above v_max counts as v_max, below 0 as rest."""
    ts, _, _ = time_parametrize(np.array([[0.0, 0.0], [2.0, 0.0]]), 0.0, v0, 0.5, 1.5, 1.0)
    assert ts[-1] == pytest.approx(total, abs=0.01)


@pytest.mark.parametrize("accel", [1.0, 0.5])
def test_a_short_reference_never_reaches_v_max(accel):
    """0.1 m: a triangle, 2 sqrt(d / a)."""
    ts, _, _ = time_parametrize(np.array([[0.0, 0.0], [0.1, 0.0]]), 0.0, 0.0, 0.5, 1.5, accel)
    assert ts[-1] == pytest.approx(2 * math.sqrt(0.1 / accel), abs=0.01)


def test_the_first_turn_goes_the_short_way_and_headings_stay_continuous():
    """Heading 3.0 rad, path along -3.0 rad: a 0.28 rad turn left (through pi), not 6 rad
    right; a path that then turns back across pi keeps its headings continuous."""
    a = -3.0
    p = np.array([[0.0, 0.0], [math.cos(a), math.sin(a)], [math.cos(a) - 1.0, math.sin(a) + 0.05]])
    ts, xy, yaw = time_parametrize(p, 3.0, 0.0, 0.5, 1.5, 1.0)
    assert ts[0] == 0.0 and np.all(np.diff(ts) > 0)
    w_c = 0.6 * 1.5
    assert yaw[1] == pytest.approx(3.0 + (2 * math.pi - 6.0)) and ts[1] == pytest.approx((2 * math.pi - 6.0) / w_c)
    assert np.allclose(xy[0], xy[1])  # the turn is in place
    assert np.max(np.abs(np.diff(yaw))) < 0.5
    assert yaw[-1] == pytest.approx(math.pi - math.atan2(0.05, 1.0) + 2 * math.pi * 0, abs=0.01)


@pytest.mark.parametrize("corner_deg", [90.0, 45.0, 20.0])
def test_a_corner_is_taken_at_the_turning_rate(corner_deg):
    """A corner: the heading changes inside one spacing piece at no more than
    turn_fraction x omega_max."""
    a = math.radians(corner_deg)
    p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0 + math.cos(a), math.sin(a)]])
    for frac in (0.6, 0.3):
        ts, xy, yaw = time_parametrize(p, 0.0, 0.0, 0.5, 1.5, 1.0, turn_fraction=frac)
        rate = np.abs(np.diff(yaw)) / np.maximum(np.diff(ts), 1e-12)
        assert rate.max() == pytest.approx(frac * 1.5, rel=1e-6)
        k = int(np.argmax(np.abs(np.diff(yaw))))
        assert np.hypot(*(xy[k + 1] - xy[k])) <= 0.05 + 1e-9  # while creeping one piece
    slow = time_parametrize(p, 0.0, 0.0, 0.5, 1.5, 1.0, turn_fraction=0.3)[0][-1]
    assert slow > time_parametrize(p, 0.0, 0.0, 0.5, 1.5, 1.0, turn_fraction=0.6)[0][-1] + a / 0.9


def test_the_spacing_sets_the_reference_points():
    p = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert len(time_parametrize(p, 0.0, 0.0, 0.5, 1.5, 1.0, spacing=0.1)[0]) == 11
    assert len(time_parametrize(p, 0.0, 0.0, 0.5, 1.5, 1.0, spacing=0.25)[0]) == 5


def test_a_path_of_one_point_is_a_reference_of_one_instant():
    for p in (np.array([[1.0, 2.0]]), np.array([[1.0, 2.0], [1.0, 2.0]])):
        ts, xy, yaw = time_parametrize(p, 0.7, 0.0, 0.5, 1.5, 1.0)
        assert ts.tolist() == [0.0] and xy.tolist() == [[1.0, 2.0]] and yaw.tolist() == [0.7]


@pytest.mark.parametrize("substeps", [1, 2, 3, 4])
def test_the_symbolic_rk4_is_the_numeric_one_at_the_end_and_at_the_midpoint(substeps):
    """The NLP's dynamics (unicycle_rk4) against rk4_numpy: the end after `substeps` steps;
    the midpoint after the first half of them (an even count) or one step of h/2 (an odd one)."""
    xs, us, hs = ca.SX.sym("x", 5), ca.SX.sym("u", 2), ca.SX.sym("h")
    step = ca.Function("F", [xs, us, hs], list(unicycle_rk4(xs, us, hs, substeps)))
    x0, u, h = np.array([1.0, -0.5, 0.7, 0.4, -0.9]), np.array([0.6, 1.5]), 0.8
    end, mid = (np.asarray(a, float).ravel() for a in step(x0, u, h))
    np.testing.assert_allclose(end, rk4_numpy(x0, u, np.array([h]), substeps)[0], rtol=0, atol=1e-12)
    half = rk4_numpy(x0, u, np.array([h / 2]), substeps // 2 if substeps % 2 == 0 else 1)[0]
    np.testing.assert_allclose(mid, half, rtol=0, atol=1e-12)
    # and both are where the unicycle is (v, omega ramp linearly; the pose to RK4's accuracy)
    assert mid[3:] == pytest.approx(x0[3:] + u * h / 2, abs=1e-12)
    assert end[3:] == pytest.approx(x0[3:] + u * h, abs=1e-12)
    assert np.hypot(*(mid[:2] - x0[:2])) == pytest.approx((0.4 + 0.6 * h / 4) * h / 2, rel=0.02)


def test_the_initial_guess_follows_the_reference_within_the_limits():
    """Knots at the reference, speeds and turn rates from its differences, the start state as
    given, accelerations from the speed differences, each clipped to its limits (both sides)."""
    opt = optimizer(v_max=0.5, v_rev=0.1, omega_max=1.5, accel_max=1.0, alpha_max=3.0)
    n, dt = 6, 0.4
    tk = ts = np.linspace(0.0, n * dt, n + 1)
    seg = np.array([0.1, 0.08, 0.12, 0.16, 0.02, 0.24])  # m; pieces 1-5 / dt: 0.2, 0.3, 0.4, 0.05, 0.6 (> v_max)
    xy = np.stack([2.0 + np.concatenate([[0.0], np.cumsum(0.8 * seg)]),
                   3.0 + np.concatenate([[0.0], np.cumsum(0.6 * seg)])], axis=1)  # off the diagonal
    turn = np.array([0.1, 0.8, -0.16, -0.96, 0.24, 0.0])  # rad; 1-5 / dt: 2 (> omega_max), -0.4, -2.4, 0.6, 0
    yaw = 0.2 + np.concatenate([[0.0], np.cumsum(turn)])
    x0 = np.array([2.0, 3.0, 0.2, -0.3, 0.4])  # backing up faster than v_rev allows, turning
    w = opt._initial_guess(n, tk, ts, xy, yaw, x0, n * dt)
    assert w.shape == (7 * n + 6,) and w[-1] == n * dt
    knots = np.stack([w[7 * k: 7 * k + 5] for k in range(n + 1)])
    ctrl = np.stack([w[7 * k + 5: 7 * k + 7] for k in range(n)])
    np.testing.assert_array_equal(knots[0], x0)
    np.testing.assert_allclose(knots[1:, :2], xy[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(knots[1:, 2], yaw[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(knots[1:, 3], [0.2, 0.3, 0.4, 0.05, 0.5, 0.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(knots[1:, 4], [1.5, -0.4, -1.5, 0.6, 0.0, 0.0], rtol=0, atol=1e-9)
    # from the start speed clipped to -v_rev: (0.2 - -0.1) / dt; 0.45 / dt -> 1; the stop -0.5 / dt -> -1
    np.testing.assert_allclose(ctrl[:, 0], [0.75, 0.25, 0.25, -0.875, 1.0, -1.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ctrl[:, 1], [2.75, -3.0, -2.75, 3.0, -1.5, 0.0], rtol=0, atol=1e-9)
