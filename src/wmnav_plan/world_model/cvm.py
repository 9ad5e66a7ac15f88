"""WMNav's curiosity value map (CVM): a top-down memory of how promising each place looked.

Every cell starts at `initial_value` (10: nothing ruled out). Each step the six panorama
directions get a VLM score (0-10) and each direction's *navigable area* is drawn into the
map: `rays_per_view` rays spread over ray_span_factor x HFoV around the view's heading, each
a ray_width wide line from the robot out to min(its free distance, effective_range) (free
distances from perception.navigability; rays outside the view's FoV have none and draw
nothing).

Fusion, following the paper ("regions visited and found without the goal get 0, regions
where the goal is directly visible get 10", the rest fused by min(old, new)):
- each covered cell takes the score of ONE direction: the covering direction whose heading is
  nearest to the cell's bearing from the robot. (Deviation from WMNav's code, which gives the
  overlap of two neighbouring directions their mean: there a 10 between two 0s reads back
  6.4, and a direction showing the goal loses to one showing open floor.)
- a direction where the goal is visible (score `goal_score`, or flagged explicitly) SETS its
  cells to goal_score: that evidence is not erased by earlier lower scores (min-fusion alone
  could never raise a cell, so a place once scored low and later showing the goal would
  never win);
- every other cell: min(old, new) - a low score sticks. A 0 comes from the predictor: a
  direction with no way on, or whose visible room is seen whole and holds no goal;
- `mark_visited` sets the cells along the path the robot drove (within visited_radius) to
  0: regions visited and found without the goal (a way back reads low, so the agent does
  not turn back and forth between two places that both scored well from afar).
Read-back: the mean CVM value over each direction's own part of its area (the same split,
from the current pose; the paper reads back the whole area, whose overlap with the
neighbours would again average a goal with empty floor); an empty area reads 0 (no way on). `reset_disc` puts a located goal's surroundings
back to initial_value.

Grid convention (as perception.occupancy and wmnav_sim.house.navgrid): cell (i, j), row i
along +y and column j along +x, centre at origin + ((j + 0.5) res, (i + 0.5) res), world
frame, metres. The grid is extent x extent metres centred on the first position it sees (or
an explicit centre); areas beyond it are cut off.

Resolution: WMNav uses 1 cm cells; the default here is 5 cm. A 50 x 50 m map at 1 cm holds
25 M cells (100 MB as float32) and each update touches a ~6.4 x 6.4 m window (0.4 M cells x 6
masks); at 5 cm that is 1 M cells (4 MB) and 17 k cells per mask, while the 0.4 m ray width
is still 8 cells and the scored areas are metres across.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from wmnav_plan.grid import GridFrame, Gridded
from wmnav_plan.interfaces import Pose2D, wrap_angle
from wmnav_plan.perception.navigability import Navigability

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CVMConfig:
    resolution: float = 0.05
    """Cell side, metres (WMNav: 0.01; see the module doc for why coarser)."""
    extent: float = 50.0
    """Side of the square map, centred on the first position, metres."""
    initial_value: float = 10.0
    """Value of unseen cells and of reset discs (the top of the 0-10 score scale)."""
    rays_per_view: int = 120
    """Rays per direction."""
    ray_span_factor: float = 1.5
    """The rays spread over this many times the view's horizontal FoV."""
    ray_width: float = 0.4
    """Width of each ray's line, metres."""
    effective_range: float = 3.0
    """Rays stop at min(free distance, this), metres."""
    goal_reset_radius: float = 1.0
    """Default radius of reset_disc (around a located goal), metres."""
    visited_radius: float = 0.75
    """Cells within this distance of the driven path are "visited" and set to 0, metres."""
    goal_score: float = 10.0
    """The score that means "the goal is visible this way": its area is set to this value
    whatever it held before (paper: regions where the goal is directly visible get 10)."""


