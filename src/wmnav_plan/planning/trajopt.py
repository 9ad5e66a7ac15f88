"""Trajectory optimisation: a planned polyline -> a dynamically feasible unicycle trajectory.

World frame, SI units. State x = (px, py, yaw, v, omega) [m, m, rad, m/s, rad/s], controls
u = (a, alpha) [m/s^2, rad/s^2] held constant over each of N intervals of length dt = T/N,
T free (a decision variable). Continuous unicycle dynamics integrated with RK4 sub-steps.

Safety: every knot k (and the midpoint of every interval) must stay inside a disc around its
reference point whose radius is the reference point's clearance (`GridMap.clearance_at`,
clipped to [trust_radius_min, trust_radius_max]): a trust region that keeps the solution
from cutting through obstacles. The reference is the path time-parametrised with a simple
speed profile (turn in place where needed), sampled at N + 1 uniform times.

The NLP (nlpsol with the reference, trust radii as parameters; start state, T bounds as
variable bounds) is built once per interval count N and cached: N is n_intervals for short
paths and a multiple of it for long ones (dt <= max_dt). IPOPT starts from the reference. After every solve, residuals and limits are
recomputed from the returned numbers and the trajectory is densely checked against the
grid: a solver's "success" is never taken on trust.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .solver_lock import IPOPT_LOCK

from wmnav_plan.grid import densify
from wmnav_plan.planning.gridmap import GridMap

log = logging.getLogger(__name__)

USABLE_STATUSES = ("ok", "suboptimal")


# --------------------------------------------------------------------- model
def _xdot(x, u, cos, sin, stack):
    return stack([x[3] * cos(x[2]), x[3] * sin(x[2]), x[4], u[0], u[1]])


def unicycle_rk4(x: ca.SX, u: ca.SX, h: ca.SX, substeps: int) -> tuple[ca.SX, ca.SX]:
    """Symbolic (state after time h, state after h/2) with constant u: `substeps` RK4 steps
    (the midpoint comes free for an even count, else from one extra RK4 step of h/2)."""
    f = lambda z: _xdot(z, u, ca.cos, ca.sin, lambda c: ca.vertcat(*c))  # noqa: E731

    def rk4(z, d):
        k1 = f(z)
        k2 = f(z + d / 2 * k1)
        k3 = f(z + d / 2 * k2)
        k4 = f(z + d * k3)
        return z + d / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    d = h / substeps
    mid = None if substeps % 2 == 0 else rk4(x, h / 2)
    for i in range(substeps):
        x = rk4(x, d)
        if mid is None and i + 1 == substeps // 2:
            mid = x
    return x, mid


def rk4_numpy(x: np.ndarray, u: np.ndarray, h: np.ndarray, substeps: int) -> np.ndarray:
    """Vectorised `unicycle_rk4`: states (M, 5), controls (M, 2), durations (M,) -> (M, 5)."""
    x = np.array(x, dtype=float, ndmin=2)
    u = np.array(u, dtype=float, ndmin=2).T
    d = (np.asarray(h, dtype=float) / substeps)[:, None]
    f = lambda z: _xdot(z.T, u, np.cos, np.sin, lambda c: np.stack(c, axis=1))  # noqa: E731
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + d / 2 * k1)
        k3 = f(x + d / 2 * k2)
        k4 = f(x + d * k3)
        x = x + d / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def path_from(start_xy, path: np.ndarray, join_radius: float, grid: GridMap | None = None) -> np.ndarray:
    """`path` ((M, 2), world metres) as driven from `start_xy`: its leading points within
    `join_radius` of the start are dropped (the last point is always kept) and the start is
    put first. A plan starts where the robot was when it was planned, or at the centre of
    its cell; by the time the robot drives it, after turning towards it, the pose estimate
    has moved a few centimetres. Prepended to the path as it is, the start makes a
    first piece that points backwards: the reference then turns round in place, creeps
    there and turns back (measured in generated house 0: 5-6 s of a 9.6 s reference for a
    1.65 m move). With `grid`, points are dropped only when the straight join from the
    start is free on it: a start inside the inflation (a plan that begins with an escape
    to free space) keeps the way out the planner gave it."""
    start = np.asarray(start_xy, dtype=float).reshape(2)
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    near = np.hypot(path[:, 0] - start[0], path[:, 1] - start[1]) < join_radius
    k = int(np.argmin(near)) if not near.all() else len(path) - 1  # first point beyond the radius
    if k and grid is not None and not grid.segment_free(start, path[k]):
        k = 0
    rest = path[k:]
    if np.hypot(*(rest[0] - start)) <= 1e-6:
        return rest
    return np.vstack([start, rest])


def time_parametrize(path: np.ndarray, yaw0: float, v0: float, v_max: float, omega_max: float,
                     accel_max: float, spacing: float = 0.05, turn_fraction: float = 0.6):
    """A reference timing of a polyline for a unicycle starting at heading `yaw0` (rad) and
    speed `v0` (m/s): turn in place to the first segment, then drive with speeds limited by
    v_max, by accel_max (forward/backward passes) and at corners by turning at
    turn_fraction * omega_max while creeping through the next `spacing`-metre piece.
    Returns times (K,) s, points (K, 2) m, headings (K,) rad (continuous, near yaw0)."""
    pts = densify(path, spacing)
    seg = np.diff(pts, axis=0)
    dl = np.hypot(seg[:, 0], seg[:, 1])
    keep = np.concatenate([[True], dl > 1e-9])
    pts, dl, seg = pts[keep], dl[dl > 1e-9], seg[dl > 1e-9]
    if len(dl) == 0:
        return np.array([0.0]), pts[:1], np.array([yaw0])
    heads = np.arctan2(seg[:, 1], seg[:, 0])
    heads[0] = yaw0 + math.remainder(heads[0] - yaw0, 2 * math.pi)
    heads = np.unwrap(heads)
    w_c = turn_fraction * omega_max
    dth = np.abs(np.diff(heads, prepend=heads[0]))  # turn done while crossing piece i
    vlim = np.minimum(v_max, np.where(dth > 1e-9, w_c * dl / np.maximum(dth, 1e-9), v_max))
    cap = np.minimum(np.concatenate([[v_max], vlim]), np.concatenate([vlim, [0.0]]))  # per point
    v = cap.copy()
    v[0] = min(max(v0, 0.0), v_max)
    for i in range(len(dl)):  # forward pass: acceleration limit
        v[i + 1] = min(v[i + 1], math.sqrt(v[i] ** 2 + 2 * accel_max * dl[i]))
    for i in range(len(dl) - 1, -1, -1):  # backward pass: deceleration limit, rest at the end
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * accel_max * dl[i]))
    # per piece: accelerate to a peak (<= its cap), cruise, decelerate (exact trapezoid)
    va, vb, lim = v[:-1], v[1:], np.maximum(vlim, 1e-3)
    vp = np.maximum(np.minimum(lim, np.sqrt(accel_max * dl + 0.5 * (va**2 + vb**2))), np.maximum(va, vb))
    cruise = np.maximum(dl - (2 * vp**2 - va**2 - vb**2) / (2 * accel_max), 0.0)
    dt = np.maximum((2 * vp - va - vb) / accel_max + cruise / vp, dth / w_c)
    t_turn = abs(heads[0] - yaw0) / w_c
    ts = np.concatenate([[0.0, t_turn], t_turn + np.cumsum(dt)])
    xy = np.vstack([pts[:1], pts])
    yaw = np.concatenate([[yaw0], [heads[0]], heads])
    if t_turn < 1e-9:
        ts, xy, yaw = ts[1:], xy[1:], yaw[1:]
    return ts, xy, yaw


@dataclass(frozen=True)
class TrajOptConfig:
    """Settings of `TrajectoryOptimizer` (limits default to `RobotSpec`'s)."""

    n_intervals: int = 40
    """N: control intervals (N + 1 knots) for short paths; longer ones use a multiple of it."""
    max_dt: float = 0.5
    """Longest interval the reference may imply, seconds: N grows in steps of n_intervals
    (each size's solver built once, on first use) until T_ref / N <= max_dt."""
    max_intervals: int = 200
    """Cap on N; beyond it intervals get longer than max_dt."""
    substeps: int = 2
    """RK4 steps per interval in the dynamics constraints."""
    v_max: float = 0.5
    """Forward speed limit, m/s."""
    v_rev: float = 0.0
    """Reverse speed limit, m/s (v >= -v_rev); 0 = never back up (the camera looks forward)."""
    omega_max: float = 1.5
    """Turn-rate limit, rad/s."""
    accel_max: float = 1.0
    """|a| limit, m/s^2."""
    alpha_max: float = 3.0
    """|alpha| limit, rad/s^2."""
    start_join_radius: float = 0.15
    """The path's leading points within this distance of the start state are dropped and the
    start joins the first point beyond it (`path_from`), metres; 0 keeps every point. It
    saves the turn round in place that a plan starting a few cm behind the robot costs
    (generated house 0, 8 steps: 105 -> 65 s of sim time); that turn round also held the
    reference still for over 3 s, so the executor judged the robot stuck, backed off and
    replanned (7 of the 22 moves of the README's first command). Without the executor's look
    after turning first (ExecutorConfig.look_after_turn) it let 3 first moves of the
    benchmark (30 + 30 episodes, their first 3 steps, preset f) touch furniture against 1:
    the turn round had swept the camera past bearings the six panorama views see only from
    farther away, and what it saw was on the map before the robot drove. With that look,
    preset f on all 113 episodes of the benchmark's two sets (bench/results/f_*_all): 1
    contact and 2 false-positive stops at 0.15, 2 and 2 at 0 (SR 0.87 / 0.93 against 0.89 /
    0.95, SPL 0.55 / 0.55 against 0.55 / 0.53), with 25 % less sim time per decision step."""
    trust_radius_min: float = 0.02
    """Smallest trust-disc radius, metres (where the reference grazes an obstacle)."""
    trust_radius_max: float = 0.3
    """Largest trust-disc radius, metres."""
    clearance_margin: float = 0.0
    """Subtracted from the clearance before it becomes a trust radius, metres."""
    w_track: float = 100.0
    """Weight of the mean squared distance of knots to their reference, 1/m^2."""
    w_effort: float = 0.1
    """Weight of the time integral of (a/accel_max)^2 + (alpha/alpha_max)^2, 1/s."""
    w_time: float = 0.1
    """Weight of the final time T, 1/s."""
    t_scale_bounds: tuple[float, float] = (0.5, 3.0)
    """T may range over these multiples of the reference duration."""
    max_iter: int = 300
    """IPOPT iteration limit."""
    tol: float = 1e-6
    """IPOPT convergence tolerance."""
    mu_strategy: str = "adaptive"
    """IPOPT's barrier parameter update, "adaptive" or "monotone" (IPOPT's default).
    Measured on 33 problems recorded from the stack (4 houses): adaptive converged to the
    same trajectories (durations equal to 1 ms) in 12 iterations instead of 18, 24 ms
    median instead of 30."""
    check_tol: float = 1e-4
    """Largest accepted violation of any constraint in the post-solve check (SI units)."""
    check_dt: float = 0.05
    """Time step of the dense collision check of the result, seconds."""


@dataclass
class Trajectory:
    """A time-parametrised unicycle trajectory (world frame, SI units)."""

    times: np.ndarray
    """(N + 1,) knot times from 0, seconds."""
    states: np.ndarray
    """(N + 1, 5) knot states (px, py, yaw, v, omega)."""
    controls: np.ndarray
    """(N, 2) piecewise-constant (a, alpha) over each interval."""
    solve_ms: float = 0.0
    """Wall time of the optimisation, milliseconds."""
    status: str = "ok"
    """"ok", "suboptimal" (solver stopped early but every check passes: usable),
    "infeasible" (a limit, dynamics or trust constraint violated beyond check_tol) or
    "collision" (a dense sample lies in a blocked cell)."""
    violations: dict[str, float] = field(default_factory=dict)
    """Largest violation of each constraint group after the solve (0 = satisfied), SI units:
    v, omega, a, alpha, dynamics, trust, goal, v_end, omega_end."""
    collision_samples: int = 0
    """Dense samples in blocked cells (after the robot first reached free space)."""
    solver_status: str = ""
    """The solver's own return status."""
    iterations: int = 0
    substeps: int = 2
    """RK4 steps per interval used by `sample` (the same as in the optimisation)."""
    reference: np.ndarray | None = None
    """(N + 1, 2) reference knots the trajectory was tied to, world metres."""
    trust_radii: np.ndarray | None = None
    """(N + 1,) trust-disc radii around the reference knots, metres."""

    @property
    def usable(self) -> bool:
        return self.status in USABLE_STATUSES

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        """States (M, 5) at times `t` (clipped to [0, duration]) by integrating the knot
        states with the interval's controls, the same scheme as the optimisation."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        n = len(self.controls)
        dt = self.duration / n if n else 1.0
        k = np.minimum((t / dt).astype(np.int64), n - 1)
        tau = t - self.times[k]
        return rk4_numpy(self.states[k], self.controls[k], tau, self.substeps)


class TrajectoryOptimizer:
    """Turns a collision-free polyline into a `Trajectory`; build once, `solve` many times."""

    def __init__(self, config: TrajOptConfig | None = None) -> None:
        self.config = cfg = config or TrajOptConfig()
        if cfg.n_intervals < 2 or cfg.max_intervals < cfg.n_intervals:
            raise ValueError(f"need 2 <= n_intervals <= max_intervals, got {cfg.n_intervals}, {cfg.max_intervals}")
        if cfg.mu_strategy not in ("adaptive", "monotone"):
            raise ValueError(f"mu_strategy must be 'adaptive' or 'monotone', got {cfg.mu_strategy!r}")
        self._nlps: dict[int, tuple[ca.Function, np.ndarray, np.ndarray]] = {}
        self._nlp(cfg.n_intervals)  # the common size is built up front
        self.last_nlp_ms = 0.0
        """IPOPT's share of the last `solve`, milliseconds."""

    def intervals_for(self, duration: float) -> int:
        """N for a reference lasting `duration` s: the smallest multiple of n_intervals with
        dt <= max_dt, capped at max_intervals."""
        cfg = self.config
        blocks = max(1, math.ceil(duration / (cfg.max_dt * cfg.n_intervals)))
        return min(blocks * cfg.n_intervals, cfg.max_intervals)

    def _nlp(self, n: int) -> tuple[ca.Function, np.ndarray, np.ndarray]:
        """The NLP with N = n intervals, built on first use and cached."""
        if n in self._nlps:
            return self._nlps[n]
        cfg = self.config
        xs = ca.SX.sym("x", 5)
        us = ca.SX.sym("u", 2)
        hs = ca.SX.sym("h")
        step = ca.Function("F", [xs, us, hs], list(unicycle_rk4(xs, us, hs, cfg.substeps)))
        X = [ca.SX.sym(f"x{k}", 5) for k in range(n + 1)]
        U = [ca.SX.sym(f"u{k}", 2) for k in range(n)]
        T = ca.SX.sym("T")
        ref = ca.SX.sym("ref", 2, n + 1)
        mref = ca.SX.sym("mref", 2, n)
        r2 = ca.SX.sym("r2", n + 1)
        mr2 = ca.SX.sym("mr2", n)
        dt = T / n
        g, lbg, ubg = [], [], []
        track = 0
        effort = 0
        for k in range(n):
            end, mid = step(X[k], U[k], dt)
            g.append(X[k + 1] - end)
            lbg += [0.0] * 5
            ubg += [0.0] * 5
            g.append(ca.sumsqr(mid[:2] - mref[:, k]) - mr2[k])
            g.append(ca.sumsqr(X[k + 1][:2] - ref[:, k + 1]) - r2[k + 1])
            lbg += [-ca.inf, -ca.inf]
            ubg += [0.0, 0.0]
            track += ca.sumsqr(X[k + 1][:2] - ref[:, k + 1])
            effort += (U[k][0] / cfg.accel_max) ** 2 + (U[k][1] / cfg.alpha_max) ** 2
        g.append(X[n][:2] - ref[:, n])  # end exactly at the goal
        lbg += [0.0, 0.0]
        ubg += [0.0, 0.0]
        f = cfg.w_track * track / n + cfg.w_effort * dt * effort + cfg.w_time * T
        w = []
        for k in range(n):
            w += [X[k], U[k]]
        w += [X[n], T]
        p = ca.vertcat(ca.vec(ref), ca.vec(mref), r2, mr2)
        with IPOPT_LOCK:
            solver = ca.nlpsol(
                f"trajopt{n}", "ipopt", {"x": ca.vertcat(*w), "p": p, "f": f, "g": ca.vertcat(*g)},
                {"print_time": False,
                 "ipopt": {"print_level": 0, "sb": "yes", "max_iter": cfg.max_iter, "tol": cfg.tol,
                           "mu_strategy": cfg.mu_strategy}},
            )
        self._nlps[n] = (solver, np.array(lbg), np.array(ubg))
        return self._nlps[n]

    # ------------------------------------------------------------------ public
    def solve(self, grid: GridMap, path: np.ndarray, start_state: np.ndarray) -> Trajectory:
        """Optimise a trajectory along `path` ((M, 2) world metres, from the robot to the
        goal) from `start_state` (px, py, yaw, v, omega) to rest at path[-1]."""
        t0 = time.perf_counter()
        cfg = self.config
        x0 = np.asarray(start_state, dtype=float).reshape(5).copy()
        path = np.asarray(path, dtype=float).reshape(-1, 2)
        if len(path) < 1:
            raise ValueError("path must contain at least one point")
        path = path_from(x0[:2], path, cfg.start_join_radius, grid)
        ts, xy, yaw = time_parametrize(path, x0[2], x0[3], cfg.v_max, cfg.omega_max, cfg.accel_max)
        t_ref = max(float(ts[-1]), 0.5)
        n = self.intervals_for(t_ref)
        solver, lbg_arr, ubg_arr = self._nlp(n)
        tk = np.linspace(0.0, t_ref, n + 1)
        tm = 0.5 * (tk[:-1] + tk[1:])
        ref = np.stack([np.interp(tk, ts, xy[:, 0]), np.interp(tk, ts, xy[:, 1])], axis=1)
        mref = np.stack([np.interp(tm, ts, xy[:, 0]), np.interp(tm, ts, xy[:, 1])], axis=1)
        radii = self._radii(grid, ref)
        mradii = self._radii(grid, mref)
        ref[0] = x0[:2]

        # bounds: knot 0 fixed to the start state, the last at rest; T within its scale bounds
        lbx = np.full(7 * n + 6, -np.inf)
        ubx = np.full(7 * n + 6, np.inf)
        for k in range(n + 1):
            o = 7 * k
            lbx[o + 3], ubx[o + 3] = -cfg.v_rev, cfg.v_max
            lbx[o + 4], ubx[o + 4] = -cfg.omega_max, cfg.omega_max
            if k < n:
                lbx[o + 5], ubx[o + 5] = -cfg.accel_max, cfg.accel_max
                lbx[o + 6], ubx[o + 6] = -cfg.alpha_max, cfg.alpha_max
        lbx[0:5] = ubx[0:5] = x0
        lbx[7 * n + 3 : 7 * n + 5] = ubx[7 * n + 3 : 7 * n + 5] = 0.0
        lbx[-1], ubx[-1] = cfg.t_scale_bounds[0] * t_ref, cfg.t_scale_bounds[1] * t_ref

        guess = self._initial_guess(n, tk, ts, xy, yaw, x0, t_ref)
        p = np.concatenate([ref.T.ravel(order="F"), mref.T.ravel(order="F"), radii**2, mradii**2])
        t_solve = time.perf_counter()
        with IPOPT_LOCK:  # IPOPT/MUMPS is not thread-safe (planning.solver_lock)
            sol = solver(x0=guess, p=p, lbx=lbx, ubx=ubx, lbg=lbg_arr, ubg=ubg_arr)
        stats = solver.stats()
        self.last_nlp_ms = 1e3 * (time.perf_counter() - t_solve)
        w = np.asarray(sol["x"]).ravel()
        T = float(w[-1])
        z = w[:-1]
        states = np.vstack([z[7 * k : 7 * k + 5] for k in range(n + 1)])
        controls = np.vstack([z[7 * k + 5 : 7 * k + 7] for k in range(n)])
        traj = Trajectory(
            times=np.linspace(0.0, T, n + 1), states=states, controls=controls,
            solver_status=str(stats.get("return_status", "")), iterations=int(stats.get("iter_count", 0)),
            substeps=cfg.substeps, reference=ref, trust_radii=radii,
        )
        self._check(grid, traj, ref, radii, mref, mradii, bool(stats.get("success", False)))
        traj.solve_ms = 1e3 * (time.perf_counter() - t0)
        log.debug("trajopt %s in %.1f ms (%d it), T=%.2f s", traj.status, traj.solve_ms, traj.iterations, T)
        return traj

    # ---------------------------------------------------------------- internal
    def _radii(self, grid: GridMap, pts: np.ndarray) -> np.ndarray:
        cfg = self.config
        c = np.array([grid.clearance_at(float(x), float(y)) for x, y in pts]) - cfg.clearance_margin
        return np.clip(c, cfg.trust_radius_min, cfg.trust_radius_max)

    def _initial_guess(self, n, tk, ts, xy, yaw, x0, t_ref) -> np.ndarray:
        px = np.interp(tk, ts, xy[:, 0])
        py = np.interp(tk, ts, xy[:, 1])
        th = np.interp(tk, ts, yaw)
        dt = t_ref / n
        v = np.zeros(n + 1)
        om = np.zeros(n + 1)
        v[1:-1] = np.hypot(np.diff(px), np.diff(py))[1:] / dt
        om[1:-1] = np.diff(th)[1:] / dt
        v[0], om[0] = x0[3], x0[4]
        v = np.clip(v, -self.config.v_rev, self.config.v_max)
        om = np.clip(om, -self.config.omega_max, self.config.omega_max)
        a = np.clip(np.diff(v) / dt, -self.config.accel_max, self.config.accel_max)
        al = np.clip(np.diff(om) / dt, -self.config.alpha_max, self.config.alpha_max)
        w = []
        for k in range(n + 1):
            w += [px[k], py[k], th[k], v[k], om[k]]
            if k < n:
                w += [a[k], al[k]]
        w[0:5] = list(x0)
        return np.array(w + [t_ref])

    def _check(self, grid, traj, ref, radii, mref, mradii, success: bool) -> None:
        """Recompute every constraint from the returned numbers; set status/violations."""
        cfg = self.config
        s, u = traj.states, traj.controls
        n = len(u)
        dt = traj.duration / n
        pred = rk4_numpy(s[:-1], u, np.full(n, dt), cfg.substeps)
        half = cfg.substeps // 2 if cfg.substeps % 2 == 0 else 1  # as in `unicycle_rk4`
        mids = rk4_numpy(s[:-1], u, np.full(n, dt / 2), half)[:, :2]
        pos = lambda z: float(max(np.max(z), 0.0))  # noqa: E731
        viol = {
            "v": pos(np.maximum(s[1:, 3] - cfg.v_max, -cfg.v_rev - s[1:, 3])),
            "omega": pos(np.abs(s[1:, 4]) - cfg.omega_max),
            "a": pos(np.abs(u[:, 0]) - cfg.accel_max),
            "alpha": pos(np.abs(u[:, 1]) - cfg.alpha_max),
            "dynamics": float(np.max(np.abs(pred - s[1:]))),
            "trust": pos(np.concatenate([np.hypot(*(s[1:, :2] - ref[1:]).T) - radii[1:],
                                         np.hypot(*(mids - mref).T) - mradii])),
            "goal": float(np.hypot(*(s[-1, :2] - ref[-1]))),
            "v_end": abs(float(s[-1, 3])),
            "omega_end": abs(float(s[-1, 4])),
        }
        traj.violations = viol
        dense = traj.sample(np.arange(0.0, traj.duration + 1e-9, cfg.check_dt))
        ok = grid.points_valid(dense[:, :2])
        first_free = int(np.argmax(ok)) if ok.any() else len(ok)
        traj.collision_samples = int(np.sum(~ok[first_free:]))
        if max(viol.values()) > cfg.check_tol:
            traj.status = "infeasible"
        elif traj.collision_samples:
            traj.status = "collision"
        else:
            traj.status = "ok" if success else "suboptimal"
