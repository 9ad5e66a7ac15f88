"""Receding-horizon MPC tracking a time-stamped reference with a unicycle model.

World frame, SI units. State x = (px, py, yaw, v, omega); v, omega are the velocities held
during the interval that just ended (what the robot is doing now), controls u = (a, alpha)
change them: v[k+1] = v[k] + a dt, and the pose moves with (v[k+1], omega[k+1]) held over
the interval (zero-order hold, as `Robot.step` applies a command for one control period).
The command sent is (v[1], omega[1]); rate limits are box bounds on u, speed limits box
bounds on the states.

The NLP is built once: variables ordered stage by stage (x0, u0, x1, u1, ..., xN), each
stage's constraints the dynamics x[k+1] - F(x[k], u[k]), the start state fixed through its
bounds. The primary solver (`MPCConfig.solver`) is by default CasADi's sqpmethod with the
qrqp active-set QP solver and a Gauss-Newton Hessian (the cost is a sum of squares, so the
Hessian of the cost is constant and positive definite on the free variables, and each warm
tick converges in 1-3 SQP iterations); fatrop and IPOPT are the alternatives. IPOPT on the
same NLP is the fallback whenever the primary solution is rejected (counted in `fallbacks`).
Interpreted solvers are called through `Function.buffer()` (inputs and outputs bound once to
numpy arrays), which avoids ~140 us of Python call overhead per solve.

With `backend="c"` (and "auto", the default, for the sqp solver) the whole sqpmethod+qrqp
solver is generated as plain C (`wmnav_plan.control.mpc_codegen`), compiled once into a cache
directory and called through ctypes, which releases the GIL during the solve: a fast control
loop in one thread keeps running while another thread does Python work. When no compiler is
there or compilation fails, the interpreted solver is used instead (`backend_fallbacks`,
logged once).

Solutions are checked (finite, dynamics residual, bounds) before use; a solver's "success"
alone is not trusted, and generated solvers report none at all.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from pathlib import Path
from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np

from wmnav_plan.planning.solver_lock import IPOPT_LOCK

from wmnav_plan.control import mpc_codegen
from wmnav_plan.interfaces import VelocityCommand, wrap_angle

log = logging.getLogger(__name__)

NZ = 7
"""Variables per stage in the NLP's vector: the state (5) then the control (2)."""
_IPOPT_LOCK = IPOPT_LOCK
"""The process-wide IPOPT lock (planning.solver_lock): controllers and trajectory
optimisations on several threads take turns at IPOPT."""


class Reference(Protocol):
    """Anything with a duration (s) and states (M, 5) at given times (s from its start)."""

    @property
    def duration(self) -> float: ...

    def sample(self, t: np.ndarray) -> np.ndarray: ...


