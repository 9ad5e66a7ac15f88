"""Depth image -> 3-D points in the robot and world frames (pinhole model, vectorised).

Camera model (interfaces.CameraSpec): square pixels, fx = fy = (W/2) / tan(HFoV/2), pixel
centres at integer (u, v), principal point at ((W-1)/2, (H-1)/2). The optical centre is
taken to be above the robot's base centre at `height_m`, its axis pitched by `pitch_deg`
(negative looks down) and turned by the view's `yaw_offset` from the robot heading. Depth is
z-depth along the optical axis, so the point of pixel (u, v) at depth d is
d * ((u - cx)/fx, (v - cy)/fy, 1) in the optical frame (x right, y down, z forward).

Clip limits (Habitat convention: readings are clamped, not zeroed): depth >= max_depth - eps
means no surface within range (a "far" ray: kept, placed at max_depth, for free space only);
depth <= min_depth + eps means something too close to measure: dropped, or with `keep_near`
kept as a hit at min_depth (flagged `near`: the surface is on that ray no farther than that
point; a 0, which some drivers send for "no reading", is still dropped); non-finite depth
is dropped, except +inf which counts as far.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from wmnav_plan.interfaces import CameraSpec, CameraView, Pose2D


@dataclass(frozen=True)
class DepthPoints:
    """Unprojected pixels of one view (only pixels that are a hit or a far ray)."""

    robot: np.ndarray
    """float (N, 3) points in the robot frame at capture (x forward, y left, z up), metres."""
    world: np.ndarray | None
    """float (N, 3) the same points in the world frame, metres; None without a pose."""
    hit: np.ndarray
    """bool (N,): a surface within the depth range; False = far ray (point at max_depth)."""
    u: np.ndarray
    """int (N,) pixel column of each point."""
    v: np.ndarray
    """int (N,) pixel row of each point."""
    camera_robot: np.ndarray
    """float (3,) optical centre in the robot frame, metres."""
    camera_world: np.ndarray | None
    """float (3,) optical centre in the world frame, metres; None without a pose."""
    near: np.ndarray
    """bool (N,): a reading clamped at min_depth (kept only with keep_near; also a hit)."""


def camera_rotation(spec: CameraSpec, yaw_offset: float) -> np.ndarray:
    """(3, 3) rotation taking optical-frame vectors (x right, y down, z forward) to the robot
    frame, for a camera pitched by spec.pitch_deg and turned by yaw_offset (radians)."""
    # optical -> level camera body (forward, left, up)
    to_body = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    p = math.radians(spec.pitch_deg)
    # Rotation about the left axis; a negative pitch turns forward towards down.
    pitch = np.array([[math.cos(p), 0.0, -math.sin(p)], [0.0, 1.0, 0.0], [math.sin(p), 0.0, math.cos(p)]])
    c, s = math.cos(yaw_offset), math.sin(yaw_offset)
    yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return yaw @ pitch @ to_body


@lru_cache(maxsize=16)
def pixel_rays(spec: CameraSpec, stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel grid sampled every `stride` pixels: (u, v, rays), rays (N, 3) in the optical
    frame scaled to unit z-depth. Arrays are cached and read-only."""
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    us = np.arange(0, spec.width, stride)
    vs = np.arange(0, spec.height, stride)
    uu, vv = np.meshgrid(us, vs)
    u, v = uu.ravel(), vv.ravel()
    f = spec.fx
    rays = np.stack([(u - spec.cx) / f, (v - spec.cy) / f, np.ones(u.shape)], axis=1)
    for a in (u, v, rays):
        a.setflags(write=False)
    return u, v, rays


@lru_cache(maxsize=64)
def _robot_rays(spec: CameraSpec, stride: int, yaw_offset: float) -> np.ndarray:
    """Pixel rays (N, 3) per unit z-depth rotated into the robot frame (cached, read-only)."""
    rot = camera_rotation(spec, yaw_offset)
    rays = pixel_rays(spec, stride)[2]
    out = rays[:, :1] * rot[:, 0] + rays[:, 1:2] * rot[:, 1] + rot[:, 2]  # = rays @ rot.T (z = 1)
    out.setflags(write=False)
    return out


