"""Geometric path planning for a round robot's centre with OMPL, in R^2 on a `GridMap`.

World metres throughout. The state space is RealVectorStateSpace(2) bounded by the grid.
Point validity uses `GridMap.safe_fine` (one lookup per check) and motions are checked at a
spacing of at most res/2, which makes every accepted segment exactly collision-free on the
grid (see `GridMap.safe_fine`). Free space is thereby eroded by at most res/4 next to
blocked cells, on top of the inflation the caller already applied.

Start and goal handling, before OMPL is called:
- start outside the grid, or farther than ``start_escape_radius`` from any free cell:
  status "start_invalid";
- start in collision (slightly inside the inflation): the path begins with a straight escape
  from the start to the nearest free cell centre - of the goal's free component, when one is
  within ``start_escape_radius`` - and ``start_escaped`` is set (a start in a free cell but
  within res/4 of a blocked one is moved to its cell centre without a flag);
- goal in collision (or outside the grid), or free but in another free component than the
  start (walled off: behind furniture, across a wall): it snaps to the nearest free cell
  reachable from the (escaped) start, if one lies within ``goal_snap_radius``;
  ``goal_snapped`` is set; else "no_path".
Unknown cells are the caller's choice; see `wmnav_plan.planning.gridmap` (recommended:
unknown = free for exploration goals, and replan).

Repeatability. OMPL's random numbers are process-global: with ``seed`` set, `plan` reseeds
them before each problem (which also reseeds any other OMPL user in the process). A seed is
not enough: an attempt stopped by the clock finds a path or not depending on how loaded the
machine is (measured: the same ProcTHOR episode, run twice side by side, planned 1.1-1.2 s
attempts in some steps and drove different paths from step 18 on). So "rrtconnect" attempts
stop after ``max_iterations`` planner iterations, and the time budget is only a guard; the
first attempt that finds nothing ends the attempts, and with ``grid_fallback`` the path is
then the grid's shortest one (`planning.grid_search`, Dijkstra + string pulling): a narrow
passage that sampling misses is still planned through, at a cost bounded by the grid, and
the same way on every machine (`PlanResult.fallback` says so).
Problems are solved one at a time per process (a lock), so planners on several threads (the
eval's episodes in flight) still draw each problem's numbers from its own seed.
An `OMPLPlanner` is not thread-safe; `solve` releases the GIL while it runs.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from wmnav_plan.grid import densify, polyline_length
from wmnav_plan.planning.grid_search import shortest_path
from wmnav_plan.planning.gridmap import FINE_SUBDIVISION, GridMap

log = logging.getLogger(__name__)

PLANNERS = ("rrtconnect", "rrtstar", "informed_rrtstar")
SUCCESS_STATUSES = ("ok", "goal_snapped", "start_escaped")
_LOG_LEVELS = {"debug": ou.LOG_DEBUG, "info": ou.LOG_INFO, "warn": ou.LOG_WARN, "error": ou.LOG_ERROR,
               "none": ou.LOG_NONE}


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of `OMPLPlanner`."""

    planner: str = "rrtconnect"
    """One of "rrtconnect" (first solution, then simplify), "rrtstar", "informed_rrtstar"
    (both asymptotically optimal: they use the whole time budget)."""
    time_budget: float = 1.0
    """Planner time limit per `plan` call, seconds (simplification comes on top); for
    "rrtconnect" with max_iterations, each attempt's guard only (see module doc)."""
    max_iterations: int = 10000
    """"rrtconnect": an attempt stops after this many planner iterations (about 0.1 s on
    this machine, on a house-sized grid), so that its result does not depend on the clock;
    0 = by time_budget alone."""
    grid_fallback: bool = True
    """When OMPL finds no path, plan the grid's shortest path instead (module doc)."""
    attempts: int = 4
    """Independent solve + simplify rounds per `plan`; the shortest result is kept. Guards
    "rrtconnect" against a poor first homotopy class (see `range` for 2 at 0.3 m). For "rrtconnect" each attempt runs
    to max_iterations (the whole time budget as its guard), and the first one that finds
    nothing ends the rounds; the anytime planners share one budget. With OMPL's default
    motion validator 2 attempts planned in half the time (bench/ompl_sweep.py: 4.1 against
    8.3 ms median, at 1.012 against 1.009 x the grid optimum; with `skip_vouched_points`,
    4 attempts take 4.2 ms) but navigated with less SPL on all 113 benchmark episodes of preset f, in both
    pairs measured (-0.023 / -0.008 and -0.014 / -0.029 on ProcTHOR / generated;
    bench/results/f_bf04_all/README.md)."""
    simplify: bool = True
    """Shortcut and smooth the solution with OMPL's path simplifier."""
    simplify_budget: float = 0.0
    """Time limit of the simplifier, seconds; 0 = OMPL's default (run until no progress)."""
    validity_resolution: float = 0.025
    """Largest spacing of validity checks along a motion, metres; effectively
    min(this, res/2) so that the exactness argument of `GridMap.safe_fine` holds."""
    skip_vouched_points: bool = True
    """"rrtconnect": check motions with `_SkippingMotionValidator` (the answers of OMPL's
    default validator from fewer lookups: the same plans at about 0.6x the time on
    bench/ompl_sweep.py); False = OMPL's default validator."""
    goal_snap_radius: float = 1.0
    """Largest distance a goal in collision (or walled off) may be moved to a reachable free
    cell, metres."""
    start_escape_radius: float = 0.5
    """Largest distance a start in collision may be moved to a free cell, metres."""
    seed: int | None = 1
    """Seed of OMPL's global RNG, set before every problem (None = not reseeded; must be
    > 0, OMPL ignores 0)."""
    interpolation_spacing: float = 0.05
    """Largest spacing of the returned path's points, metres (vertices are kept)."""
    range: float = 1.0
    """Planner step length ("range"), metres; 0 = OMPL's default (0.2 of the extent).
    1 m was faster and shorter than the default in a 20 x 20 m house of 16 rooms. 2 attempts
    at 0.3 m plan faster and shorter (bench/ompl_sweep.py: 5.3 against 8.4-13 ms median, at
    1.009 against 1.012 x the grid optimum; on 20 problems recorded from the stack's maps
    3.8 against 12.6 ms, none missed against 2), but in the benchmark (preset f, 30 + 30
    episodes, otherwise the same code) they navigated worse: SR 0.90 / 0.87 against 0.93 /
    0.93, 2 contacts and 2 false-positive stops against 0 and 1. Not traced; one guess is
    short steps finding the narrow gaps of the inflated map, next to furniture not yet seen."""
    ompl_log_level: str = "warn"
    """OMPL's console log level, set when a planner is created (process-global): "debug",
    "info", "warn", "error" or "none"."""

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise ValueError(f"planner must be one of {PLANNERS}, got {self.planner!r}")
        if not self.time_budget > 0.0:
            raise ValueError(f"time_budget must be > 0 s, got {self.time_budget}")
        if not self.validity_resolution > 0.0:
            raise ValueError(f"validity_resolution must be > 0 m, got {self.validity_resolution}")
        if not self.interpolation_spacing > 0.0:
            raise ValueError(f"interpolation_spacing must be > 0 m, got {self.interpolation_spacing}")
        if self.attempts < 1:
            raise ValueError(f"attempts must be >= 1, got {self.attempts}")
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int) or self.max_iterations < 0:
            raise ValueError(f"max_iterations must be an integer >= 0, got {self.max_iterations!r}")
        if self.ompl_log_level not in _LOG_LEVELS:
            raise ValueError(f"ompl_log_level must be one of {tuple(_LOG_LEVELS)}, got {self.ompl_log_level!r}")
        if self.seed is not None and self.seed <= 0:
            raise ValueError(f"seed must be a positive integer or None, got {self.seed}")


