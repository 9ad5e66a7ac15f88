"""2-D occupancy grid built from depth views, with an inflated layer and WMNav's explored layer.

Grid convention (as wmnav_sim.house.navgrid): cell (i, j), row i along +y and column j
along +x, has its centre at origin + ((j + 0.5) res, (i + 0.5) res), world frame, metres.

Evidence per view (points from perception.depth, z measured from the floor):
- obstacle: a surface point with z in [obstacle_min_height, obstacle_max_height] (things the
  robot would hit), or below -floor_tolerance (a drop), within max_range of the camera; the
  points of neighbouring pixels closer than surface_gap are joined (grazing surfaces); a
  reading clamped at the camera's min_depth is such a point at min_depth (mark_near);
- free: along each ray's 2-D projection, the stretch where the ray runs at a height in
  [-floor_tolerance, free_max_height], up to its end (half a cell short of an obstacle hit).
  With the default free_max_height (= obstacle_min_height) a ray only clears cells where it
  passes below every obstacle: a ray passing over a low object, or over the blind zone under
  the camera, clears nothing. Far rays (no return within max_depth) are carved the same way
  up to max_depth. free_max_height >= camera height carves whole rays (the classic rule).
Each cell keeps a clamped log-odds: a view adds hit_logodds to cells it saw as obstacles
(min_obstacle_points points or more) and miss_logodds to cells it saw only as free, so a
stray mark is cleared by later free views. A ray clears an occupied cell only if it passes
no more than clear_tolerance below the lowest obstacle point seen there: floor rays under a
table do not erase its top. State: unknown until observed, then occupied when the log-odds
is > 0, else free. The robot's own footprint is free.

Explored layer (WMNav): per view, the horizontal FoV is split into `explored_rays` bearings;
each is drawn from the camera explored_width wide out to min(its free distance,
explored_range), the free distance being the nearest obstacle point in that bearing or, with
none, the farthest floor/far point.

The map starts at initial_size x initial_size metres centred on the first pose and grows
(re-allocating with a whole-cell offset) so that max_range around every camera position fits.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np

from wmnav_plan.grid import GridFrame, Gridded, nearest_on_segment
from wmnav_plan.interfaces import CameraSpec, CameraView, Pose2D, RobotSpec, wrap_angle
from wmnav_plan.perception.depth import join_neighbours, unproject

log = logging.getLogger(__name__)

UNKNOWN, FREE, OCCUPIED = -1, 0, 1


@dataclass(frozen=True)
class OccupancyConfig:
    resolution: float = 0.05
    """Cell side, metres."""
    initial_size: float = 12.0
    """Side of the initial square map, centred on the first pose, metres."""
    grow_margin: float = 2.0
    """Extra room added beyond what is needed when the map grows, metres."""
    max_size: float = 200.0
    """Largest allowed side of the map, metres (a larger one raises: the pose is broken)."""
    max_range: float = 5.0
    """Horizontal distance from the camera beyond which points are ignored, metres."""
    floor_tolerance: float = 0.1
    """Points with |z| below this are floor, metres."""
    obstacle_min_height: float = 0.1
    """Lowest obstacle point above the floor, metres."""
    obstacle_max_height: float = RobotSpec().height + 0.1
    """Highest obstacle point (the robot's height + 0.1 m margin), metres."""
    mark_drops: bool = True
    """Points below -floor_tolerance (a hole or stairs down) mark obstacles."""
    mark_near: bool = True
    """Readings clamped at the camera's min_depth count as obstacle points at min_depth on
    their ray (perception.depth keep_near): the surface is no farther than that. Dropped, a
    wall or a cabinet nearer than min_depth left no trace and the planner drove into it."""
    near_keep: float | None = None
    """How long those near marks last: while the camera is within this distance of where they
    were made, metres; None = for good, as plain obstacle evidence (the default). A mark at
    min_depth lies up to min_depth - (the true distance) beyond the surface, and as plain
    evidence it is never cleared: it sits 0.5-0.8 m up, where no floor ray clears it.
    Standing 0.3 m from a door jamb, the marks came through the opening's edge, and inflated
    they closed a 0.9 m door for good (generated episode 6 of the benchmark: 40 steps up and
    down the hallway in front of it; with 1.0 it succeeds). Kept, the marks count as
    occupied in state and planning, add no log-odds, and the robot's own footprint clears
    them. Off by default: at 1.0 on all 113 benchmark episodes (f, g, frontier; 4cee8e5) the
    results moved both ways: f lost ProcTHOR 5 (a TV above a counter, approached for 40
    steps) and won generated 6 (0.943 / 0.950 -> 0.925 / 0.967 SR), g the same, frontier lost
    one on each set, with 2 more false stops on the generated houses."""
    free_max_height: float = 0.1
    """Ray stretches at or below this height (and above -floor_tolerance) carve free space,
    metres."""
    surface_gap: float = 0.35
    """Obstacle points of neighbouring pixels closer than this are joined into a surface
    (table tops seen at a grazing angle), metres; below the robot's diameter, so joining
    never closes a gap it could pass. 0 = off."""
    clear_tolerance: float = 0.3
    """A ray stretch counts against an occupied cell only at heights >= (lowest obstacle point
    seen in it) - clear_tolerance, metres."""
    min_obstacle_points: int = 1
    """Points a cell needs in one view to count as an obstacle observation."""
    hit_logodds: float = 0.85
    """Log-odds added per view that sees a cell as an obstacle."""
    miss_logodds: float = -0.4
    """Log-odds added per view that sees a cell only as free."""
    weak_logodds: float = 0.85
    """Occupied cells with less log-odds than this are `weak`: less evidence than one view
    from within near_range gives (views from afar only, see far_weight); planning may drop
    them where they leave no way (ExecutorConfig.weak_drop)."""
    far_weight: float = 0.3
    """Least weight w of the evidence of a cell: w = near_range / r for a cell r metres from
    the camera beyond near_range (the offset a heading error of the pose estimate gives a
    point grows with r), 1 within it, never below far_weight (1.0 = every cell counts the
    same; 0.3 = near_range / max_range with the defaults). A view adds w x
    hit_logodds (w x miss_logodds) to a cell, but takes it no further than w x logodds_max
    (w x logodds_min): views from afar alone leave a cell only weakly occupied or free,
    and one close view overrules them. The pose estimate's heading error moves a point r
    metres out by r x that error: 3.5 degrees put a sofa front 4.6 m away 0.15 m too far
    back, the views from afar marked the true front free at the lower clamp, and the one
    close view that saw it could not make it occupied again (the robot hit that corner;
    ProcTHOR h0014, episode 13 of the seed-1 episodes). With 0.3 (and sighted_end) against
    1.0, preset f on the 113 benchmark episodes: 0.943 / 0.565 -> 0.962 / 0.58 (ProcTHOR,
    a false stop fewer), 0.967 / 0.579 -> 0.967 / 0.56 (generated); on 53 + 40 more (seed 1)
    0.925 -> 0.943 with 1 contact -> 0, and 1.00 -> 1.00; bench/results/f_frontier_*_far_weight."""
    near_range: float = 1.5
    """Evidence within this horizontal distance of the camera has full weight (see
    far_weight), metres."""
    logodds_min: float = -2.0
    """Lower clamp of the log-odds."""
    logodds_max: float = 3.5
    """Upper clamp of the log-odds."""
    robot_radius: float = RobotSpec().radius
    """Robot footprint radius, metres."""
    inflation_margin: float = 0.10
    """Safety margin added to the robot radius for the inflated layer, metres: two cells of
    the default grid. The map can place a face one cell short of the true one (a door jamb
    seen edge-on: its corner falls between the sampled rays), and one cell of margin (0.05)
    then left the robot's disc touching the jamb while tracking a path through mapped free
    space, as did a pose estimate 9 cm off. Doors (>= 0.9 m) keep a navigable span of about
    0.3 m. The cost: objects behind others (a TV on a stand) are harder to get within the
    stop distance of (on 30 + 30 benchmark episodes, preset f: 4 contacts -> 0, ProcTHOR SPL
    0.48 -> 0.54, generated SR / SPL 1.00 / 0.54 -> 0.90 / 0.42; bench/results/f_variants_20261222)."""
    below_frame: float = 0.4
    """How far an obstacle cut by a view's lower edge is presumed to continue towards the
    camera, metres, for planning only (0 = off; see `presumed`). The lowest image row meets
    the floor about 0.86 m out (0.88 m height, 14 deg pitch, 62 deg vertical FoV); a low object
    whose top that row sees (a 0.11 m footstool 0.27 m beside the start) reaches on into the
    blind disc, where no view ever maps it before the robot drives past: the first move of
    ProcTHOR episode 13 (h0014) brushed it, the one contact of preset f on all 113 benchmark
    episodes. With 0.4 m: 0 contacts in 113 (against 1), SR / SPL 0.868 / 0.540 and 0.933 /
    0.551 on ProcTHOR / generated (against 0.868 / 0.548 and 0.933 / 0.550), false-positive
    stops 1 + 0 (against 1 + 1); bench/results/f_bf04_all. A clamped near reading (a chair
    0.23 m away, seen at min_depth) continued the same way to the robot boxed it in beside
    the footstool: tried and dropped."""
    clear_footprint: bool = True
    """Mark the cells under the robot (robot_radius) free at every view."""
    explored_range: float = 1.7
    """Reach of the explored layer's rays, metres (WMNav)."""
    explored_width: float = 0.6
    """Width of the explored layer's rays, metres (WMNav)."""
    explored_rays: int = 30
    """Bearings per view for the explored layer."""
    stride: int = 0
    """Use every stride-th pixel of the depth image in u and v; 0 (the default): the stride
    that puts the sampled rays max_range out about `ray_spacing` apart, for the camera at
    hand (`stride_for`: 2 at 320 x 240, 4 at 640 x 480), so that a view costs the same map
    work at any image size."""
    ray_spacing: float = 0.05
    """With stride 0: the spacing of the sampled rays max_range out, metres (one cell: an
    obstacle at the range limit is still hit in every cell it covers)."""
    depth_eps: float = 1e-3
    """Tolerance at the depth clip limits, metres."""

    def stride_for(self, spec: CameraSpec) -> int:
        """The pixel stride used for views of camera `spec` (see `stride`)."""
        if self.stride >= 1:
            return self.stride
        return max(1, round(self.ray_spacing * spec.fx / self.max_range))

    def capture_scale(self, spec: CameraSpec) -> int:
        """The resolution divisor of views taken for this map alone (the look-ahead while
        driving; see `Robot.capture`): with stride 0, `stride_for(spec)` when it divides the
        image, so that the smaller view (stride 1 itself) has the rays the full one would give
        (one per stride x stride block, at the block's centre); else 1."""
        k = self.stride_for(spec)
        if self.stride >= 1 or k <= 1 or spec.width % k or spec.height % k:
            return 1
        return k

    @property
    def inflation_radius(self) -> float:
        """Robot radius + margin, metres."""
        return self.robot_radius + self.inflation_margin


@dataclass(frozen=True)
class OccupancySnapshot:
    """Copies of the layers at one time, for logging and plots."""

    origin: tuple[float, float]
    """World (x, y) of the grid's lower-left corner, metres."""
    resolution: float
    """Cell side, metres."""
    state: np.ndarray
    """int8 (H, W): -1 unknown, 0 free, 1 occupied."""
    inflated: np.ndarray
    """bool (H, W): within the inflation radius of an occupied cell."""
    explored: np.ndarray
    """bool (H, W): WMNav explored layer."""
    logodds: np.ndarray
    """float32 (H, W) occupancy log-odds."""


def _stretch_samples(lo: np.ndarray, span: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples along stretches [lo, lo + span] of rays (span > 0), both ends included, at most
    `spacing` apart: (ray index, distance along the ray) per sample."""
    n = np.ceil(span / spacing).astype(np.int64) + 1
    idx = np.repeat(np.arange(len(n)), n)
    k = np.arange(len(idx)) - np.repeat(np.cumsum(n) - n, n)
    return idx, lo[idx] + span[idx] * (k / (n[idx] - 1))


def _disc_kernel(radius_cells: float) -> np.ndarray:
    """uint8 square kernel with ones on the cells of _disc_offsets(radius_cells), for cv2."""
    di, dj = _disc_offsets(radius_cells)
    r = int(math.floor(radius_cells))
    k = np.zeros((2 * r + 1, 2 * r + 1), np.uint8)
    k[di + r, dj + r] = 1
    return k


def _disc_offsets(radius_cells: float) -> tuple[np.ndarray, np.ndarray]:
    r = int(math.floor(radius_cells))
    di, dj = np.mgrid[-r:r + 1, -r:r + 1]
    m = di ** 2 + dj ** 2 <= radius_cells ** 2 + 1e-9
    return di[m], dj[m]


class OccupancyMap(Gridded):
    """Occupancy, inflated and explored layers, grown as the robot moves (see module doc)."""

    _no_frame_yet = "integrate a view first"

    def __init__(self, config: OccupancyConfig | None = None) -> None:
        self.config = config or OccupancyConfig()
        cfg = self.config
        if (cfg.resolution <= 0 or cfg.stride < 0 or cfg.ray_spacing <= 0 or cfg.max_range <= 0 or cfg.explored_rays < 1
                or (cfg.near_keep is not None and not cfg.near_keep > 0) or not 0.0 < cfg.far_weight <= 1.0
                or cfg.near_range < 0):
            raise ValueError(f"invalid OccupancyConfig: {cfg}")
        self._frame: GridFrame | None = None
        self._logodds, self._state_arr = np.zeros((0, 0), np.float32), np.zeros((0, 0), np.int8)
        self._zmin = np.zeros((0, 0), np.float32)  # lowest obstacle point per cell, inf = none
        self._ztop = np.zeros((0, 0), np.float32)  # highest obstacle point per cell, -inf = none
        self._observed, self._explored, self._inflated_arr = (np.zeros((0, 0), bool) for _ in range(3))
        self._presumed = np.zeros((0, 0), bool)  # see `presumed`
        self._near_marks: list[tuple[float, float, np.ndarray]] = []
        """(camera x, y, cell centres (M, 2)) of each view's near marks (see near_keep)."""
        self._stale = False  # the state and inflated layers lag the log-odds (see _state)
        # Inflated iff a cell centre is within radius + half a cell of an occupied centre,
        # i.e. the same test as NavGrid's "navigable" (distance to the cell edge > radius).
        self._kernel = self._inflation_kernel(cfg.inflation_margin)
        self._margin = cfg.inflation_margin  # see set_inflation_margin
        self._foot = _disc_offsets(cfg.robot_radius / cfg.resolution)
        self.n_views = 0
        """Views integrated so far."""

    # -- geometry -------------------------------------------------------------------------
    @property
    def resolution(self) -> float:
        return self.config.resolution

    @property
    def shape(self) -> tuple[int, int]:
        return self._logodds.shape  # type: ignore[return-value]

    @property
    def _state(self) -> np.ndarray:
        """The state layer, derived from the log-odds when first read after a change: a
        panorama's six views are integrated with one derivation instead of six."""
        if self._stale:
            self._refresh()
        return self._state_arr

    @property
    def _inflated(self) -> np.ndarray:
        if self._stale:
            self._refresh()
        return self._inflated_arr

    @property
    def state(self) -> np.ndarray:
        """int8 (H, W): -1 unknown, 0 free, 1 occupied (live array, do not modify)."""
        return self._state

    @property
    def top_heights(self) -> np.ndarray:
        """float32 (H, W): the highest obstacle point seen in each occupied cell, metres (at
        most obstacle_max_height; -inf where none, inf where the height is unknown: a contact,
        a given layout) (live array). Low furniture (a TV stand, a bed) does not hide what
        stands behind it from the camera; a wall does."""
        return self._ztop

    @property
    def inflated(self) -> np.ndarray:
        """bool (H, W): cell centre within robot_radius + inflation_margin (the current one)
        + half a cell of an occupied cell centre, i.e. NavGrid's "not navigable" test (live
        array)."""
        return self._inflated

    def _inflation_kernel(self, margin: float) -> np.ndarray:
        """The dilation kernel of the inflated layer for robot_radius + `margin`."""
        return _disc_kernel((self.config.robot_radius + margin) / self.config.resolution + 0.5)

    @property
    def inflation_margin(self) -> float:
        """The margin the inflated layer uses now, metres: the config's, unless
        set_inflation_margin changed it."""
        return self._margin

    def set_inflation_margin(self, margin: float | None) -> None:
        """Inflate by robot_radius + `margin` from now on (None: the config's
        inflation_margin again); the inflated layer is derived anew at its next read."""
        m = self.config.inflation_margin if margin is None else float(margin)
        if m < 0:
            raise ValueError(f"inflation margin must be >= 0, got {m}")
        if m != self._margin:
            self._margin = m
            self._kernel = self._inflation_kernel(m)
            self._stale = self._stale or self._logodds.size > 0

    @property
    def presumed(self) -> np.ndarray:
        """bool (H, W): cells still unknown that an obstacle cut by a view's lower edge is
        presumed to reach (`OccupancyConfig.below_frame`); planning treats them as occupied
        (`inflated_unknown_edge`), while the state layer keeps them unknown. A view that sees a
        cell ends its presumption."""
        return self._presumed & ~self._observed

    @property
    def weak(self) -> np.ndarray:
        """bool (H, W): occupied cells with less log-odds than `OccupancyConfig.weak_logodds`
        (seen as obstacles only from afar, and as little as one close view gives)."""
        return (self._state == OCCUPIED) & (self._logodds < self.config.weak_logodds)

    def weak_near(self, a: tuple[float, float], b: tuple[float, float], width: float,
                  beyond: float = 0.0) -> np.ndarray:
        """bool (H, W): the `weak` cells whose centres lie within `width` metres of the segment
        a -> b (world x, y), and farther than `beyond` metres from a."""
        weak = self.weak
        out = np.zeros(weak.shape, dtype=bool)
        ii, jj = np.nonzero(weak)
        if len(ii) == 0:
            return out
        xs, ys = self.frame.centres(ii, jj)
        cx, cy = nearest_on_segment(xs, ys, a, b)
        near = np.hypot(xs - cx, ys - cy) <= width
        if beyond > 0.0:
            near &= np.hypot(xs - a[0], ys - a[1]) > beyond
        out[ii[near], jj[near]] = True
        return out

    @property
    def explored(self) -> np.ndarray:
        """bool (H, W): WMNav's explored layer (live array)."""
        return self._explored

    @property
    def logodds(self) -> np.ndarray:
        """float32 (H, W) occupancy log-odds (live array)."""
        return self._logodds

    def in_bounds(self, i: int, j: int) -> bool:
        return 0 <= i < self.shape[0] and 0 <= j < self.shape[1]

    # -- queries --------------------------------------------------------------------------
    def free_mask(self, unknown_is_free: bool = False) -> np.ndarray:
        """bool (H, W): cells where the robot's centre may be (not inflated; free, or
        unknown too when unknown_is_free)."""
        ok = self._state == FREE
        if unknown_is_free:
            ok |= self._state == UNKNOWN
        return ok & ~self._inflated

    def is_free(self, x: float, y: float, unknown_is_free: bool = False) -> bool:
        """Whether the robot's centre may be at world (x, y); off the map counts as unknown."""
        if self._frame is None:
            return unknown_is_free
        i, j = self.to_cell(x, y)
        if not self.in_bounds(i, j):
            return unknown_is_free
        if self._inflated[i, j]:
            return False
        s = self._state[i, j]
        return bool(s == FREE or (unknown_is_free and s == UNKNOWN))

    def is_explored(self, x: float, y: float) -> bool:
        if self._frame is None:
            return False
        i, j = self.to_cell(x, y)
        return self.in_bounds(i, j) and bool(self._explored[i, j])

    def explored_fraction_near(self, x: float, y: float, radius: float) -> float:
        """Fraction of cells with centres within `radius` metres of (x, y) that are explored
        (cells off the map count as unexplored)."""
        if self._frame is None:
            return 0.0
        di, dj = _disc_offsets(max(radius, 0.0) / self.resolution)
        i0, j0 = self.cells(np.array([x]), np.array([y]))
        ii, jj = i0[0] + di, j0[0] + dj
        inb = (ii >= 0) & (ii < self.shape[0]) & (jj >= 0) & (jj < self.shape[1])
        return float(self._explored[ii[inb], jj[inb]].sum()) / len(ii)

    def unknown_near(self, xs: np.ndarray, ys: np.ndarray, radius: float) -> bool:
        """Whether any cell with its centre within `radius` metres of a cell holding one of the
        world points (xs, ys) is unknown (cells off the map count as unknown)."""
        return self._state_near(xs, ys, radius, UNKNOWN)

    def occupied_near_points(self, xs: np.ndarray, ys: np.ndarray, radius: float) -> bool:
        """Whether any cell with its centre within `radius` metres of a cell holding one of the
        world points (xs, ys) is occupied (cells off the map are not)."""
        return self._state_near(xs, ys, radius, OCCUPIED)

    def _state_near(self, xs: np.ndarray, ys: np.ndarray, radius: float, value: int) -> bool:
        """unknown_near / occupied_near_points: whether a cell in state `value` lies near the
        points (cells off the map, and every cell before the first view, count as unknown and
        as not occupied)."""
        xs, ys = np.asarray(xs, dtype=float).ravel(), np.asarray(ys, dtype=float).ravel()
        if len(xs) == 0:
            return False
        if self._frame is None:
            return value == UNKNOWN
        di, dj = _disc_offsets(max(radius, 0.0) / self.resolution)
        i0, j0 = self.cells(xs, ys)
        cells = np.unique(i0 * (1 << 32) + j0)  # path samples share cells: look each up once
        ii = (cells >> 32)[:, None] + di[None, :]
        jj = (cells - ((cells >> 32) << 32))[:, None] + dj[None, :]
        h, w = self.shape
        inb = (ii >= 0) & (ii < h) & (jj >= 0) & (jj < w)
        if not inb.all() and value == UNKNOWN:
            return True
        return bool(np.any(self._state[ii[inb], jj[inb]] == value))

    def occupied_near(self, x: float, y: float, radius: float, with_unknown: bool = False,
                      unknown_edge: float = 0.0) -> np.ndarray:
        """(N, 2) world centres of the occupied cells within `radius` metres of (x, y), and of
        the unknown ones: all of them with `with_unknown`, else those within `unknown_edge`
        metres of an occupied cell (the unseen rest of a mapped obstacle). None before the
        first view; cells off the map are neither."""
        if self._frame is None:
            return np.zeros((0, 2))
        di, dj = _disc_offsets(max(radius, 0.0) / self.resolution)
        i0, j0 = self.to_cell(x, y)
        ii, jj = i0 + di, j0 + dj
        h, w = self.shape
        inb = (ii >= 0) & (ii < h) & (jj >= 0) & (jj < w)
        ii, jj = ii[inb], jj[inb]
        st = self._state[ii, jj]
        occ = st == OCCUPIED
        unknown = st == UNKNOWN
        if with_unknown:
            occ |= unknown
        elif unknown_edge > 0 and unknown.any():
            k = int(math.ceil(unknown_edge / self.resolution))
            r = int(math.floor(max(radius, 0.0) / self.resolution)) + k
            a0, a1, b0, b1 = max(i0 - r, 0), min(i0 + r + 1, h), max(j0 - r, 0), min(j0 + r + 1, w)
            if a0 < a1 and b0 < b1:
                near = cv2.dilate((self._state[a0:a1, b0:b1] == OCCUPIED).astype(np.uint8),
                                  _disc_kernel(unknown_edge / self.resolution),
                                  borderType=cv2.BORDER_CONSTANT, borderValue=0)
                occ |= unknown & near[ii - a0, jj - b0].astype(bool)
        return np.column_stack(self.frame.centres(ii[occ], jj[occ]))

    def mark_contact(self, x: float, y: float, bearing: float, half_angle: float) -> int:
        """Mark as occupied (log-odds at logodds_max, seen) the cells on the robot footprint's
        rim (robot_radius + half a cell from world (x, y), metres) within half_angle of
        `bearing` (radians, world frame): what a contact while moving that way touched, when
        the camera could not map it (too low, or in its blind disc). Later views may clear the
        cells again like any others. Returns the number of cells marked; 0 before the first view."""
        if self._frame is None:
            return 0
        cfg, res = self.config, self.config.resolution
        rim = cfg.robot_radius + 0.5 * res
        n = max(3, int(math.ceil(2 * half_angle * rim / (0.5 * res))) + 1)
        a = bearing + np.linspace(-half_angle, half_angle, n)
        xs, ys = x + rim * np.cos(a), y + rim * np.sin(a)
        self._ensure_covers(float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max()))
        i, j = self.cells(xs, ys)
        cells = np.unique(np.stack([i, j], axis=1), axis=0)
        ii, jj = cells[:, 0], cells[:, 1]
        self._logodds[ii, jj] = cfg.logodds_max
        self._zmin[ii, jj] = 0.0
        self._ztop[ii, jj] = np.inf
        self._observed[ii, jj] = True
        self._stale = True
        return len(cells)

    def inflated_unknown_edge(self, edge: float, presumed: bool = True, margin: float | None = None,
                              drop: np.ndarray | None = None) -> np.ndarray:
        """bool (H, W): `inflated`, plus every cell within the inflation radius (the same
        kernel) of an unknown cell lying within `edge` metres of an occupied one (a wall or a
        door frame seen only in part continues into the unknown cells beside it) or, with
        `presumed`, `presumed` (an obstacle cut by a view's lower edge continues under it).
        edge <= 0 and nothing presumed: a copy of `inflated`. With `margin`, the inflation
        radius is robot_radius + margin instead of the config's (`inflated` then means the
        layer inflated so). Occupied cells of `drop` (bool (H, W)) are not inflated, nor count
        as occupied for `edge`."""
        if self._state.size == 0:
            return self._inflated.copy()
        kernel, base = self._kernel, self._inflated
        occ = None
        if margin is not None or edge > 0 or drop is not None:
            occupied = self._state == OCCUPIED
            if drop is not None and (drop & occupied).any():
                occupied &= ~drop
            else:
                drop = None
            occ = occupied.astype(np.uint8)
        if margin is not None:
            kernel = self._inflation_kernel(margin)
        if margin is not None or drop is not None:
            base = cv2.dilate(occ, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
        rim = self.presumed if presumed else np.zeros(self._state.shape, bool)
        if edge > 0:
            near = cv2.dilate(occ, _disc_kernel(edge / self.resolution), borderType=cv2.BORDER_CONSTANT, borderValue=0)
            rim = rim | ((near > 0) & (self._state == UNKNOWN))
        rim = rim.astype(np.uint8)
        if not rim.any():
            return base.copy()
        return base | (cv2.dilate(rim, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0)

    def snapshot(self) -> OccupancySnapshot:
        return OccupancySnapshot(self.origin, self.resolution, self._state.copy(), self._inflated.copy(),
                                 self._explored.copy(), self._logodds.copy())

    # -- growth ---------------------------------------------------------------------------
    def _ensure_covers(self, xmin: float, ymin: float, xmax: float, ymax: float) -> None:
        cfg, res = self.config, self.config.resolution
        if self._frame is None:
            n = int(math.ceil(cfg.initial_size / res))
            cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
            self._frame = GridFrame((cx - 0.5 * n * res, cy - 0.5 * n * res), res)
            self._allocate((n, n), (0, 0))
        (x0, y0), (h, w) = self.origin, self.shape
        lo_j, lo_i = math.floor((xmin - x0) / res), math.floor((ymin - y0) / res)
        hi_j, hi_i = math.ceil((xmax - x0) / res), math.ceil((ymax - y0) / res)
        if lo_i >= 0 and lo_j >= 0 and hi_i <= h and hi_j <= w:
            return
        m = int(math.ceil(cfg.grow_margin / res))
        pad_i0 = -lo_i + m if lo_i < 0 else 0
        pad_j0 = -lo_j + m if lo_j < 0 else 0
        pad_i1 = hi_i - h + m if hi_i > h else 0
        pad_j1 = hi_j - w + m if hi_j > w else 0
        new_shape = (h + pad_i0 + pad_i1, w + pad_j0 + pad_j1)
        if max(new_shape) * res > cfg.max_size:
            raise ValueError(f"occupancy map would grow to {new_shape[1] * res:.1f} x {new_shape[0] * res:.1f} m "
                             f"(max_size {cfg.max_size} m) to reach ({xmin:.1f}..{xmax:.1f}, "
                             f"{ymin:.1f}..{ymax:.1f}): is the pose estimate diverging?")
        self._frame = GridFrame((x0 - pad_j0 * res, y0 - pad_i0 * res), res)
        self._allocate(new_shape, (pad_i0, pad_j0))
        log.debug("occupancy map grown to %s cells, origin %s", new_shape, self.origin)

    def _allocate(self, shape: tuple[int, int], offset: tuple[int, int]) -> None:
        oi, oj = offset
        h, w = self._logodds.shape

        def grown(old: np.ndarray, fill) -> np.ndarray:
            new = np.full(shape, fill, dtype=old.dtype)
            new[oi:oi + h, oj:oj + w] = old
            return new

        self._logodds, self._zmin = grown(self._logodds, 0.0), grown(self._zmin, np.inf)
        self._ztop = grown(self._ztop, -np.inf)
        self._observed, self._explored = grown(self._observed, False), grown(self._explored, False)
        self._presumed = grown(self._presumed, False)
        self._stale = True  # the state and inflated layers are derived again at the next read

    # -- integration ----------------------------------------------------------------------
    def integrate(self, view: CameraView, pose: Pose2D) -> None:
        """Add one depth view taken with the robot at `pose` (world frame)."""
        cfg, res = self.config, self.config.resolution
        st = cfg.stride_for(view.spec)
        pts = unproject(view, pose, stride=st, eps=cfg.depth_eps, keep_near=cfg.mark_near)
        assert pts.world is not None and pts.camera_world is not None
        cam = pts.camera_world
        reach = max(cfg.max_range, cfg.explored_range + cfg.explored_width) + 2 * res
        self._ensure_covers(cam[0] - reach, cam[1] - reach, cam[0] + reach, cam[1] + reach)

        if self._near_marks:
            self._forget_near_marks(float(cam[0]), float(cam[1]))

        dx, dy, z = pts.world[:, 0] - cam[0], pts.world[:, 1] - cam[1], pts.world[:, 2]
        r = np.hypot(dx, dy)
        ok = r > 1e-6
        dx, dy, z, r, hit = dx[ok], dy[ok], z[ok], r[ok], pts.hit[ok]
        grid = (-(-view.spec.height // st), -(-view.spec.width // st))
        obstacle = hit & (r <= cfg.max_range) & (
            ((z >= cfg.obstacle_min_height) & (z <= cfg.obstacle_max_height))
            | (cfg.mark_drops & (z < -cfg.floor_tolerance)))
        floor = hit & (np.abs(z) < cfg.floor_tolerance)

        lo = self._logodds
        zmin_eff = np.where(lo > 0, self._zmin, -np.inf)
        transient = obstacle & pts.near[ok] if cfg.near_keep is not None else np.zeros_like(obstacle)
        lasting = obstacle & ~transient
        obst_pts = np.take(pts.world, np.flatnonzero(ok)[lasting], axis=0)
        if cfg.surface_gap > 0:
            extra = join_neighbours(obst_pts, pts.u[ok][lasting], pts.v[ok][lasting], st,
                                    cfg.surface_gap, 0.5 * res)
            obst_pts = np.concatenate([obst_pts, extra])
        occ = self._obstacle_cells(obst_pts)
        free = self._carve(dx, dy, z, r, obstacle, cam, pts.v[ok] // st, pts.u[ok] // st, grid, zmin_eff)
        free &= ~occ
        if transient.any():
            free &= ~self._add_near_marks(np.take(pts.world, np.flatnonzero(ok)[transient], axis=0), cam, pose)
        if cfg.below_frame > 0:
            self._presume_below_frame(dx, dy, z, r, obstacle, pts.v[ok] // st, pts.u[ok] // st, grid,
                                      max(1, round(view.spec.fx * math.radians(3.0) / st)), cam)
        # with far_weight 1.0 (w = 1 everywhere) this is the plain clamped update
        w = self._range_weight(occ, cam)
        lo[occ] = np.maximum(lo[occ], np.minimum(lo[occ] + cfg.hit_logodds * w, cfg.logodds_max * w))
        w = self._range_weight(free, cam)
        lo[free] = np.minimum(lo[free], np.maximum(lo[free] + cfg.miss_logodds * w, cfg.logodds_min * w))
        np.clip(lo, cfg.logodds_min, cfg.logodds_max, out=lo)
        self._zmin[lo <= 0] = np.inf
        self._ztop[lo <= 0] = -np.inf
        self._observed |= occ | free
        if cfg.clear_footprint:
            i0, j0 = self.to_cell(pose.x, pose.y)
            fi, fj = self._foot[0] + i0, self._foot[1] + j0
            lo[fi, fj] = cfg.logodds_min
            self._observed[fi, fj] = True
        self._update_explored(dx, dy, r, obstacle, floor | ~hit, float(cam[0]), float(cam[1]),
                              pose.yaw + view.yaw_offset, view.spec.hfov_deg)
        self._stale = True
        self.n_views += 1

    def _range_weight(self, mask: np.ndarray, cam: np.ndarray) -> np.ndarray:
        """(n,) the evidence weight (see OccupancyConfig.far_weight) of the cells of `mask`, in
        the order lo[mask] takes them, for a camera at world `cam`."""
        cfg = self.config
        i, j = np.nonzero(mask)
        x0, y0 = self.origin
        r = np.hypot(x0 + (j + 0.5) * cfg.resolution - cam[0], y0 + (i + 0.5) * cfg.resolution - cam[1])
        return np.clip(cfg.near_range / np.maximum(r, 1e-9), cfg.far_weight, 1.0)

    def _add_near_marks(self, pts_world: np.ndarray, cam: np.ndarray, pose: Pose2D) -> np.ndarray:
        """Keep this view's near marks (see near_keep): the cells with min_obstacle_points of
        `pts_world` or more, less those under the robot's footprint. bool (H, W) of the cells."""
        flat = self._flat(pts_world[:, 0], pts_world[:, 1])
        cells = (np.bincount(flat, minlength=self._logodds.size) >= self.config.min_obstacle_points).reshape(self.shape)
        ii, jj = np.nonzero(cells)
        ox, oy = self.origin
        xy = np.stack([ox + (jj + 0.5) * self.resolution, oy + (ii + 0.5) * self.resolution], axis=1)
        xy = xy[np.hypot(xy[:, 0] - pose.x, xy[:, 1] - pose.y) > self._footprint_reach]
        if len(xy):
            self._near_marks.append((float(cam[0]), float(cam[1]), xy))
        return cells

    def _forget_near_marks(self, x: float, y: float) -> None:
        """Drop the near marks made farther than near_keep from the camera at (x, y), and
        those under the robot's footprint there."""
        kept = []
        for cx, cy, xy in self._near_marks:
            if math.hypot(cx - x, cy - y) <= self.config.near_keep:
                xy = xy[np.hypot(xy[:, 0] - x, xy[:, 1] - y) > self._footprint_reach]
                if len(xy):
                    kept.append((cx, cy, xy))
        self._near_marks = kept

    @property
    def _footprint_reach(self) -> float:
        """Distance from the robot's centre within which a cell centre is under its footprint
        (robot radius + half a cell), metres."""
        return self.config.robot_radius + 0.5 * self.resolution

    def _refresh(self) -> None:
        """Derive the state and inflated layers from the log-odds and the observed mask (and
        the near marks kept, as occupied)."""
        lo = self._logodds
        self._state_arr = np.where(self._observed, (lo > 0).astype(np.int8), np.int8(UNKNOWN)).astype(np.int8)
        for _, _, xy in self._near_marks:
            self._state_arr.reshape(-1)[self._flat(xy[:, 0], xy[:, 1])] = OCCUPIED
        occ_u8 = (self._state_arr == OCCUPIED).astype(np.uint8)
        self._inflated_arr = cv2.dilate(occ_u8, self._kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
        self._stale = False

    @classmethod
    def from_layout(cls, state: np.ndarray, origin: tuple[float, float],
                    config: OccupancyConfig | None = None) -> OccupancyMap:
        """A map that starts from a known layout (a prior floor plan, or a test scene):
        `state` int8 (H, W) with -1 unknown, 0 free, 1 occupied at config.resolution, cell
        (0, 0)'s lower-left corner at world `origin` (metres). Later views update it."""
        m = cls(config)
        state = np.asarray(state, dtype=np.int8)
        if state.ndim != 2 or state.size == 0:
            raise ValueError(f"state must be a non-empty 2-D array, got shape {state.shape}")
        m._frame = GridFrame((float(origin[0]), float(origin[1])), m.config.resolution)
        m._allocate(state.shape, (0, 0))
        cfg = m.config
        m._observed = state >= 0
        m._logodds = np.where(state == OCCUPIED, cfg.logodds_max, np.where(state == 0, cfg.logodds_min, 0.0)
                              ).astype(np.float32)
        m._zmin = np.where(state == OCCUPIED, 0.0, np.inf).astype(np.float32)
        m._ztop = np.where(state == OCCUPIED, np.inf, -np.inf).astype(np.float32)
        m._refresh()
        return m

    def _flat(self, xs: np.ndarray, ys: np.ndarray, with_mask: bool = False):
        """Flat indices of the in-bounds cells containing world points (xs, ys) (and the
        in-bounds mask of the points, with_mask)."""
        x0, y0 = self.origin
        h, w = self.shape
        gj = (xs - x0) / self.resolution
        gi = (ys - y0) / self.resolution
        inb = (gi >= 0) & (gi < h) & (gj >= 0) & (gj < w)
        flat = gi[inb].astype(np.int64) * w + gj[inb].astype(np.int64)  # truncation = floor here
        return (flat, inb) if with_mask else flat

    def _obstacle_cells(self, pts_world: np.ndarray) -> np.ndarray:
        """bool (H, W) cells with obstacle evidence in this view; updates the lowest and highest
        points."""
        flat, inb = self._flat(pts_world[:, 0], pts_world[:, 1], with_mask=True)
        # in the layers' own dtype: ufunc.at casting float64 into float32 took ~50x as long
        # (1.2 ms a call); rounding first gives the same result (rounding is monotonic)
        z = pts_world[inb, 2].astype(self._zmin.dtype)
        np.minimum.at(self._zmin.reshape(-1), flat, z)
        np.maximum.at(self._ztop.reshape(-1), flat, z)
        counts = np.bincount(flat, minlength=self._logodds.size)
        return (counts >= self.config.min_obstacle_points).reshape(self.shape)

    def _carve(self, dx: np.ndarray, dy: np.ndarray, z: np.ndarray, r: np.ndarray, obstacle: np.ndarray,
               cam: np.ndarray, row: np.ndarray, col: np.ndarray, grid: tuple[int, int],
               zmin_eff: np.ndarray) -> np.ndarray:
        """bool (H, W): cells crossed by the low stretches of the rays (see module doc) where
        they pass no lower than zmin_eff - clear_tolerance.

        row, col: each ray's place in the (strided) pixel grid of shape `grid`."""
        cfg, res = self.config, self.config.resolution
        x0, y0, h0 = (float(c) for c in cam)
        zlo, zhi = -cfg.floor_tolerance, cfg.free_max_height
        t = (z - h0) / r  # height gained per metre of horizontal distance
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = (zhi - h0) / t, (zlo - h0) / t
        lo = np.where(t > 0, b, a)
        hi = np.where(t > 0, a, b)
        level = t == 0
        lo = np.where(level, 0.0 if zlo <= h0 <= zhi else np.inf, lo)
        hi = np.where(level, np.inf, hi)
        lo = np.maximum(lo, 0.0)
        hi = np.minimum(np.minimum(hi, np.where(obstacle, r - 0.5 * res, r)), cfg.max_range)
        # The ray one pixel row below runs along (nearly) the same 2-D line; where its stretch
        # contains this one's start, only the part beyond its end is new. This cuts the
        # samples several-fold; the carved set differs only in ~0.1% of cells at cell edges.
        m = hi > lo
        LO, HI = np.full(grid, np.nan), np.full(grid, np.nan)
        LO[row[m], col[m]], HI[row[m], col[m]] = lo[m], hi[m]
        blo, bhi = np.full(grid, np.nan), np.full(grid, np.nan)
        blo[:-1], bhi[:-1] = LO[1:], HI[1:]
        covered = (blo <= LO) & (LO <= bhi)
        lo = np.where(covered, bhi, LO)[row, col]
        m &= hi > lo
        if not np.any(m):
            return np.zeros(self.shape, bool)
        lo, span, ux, uy, t = lo[m], hi[m] - lo[m], dx[m] / r[m], dy[m] / r[m], t[m]
        idx, s = _stretch_samples(lo, span, 0.5 * res)
        flat, inb = self._flat(x0 + ux[idx] * s, y0 + uy[idx] * s, with_mask=True)
        height = (h0 + t[idx] * s)[inb]
        out = np.zeros(self._logodds.size, bool)
        out[flat[zmin_eff.reshape(-1)[flat] <= height + cfg.clear_tolerance]] = True
        return out.reshape(self.shape)

    def _presume_below_frame(self, dx: np.ndarray, dy: np.ndarray, z: np.ndarray, r: np.ndarray,
                             obstacle: np.ndarray, row: np.ndarray, col: np.ndarray, grid: tuple[int, int],
                             up: int, cam: np.ndarray) -> None:
        """Mark `presumed` the cells from each obstacle point of the lowest pixel row on a
        horizontal surface (a top) back towards the camera over below_frame metres, no nearer to
        it than the inflation radius + one cell (the robot's own place stays plannable).

        A top: the point `up` rows higher in the same column (about 3 deg) lies at the same
        height (within 3 cm) and farther out (by 3 cm or more). A vertical face (a wall, a
        cabinet's front) seen there rises instead, and the floor in front of it is free, so it
        is not continued. row, col: each point's place in the strided pixel grid `grid`."""
        bottom_row = grid[0] - 1
        bottom = obstacle & (row == bottom_row)
        if not np.any(bottom) or bottom_row - up < 0:
            return
        cfg, res = self.config, self.config.resolution
        zg, rg = np.full(grid, np.nan), np.full(grid, np.nan)
        zg[row, col], rg[row, col] = z, r
        c = col[bottom]
        z_up, r_up = zg[bottom_row - up, c], rg[bottom_row - up, c]
        with np.errstate(invalid="ignore"):
            top = (np.abs(z_up - z[bottom]) < 0.03) & (r_up > r[bottom] + 0.03)
        if not np.any(top):
            return
        bottom[np.flatnonzero(bottom)[~top]] = False
        r, ux, uy = r[bottom], dx[bottom] / r[bottom], dy[bottom] / r[bottom]
        lo = np.maximum(r - cfg.below_frame, cfg.inflation_radius + res)
        span = r - lo
        m = span > 0
        if not np.any(m):
            return
        lo, span, ux, uy = lo[m], span[m], ux[m], uy[m]
        idx, s = _stretch_samples(lo, span, 0.5 * res)
        flat = self._flat(float(cam[0]) + ux[idx] * s, float(cam[1]) + uy[idx] * s)
        self._presumed.reshape(-1)[flat] = True

    def _update_explored(self, dx, dy, r, obstacle, seen, cx, cy, heading, hfov_deg) -> None:
        cfg, res, n, hfov = self.config, self.config.resolution, self.config.explored_rays, math.radians(hfov_deg)
        bearing = (np.arctan2(dy, dx) - heading + math.pi) % (2 * math.pi) - math.pi
        b = np.clip(np.floor((bearing + 0.5 * hfov) / hfov * n).astype(np.int64), 0, n - 1)
        nearest_obst = np.full(n, np.inf)
        np.minimum.at(nearest_obst, b[obstacle], r[obstacle])
        farthest_seen = np.zeros(n)
        np.maximum.at(farthest_seen, b[seen], np.minimum(r[seen], cfg.max_range))
        length = np.minimum(np.where(np.isfinite(nearest_obst), nearest_obst, farthest_seen), cfg.explored_range)
        layer = np.zeros(self.shape, np.uint8)
        thick, (x0, y0) = max(1, int(round(cfg.explored_width / res))), self.origin

        def px(x: float, y: float) -> tuple[int, int]:  # cv2 fixed point, 4 fractional bits
            return (int(round(((x - x0) / res - 0.5) * 16)), int(round(((y - y0) / res - 0.5) * 16)))

        for k in range(n):
            if length[k] < res:
                continue
            ang = wrap_angle(heading - 0.5 * hfov + (k + 0.5) * hfov / n)
            ex, ey = cx + length[k] * math.cos(ang), cy + length[k] * math.sin(ang)
            cv2.line(layer, px(cx, cy), px(ex, ey), 1, thickness=thick, lineType=cv2.LINE_8, shift=4)
        self._explored |= layer.astype(bool)
