"""MPC tracking on a simulated kinematic unicycle (the MPC in the loop)."""

from __future__ import annotations

import logging
import math
import time

import casadi as ca
import numpy as np
import pytest
from exec_maps import two_rooms

from wmnav_plan.control.mpc import NZ, MPCConfig, MPCController, TimedReference, build_nlp, variable_bounds
from wmnav_plan.interfaces import VelocityCommand
from wmnav_plan.planning.ompl_planner import OMPLPlanner
from wmnav_plan.planning.trajopt import TrajectoryOptimizer

log = logging.getLogger(__name__)

DT = 0.1
ACCEL, ALPHA = 1.0, 3.0


@pytest.fixture(scope="module")
def trajectory():
    grid = two_rooms()
    plan = OMPLPlanner().plan(grid, (1.0, 1.0), (9.0, 7.0))
    traj = TrajectoryOptimizer().solve(grid, plan.path, np.array([1.0, 1.0, 0.3, 0.0, 0.0]))
    assert traj.status == "ok"
    return traj


PYTHON = "python"
"""The interpreted backend, for tests of what only it reports: SQP iteration counts and
non-convergence (the generated C solver reports neither; its commands are compared with the
interpreted solver's in test_mpc_codegen.py)."""


@pytest.fixture(scope="module")
def default_mpc() -> MPCController:
    return MPCController(MPCConfig(backend=PYTHON))


