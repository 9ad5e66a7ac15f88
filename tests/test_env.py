"""Environment checker for SimEnv (Gymnasium-style): types, shapes, dtypes, contracts,
determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmnav_plan.interfaces import (
    CameraSpec, CameraView, Odometry, Panorama, Pose2D, PoseFix, Robot, RobotSpec, SemanticLabel, StepResult,
    VelocityCommand,
)
from wmnav_sim.env import SimConfig, SimEnv
from wmnav_sim.house.model import HouseError, HouseObject
from wmnav_sim.world.demo_house import box_house, demo_house
from wmnav_sim.world.sensors import OdometryNoise, PoseFixConfig

SMALL = CameraSpec(width=160, height=120)
NOISY = SimConfig(camera=SMALL, odometry=OdometryNoise(rate_std=0.1, rate_std_frac=0.02, scale_bias=(0.01, -0.01),
                                                       wheel_base_error=0.02),
                  pose_fix=PoseFixConfig(rate_hz=2.0, outlier_prob=0.1), seed=7)
COMMANDS = [VelocityCommand(0.3, 0.4 * math.sin(k / 5.0)) for k in range(25)]


@pytest.fixture(scope="module")
def env():
    e = SimEnv(NOISY)
    e.reset(demo_house())
    yield e
    e.close()


def _check_view(view: CameraView, spec: CameraSpec) -> None:
    assert isinstance(view, CameraView) and view.spec == spec
    assert view.rgb.dtype == np.uint8 and view.rgb.shape == (spec.height, spec.width, 3)
    assert view.depth.dtype == np.float32 and view.depth.shape == (spec.height, spec.width)
    assert np.all(np.isfinite(view.depth))
    assert view.depth.min() >= spec.min_depth and view.depth.max() <= spec.max_depth
    assert view.semantic is not None and view.semantic.dtype == np.int32
    assert view.semantic.shape == (spec.height, spec.width)
    ids = set(np.unique(view.semantic).tolist()) - {0}
    assert ids == set(view.labels)
    for lab in view.labels.values():
        assert isinstance(lab, SemanticLabel)
        assert lab.kind in ("object", "floor", "wall", "ceiling", "door")
        if lab.kind == "object":
            assert lab.category and lab.instance
    assert isinstance(view.yaw_offset, float)


def _check_result(r: StepResult) -> None:
    assert isinstance(r, StepResult)
    assert isinstance(r.time, float) and isinstance(r.contacts, int) and r.contacts >= 0
    assert isinstance(r.odometry, Odometry)
    assert len(r.odometry.delta) == 3 and all(isinstance(a, float) and math.isfinite(a) for a in r.odometry.delta)
    assert r.pose_fix is None or (isinstance(r.pose_fix, PoseFix) and isinstance(r.pose_fix.pose, Pose2D))


def test_commands_move_the_robot_as_the_stack_expects(env):
    """Commanded through the Robot protocol: a forward command drives along the heading (the
    odometry agrees with the ground truth), a turn command turns in place."""
    assert isinstance(env, Robot) and isinstance(env.spec, RobotSpec) and env.camera == SMALL
    env.reset(demo_house(), seed=3)
    s = env.ground_truth_pose()
    odo = sum(env.step(VelocityCommand(0.3, 0.0)).odometry.delta[0] for _ in range(20))  # 2 s
    p = env.ground_truth_pose()
    ahead = (p.x - s.x) * math.cos(s.yaw) + (p.y - s.y) * math.sin(s.yaw)
    aside = -(p.x - s.x) * math.sin(s.yaw) + (p.y - s.y) * math.cos(s.yaw)
    accel = 0.3 / env.spec.accel_max  # time to reach 0.3 m/s
    assert ahead == pytest.approx(0.3 * (2.0 - accel / 2), abs=0.05) and abs(aside) < 0.01
    assert abs(math.remainder(p.yaw - s.yaw, math.tau)) < 0.01
    assert odo == pytest.approx(ahead, abs=0.03)
    assert env.contact_count == 0
    for _ in range(20):
        env.step(VelocityCommand(0.0, 0.5))
    q = env.ground_truth_pose()
    assert 0.8 < math.remainder(q.yaw - p.yaw, math.tau) < 1.0  # counter-clockwise, rate-limited start
    assert math.hypot(q.x - p.x, q.y - p.y) < 0.1  # only the forward speed's ramp down


def test_reset_contract(env):
    r = env.reset(demo_house(), seed=3)
    _check_result(r)
    assert r.time == 0.0 and env.time == 0.0 and r.contacts == 0
    assert r.odometry.dt == 0.0 and r.odometry.delta == (0.0, 0.0, 0.0)
    assert r.pose_fix is not None                  # fixes on: one at t = 0
    gt = env.ground_truth_pose()
    assert (gt.x, gt.y, gt.yaw) == pytest.approx(demo_house().start, abs=1e-6)
    assert env.contact_count == 0 and env.contacts == []


def test_step_contract(env):
    env.reset(demo_house(), seed=3)
    times = []
    for cmd in COMMANDS[:10]:
        r = env.step(cmd)
        _check_result(r)
        assert r.odometry.dt == pytest.approx(env.spec.control_dt)
        times.append(r.time)
    assert np.diff(times) == pytest.approx(env.spec.control_dt)
    assert env.time == pytest.approx(1.0)
    assert abs(env.last_command[0]) <= env.spec.v_max and abs(env.last_command[1]) <= env.spec.omega_max


def test_command_clipping(env):
    env.reset(demo_house(), seed=3)
    env.step(VelocityCommand(10.0, -10.0))
    assert env.last_command == pytest.approx((0.1, -0.3))      # acceleration limits per period
    for _ in range(20):
        env.step(VelocityCommand(10.0, -10.0))
    assert env.last_command == pytest.approx((0.5, -1.5))      # speed limits
    with pytest.raises(ValueError, match="finite"):
        env.step(VelocityCommand(float("nan"), 0.0))


def test_capture_and_panorama_contract(env):
    env.reset(demo_house(), seed=3)
    env.step(VelocityCommand(0.2, 0.0))
    _check_view(env.capture(), SMALL)
    _check_view(env.capture(1.0), SMALL)
    pano = env.capture_panorama()
    assert isinstance(pano, Panorama) and len(pano.views) == 6 and pano.stamp == env.time
    for v in pano.views:
        _check_view(v, SMALL)
    t = env.time
    env.capture_panorama()
    assert env.time == t                            # rendering takes no sim time


def _run(config: SimConfig, seed: int | None = None, views: bool = True):
    out = {"odo": [], "fix": [], "gt": [], "rgb": [], "depth": [], "sem": []}
    with SimEnv(config) as e:
        r = e.reset(demo_house(), seed=seed)
        out["fix"].append(r.pose_fix)
        for k, cmd in enumerate(COMMANDS):
            r = e.step(cmd)
            out["odo"].append(r.odometry)
            out["fix"].append(r.pose_fix)
            out["gt"].append(e.ground_truth_pose())
            if views and k % 8 == 0:
                v = e.capture()
                out["rgb"].append(v.rgb)
                out["depth"].append(v.depth)
                out["sem"].append(v.semantic)
    return out


def test_deterministic_for_a_seed():
    a, b = _run(NOISY), _run(NOISY)
    assert a["odo"] == b["odo"] and a["fix"] == b["fix"] and a["gt"] == b["gt"]
    for key in ("rgb", "depth", "sem"):
        assert all(np.array_equal(x, y) for x, y in zip(a[key], b[key]))
    assert sum(f is not None for f in a["fix"]) >= 2


def test_different_seed_changes_noise_not_physics():
    a, c = _run(NOISY, views=False), _run(NOISY, seed=8, views=False)
    assert a["odo"] != c["odo"] and a["fix"] != c["fix"]
    assert a["gt"] == c["gt"]                       # the noise does not touch the physics


def test_interleaved_envs_are_independent():
    ref = _run(NOISY, views=False)
    e1, e2 = SimEnv(NOISY), SimEnv(NOISY)
    try:
        e1.reset(demo_house())
        e2.reset(box_house())
        odo = []
        for cmd in COMMANDS:
            odo.append(e1.step(cmd).odometry)
            e2.step(VelocityCommand(0.1, 0.5))
        assert odo == ref["odo"]
    finally:
        e1.close()
        e2.close()


def test_same_house_not_rebuilt_other_house_rebuilt(env):
    house = demo_house()
    env.reset(house)
    world, client = env.world, env.client
    env.step(VelocityCommand(0.3, 0.0))
    env.reset(demo_house(), start=(2.0, 2.2, 1.0))  # equal house: only the robot moves
    assert env.world is world and env.client == client
    assert env.time == 0.0 and env.ground_truth_pose().yaw == pytest.approx(1.0)
    env.reset(box_house())
    assert env.world is not world and env.house == box_house()
    env.reset(house)
    assert env.world is not world and len(env.world.objects) == len(house.objects)


def test_bad_starts_raise(env):
    house = demo_house()
    with pytest.raises(HouseError, match="outside"):
        env.reset(house, start=(-3.0, 1.0, 0.0))
    with pytest.raises(HouseError, match="collision with bed_0"):
        env.reset(house, start=(8.95, 2.0, 0.0))
    with pytest.raises(HouseError, match="collision"):
        env.reset(house, start=(5.9, 0.8, 0.0))     # overlapping the wall between living room and bedroom
    with pytest.raises(ValueError):
        env.reset(house, start=(float("nan"), 1.0, 0.0))
    env.reset(house)                                # still usable


def test_step_before_reset_and_after_close():
    e = SimEnv(SimConfig(camera=SMALL))
    with pytest.raises(RuntimeError, match="reset"):
        e.step(VelocityCommand(0.1, 0.0))
    with pytest.raises(RuntimeError, match="reset"):
        e.capture()
    e.reset(box_house())
    e.close()
    e.close()                                       # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        e.reset(box_house())


def test_contacts_reported_in_step_results():
    table = HouseObject("table_x", "table", (3.0, 2.0, 0.375), (0.8, 0.8, 0.75), 0.0, "r0")
    with SimEnv(SimConfig(camera=SMALL)) as e:
        e.reset(box_house(6.0, 4.0, (table,)), start=(1.5, 2.0, 0.0))
        per_step = [e.step(VelocityCommand(0.3, 0.0)).contacts for _ in range(50)]
        assert sum(per_step) == 1 == e.contact_count
        ev = e.contacts[0]
        assert ev.label.kind == "object" and ev.label.category == "table"
        assert ev.time == pytest.approx(0.1 * (per_step.index(1) + 1), abs=0.1)


def test_episode_reproducible_after_previous_episode():
    """An episode replays bit-for-bit whether or not the env ran (and crashed) before."""
    cmds = COMMANDS[:15]
    start = (2.0, 2.2, 0.3)

    def episode(e):
        e.reset(demo_house(), start=start, seed=1)
        return [(e.step(c).odometry, e.ground_truth_pose()) for c in cmds]

    with SimEnv(NOISY) as used, SimEnv(NOISY) as fresh:
        used.reset(demo_house())
        for _ in range(30):
            used.step(VelocityCommand(0.5, 0.0))     # drives into the bedroom wall
        assert used.contact_count >= 1
        assert episode(used) == episode(fresh)
