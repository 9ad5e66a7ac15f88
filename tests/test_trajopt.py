"""Trajectory optimisation of planned paths (CasADi + IPOPT)."""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import pytest
from exec_maps import two_rooms
from scipy.integrate import solve_ivp

from wmnav_plan.grid import densify
from wmnav_plan.planning.gridmap import GridMap
from wmnav_plan.planning.ompl_planner import OMPLPlanner
from wmnav_plan.planning.trajopt import (
    TrajectoryOptimizer,
    TrajOptConfig,
    path_from,
    time_parametrize,
)

log = logging.getLogger(__name__)

START = (1.0, 1.0)
GOAL = (9.0, 7.0)
TOL = 1e-5


@pytest.fixture(scope="module")
def rooms() -> GridMap:
    return two_rooms()


@pytest.fixture(scope="module")
def path(rooms: GridMap) -> np.ndarray:
    r = OMPLPlanner().plan(rooms, START, GOAL)
    assert r.success
    return r.path


@pytest.fixture(scope="module")
def optimizer() -> TrajectoryOptimizer:
    return TrajectoryOptimizer(TrajOptConfig())


def assert_within_limits(traj, cfg: TrajOptConfig) -> None:
    s, u = traj.states, traj.controls
    assert np.all(s[:, 3] <= cfg.v_max + TOL) and np.all(s[:, 3] >= -cfg.v_rev - TOL)
    assert np.all(np.abs(s[:, 4]) <= cfg.omega_max + TOL)
    assert np.all(np.abs(u[:, 0]) <= cfg.accel_max + TOL)
    assert np.all(np.abs(u[:, 1]) <= cfg.alpha_max + TOL)
    # v and omega are linear inside an interval, so knot bounds hold everywhere; check anyway
    dense = traj.sample(np.linspace(0.0, traj.duration, 2000))
    assert np.all(np.abs(dense[:, 4]) <= cfg.omega_max + TOL)
    assert np.all(dense[:, 3] <= cfg.v_max + TOL)


@pytest.mark.parametrize("yaw0", [0.3, math.pi - 0.2, -1.2])
def test_trajectory_respects_limits_trust_region_and_map(rooms, path, optimizer, yaw0) -> None:
    cfg = optimizer.config
    x0 = np.array([*START, yaw0, 0.0, 0.0])
    traj = optimizer.solve(rooms, path, x0)
    assert traj.status == "ok", (traj.status, traj.solver_status, traj.violations)
    n = len(traj.controls)
    assert n % cfg.n_intervals == 0 and traj.states.shape == (n + 1, 5) and traj.controls.shape == (n, 2)
    assert traj.duration / n <= cfg.max_dt * cfg.t_scale_bounds[1]
    assert np.allclose(traj.states[0], x0)
    assert np.hypot(*(traj.states[-1, :2] - np.asarray(GOAL))) < 1e-4
    assert abs(traj.states[-1, 3]) < 1e-6 and abs(traj.states[-1, 4]) < 1e-6
    assert_within_limits(traj, cfg)
    # every knot inside its trust disc, and every disc clear of blocked cells
    d = np.hypot(*(traj.states[:, :2] - traj.reference).T)
    assert np.all(d[1:] <= traj.trust_radii[1:] + TOL)
    for (cx, cy), r in zip(traj.reference, traj.trust_radii):
        if r > cfg.trust_radius_min:
            ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
            ring = np.stack([cx + r * np.cos(ang), cy + r * np.sin(ang)], axis=1)
            assert rooms.points_valid(ring).all()
    dense = traj.sample(np.arange(0.0, traj.duration, 0.01))
    assert rooms.points_valid(dense[:, :2]).all()
    assert max(traj.violations.values()) <= cfg.check_tol
    assert traj.solve_ms > 0.0  # timing is the benchmark's business, not a test's


def test_knots_and_controls_integrate_to_the_goal(rooms, path, optimizer) -> None:
    """An independent integrator (adaptive RK45) driven by the piecewise-constant controls
    lands where the knots say: the discretisation is faithful."""
    traj = optimizer.solve(rooms, path, np.array([*START, 0.0, 0.0, 0.0]))
    dt = traj.duration / len(traj.controls)

    def rhs(t, z):
        k = min(int(t / dt), len(traj.controls) - 1)
        a, al = traj.controls[k]
        return [z[3] * math.cos(z[2]), z[3] * math.sin(z[2]), z[4], a, al]

    sol = solve_ivp(rhs, (0.0, traj.duration), traj.states[0], t_eval=traj.times, rtol=1e-9, atol=1e-9,
                    max_step=dt / 4)
    err = np.hypot(*(sol.y[:2].T - traj.states[:, :2]).T)
    assert err.max() < 0.02, err.max()
    assert np.allclose(traj.sample(traj.times), traj.states, atol=1e-6)


