"""WMNav's two-stage action proposer: numbered candidate moves on the chosen view.

Rays: n_rays bearings spread over ray_span_factor x HFoV around the view's heading (robot
frame theta = view yaw_offset + bearing within the view); each has its free distance from
perception.navigability (0 outside the view's FoV).

Exploration stage: a ray's candidate length is length_factor x free distance, capped at
max_length; rays whose length is <= min_length are dropped, and so are those whose end point
projects outside the image or within edge_margin of its border (they could not be drawn).
A ray is *explored* when at least explored_min of the explored_cross-armed cross of cells
(8 for arm 2) around the point at explored_probe x its length are in the occupancy map's
explored layer. Selection, greedily by decreasing length: unexplored rays first, each kept
when at least min_spacing from every kept ray; then explored rays, kept only when at least
explored_spacing_factor x min_spacing from every kept ray. min_spacing follows WMNav's
"HFoV/360 rad x 0.9" read literally: the HFoV in degrees divided by 360, taken as radians,
times spacing_factor 0.9 - 0.197 rad = 11.3 deg for HFoV 79 deg. Turn-around (number 0,
theta = pi, r = 0) is offered once turn_around_cooldown steps have passed without one.

Goal stage: the same rays, kept when the free distance is > 0 and the end point is in the
image; the end point is the free distance itself (where the ray meets an obstacle: maybe the
goal object), uncapped; rays are swept left to right keeping those at least goal_spacing
(0.1 rad = 5.7 deg) from the last kept one.

Numbering: 1..n by increasing image column u (left to right).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmnav_plan.interfaces import CameraView, Pose2D
from wmnav_plan.perception.navigability import Navigability
from wmnav_plan.perception.occupancy import OccupancyMap

from .markers import MarkerStyle, turn_around_pixel


@dataclass(frozen=True)
class ProposerConfig:
    n_rays: int = 60
    """Rays per view (WMNav)."""
    ray_span_factor: float = 1.5
    """The rays spread over this many times the view's horizontal FoV (WMNav)."""
    length_factor: float = 0.66
    """Exploration candidate length = this x free distance (WMNav)."""
    max_length: float = 1.7
    """Cap on the exploration candidate length, metres (WMNav)."""
    min_length: float = 0.75
    """Exploration candidates of this length or shorter are dropped, metres (WMNav)."""
    explored_probe: float = 0.8
    """The explored test looks at this fraction of the candidate length (WMNav)."""
    explored_cross: int = 2
    """Arm of the explored test's cross, cells (2 -> 8 cells around the probe point)."""
    explored_min: int = 3
    """Explored cells of the cross that make a ray explored (WMNav: 3 of 8)."""
    spacing_factor: float = 0.9
    """Minimum spacing = this x (HFoV in degrees / 360) radians (WMNav; ~11.3 deg at 79 deg)."""
    explored_spacing_factor: float = 2.0
    """Explored rays must be this many minimum spacings from every kept ray."""
    turn_around_cooldown: int = 3
    """Steps without a turn-around before it is offered again (WMNav)."""
    goal_spacing: float = 0.1
    """Minimum spacing of goal-stage rays, radians (~5.7 deg, WMNav)."""
    edge_margin: float = 0.05
    """End points closer than this fraction of the image's smaller side to the border are
    dropped (above the marker radius, 0.04, so every circle fits)."""


@dataclass(frozen=True)
class Candidate:
    """One proposed action."""

    number: int
    """Marker number: 1..n left to right in the image; 0 = turn around."""
    r: float
    """Distance to go, metres (0 for the turn-around)."""
    theta: float
    """Bearing in the robot frame, radians CCW (0 = heading; pi for the turn-around)."""
    u: float
    """Pixel column of the marker (the end point's projection)."""
    v: float
    """Pixel row of the marker."""
    explored: bool
    """The end region is already in the explored layer."""
    free: float
    """Free distance of the ray, metres."""

    @property
    def is_turn_around(self) -> bool:
        return self.number == 0

    def endpoint(self, pose: Pose2D) -> tuple[float, float]:
        """World (x, y) of the end point with the robot at `pose`, metres."""
        a = pose.yaw + self.theta
        return pose.x + self.r * math.cos(a), pose.y + self.r * math.sin(a)