def unicycle(state: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    """Exact arc motion with (v, w) held for dt (a different integrator from the MPC's)."""
    x, y, th = state
    if abs(w) < 1e-9:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    return np.array([x + v / w * (math.sin(th + w * dt) - math.sin(th)),
                     y - v / w * (math.cos(th + w * dt) - math.cos(th)), th + w * dt])


def closed_loop(mpc: MPCController, ref, start: np.ndarray, max_steps: int, t0: float = 0.0):
    """Robot: commands clipped to the rate limits (as `Robot.step` does) and held for DT;
    the MPC sees the exact pose (yaw wrapped) and the applied speeds. Returns errors to the
    reference (m), commands, (solve ms, tick ms, SQP iterations) per tick, final pose."""
    mpc.set_reference(ref, t0=t0)
    st, v, w = start.astype(float), 0.0, 0.0
    errs, cmds, ms = [], [], []
    for k in range(max_steps):
        t = t0 + k * DT
        tick = time.perf_counter()
        cmd = mpc.step((st[0], st[1], (st[2] + math.pi) % (2 * math.pi) - math.pi), v, w, t)
        tick = 1e3 * (time.perf_counter() - tick)
        if mpc.done:
            break
        cmds.append((cmd.v, cmd.omega, v, w))
        ms.append((mpc.last_solve_ms, tick, mpc.last_iterations))
        v = float(np.clip(cmd.v, v - ACCEL * DT, v + ACCEL * DT))
        w = float(np.clip(cmd.omega, w - ALPHA * DT, w + ALPHA * DT))
        st = unicycle(st, v, w, DT)
        r = ref.sample(np.array([t + DT - t0]))[0]
        errs.append(math.hypot(st[0] - r[0], st[1] - r[1]))
    return np.array(errs), np.array(cmds), np.array(ms), st


def test_tracks_trajectory_with_initial_offset_and_stops(default_mpc, trajectory) -> None:
    mpc = default_mpc  # shared with test_fallback_on_corrupt_warm_start: counters from zero whatever the order
    mpc.fallbacks = mpc.failures = 0
    start = np.array([1.05, 0.96, 0.3 + 0.1])
    errs, cmds, ms, final = closed_loop(mpc, trajectory, start, int(trajectory.duration / DT) + 60)
    assert mpc.done and mpc.reached
    rmse = float(np.sqrt(np.mean(errs**2)))
    log.info("MPC %s N=%d, %d ticks: RMSE %.4f m (timings: bench/mpc.py)", mpc.config.solver, mpc.config.horizon,
             len(ms), rmse)
    assert rmse < 0.05, rmse
    assert errs[len(errs) // 4 :].max() < 0.05  # the initial offset is gone after a while
    end = trajectory.states[-1]
    assert math.hypot(final[0] - end[0], final[1] - end[1]) <= mpc.config.goal_tolerance
    # commands within the limits and the rate limits relative to the current speeds
    assert np.all(cmds[:, 0] <= 0.5 + 1e-6) and np.all(cmds[:, 0] >= -1e-6)
    assert np.all(np.abs(cmds[:, 1]) <= 1.5 + 1e-6)
    assert np.all(np.abs(cmds[:, 0] - cmds[:, 2]) <= ACCEL * DT + 1e-6)
    assert np.all(np.abs(cmds[:, 1] - cmds[:, 3]) <= ALPHA * DT + 1e-6)
    assert mpc.fallbacks == 0 and mpc.failures == 0
    # the warm start (the last plan shifted by a stage): warm ticks converge in one or two SQP
    # iterations, most in one (iteration counts, not times: from the reference each tick
    # would take 2-4, bench/mpc.py)
    iters = ms[1:, 2]
    assert iters.max() <= 2 and np.mean(iters == 1) >= 0.6
    assert ms[0, 2] <= 4  # the first tick, from the reference as the guess
    assert mpc.last_solver == "none" and mpc.last_status == "done"
    assert mpc.step((final[0], final[1], final[2]), 0.0, 0.0, 1e3) == VelocityCommand(0.0, 0.0)


def test_no_reference_commands_stop() -> None:
    mpc = MPCController(MPCConfig(horizon=5))
    assert mpc.step((0.0, 0.0, 0.0), 0.3, 0.0, 0.0) == VelocityCommand(0.0, 0.0)
    assert mpc.last_status == "idle" and not mpc.done and mpc.last_solve_ms == 0.0


def test_solve_time_is_part_of_the_tick(trajectory) -> None:
    """last_solve_ms measures the solver calls inside a step (a consistency check, no bound
    on how long they take): non-negative and no longer than the step itself."""
    mpc = MPCController(MPCConfig(horizon=10))
    mpc.set_reference(trajectory, t0=0.0)
    for k in range(3):
        t0 = time.perf_counter()
        mpc.step((1.0, 1.0, 0.3), 0.0, 0.0, k * DT)
        wall_ms = 1e3 * (time.perf_counter() - t0)
        assert mpc.last_status == "ok" and 0.0 < mpc.last_solve_ms <= wall_ms


def test_done_at_the_first_tick_at_the_references_end() -> None:
    """A robot standing at the reference's end: done on the tick at the reference's duration
    (ticks within half a period of it count), not before and not one later."""
    ref = straight_west(6.0)
    end = ref.states[-1]
    mpc = MPCController(MPCConfig(horizon=10))
    mpc.set_reference(ref, t0=1.0)
    ticks = 0
    while not mpc.done and ticks < 100:
        mpc.step((end[0], end[1], end[2]), 0.0, 0.0, 1.0 + ticks * DT)
        ticks += 1
    assert mpc.done and mpc.reached and ticks - 1 == 60


def test_reaching_the_end_needs_both_coordinates_and_giving_up_is_logged(caplog) -> None:
    """Standing at the end's x but 0.5 m off in y is not reaching it: the controller gives up
    after settle_time, with a warning; reaching it logs nothing."""
    ref = straight_west(2.0)
    end = ref.states[-1]
    for dy, reached in ((0.5, False), (0.0, True)):
        mpc = MPCController(MPCConfig(horizon=10, settle_time=0.5))
        mpc.set_reference(ref, t0=0.0)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="wmnav_plan.control.mpc"):
            t = 0.0
            while not mpc.done and t < 5.0:
                mpc.step((end[0], end[1] + dy, end[2]), 0.0, 0.0, t)
                t += DT
        assert mpc.done and mpc.reached is reached
        assert ("settle_time" in caplog.text) is (not reached)


def test_a_measured_reverse_speed_within_v_rev_is_the_start_state() -> None:
    ref = straight_west(3.0)
    for v_rev, start_v in ((0.2, -0.15), (0.0, 0.0)):
        mpc = MPCController(MPCConfig(horizon=10, v_rev=v_rev))
        mpc.set_reference(ref, t0=0.0)
        mpc.step((0.0, 0.0, math.pi), -0.15, 0.0, 0.0)
        assert mpc.last_status == "ok" and mpc.predicted[0, 3] == pytest.approx(start_v)


def straight_west(t_end: float = 6.0) -> TimedReference:
    """Drive west (yaw = pi) at 0.3 m/s after a short ramp, then stop; crosses the +-pi wrap."""
    t = np.arange(0.0, t_end + 1e-9, 0.05)
    v = np.minimum(0.3, np.minimum(t, t_end - t))
    x = -np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    states = np.stack([x, np.zeros_like(t), np.full_like(t, math.pi), v, np.zeros_like(t)], axis=1)
    return TimedReference(t, states)


@pytest.mark.parametrize("solver, turns", [("sqp", 0), ("fatrop", 0), ("ipopt", 0), ("sqp", 2)])
def test_heading_wrap_does_not_spin(solver: str, turns: int) -> None:
    """The robot's yaw is wrapped (-pi + 0.05), the reference's is pi (or pi plus two full
    turns: a reference's yaw is continuous along the way, whatever it turned before)."""
    mpc = MPCController(MPCConfig(solver=solver))
    ref = straight_west()
    ref.states[:, 2] += turns * 2.0 * math.pi
    errs, cmds, ms, final = closed_loop(mpc, ref, np.array([0.0, 0.03, -math.pi + 0.05]), 120, t0=5.0)
    assert mpc.done
    assert np.abs(cmds[:, 1]).max() < 0.6  # no full turn the wrong way round
    assert float(np.sqrt(np.mean(errs**2))) < 0.05
    assert mpc.fallbacks == 0
    if solver == "sqp":  # the warm start follows the wrap too: no tick starts a turn off
        assert ms[1:, 2].max() <= 2


@pytest.mark.parametrize("solver", ["sqp", "fatrop"])
def test_fallback_to_ipopt_when_the_primary_fails(trajectory, solver) -> None:
    """The primary solver limited to one iteration does not converge: fatrop never, SQP not
    from a cold start 4 cm off the reference (a warm SQP tick often needs one iteration only);
    IPOPT takes over on each such tick."""
    mpc = MPCController(MPCConfig(solver=solver, max_iter=1, backend=PYTHON))
    errs, _, _, _ = closed_loop(mpc, trajectory, np.array([1.0, 1.04, 0.3]), 30)
    assert mpc.fallbacks == 30 if solver == "fatrop" else 1 <= mpc.fallbacks < 30
    assert mpc.failures == 0
    assert mpc.last_solver == "ipopt" and mpc.last_status == "fallback"
    assert errs.max() < 0.05


def test_fallback_on_corrupt_warm_start(default_mpc, trajectory, monkeypatch) -> None:
    """A NaN warm start is never handed to the primary solver; IPOPT restarts from the reference."""
    mpc = default_mpc
    mpc.set_reference(trajectory, t0=0.0)
    mpc.fallbacks = mpc.failures = 0
    mpc.step((1.0, 1.0, 0.3), 0.0, 0.0, 0.0)
    assert mpc.last_solver == "sqp"
    original = MPCController._warm_start

    def corrupt(self, x0, ref):
        original(self, x0, ref)
        self._w0[5:] = np.nan

    monkeypatch.setattr(MPCController, "_warm_start", corrupt)
    primary_calls = []
    solve = type(mpc._primary).__call__

    def counted(self):
        if self is mpc._primary:
            primary_calls.append(1)
        return solve(self)

    monkeypatch.setattr(type(mpc._primary), "__call__", counted)
    cmd = mpc.step((1.0, 1.0, 0.3), 0.0, 0.0, 0.1)
    assert primary_calls == []  # never given the NaNs
    monkeypatch.setattr(type(mpc._primary), "__call__", solve)
    assert mpc.fallbacks == 1 and mpc.last_solver == "ipopt" and mpc.last_status == "fallback"
    assert math.isfinite(cmd.v) and math.isfinite(cmd.omega)
    monkeypatch.setattr(MPCController, "_warm_start", original)
    mpc.step((1.0, 1.0, 0.3), cmd.v, cmd.omega, 0.2)
    assert mpc.last_solver == "sqp" and mpc.fallbacks == 1
    # a non-finite previous solution is not reused as a warm start
    mpc._prev = np.full_like(mpc._prev, np.nan)
    mpc.step((1.0, 1.0, 0.3), cmd.v, cmd.omega, 0.3)
    assert mpc.last_solver == "sqp" and mpc.fallbacks == 1


def test_both_solvers_failing_is_counted_and_safe(trajectory, monkeypatch) -> None:
    mpc = MPCController(MPCConfig(horizon=10, backend=PYTHON))  # one solver class for both
    mpc.set_reference(trajectory, t0=0.0)
    first = mpc.step((1.0, 1.0, 0.3), 0.0, 0.0, 0.0)
    monkeypatch.setattr(type(mpc._primary), "__call__", lambda self: False)  # every solver fails
    plan = mpc.predicted.copy()
    cmd = mpc.step((1.0, 1.0, 0.3), first.v, first.omega, 0.1)
    assert mpc.failures == 1 and mpc.fallbacks == 1 and mpc.last_status == "failed" and mpc.last_solver == "none"
    assert abs(cmd.v - first.v) <= ACCEL * DT + 1e-6  # continues the previous plan:
    assert (cmd.v, cmd.omega) == pytest.approx((plan[2, 3], plan[2, 4]))  # its next stage's speeds
    mpc.step((1.0, 1.0, 0.3), cmd.v, cmd.omega, 0.2)
    assert mpc.failures == 2 and mpc.fallbacks == 2
    fresh = MPCController(MPCConfig(horizon=10, backend=PYTHON))
    fresh.set_reference(trajectory, t0=0.0)
    assert fresh.step((1.0, 1.0, 0.3), 0.0, 0.0, 0.0) == VelocityCommand(0.0, 0.0)
    assert fresh.failures == 1


def test_gives_up_after_settle_time() -> None:
    """A robot that cannot move (e.g. blocked) is stopped settle_time after the end."""
    mpc = MPCController(MPCConfig(horizon=10, settle_time=1.0))
    ref = straight_west(2.0)
    mpc.set_reference(ref, t0=0.0)
    t = 0.0
    while not mpc.done and t < 10.0:
        mpc.step((0.0, 0.0, math.pi), 0.0, 0.0, t)
        t += DT
    assert mpc.done and not mpc.reached
    assert ref.duration + 1.0 < t <= ref.duration + 1.0 + 2 * DT
    with pytest.raises(ValueError, match="non-finite"):
        mpc.set_reference(ref)
        mpc.step((float("nan"), 0.0, 0.0), 0.0, 0.0, 0.0)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="solver"):
        MPCConfig(solver="acados")
    with pytest.raises(ValueError, match="velocity_state"):
        MPCConfig(velocity_state="guess")
    with pytest.raises(ValueError, match="backend"):
        MPCConfig(backend="fortran")
    with pytest.raises(ValueError, match="sqp"):
        MPCConfig(backend="c", solver="fatrop")
    with pytest.raises(ValueError, match="reference_step"):
        MPCConfig(reference_step=-0.1)