def test_moving_start_and_reverse_disabled(rooms, path, optimizer) -> None:
    x0 = np.array([*START, 0.2, 0.3, -0.4])
    traj = optimizer.solve(rooms, path, x0)
    assert traj.usable
    assert np.allclose(traj.states[0], x0)
    assert traj.states[:, 3].min() >= -TOL  # v_rev = 0: never backs up


def test_door_passage_does_not_cut_the_jamb(rooms, optimizer) -> None:
    """A short path through the door with a hard turn on either side."""
    r = OMPLPlanner().plan(rooms, (4.2, 1.0), (6.0, 6.8))
    assert r.success
    traj = optimizer.solve(rooms, r.path, np.array([4.2, 1.0, math.pi / 2, 0.0, 0.0]))
    assert traj.status == "ok"
    dense = traj.sample(np.arange(0.0, traj.duration, 0.005))
    assert rooms.points_valid(dense[:, :2]).all()


def test_impossible_time_is_reported_not_hidden(rooms, path) -> None:
    """T capped at a fifth of what the speed limit allows: the solver cannot succeed and the
    result must say so (the post-solve check, not the solver's word)."""
    opt = TrajectoryOptimizer(TrajOptConfig(t_scale_bounds=(0.1, 0.2), max_iter=100))
    traj = opt.solve(rooms, path, np.array([*START, 0.0, 0.0, 0.0]))
    assert traj.status == "infeasible" and not traj.usable
    assert max(traj.violations.values()) > opt.config.check_tol


def test_iteration_cap_is_not_reported_ok(rooms, path) -> None:
    opt = TrajectoryOptimizer(TrajOptConfig(max_iter=3))
    traj = opt.solve(rooms, path, np.array([*START, 2.0, 0.0, 0.0]))
    assert traj.status != "ok"
    assert "Maximum_Iterations" in traj.solver_status


def test_benchmark_solve_time(rooms, path, optimizer) -> None:
    """Figures for the report (run with -o log_cli=true --log-cli-level=INFO): the 11.6 m
    two-room path (N = 80) and a 2.8 m one (N = 40), warm solvers, various start headings."""
    short = OMPLPlanner().plan(rooms, (1.0, 7.0), (3.0, 5.0)).path
    for name, p in (("long", path), ("short", short)):
        ms = []
        for yaw0 in np.linspace(-3.0, 3.0, 8):
            traj = optimizer.solve(rooms, p, np.array([*p[0], yaw0, 0.0, 0.0]))
            assert traj.status == "ok"
            ms.append(traj.solve_ms)
        log.info("trajopt %s path (N=%d): solve ms median %.1f p99 %.1f", name, len(traj.controls),
                 np.median(ms), np.percentile(ms, 99))


def test_interval_count_grows_with_duration(optimizer) -> None:
    cfg = optimizer.config
    assert optimizer.intervals_for(5.0) == cfg.n_intervals
    assert optimizer.intervals_for(cfg.n_intervals * cfg.max_dt + 0.1) == 2 * cfg.n_intervals
    assert optimizer.intervals_for(1e4) == cfg.max_intervals


def test_short_path_uses_base_size(rooms, optimizer) -> None:
    path = np.array([[2.0, 4.0], [3.0, 4.5]])
    traj = optimizer.solve(rooms, path, np.array([2.0, 4.0, 0.0, 0.0, 0.0]))
    assert traj.status == "ok" and len(traj.controls) == optimizer.config.n_intervals
    assert np.hypot(*(traj.states[-1, :2] - path[-1])) < 1e-4


def test_time_parametrize_turns_in_place_and_respects_speed() -> None:
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    ts, xy, yaw = time_parametrize(path, math.pi / 2, 0.0, 0.5, 1.5, 1.0)
    assert np.allclose(xy[0], xy[1]) and yaw[0] == pytest.approx(math.pi / 2) and yaw[1] == pytest.approx(0.0)
    assert ts[1] == pytest.approx((math.pi / 2) / (0.6 * 1.5))  # the initial turn in place
    speed = np.hypot(*np.diff(xy, axis=0).T) / np.maximum(np.diff(ts), 1e-12)
    assert speed.max() <= 0.5 + 1e-9
    assert yaw[-1] == pytest.approx(math.pi / 2)
    assert ts[-1] > 4.0 / 0.5


