"""Depth unprojection and the occupancy map on analytically rendered depth images (a box room
with box obstacles ray-cast per pixel from the pinhole model; no simulator)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import ndimage

from wmnav_plan.interfaces import CameraSpec, CameraView, Pose2D
from wmnav_plan.perception.depth import join_neighbours, unproject
from wmnav_plan.perception.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyConfig, OccupancyMap

SMALL = CameraSpec(width=160, height=120)
"""A low-resolution camera for speed; maps of it use every pixel (stride 1)."""


def omap(**kw) -> OccupancyMap:
    return OccupancyMap(OccupancyConfig(stride=1, **kw))


@dataclass
class Scene:
    room: tuple[float, float, float, float] | None
    """Inner walls (xmin, ymin, xmax, ymax), metres; None = open floor."""
    boxes: list[tuple[float, ...]]
    """Axis-aligned boxes (x0, y0, x1, y1, top[, bottom]), metres; bottom 0 (on the floor)
    unless given."""
    wall_height: float = 2.5


def render_depth(scene: Scene, spec: CameraSpec, pose: Pose2D, yaw_offset: float = 0.0) -> np.ndarray:
    """z-depth image by ray casting; built from camera basis vectors (independent of depth.py)."""
    psi, p = pose.yaw + yaw_offset, math.radians(spec.pitch_deg)
    fwd = np.array([math.cos(p) * math.cos(psi), math.cos(p) * math.sin(psi), math.sin(p)])
    right = np.array([math.sin(psi), -math.cos(psi), 0.0])
    down = np.cross(fwd, right)
    u, v = np.meshgrid(np.arange(spec.width), np.arange(spec.height))
    d = (fwd[None, None] + ((u - spec.cx) / spec.fx)[..., None] * right
         + ((v - spec.cy) / spec.fx)[..., None] * down)  # per unit z-depth
    o = np.array([pose.x, pose.y, spec.height_m])
    t = np.full(u.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)
        t = np.minimum(t, tf)
        if scene.room is not None:
            xmin, ymin, xmax, ymax = scene.room
            tx = np.where(d[..., 0] > 0, (xmax - o[0]) / d[..., 0], (xmin - o[0]) / d[..., 0])
            ty = np.where(d[..., 1] > 0, (ymax - o[1]) / d[..., 1], (ymin - o[1]) / d[..., 1])
            tw = np.minimum(np.where(np.isfinite(tx), tx, np.inf), np.where(np.isfinite(ty), ty, np.inf))
            zw = o[2] + tw * d[..., 2]
            t = np.minimum(t, np.where((zw >= 0) & (zw <= scene.wall_height), tw, np.inf))
        for x0, y0, x1, y1, h, *bottom in scene.boxes:
            lo, hi = np.array([x0, y0, bottom[0] if bottom else 0.0]), np.array([x1, y1, h])
            t1, t2 = (lo - o) / d, (hi - o) / d
            tnear = np.nanmax(np.minimum(t1, t2), axis=-1)
            tfar = np.nanmin(np.maximum(t1, t2), axis=-1)
            t = np.minimum(t, np.where((tnear <= tfar) & (tnear > 0), tnear, np.inf))
    return np.clip(t, spec.min_depth, spec.max_depth).astype(np.float32)


def view_of(scene: Scene, spec: CameraSpec, pose: Pose2D, yaw_offset: float = 0.0) -> CameraView:
    depth = render_depth(scene, spec, pose, yaw_offset)
    return CameraView(np.zeros((spec.height, spec.width, 3), np.uint8), depth, yaw_offset, spec)


# -- depth.py ---------------------------------------------------------------------------
def test_centre_pixel_lies_along_pitched_axis():
    spec = CameraSpec(width=161, height=121, pitch_deg=-20.0, height_m=0.9)
    d = 2.5
    view = CameraView(np.zeros((121, 161, 3), np.uint8), np.full((121, 161), d, np.float32), 0.4, spec)
    pose = Pose2D(1.0, -2.0, 0.7)
    pts = unproject(view, pose)
    k = np.flatnonzero((pts.u == 80) & (pts.v == 60))[0]
    psi, p = 0.7 + 0.4, math.radians(-20.0)
    expect = np.array([1.0, -2.0, 0.9]) + d * np.array([math.cos(p) * math.cos(psi), math.cos(p) * math.sin(psi),
                                                        math.sin(p)])
    np.testing.assert_allclose(pts.world[k], expect, atol=1e-12)
    assert np.linalg.norm(pts.world[k] - pts.camera_world) == pytest.approx(d)
    # Every pixel is at z-depth d: its offset projects onto the optical axis as d.
    axis = (expect - pts.camera_world) / d
    np.testing.assert_allclose((pts.world - pts.camera_world) @ axis, d, atol=1e-9)
    # Robot frame: the yaw offset only, no robot pose.
    np.testing.assert_allclose(pts.robot[k], [d * math.cos(p) * math.cos(0.4), d * math.cos(p) * math.sin(0.4),
                                              0.9 + d * math.sin(p)], atol=1e-12)


def test_edge_pixel_bearing_and_clip_limits():
    spec = CameraSpec(width=160, height=121, pitch_deg=0.0)
    depth = np.full((121, 160), 3.0, np.float32)
    depth[0, :] = spec.max_depth  # nothing in range
    depth[1, :] = spec.min_depth  # too close
    depth[2, :5] = np.nan
    view = CameraView(np.zeros((121, 160, 3), np.uint8), depth, 0.0, spec)
    pts = unproject(view)
    row = pts.v == 60
    right = pts.robot[row & (pts.u == 159)][0]
    # The last pixel centre is half a pixel inside the HFoV edge; +u is to the right (-y).
    expect = math.atan((159 / 160) * math.tan(math.radians(spec.hfov_deg / 2)))
    assert math.atan2(-right[1], right[0]) == pytest.approx(expect, abs=1e-12)
    assert not np.any(pts.v == 1)
    assert np.sum(pts.v == 2) == 160 - 5
    far = pts.v == 0
    assert np.all(~pts.hit[far]) and np.all(pts.hit[~far])
    assert far.sum() == 160
    assert np.all(pts.robot[far][:, 0] >= spec.max_depth - 1e-9)  # placed at max depth


def test_near_readings_kept_at_min_depth_only_with_keep_near():
    spec = CameraSpec(width=160, height=121, pitch_deg=0.0)
    depth = np.full((121, 160), 3.0, np.float32)
    depth[1, :] = spec.min_depth  # too close to measure
    depth[2, :] = 0.0  # "no reading" of some drivers: never a near hit
    view = CameraView(np.zeros((121, 160, 3), np.uint8), depth, 0.0, spec)
    assert not unproject(view).near.any()
    pts = unproject(view, keep_near=True)
    near = pts.v == 1
    assert near.sum() == 160 and np.array_equal(pts.near, near)
    assert np.all(pts.hit[near]) and not np.any(pts.v == 2)
    np.testing.assert_allclose(pts.robot[near][:, 0], spec.min_depth, atol=1e-9)  # z-depth = forward


def test_a_wall_nearer_than_min_depth_is_marked_occupied():
    """The robot 0.22 m from a wall (0.4 m from its centre): every reading of the wall is clamped
    at min_depth. Dropped, they left the wall unknown (free for planning) in front of it; kept
    as obstacles at min_depth, the cells ahead are blocked, the robot's own cell stays free."""
    scene = Scene((-2.0, -2.0, 0.4, 2.0), [])
    view = view_of(scene, SMALL, Pose2D(0.0, 0.0, 0.0))
    wall = view.depth > 0
    assert np.all(view.depth[wall][view.depth[wall] < 1.0] <= SMALL.min_depth + 1e-6)  # a near wall, clamped
    old = omap(mark_near=False)
    old.integrate(view, Pose2D(0.0, 0.0, 0.0))
    assert not np.any(old.state[:, old.to_cell(0.3, 0.0)[1]:old.to_cell(0.7, 0.0)[1]] == OCCUPIED)
    assert old.is_free(0.3, 0.0, unknown_is_free=True)
    m = omap()
    m.integrate(view, Pose2D(0.0, 0.0, 0.0))
    for y in (-0.2, 0.0, 0.2):
        assert _first_occupied_x(m, y, 0.2) == pytest.approx(0.5, abs=0.1), y
        assert not m.is_free(0.3, y, unknown_is_free=True)
    assert m.is_free(0.0, 0.0) and m.is_free(-0.3, 0.0, unknown_is_free=True)


