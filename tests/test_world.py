"""The pybullet world: building houses, furniture proxies, robot driving and contacts."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from shapely.geometry import Polygon

from wmnav_plan.interfaces import Pose2D, RobotSpec, VelocityCommand
from wmnav_sim.env import SimConfig, SimEnv
from wmnav_sim.house.model import DISTRACTOR_CATEGORIES, GOAL_CATEGORIES, HouseObject, Wall
from wmnav_sim.world.builder import build_house, triangulate, wall_pieces, wall_side
from wmnav_sim.world.demo_house import box_house, demo_house
from wmnav_sim.world.furniture import proxy_parts
from wmnav_sim.world.robot import clip_command


@pytest.fixture
def client():
    c = p.connect(p.DIRECT)
    yield c
    p.disconnect(c)


def _build(client: int, house, seed: int = 0):
    d = tempfile.mkdtemp(prefix="wmnav_test_")
    return build_house(house, client, Path(d), seed=seed)


# -- geometry helpers ------------------------------------------------------------------------
def test_triangulate_nonconvex_room_covers_polygon():
    poly = Polygon(demo_house().room("living").polygon)  # L-shaped
    tris = triangulate(poly)
    assert sum(Polygon(t).area for t in tris) == pytest.approx(poly.area, rel=1e-9)
    for t in tris:  # CCW: normals point up
        (x0, y0), (x1, y1), (x2, y2) = t
        assert (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0) > 0
        assert poly.buffer(1e-9).contains(Polygon(t))


def test_wall_pieces_split_at_openings_with_lintel():
    w = Wall("w", None, (0.0, 0.0), (5.0, 0.0), ((1.0, 2.0, 2.1), (3.0, 3.9, 2.0)))
    pieces = wall_pieces(w, 2.7)
    assert pieces == [(0.0, 1.0, 0.0, 2.7), (1.0, 2.0, 2.1, 2.7), (2.0, 3.0, 0.0, 2.7), (3.0, 3.9, 2.0, 2.7),
                      (3.9, 5.0, 0.0, 2.7)]
    full = Wall("w", None, (0.0, 0.0), (2.0, 0.0), ((0.0, 2.0, 3.0),))  # opening taller than the wall
    assert wall_pieces(full, 2.7) == []


def test_wall_face_on_its_room_side(client):
    house = demo_house()
    world = _build(client, house)
    for wall in house.walls:
        side = wall_side(wall, house)
        lo, hi = p.getAABB(world.walls[wall.id], physicsClientId=client)
        mid = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2])
        seg_mid = (np.array(wall.p0) + np.array(wall.p1)) / 2
        u = (np.array(wall.p1) - np.array(wall.p0)) / wall.length
        normal = np.array([-u[1], u[0]])
        off = float((mid - seg_mid) @ normal)
        assert off == pytest.approx(side * house.wall_thickness / 4, abs=2e-3), wall.id
        # the room is on that side
        probe = seg_mid + side * normal * 0.2
        assert Polygon(house.room(wall.room_id).polygon).contains(Polygon([probe, probe + 1e-3, probe + [0, 1e-3]]))


def test_build_labels_every_body(client):
    house = demo_house()
    world = _build(client, house)
    assert set(world.floors) == {r.id for r in house.rooms}
    assert set(world.walls) == {w.id for w in house.walls}
    assert set(world.objects) == {o.id for o in house.objects}
    for o in house.objects:
        lab = world.labels[world.objects[o.id]]
        assert (lab.kind, lab.category, lab.instance) == ("object", o.category, o.id)
        assert lab.room_type == house.room(o.room_id).type
        # the body's box matches the object's box (proxies fill it: within 2 cm of each face)
        lo, hi = p.getAABB(world.objects[o.id], physicsClientId=client)
        fp = np.array(o.footprint())
        assert lo[0] >= fp[:, 0].min() - 0.02 and hi[0] <= fp[:, 0].max() + 0.02
        assert lo[2] >= o.z_range[0] - 0.02 and hi[2] <= o.z_range[1] + 0.02
    for r in house.rooms:
        assert world.labels[world.floors[r.id]].room_type == r.type
    for w in house.walls:
        lab = world.labels[world.walls[w.id]]
        assert lab.kind == "wall" and lab.room_type == house.room(w.room_id).type
    assert world.labels[world.ceiling].kind == "ceiling"
    # static: mass 0
    for b in world.obstacles:
        assert p.getDynamicsInfo(b, -1, physicsClientId=client)[0] == 0.0


@pytest.mark.parametrize("category", GOAL_CATEGORIES + DISTRACTOR_CATEGORIES)
def test_proxy_parts_stay_in_bbox(category):
    rng = np.random.default_rng(3)
    for size in [(2.0, 2.1, 1.0), (0.5, 0.5, 0.9), (1.2, 0.1, 0.7), (0.4, 0.7, 0.8), (1.0, 0.3, 1.6)]:
        parts = proxy_parts(category, size, rng)
        assert parts
        half = np.array(size) / 2
        for q in parts:
            assert q.shape in ("box", "cylinder", "sphere")
            assert np.all(np.abs(q.pos) + np.array(q.half_extents) <= half + 1e-9), (category, size, q)
            assert all(0.0 <= c <= 1.0 for c in q.rgba)


def test_proxy_shapes_by_category():
    rng = np.random.default_rng(0)
    bed = proxy_parts("bed", (1.6, 2.0, 1.0), rng)
    tallest = max(bed, key=lambda q: q.pos[2] + q.half_extents[2])
    assert tallest.pos[1] > 0.8  # headboard at +y
    sofa = proxy_parts("sofa", (2.0, 0.9, 0.85), rng)
    back = max(sofa, key=lambda q: q.pos[2] + q.half_extents[2])
    assert back.pos[1] > 0.2 and back.half_extents[0] == pytest.approx(1.0)
    toilet = proxy_parts("toilet", (0.4, 0.7, 0.8), rng)
    assert any(q.shape == "cylinder" for q in toilet)
    tank = max(toilet, key=lambda q: q.pos[2] + q.half_extents[2])
    assert tank.shape == "box" and tank.pos[1] > 0.2
    chair = proxy_parts("chair", (0.5, 0.5, 0.9), rng)
    assert len(chair) == 6
    assert max(chair, key=lambda q: q.pos[2]).pos[1] > 0.2  # back at +y
    plant = proxy_parts("plant", (0.5, 0.5, 1.1), rng)
    assert plant[0].shape == "cylinder" and all(q.shape == "sphere" for q in plant[1:])
    tv_tall = proxy_parts("tv_monitor", (1.2, 0.3, 1.0), rng)
    tv_flat = proxy_parts("tv_monitor", (1.2, 0.08, 0.6), rng)
    assert len(tv_tall) > len(tv_flat)  # stand only when tall enough
    screen = min(tv_flat, key=lambda q: q.pos[1])
    assert screen.rgba != tv_flat[0].rgba  # display facing -y differs from the bezel


def test_build_deterministic_for_seed():
    house = demo_house()
    worlds = []
    for seed in (5, 5, 6):
        c = p.connect(p.DIRECT)
        try:
            w = _build(c, house, seed=seed)
            shapes = {oid: p.getVisualShapeData(b, physicsClientId=c) for oid, b in w.objects.items()}
            worlds.append(({oid: w.colors[b] for oid, b in w.objects.items()}, shapes,
                           {k: w.labels[b] for k, b in w.walls.items()}))
        finally:
            p.disconnect(c)
    assert worlds[0] == worlds[1]
    assert worlds[0][0] != worlds[2][0]          # another seed: other colours
    assert worlds[0][2] == worlds[2][2]          # same structure


# -- robot -----------------------------------------------------------------------------------
def test_clip_command_limits():
    spec = RobotSpec()
    assert clip_command(VelocityCommand(5.0, -9.0), (0.0, 0.0), spec) == pytest.approx((0.1, -0.3))
    assert clip_command(VelocityCommand(5.0, 9.0), (0.45, 1.4), spec) == pytest.approx((0.5, 1.5))
    assert clip_command(VelocityCommand(-0.2, 0.0), (0.0, 0.0), spec) == pytest.approx((-0.1, 0.0))
    with pytest.raises(ValueError):
        clip_command(VelocityCommand(float("nan"), 0.0), (0.0, 0.0), spec)


@pytest.fixture(scope="module")
def open_env():
    env = SimEnv(SimConfig())
    env.reset(box_house(10.0, 10.0), start=(2.0, 5.0, 0.0))
    yield env
    env.close()


def _drive(env, v, w, steps):
    for _ in range(steps):
        env.step(VelocityCommand(v, w))


def test_drives_straight_at_commanded_speed(open_env):
    env = open_env
    env.reset(env.house, start=(2.0, 5.0, 0.0))
    _drive(env, 0.4, 0.0, 10)                    # ramp up (0.1 m/s per 0.1 s)
    a, t0 = env.ground_truth_pose(), env.time
    _drive(env, 0.4, 0.0, 30)
    b = env.ground_truth_pose()
    speed = math.hypot(b.x - a.x, b.y - a.y) / (env.time - t0)
    assert speed == pytest.approx(0.4, rel=0.01)
    assert abs(b.yaw) < math.radians(0.5) and abs(b.y - 5.0) < 0.01
    v, w = env.robot.velocity()
    assert v == pytest.approx(0.4, rel=0.01) and abs(w) < 0.01


def test_turns_at_commanded_rate(open_env):
    env = open_env
    env.reset(env.house, start=(5.0, 5.0, 0.0))
    _drive(env, 0.0, 1.0, 5)
    yaw0, t0 = env.ground_truth_pose().yaw, env.time
    _drive(env, 0.0, 1.0, 20)
    p1 = env.ground_truth_pose()
    rate = ((p1.yaw - yaw0 + math.pi) % (2 * math.pi) - math.pi) / (env.time - t0)
    assert rate == pytest.approx(1.0, rel=0.02)
    assert math.hypot(p1.x - 5.0, p1.y - 5.0) < 0.01  # in place


def test_drives_arc(open_env):
    env = open_env
    env.reset(env.house, start=(5.0, 3.0, 0.0))
    _drive(env, 0.3, 0.5, 10)
    a, t0 = env.ground_truth_pose(), env.time
    _drive(env, 0.3, 0.5, 20)
    b = env.ground_truth_pose()
    dt = env.time - t0
    # constant-curvature arc of radius v/omega = 0.6 m
    dyaw = 0.5 * dt
    r = 0.6
    ex = a.x + r * (math.sin(a.yaw + dyaw) - math.sin(a.yaw))
    ey = a.y - r * (math.cos(a.yaw + dyaw) - math.cos(a.yaw))
    assert math.hypot(b.x - ex, b.y - ey) < 0.01
    assert (b.yaw - a.yaw) == pytest.approx(dyaw, abs=0.01)


def test_contact_counted_once_when_driving_into_wall(open_env):
    env = open_env
    env.reset(env.house, start=(8.8, 5.0, 0.0))  # 1.2 m from the wall at x = 10
    hits = 0
    for _ in range(60):                          # 6 s: reaches the wall and keeps pushing
        hits += env.step(VelocityCommand(0.3, 0.0)).contacts
    assert hits == 1 and env.contact_count == 1
    ev = env.contacts[0]
    assert ev.label.kind == "wall" and 3.0 < ev.time < 6.0
    pose = env.ground_truth_pose()
    assert pose.x == pytest.approx(10.0 - 0.05 - 0.18, abs=0.02)  # stopped by the face (t/2 = 5 cm)
    # back off and hit again: a second event
    _drive(env, -0.3, 0.0, 15)
    for _ in range(30):
        env.step(VelocityCommand(0.3, 0.0))
    assert env.contact_count == 2


def test_contact_with_furniture_names_object():
    chair = HouseObject("chair_x", "chair", (3.0, 2.0, 0.45), (0.5, 0.5, 0.9), 0.0, "r0")
    with SimEnv() as env:
        env.reset(box_house(6.0, 4.0, (chair,)), start=(1.5, 2.0, 0.0))
        for _ in range(60):
            env.step(VelocityCommand(0.3, 0.0))
        assert env.contact_count == 1
        assert env.contacts[0].label.instance == "chair_x"
        assert env.ground_truth_pose().x < 3.0 - 0.25 - 0.17


def test_robot_reset_pose(open_env):
    env = open_env
    env.reset(env.house, start=(3.0, 4.0, 2.0))
    pose = env.ground_truth_pose()
    assert (pose.x, pose.y, pose.yaw) == pytest.approx((3.0, 4.0, 2.0), abs=1e-6)
    _drive(env, 0.0, 0.0, 10)  # at rest it stays put
    p2 = env.ground_truth_pose()
    assert math.hypot(p2.x - 3.0, p2.y - 4.0) < 1e-3 and abs(p2.yaw - 2.0) < 1e-3
    assert isinstance(pose, Pose2D)


# -- other house sources -----------------------------------------------------------------------
def _other_houses():
    """Four generated houses and four of the ProcTHOR houses shipped with wmnav_sim: always
    there, so every case runs on every machine."""
    from wmnav_sim.house.generator import generate_house

    out = [(f"gen{s}", lambda s=s: generate_house(s)) for s in range(4)]
    from wmnav_sim.house.io import load_house
    from wmnav_sim.house.shipped import shipped_names
    out += [(n, lambda n=n: load_house(f"procthor:{n}")) for n in shipped_names()[:4]]
    return out


@pytest.mark.parametrize("name,make", _other_houses())
def test_generated_and_procthor_houses_build_and_drive(name, make):
    house = make()  # the shipped houses are ones the importer accepts: a rejection is a failure
    from wmnav_plan.interfaces import CameraSpec
    with SimEnv(SimConfig(camera=CameraSpec(width=96, height=72))) as env:
        env.reset(house)             # the house's start is free in the physics too
        w = env.world
        assert len(w.floors) == len(house.rooms) and len(w.objects) == len(house.objects)
        pano = env.capture_panorama()
        kinds = {lab.kind for v in pano.views for lab in v.labels.values()}
        assert "floor" in kinds and "wall" in kinds
        floor_types = {lab.room_type for v in pano.views for lab in v.labels.values() if lab.kind == "floor"}
        assert floor_types & {r.type for r in house.rooms}
        start = env.ground_truth_pose()
        for _ in range(10):
            env.step(VelocityCommand(0.0, 1.0))
        assert math.hypot(env.ground_truth_pose().x - start.x, env.ground_truth_pose().y - start.y) < 0.01