@pytest.mark.parametrize("corrupt", ["bounds", "below", "dynamics", "nan"])
def test_successful_solve_breaking_dynamics_or_bounds_is_rejected(trajectory, monkeypatch, corrupt) -> None:
    """A primary solve that reports success on a solution that breaks a speed bound, the
    dynamics or finiteness is rejected (counted) and IPOPT's solution is used instead."""
    mpc = MPCController(MPCConfig(horizon=10))
    mpc.set_reference(trajectory, t0=0.0)
    first = mpc.step((1.0, 1.0, 0.3), 0.0, 0.0, 0.0)
    assert mpc.last_status == "ok" and mpc.rejections == 0
    solve = type(mpc._primary).__call__

    def lying(self):
        ok = solve(self)
        if self is not mpc._primary:  # IPOPT (the same class) answers honestly
            return ok
        if corrupt == "bounds":
            self.x[7 * 3 + 3] = mpc.config.v_max + 0.2  # stage 3's speed over the limit
        elif corrupt == "below":
            self.x[7 * 2 + 6] = -mpc.config.alpha_max - 0.2  # stage 2's angular acceleration under it
        elif corrupt == "dynamics":
            self.g[7] = 0.01  # a 1 cm dynamics residual
        else:
            self.x[20] = np.nan
        return ok

    monkeypatch.setattr(type(mpc._primary), "__call__", lying)
    cmd = mpc.step((1.0, 1.0, 0.3), first.v, first.omega, 0.1)
    assert mpc.rejections == 1 and mpc.fallbacks == 1 and mpc.failures == 0
    assert mpc.last_solver == "ipopt" and mpc.last_status == "fallback"
    assert 0.0 <= cmd.v <= mpc.config.v_max and abs(cmd.v - first.v) <= ACCEL * DT + 1e-6
    assert np.all(mpc.predicted[:, 3] <= mpc.config.v_max + 1e-6)
    mpc.step((1.0, 1.0, 0.3), cmd.v, cmd.omega, 0.2)  # each rejection counts
    assert mpc.rejections == 2 and mpc.fallbacks == 2