def test_near_marks_last_only_while_the_camera_is_near_where_they_were_made():
    """The robot 0.22 m from a wall: its readings, clamped at min_depth, mark cells up to 0.1 m
    beyond the wall's face (x 0.4). They block planning while the robot stays near; once the
    camera is more than near_keep from where they were made they are gone, and the wall is
    where a view from there sees it. They were never log-odds evidence. With near_keep None
    they stay for good (nothing clears a mark 0.5 m up but a view of that cell)."""
    scene = Scene((-3.0, -2.0, 0.4, 2.0), [])
    near_pose = Pose2D(0.0, 0.0, 0.0)
    lasting, m = omap(near_keep=None), omap(near_keep=1.0)
    for mm in (lasting, m):
        mm.integrate(view_of(scene, SMALL, near_pose), near_pose)
    beyond = m.to_cell(0.475, 0.0)
    assert m.state[beyond] == OCCUPIED and lasting.state[beyond] == OCCUPIED
    assert m._logodds[beyond] == 0.0  # no evidence, only a mark
    still_near = Pose2D(-0.6, 0.0, 0.0)  # 0.6 m back: the marks stay, the wall is seen too
    m.integrate(view_of(scene, SMALL, still_near), still_near)
    assert m.state[m.to_cell(0.475, 0.0)] == OCCUPIED
    far = Pose2D(-1.5, 0.0, 0.0)
    for mm in (lasting, m):
        mm.integrate(view_of(scene, SMALL, far), far)
    assert m.state[m.to_cell(0.475, 0.0)] != OCCUPIED
    assert lasting.state[lasting.to_cell(0.475, 0.0)] == OCCUPIED
    for y in (-0.2, 0.0, 0.2):
        assert _first_occupied_x(m, y, -1.0) == pytest.approx(0.4, abs=0.06), y
    with pytest.raises(ValueError):
        omap(near_keep=0.0)