@dataclass
class PlanResult:
    """Outcome of one `OMPLPlanner.plan` call."""

    status: str
    """"ok", "goal_snapped", "start_escaped" (a usable path; when both adjustments happened,
    "start_escaped"), or a failure: "no_path" (goal unreachable), "start_invalid",
    "timeout" (reachable on the grid but the planner found nothing in its budget)."""
    path: np.ndarray
    """(N, 2) world metres from the start to `goal_used`, spacing <= interpolation_spacing;
    (0, 2) on failure."""
    length: float
    """Path length, metres (inf on failure)."""
    solve_ms: float
    """Wall time of the whole call, milliseconds."""
    goal_used: tuple[float, float] | None
    """The goal actually planned to (after snapping), world metres."""
    start_used: tuple[float, float] | None = None
    """Where the collision-free part of the path starts (after escaping), world metres."""
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(K, 2) vertices of the simplified path before interpolation, world metres."""
    goal_snapped: bool = False
    start_escaped: bool = False
    detail: str = ""
    """Human-readable explanation of a failure or adjustment."""
    fallback: str = ""
    """"grid" when OMPL found nothing and the path is the grid's shortest one, else ""."""

    @property
    def success(self) -> bool:
        """True when `path` is usable."""
        return self.status in SUCCESS_STATUSES


