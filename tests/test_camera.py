"""The camera: depth against ray casts, labels against the house, panorama headings."""

from __future__ import annotations

import math
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from shapely.geometry import Point, Polygon

from wmnav_plan.interfaces import CameraSpec
from wmnav_plan.vocabulary import PANORAMA_HEADINGS_DEG
from wmnav_sim.env import SimConfig, SimEnv
from wmnav_sim.world.builder import build_house
from wmnav_sim.world.camera import Camera, RenderConfig, camera_axes, clip_gl_clears, pixel_rays, unproject
from wmnav_sim.world.demo_house import demo_house

SPEC = CameraSpec(width=320, height=240)
POSES = [(4.5, 0.9, 0.0), (2.0, 2.2, 2.4), (7.5, 2.0, -0.8), (4.5, 5.5, 1.2)]


@pytest.fixture(scope="module")
def scene():
    """The demo house without a robot (so ray casts see only the house) and a camera."""
    client = p.connect(p.DIRECT)
    mesh = tempfile.TemporaryDirectory()
    world = build_house(demo_house(), client, Path(mesh.name), seed=1)
    cam = Camera(client, SPEC, RenderConfig(), world.labels)
    yield client, world, cam
    p.disconnect(client)
    mesh.cleanup()


def test_camera_axes_geometry():
    eye, rot = camera_axes(1.0, 2.0, math.pi / 2, CameraSpec())
    assert eye == pytest.approx([1.0, 2.0, 0.88])
    assert rot.T @ rot == pytest.approx(np.eye(3))
    fwd = rot[:, 2]
    assert math.degrees(math.asin(fwd[2])) == pytest.approx(-14.0)
    assert fwd[1] > 0.9 and abs(fwd[0]) < 1e-9     # yaw pi/2 looks along +y
    assert rot[:, 0] @ np.array([1.0, 0, 0]) > 0.99  # image right is +x when looking along +y
    assert rot[:, 1][2] < 0                         # image down points down


@pytest.mark.parametrize("scale", [1, 2])
@pytest.mark.parametrize("pose", POSES)
def test_depth_matches_ray_casts(scene, pose, scale):
    """Rendered depth against ray casts through the pixel centres, at the camera's size and
    rendered at half of it (`render(scale=2)`: its own projection, not a downsampling)."""
    client, world, cam = scene
    spec = SPEC.scaled(scale)
    view = cam.render(*pose, scale=scale)
    assert view.spec == spec and view.depth.shape == (spec.height, spec.width)
    eye, rot = camera_axes(*pose, spec)
    uu, vv = np.meshgrid(np.linspace(4, spec.width - 5, 13), np.linspace(4, spec.height - 5, 11))
    u, v = uu.ravel().round().astype(int), vv.ravel().round().astype(int)
    dirs = pixel_rays(spec, u, v) @ rot.T
    ends = eye + dirs * (20.0 / np.linalg.norm(dirs, axis=1, keepdims=True))
    hits = p.rayTestBatch([eye.tolist()] * len(u), ends.tolist(), physicsClientId=client)
    checked = 0
    for k, h in enumerate(hits):
        if h[0] < 0:
            continue                      # nothing to hit (e.g. the ceiling, which is visual only)
        z_ray = float((np.asarray(h[3]) - eye) @ rot[:, 2])
        if not spec.min_depth + 0.05 < z_ray < spec.max_depth - 0.05:
            continue
        d = float(view.depth[v[k], u[k]])
        # pixel edges can straddle a depth step: compare with the nearest of the 3x3 neighbourhood
        nb = view.depth[max(v[k] - 1, 0):v[k] + 2, max(u[k] - 1, 0):u[k] + 2]
        assert min(abs(d - z_ray), float(np.min(np.abs(nb - z_ray)))) < 0.03, (pose, u[k], v[k], d, z_ray)
        checked += 1
    assert checked > 60


def test_depth_dtype_and_clipping(scene):
    _, _, cam = scene
    view = cam.render(4.5, 0.9, math.pi)     # looks along the long living room: far and near pixels
    assert view.depth.dtype == np.float32 and view.depth.shape == (SPEC.height, SPEC.width)
    assert view.depth.min() >= SPEC.min_depth and view.depth.max() <= SPEC.max_depth
    close = cam.render(0.35, 2.0, math.pi)   # 0.35 m from the wall at x = 0: clipped up to min_depth
    assert np.mean(close.depth == SPEC.min_depth) > 0.5