def test_densify_keeps_vertices() -> None:
    p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.25]])
    d = densify(p, 0.3)
    assert np.allclose(d[0], p[0]) and np.allclose(d[-1], p[-1])
    assert any(np.allclose(q, p[1]) for q in d)
    assert np.hypot(*np.diff(d, axis=0).T).max() <= 0.3 + 1e-12


def test_a_path_needs_a_point_and_one_point_at_the_robot_is_a_stop(rooms, optimizer) -> None:
    with pytest.raises(ValueError, match="path must contain at least one point"):
        optimizer.solve(rooms, np.zeros((0, 2)), np.array([2.0, 4.0, 0.0, 0.0, 0.0]))
    traj = optimizer.solve(rooms, np.array([[2.0, 4.0]]), np.array([2.0, 4.0, 0.3, 0.0, 0.0]))
    assert traj.usable and np.allclose(traj.states[:, :2], [2.0, 4.0], atol=1e-4)
    assert traj.iterations >= 1 and traj.substeps == optimizer.config.substeps


def test_the_trajectory_carries_the_solvers_substeps(rooms) -> None:
    traj = TrajectoryOptimizer(TrajOptConfig(substeps=3, n_intervals=10, max_intervals=10)).solve(
        rooms, np.array([[2.0, 4.0], [3.0, 4.5]]), np.array([2.0, 4.0, 0.0, 0.0, 0.0]))
    assert traj.status == "ok" and traj.substeps == 3  # sample() integrates between knots as solved


def _reference(optimizer, path, x0) -> np.ndarray:
    """The reference `solve` should track: time_parametrize of the path joined to the robot,
    from its heading and speed, sampled at the N + 1 knot times (knot 0 at the robot)."""
    cfg = optimizer.config
    ts, xy, _ = time_parametrize(np.vstack([x0[:2], path]), x0[2], x0[3], cfg.v_max, cfg.omega_max, cfg.accel_max)
    t_ref = max(float(ts[-1]), 0.5)
    tk = np.linspace(0.0, t_ref, optimizer.intervals_for(t_ref) + 1)
    return np.stack([np.interp(tk, ts, xy[:, 0]), np.interp(tk, ts, xy[:, 1])], axis=1), t_ref


def test_the_reference_starts_at_the_robot_with_its_heading_and_speed(rooms, optimizer) -> None:
    """A path that does not start at the robot is joined to it; the timing starts from the
    robot's heading (a turn in place first) and speed (no restart from rest)."""
    path = np.array([[2.4, 4.0], [3.4, 4.0]])
    x0 = np.array([2.0, 4.0, 0.5, 0.3, 0.2])
    traj = optimizer.solve(rooms, path, x0)
    ref, t_ref = _reference(optimizer, path, x0)
    assert traj.usable
    np.testing.assert_allclose(traj.reference, ref, rtol=0, atol=1e-9)
    assert traj.duration <= 1.5 * t_ref  # T is free within its bounds, and stays near the reference's
    # facing away from the path (+y, the path along +x): the reference turns in place first
    x_still = np.array([2.0, 4.0, math.pi / 2, 0.0, 0.0])
    still = optimizer.solve(rooms, path, x_still)
    ref, t_ref = _reference(optimizer, path, x_still)
    np.testing.assert_allclose(still.reference, ref, rtol=0, atol=1e-9)
    turning = np.linspace(0.0, t_ref, len(ref)) < (math.pi / 2) / (0.6 * optimizer.config.omega_max)
    assert turning.sum() >= 3 and np.allclose(still.reference[turning], [2.0, 4.0], rtol=0, atol=1e-12)
    # already driving along the path at 0.3 m/s: the first knot's reference is ahead by about that
    x_moving = np.array([2.0, 4.0, 0.0, 0.3, 0.0])
    moving = optimizer.solve(rooms, path, x_moving)
    ref, t_ref = _reference(optimizer, path, x_moving)
    np.testing.assert_allclose(moving.reference, ref, rtol=0, atol=1e-9)
    dt = t_ref / (len(ref) - 1)
    assert 0.3 * dt <= moving.reference[1, 0] - 2.0 <= optimizer.config.v_max * dt  # not from rest