def camera_position_world(spec: CameraSpec, pose: Pose2D) -> np.ndarray:
    """(3,) optical centre in the world frame, metres (camera above the base centre)."""
    return np.array([pose.x, pose.y, spec.height_m])


def unproject(view: CameraView, pose: Pose2D | None = None, stride: int = 1,
              eps: float = 1e-3, keep_near: bool = False) -> DepthPoints:
    """Unproject a view's depth into robot-frame (and, given the robot pose at capture,
    world-frame) points; see the module docstring for the clip-limit handling.

    stride: use every stride-th pixel in u and v. eps: tolerance at the clip limits, metres.
    keep_near: keep readings clamped at min_depth, as hits at min_depth flagged `near`."""
    spec = view.spec
    depth = np.asarray(view.depth)
    if depth.shape != (spec.height, spec.width):
        raise ValueError(f"depth shape {depth.shape} does not match the camera spec "
                         f"({spec.height}, {spec.width})")
    u, v, _ = pixel_rays(spec, stride)
    d = depth[::stride, ::stride].ravel().astype(np.float64)
    far = (d >= spec.max_depth - eps) | (d == np.inf)
    hit = np.isfinite(d) & (d > spec.min_depth + eps) & ~far
    near = np.isfinite(d) & (d > 0.0) & (d <= spec.min_depth + eps) if keep_near else np.zeros(d.shape, bool)
    hit |= near
    keep = np.flatnonzero(hit | far)  # integer gathers: much faster than boolean on (N, 3)
    d = np.where(far, spec.max_depth, np.where(near, spec.min_depth, d))[keep]
    cam_r = np.array([0.0, 0.0, spec.height_m])
    pts_r = np.take(_robot_rays(spec, stride, float(view.yaw_offset)), keep, axis=0) * d[:, None] + cam_r
    pts_w = cam_w = None
    if pose is not None:
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        pts_w = np.empty_like(pts_r)
        pts_w[:, 0] = pose.x + c * pts_r[:, 0] - s * pts_r[:, 1]
        pts_w[:, 1] = pose.y + s * pts_r[:, 0] + c * pts_r[:, 1]
        pts_w[:, 2] = pts_r[:, 2]
        cam_w = camera_position_world(spec, pose)
    return DepthPoints(robot=pts_r, world=pts_w, hit=hit[keep], u=u[keep], v=v[keep],
                       camera_robot=cam_r, camera_world=cam_w, near=near[keep])


def join_neighbours(points: np.ndarray, u: np.ndarray, v: np.ndarray, stride: int, max_gap: float,
                    step: float) -> np.ndarray:
    """Extra points along the segments joining image-neighbour pixels (one sampled pixel apart
    in u or v) whose 3-D points are within max_gap metres: fills surfaces seen at a grazing
    angle (a table top from just above it), whose pixel rows land far apart.

    points: (N, 3) points (any frame) of pixels (u, v) sampled every `stride` pixels.
    step: spacing of the new points along each segment (in x-y), metres. Returns (M, 3)
    points strictly between the joined pairs."""
    if len(points) == 0:
        return np.zeros((0, 3))
    row, col = v // stride, u // stride
    grid = np.full((int(row.max()) + 1, int(col.max()) + 1, 3), np.nan)  # the point per pixel, NaN = none
    grid[row, col] = points
    out = []
    for pa, pb in ((grid[:-1], grid[1:]), (grid[:, :-1], grid[:, 1:])):  # neighbours in v, then in u
        d = pb - pa
        with np.errstate(invalid="ignore"):
            near = np.sqrt((d * d).sum(axis=-1)) <= max_gap  # False where a pixel has no point (NaN)
            n = np.ceil(np.hypot(d[..., 0], d[..., 1]) / step)  # n - 1 inner points
            m = near & (n > 1)
        if not m.any():
            continue
        a, d, n = pa[m], d[m], n[m].astype(np.int64)
        idx = np.repeat(np.arange(len(n)), n - 1)
        k = np.arange(len(idx)) - np.repeat(np.cumsum(n - 1) - (n - 1), n - 1) + 1
        f = (k / n[idx])[:, None]
        out.append(a[idx] + f * d[idx])
    return np.concatenate(out) if out else np.zeros((0, 3))
