"""The brain's fast loop and the base's state on synthetic readings, without a base process:
a pose fix is applied at the odometry of its own instant, however late its state reaches the
brain (a busy brain reads one state in many), and the base stamps each fix with that odometry."""

from __future__ import annotations

import math
import threading
import time

import pytest
import zmq

from deploy_util import free_ports
from wmnav_plan.deploy import schema
from wmnav_plan.deploy.base_server import BaseServer, OdometryState
from wmnav_plan.deploy.brain import LinkRobot
from wmnav_plan.deploy.link import parse_endpoint
from wmnav_plan.estimation.ekf import PoseEKF
from wmnav_plan.interfaces import CameraSpec, Pose2D, PoseFix, RobotSpec

START = Pose2D(1.0, 2.0, 0.5)
"""World pose of the odometry frame's origin (where the base started)."""


def _world(odom: tuple[float, float, float]) -> Pose2D:
    c, s = math.cos(START.yaw), math.sin(START.yaw)
    x, y, yaw = odom
    return Pose2D(START.x + c * x - s * y, START.y + s * x + c * y, START.yaw + yaw)


def _state(seq: int, t: float, odom: tuple[float, float, float], fix: dict | None, v: float = 0.0,
           omega: float = 0.0) -> schema.Message:
    return schema.decode(schema.encode("state", {
        "base_session": "b", "seq": seq, "t": t, "odom": list(odom), "odom_seq": seq, "odom_t": t, "v": v,
        "omega": omega, "fix": fix, "contacts": 0, "estopped": False, "brain": "alive", "watchdog": {}}))


def _fix(seq: int, t: float, odom: tuple[float, float, float]) -> dict:
    """An exact fix (the true pose) measured at base time t, when the odometry read `odom`."""
    return schema.fix_to_dict(seq, t, PoseFix(_world(odom), 0.05, math.radians(3.0)), odom)


@pytest.fixture
def robot():
    r = LinkRobot(parse_endpoint(f"tcp://127.0.0.1:{free_ports()}"))  # nothing listens: no tick is sent
    ekf = PoseEKF()
    ekf.reset(START, 0.05, math.radians(3.0))
    r.attach(ekf)
    # as connect() leaves it: the first reading at t = 0, odometry at its origin, no fix used yet
    r._last_odom, r._last_odom_t, r._fix_seq = (0.0, 0.0, 0.0), 0.0, 0
    yield r
    r.close()


@pytest.mark.parametrize("move", [
    pytest.param(lambda t: (0.5 * t, 0.0, 0.0), id="driving 0.5 m/s"),
    pytest.param(lambda t: (0.0, 0.0, 1.5 * t), id="turning 1.5 rad/s"),
    pytest.param(lambda t: (math.sin(1.0 * t) / 2.0, (1.0 - math.cos(1.0 * t)) / 2.0, 1.0 * t), id="on an arc"),
])
def test_a_late_state_fix_corrects_the_pose_of_its_own_instant(robot, move):
    # the fix was measured at t = 0.1; the busy brain reads the next state only at t = 0.5
    robot._integrate(_state(24, 0.5, move(0.5), _fix(1, 0.1, move(0.1))))
    ekf, truth = robot.ekf, _world(move(0.5))
    assert ekf.n_accepted == 1 and ekf.n_rejected == 0  # an exact fix, seen late, is neither gated out
    e = ekf.pose
    assert math.hypot(e.x - truth.x, e.y - truth.y) < 1e-9  # ... nor pulls the pose back to where it was
    assert abs(math.remainder(e.yaw - truth.yaw, 2 * math.pi)) < 1e-9


def test_a_fix_is_used_once_and_the_odometry_goes_on_from_the_latest_state(robot):
    move = lambda t: (0.5 * t, 0.0, 0.0)  # noqa: E731
    fix = _fix(1, 0.1, move(0.1))
    robot._integrate(_state(24, 0.5, move(0.5), fix))
    robot._integrate(_state(48, 1.0, move(1.0), fix))  # the same fix again: only odometry
    assert robot.ekf.n_accepted == 1
    e, truth = robot.ekf.pose, _world(move(1.0))
    assert math.hypot(e.x - truth.x, e.y - truth.y) < 1e-9
    assert robot._last_odom == move(1.0) and robot._last_odom_t == 1.0