@dataclass
class TimedReference:
    """A reference from time-stamped states, linearly interpolated (held after the end)."""

    times: np.ndarray
    """(M,) increasing times from 0, seconds."""
    states: np.ndarray
    """(M, 5) states (px, py, yaw, v, omega); yaw continuous (unwrapped) along the way."""

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def sample(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([np.interp(t, self.times, self.states[:, i]) for i in range(5)], axis=1)


SOLVERS = ("sqp", "fatrop", "ipopt")
BACKENDS = ("auto", "python", "c")


@dataclass(frozen=True)
class MPCConfig:
    """Settings of `MPCController` (limits default to `RobotSpec`'s)."""

    horizon: int = 20
    """N: prediction intervals."""
    dt: float = 0.1
    """Interval length = control period, seconds."""
    v_max: float = 0.5
    """Forward speed limit, m/s."""
    v_rev: float = 0.0
    """Reverse speed limit, m/s (v >= -v_rev)."""
    omega_max: float = 1.5
    """Turn-rate limit, rad/s."""
    accel_max: float = 1.0
    """|a| limit, m/s^2."""
    alpha_max: float = 3.0
    """|alpha| limit, rad/s^2."""
    w_pos: float = 20.0
    """Weight of squared position error per stage, 1/m^2."""
    w_yaw: float = 1.0
    """Weight of squared heading error per stage, 1/rad^2."""
    w_v: float = 0.5
    """Weight of squared speed error per stage, s^2/m^2."""
    w_omega: float = 0.1
    """Weight of squared turn-rate error per stage, s^2/rad^2."""
    w_a: float = 0.05
    """Weight of squared acceleration per stage, s^4/m^2."""
    w_alpha: float = 0.02
    """Weight of squared angular acceleration per stage, s^4/rad^2."""
    terminal_factor: float = 5.0
    """The last stage's state weights are multiplied by this."""
    goal_tolerance: float = 0.05
    """`done` once the reference has ended and the robot is this close to its end, metres."""
    settle_time: float = 5.0
    """Seconds after the reference's end to get within goal_tolerance; then the controller
    stops anyway (`done` with `reached` False)."""
    solver: str = "sqp"
    """Primary solver: "sqp" (CasADi sqpmethod + qrqp, Gauss-Newton Hessian; the fast path
    and the only one `backend="c"` generates), "fatrop" or "ipopt". IPOPT is always the
    fallback."""
    backend: str = "auto"
    """How the primary solver runs: "python" (CasADi's interpreted solver through
    Function.buffer), "c" (the whole sqp solver generated as C, compiled into `cache_dir` on
    first use, about 6 s once per configuration and machine, and called through ctypes
    without the GIL; needs solver "sqp") or "auto" (the default: "c" for solver "sqp",
    "python" for the others). The C solver ticks in about 60 % of the time (median / p99
    0.32 / 0.53 ms against 0.51 / 1.02 ms, bench/results/mpc_c427243.json) and gives the
    same commands over bench/mpc.py's closed loops; over whole episodes its results differ in
    the last digits, which moved the paths of 12 of 113 benchmark episodes of preset f a
    little (the same successes; SPL 0.564 -> 0.562 and 0.563 -> 0.563,
    bench/results/f_c16abbf_mpc_auto_all). Without a working C compiler "c" and "auto" fall
    back to "python" (counted in `backend_fallbacks`)."""
    cache_dir: str | None = None
    """Directory of compiled C solvers (one subdirectory per hash of the generated code and
    the build settings); None: ~/.cache/wmnav-plan/mpc."""
    compiler: str = "cc"
    """C compiler command for `backend="c"` (gcc- or clang-compatible flags)."""
    max_iter: int = 20
    """Iteration limit of the primary solver (SQP iterations for "sqp")."""
    tol: float = 1e-6
    """Convergence tolerance of the primary solver and the fallback (sqp: the primal
    infeasibility, m or rad; fatrop/IPOPT: their overall tolerance)."""
    dual_tol: float = 1e-4
    """sqp only: tolerance on the gradient of the Lagrangian (cost units per unit of each
    variable; the cost is ~20 per m^2). 1e-4 stops most warm ticks after one SQP iteration
    with the same closed-loop tracking as 1e-6 (identical RMSE in bench/mpc.py)."""
    mu_init: float = 1e-3
    """Initial barrier parameter of the interior-point solvers (small: the warm start is
    usually close)."""
    fallback_max_iter: int = 100
    """Iteration limit of the IPOPT fallback."""
    check_tol: float = 1e-5
    """Largest accepted dynamics residual / bound violation of a solution (SI units)."""
    reference_step: float = 0.01
    """`set_reference` samples the reference once at this spacing (seconds) over its
    duration plus a horizon, and each tick interpolates that table linearly (~10 us instead
    of sampling the reference itself: a trajopt `Trajectory.sample` call costs ~0.1-0.2 ms;
    the interpolation error is ~v^2 kappa h^2 / 8, micrometres). 0: sample the reference
    at every tick."""
    velocity_state: str = "measured"
    """Where the current (v, omega) comes from: "measured" (the step arguments, clipped to
    the limits) or "command" (the last command sent, which is what a rate limiter uses)."""

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.backend == "c" and self.solver != "sqp":
            raise ValueError(f"backend 'c' generates the 'sqp' solver only, got solver {self.solver!r}")
        if self.velocity_state not in ("measured", "command"):
            raise ValueError(f"velocity_state must be 'measured' or 'command', got {self.velocity_state!r}")
        if self.horizon < 1 or not self.dt > 0.0:
            raise ValueError(f"need horizon >= 1 and dt > 0, got {self.horizon}, {self.dt}")
        if not self.reference_step >= 0.0:
            raise ValueError(f"reference_step must be >= 0, got {self.reference_step}")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {self.max_iter}")


def _dynamics(dt: float) -> ca.Function:
    """F(x, u): the zero-order-hold unicycle step of length dt (one RK4 step)."""
    x = ca.SX.sym("x", 5)
    u = ca.SX.sym("u", 2)
    v1 = x[3] + u[0] * dt
    w1 = x[4] + u[1] * dt

    def f(th):
        return ca.vertcat(v1 * ca.cos(th), v1 * ca.sin(th), w1)

    p = x[:3]
    k1 = f(p[2])
    k2 = f(p[2] + dt / 2 * k1[2])
    k3 = f(p[2] + dt / 2 * k2[2])
    k4 = f(p[2] + dt * k3[2])
    return ca.Function("F", [x, u], [ca.vertcat(p + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), v1, w1)])