def test_the_robots_footprint_clears_near_marks():
    """A post 0.3 m ahead is read at min_depth: marks land behind it, on open floor. Once the
    robot stands there (within near_keep of where they were made) they are under its
    footprint and gone; the post itself stays as the later view saw it."""
    scene = Scene(None, [(0.3, -0.1, 0.4, 0.1, 1.0)])
    m = omap(near_keep=1.0)
    m.integrate(view_of(scene, SMALL, Pose2D(0.0, 0.0, 0.0)), Pose2D(0.0, 0.0, 0.0))
    behind = m.to_cell(0.5, 0.0)
    assert m.state[behind] == OCCUPIED
    there = Pose2D(0.6, 0.0, 0.0)
    m.integrate(view_of(scene, SMALL, there), there)
    assert m.state[behind] != OCCUPIED


def test_rendered_floor_unprojects_to_zero_height():
    spec = CameraSpec(width=64, height=48)
    pose = Pose2D(0.3, 0.2, -2.0)
    pts = unproject(view_of(Scene(None, []), spec, pose, 1.0), pose)
    assert pts.hit.sum() > 500
    np.testing.assert_allclose(pts.world[pts.hit, 2], 0.0, atol=1e-5)


def test_join_neighbours_fills_only_small_gaps():
    # Pixels (0,0)-(0,2) in one column (stride 2 -> rows 0 and 1) and a far pixel next to them.
    pts = np.array([[1.0, 0.0, 0.7], [1.3, 0.0, 0.7], [3.0, 0.5, 0.7]])
    u, v = np.array([0, 0, 2]), np.array([0, 2, 0])
    extra = join_neighbours(pts, u, v, stride=2, max_gap=0.35, step=0.025)
    np.testing.assert_allclose(extra[:, 1:], np.tile([0.0, 0.7], (len(extra), 1)))
    xs = np.concatenate([[1.0], np.sort(extra[:, 0]), [1.3]])  # strictly inside, <= step apart
    assert np.all(np.diff(xs) > 0) and np.all(np.diff(xs) <= 0.025 + 1e-12)
    assert len(join_neighbours(pts, u, v, stride=2, max_gap=0.25, step=0.025)) == 0


# -- occupancy.py -----------------------------------------------------------------------
ROOM = Scene(room=(-1.5, -3.0, 3.0, 3.0), boxes=[(1.6, 0.4, 2.0, 0.9, 0.5)])


@pytest.fixture(scope="module")
def room_map() -> OccupancyMap:
    m = omap()
    pose = Pose2D(0.0, 0.0, 0.0)
    m.integrate(view_of(ROOM, SMALL, pose), pose)
    return m


def _state_at(m: OccupancyMap, x: float, y: float) -> int:
    i, j = m.to_cell(x, y)
    return int(m.state[i, j]) if m.in_bounds(i, j) else UNKNOWN


def _first_occupied_x(m: OccupancyMap, y: float, x_from: float) -> float:
    i, j0 = m.to_cell(x_from, y)
    js = np.flatnonzero(m.state[i, j0:] == OCCUPIED)
    assert len(js), f"no occupied cell along y={y} beyond x={x_from}"
    return m.to_world(i, j0 + int(js[0]))[0]


def test_wall_and_box_marked_at_their_positions(room_map):
    m = room_map
    for y in np.arange(-1.5, -0.2, 0.1):
        assert _first_occupied_x(m, y, 0.5) == pytest.approx(3.0, abs=0.1)
    for y in np.arange(0.45, 0.9, 0.1):
        assert _first_occupied_x(m, y, 0.5) == pytest.approx(1.6, abs=0.1)
    assert m.explored.any() and m.n_views == 1


def test_floor_free_behind_wall_and_box_shadow_unknown(room_map):
    m = room_map
    for x in np.arange(1.0, 2.85, 0.1):
        for y in (-1.0, -0.5, -0.2):
            assert _state_at(m, x, y) == FREE, (x, y)
    for x in np.arange(3.15, 4.5, 0.1):
        assert _state_at(m, x, -0.5) == UNKNOWN
    for x in np.arange(2.2, 2.8, 0.1):  # floor hidden behind the box
        assert _state_at(m, x, 0.65 * x / 1.8) == UNKNOWN
    # Under the camera's blind zone nothing was seen, except the robot's footprint.
    assert _state_at(m, 0.45, 0.0) == UNKNOWN
    assert _state_at(m, 0.0, 0.0) == FREE and _state_at(m, 0.1, 0.1) == FREE


def test_inflation_radius(room_map):
    m = room_map
    cfg = m.config
    occ = m.state == OCCUPIED
    dist = ndimage.distance_transform_edt(~occ) * cfg.resolution
    np.testing.assert_array_equal(m.inflated, dist <= cfg.inflation_radius + 0.5 * cfg.resolution + 1e-9)
    # Next to the box front (x = 1.6): the robot centre is blocked up to the inflation radius
    # (0.18 m robot + 0.10 m margin) away, and free beyond it.
    assert cfg.inflation_radius == pytest.approx(0.28)
    assert not m.is_free(1.6 - 0.27, 0.65) and m.is_free(1.6 - 0.4, 0.65)
    assert m.is_free(0.5, 0.5, unknown_is_free=True) is True
    assert m.free_mask().sum() > 0 and not m.free_mask()[m.inflated].any()