def test_a_plan_starting_just_behind_the_robot_is_not_driven_backwards(rooms, optimizer) -> None:
    """The plan starts where the robot stood when it was planned; after its turn towards
    the path the robot is a few centimetres ahead of that point. With start_join_radius the
    reference joins the path beyond that gap: no turn round to reach the point behind and
    back (seen in the stack: 5-6 s of a 9.6 s reference for a 1.65 m move)."""
    path = densify(np.array([[1.96, 4.0], [3.6, 4.0]]), 0.05)  # starts 4 cm behind the robot
    x0 = np.array([2.0, 4.0, 0.0, 0.0, 0.0])                  # facing along the path
    joined = path_from(x0[:2], path, 0.15)
    assert np.allclose(joined[0], x0[:2]) and np.all(joined[1:, 0] >= 2.0 + 0.15 - 1e-9)
    traj = TrajectoryOptimizer(TrajOptConfig(start_join_radius=0.15)).solve(rooms, path, x0)
    assert traj.usable
    dense = traj.sample(np.linspace(0.0, traj.duration, 400))
    assert np.all(np.abs(dense[:, 2]) < math.radians(10))     # never turns away from the path
    assert traj.duration < 1.5 * (1.6 / optimizer.config.v_max)
    assert TrajOptConfig().start_join_radius == 0.15
    # with the join switched off the reference turns round twice: a longer move
    old = TrajectoryOptimizer(TrajOptConfig(start_join_radius=0.0)).solve(rooms, path, x0)
    assert old.duration > traj.duration + 2.0
    # every point of a path inside the radius: the last one is kept (a short move still ends there)
    assert np.allclose(path_from(x0[:2], path[:2], 0.15), [x0[:2], path[1]])
    # a start inside the inflation (the plan begins with the planner's escape): nothing dropped
    blocked = np.zeros((40, 40), dtype=bool)
    blocked[:, :10] = True                                    # x < 0.5 m blocked
    g = GridMap(blocked, 0.05)
    escape = densify(np.array([[0.52, 1.0], [0.6, 1.1], [1.5, 1.1]]), 0.05)
    inside = np.array([0.45, 1.02])
    assert np.allclose(path_from(inside, escape, 0.15, g)[:2], [inside, escape[0]])
    assert not np.allclose(path_from(inside, escape, 0.15)[1], escape[0])  # without the grid it would drop it


@pytest.mark.parametrize("yaw0", [math.pi / 2, -math.pi / 2])
def test_a_hurried_turn_meets_every_limit_on_both_sides(rooms, yaw0) -> None:
    """With time weighted heavily the solver drives v, omega, a and alpha to their limits: the
    bounds it is given must hold them there (omega to the side of the turn, the rest both ways)."""
    cfg = TrajOptConfig(w_time=20.0)
    traj = TrajectoryOptimizer(cfg).solve(rooms, np.array([[2.0, 4.0], [3.4, 4.0]]), np.array([2.0, 4.0, yaw0, 0.0, 0.0]))
    assert traj.status == "ok"
    assert_within_limits(traj, cfg)
    s, u = traj.states, traj.controls
    turn = -math.copysign(1.0, yaw0)  # facing +y, the path is to the right
    assert (turn * s[:, 4]).max() == pytest.approx(cfg.omega_max, abs=1e-3)
    assert s[:, 3].max() == pytest.approx(cfg.v_max, abs=1e-3)
    for lim, col in ((cfg.accel_max, 0), (cfg.alpha_max, 1)):
        assert u[:, col].max() == pytest.approx(lim, abs=1e-3) and u[:, col].min() == pytest.approx(-lim, abs=1e-3)


def test_the_solve_is_reported_in_its_figures_and_its_log_line(rooms, optimizer, caplog) -> None:
    caplog.set_level(logging.DEBUG, logger="wmnav_plan.planning.trajopt")
    t0 = time.perf_counter()
    traj = optimizer.solve(rooms, np.array([[2.0, 4.0], [3.0, 4.5]]), np.array([2.0, 4.0, 0.0, 0.0, 0.0]))
    wall_ms = 1e3 * (time.perf_counter() - t0)
    assert traj.status == "ok" and traj.iterations >= 1
    assert 0.0 < optimizer.last_nlp_ms <= traj.solve_ms <= wall_ms
    line = [r.getMessage() for r in caplog.records if r.getMessage().startswith("trajopt ")][-1]
    assert line == (f"trajopt ok in {traj.solve_ms:.1f} ms ({traj.iterations} it), T={traj.duration:.2f} s")


def test_the_knots_track_the_reference_well_inside_the_trust_discs(rooms, optimizer) -> None:
    """An L in the open (trust discs at their 0.3 m maximum): the tracking term holds every
    knot near its reference point, the discs alone would let the corner be cut."""
    path = np.array([[2.0, 4.0], [3.4, 4.0], [3.4, 5.4]])
    traj = optimizer.solve(rooms, path, np.array([2.0, 4.0, 0.0, 0.0, 0.0]))
    assert traj.status == "ok" and traj.trust_radii.min() == optimizer.config.trust_radius_max
    d = np.hypot(*(traj.states[:, :2] - traj.reference).T)
    assert d.mean() < 0.03 and d.max() < 0.1