def build_nlp(cfg: MPCConfig) -> dict:
    """The tracking NLP {"x", "f", "g", "p"} (SX) for `cfg`: p holds the reference states of
    stages 0..N, flattened stage by stage."""
    n = cfg.horizon
    F = _dynamics(cfg.dt)
    X = [ca.SX.sym(f"x{k}", 5) for k in range(n + 1)]
    U = [ca.SX.sym(f"u{k}", 2) for k in range(n)]
    P = ca.SX.sym("ref", 5 * (n + 1))
    wx = np.array([cfg.w_pos, cfg.w_pos, cfg.w_yaw, cfg.w_v, cfg.w_omega])
    wu = np.array([cfg.w_a, cfg.w_alpha])
    w, g, cost = [], [], 0
    for k in range(n):
        w += [X[k], U[k]]
        g.append(X[k + 1] - F(X[k], U[k]))
        scale = cfg.terminal_factor if k + 1 == n else 1.0
        cost += scale * ca.sum1(wx * (X[k + 1] - P[5 * (k + 1) : 5 * (k + 2)]) ** 2) + ca.sum1(wu * U[k] ** 2)
    w.append(X[n])
    return {"x": ca.vertcat(*w), "f": cost, "g": ca.vertcat(*g), "p": P}


def sqp_solver(cfg: MPCConfig, name: str = mpc_codegen.GENERATED) -> ca.Function:
    """sqpmethod + qrqp on `build_nlp(cfg)` with the Gauss-Newton Hessian (the cost's own,
    constant). The same Function is called interpreted and generated as C."""
    nlp = build_nlp(cfg)
    x, p = nlp["x"], nlp["p"]
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nlp["g"].numel())
    hess = ca.triu(ca.hessian(nlp["f"], x)[0])
    hess_lag = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [lam_f * hess],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    quiet = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}
    opts = {
        "qpsol": "qrqp", "qpsol_options": quiet, "hess_lag": hess_lag,
        "max_iter": cfg.max_iter, "tol_pr": cfg.tol, "tol_du": cfg.dual_tol,
        "print_header": False, "print_iteration": False, "print_status": False, "print_time": False,
        "error_on_fail": False,
    }
    return ca.nlpsol(name, "sqpmethod", nlp, opts)


class _BufferedSolver:
    """An nlpsol called through Function.buffer() with inputs/outputs bound to arrays."""

    def __init__(self, solver: ca.Function, arrays_in: list[np.ndarray], nx: int, ng: int, npar: int) -> None:
        self.solver = solver
        self.x = np.zeros(nx)
        self.f = np.zeros(1)
        self.g = np.zeros(ng)
        self.lam_x = np.zeros(nx)
        self.lam_g = np.zeros(ng)
        self.lam_p = np.zeros(npar)
        self._inputs = arrays_in
        self.iterations = 0
        """Iterations of the last solve."""
        self.reset()

    def reset(self) -> None:
        """Fresh solver memory. fatrop's memory can be left poisoned by a failed solve (after a
        NaN it hung on the next call in a test), so it is renewed after every failure."""
        self._buf, self._trigger = self.solver.buffer()
        for i, a in enumerate(self._inputs):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate([self.x, self.f, self.g, self.lam_x, self.lam_g, self.lam_p]):
            self._buf.set_res(i, memoryview(a))

    def __call__(self) -> bool:
        """Solve; True when the solver reports success."""
        self._trigger()
        stats = self._buf.stats()
        self.iterations = int(stats.get("iter_count", -1))
        return bool(stats.get("success", False))