def test_explored_layer_is_near_and_forward(room_map):
    m = room_map
    assert m.is_explored(1.0, 0.0) and m.is_explored(1.2, -0.6)
    assert not m.is_explored(2.3, -0.3)  # beyond 1.7 m (+ the 0.3 m half width)
    assert not m.is_explored(-0.6, 0.0)  # behind
    assert not m.is_explored(0.0, 1.6)  # outside the horizontal FoV
    assert m.explored_fraction_near(1.0, -0.3, 0.3) == pytest.approx(1.0)
    assert m.explored_fraction_near(-1.0, 0.0, 0.3) == 0.0


def test_map_grows_and_keeps_cells_in_place():
    corridor = Scene(room=(-1.5, -1.0, 30.0, 1.0), boxes=[])
    m = omap()
    m.integrate(view_of(corridor, SMALL, Pose2D(0.0, 0.0, 0.0), -0.3), Pose2D(0.0, 0.0, 0.0))
    shape0, origin0 = m.shape, m.origin
    assert shape0 == (240, 240)
    assert origin0 == pytest.approx((-6.0, -6.0))
    wall = (2.5, -1.0 - 0.02)  # side wall, seen from the start
    assert _state_at(m, *wall) == OCCUPIED
    before = m.snapshot()
    for x in (4.0, 8.0, 12.0):
        p = Pose2D(x, 0.0, 0.0)
        m.integrate(view_of(corridor, SMALL, p), p)
    assert m.shape[1] > shape0[1] and m.shape[0] == shape0[0]
    assert m.origin == pytest.approx(origin0)  # grew towards +x only
    assert m.to_world(*m.to_cell(16.0, 0.0))[0] == pytest.approx(16.025)
    assert _state_at(m, *wall) == OCCUPIED
    old = m.state[:, :shape0[1]]  # same origin: the old grid is the left part of the new one
    assert np.mean(old[before.state == OCCUPIED] == OCCUPIED) > 0.95
    assert np.all(old[before.state == FREE] != UNKNOWN)
    # Growing towards -x shifts the origin by whole cells.
    p = Pose2D(-2.0, 0.0, math.pi)
    m.integrate(view_of(Scene((-10.0, -1.0, 30.0, 1.0), []), SMALL, p), p)
    assert m.origin[0] < origin0[0]
    shift = (origin0[0] - m.origin[0]) / m.resolution
    assert shift == pytest.approx(round(shift))
    assert _state_at(m, *wall) == OCCUPIED


def test_free_views_clear_a_removed_obstacle_but_not_an_overhang():
    box = (1.5, -0.2, 1.8, 0.2, 0.6)
    m = omap()
    pose = Pose2D(0.0, 0.0, 0.0)
    m.integrate(view_of(Scene(None, [box]), SMALL, pose), pose)
    front = [(1.52, y) for y in np.arange(-0.15, 0.2, 0.05)]  # the cells of its front face
    assert all(_state_at(m, *c) == OCCUPIED for c in front)
    for _ in range(4):
        m.integrate(view_of(Scene(None, []), SMALL, pose), pose)
    assert all(_state_at(m, *c) == FREE for c in front)
    # A table top (0.6-0.75 m, no legs) over visible floor: the floor rays under it pass far
    # below its lowest seen point and must not erase it, however often they come.
    # The top is seen at a grazing angle (0.13 m below the camera): its pixel rows land up to
    # ~0.3 m apart and are joined into a surface (surface_gap); without that, floor rays
    # under it would carve the cells between the rows free.
    top = (1.5, -0.5, 2.5, 0.5, 0.75, 0.6)
    spec = CameraSpec(width=320, height=240)
    views = [(Pose2D(-1.0, 0.0, 0.0), 0.0), (Pose2D(-0.5, 0.3, 0.0), -0.3), (Pose2D(0.0, -0.3, 0.0), 0.3)]
    occupied = {}
    for gap in (0.35, 0.0):
        m = omap(surface_gap=gap)
        for p, off in views * 3:
            m.integrate(view_of(Scene(None, [top]), spec, p, off), p)
        i0, j0 = m.to_cell(1.5, -0.5)
        i1, j1 = m.to_cell(2.5, 0.5)
        occupied[gap] = float(np.mean(m.state[i0:i1, j0:j1] == OCCUPIED))
        assert _state_at(m, 2.7, 0.0) == FREE  # the floor beyond is seen under the top
    assert occupied[0.35] > 0.9 and occupied[0.0] < 0.8, occupied


