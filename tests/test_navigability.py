"""Navigability on analytically ray-cast depth images (floor plane, walls, boxes, holes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmnav_plan.interfaces import CameraSpec, CameraView
from wmnav_plan.perception.depth import unproject
from wmnav_plan.perception.navigability import (NavigabilityConfig, compute_navigability, ground_pixel,
                                                in_image)

SPEC = CameraSpec(width=320, height=240)


def cast(spec: CameraSpec, yaw_offset: float = 0.0, walls_x: float | None = None,
         boxes: tuple[tuple[float, float, float, float, float], ...] = (),
         hole: tuple[float, float, float, float] | None = None, floor: bool = True) -> np.ndarray:
    """z-depth image of a robot-frame scene seen from a camera at (0, 0, height_m).

    walls_x: a wall (plane x = walls_x, 3 m high) in the robot frame; boxes: (x0, y0, x1, y1,
    top) on the floor; hole: (x0, y0, x1, y1) with no floor (a pit 3 m deep). Built from
    the camera's basis vectors, independent of depth.py."""
    psi, p = yaw_offset, math.radians(spec.pitch_deg)
    fwd = np.array([math.cos(p) * math.cos(psi), math.cos(p) * math.sin(psi), math.sin(p)])
    right = np.array([math.sin(psi), -math.cos(psi), 0.0])
    down = np.cross(fwd, right)
    u, v = np.meshgrid(np.arange(spec.width), np.arange(spec.height))
    ray = (fwd + ((u - spec.cx) / spec.fx)[..., None] * right
           + ((v - spec.cy) / spec.fx)[..., None] * down)  # per unit z-depth
    o = np.array([0.0, 0.0, spec.height_m])
    t = np.full(u.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if floor:
            tf = np.where(ray[..., 2] < 0, -o[2] / ray[..., 2], np.inf)
            if hole is not None:
                fx, fy = o[0] + tf * ray[..., 0], o[1] + tf * ray[..., 1]
                inside = (fx > hole[0]) & (fx < hole[2]) & (fy > hole[1]) & (fy < hole[3])
                tf = np.where(inside, np.where(ray[..., 2] < 0, (-3.0 - o[2]) / ray[..., 2], np.inf), tf)
            t = np.minimum(t, tf)
        if walls_x is not None:
            tw = np.where(ray[..., 0] > 0, (walls_x - o[0]) / ray[..., 0], np.inf)
            zw = o[2] + tw * ray[..., 2]
            t = np.minimum(t, np.where((zw >= 0) & (zw <= 3.0), tw, np.inf))
        for x0, y0, x1, y1, top in boxes:
            lo, hi = np.array([x0, y0, 0.0]), np.array([x1, y1, top])
            t1, t2 = (lo - o) / ray, (hi - o) / ray
            tn = np.nanmax(np.minimum(t1, t2), axis=-1)
            tx = np.nanmin(np.maximum(t1, t2), axis=-1)
            t = np.minimum(t, np.where((tn <= tx) & (tn > 0), tn, np.inf))
    return np.clip(t, spec.min_depth, spec.max_depth).astype(np.float32)


def make_view(spec: CameraSpec, yaw_offset: float = 0.0, **scene) -> CameraView:
    return CameraView(np.zeros((spec.height, spec.width, 3), np.uint8), cast(spec, yaw_offset, **scene),
                      yaw_offset, spec)


def test_wall_free_distance_is_the_wall_distance_along_each_bearing():
    nav = compute_navigability(make_view(SPEC, walls_x=2.0))
    phis = np.radians(np.linspace(-35, 35, 29))
    got = nav.free_distance(phis)
    np.testing.assert_allclose(got, 2.0 / np.cos(phis), atol=0.03)
    assert nav.floor.shape == (240, 320) and nav.floor.any() and nav.obstacle.any()


def test_wall_seen_from_a_turned_view_uses_robot_frame_bearings():
    yaw = math.radians(90)
    depth = cast(SPEC, yaw, walls_x=None, boxes=((-3, 2.0, 3, 2.5, 1.5),))  # a long box at y = 2
    nav = compute_navigability(CameraView(np.zeros((240, 320, 3), np.uint8), depth, yaw, SPEC))
    phis = np.radians(np.array([60.0, 75.0, 90.0, 105.0, 120.0]))
    np.testing.assert_allclose(nav.free_distance(phis), 2.0 / np.sin(phis), atol=0.03)


def test_outside_the_field_of_view_is_zero():
    nav = compute_navigability(make_view(SPEC, yaw_offset=0.3, walls_x=3.0))
    half = math.radians(SPEC.hfov_deg) / 2
    out = nav.free_distance(np.array([0.3 + half + 0.01, 0.3 - half - 0.01, math.pi, 0.3 + 2.5]))
    assert np.all(out == 0.0)
    assert nav.free_distance(0.3) > 2.9


def test_box_blocks_only_its_bearings():
    box = (1.5, -0.3, 2.0, 0.3, 0.5)
    nav = compute_navigability(make_view(SPEC, walls_x=4.0, boxes=(box,)))
    np.testing.assert_allclose(nav.free_distance(0.0), 1.5, atol=0.02)
    # past the box's corner the wall is the first obstacle
    phi = math.radians(20)
    np.testing.assert_allclose(nav.free_distance(phi), 4.0 / math.cos(phi), atol=0.04)


def test_low_objects_are_floor_and_the_tolerance_is_configurable():
    box = (1.5, -0.3, 2.0, 0.3, 0.15)  # 15 cm high: floor at the default 0.2 m tolerance
    view = make_view(SPEC, walls_x=3.0, boxes=(box,))
    assert compute_navigability(view).free_distance(0.0) == pytest.approx(3.0, abs=0.03)
    strict = compute_navigability(view, NavigabilityConfig(floor_tolerance=0.1))
    assert strict.free_distance(0.0) == pytest.approx(1.5, abs=0.02)


def test_open_floor_reaches_the_depth_limit_and_far_pixels_are_not_obstacles():
    spec = SPEC
    nav = compute_navigability(make_view(spec))  # floor only: far rays above the horizon
    assert not nav.obstacle.any()
    d0 = nav.free_distance(0.0)
    # farthest floor point on the axis within z-depth 5: z-depth d -> horizontal d*rh, floor at d*rz = -h
    assert 4.0 < d0 <= 5.0 / math.cos(math.radians(spec.hfov_deg / 2)) + 1e-6
    # the floor ends where the depth clip cuts it: every bearing's free distance is its farthest floor
    np.testing.assert_array_equal(nav.bin_free, nav.bin_floor)


def test_no_floor_means_zero_and_a_hole_is_an_obstacle():
    nofloor = compute_navigability(make_view(SPEC, floor=False))
    assert np.all(nofloor.bin_free == 0.0)
    nav = compute_navigability(make_view(SPEC, walls_x=4.0, hole=(2.0, -1.0, 3.0, 1.0)))
    assert nav.free_distance(0.0) == pytest.approx(2.0, abs=0.03)
    keep = compute_navigability(make_view(SPEC, walls_x=4.0, hole=(2.0, -1.0, 3.0, 1.0)),
                                NavigabilityConfig(mark_drops=False))
    assert keep.free_distance(0.0) > 3.5  # floor beyond the hole, then the wall


def test_near_clip_counts_as_obstacle():
    view = make_view(SPEC, walls_x=3.0)
    view.depth[:, 150:170] = SPEC.min_depth  # something too close to measure in the middle
    nav = compute_navigability(view)
    assert nav.free_distance(0.0) <= SPEC.min_depth + 1e-6
    lenient = compute_navigability(view, NavigabilityConfig(near_is_obstacle=False))
    assert lenient.free_distance(0.0) == 0.0  # no floor seen there either


def test_stride_gives_the_same_distances():
    view = make_view(CameraSpec(640, 480), walls_x=2.5, boxes=((1.2, 0.4, 1.6, 0.9, 0.6),))
    full = compute_navigability(view)
    half = compute_navigability(view, NavigabilityConfig(stride=2))
    assert half.floor.shape == (240, 320)
    phis = np.radians(np.linspace(-35, 35, 71))
    np.testing.assert_allclose(half.free_distance(phis), full.free_distance(phis), atol=0.05)


def test_low_resolution_bins_are_filled():
    spec = CameraSpec(width=80, height=60)  # ~1 degree per pixel column, bins of 0.5 degree
    nav = compute_navigability(make_view(spec, walls_x=2.0))
    phis = np.radians(np.linspace(-30, 30, 61))
    np.testing.assert_allclose(nav.free_distance(phis), 2.0 / np.cos(phis), atol=0.06)


def test_ground_pixel_inverts_unproject():
    spec = CameraSpec(width=320, height=240, pitch_deg=-20.0)
    yaw = 0.7
    view = make_view(spec, yaw_offset=yaw)
    pts = unproject(view)
    floor = pts.hit & (np.abs(pts.robot[:, 2]) < 1e-3)
    assert floor.sum() > 1000
    u, v = ground_pixel(spec, yaw, pts.robot[floor, 0], pts.robot[floor, 1])
    np.testing.assert_allclose(u, pts.u[floor], atol=1e-3)
    np.testing.assert_allclose(v, pts.v[floor], atol=1e-3)
    nav = compute_navigability(view)
    ub, vb = nav.polar_pixel(1.0, yaw + math.pi)  # behind the camera
    assert np.isnan(ub) and np.isnan(vb) and not nav.in_image(ub, vb)


def test_in_image_margin():
    assert in_image(SPEC, 10, 10, margin=10) and not in_image(SPEC, 9.9, 10, margin=10)
    assert in_image(SPEC, 309, 229, margin=10) and not in_image(SPEC, 309.5, 100, margin=10)
    np.testing.assert_array_equal(in_image(SPEC, np.array([0.0, -1.0, np.nan]), np.array([0.0, 5.0, 5.0])),
                                  [True, False, False])


def test_bad_inputs_raise():
    view = make_view(SPEC)
    with pytest.raises(ValueError, match="stride"):
        compute_navigability(view, NavigabilityConfig(stride=0))
    bad = CameraView(view.rgb, view.depth[:100], 0.0, SPEC)
    with pytest.raises(ValueError, match="depth shape"):
        compute_navigability(bad)


@pytest.mark.parametrize("w,h", [(320, 240), (640, 480)])
def test_both_camera_sizes_see_the_same_geometry(w, h):
    """A wall at 3 m and a box at 1.2 m, at the sizes the stack runs (timed in
    bench/timing_checks.py): the same free distances as the reference camera's."""
    spec = CameraSpec(width=w, height=h)
    nav = compute_navigability(make_view(spec, walls_x=3.0, boxes=((1.2, 0.4, 1.6, 0.9, 0.6),)))
    np.testing.assert_allclose(nav.free_distance(0.0), 3.0, atol=0.03)
    phi = math.atan2(0.65, 1.2)  # towards the box's middle
    np.testing.assert_allclose(nav.free_distance(phi), 1.2 / math.cos(phi), atol=0.04)
    assert nav.floor.shape == (h, w)
