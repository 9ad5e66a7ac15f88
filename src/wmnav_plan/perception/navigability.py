"""Navigability of one depth view (VLMnav's rule): floor and obstacle pixels, and the free
distance along the floor in any bearing the view covers.

Geometry (perception.depth's pinhole model): the optical centre is above the robot's base
centre, so every pixel's ray projects onto the floor as a half-line from the camera's ground
point (the robot-frame origin) at a bearing that does not depend on the depth. A pixel is
- floor: its point's height |z| <= floor_tolerance (VLMnav: 0.2 m);
- obstacle: a surface with floor_tolerance < z <= the camera's height + obstacle_margin (a
  margin; higher points, e.g. a ceiling, block nothing), or with z < -floor_tolerance (a drop,
  when mark_drops; placed where its ray crosses the floor plane), or a reading at the near
  clip (something closer than min_depth, when near_is_obstacle);
- neither: a far ray (depth clipped at max_depth = no surface within range) that has not
  gone below the floor, or an invalid reading. Far rays are free space, never obstacles, and
  never floor either: the floor they would meet is beyond the range.

The view's horizontal field of view is split into bearing bins of bin_deg. A bin's free
distance is the horizontal distance to its nearest obstacle point, or, before any obstacle,
to its farthest floor point (the end of the observed floor): VLMnav's "floor distance to the
first non-floor run". A bin with no floor point has free distance 0 (nothing seen to stand
on). Bearings outside the horizontal FoV have free distance 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from wmnav_plan.interfaces import CameraSpec, CameraView
from wmnav_plan.perception.depth import camera_rotation, pixel_rays


@dataclass(frozen=True)
class NavigabilityConfig:
    floor_tolerance: float = 0.2
    """Points with |height| <= this are floor, metres (VLMnav: 0.2)."""
    obstacle_margin: float = 0.1
    """Points up to this far above the camera's optical centre (CameraSpec.height_m, the
    robot's height) block the robot, metres; higher ones (a ceiling) block nothing."""
    mark_drops: bool = True
    """Points below -floor_tolerance (a hole, stairs down) are obstacles."""
    near_is_obstacle: bool = True
    """Readings at the near clip (closer than min_depth) are obstacles at min_depth."""
    bin_deg: float = 0.5
    """Width of the bearing bins the free distance is resolved in, degrees; widened to 1.5
    pixel columns (at the image centre, per stride) on low-resolution images, so that every
    image row has a pixel in every bin."""
    stride: int = 1
    """Use every stride-th pixel in u and v (masks are then on the strided grid)."""
    depth_eps: float = 1e-3
    """Tolerance at the depth clip limits, metres."""


@dataclass(frozen=True)
class _Geometry:
    """Per-(spec, stride, bin) constants: per-pixel ray terms and the bin partition."""

    rz: np.ndarray
    """(N,) height gained per metre of z-depth (robot frame, yaw independent)."""
    rh: np.ndarray
    """(N,) horizontal distance per metre of z-depth."""
    order: np.ndarray
    """Indices of the pixels inside the horizontal FoV, sorted by bin."""
    starts: np.ndarray
    """Start of each non-empty bin in `order` (for reduceat)."""
    filled: np.ndarray
    """Bin index of each entry of `starts`."""
    nearest: np.ndarray
    """(n_bins,) for each bin, the nearest non-empty bin (empty bins borrow its value)."""