@dataclass(frozen=True)
class DirectionAreas:
    """The navigable area of each direction of one panorama, on a window of the CVM grid."""

    window: tuple[int, int, int, int]
    """(i0, i1, j0, j1): grid rows i0..i1-1 and columns j0..j1-1 (inside the grid)."""
    masks: np.ndarray
    """bool (K, i1 - i0, j1 - j0): cells covered by each direction's rays."""
    yaws: np.ndarray
    """(K,) world heading of each direction, radians (the view heading; for explicit rays
    their circular mean)."""
    position: tuple[float, float]
    """World (x, y) the rays start from, metres."""

    @property
    def nonempty(self) -> np.ndarray:
        """bool (K,): directions with any navigable cell."""
        return self.masks.reshape(len(self.masks), -1).any(axis=1)


@dataclass(frozen=True)
class CVMSnapshot:
    """A copy of the map at one time, for logging and plots."""

    origin: tuple[float, float]
    """World (x, y) of the grid's lower-left corner, metres."""
    resolution: float
    """Cell side, metres."""
    values: np.ndarray
    """float32 (N, N) curiosity values."""


class CuriosityValueMap(Gridded):
    """The CVM (see the module doc)."""

    _no_frame_yet = "update it (or give a centre) first"

    def __init__(self, config: CVMConfig | None = None, centre: tuple[float, float] | None = None) -> None:
        self.config = config or CVMConfig()
        cfg = self.config
        if cfg.resolution <= 0 or cfg.extent < cfg.resolution or cfg.rays_per_view < 1 or cfg.ray_width <= 0:
            raise ValueError(f"invalid CVMConfig: {cfg}")
        self._n = int(math.ceil(cfg.extent / cfg.resolution))
        self._frame: GridFrame | None = None
        self._values = np.zeros((0, 0), np.float32)
        if centre is not None:
            self._allocate(centre)

    # -- geometry -------------------------------------------------------------------------
    @property
    def resolution(self) -> float:
        return self.config.resolution

    @property
    def array(self) -> np.ndarray:
        """float32 (N, N) values (live array, do not modify)."""
        return self._values

    @property
    def shape(self) -> tuple[int, int]:
        return self._values.shape  # type: ignore[return-value]

    def value_at(self, x: float, y: float) -> float:
        """Value of the cell containing world (x, y); initial_value off the map."""
        i, j = self.to_cell(x, y)
        if 0 <= i < self._n and 0 <= j < self._n:
            return float(self._values[i, j])
        return self.config.initial_value

    def _allocate(self, centre: tuple[float, float]) -> None:
        half = 0.5 * self._n * self.resolution
        self._frame = GridFrame((float(centre[0]) - half, float(centre[1]) - half), self.resolution)
        self._values = np.full((self._n, self._n), self.config.initial_value, np.float32)

    # -- areas ----------------------------------------------------------------------------
    def ray_angles(self, nav: Navigability) -> np.ndarray:
        """(rays_per_view,) robot-frame bearings of a view's rays, radians."""
        half = 0.5 * self.config.ray_span_factor * math.radians(nav.spec.hfov_deg)
        return nav.yaw_offset + np.linspace(-half, half, self.config.rays_per_view)

    def areas(self, navs: Sequence[Navigability], pose: Pose2D) -> DirectionAreas:
        """Each view's navigable area with the robot at `pose` (world; views in the robot
        frame at that pose)."""
        rays = []
        for nav in navs:
            theta = self.ray_angles(nav)
            rays.append((pose.yaw + theta, nav.free_distance(theta)))
        areas = self.areas_from_rays((pose.x, pose.y), rays)
        return DirectionAreas(areas.window, areas.masks,
                              np.array([wrap_angle(pose.yaw + nav.yaw_offset) for nav in navs], float), areas.position)

    def areas_from_rays(self, position: tuple[float, float],
                        rays: Sequence[tuple[np.ndarray, np.ndarray]]) -> DirectionAreas:
        """Areas from explicit rays: per direction (world bearings (rad), lengths (m)); each
        ray is drawn ray_width wide from `position` out to min(length, effective_range);
        rays of length <= 0 draw nothing."""
        cfg, res = self.config, self.resolution
        if self._frame is None:
            self._allocate(position)
        x0, y0 = self.origin
        px, py = float(position[0]), float(position[1])
        ci, cj = self.to_cell(px, py)
        half = int(math.ceil((cfg.effective_range + 0.5 * cfg.ray_width) / res)) + 2
        wi0, wj0, side = ci - half, cj - half, 2 * half + 1
        thick = max(1, int(round(cfg.ray_width / res)))

        def fixed(x: float, y: float) -> tuple[int, int]:  # canvas pixel, cv2 fixed point (4 bits)
            return (int(round(((x - x0) / res - 0.5 - wj0) * 16)), int(round(((y - y0) / res - 0.5 - wi0) * 16)))

        start = fixed(px, py)
        canvases = np.zeros((len(rays), side, side), np.uint8)
        for k, (angles, lengths) in enumerate(rays):
            angles, lengths = np.asarray(angles, float), np.asarray(lengths, float)
            if angles.shape != lengths.shape:
                raise ValueError(f"direction {k}: {angles.shape} angles but {lengths.shape} lengths")
            lengths = np.minimum(lengths, cfg.effective_range)
            canvas = canvases[k]
            for a, ln in zip(angles[lengths > 0], lengths[lengths > 0]):
                cv2.line(canvas, start, fixed(px + ln * math.cos(a), py + ln * math.sin(a)), 1,
                         thickness=thick, lineType=cv2.LINE_8, shift=4)
        i0, i1 = max(wi0, 0), min(wi0 + side, self._n)
        j0, j1 = max(wj0, 0), min(wj0 + side, self._n)
        if i1 <= i0 or j1 <= j0:
            log.warning("CVM: position (%.2f, %.2f) is off the %.0f m map; nothing drawn", px, py, cfg.extent)
            i1, j1 = i0, j0
        masks = canvases[:, i0 - wi0:i1 - wi0, j0 - wj0:j1 - wj0].astype(bool)
        yaws = np.array([math.atan2(np.sin(a).mean(), np.cos(a).mean()) if np.size(a) else 0.0
                         for a in (np.asarray(a, float) for a, _ in rays)])  # circular mean
        return DirectionAreas((i0, i1, j0, j1), masks, yaws, (px, py))

    # -- memory ---------------------------------------------------------------------------
    def update(self, areas: DirectionAreas, scores: Sequence[float],
               goal_visible: Sequence[bool] | None = None) -> None:
        """Fuse one panorama's scores (one per direction of `areas`, 0-10) into the map (see
        the module doc). `goal_visible`: per direction, the goal is seen that way (default:
        the score is goal_score)."""
        s = np.asarray(scores, np.float32)
        if s.shape != (len(areas.masks),):
            raise ValueError(f"{len(areas.masks)} directions but {s.shape} scores")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"scores must be finite, got {list(scores)}")
        goal = (s >= self.config.goal_score) if goal_visible is None else np.asarray(goal_visible, bool)
        if goal.shape != s.shape:
            raise ValueError(f"{len(s)} scores but {goal.shape} goal flags")
        i0, i1, j0, j1 = areas.window
        if i1 <= i0 or j1 <= j0:
            return
        owner = self.owners(areas)
        seen = owner >= 0
        new = s[np.maximum(owner, 0)]
        win = self._values[i0:i1, j0:j1]
        raise_to_goal = seen & goal[np.maximum(owner, 0)]
        lower = seen & ~raise_to_goal
        win[lower] = np.minimum(win[lower], new[lower])
        win[raise_to_goal] = self.config.goal_score

    def owners(self, areas: DirectionAreas) -> np.ndarray:
        """int (window): per cell of the areas' window, the index of the covering direction
        whose heading is nearest to the cell's bearing from `areas.position`; -1 where no
        direction covers the cell."""
        i0, i1, j0, j1 = areas.window
        x0, y0 = self.origin
        res = self.resolution
        cy = y0 + (np.arange(i0, i1) + 0.5) * res - areas.position[1]
        cx = x0 + (np.arange(j0, j1) + 0.5) * res - areas.position[0]
        bearing = np.arctan2(cy[:, None], cx[None, :])
        gap = np.abs((bearing[None] - areas.yaws[:, None, None] + np.pi) % (2 * np.pi) - np.pi)
        gap = np.where(areas.masks, gap, np.inf)
        owner = np.argmin(gap, axis=0)
        return np.where(areas.masks.any(axis=0), owner, -1)

    def read(self, areas: DirectionAreas, seen: np.ndarray | None = None) -> list[float]:
        """Mean value over each direction's own cells (those it covers nearest to its heading,
        as `owners`; its whole area when it owns none); 0 for an empty area (no way on).
        `seen`: bool over areas.window, cells looked at from close by (beyond the paper):
        they read 0 unless they hold goal_score (the goal was seen there)."""
        i0, i1, j0, j1 = areas.window
        win = self._values[i0:i1, j0:j1]
        if not win.size:
            return [0.0] * len(areas.masks)
        if seen is not None:
            if seen.shape != win.shape:
                raise ValueError(f"seen has shape {seen.shape}, the window {win.shape}")
            win = np.where(seen & (win < self.config.goal_score), np.float32(0.0), win)
        owner = self.owners(areas)
        out = []
        for k, m in enumerate(areas.masks):
            own = m & (owner == k)
            sel = own if own.any() else m
            out.append(float(win[sel].mean()) if sel.any() else 0.0)
        return out

    def best_direction(self, areas: DirectionAreas) -> int:
        """Index of the direction with the highest read-back value among those with a
        navigable area (ties: the first). Raises ValueError when no direction has one."""
        values = np.asarray(self.read(areas))
        ok = areas.nonempty
        if not ok.any():
            raise ValueError("no direction has a navigable area (every view is blocked)")
        return int(np.argmax(np.where(ok, values, -np.inf)))

    def mark_visited(self, points: np.ndarray | Sequence[tuple[float, float]], radius: float | None = None) -> None:
        """Set the cells within `radius` (default visited_radius) of the polyline through
        world `points` (N, 2) to 0 (min-fused): visited and found without the goal."""
        pts = np.asarray(points, float).reshape(-1, 2)
        if self._frame is None or len(pts) == 0:
            return
        r = self.config.visited_radius if radius is None else float(radius)
        res, (x0, y0) = self.resolution, self.origin
        canvas_lo = np.floor((pts.min(axis=0) - r - (x0, y0)) / res).astype(int) - 1
        canvas_hi = np.ceil((pts.max(axis=0) + r - (x0, y0)) / res).astype(int) + 2
        j0, i0 = np.maximum(canvas_lo, 0)
        j1, i1 = np.minimum(canvas_hi, self._n)
        if i1 <= i0 or j1 <= j0:
            return
        mask = np.zeros((i1 - i0, j1 - j0), np.uint8)
        px = np.round(((pts[:, 0] - x0) / res - 0.5 - j0) * 16).astype(np.int64)
        py = np.round(((pts[:, 1] - y0) / res - 0.5 - i0) * 16).astype(np.int64)
        thick = max(1, int(round(2 * r / res)))
        if len(pts) == 1:
            cv2.circle(mask, (int(px[0]), int(py[0])), int(round(r / res * 16)), 1, -1, cv2.LINE_8, shift=4)
        else:
            cv2.polylines(mask, [np.stack([px, py], axis=1).astype(np.int32)], False, 1, thick, cv2.LINE_8, shift=4)
        win = self._values[i0:i1, j0:j1]
        win[mask.astype(bool)] = 0.0

    def reset_disc(self, x: float, y: float, radius: float | None = None) -> None:
        """Set cells whose centres are within `radius` (default goal_reset_radius) metres of
        world (x, y) back to initial_value (a located goal)."""
        r = self.config.goal_reset_radius if radius is None else float(radius)
        if self._frame is None or r < 0:
            return
        res, (x0, y0) = self.resolution, self.origin
        i0, i1 = max(int(math.floor((y - r - y0) / res)), 0), min(int(math.ceil((y + r - y0) / res)) + 1, self._n)
        j0, j1 = max(int(math.floor((x - r - x0) / res)), 0), min(int(math.ceil((x + r - x0) / res)) + 1, self._n)
        if i1 <= i0 or j1 <= j0:
            return
        cy = y0 + (np.arange(i0, i1) + 0.5) * res
        cx = x0 + (np.arange(j0, j1) + 0.5) * res
        disc = (cy[:, None] - y) ** 2 + (cx[None, :] - x) ** 2 <= r * r
        self._values[i0:i1, j0:j1][disc] = self.config.initial_value

    def snapshot(self) -> CVMSnapshot:
        return CVMSnapshot(self.origin, self.resolution, self._values.copy())