@pytest.mark.parametrize("pose", POSES)
def test_object_pixels_unproject_into_their_boxes(scene, pose):
    _, world, cam = scene
    house = world.house
    view = cam.render(*pose)
    seen = 0
    for label_id, lab in view.labels.items():
        assert lab == world.labels[label_id - 1]
        if lab.kind != "object":
            continue
        obj = next(o for o in house.objects if o.id == lab.instance)
        v, u = np.nonzero(view.semantic == label_id)
        d = view.depth[v, u]
        keep = (d > SPEC.min_depth) & (d < SPEC.max_depth)
        if keep.sum() < 20:
            continue
        pts = unproject(SPEC, d[keep], u[keep], v[keep], *pose)
        c, s = math.cos(obj.yaw), math.sin(obj.yaw)
        rel = pts - np.asarray(obj.center)
        local = np.column_stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]])
        inside = np.all(np.abs(local) <= np.asarray(obj.size) / 2 + 0.05, axis=1)
        assert inside.mean() > 0.98, (obj.id, inside.mean())
        seen += 1
    assert seen >= 1


@pytest.mark.parametrize("pose", POSES)
def test_floor_pixels_carry_their_room(scene, pose):
    _, world, cam = scene
    house = world.house
    view = cam.render(*pose)
    rooms = [(Polygon(r.polygon), r.type) for r in house.rooms]
    n_floor = 0
    for label_id, lab in view.labels.items():
        if lab.kind != "floor" or lab.room_type is None:
            continue
        v, u = np.nonzero(view.semantic == label_id)
        d = view.depth[v, u]
        keep = d < SPEC.max_depth
        pts = unproject(SPEC, d[keep], u[keep], v[keep], *pose)
        assert np.abs(pts[:, 2]).max() < 0.03       # floor pixels lie on the floor
        idx = np.random.default_rng(0).choice(len(pts), min(300, len(pts)), replace=False)
        ok = [any(pg.distance(Point(x, y)) < 0.03 and t == lab.room_type for pg, t in rooms) for x, y, _ in pts[idx]]
        assert np.mean(ok) > 0.99
        n_floor += 1
    assert n_floor >= 1


def test_wall_pixels_carry_the_room_they_are_seen_from(scene):
    _, _, cam = scene
    view = cam.render(8.0, 2.0, math.pi)      # from the bedroom towards the door to the living room
    types = {lab.room_type for lab in view.labels.values() if lab.kind == "wall"}
    assert "bedroom" in types and "living_room" in types  # through the door: living-room walls


def test_panorama_views_at_headings():
    with SimEnv(SimConfig(camera=SPEC)) as env:
        house = demo_house()
        plant = next(o for o in house.objects if o.id == "plant_0")
        x, y = 2.0, 2.2
        bearing = math.atan2(plant.center[1] - y, plant.center[0] - x)
        env.reset(house, start=(x, y, bearing - math.radians(90.0)))   # plant at +90 deg
        pano = env.capture_panorama()
        assert len(pano.views) == 6 and pano.stamp == env.time
        assert [v.yaw_offset for v in pano.views] == pytest.approx([math.radians(h) for h in PANORAMA_HEADINGS_DEG])
        cols = []
        for view in pano.views:
            ids = [i for i, lab in view.labels.items() if lab.instance == "plant_0"]
            mask = view.semantic == ids[0] if ids else np.zeros_like(view.semantic, bool)
            cols.append(np.nonzero(mask)[1].mean() if mask.sum() > 30 else None)
        assert cols[1] is not None and abs(cols[1] - SPEC.cx) < 0.05 * SPEC.width   # centred in the 90 view
        # the 30- and 150-deg views see it 60 deg off-axis: outside a 79-deg HFoV
        assert cols[0] is None and cols[2] is None
        single = env.capture(math.radians(90.0))
        assert np.array_equal(single.semantic, pano.views[1].semantic)
        assert np.array_equal(single.rgb, pano.views[1].rgb)