class MPCController:
    """Tracks a `Reference`; call `step` once per control period.

    Threads: `step` is the one call a control loop makes. With the C backend its solve (the
    bulk of a tick) runs in C without the GIL, so other Python threads run meanwhile; the
    rest of `step` (~0.05 ms of numpy) holds it. One controller must not be stepped from two
    threads at once.
    """

    def __init__(self, config: MPCConfig | None = None) -> None:
        self.config = cfg = config or MPCConfig()
        n = cfg.horizon
        self._n = n
        nx, ng, npar = NZ * n + 5, 5 * n, 5 * (n + 1)

        # shared input arrays (every solver reads the same memory)
        self._w0 = np.zeros(nx)
        self._p = np.zeros(npar)
        self._lbx, self._ubx = variable_bounds(cfg)
        self._lbg = np.zeros(ng)
        self._ubg = np.zeros(ng)
        self._lam_x0 = np.zeros(nx)
        self._lam_g0 = np.zeros(ng)
        inputs = [self._w0, self._p, self._lbx, self._ubx, self._lbg, self._ubg, self._lam_x0, self._lam_g0]

        with IPOPT_LOCK:  # building CasADi solvers on two threads at once crashed (planning.solver_lock)
            nlp = build_nlp(cfg)
            ipopt_common = {"print_level": 0, "sb": "yes", "tol": cfg.tol, "mu_init": cfg.mu_init}
            ipopt_opts = {"print_time": False, "ipopt": {**ipopt_common, "max_iter": cfg.fallback_max_iter}}
            self._ipopt = _BufferedSolver(ca.nlpsol("mpc_ipopt", "ipopt", nlp, ipopt_opts), inputs, nx, ng, npar)
            self.backend = "python"
            """The backend in use: cfg.backend, or "python" after a C build failure."""
            self.backend_fallbacks = 0
            """1 when the C solver was asked for (`backend` "c", or "auto" with solver "sqp") but
            could not be built or loaded."""
            self._primary: _BufferedSolver | object
            if cfg.solver == "sqp":
                self._primary = None
                sqp = sqp_solver(cfg)
                if cfg.backend in ("c", "auto"):
                    self._primary = mpc_codegen.load_c_solver(sqp, cfg.compiler, cfg.cache_dir, inputs, nx, ng, npar)
                    if self._primary is None:
                        self.backend_fallbacks = 1
                    else:
                        self.backend = "c"
                if self._primary is None:
                    self._primary = _BufferedSolver(sqp, inputs, nx, ng, npar)
            elif cfg.solver == "fatrop":
                fatrop_opts = {
                    "structure_detection": "auto", "equality": [True] * ng, "expand": True, "print_time": False,
                    "fatrop": {"print_level": 0, "max_iter": cfg.max_iter, "tol": cfg.tol, "mu_init": cfg.mu_init},
                }
                self._primary = _BufferedSolver(ca.nlpsol("mpc_fatrop", "fatrop", nlp, fatrop_opts), inputs, nx, ng, npar)
            else:
                primary_opts = {"print_time": False, "ipopt": {**ipopt_common, "max_iter": cfg.max_iter}}
                self._primary = _BufferedSolver(ca.nlpsol("mpc_ipopt1", "ipopt", nlp, primary_opts), inputs, nx, ng, npar)

        self._ref: Reference | None = None
        self._t0: float | None = None
        self._have_guess = False
        self._prev = np.zeros(nx)
        self._prev_lam_x = np.zeros(nx)
        self._prev_lam_g = np.zeros(ng)
        self._last_cmd = VelocityCommand(0.0, 0.0)
        self._done = False
        self._arange = cfg.dt * np.arange(n + 1)
        self.reached = False
        """Whether the last reference's end was reached within goal_tolerance."""
        self.fallbacks = 0
        """Ticks on which the primary solution was rejected and IPOPT took over."""
        self.rejections = 0
        """Primary solutions rejected although the solver reported success (non-finite, a
        dynamics residual or a bound violation above check_tol); each also counts as a fallback."""
        self.failures = 0
        """Ticks on which both solvers failed (the previous plan, shifted, was used)."""
        self.last_solve_ms = 0.0
        """Wall time of the last `step`'s optimisation (all solver calls), milliseconds."""
        self.last_iterations = 0
        """Iterations of the last accepted solve (-1 when unknown: the generated C solver)."""
        self.last_solver = ""
        """cfg.solver, "ipopt" (the fallback) or "none" (no solve: done, or both failed)."""
        self.last_status = "idle"
        """"ok", "fallback", "failed", "done" or "idle" (no reference)."""
        self.predicted = np.zeros((n + 1, 5))
        """The last accepted predicted state trajectory, (N + 1, 5)."""

    # ------------------------------------------------------------------ public
    @property
    def done(self) -> bool:
        """True once the end of the reference was reached within `goal_tolerance` (or
        settle_time ran out: see `reached`); the commands are (0, 0) from then on."""
        return self._done

    def set_reference(self, ref: Reference, t0: float | None = None) -> None:
        """Track `ref`; its time 0 is robot-clock `t0` (None: the time of the next `step`)."""
        self._ref = ref
        self._end = ref.sample(np.array([ref.duration]))[0]
        h = self.config.reference_step
        if h > 0.0:
            count = int(math.ceil((ref.duration + (self._n + 2) * self.config.dt) / h)) + 2
            self._table = ref.sample(h * np.arange(count))
            if not np.all(np.isfinite(self._table)):
                raise ValueError("the reference has non-finite states")
        self._t0 = t0
        self._done = False
        self.reached = False
        self._have_guess = False

    def step(self, state_estimate, v_meas: float, omega_meas: float, t: float) -> VelocityCommand:
        """One control tick at robot-clock time `t` (s) from the pose estimate (x, y, yaw)
        (world m, rad) and measured speeds (m/s, rad/s); returns the command to apply for
        the next period. Stops (0, 0) without a reference and once `done`."""
        cfg, n = self.config, self._n
        if self._ref is None or self._done:
            self.last_status, self.last_solver, self.last_solve_ms = ("done" if self._done else "idle"), "none", 0.0
            self._last_cmd = VelocityCommand(0.0, 0.0)
            return self._last_cmd
        if self._t0 is None:
            self._t0 = t
        tau = t - self._t0
        x, y, yaw = (float(c) for c in state_estimate)
        if not all(math.isfinite(c) for c in (x, y, yaw, v_meas, omega_meas, t)):
            raise ValueError(f"non-finite MPC input: pose {(x, y, yaw)}, v {v_meas}, omega {omega_meas}, t {t}")
        yaw = wrap_angle(yaw)
        end = self._end
        if tau >= self._ref.duration - 0.5 * cfg.dt:
            self.reached = math.hypot(x - end[0], y - end[1]) <= cfg.goal_tolerance
            if self.reached or tau > self._ref.duration + cfg.settle_time:
                if not self.reached:
                    log.warning("MPC stopped %.3f m from the reference's end after settle_time",
                                math.hypot(x - end[0], y - end[1]))
                self._done = True
                return self.step(state_estimate, v_meas, omega_meas, t)
        if cfg.velocity_state == "measured":
            v0, w0 = v_meas, omega_meas
        else:
            v0, w0 = self._last_cmd.v, self._last_cmd.omega
        x0 = np.array([x, y, yaw, min(max(v0, -cfg.v_rev), cfg.v_max), min(max(w0, -cfg.omega_max), cfg.omega_max)])

        ref = self._sample_reference(tau)
        ref[:, 2] += 2.0 * math.pi * round((yaw - ref[0, 2]) / (2.0 * math.pi))
        self._p[:] = ref.ravel()
        self._lbx[:5] = x0
        self._ubx[:5] = x0
        self._warm_start(x0, ref)

        shifted = self._w0.copy()
        t_start = time.perf_counter()
        # never hand non-finite numbers to a solver: fatrop may report success on them and hang later
        sol = self._solve_checked(self._primary) if np.all(np.isfinite(self._w0)) else None
        solver = cfg.solver
        if sol is None:
            self.fallbacks += 1
            self._primary.reset()
            self._guess_from_reference(x0, ref)
            sol = self._solve_checked(self._ipopt)
            solver = "ipopt"
        self.last_solve_ms = 1e3 * (time.perf_counter() - t_start)
        if sol is None:
            self.failures += 1
            self.last_status, self.last_solver = "failed", "none"
            # keep going on the previous plan (already shifted into the warm start) if any
            sol = shifted if self._have_guess else None
            if sol is None:
                self._last_cmd = VelocityCommand(0.0, 0.0)
                return self._last_cmd
        else:
            self.last_status = "ok" if solver == cfg.solver else "fallback"
            self.last_solver = solver
            self._have_guess = True
        self._prev = sol
        self.predicted = np.vstack([sol[: NZ * n].reshape(n, NZ)[:, :5], sol[NZ * n :]])
        self._last_cmd = VelocityCommand(float(sol[NZ + 3]), float(sol[NZ + 4]))
        return self._last_cmd

    def reference_at(self, tau: float) -> np.ndarray:
        """The reference's state (5,) at its time tau (s, clipped to its duration) as this
        controller reads it (from its table, see `MPCConfig.reference_step`): far cheaper
        than `Reference.sample` for one point per tick."""
        if self._ref is None:
            raise RuntimeError("no reference: call set_reference first")
        return self._lookup(np.array([min(max(tau, 0.0), self._ref.duration)]))[0]

    # ---------------------------------------------------------------- internal
    def _sample_reference(self, tau: float) -> np.ndarray:
        """Reference states (N + 1, 5) at tau, tau + dt, ... (from the table, see
        `MPCConfig.reference_step`)."""
        ref = self._lookup(tau + self._arange)
        if self.config.reference_step <= 0.0 and not np.all(np.isfinite(ref)):
            raise ValueError(f"the reference has non-finite states at t = {tau:.2f} s")
        return ref

    def _lookup(self, times: np.ndarray) -> np.ndarray:
        """Reference states (M, 5) at reference times (M,): linear interpolation in the
        table, or the reference itself with reference_step <= 0."""
        h = self.config.reference_step
        if h <= 0.0:
            return self._ref.sample(times)
        tab = self._table
        s = np.clip(times / h, 0.0, len(tab) - 1.0)
        i = np.minimum(s.astype(np.int64), len(tab) - 2)
        frac = (s - i)[:, None]
        return tab[i] * (1.0 - frac) + tab[i + 1] * frac

    def _solve_checked(self, solver) -> np.ndarray | None:
        """Run one solver; the solution if it reports success and passes the checks (a
        solver that reports success on a solution failing them counts in `rejections`)."""
        try:
            if solver is self._ipopt or self.config.solver == "ipopt":
                with _IPOPT_LOCK:
                    success = solver()
            else:
                success = solver()
        except RuntimeError as err:  # a solver may throw on bad input
            log.warning("MPC solver raised: %s", err)
            return None
        if not success:
            return None
        sol = solver.x
        if not solution_ok(sol, solver.g, self._lbx, self._ubx, self.config.check_tol):
            self.rejections += 1
            return None
        self.last_iterations = solver.iterations
        self._prev_lam_x[:] = solver.lam_x
        self._prev_lam_g[:] = solver.lam_g
        return sol.copy()

    def _warm_start(self, x0: np.ndarray, ref: np.ndarray) -> None:
        """The previous solution shifted by one stage (or the reference when there is none)."""
        prev, w = self._prev, self._w0
        if not self._have_guess or not np.all(np.isfinite(prev)):
            self._guess_from_reference(x0, ref)
            return
        w[:-12] = prev[7:-5]
        w[-12:-7] = prev[-5:]  # old x_N becomes x_{N-1}, with the last control repeated
        w[-7:-5] = prev[-7:-5]
        xn, un, dt = prev[-5:], prev[-7:-5], self.config.dt
        v1, w1 = xn[3] + un[0] * dt, xn[4] + un[1] * dt
        th = xn[2] + 0.5 * w1 * dt
        w[-5:] = (xn[0] + v1 * dt * math.cos(th), xn[1] + v1 * dt * math.sin(th), xn[2] + w1 * dt, v1, w1)
        w[2::7] += 2.0 * math.pi * round((x0[2] - prev[9]) / (2.0 * math.pi))  # follow yaw wraps
        np.clip(w, self._lbx, self._ubx, out=w)
        w[:5] = x0
        # multipliers shifted the same way (an active-set QP starts from the last active set)
        lx, lg = self._lam_x0, self._lam_g0
        lx[:-7] = self._prev_lam_x[7:]
        lx[-7:-5] = self._prev_lam_x[-7:-5]
        lx[-5:] = self._prev_lam_x[-5:]
        lg[:-5] = self._prev_lam_g[5:]
        lg[-5:] = self._prev_lam_g[-5:]

    def _guess_from_reference(self, x0: np.ndarray, ref: np.ndarray) -> None:
        self._lam_x0[:] = 0.0
        self._lam_g0[:] = 0.0
        w = self._w0
        w[0::7] = ref[:, 0]
        w[1::7] = ref[:, 1]
        w[2::7] = ref[:, 2]
        w[3::7] = np.clip(ref[:, 3], -self.config.v_rev, self.config.v_max)
        w[4::7] = np.clip(ref[:, 4], -self.config.omega_max, self.config.omega_max)
        w[5::7] = 0.0
        w[6::7] = 0.0
        w[:5] = x0