def _xy(p: np.ndarray) -> tuple[float, float]:
    return (round(float(p[0]), 4), round(float(p[1]), 4))


def _iteration_limit(n: int) -> ob.PlannerTerminationCondition:
    """A termination condition true from its (n + 1)-th evaluation on: OMPL's planners
    evaluate it once per iteration, so it counts iterations."""
    calls = 0

    def done() -> bool:
        nonlocal calls
        calls += 1
        return calls > n

    return ob.PlannerTerminationCondition(done)


def grid_state_space(grid: GridMap, validity_resolution: float) -> ob.RealVectorStateSpace:
    """The planner's state space for `grid`: R^2 bounded by the grid, motions checked at a
    spacing of min(validity_resolution, res/2) (see the module doc)."""
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    x0, y0, x1, y1 = grid.bounds
    bounds.setLow(0, x0)
    bounds.setHigh(0, x1)
    bounds.setLow(1, y0)
    bounds.setHigh(1, y1)
    space.setBounds(bounds)
    spacing = min(validity_resolution, 0.5 * grid.resolution)
    space.setLongestValidSegmentFraction(spacing / space.getMaximumExtent())
    return space


class _SkippingMotionValidator(ob.MotionValidator):
    """OMPL's `DiscreteMotionValidator` answers, from fewer point checks (for "rrtconnect").

    OMPL's default checks a motion s1 -> s2 at s2 and at the nd - 1 points
    s1 + (s2 - s1) j / nd between (nd = ceil(|s2 - s1| / the space's longest valid segment)),
    one Python validity callback each: ~1 us a point, most of a plan's time. This validator
    checks the same points, with the same arithmetic, but skips the ones that a safe point
    already vouches for: a safe point q in a cell with free square d (`GridMap.free_square`)
    has every point within (d - 1.5) * res of it safe as well (the free square around q has
    half-width >= (d - 1) * res, and a point is safe when the square of half-width res/2
    around it is free, `GridMap.safe_fine`). s2 and s1 vouch for the points near them; the
    midpoint is looked up first, as most motions that are not free cross an obstacle wider
    than the spacing there. The answers are remembered per motion (the simplifier asks again
    for about a fifth of its motions). So each motion gets the answer the default would give
    and every plan is the same, point for point; only the number of lookups changes (tests
    compare the two on random motions and whole plans).

    Only the two-state `checkMotion` is provided: RRTConnect and the path simplifier use no
    other (the anytime planners keep OMPL's default validator)."""

    _MARGIN = 1e-9
    """Metres kept off each vouched radius against rounding of the interpolated points."""

    def __init__(self, si: ob.SpaceInformation, space: ob.RealVectorStateSpace, grid: GridMap,
                 flat: bytes, inv: float) -> None:
        super().__init__(si)
        if space.getValidSegmentCountFactor() != 1:
            raise ValueError("the skipping motion validator assumes a valid segment count factor of 1")
        space.setup()
        self._consts = (flat, grid.safe_fine().shape[1], inv, grid.origin[0], grid.origin[1],
                        grid.free_square().tobytes(), grid.shape[1], grid.resolution,
                        space.getLongestValidSegmentLength())
        self._known: dict[tuple[float, float, float, float], bool] = {}

    def checkMotion(self, s1, s2) -> bool:  # noqa: N802 - OMPL's name
        key = (s1[0], s1[1], s2[0], s2[1])
        known = self._known.get(key)
        if known is None:
            known = self._known[key] = self._check(*key)
        return known

    def _check(self, x1: float, y1: float, x2: float, y2: float) -> bool:
        flat, rows, inv, ox, oy, square, cols, res, longest = self._consts
        fi2, fj2 = int((y2 - oy) * inv), int((x2 - ox) * inv)
        if flat[fi2 * rows + fj2] != 1:
            return False
        dx, dy = x2 - x1, y2 - y1
        length = math.sqrt(dx * dx + dy * dy)  # RealVectorStateSpace::distance, same order
        nd = math.ceil(length / longest)  # StateSpace::validSegmentCount
        if nd < 2:
            return True
        t = (nd // 2) / nd
        if flat[int((y1 + dy * t - oy) * inv) * rows + int((x1 + dx * t - ox) * inv)] != 1:
            return False
        spacing = length / nd
        k = FINE_SUBDIVISION
        margin = self._MARGIN
        vouched = (square[(fi2 // k) * cols + fj2 // k] - 1.5) * res - margin
        end = nd - (int(vouched / spacing) if vouched > 0.0 else 0)
        j = 1
        fi, fj = int((y1 - oy) * inv), int((x1 - ox) * inv)
        if 0 <= fi and 0 <= fj and flat[fi * rows + fj] == 1:
            vouched = (square[(fi // k) * cols + fj // k] - 1.5) * res - margin
            if vouched > 0.0:
                j += int(vouched / spacing)
        while j < end:
            t = j / nd
            fi = int((y1 + dy * t - oy) * inv)
            fj = int((x1 + dx * t - ox) * inv)
            if flat[fi * rows + fj] != 1:
                return False
            vouched = (square[(fi // k) * cols + fj // k] - 1.5) * res - margin
            j += 1 + (int(vouched / spacing) if vouched > 0.0 else 0)
        return True


_SOLVE_LOCK = threading.Lock()
"""One OMPL problem at a time in a process (its RNG seeding is process-global)."""


@dataclass
class _Ends:
    """The start and goal `OMPLPlanner.plan` plans between, after its checks."""

    start: np.ndarray
    goal: np.ndarray
    prefix: list[np.ndarray]
    """[the original start] when it escaped (the path begins there), else []."""
    escaped: bool
    snapped: bool


class OMPLPlanner:
    """Plans collision-free polylines on a `GridMap` with OMPL."""

    def __init__(self, config: PlannerConfig | None = None) -> None:
        self.config = config or PlannerConfig()
        ou.setLogLevel(_LOG_LEVELS[self.config.ompl_log_level])

    # ------------------------------------------------------------------ public
    def plan(self, grid: GridMap, start: tuple[float, float], goal: tuple[float, float]) -> PlanResult:
        """Plan from `start` to `goal` (world metres). Never raises for unreachable goals:
        failures are statuses (see `PlanResult.status`)."""
        t0 = time.perf_counter()
        cfg = self.config
        s = np.asarray(start, dtype=float)
        g = np.asarray(goal, dtype=float)

        def fail(status: str, detail: str, goal_used=None) -> PlanResult:
            log.info("plan %s: %s", status, detail)
            return PlanResult(status, np.zeros((0, 2)), math.inf, 1e3 * (time.perf_counter() - t0),
                              goal_used, detail=detail)

        ends = self._endpoints(grid, s, g)
        if isinstance(ends, tuple):
            return fail(*ends)
        s, g, prefix, escaped, snapped = ends.start, ends.goal, ends.prefix, ends.escaped, ends.snapped
        goal_used = (float(g[0]), float(g[1]))

        # --- plan
        fallback = ""
        if grid.segment_free(s, g):
            vertices = np.stack([s, g])
        else:
            with _SOLVE_LOCK:
                vertices = self._solve(grid, s, g)
            if vertices is None and cfg.grid_fallback:
                found = shortest_path(grid, (float(s[0]), float(s[1])), (float(g[0]), float(g[1])), refine=False)
                if found.found:
                    vertices, fallback = found.path, "grid"
                    log.info("plan: %s found nothing; the grid's shortest path instead", cfg.planner)
            if vertices is None:
                return fail("timeout", f"{cfg.planner} found no exact solution ({self._limit_text()})"
                            + ("; nor the grid" if cfg.grid_fallback else ""), goal_used)
        if prefix:
            vertices = np.vstack([prefix[0][None], vertices])
        path = densify(vertices, cfg.interpolation_spacing)
        status = "start_escaped" if escaped else ("goal_snapped" if snapped else "ok")
        details = [f"{cfg.planner} found nothing ({self._limit_text()}): grid path"] if fallback else []
        if escaped:
            details.append(f"start escaped {float(np.hypot(*(s - prefix[0]))):.3f} m to {_xy(s)}")
        if snapped:
            details.append(f"goal snapped {float(np.hypot(*(g - np.asarray(goal)))):.3f} m to {goal_used}")
        return PlanResult(
            status=status, path=path, length=polyline_length(path), solve_ms=1e3 * (time.perf_counter() - t0),
            goal_used=goal_used, start_used=(float(s[0]), float(s[1])), waypoints=vertices,
            goal_snapped=snapped, start_escaped=escaped, detail="; ".join(details), fallback=fallback,
        )

    def _limit_text(self) -> str:
        cfg = self.config
        if cfg.planner == "rrtconnect" and cfg.max_iterations > 0:
            return f"{cfg.max_iterations} iterations"
        return f"{cfg.time_budget} s"

    def reachable(self, grid: GridMap, start: tuple[float, float], goals) -> np.ndarray:
        """bool (N,): for each goal (N, 2) world metres, whether `plan` from `start` would get
        past its start and goal checks (the start escapes, the goal is in the start's free
        component or snaps into it): the cheap part of planning, without OMPL. A goal that
        passes may still time out in OMPL; one that fails is "no_path" or "start_invalid"."""
        s = np.asarray(start, dtype=float)
        return np.array([not isinstance(self._endpoints(grid, s, np.asarray(g, dtype=float)), tuple)
                         for g in np.asarray(goals, dtype=float).reshape(-1, 2)], dtype=bool)

    # ---------------------------------------------------------------- internal
    def _endpoints(self, grid: GridMap, s: np.ndarray, g: np.ndarray) -> _Ends | tuple[str, str]:
        """The start and goal checks of `plan` (module doc): the start and goal to plan
        between, or (status, detail) of the failure."""
        cfg = self.config
        prefix: list[np.ndarray] = []
        escaped = False
        x0, y0, x1, y1 = grid.bounds
        if not (x0 <= s[0] < x1 and y0 <= s[1] < y1):
            return "start_invalid", f"start {_xy(s)} is outside the grid {grid.bounds}"
        comps = grid.free_components()
        if not grid.safe_points(s[None])[0]:
            cell = grid.nearest_free_cell(*s)
            if cell is None:
                return "start_invalid", "the grid has no free cell"
            cell = self._escape_towards_goal(grid, comps, s, g, cell)
            esc = np.asarray(grid.to_world(*cell))
            d = float(np.hypot(*(esc - s)))
            if d > cfg.start_escape_radius:
                return "start_invalid", (f"start is {d:.3f} m from the nearest free cell "
                                         f"(escape radius {cfg.start_escape_radius} m)")
            prefix = [s]
            escaped = bool(grid.blocked[grid.to_cell(*s)])  # else only nudged off a cell edge
            s = esc
        comp = comps[grid.to_cell(*s)]
        snapped = False
        gi, gj = grid.to_cell(*g)
        goal_in = grid.in_bounds(gi, gj)
        walled = goal_in and not grid.blocked[gi, gj] and comps[gi, gj] != comp
        if walled or not (goal_in and grid.safe_points(g[None])[0]):
            cell = grid.nearest_free_cell(*g, mask=comps == comp)
            if cell is None:
                return "no_path", "no free cell is reachable from the start"
            new_g = np.asarray(grid.to_world(*cell))
            d = float(np.hypot(*(new_g - g)))
            if d > cfg.goal_snap_radius:
                what = f"goal {_xy(g)} is free but walled off from the start; it" if walled else "goal"
                return "no_path", (f"{what} is {d:.3f} m from the nearest reachable free cell "
                                   f"(snap radius {cfg.goal_snap_radius} m)")
            snapped = walled or not (goal_in and not grid.blocked[gi, gj])  # else only nudged off a cell edge
            g = new_g
        return _Ends(s, g, prefix, escaped, snapped)

    def _escape_towards_goal(self, grid: GridMap, comps: np.ndarray, s: np.ndarray, g: np.ndarray,
                             nearest: tuple[int, int]) -> tuple[int, int]:
        """The free cell a start in collision escapes to: `nearest` (the nearest free cell),
        unless that lies in another free component than the goal (the goal's cell, or the
        free cell it would snap to) and a cell of the goal's component is within
        start_escape_radius: then the nearest of those. A robot standing in the inflation
        between two components (a narrow gap between furniture) would otherwise escape into
        the pocket behind it and find every goal walled off, step after step."""
        cfg = self.config
        gi, gj = grid.to_cell(*g)
        if grid.in_bounds(gi, gj) and not grid.blocked[gi, gj]:
            target = comps[gi, gj]
        else:
            snap = grid.nearest_free_cell(*g)
            if snap is None or math.dist(grid.to_world(*snap), g) > cfg.goal_snap_radius:
                return nearest
            target = comps[snap]
        if comps[nearest] == target:
            return nearest
        alt = grid.nearest_free_cell(*s, mask=comps == target)
        if alt is None or math.dist(grid.to_world(*alt), s) > cfg.start_escape_radius:
            return nearest
        return alt

    def _solve(self, grid: GridMap, s: np.ndarray, g: np.ndarray) -> np.ndarray | None:
        """Run OMPL between two safe points; simplified vertices (K, 2) or None."""
        cfg = self.config
        if cfg.seed is not None:
            level = ou.getLogLevel()
            ou.setLogLevel(ou.LOG_NONE)  # OMPL logs an error whenever it is reseeded
            ou.RNG.setSeed(int(cfg.seed))
            ou.setLogLevel(level)
        space = grid_state_space(grid, cfg.validity_resolution)
        ss = og.SimpleSetup(space)

        fine = grid.safe_fine()
        rows = fine.shape[1]
        flat = fine.astype(np.uint8).tobytes()
        inv = FINE_SUBDIVISION / grid.resolution
        ox, oy = grid.origin

        def valid(state) -> bool:
            return flat[int((state[1] - oy) * inv) * rows + int((state[0] - ox) * inv)] == 1

        ss.setStateValidityChecker(valid)
        if cfg.planner == "rrtconnect" and cfg.skip_vouched_points:
            ss.getSpaceInformation().setMotionValidator(_SkippingMotionValidator(
                ss.getSpaceInformation(), space, grid, flat, inv))
        start_state = space.allocState()
        start_state[0], start_state[1] = float(s[0]), float(s[1])
        goal_state = space.allocState()
        goal_state[0], goal_state[1] = float(g[0]), float(g[1])
        ss.setStartAndGoalStates(start_state, goal_state)
        si = ss.getSpaceInformation()
        if cfg.planner == "rrtconnect":
            planner = og.RRTConnect(si)
        else:
            ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
            planner = og.RRTstar(si) if cfg.planner == "rrtstar" else og.InformedRRTstar(si)
        if cfg.range > 0.0:
            planner.setRange(cfg.range)
        ss.setPlanner(planner)
        deadline = time.perf_counter() + cfg.time_budget
        best: np.ndarray | None = None
        best_len = math.inf
        anytime = cfg.planner != "rrtconnect"
        counted = not anytime and cfg.max_iterations > 0
        for attempt in range(cfg.attempts):
            # RRTConnect stops at its first solution: every attempt runs, each stopped by its
            # iteration count (the clock only as a guard), so the result does not depend on
            # how loaded the machine is. The anytime planners share the budget and are only
            # as repeatable as the clock.
            remaining = deadline - time.perf_counter() if anytime else cfg.time_budget
            if remaining <= 0.0:
                break
            if attempt:
                ss.clear()
            if counted:
                ss.solve(ob.plannerOrTerminationCondition(_iteration_limit(cfg.max_iterations),
                                                          ob.timedPlannerTerminationCondition(remaining)))
            else:
                ss.solve(remaining)
            if not ss.haveExactSolutionPath():
                if counted:
                    break  # the next attempts would cost as much again; the grid decides
                continue
            if cfg.simplify:
                ss.simplifySolution(cfg.simplify_budget)
            path = ss.getSolutionPath()
            if path.length() < best_len:
                best_len = path.length()
                best = np.array([[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())])
        if best is None:
            return None
        verts = best
        # Guard against any inexactness: pin the end points and verify every segment.
        verts[0], verts[-1] = s, g
        for a, b in zip(verts[:-1], verts[1:]):
            if not grid.segment_free(a, b):
                raise RuntimeError(f"OMPL returned a segment {a} -> {b} that crosses a blocked cell")
        return verts