def test_a_solver_raising_falls_back_and_is_logged(trajectory, monkeypatch, caplog) -> None:
    mpc = MPCController(MPCConfig(horizon=10, backend=PYTHON))
    mpc.set_reference(trajectory, t0=0.0)
    first = mpc.step((1.0, 1.0, 0.3), 0.0, 0.0, 0.0)
    assert mpc.last_status == "ok" and 1 <= mpc.last_iterations <= mpc.config.max_iter
    solve = type(mpc._primary).__call__

    def raising(self):
        if self is mpc._primary:
            raise RuntimeError("qrqp: bad input")
        return solve(self)

    monkeypatch.setattr(type(mpc._primary), "__call__", raising)
    with caplog.at_level(logging.WARNING, logger="wmnav_plan.control.mpc"):
        cmd = mpc.step((1.0, 1.0, 0.3), first.v, first.omega, 0.1)
    assert "qrqp: bad input" in caplog.text
    assert mpc.last_status == "fallback" and mpc.fallbacks == 1 and mpc.rejections == 0
    assert math.isfinite(cmd.v) and mpc.last_iterations >= 1


def test_velocity_state_command_starts_from_the_last_command() -> None:
    """With velocity_state="command" the MPC starts each tick from its own last command,
    so a speed measurement stuck at 0 does not hold the commands at the first rate step;
    with "measured" it does."""
    ref = straight_west(6.0)
    out = {}
    for mode in ("measured", "command"):
        mpc = MPCController(MPCConfig(horizon=10, velocity_state=mode))
        mpc.set_reference(ref, t0=0.0)
        cmds = []
        for k in range(15):
            t = k * DT
            r = ref.sample(np.array([t]))[0]
            cmds.append(mpc.step((r[0], r[1], r[2]), 0.0, 0.0, t).v)  # on the reference, measuring v = 0
            assert mpc.last_status == "ok"
        out[mode] = np.array(cmds)
    assert np.all(out["measured"] <= ACCEL * DT + 1e-6)  # one acceleration step from v = 0, every tick
    steps = np.diff(np.concatenate([[0.0], out["command"]]))
    assert np.all(np.abs(steps) <= ACCEL * DT + 1e-6)  # rate limits relative to the last command
    assert out["command"].max() > 0.25  # speeds up towards the reference's 0.3 m/s