def test_a_close_view_overrules_many_views_from_afar_with_far_weight():
    """Views from 4.3 m away mark a box's front free (it was not there) or occupied (it was,
    and is gone). One close view (1.0 m) must then win: with far_weight the far views take a
    cell only to far_weight-scaled clamps; with every view counted the same (1.0) they
    saturate it and the close view does not flip it."""
    box = (1.5, -0.2, 1.8, 0.2, 0.6)
    front = [(1.52, y) for y in np.arange(-0.1, 0.15, 0.05)]
    far, near = Pose2D(-2.8, 0.0, 0.0), Pose2D(0.5, 0.0, 0.0)

    def appeared(weight: float) -> list[int]:
        m = omap(far_weight=weight)
        for _ in range(12):
            m.integrate(view_of(Scene(None, []), SMALL, far), far)
        assert all(_state_at(m, *c) == FREE for c in front)
        m.integrate(view_of(Scene(None, [box]), SMALL, near), near)
        return [_state_at(m, *c) for c in front]

    def removed(weight: float) -> list[int]:
        m = omap(far_weight=weight)
        for _ in range(12):
            m.integrate(view_of(Scene(None, [box]), SMALL, far), far)
        assert all(_state_at(m, *c) == OCCUPIED for c in front)
        for _ in range(4):
            m.integrate(view_of(Scene(None, []), SMALL, near), near)
        return [_state_at(m, *c) for c in front]

    assert all(s == OCCUPIED for s in appeared(0.3))
    assert all(s == FREE for s in appeared(1.0))
    assert all(s == FREE for s in removed(0.3))
    assert all(s == OCCUPIED for s in removed(1.0))
    with pytest.raises(ValueError):
        omap(far_weight=0.0)
    with pytest.raises(ValueError):
        omap(near_range=-1.0)


def test_floor_rays_under_a_table_do_not_erase_its_top():
    """Seen once from the side, then only from where a hanging curtain hides the top but not
    the floor under it: the top stays, unless clear_tolerance lets any ray clear it."""
    top = (1.5, -0.5, 2.5, 0.5, 0.75, 0.6)
    curtain = (0.9, -1.5, 1.0, 1.5, 2.5, 0.5)
    scene, spec = Scene(None, [top, curtain]), CameraSpec(width=320, height=240)
    side, behind = Pose2D(2.0, -2.2, math.pi / 2), Pose2D(0.0, 0.0, 0.0)
    result = {}
    for tol in (0.3, 10.0):
        m = omap(clear_tolerance=tol)
        m.integrate(view_of(scene, spec, side), side)
        for _ in range(4):
            m.integrate(view_of(scene, spec, behind), behind)
        i0, j0 = m.to_cell(1.5, -0.5)
        i1, j1 = m.to_cell(2.5, 0.5)
        result[tol] = float(np.mean(m.state[i0:i1, j0:j1] == OCCUPIED))
    assert result[0.3] > 0.9 and result[10.0] < 0.5, result


def test_rays_over_a_low_obstacle_do_not_clear_it():
    """A 0.25 m box seen from afar stays marked when the robot is so close that the camera
    only looks over it; with whole-ray carving (free_max_height above the camera) it would
    be wiped out."""
    box = (0.4, -0.3, 0.6, 0.3, 0.25)
    far, near = Pose2D(-1.5, 0.0, 0.0), Pose2D(0.0, 0.0, 0.0)
    scene = Scene(None, [box])
    results = {}
    for fmh in (0.1, 1.5):
        m = omap(free_max_height=fmh)
        m.integrate(view_of(scene, SMALL, far), far)
        assert _state_at(m, 0.42, 0.0) == OCCUPIED
        for _ in range(4):
            m.integrate(view_of(scene, SMALL, near), near)
        results[fmh] = _state_at(m, 0.42, 0.0)
    assert results == {0.1: OCCUPIED, 1.5: FREE}


def test_open_floor_free_to_max_range_and_far_rays():
    m = omap()
    pose = Pose2D(0.0, 0.0, 0.0)
    m.integrate(view_of(Scene(None, []), SMALL, pose), pose)
    assert not (m.state == OCCUPIED).any()
    assert _state_at(m, 4.5, 0.0) == FREE
    assert _state_at(m, 5.5, 0.0) == UNKNOWN
    # Far rays (nothing within 5 m) carve only when allowed to at their height.
    m2 = omap(free_max_height=1.0, obstacle_max_height=1.0)
    spec = CameraSpec(width=160, height=120, pitch_deg=0.0)
    m2.integrate(view_of(Scene(None, []), spec, pose), pose)
    assert _state_at(m2, 4.9, 0.0) == FREE and _state_at(m2, 5.2, 0.0) == UNKNOWN


def test_full_size_camera_with_default_stride():
    spec = CameraSpec()  # 640 x 480, HM3D-like
    m = OccupancyMap()
    pose = Pose2D(0.0, 0.0, 0.0)
    m.integrate(view_of(ROOM, spec, pose), pose)
    for y in (-1.5, -1.0, -0.5):
        assert _first_occupied_x(m, y, 0.5) == pytest.approx(3.0, abs=0.1)
    for y, x_from in ((-1.2, 1.6), (-0.6, 1.0), (-0.2, 0.9)):  # inside the FoV, beyond the blind zone
        assert all(_state_at(m, x, y) == FREE for x in np.arange(x_from, 2.9, 0.05)), y
    # Every pixel gives nearly the same map: the default stride (4 at 640 x 480, rays 5 m out
    # 5 cm apart, as 2 is at 320 x 240) leaves < 2 % of the cells it sees unknown, and makes
    # no free cell occupied.
    assert m.config.stride_for(spec) == 4 and m.config.stride_for(CameraSpec(width=320, height=240)) == 2
    m1 = omap()
    m1.integrate(view_of(ROOM, spec, pose), pose)
    known = m1.state != UNKNOWN
    assert np.mean(m.state[known] != m1.state[known]) < 0.02
    assert not np.any((m1.state == FREE) & (m.state == OCCUPIED))
    assert np.sum(known & (m.state != UNKNOWN) & (m.state != m1.state)) <= 0.002 * known.sum()