def variable_bounds(cfg: MPCConfig) -> tuple[np.ndarray, np.ndarray]:
    """(lbx, ubx) of the NLP's variables: speed limits on the states of stages 1..N, rate
    limits on the controls; stage 0's state is free here (each tick fixes it to the
    measured state through these arrays)."""
    n = cfg.horizon
    lbx = np.full(NZ * n + 5, -np.inf)
    ubx = np.full(NZ * n + 5, np.inf)
    for k in range(1, n + 1):
        lbx[NZ * k + 3], ubx[NZ * k + 3] = -cfg.v_rev, cfg.v_max
        lbx[NZ * k + 4], ubx[NZ * k + 4] = -cfg.omega_max, cfg.omega_max
    for k in range(n):
        lbx[NZ * k + 5], ubx[NZ * k + 5] = -cfg.accel_max, cfg.accel_max
        lbx[NZ * k + 6], ubx[NZ * k + 6] = -cfg.alpha_max, cfg.alpha_max
    return lbx, ubx


def solution_ok(sol: np.ndarray, g: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, tol: float) -> bool:
    """Whether a solution is finite, satisfies the dynamics (|g| <= tol) and the bounds
    (within tol)."""
    if not np.all(np.isfinite(sol)) or not np.all(np.isfinite(g)):
        return False
    if g.size and np.max(np.abs(g)) > tol:
        return False
    return not (np.any(sol < lbx - tol) or np.any(sol > ubx + tol))


def export_c(cfg: MPCConfig, out_dir: str | Path) -> Path:
    """Write the generated C solver for `cfg` with its wrapper, the problem header and the
    stand-alone demo `mpc_main.c` to `out_dir` (see mpc_main.c for the build line)."""
    if cfg.solver != "sqp":
        raise ValueError(f"only the 'sqp' solver is generated as C, got {cfg.solver!r}")
    defines = {"N": cfg.horizon, "DT": cfg.dt, "V_MAX": cfg.v_max, "V_REV": cfg.v_rev, "OMEGA_MAX": cfg.omega_max,
               "ACCEL_MAX": cfg.accel_max, "ALPHA_MAX": cfg.alpha_max, "CHECK_TOL": cfg.check_tol}
    return mpc_codegen.write_sources(sqp_solver(cfg), defines, out_dir)