class ActionProposer:
    """Exploration and goal-stage candidates for one view (see the module doc)."""

    def __init__(self, config: ProposerConfig | None = None, style: MarkerStyle | None = None) -> None:
        self.config = config or ProposerConfig()
        c = self.config
        if c.n_rays < 1 or c.min_length < 0 or c.max_length <= 0 or c.explored_cross < 1:
            raise ValueError(f"invalid ProposerConfig: {c}")
        self.style = style or MarkerStyle()
        """Marker style (places the turn-around marker)."""

    # -- rays -----------------------------------------------------------------------------
    def ray_angles(self, nav: Navigability) -> np.ndarray:
        """(n_rays,) robot-frame bearings of a view's rays, left to right in the image
        (decreasing bearing), radians."""
        half = 0.5 * self.config.ray_span_factor * math.radians(nav.spec.hfov_deg)
        return nav.yaw_offset + np.linspace(half, -half, self.config.n_rays)

    def min_spacing(self, nav: Navigability) -> float:
        """Exploration minimum angular spacing, radians (see the module doc)."""
        return self.config.spacing_factor * nav.spec.hfov_deg / 360.0

    def turn_around_available(self, steps_since_turnaround: int) -> bool:
        return steps_since_turnaround >= self.config.turn_around_cooldown

    # -- stages ---------------------------------------------------------------------------
    def propose_exploration(self, nav: Navigability, view: CameraView, pose: Pose2D,
                            explored: OccupancyMap | None = None,
                            steps_since_turnaround: int = 0) -> list[Candidate]:
        """Exploration candidates, numbered 1..n left to right, preceded by the turn-around
        (number 0) when it is available. `explored`: the map whose explored layer marks
        explored rays (None: every ray counts as unexplored)."""
        c = self._check(nav, view)
        theta = self.ray_angles(nav)
        free = nav.free_distance(theta)
        length = np.minimum(c.length_factor * free, c.max_length)
        ok = length > c.min_length
        u, v = nav.polar_pixel(length, theta)
        ok &= nav.in_image(u, v, self._margin(nav))
        idx = np.flatnonzero(ok)
        ex = self._explored(explored, pose, length[idx], theta[idx])
        spacing = self.min_spacing(nav)
        kept: list[int] = []
        for pool, gap in ((idx[~ex], spacing), (idx[ex], c.explored_spacing_factor * spacing)):
            for k in pool[np.argsort(-length[pool], kind="stable")]:
                if all(_angle_gap(theta[k], theta[j]) >= gap - 1e-9 for j in kept):
                    kept.append(int(k))
        explored_set = set(idx[ex].tolist())
        kept.sort(key=lambda k: u[k])
        out = [Candidate(n + 1, float(length[k]), _wrap(float(theta[k])), float(u[k]), float(v[k]),
                         k in explored_set, float(free[k])) for n, k in enumerate(kept)]
        if self.turn_around_available(steps_since_turnaround):
            tu, tv = turn_around_pixel(nav.spec.height, nav.spec.width, self.style)
            out.insert(0, Candidate(0, 0.0, math.pi, tu, tv, False, 0.0))
        return out

    def propose_goal(self, nav: Navigability, view: CameraView, pose: Pose2D | None = None) -> list[Candidate]:
        """Goal-stage candidates (end point at the free distance), numbered left to right.
        The geometry is in the robot frame: `pose` is accepted for symmetry with
        propose_exploration and not used."""
        c = self._check(nav, view)
        theta = self.ray_angles(nav)
        free = nav.free_distance(theta)
        u, v = nav.polar_pixel(free, theta)
        ok = (free > 0) & nav.in_image(u, v, self._margin(nav))
        kept: list[int] = []
        for k in np.flatnonzero(ok):  # left to right
            if not kept or _angle_gap(theta[k], theta[kept[-1]]) >= c.goal_spacing - 1e-9:
                kept.append(int(k))
        kept.sort(key=lambda k: u[k])
        return [Candidate(n + 1, float(free[k]), _wrap(float(theta[k])), float(u[k]), float(v[k]), False,
                          float(free[k])) for n, k in enumerate(kept)]

    # -- helpers --------------------------------------------------------------------------
    def _check(self, nav: Navigability, view: CameraView) -> ProposerConfig:
        if nav.spec != view.spec or abs(_wrap(nav.yaw_offset - view.yaw_offset)) > 1e-6:
            raise ValueError("the navigability was not computed from this view "
                             f"(yaw_offset {nav.yaw_offset:.4f} vs {view.yaw_offset:.4f})")
        return self.config

    def _margin(self, nav: Navigability) -> float:
        return self.config.edge_margin * min(nav.spec.width, nav.spec.height)

    def _explored(self, explored: OccupancyMap | None, pose: Pose2D, length: np.ndarray,
                  theta: np.ndarray) -> np.ndarray:
        """bool per ray: the explored test (see the module doc)."""
        if explored is None or explored.explored.size == 0 or len(length) == 0:
            return np.zeros(len(length), bool)
        c = self.config
        a = pose.yaw + theta
        px = pose.x + c.explored_probe * length * np.cos(a)
        py = pose.y + c.explored_probe * length * np.sin(a)
        i, j = explored.cells(px, py)
        arm = np.arange(1, c.explored_cross + 1)
        di = np.concatenate([arm, -arm, np.zeros(2 * len(arm), np.int64)])
        dj = np.concatenate([np.zeros(2 * len(arm), np.int64), arm, -arm])
        ii, jj = i[:, None] + di[None], j[:, None] + dj[None]
        h, w = explored.shape
        inb = (ii >= 0) & (ii < h) & (jj >= 0) & (jj < w)
        layer = explored.explored
        hits = np.zeros(ii.shape, bool)
        hits[inb] = layer[ii[inb], jj[inb]]
        return hits.sum(axis=1) >= c.explored_min


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _angle_gap(a: float, b: float) -> float:
    return abs(_wrap(a - b))