def test_capture_scale_gives_the_strided_rays_from_a_smaller_view():
    """`capture_scale` is the default stride where it divides the image (2 at 320 x 240, 4 at
    640 x 480), 1 with an explicit stride or a size it does not divide; a view rendered at
    that scale (stride 1 itself) makes nearly the map the full view makes at its stride."""
    cfg = OccupancyConfig()
    assert cfg.capture_scale(CameraSpec(width=320, height=240)) == 2
    assert cfg.capture_scale(CameraSpec()) == 4
    assert cfg.capture_scale(SMALL) == 1
    assert cfg.capture_scale(CameraSpec(width=321, height=240)) == 1
    assert OccupancyConfig(stride=2).capture_scale(CameraSpec()) == 1
    for spec in (CameraSpec(), CameraSpec(width=320, height=240)):
        k = cfg.capture_scale(spec)
        small = spec.scaled(k)
        assert cfg.stride_for(small) == 1
        pose = Pose2D(0.0, 0.0, 0.0)
        every, strided, scaled = omap(), OccupancyMap(), OccupancyMap()  # omap: every pixel
        every.integrate(view_of(ROOM, spec, pose), pose)
        strided.integrate(view_of(ROOM, spec, pose), pose)
        scaled.integrate(view_of(ROOM, small, pose), pose)
        known = every.state != UNKNOWN
        for m in (strided, scaled):  # against every pixel, the smaller view as good as the stride
            assert np.mean(m.state[known] != every.state[known]) < 0.02, spec
            assert not np.any((every.state == FREE) & (m.state == OCCUPIED))
            assert np.sum((every.state == OCCUPIED) & (m.state == FREE)) <= 0.003 * known.sum()


def test_scaled_spec_and_downscaled_view_keep_the_geometry():
    """CameraSpec.scaled keeps the field of view; a scaled pixel's ray is the ray through the
    centre of its block of full pixels; downscaled samples one pixel per block and keeps only
    the labels still present."""
    from wmnav_plan.interfaces import SemanticLabel

    spec = CameraSpec(width=320, height=240)
    s2, s4 = spec.scaled(2), spec.scaled(4)
    assert (s2.width, s2.height, s2.hfov_deg) == (160, 120, spec.hfov_deg) and spec.scaled(1) is spec
    assert s2.vfov_deg == pytest.approx(spec.vfov_deg)
    for k, s in ((2, s2), (4, s4)):
        u, v = 17, 33
        centre_u, centre_v = k * u + (k - 1) / 2, k * v + (k - 1) / 2
        assert (u - s.cx) / s.fx == pytest.approx((centre_u - spec.cx) / spec.fx)
        assert (v - s.cy) / s.fx == pytest.approx((centre_v - spec.cy) / spec.fx)
    for bad in (0, -2, 3, 7, 2.5, 2.0, True, "2", None):
        with pytest.raises(ValueError, match="scale"):
            spec.scaled(bad)
    depth = np.arange(240 * 320, dtype=np.float32).reshape(240, 320)
    sem = np.zeros((240, 320), np.int32)
    sem[0:2, 0:2] = 5  # a label only in pixels the sampling skips at scale 2: (1, 1) is kept
    sem[0, 0] = 7
    view = CameraView(np.zeros((240, 320, 3), np.uint8), depth, 0.3, spec, sem,
                      {5: SemanticLabel("object"), 7: SemanticLabel("chair")})
    small = view.downscaled(2)
    assert small.spec == s2 and small.depth.shape == (120, 160) and small.rgb.shape == (120, 160, 3)
    assert small.depth[3, 4] == depth[7, 9] and small.yaw_offset == 0.3
    assert set(small.labels) == {5} and view.downscaled(1) is view