def test_reference_table_matches_sampling_the_reference(trajectory) -> None:
    """The tabulated reference (reference_step) and sampling the reference at every tick
    give the same closed loop to well under a millimetre."""
    start = np.array([1.05, 0.96, 0.4])
    runs = [closed_loop(MPCController(MPCConfig(reference_step=h)), trajectory, start, 80) for h in (0.01, 0.0)]
    assert len(runs[0][0]) == len(runs[1][0])
    assert np.abs(runs[0][1][:, :2] - runs[1][1][:, :2]).max() < 1e-3
    assert np.abs(runs[0][0] - runs[1][0]).max() < 1e-4


def test_reference_at_reads_the_table_and_clips_to_the_reference(trajectory) -> None:
    """reference_at (the executor's tracking error, every tick) agrees with sampling the
    reference to well under a millimetre, clips outside [0, duration], and needs a reference."""
    with pytest.raises(RuntimeError):
        MPCController().reference_at(0.0)
    mpc = MPCController(MPCConfig(reference_step=0.01))
    mpc.set_reference(trajectory)
    ts = np.linspace(0.0, trajectory.duration, 37)
    got = np.array([mpc.reference_at(t) for t in ts])
    assert np.abs(got[:, :2] - trajectory.sample(ts)[:, :2]).max() < 1e-3
    np.testing.assert_allclose(mpc.reference_at(-1.0), mpc.reference_at(0.0))
    np.testing.assert_allclose(mpc.reference_at(trajectory.duration + 5.0)[:3],
                               trajectory.sample(trajectory.duration)[0][:3], atol=1e-4)