class _Hardware:
    """A base that drives straight at 0.5 m/s and has a fix at every reading."""

    spec = RobotSpec()
    camera = CameraSpec(width=16, height=12)

    def __init__(self) -> None:
        self.time = 0.0
        self.x = 0.0
        self._fix: PoseFix | None = None

    def advance(self, v: float, omega: float, dt: float) -> None:
        self.time += dt
        self.x += 0.5 * dt
        self._fix = PoseFix(_world((self.x, 0.0, 0.0)), 0.05, 0.05)

    def brake(self) -> None:
        pass

    def wheels_stopped(self) -> bool:
        return False

    def odometry(self) -> OdometryState:
        return OdometryState(self.time, (self.x, 0.0, 0.0), 0.5, 0.0, round(self.time * 48))

    def poll_fix(self) -> PoseFix | None:
        fix, self._fix = self._fix, None
        return fix

    contacts = 0

    def truth(self) -> Pose2D:
        return _world((self.x, 0.0, 0.0))

    def episode(self) -> None:
        return None

    def fault(self, name: str, seconds: float) -> bool:
        return False


def test_the_base_stamps_each_fix_with_the_odometry_of_its_instant():
    hw = _Hardware()
    port = free_ports()
    server = BaseServer(hw, parse_endpoint(f"tcp://127.0.0.1:{port}"))
    sent: list[schema.Message] = []
    real_send = server.pub.send_multipart
    server.pub.send_multipart = lambda frames, *a: (sent.append(schema.decode(frames)), real_send(frames, *a))
    try:
        for _ in range(3):
            server.tick()
    finally:
        server.close()
    assert [m["fix"]["seq"] for m in sent] == [1, 2, 3]
    for m in sent:
        assert m["fix"]["odom"] == m["odom"] and m["fix"]["t"] == m["t"]
        assert m["fix"]["pose"][:2] == pytest.approx(m["truth"][:2])


def test_connect_starts_the_ekf_at_its_fix_and_integrates_the_odometry_since():
    """The base's latest fix at connect is older than its latest odometry (here the robot
    moved 0.3 m since): the EKF, reset to the fix, reaches the current pose at the first tick."""
    port = free_ports()
    ctx = zmq.Context.instance()
    router, pub = ctx.socket(zmq.ROUTER), ctx.socket(zmq.PUB)
    for s in (router, pub):
        s.setsockopt(zmq.LINGER, 0)
    router.bind(f"tcp://127.0.0.1:{port}")
    pub.bind(f"tcp://127.0.0.1:{port + 2}")
    stop = threading.Event()
    state = schema.encode("state", {
        "base_session": "b", "seq": 60, "t": 1.25, "odom": [0.3, 0.0, 0.0], "odom_seq": 60, "odom_t": 1.25,
        "v": 0.0, "omega": 0.0, "fix": _fix(1, 0.65, (0.0, 0.0, 0.0)), "contacts": 0, "estopped": False,
        "brain": "alive", "watchdog": {}})

    def fake_base() -> None:
        while not stop.is_set():
            if router.poll(10):
                peer, *frames = router.recv_multipart()
                msg = schema.decode(frames)
                if msg.type == "hello":
                    router.send_multipart([peer, *schema.encode("hello_ack", {
                        "req": msg["req"], "base_session": "b", "robot": schema.spec_to_dict(RobotSpec()),
                        "camera": schema.spec_to_dict(CameraSpec(width=16, height=12)), "episode": None,
                        "panorama": "rig", "odometry_hz": 48.0})])
            pub.send_multipart(state)

    th = threading.Thread(target=fake_base, daemon=True)
    th.start()
    robot = LinkRobot(parse_endpoint(f"tcp://127.0.0.1:{port}"))
    try:
        first = robot.connect()
        ekf = PoseEKF()
        ekf.reset(first.pose_fix.pose, first.pose_fix.std_xy, first.pose_fix.std_yaw)
        robot.attach(ekf)
        assert first.pose_fix.pose == _world((0.0, 0.0, 0.0))
        seen = robot._state
        t_end = time.monotonic() + 10.0
        while robot._state is seen and time.monotonic() < t_end:  # until a tick reads a state
            time.sleep(0.01)
            robot._tick(False)
        assert robot._state is not seen
    finally:
        robot.close()
        stop.set()
        th.join()
        router.close(0)
        pub.close(0)
    e, truth = ekf.pose, _world((0.3, 0.0, 0.0))
    assert math.hypot(e.x - truth.x, e.y - truth.y) < 1e-9