@lru_cache(maxsize=16)
def _geometry(spec: CameraSpec, stride: int, bin_deg: float) -> _Geometry:
    rays = pixel_rays(spec, stride)[2]
    r = rays @ camera_rotation(spec, 0.0).T  # robot frame, view facing +x, per unit z-depth
    rz = r[:, 2].astype(np.float32)
    rh = np.hypot(r[:, 0], r[:, 1]).astype(np.float32)
    rel = np.arctan2(r[:, 1], r[:, 0])
    half, nb = 0.5 * math.radians(spec.hfov_deg), _n_bins(spec, stride, bin_deg)
    inside = np.flatnonzero(np.abs(rel) <= half)
    b = np.clip(((rel[inside] + half) / (2 * half) * nb).astype(np.int64), 0, nb - 1)
    srt = np.argsort(b, kind="stable")
    order, bs = inside[srt], b[srt]
    starts = np.flatnonzero(np.r_[True, bs[1:] != bs[:-1]]) if len(bs) else np.zeros(0, np.int64)
    filled = bs[starts]
    if len(filled) == 0:
        raise ValueError(f"no pixel inside the horizontal field of view of {spec}")
    pos = np.clip(np.searchsorted(filled, np.arange(nb)), 0, len(filled) - 1)
    lower = np.clip(pos - 1, 0, len(filled) - 1)
    pick_lower = np.abs(filled[lower] - np.arange(nb)) < np.abs(filled[pos] - np.arange(nb))
    nearest = np.where(pick_lower, lower, pos)
    for a in (rz, rh, order, starts, filled, nearest):
        a.setflags(write=False)
    return _Geometry(rz, rh, order, starts, filled, nearest)


def _n_bins(spec: CameraSpec, stride: int, bin_deg: float) -> int:
    width = max(bin_deg, 1.5 * math.degrees(stride / spec.fx))
    return max(1, int(math.ceil(spec.hfov_deg / width)))


