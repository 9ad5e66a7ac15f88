"""The optimising executor: polar action -> OMPL path on the occupancy map -> CasADi
trajectory -> MPC tracking on the robot, with the EKF pose; recovery on failure.

Unknown cells: by default they count as free (`unknown_is_free=True`): exploration goals sit
at the edge of what was seen, and the camera's blind disc around the robot (about 0.9 m at
0.88 m height and 14 deg pitch) is unknown until the robot drives. To stay safe the executor
looks ahead while it drives: every `recheck_s` it captures the forward view, integrates it,
and replans if the rest of its path now crosses an inflated obstacle. With `look_into_unknown`
(the default) it captures only when the rest of its path (within the camera's mapping range)
passes within the inflation radius of unknown cells, or near an occupied one
(`look_near_occupied`): through open space already mapped a new view would only repeat what
the map holds (each skipped capture is counted in the report).

The unseen rest of a mapped obstacle (off by default, see the field): unknown cells within
`plan_unknown_edge` of an occupied cell count as occupied for planning. A door frame or wall end mapped as a few occupied cells
continues into the unknown cells beside it; planned as free, a path through them grazed it
(generated episode 7, the first contact of issue 13: a 3.3 m approach past a door frame, the
pose estimate 0.04 m off).

Turning first: when the planned path leaves in a direction more than `turn_first_deg` from the
robot's heading, the robot turns in place to it before the trajectory starts. Otherwise the
optimised trajectory (free within its trust discs, up to trust_radius_max wide where the map
looks clear) sweeps a forward arc while turning, through space the camera cannot have seen: a
wall nearer than the depth camera's min_depth leaves no reading, so it stays unknown (free for
planning). This was the cause of the contacts in ProcTHOR episodes: a start (or a stop)
facing a wall 0.2-0.3 m away, then a goal to the side; the arc hit the wall, and every replan
repeated it. After the turn the robot looks along the path (`look_after_turn`) and replans
if the view shows it blocked: the panorama sees the floor near the robot only from farther
away at its views' edges.

Recovery, never an exception: no path, or for a move to a marker in view only a detour much
longer than the move (`max_detour`, counted as a "detour" fallback) -> plan once more without
the map's weak cells near the straight line (`weak_drop`), else rotate in place towards the
goal and report "no_path"; trajectory optimisation failed -> track the OMPL path with a plain time
parametrisation (counted as a "trajopt" fallback); MPC solver failure -> its IPOPT fallback
(counted by the MPC), then stop; contact -> mark it on the map (`contact_mark_deg`), stop,
back off, integrate a view, replan (at most `max_replans`); stuck (no progress) -> back off,
rotate, replan; timeout -> stop.

Backing off: the camera looks forward, so the reverse is bounded by the map (`reverse_room`:
no occupied cell, nor an unknown one at a mapped obstacle's edge, within the inflation radius
+ back_off_margin of the reversed footprint); with no room the robot turns a quarter in place
instead. A blind reverse was most of the contacts in WMNav episodes (7 of 10 at 79da2f5 on
generated and shipped ProcTHOR houses, bench/collisions.py): cabinets, beds and sofas behind.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from wmnav_plan.grid import densify, polyline_length
from wmnav_plan.perception.occupancy import OccupancyMap
from wmnav_plan.planning.gridmap import GridMap
from wmnav_plan.planning.ompl_planner import OMPLPlanner, PlannerConfig
from wmnav_plan.planning.trajopt import TrajectoryOptimizer, TrajOptConfig, path_from, time_parametrize
from wmnav_plan.control.mpc import MPCConfig, MPCController, TimedReference

from .drive import Driver, ExecutionOutcome, ExecutionReport, PolarAction, Stopwatch


@dataclass(frozen=True)
class ExecutorConfig:
    """Settings of `OptimisingExecutor`."""

    planner: PlannerConfig = field(default_factory=lambda: PlannerConfig(time_budget=2.0))
    """OMPL (attempts stop by iteration count; the 2 s budget only guards a machine far
    slower than this one, so that plans do not depend on the load)."""
    trajopt: TrajOptConfig = field(default_factory=TrajOptConfig)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    unknown_is_free: bool = True
    """Whether unknown map cells count as free for planning (see module docstring)."""
    plan_unknown_edge: float = 0.0
    """With unknown_is_free, unknown cells within this of an occupied cell count as occupied
    (inflated like it) for planning, metres: a wall or door frame mapped only in part
    continues into the unknown cells beside it (see module docstring). 0 = off, the default:
    0.1 removed generated episode 7's contacts but 3 of the dataset's 15 episodes then failed
    (stuck, false-positive stop; SR 1.00 -> 0.80, SPL 0.581 -> 0.461, bench/collisions.py)."""
    goal_tolerance: float = 0.1
    """Reached when the pose estimate is this close to the (snapped) goal, metres."""
    recheck_s: float | None = 1.0
    """Capture and integrate the forward view this often while driving, seconds (None = off)."""
    look_into_unknown: bool = True
    """At a recheck, capture only when the rest of the path enters unknown space (see module
    docstring), or passes near a mapped obstacle (look_near_occupied); False = capture at
    every recheck."""
    look_near_occupied: float | None = 0.15
    """With look_into_unknown, also capture at a recheck when the rest of the path (within the
    camera's mapping range) passes within the inflation radius + this of an occupied cell,
    metres (None = only into unknown space). The map placed that obstacle at the pose estimate
    of the view that saw it, and a later fix may have moved the estimate: 5 degrees of heading
    error (the fixes' noise is 3) put a door frame 1.5 m ahead 0.19 m to one side, and the
    robot, its estimate corrected on the way, grazed the frame where the map had room
    (generated episode 35, with only the skipped looks: a look from nearer re-measures it)."""
    contact_mark_deg: float | None = 45.0
    """A contact while tracking marks the cells on the footprint's rim within this of the
    direction of motion occupied, degrees (None = off): what was touched may be invisible to
    the camera (a dog bed 0.11 m high, below obstacle_min_height's noise band, or inside the
    blind disc at the start), and a replan on the unchanged map drove into it again (4 to 10
    contacts in one episode on ProcTHOR houses h0033 and h0022, issue 13)."""
    max_replans: int = 3
    """Replans after a contact, a blocked path or being stuck."""
    presumed_stall: int | None = 2
    """After this many executions in a row that left the robot where it was (within
    stall_distance: a turn-around, or a move with no path), plan without the map's presumed
    cells (`OccupancyMap.presumed`: obstacles cut by a view's lower edge, presumed to reach
    on under it) until the robot has moved again, counted as fallback "presumed_dropped"
    (None = never). The presumption is a guess about cells no view has seen; where it walls
    the robot in at its start it would hold it there for the whole episode (generated 49:
    40 steps without a metre driven, with below_frame 0.4; a success in 28 steps without).
    A per-plan fallback instead (drop them whenever no path is left) gave way at once, and
    the first move brushed the footstool the presumption was made for (ProcTHOR 13)."""
    stall_distance: float = 0.1
    """See presumed_stall, metres."""
    squeeze_stall: int | None = 3
    """After this many executions in a row that left the robot where it was (within
    stall_distance), plan on the map inflated by the robot's radius + squeeze_margin instead
    of the map's inflation radius (OccupancyConfig.inflation_margin) until the robot has
    moved again, counted as fallback "squeezed" (None = never). The map places walls and
    furniture up to a cell or two nearer than they are, so a gap the robot fits through with
    room to spare can close on the inflated map: a start between a bed and a wall 0.7 m apart
    (generated house 2330041505 of the seed-1 set) stood 40 steps without a move, every goal
    "walled off from the start". The map's margin everywhere at 0.05 instead of 0.10 brought
    contacts back (bench/results/f_g_frontier_76e1a0b_margin005_all): the smaller margin is
    taken only where the robot would otherwise not move at all, after presumed_stall's."""
    squeeze_margin: float = 0.03
    """See squeeze_stall, metres."""
    weak_drop: float | None = 0.5
    """When a move finds no path, or only a detour it may not drive (max_detour), and `weak`
    cells of the map (OccupancyMap.weak: seen as obstacles only from afar) lie within the
    inflation radius + this of the straight line to its goal, plan the move again without
    those cells, counted as fallback "weak_dropped" (None = never); that execution then
    looks at every recheck, so a close view that shows one is real blocks the path again. One cell
    seen once from 4.4 m (log-odds +0.29, never seen again) closed a 1 m door at the map's
    inflation, and nine moves through it were refused as 31-33 m detours (generated episode
    6 of the benchmark: the goal beyond the door was never reached). Weak cells nearer to the
    robot than the camera's min_depth stay: no view shows them, where the panorama just taken
    has looked at the others from here (ProcTHOR h0049: a door frame 0.3-0.45 m away, seen
    only from afar, was dropped and touched; keeping also those within min_depth + the
    inflation radius lost generated episode 22 again)."""
    max_detour: float | None = 2.0
    """A move to a marker in view (not PolarAction.approach) whose plan is longer than this
    times the straight distance to the goal plus detour_slack is not driven (outcome
    "no_path", counted as fallback "detour"; None = no limit): such a move is one local step,
    and with unknown cells free the planner can find a way round through rooms never seen
    (generated house 2884920346: a 1.7 m move north into a dining room planned as a 20.9 m
    path, driven until blocked 3.6 m south of where it started, after which the robot never
    went back to the TV it had seen)."""
    detour_slack: float = 1.0
    """See max_detour, metres."""
    stuck_window_s: float = 3.0
    """Stuck when the estimate moved less than stuck_distance over this window, seconds."""
    stuck_distance: float = 0.05
    """See stuck_window_s, metres (turning in place also counts as progress)."""
    timeout_factor: float = 2.0
    """Give up after timeout_factor x the trajectory duration + timeout_margin_s."""
    timeout_margin_s: float = 5.0
    turn_first_deg: float | None = 45.0
    """Turn in place to the path's initial direction when it is more than this from the
    heading, degrees (None = never; see the module docstring)."""
    turn_first_lookahead: float = 0.3
    """The path's initial direction is towards its first point this far from the robot, metres."""
    look_after_turn: bool = True
    """After turning first, capture the forward view, integrate it and replan if the path now
    crosses an inflated obstacle: the path's direction is then at the view's centre, where the
    camera sees the floor from 0.88 m, where the panorama may have seen it only with a view's
    edge (from about 1.25 m: the image's edges look less steeply down). Furniture 1 m ahead
    beside the path at such a bearing was never mapped, and the first move touched it
    (generated episode 17, ProcTHOR 13 and 15, with TrajOptConfig.start_join_radius 0.15)."""
    back_off_distance: float = 0.15
    """How far a recovery reverses at most, metres (less when the map shows an obstacle behind)."""
    back_off_into_unknown: bool = True
    """Whether a back-off may reverse into unknown cells (never seen: behind the camera). False
    (only cells seen free make room) refused back-offs that a stuck robot needed: the space
    behind a robot that has just turned is mostly unknown."""
    back_off_unknown_edge: float = 0.1
    """Unknown cells within this of an occupied cell block a back-off like it (the unseen
    edge of a mapped bed or sofa), metres."""
    back_off_margin: float = 0.05
    """Clearance a back-off keeps beyond the map's inflation radius, metres: the map places a
    surface only to within a cell and the pose estimate drifts, and the camera never sees
    what is behind to correct it."""
    back_off_min: float = 0.03
    """A back-off with less room than this behind is not made (counted as "back_off_refused"),
    metres."""


class OptimisingExecutor:
    name = "optimising"

    def __init__(self, driver: Driver, occupancy: OccupancyMap, config: ExecutorConfig | None = None) -> None:
        self.driver = driver
        self.occupancy = occupancy
        cfg = config or ExecutorConfig()
        spec = driver.robot.spec
        lim = dict(v_max=spec.v_max, omega_max=spec.omega_max, accel_max=spec.accel_max, alpha_max=spec.alpha_max)
        # the limits come from the robot's spec (a copy: the given config is not changed)
        self.config = cfg = _with(cfg, trajopt=_with(cfg.trajopt, **lim), mpc=_with(cfg.mpc, dt=spec.control_dt, **lim))
        self.planner = OMPLPlanner(cfg.planner)
        self.trajopt = TrajectoryOptimizer(cfg.trajopt)
        self.mpc = MPCController(cfg.mpc)
        self._backend_fallback_reported = False
        self.plan_grids: list[GridMap] = []
        self.stalled = 0
        """Executions in a row that left the robot within stall_distance of where it was."""
        self.weak_dropped: tuple[tuple[float, float], tuple[float, float]] | None = None
        """(start, goal) of the current execution when it plans without the weak cells near
        the line between them (weak_drop), else None."""

    # ------------------------------------------------------------------ public
    def grid(self, extra: tuple[float, float] | None = None, *more: tuple[float, float],
             margin: float | None = None) -> GridMap:
        """The planning grid from the occupancy map (inflated obstacles; unknown per config),
        padded to contain `extra` (and any `more` points; world metres) where they lie outside.
        Obstacles are inflated by the robot's radius + `margin`, or by default squeeze_margin
        when squeezed, else the map's current margin (OccupancyMap.inflation_margin)."""
        occ = self.occupancy
        if margin is None and self.squeezed:
            margin = self.config.squeeze_margin
        blocked = occ.inflated_unknown_edge(self.config.plan_unknown_edge if self.config.unknown_is_free else 0.0,
                                            presumed=not self.presumed_dropped, margin=margin,
                                            drop=self._weak_cells())
        if not self.config.unknown_is_free:
            blocked |= occ.state < 0
        origin = occ.origin
        for pt in ((extra,) if extra is not None else ()) + more:
            blocked, origin = _pad_to(blocked, origin, occ.resolution, pt, fill=not self.config.unknown_is_free)
        return GridMap(blocked, occ.resolution, origin)

    def action_ended(self, start: tuple[float, float], end: tuple[float, float]) -> None:
        """Note where one action of the robot (a move by `execute`, or a turn in place by the
        caller) started and ended (world x, y of the pose estimate): see presumed_stall."""
        moved = math.hypot(end[0] - start[0], end[1] - start[1]) >= self.config.stall_distance
        self.stalled = 0 if moved else self.stalled + 1

    @property
    def presumed_dropped(self) -> bool:
        """Whether planning ignores the map's presumed cells now (see presumed_stall)."""
        n = self.config.presumed_stall
        return n is not None and self.stalled >= n

    @property
    def squeezed(self) -> bool:
        """Whether planning uses the smaller inflation now (see squeeze_stall)."""
        n = self.config.squeeze_stall
        return n is not None and self.stalled >= n

    @property
    def planning_margin(self) -> float | None:
        """The inflation margin planning uses now when it is not the map's own
        (squeeze_margin while squeezed), else None."""
        return self.config.squeeze_margin if self.squeezed else None

    def reachable(self, goals) -> np.ndarray:
        """bool (N,): for each goal (N, 2) world metres, whether planning to it from the pose
        estimate gets past the planner's start and goal checks on the planning grid
        (`OMPLPlanner.reachable`), or on that grid without the map's weak cells (weak_drop):
        False where `execute` would end "no_path" or "start_blocked" without moving. All True
        before the map has a view."""
        pts = np.asarray(goals, dtype=float).reshape(-1, 2)
        if len(pts) == 0 or self.occupancy.state.size == 0:
            return np.ones(len(pts), dtype=bool)
        p = self.driver.pose
        grid = self.grid(tuple(pts.min(axis=0)), tuple(pts.max(axis=0)))
        ok = self.planner.reachable(grid, (p.x, p.y), pts)
        if self.config.weak_drop is not None and not ok.all() and self.occupancy.weak.any():
            # execute would plan those again without the weak cells on their way
            for k in np.flatnonzero(~ok):
                self.weak_dropped = ((p.x, p.y), (float(pts[k, 0]), float(pts[k, 1])))
                try:
                    if self._weak_cells().any():  # else the grid is the one above
                        ok[k] = self.planner.reachable(self.grid(tuple(pts[k])), (p.x, p.y), pts[k:k + 1])[0]
                finally:
                    self.weak_dropped = None
        return ok

    def execute(self, action: PolarAction) -> ExecutionReport:
        t_wall = time.perf_counter()
        d, cfg = self.driver, self.config
        goal = action.goal_from(d.pose)
        rep = ExecutionReport(self.name, action, goal)
        self.weak_dropped = None
        if self.presumed_dropped and self.occupancy.presumed.any():
            rep.count_fallback("presumed_dropped")
        if self.squeezed:
            rep.count_fallback("squeezed")
        mpc_fallbacks0 = self.mpc.fallbacks
        self.plan_grids: list[GridMap] = []  # the grid of each (re)plan of this execution, for analysis
        for attempt in range(cfg.max_replans + 1):
            rep.replans = attempt
            outcome = self._plan_and_track(goal, rep)
            if outcome in ("reached", "no_path", "solver_failure", "timeout"):
                break
            if outcome == "collision":
                self._back_off(rep)
            elif outcome == "stuck":
                self._back_off(rep)
                d.rotate_by(rep, math.pi / 4)
                rep.recoveries.append("rotate")
            self._look(rep)  # "blocked" or after a recovery: see again, then replan
        rep.reason = ExecutionOutcome(outcome)
        rep.reached = outcome == "reached"
        if outcome == "no_path":
            # face the goal so that the next observation covers it
            p = d.pose
            d.rotate_by(rep, math.atan2(goal[1] - p.y, goal[0] - p.x) - p.yaw)
            rep.recoveries.append("rotate")
        d.stop(rep)
        if self.mpc.fallbacks > mpc_fallbacks0:
            rep.fallbacks["mpc_ipopt"] = self.mpc.fallbacks - mpc_fallbacks0
        if self.mpc.backend_fallbacks and not self._backend_fallback_reported:
            rep.count_fallback("mpc_c_backend")  # the generated C solver could not be built: interpreted
            self._backend_fallback_reported = True
        rep.wall_s = time.perf_counter() - t_wall
        return rep

    def reverse_room(self, distance: float) -> float:
        """How far the robot may reverse (up to `distance`, metres) along its heading without
        its footprint (the map's inflation radius + back_off_margin) closing on an occupied
        cell of the map, or an unknown one next to it (back_off_unknown_edge; any unknown one
        with back_off_into_unknown False): the camera looks forward, so the map is
        all a back-off can see behind. Cells already inside the footprint (the obstacle just
        touched in front) block only if reversing nears them."""
        occ, p = self.occupancy, self.driver.pose
        radius = occ.config.inflation_radius + self.config.back_off_margin
        cells = occ.occupied_near(p.x, p.y, distance + radius, with_unknown=not self.config.back_off_into_unknown,
                                  unknown_edge=self.config.back_off_unknown_edge)
        if len(cells) == 0:
            return distance
        step = 0.5 * occ.resolution
        back = -np.array([math.cos(p.yaw), math.sin(p.yaw)])
        prev = np.hypot(cells[:, 0] - p.x, cells[:, 1] - p.y)
        room = 0.0
        for k in range(1, int(math.ceil(distance / step)) + 1):
            s = min(k * step, distance)
            dist = np.hypot(cells[:, 0] - (p.x + s * back[0]), cells[:, 1] - (p.y + s * back[1]))
            if np.any((dist < radius) & (dist < prev - 1e-9)):
                break
            room, prev = s, dist
        return room

    # ---------------------------------------------------------------- internal
    def _back_off(self, rep: ExecutionReport) -> None:
        """The recovery's reverse, as far as the map shows room behind (see reverse_room); with
        no room, a quarter turn in place towards the side with fewer mapped obstacles within
        0.5 m instead (a round robot turns in place without sweeping new space), so that the
        replan can leave forwards, where the camera looks."""
        room = self.reverse_room(self.config.back_off_distance)
        if room >= self.config.back_off_min:
            self.driver.back_off(rep, distance=room)
            return
        d = self.driver
        d.stop(rep)
        rep.recoveries.append("back_off_refused")
        p = d.pose
        cells = self.occupancy.occupied_near(p.x, p.y, 0.5)
        left = np.cos(p.yaw) * (cells[:, 1] - p.y) - np.sin(p.yaw) * (cells[:, 0] - p.x) > 0
        d.rotate_by(rep, math.pi / 2 if left.sum() <= (~left).sum() else -math.pi / 2)
        rep.recoveries.append("rotate")

    def _look(self, rep: ExecutionReport) -> None:
        """Capture the forward view, for the map only (so at the map's `capture_scale`), and
        integrate it."""
        robot = self.driver.robot
        try:
            view = robot.capture(0.0, self.occupancy.config.capture_scale(robot.camera))
        except Exception as e:  # a camera failure must not end the execution
            rep.detail += f" capture failed: {e};"
            return
        self.occupancy.integrate(view, self.driver.pose)
        rep.looks += 1

    def _plan_and_track(self, goal: tuple[float, float], rep: ExecutionReport) -> str:
        d, cfg = self.driver, self.config
        p = d.pose
        grid = self.grid(extra=goal)
        occ = self.occupancy
        if occ.inflation_margin < occ.config.inflation_margin and not self.squeezed:
            # the map is inflated less for now (policy.stack.StackConfig.enclosed_margin): a
            # goal the configured inflation reaches is planned with its clearance
            full = self.grid(goal, margin=occ.config.inflation_margin)
            if self.planner.reachable(full, (p.x, p.y), [goal])[0]:
                grid = full
            else:
                rep.count_fallback("enclosed_plan")
        plan = self.planner.plan(grid, (p.x, p.y), goal)
        rep.ompl_ms.append(plan.solve_ms)
        self.plan_grids.append(grid)
        if not plan.success:
            rep.detail += f" plan: {plan.status} {plan.detail};"
            if plan.status != "start_invalid" and self._drop_weak(goal, rep):
                return self._plan_and_track(goal, rep)
            return "start_blocked" if plan.status == "start_invalid" else "no_path"
        rep.goal_used = plan.goal_used
        if cfg.max_detour is not None and not rep.action.approach:
            length = polyline_length(plan.path)
            straight = math.hypot(plan.goal_used[0] - p.x, plan.goal_used[1] - p.y)
            if length > cfg.max_detour * straight + cfg.detour_slack:
                rep.count_fallback("detour")
                rep.detail += f" plan: a {length:.1f} m detour for {straight:.1f} m, not driven;"
                if self._drop_weak(goal, rep):
                    return self._plan_and_track(goal, rep)
                return "no_path"
        rep.planned_paths.append(plan.path)
        if plan.fallback:
            rep.count_fallback(f"ompl_{plan.fallback}")
        if math.hypot(plan.goal_used[0] - p.x, plan.goal_used[1] - p.y) < cfg.goal_tolerance:
            return "reached"
        turned = rep.turns_first
        if not self._turn_first(plan.path, rep):
            return "collision"
        if cfg.look_after_turn and rep.turns_first > turned:
            self._look(rep)
            if self._points_blocked(densify(plan.path, 0.5 * self.occupancy.resolution), goal):
                d.stop(rep)
                return "blocked"
        p = d.pose
        x0 = np.array([p.x, p.y, p.yaw, d.v_meas, d.omega_meas])
        with Stopwatch() as sw:
            traj = self.trajopt.solve(grid, plan.path, x0)
        rep.traj_ms.append(sw.ms)
        if traj.usable:
            ref = traj
            rep.trajectories.append(traj.states.copy())
        else:
            rep.count_fallback("trajopt")
            rep.detail += f" trajopt: {traj.status};"
            ref = _plain_reference(plan.path, x0, self.trajopt.config, grid)
        return self._track(ref, plan.goal_used, grid, rep)

    def _drop_weak(self, goal: tuple[float, float], rep: ExecutionReport) -> bool:
        """Whether to plan again without the map's weak cells near the line from here to
        `goal` (ExecutorConfig.weak_drop): once per execution, where there are any; counted as
        fallback "weak_dropped"."""
        if self.config.weak_drop is None or self.weak_dropped is not None:
            return False
        p = self.driver.pose
        self.weak_dropped = ((p.x, p.y), goal)
        if not self._weak_cells().any():
            self.weak_dropped = None
            return False
        rep.count_fallback("weak_dropped")
        return True

    def _weak_cells(self) -> np.ndarray | None:
        """The weak cells the current execution plans without (see weak_dropped), or None."""
        if self.weak_dropped is None:
            return None
        a, b = self.weak_dropped
        occ = self.occupancy
        # the cells nearer than min_depth stay: no view can verify them (see weak_drop)
        return occ.weak_near(a, b, occ.config.inflation_radius + self.config.weak_drop,
                             beyond=self.driver.robot.camera.min_depth)

    def _turn_first(self, path: np.ndarray, rep: ExecutionReport) -> bool:
        """Turn in place towards the path's initial direction if it is more than
        turn_first_deg off the heading; False when the turn ended in a contact."""
        d, cfg = self.driver, self.config
        if cfg.turn_first_deg is None:
            return True
        p = d.pose
        far = np.flatnonzero(np.hypot(path[:, 0] - p.x, path[:, 1] - p.y) >= cfg.turn_first_lookahead)
        tx, ty = path[far[0]] if len(far) else path[-1]
        if math.hypot(tx - p.x, ty - p.y) < 1e-6:
            return True
        err = math.remainder(math.atan2(ty - p.y, tx - p.x) - p.yaw, 2.0 * math.pi)
        if abs(err) <= math.radians(cfg.turn_first_deg):
            return True
        n0 = rep.collisions
        d.rotate_by(rep, err)
        d.stop(rep)
        rep.turns_first += 1
        return rep.collisions == n0

    def _track(self, ref, goal: tuple[float, float], grid: GridMap, rep: ExecutionReport) -> str:
        d, cfg, mpc = self.driver, self.config, self.mpc
        dt = d.robot.spec.control_dt
        mpc.set_reference(ref)
        t_start = d.time
        t_limit = cfg.timeout_factor * ref.duration + cfg.timeout_margin_s
        window = max(1, int(round(cfg.stuck_window_s / dt)))
        history: list[tuple[float, float, float]] = []
        next_look = t_start + (cfg.recheck_s or math.inf)
        while True:
            p = d.pose
            if math.hypot(goal[0] - p.x, goal[1] - p.y) < cfg.goal_tolerance and (mpc.done or d.time - t_start >= ref.duration):
                return "reached"
            if mpc.done:
                # the MPC reached the reference end by its tolerance; accept when close enough
                return "reached" if math.hypot(goal[0] - p.x, goal[1] - p.y) < 2 * cfg.goal_tolerance else "timeout"
            if d.time - t_start > t_limit:
                return "timeout"
            cmd = mpc.step((p.x, p.y, p.yaw), d.v_meas, d.omega_meas, d.time)
            rep.mpc_ms.append(mpc.last_solve_ms)
            if mpc.last_status == "failed" and not mpc.done and cmd.v == 0.0 and cmd.omega == 0.0:
                return "solver_failure"
            r = mpc.reference_at(d.time - t_start)
            rep.tracking_errors.append(math.hypot(r[0] - p.x, r[1] - p.y))
            res = d.tick(cmd, rep)
            if res.contacts:
                self._mark_contact(p, cmd.v)
                d.stop(rep)
                return "collision"
            history.append((p.x, p.y, p.yaw))
            if len(history) > window:
                hx, hy, hyaw = history[-window - 1]
                moved = math.hypot(p.x - hx, p.y - hy) + 0.2 * abs(p.yaw - hyaw)
                if moved < cfg.stuck_distance:
                    d.stop(rep)
                    return "stuck"
            if d.time >= next_look:
                next_look = d.time + cfg.recheck_s
                if cfg.look_into_unknown and self.weak_dropped is None and not self._worth_a_look(ref, d.time - t_start):
                    rep.looks_skipped += 1
                    continue
                if self._recheck(ref, d.time - t_start, rep):
                    d.stop(rep)
                    return "blocked"

    def _mark_contact(self, p, v: float) -> None:
        """Put what a contact while tracking touched on the map (see contact_mark_deg): on the
        footprint's rim ahead of the motion (behind when reversing)."""
        if self.config.contact_mark_deg is None:
            return
        bearing = p.yaw if v >= 0.0 else p.yaw + math.pi
        self.occupancy.mark_contact(p.x, p.y, bearing, math.radians(self.config.contact_mark_deg))

    def _recheck(self, ref, tau: float, rep: ExecutionReport) -> bool:
        """Look ahead while driving (at reference time tau, s): whether the path is blocked."""
        self._look(rep)
        return self._path_blocked(ref, tau)

    def _rest_of_path(self, ref, tau: float, reach: float = math.inf) -> np.ndarray:
        """Points (n, 2) of the reference every 0.1 s from tau on, farther than 0.2 m from the
        pose estimate (where the robot is) and within `reach` metres of it."""
        ts = np.arange(tau, ref.duration, 0.1)
        if len(ts) == 0:
            return np.zeros((0, 2))
        pts = ref.sample(ts)[:, :2]
        p = self.driver.pose
        r = np.hypot(pts[:, 0] - p.x, pts[:, 1] - p.y)
        return pts[(r > 0.2) & (r <= reach)]

    def _worth_a_look(self, ref, tau: float) -> bool:
        """Whether the rest of the path within the camera's mapping range enters unknown space
        or passes near an occupied cell (see look_into_unknown, look_near_occupied)."""
        occ = self.occupancy
        pts = self._rest_of_path(ref, tau, occ.config.max_range)
        if occ.unknown_near(pts[:, 0], pts[:, 1], occ.config.inflation_radius):
            return True
        near = self.config.look_near_occupied
        return near is not None and occ.occupied_near_points(pts[:, 0], pts[:, 1], occ.config.inflation_radius + near)

    def _path_blocked(self, ref, tau: float) -> bool:
        """Whether the rest of the reference now crosses an inflated obstacle (ignoring the
        first 0.2 m, where the robot is)."""
        return self._points_blocked(self._rest_of_path(ref, tau))

    def _points_blocked(self, pts: np.ndarray, *extra: tuple[float, float]) -> bool:
        """Whether a point of `pts` (n, 2) farther than 0.2 m from the pose estimate (where the
        robot is) lies on an inflated obstacle of the planning grid (`grid(*extra)`)."""
        p = self.driver.pose
        pts = pts[np.hypot(pts[:, 0] - p.x, pts[:, 1] - p.y) > 0.2]
        return bool(len(pts)) and not bool(np.all(self.grid(*extra).points_valid(pts)))


def _plain_reference(path: np.ndarray, x0: np.ndarray, tcfg: TrajOptConfig, grid: GridMap) -> TimedReference:
    """A time-parametrised OMPL path (turn in place, then drive) when optimisation failed."""
    pts = path_from(x0[:2], path, tcfg.start_join_radius, grid)
    ts, xy, yaw = time_parametrize(pts, float(x0[2]), float(x0[3]), tcfg.v_max, tcfg.omega_max, tcfg.accel_max)
    v = np.concatenate([np.hypot(*np.diff(xy, axis=0).T) / np.maximum(np.diff(ts), 1e-6), [0.0]])
    w = np.concatenate([np.diff(yaw) / np.maximum(np.diff(ts), 1e-6), [0.0]])
    return TimedReference(ts, np.column_stack([xy, yaw, np.minimum(v, tcfg.v_max), np.clip(w, -tcfg.omega_max, tcfg.omega_max)]))


def _pad_to(blocked: np.ndarray, origin: tuple[float, float], res: float, pt: tuple[float, float],
            fill: bool, margin: float = 1.0) -> tuple[np.ndarray, tuple[float, float]]:
    """Grow a grid so that it contains pt with `margin` metres around it."""
    h, w = blocked.shape
    x0, y0 = origin
    j0 = min(0, int(math.floor((pt[0] - margin - x0) / res)))
    i0 = min(0, int(math.floor((pt[1] - margin - y0) / res)))
    j1 = max(w, int(math.ceil((pt[0] + margin - x0) / res)))
    i1 = max(h, int(math.ceil((pt[1] + margin - y0) / res)))
    if (i0, j0, i1, j1) == (0, 0, h, w):
        return blocked, origin
    out = np.full((i1 - i0, j1 - j0), fill, dtype=bool)
    out[-i0:-i0 + h, -j0:-j0 + w] = blocked
    return out, (x0 + j0 * res, y0 + i0 * res)


def _with(cfg, **kw):
    """A copy of a dataclass config with fields replaced."""
    from dataclasses import replace

    return replace(cfg, **kw)