def test_panorama_view_offset_and_size_limit():
    m = omap()
    pose = Pose2D(0.5, 0.0, -math.pi / 2)  # the robot faces -y; a view turned by pi faces +y
    m.integrate(view_of(ROOM, SMALL, pose, math.pi), pose)  # towards the wall at y = 3
    i0, j = m.to_cell(0.5, 0.5)
    rows = np.flatnonzero(m.state[i0:, j] == OCCUPIED)
    assert m.to_world(i0 + int(rows[0]), j)[1] == pytest.approx(3.0, abs=0.1)
    assert m.is_explored(0.5, 1.0) and not m.is_explored(0.5, -1.0)
    small = omap(max_size=15.0)
    small.integrate(view_of(ROOM, SMALL, Pose2D(0.0, 0.0, 0.0)), Pose2D(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="max_size"):
        small.integrate(view_of(Scene(None, []), SMALL, Pose2D(20.0, 0.0, 0.0)), Pose2D(20.0, 0.0, 0.0))


def test_queries_before_any_view():
    m = omap()
    assert m.is_free(0.0, 0.0) is False and m.is_free(0.0, 0.0, unknown_is_free=True) is True
    assert not m.is_explored(0.0, 0.0)
    with pytest.raises(RuntimeError):
        m.to_cell(0.0, 0.0)


def test_unknown_near_looks_within_the_radius_and_off_the_map():
    state = np.zeros((100, 100), np.int8)  # 5 x 5 m from (0, 0), all free ...
    state[:, 80:] = -1  # ... but x >= 4 m unknown
    m = OccupancyMap.from_layout(state, (0.0, 0.0))
    assert not m.unknown_near(np.array([1.0, 2.0, 3.0]), np.array([2.5, 2.5, 2.5]), 0.5)
    assert m.unknown_near(np.array([1.0, 3.6]), np.array([2.5, 2.5]), 0.5)  # 0.4 m from unknown
    assert not m.unknown_near(np.array([1.0, 3.6]), np.array([2.5, 2.5]), 0.3)
    assert m.unknown_near(np.array([1.0]), np.array([-0.2]), 0.1)  # off the map counts as unknown
    assert not m.unknown_near(np.array([]), np.array([]), 0.5)
    assert omap().unknown_near(np.array([0.0]), np.array([0.0]), 0.1)  # nothing seen yet


def test_occupied_near_points_looks_within_the_radius_on_the_map_only():
    state = np.zeros((100, 100), np.int8)  # 5 x 5 m from (0, 0), all free ...
    state[40:60, 80:] = 1  # ... but a block at x >= 4 m, 2 <= y < 3 occupied
    m = OccupancyMap.from_layout(state, (0.0, 0.0))
    assert m.occupied_near_points(np.array([1.0, 3.6]), np.array([2.5, 2.5]), 0.5)
    assert not m.occupied_near_points(np.array([1.0, 3.6]), np.array([2.5, 2.5]), 0.3)
    assert not m.occupied_near_points(np.array([1.0]), np.array([-0.2]), 0.3)  # off the map: not occupied
    assert not m.occupied_near_points(np.array([]), np.array([]), 0.5)


def _bench() -> None:
    """Median integrate() time per view size and stride: `python tests/test_occupancy.py --bench`."""
    import statistics
    import time

    scene = Scene(room=(-6.0, -6.0, 6.0, 6.0), boxes=[(1.6, 0.4, 2.0, 0.9, 0.5), (3.0, -2.0, 3.5, -1.0, 0.8)])
    pose = Pose2D(0.0, 0.0, 0.0)
    for w, h in ((640, 480), (320, 240)):
        spec = CameraSpec(width=w, height=h)
        views = [view_of(scene, spec, pose, a) for a in np.radians([30, 90, 150, 210, 270, 330])]
        for stride in (1, 2):
            m = OccupancyMap(OccupancyConfig(stride=stride))
            ts = []
            for k in range(30):
                t0 = time.perf_counter()
                m.integrate(views[k % len(views)], pose)
                ts.append(time.perf_counter() - t0)
            print(f"{w}x{h} stride {stride}: median {statistics.median(ts) * 1e3:.1f} ms, "
                  f"min {min(ts) * 1e3:.1f} ms over {len(ts)} views")


if __name__ == "__main__" and "--bench" in __import__("sys").argv:
    _bench()


def test_inflated_unknown_edge_extends_a_partly_mapped_wall_into_unknown_cells():
    """A wall seen for 0.5 m (occupied) continuing into unknown cells: the unknown cells within
    `edge` of it are inflated like occupied ones (brute force over cell centres); unknown cells
    farther than `edge` from every occupied cell are not; edge 0 gives `inflated` exactly."""
    cfg = OccupancyConfig()
    res = cfg.resolution
    state = np.zeros((60, 60), dtype=np.int8)
    state[:, 30:] = UNKNOWN  # x >= 1.5 m never seen
    state[20, 20:30] = OCCUPIED  # the wall seen from x 1.0 to 1.5, along y = 1.0
    state[45, 50] = UNKNOWN  # (unknown already) far from any occupied cell
    m = OccupancyMap.from_layout(state, (0.0, 0.0), cfg)
    assert np.array_equal(m.inflated_unknown_edge(0.0), m.inflated)
    edge = 0.1
    got = m.inflated_unknown_edge(edge)
    ii, jj = np.mgrid[0:60, 0:60]
    occ_c = np.argwhere(state == OCCUPIED)
    d_occ = np.min(np.hypot(ii[..., None] - occ_c[:, 0], jj[..., None] - occ_c[:, 1]), axis=-1) * res
    rim = np.argwhere((state == UNKNOWN) & (d_occ <= edge + 1e-9))
    d_rim = np.min(np.hypot(ii[..., None] - rim[:, 0], jj[..., None] - rim[:, 1]), axis=-1) * res
    r = cfg.inflation_radius + 0.5 * res
    want = (d_occ <= r + 1e-9) | (d_rim <= r + 1e-9)
    assert np.array_equal(got, want)
    assert rim[:, 1].min() == 30 and rim[:, 1].max() == 31  # the two cells past the wall's end
    # beyond the wall's mapped end the robot centre is now kept off the wall's line
    assert got[20, 30 + int(r / res)] and not m.inflated[20, 30 + int(r / res)]
    assert not got[45, 50] and not got[20, 45]  # unknown cells far from the wall stay free


def test_mark_contact_marks_the_footprint_rim_ahead_only():
    """A contact heading +y marks occupied exactly cells on the rim (robot_radius + half a
    cell) within the half angle of the bearing: none behind or beside, none before a view."""
    cfg = OccupancyConfig()
    assert OccupancyMap(cfg).mark_contact(0.0, 0.0, 0.0, 0.5) == 0
    m = OccupancyMap.from_layout(np.zeros((80, 80), dtype=np.int8), (-2.0, -2.0), cfg)
    n = m.mark_contact(0.0, 0.0, math.pi / 2, math.radians(45))
    occ = np.argwhere(m.state == OCCUPIED)
    assert len(occ) == n >= 5
    xs, ys = m.frame.centres(occ[:, 0], occ[:, 1])
    rim = cfg.robot_radius + 0.5 * cfg.resolution
    assert np.all(np.abs(np.hypot(xs, ys) - rim) <= cfg.resolution * math.sqrt(0.5) + 1e-9)
    ang = np.degrees(np.arctan2(ys, xs))
    assert ang.min() > 90 - 45 - 10 and ang.max() < 90 + 45 + 10  # ahead only (a cell's slack)
    assert ang.min() < 90 - 30 and ang.max() > 90 + 30  # the whole arc
    assert m.inflated[int((rim + 2.0) / cfg.resolution), 40]  # and inflated like any obstacle


def test_a_low_top_cut_by_the_lower_image_edge_is_presumed_to_reach_on_towards_the_robot():
    """A 0.11 m footstool top from 0.25 m to 1.0 m ahead: the lowest image row sees it only
    from ~0.75 m on. With below_frame its top is presumed to reach on under the frame (for
    planning only: the state stays unknown); a wall whose face the lowest row sees is not
    continued; a later view that sees the cells ends the presumption; 0 turns it off."""
    spec = CameraSpec(width=320, height=240)
    here = Pose2D(0.0, 0.0, 0.0)
    stool = Scene(None, [(0.25, -0.4, 1.0, 0.4, 0.11)])
    m = omap(below_frame=0.4)
    m.integrate(view_of(stool, spec, here), here)
    pres = m.presumed
    assert pres.any()
    xs = [m.to_world(i, j)[0] for i, j in np.argwhere(pres)]
    r_min = m.config.inflation_radius + m.config.resolution
    assert min(xs) >= r_min - m.config.resolution and max(xs) <= 0.8
    i, j = m.to_cell(0.5, 0.0)
    assert pres[i, j] and m.state[i, j] == UNKNOWN
    assert m.inflated_unknown_edge(0.0)[m.to_cell(0.3, 0.0)]  # the robot centre is kept off it
    assert not m.inflated[m.to_cell(0.3, 0.0)]
    assert not pres[m.to_cell(0.0, 0.0)]  # its own place stays plannable
    # the same top, seen from 0.8 m back: the cells are observed, nothing is presumed any more
    back = Pose2D(-0.8, 0.0, 0.0)
    m.integrate(view_of(stool, spec, back), back)
    assert not m.presumed[i, j] and m.state[i, j] == OCCUPIED
    # a wall face in the lowest row is not continued towards the robot
    wall = Scene((-5.0, -5.0, 0.7, 5.0), [])
    w = omap(below_frame=0.4)
    w.integrate(view_of(wall, spec, here), here)
    assert not w.presumed.any()
    off = omap(below_frame=0.0)
    off.integrate(view_of(stool, spec, here), here)
    assert not off.presumed.any()


def test_cells_seen_as_obstacles_only_from_afar_are_weak_until_a_close_view():
    """A box seen once from 4.3 m: its front cells are occupied and weak (less log-odds than
    one close view gives); three more views from there make them strong; seen once from 1.0
    m instead, they are strong at once. weak_near keeps the weak cells near a segment."""
    box = (1.5, -0.2, 1.8, 0.2, 0.6)
    far, near = Pose2D(-2.8, 0.0, 0.0), Pose2D(0.5, 0.0, 0.0)
    front = [(1.52, y) for y in np.arange(-0.1, 0.15, 0.05)]
    m = omap()
    m.integrate(view_of(Scene(None, [box]), SMALL, far), far)
    cells = [m.to_cell(x, y) for x, y in front]
    assert all(m.state[c] == OCCUPIED and m.weak[c] for c in cells)
    assert m.weak_near((0.0, 0.0), (3.0, 0.0), 0.3)[cells[2]]
    assert not m.weak_near((0.0, 2.0), (3.0, 2.0), 0.3).any()  # a line 2 m beside it
    for _ in range(3):
        m.integrate(view_of(Scene(None, [box]), SMALL, far), far)
    assert all(m.state[c] == OCCUPIED and not m.weak[c] for c in cells)
    close = omap()
    close.integrate(view_of(Scene(None, [box]), SMALL, near), near)
    cells = [close.to_cell(x, y) for x, y in front]
    assert all(close.state[c] == OCCUPIED and not close.weak[c] for c in cells)