def test_robot_not_in_its_own_view():
    with SimEnv(SimConfig(camera=CameraSpec(width=160, height=120, pitch_deg=-40.0))) as env:
        env.reset(demo_house(), start=(2.0, 2.2, 0.0))
        robot_id = env.robot.body + 1
        for yaw in (0.0, 2.0):
            view = env.capture(yaw)
            assert robot_id not in view.labels
            # the bottom row sees the floor at the distance the pitch predicts
            spec = view.spec
            ang = math.radians(-spec.pitch_deg) + math.atan((spec.height - 1 - spec.cy) / spec.fx)
            ground = spec.height_m / math.tan(ang)              # horizontal distance to the floor point
            z_expected = ground * math.cos(math.radians(-spec.pitch_deg)) + spec.height_m * math.sin(
                math.radians(-spec.pitch_deg))
            row = view.depth[-1, spec.width // 2 - 5: spec.width // 2 + 5]
            assert row == pytest.approx(max(z_expected, spec.min_depth), abs=0.02)


def _egl_available() -> bool:
    try:
        env = SimEnv(SimConfig(renderer="egl", camera=CameraSpec(width=64, height=48)))
        env.reset(demo_house())
        env.close()
        return True
    except RuntimeError:
        return False


def test_egl_renderer_agrees_with_tiny():
    if not _egl_available():
        pytest.skip("EGL renderer not available")
    views = {}
    for r in ("tiny", "egl"):
        with SimEnv(SimConfig(renderer=r, camera=SPEC)) as env:
            env.reset(demo_house(), start=POSES[1])
            views[r] = env.capture()
            views[r + "2"] = env.capture(0.0, 2)
    for r in ("tiny", "egl"):  # rendered at half the size: the full view's pixels at block centres
        full, half = views[r], views[r + "2"]
        assert half.spec == SPEC.scaled(2)
        block = full.depth.reshape(SPEC.height // 2, 2, SPEC.width // 2, 2)
        smooth = (block.max(axis=(1, 3)) - block.min(axis=(1, 3)) < 0.05) & (half.depth < SPEC.max_depth)
        assert smooth.mean() > 0.8
        assert np.median(np.abs(half.depth[smooth] - block.mean(axis=(1, 3))[smooth])) < 0.01
    a, b = views["tiny"], views["egl"]
    assert b.rgb.dtype == np.uint8 and b.depth.dtype == np.float32
    assert np.mean(a.semantic == b.semantic) > 0.97
    both = (a.depth < SPEC.max_depth) & (b.depth < SPEC.max_depth)
    assert np.median(np.abs(a.depth[both] - b.depth[both])) < 0.01


def test_egl_views_are_the_same_with_clears_clipped_to_them():
    """The scissor that confines the EGL plugin's clears to a view's pixels changes none of
    them, whatever size was rendered before (a larger view after a smaller one, and back)."""
    if not _egl_available():
        pytest.skip("EGL renderer not available")
    runs = []
    with SimEnv(SimConfig(renderer="egl", camera=SPEC)) as env:
        env.reset(demo_house(), start=POSES[1])
        cam = env._require()[2]
        # the first pass is a warm-up: a process's first EGL views differ from later ones in
        # a few dozen RGB pixels, clipped or not (measured)
        for clip in (False, True, False, True):
            cam.render_config = replace(cam.render_config, clip_clears=clip)
            runs.append([env.capture(0.0, 2), env.capture(), env.capture(1.0, 2), env.capture(2.0)])
        assert clip_gl_clears((SPEC.width, SPEC.height))  # the OpenGL library is found here
    for clipped in (runs[1], runs[3]):
        for a, b in zip(clipped, runs[2]):
            assert np.array_equal(a.rgb, b.rgb)
            assert np.array_equal(a.depth, b.depth)
            assert np.array_equal(a.semantic, b.semantic)


def test_second_egl_env_refused():
    if not _egl_available():
        pytest.skip("EGL renderer not available")
    with SimEnv(SimConfig(renderer="egl", camera=CameraSpec(width=64, height=48))) as env:
        env.reset(demo_house())
        with pytest.raises(RuntimeError, match="EGL"):
            SimEnv(SimConfig(renderer="egl")).reset(demo_house())


def test_auto_renderer_takes_egl_once_per_process_and_agrees(capfd):
    if not _egl_available():
        pytest.skip("EGL renderer not available")
    with SimEnv(SimConfig(camera=SPEC)) as first, SimEnv(SimConfig(camera=SPEC)) as second:
        first.reset(demo_house(), start=POSES[1])
        second.reset(demo_house(), start=POSES[1])
        assert (first.renderer, second.renderer) == ("egl", "tiny")  # one EGL client per process
        a, b = second.capture(), first.capture()
        from wmnav_sim.house.generator import generate_house

        first.reset(generate_house(0))
        first.reset(demo_house(), start=POSES[1])
        c = first.capture()  # after two rebuilds the plugin is loaded again and still renders
    assert "ven =" not in capfd.readouterr().out  # the plugin's printf()s stay out of our output
    for egl in (b, c):
        assert np.mean(a.semantic == egl.semantic) > 0.999  # room floors stay above the ground
        both = (a.depth < SPEC.max_depth) & (egl.depth < SPEC.max_depth)
        assert np.quantile(np.abs(a.depth[both] - egl.depth[both]), 0.99) < 0.005
    with SimEnv(SimConfig(camera=SPEC)) as again:
        again.reset(demo_house())
        assert again.renderer == "egl"  # released on close