@pytest.mark.parametrize("solver", ["sqp", "fatrop", "ipopt"])
def test_solving_prints_nothing(solver, capfd) -> None:
    """A control loop's solver writes nothing to stdout/stderr: not the primary, not the IPOPT
    fallback (fatrop at one iteration falls back on every tick), not on the first solve."""
    mpc = MPCController(MPCConfig(horizon=10, solver=solver, max_iter=1 if solver == "fatrop" else 20))
    capfd.readouterr()
    mpc.set_reference(straight_west(2.0), t0=0.0)
    for k in range(3):
        mpc.step((0.0, 0.0, math.pi), 0.0, 0.0, k * DT)
    assert mpc.last_status in ("ok", "fallback") and (solver != "fatrop" or mpc.fallbacks == 3)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_cost_weighs_each_error_and_the_last_stage_by_the_terminal_factor() -> None:
    """The NLP's cost, evaluated directly: per stage 1..N the weighted squared state error to
    the reference, the last stage's times terminal_factor, plus the weighted squared controls;
    the start state's error costs nothing (it is fixed)."""
    cfg = MPCConfig(horizon=4, w_pos=20.0, w_yaw=1.5, w_v=0.5, w_omega=0.1, w_a=0.05, w_alpha=0.02,
                    terminal_factor=5.0)
    nlp = build_nlp(cfg)
    cost = ca.Function("cost", [nlp["x"], nlp["p"]], [nlp["f"]])
    n, wx = cfg.horizon, np.array([20.0, 20.0, 1.5, 0.5, 0.1])
    for stage in range(n + 1):
        for i in range(5):
            x, p = np.zeros(NZ * n + 5), np.zeros(5 * (n + 1))
            x[NZ * stage + i] = 0.1  # an error of 0.1 in one state component at one stage
            want = 0.0 if stage == 0 else wx[i] * 0.01 * (cfg.terminal_factor if stage == n else 1.0)
            assert float(cost(x, p)) == pytest.approx(want, abs=1e-12), (stage, i)
            p[5 * stage + i] = 0.1  # the reference moved there too: no error
            assert float(cost(x, p)) == pytest.approx(0.0, abs=1e-12), (stage, i)
    x = np.zeros(NZ * n + 5)
    x[NZ * 2 + 5], x[NZ * 3 + 6] = 0.2, 0.3  # controls of stages 2 and 3
    assert float(cost(x, np.zeros(5 * (n + 1)))) == pytest.approx(0.05 * 0.04 + 0.02 * 0.09, abs=1e-12)