def ground_pixel(spec: CameraSpec, yaw_offset: float, x: np.ndarray | float,
                 y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Pixel (u, v) of robot-frame floor points (x, y, 0) in a view turned by yaw_offset:
    the inverse of depth.unproject at z = 0. Points behind the camera give NaN."""
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    rot = camera_rotation(spec, yaw_offset)
    p = np.stack([x, y, np.full(x.shape, -spec.height_m)], axis=-1) @ rot  # optical = rot.T @ p
    with np.errstate(divide="ignore", invalid="ignore"):
        front = p[..., 2] > 1e-9
        u = np.where(front, spec.cx + spec.fx * p[..., 0] / p[..., 2], np.nan)
        v = np.where(front, spec.cy + spec.fx * p[..., 1] / p[..., 2], np.nan)
    return u, v


def in_image(spec: CameraSpec, u: np.ndarray | float, v: np.ndarray | float,
             margin: float = 0.0) -> np.ndarray:
    """bool: pixel (u, v) at least `margin` pixels inside the image border (NaN -> False)."""
    u, v = np.asarray(u, float), np.asarray(v, float)
    with np.errstate(invalid="ignore"):
        return ((u >= margin) & (u <= spec.width - 1 - margin)
                & (v >= margin) & (v <= spec.height - 1 - margin))


@dataclass(frozen=True)
class Navigability:
    """What one view says about where the robot can drive (robot frame at capture)."""

    spec: CameraSpec
    """The view's camera."""
    yaw_offset: float
    """The view's heading from the robot heading, radians CCW."""
    stride: int
    """Pixel stride of the masks."""
    floor: np.ndarray
    """bool (ceil(H/stride), ceil(W/stride)): floor pixels."""
    obstacle: np.ndarray
    """bool, same shape: obstacle pixels (see the module doc)."""
    bin_bearings: np.ndarray
    """(B,) centre bearing of each bin in the robot frame, radians CCW (0 = heading)."""
    bin_obstacle: np.ndarray
    """(B,) horizontal distance to the nearest obstacle point per bin, metres (inf: none)."""
    bin_floor: np.ndarray
    """(B,) horizontal distance to the farthest floor point per bin, metres (0: none)."""
    bin_free: np.ndarray
    """(B,) free distance per bin, metres: min(bin_obstacle, bin_floor)."""

    @property
    def half_fov(self) -> float:
        """Half the horizontal field of view, radians."""
        return 0.5 * math.radians(self.spec.hfov_deg)

    def relative(self, angles: np.ndarray | float) -> np.ndarray:
        """Robot-frame bearings -> bearings from the view's optical axis, wrapped, radians."""
        a = np.asarray(angles, float) - self.yaw_offset
        return (a + math.pi) % (2 * math.pi) - math.pi

    def free_distance(self, angles: np.ndarray | float) -> np.ndarray:
        """Free floor distance from the camera's ground point along robot-frame bearings
        `angles` (radians CCW, 0 = robot heading), metres; 0 outside the horizontal FoV."""
        rel, half = self.relative(angles), self.half_fov
        nb = len(self.bin_free)
        idx = np.clip(np.floor((rel + half) / (2 * half) * nb).astype(np.int64), 0, nb - 1)
        return np.where(np.abs(rel) <= half, self.bin_free[idx], 0.0)

    def ground_pixel(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Pixel (u, v) of robot-frame floor points (see the module function)."""
        return ground_pixel(self.spec, self.yaw_offset, x, y)

    def polar_pixel(self, r: np.ndarray | float, theta: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Pixel (u, v) of the floor point at distance r (m) and robot-frame bearing theta."""
        r, theta = np.asarray(r, float), np.asarray(theta, float)
        return self.ground_pixel(r * np.cos(theta), r * np.sin(theta))

    def in_image(self, u: np.ndarray | float, v: np.ndarray | float, margin: float = 0.0) -> np.ndarray:
        """bool: pixel at least `margin` pixels inside the image border."""
        return in_image(self.spec, u, v, margin)


def compute_navigability(view: CameraView, config: NavigabilityConfig | None = None) -> Navigability:
    """Classify a view's pixels and resolve its free distance per bearing bin."""
    cfg = config or NavigabilityConfig()
    if cfg.stride < 1 or cfg.bin_deg <= 0 or cfg.floor_tolerance < 0:
        raise ValueError(f"invalid NavigabilityConfig: {cfg}")
    spec, s = view.spec, cfg.stride
    depth = np.asarray(view.depth)
    if depth.shape != (spec.height, spec.width):
        raise ValueError(f"depth shape {depth.shape} does not match the camera spec ({spec.height}, {spec.width})")
    g = _geometry(spec, s, float(cfg.bin_deg))
    sub = depth[::s, ::s]
    d = sub.ravel().astype(np.float32)
    with np.errstate(invalid="ignore"):
        far = d >= spec.max_depth - cfg.depth_eps  # includes +inf
        near = d <= spec.min_depth + cfg.depth_eps
    hit = np.isfinite(d) & ~far & ~near
    dd = np.where(far, np.float32(spec.max_depth), np.where(near, np.float32(spec.min_depth), d))
    z = spec.height_m + dd * g.rz
    r = dd * g.rh
    tol = cfg.floor_tolerance
    floor = hit & (np.abs(z) <= tol)
    obstacle = hit & (z > tol) & (z <= spec.height_m + cfg.obstacle_margin)
    if cfg.mark_drops:
        drop = (hit | far) & (z < -tol)
        obstacle |= drop
        # A drop is where its ray crosses the floor plane, not where it ends below it.
        with np.errstate(divide="ignore"):
            r = np.where(drop, spec.height_m * g.rh / np.maximum(-g.rz, 1e-9), r)
    if cfg.near_is_obstacle:
        obstacle |= near

    nb = _n_bins(spec, s, cfg.bin_deg)
    ro = np.where(obstacle, r, np.float32(np.inf))[g.order]
    rf = np.where(floor, r, np.float32(0.0))[g.order]
    obst_f = np.minimum.reduceat(ro, g.starts)
    floor_f = np.maximum.reduceat(rf, g.starts)
    bin_obstacle = obst_f[g.nearest].astype(float)
    bin_floor = floor_f[g.nearest].astype(float)
    half = 0.5 * math.radians(spec.hfov_deg)
    bearings = view.yaw_offset - half + (np.arange(nb) + 0.5) * (2 * half / nb)
    bearings = (bearings + math.pi) % (2 * math.pi) - math.pi
    return Navigability(spec=spec, yaw_offset=float(view.yaw_offset), stride=s,
                        floor=floor.reshape(sub.shape), obstacle=obstacle.reshape(sub.shape),
                        bin_bearings=bearings, bin_obstacle=bin_obstacle, bin_floor=bin_floor,
                        bin_free=np.minimum(bin_obstacle, bin_floor))