def test_variable_bounds_limit_speeds_of_stages_one_to_n_and_every_control() -> None:
    cfg = MPCConfig(horizon=3, v_max=0.5, v_rev=0.1, omega_max=1.5, accel_max=1.0, alpha_max=3.0)
    lbx, ubx = variable_bounds(cfg)
    want_lo, want_hi = np.full(NZ * 3 + 5, -np.inf), np.full(NZ * 3 + 5, np.inf)
    for k in (1, 2, 3):  # stage 0's state is left free (each tick fixes it)
        want_lo[NZ * k + 3: NZ * k + 5] = (-0.1, -1.5)
        want_hi[NZ * k + 3: NZ * k + 5] = (0.5, 1.5)
    for k in (0, 1, 2):
        want_lo[NZ * k + 5: NZ * k + 7] = (-1.0, -3.0)
        want_hi[NZ * k + 5: NZ * k + 7] = (1.0, 3.0)
    assert np.array_equal(lbx, want_lo) and np.array_equal(ubx, want_hi)


def test_config_limits() -> None:
    MPCConfig(horizon=1, backend="c", solver="sqp")  # the smallest horizon; C for sqp
    for bad, name in ((dict(horizon=0), "horizon"), (dict(dt=0.0), "dt"), (dict(max_iter=0), "max_iter")):
        with pytest.raises(ValueError, match=name):
            MPCConfig(**bad)


def test_predicted_trajectory_follows_the_exact_unicycle(trajectory) -> None:
    """The prediction model is the zero-order-hold unicycle: each predicted stage is the
    previous pose moved along the exact arc of its (v, omega) for dt (RK4 error ~1e-8 m)."""
    mpc = MPCController(MPCConfig(horizon=20))
    closed_loop(mpc, trajectory, np.array([1.0, 1.0, 0.3]), 25)
    assert mpc.last_status == "ok"
    pred = mpc.predicted
    assert pred.shape == (21, 5) and np.abs(pred[1:, 4]).max() > 0.2  # a turning prediction
    for k in range(20):
        arc = unicycle(pred[k, :3], pred[k + 1, 3], pred[k + 1, 4], mpc.config.dt)
        np.testing.assert_allclose(pred[k + 1, :3], arc, atol=2e-5)


def test_a_fresh_controller_is_idle_at_rest() -> None:
    mpc = MPCController(MPCConfig(horizon=5, velocity_state="command"))
    assert (mpc.last_status, mpc.last_solver, mpc.last_solve_ms, mpc.last_iterations) == ("idle", "", 0.0, 0)
    assert not mpc.done and not mpc.reached and mpc.fallbacks == mpc.failures == mpc.rejections == 0
    assert mpc.predicted.shape == (6, 5) and not mpc.predicted.any()
    # "command": the first tick starts from the rest it was built in, not a turn
    mpc.set_reference(straight_west(3.0), t0=0.0)
    first = mpc.step((0.0, 0.0, math.pi), 0.0, 0.0, 0.0)
    assert mpc.last_status == "ok"
    assert abs(first.omega) <= ALPHA * DT + 1e-6 and abs(first.v) <= ACCEL * DT + 1e-6
