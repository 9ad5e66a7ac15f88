"""Faults of the deployment link on loopback, against a real `wmnav-plan base` process:
kill -9 of a moving brain, a dropped and restored link, frozen odometry, a flood of commands
and garbage, e-stop, a brain before its base, a base of another schema version.

Times are taken on the base's side (its watchdog stamps when the wheels were measured at
zero); bounds here are generous (the 200 ms figure is bench/deploy.py's)."""

from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np
import pytest
import zmq

from deploy_util import BaseProcess, Client, Proxy, RawBrain, free_ports, kill9, start_turning_brain, state_once
from wmnav_plan.cli.main import main
from wmnav_plan.deploy import schema
from wmnav_plan.deploy.brain import BrainConfig, LinkRobot
from wmnav_plan.deploy.link import parse_endpoint
from wmnav_plan.estimation.ekf import PoseEKF
from wmnav_plan.interfaces import RobotInterrupted, VelocityCommand


slow = pytest.mark.slow


@pytest.fixture(scope="module")
def base():
    port = free_ports()
    with BaseProcess(port) as b:
        yield b


def _brain(port: int, **cfg) -> LinkRobot:
    robot = LinkRobot(parse_endpoint(f"tcp://127.0.0.1:{port}"), BrainConfig(**cfg))
    first = robot.connect()
    ekf = PoseEKF()
    ekf.reset(first.pose_fix.pose, 0.05, 0.05)
    robot.attach(ekf)
    robot.start()
    return robot


def _turn(robot: LinkRobot, seconds: float, omega: float = 1.0) -> None:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        robot.step(VelocityCommand(0.0, omega))


@slow
def test_kill9_brain_mid_move_stops_the_wheels(base):
    proc = start_turning_brain(base)
    try:
        assert abs(state_once(base.port)["omega"]) >= 0.8, "the brain never got the base turning"
        t_kill = kill9(proc)
        time.sleep(1.0)
        c = Client(base.port)
        stats = c.stats()
        c.close()
    finally:
        proc.kill()
        proc.wait()
    stops = [s for s in stats["watchdog"]["stops"] if s["t"] >= t_kill - 0.05 and s["moving"]]
    assert stops and stops[0]["event"] == "command_timeout"
    assert stops[0]["t_zero"] is not None
    latency = stops[0]["t_zero"] - t_kill
    # generous: a loaded 2-core machine starves the base's loop (bench/deploy.py gives the figure)
    assert 0 < latency < 1.5, f"wheels at zero {latency * 1e3:.0f} ms after the kill"
    assert abs(state_once(base.port)["omega"]) < 0.02


@slow
def test_link_drop_then_restore_interrupts_and_resumes(base, caplog):
    lport = free_ports()
    proxy = Proxy(lport, base.port)
    robot = _brain(lport, link_timeout_s=8.0)
    c = Client(base.port)
    try:
        _turn(robot, 1.0)
        before = c.stats()["watchdog"]["events"]
        threading.Timer(0.2, proxy.cut, args=(2.0,)).start()
        with caplog.at_level(logging.WARNING, logger="wmnav_plan.deploy.brain"):
            with pytest.raises(RobotInterrupted, match="link down"):
                _turn(robot, 8.0)
        assert robot.faults.get("link_down", 0) >= 1
        assert "holding the base: link down" in caplog.text
        after = c.stats()["watchdog"]["events"]
        assert after["command_timeout"] > before["command_timeout"]
        assert after["heartbeat_lost"] > before["heartbeat_lost"]
        _turn(robot, 1.0, omega=-1.0)  # re-synchronised: it drives again
        assert state_once(base.port)["omega"] < -0.5
    finally:
        robot.close()
        proxy.close()
        c.close()


@slow
def test_frozen_odometry_holds_the_base_and_says_why(base, caplog):
    robot = _brain(base.port, link_timeout_s=8.0)
    c = Client(base.port)
    try:
        _turn(robot, 1.0)
        assert c.request("sim_fault", fault="freeze_odometry", seconds=1.5).type == "ack"
        with caplog.at_level(logging.WARNING, logger="wmnav_plan.deploy.brain"):
            with pytest.raises(RobotInterrupted, match="odometry frozen"):
                _turn(robot, 8.0)
        assert "holding the base: odometry frozen" in caplog.text
        assert robot.faults.get("odometry_frozen", 0) >= 1
        assert abs(state_once(base.port)["omega"]) < 0.05  # held while frozen
        assert c.request("sim_fault", fault="melt_wheels", seconds=1.0).type == "error"
    finally:
        robot.close()
        c.close()


@slow
def test_flood_of_commands_and_garbage_is_rejected_at_loop_rate(base):
    c = Client(base.port)
    ctx = zmq.Context.instance()
    push = ctx.socket(zmq.PUSH)
    push.setsockopt(zmq.LINGER, 0)
    push.connect(f"tcp://127.0.0.1:{base.port + 1}")
    dealer = ctx.socket(zmq.DEALER)
    dealer.setsockopt(zmq.LINGER, 0)
    dealer.connect(base.url)
    try:
        b0 = c.stats()
        tb = time.monotonic()
        time.sleep(1.0)  # the loop's rate on this machine now, without a flood
        s0, st0 = c.stats(), state_once(base.port)
        base_rate = (s0["ticks"] - b0["ticks"]) / (time.monotonic() - tb)
        rng = np.random.default_rng(1)
        t0 = time.monotonic()
        for i in range(3000):
            junk = rng.bytes(int(rng.integers(1, 300)))
            dealer.send_multipart([junk])
            push.send_multipart([junk] if i % 3 else schema.encode(
                "cmd", {"session": "intruder", "seq": i, "base_t": st0["t"], "v": 0.5, "omega": 1.5}))
            if i % 500 == 0:
                dealer.send_multipart(schema.encode("hb", {"session": "x", "seq": i})[:1] + [b"stray"])
        time.sleep(1.0)
        # the command socket conflates (the loop reads only the newest message), so a flood
        # can hide every intruder command behind junk: offer a few more on their own
        for i in range(5):
            push.send_multipart(schema.encode(
                "cmd", {"session": "intruder", "seq": 10_000 + i, "base_t": st0["t"], "v": 0.5, "omega": 1.5}))
            time.sleep(0.1)
        elapsed = time.monotonic() - t0
        s1, st1 = c.stats(), state_once(base.port)
    finally:
        push.close(0)
        dealer.close(0)
        c.close()
    rej0, rej1 = s0["watchdog"]["rejected"], s1["watchdog"]["rejected"]
    assert rej1["malformed"] - rej0["malformed"] > 100
    assert rej1["foreign"] + rej1["no_brain"] > rej0["foreign"] + rej0["no_brain"]
    assert np.hypot(st1["truth"][0] - st0["truth"][0], st1["truth"][1] - st0["truth"][1]) < 0.01
    # nor turned it (the state's v and omega are the noisy wheel odometry: ~0.01 rad/s at rest)
    assert abs(math.remainder(st1["truth"][2] - st0["truth"][2], 2 * math.pi)) < 0.01
    # the loop went on at a good part of the rate it had just before (a loaded machine slows both)
    assert (s1["ticks"] - s0["ticks"]) / elapsed > 0.3 * base_rate


@slow
def test_estop_refuses_motion_until_reset(base):
    b = RawBrain(base.port, "estop-test")
    c = Client(base.port)
    try:
        b.hello()
        assert abs(b.drive(0.0, 1.0, 1.0)["omega"]) > 0.5
        ack = c.request("estop", reason="test")
        assert ack.type == "ack" and ack["estopped"] is True
        before = c.stats()["watchdog"]
        st = b.drive(0.0, 1.0, 1.0)
        after = c.stats()["watchdog"]
        assert st["estopped"] and abs(st["omega"]) < 0.02
        assert after["rejected"]["estopped"] > before["rejected"]["estopped"]
        assert after["applied_after_estop"] == 0 and after["applied"] == before["applied"]
        assert c.request("reset").type == "ack"
        assert abs(b.drive(0.0, 1.0, 1.0)["omega"]) > 0.5
        b.drive(0.0, 0.0, 0.5)
    finally:
        b.close()
        c.close()


def test_brain_before_base_exits_2_with_one_line(capsys, tmp_path):
    port = free_ports()
    rc = main(["deploy", "--base", f"tcp://127.0.0.1:{port}", "--connect-timeout", "1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert err.startswith("wmnav-plan deploy: no base answered at") and "Traceback" not in err


def test_base_of_another_schema_version_exits_2(capsys, tmp_path):
    port = free_ports()
    ctx = zmq.Context.instance()
    router = ctx.socket(zmq.ROUTER)
    router.setsockopt(zmq.LINGER, 0)
    router.bind(f"tcp://127.0.0.1:{port}")
    stop = threading.Event()

    def fake_base() -> None:
        while not stop.is_set():
            if router.poll(50):
                peer, *_ = router.recv_multipart()
                router.send_multipart([peer, *schema.encode("ack", {"req": 1, "what": "x", "estopped": False},
                                                            version=1)])

    th = threading.Thread(target=fake_base, daemon=True)
    th.start()
    try:
        rc = main(["deploy", "--base", f"tcp://127.0.0.1:{port}", "--connect-timeout", "3",
                   "--out", str(tmp_path / "o")])
    finally:
        stop.set()
        th.join()
        router.close(0)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "speaks schema version 1, this brain speaks 2" in err


def test_bad_addresses_exit_2(capsys):
    assert main(["deploy", "--base", "udp://nowhere"]) == 2
    assert main(["base", "--bind", "tcp://127.0.0.1:99999"]) == 2
    err = capsys.readouterr().err
    assert "tcp://HOST:PORT" in err and "port must be" in err


@slow
def test_capture_at_a_scale_and_a_bad_scale_refused(base):
    """`capture(yaw, scale)` through the link: the base renders the view at 1/scale of the
    camera's resolution (the full view's depth at block centres); a scale that does not divide
    the image is answered with a malformed-request error, and the base keeps serving."""
    robot = _brain(base.port)
    c = Client(base.port)
    try:
        full = robot.capture(0.0)
        half = robot.capture(0.0, 2)
        err = c.request("capture", yaw_offset=0.0, scale=7)
        again = robot.capture(0.0, 2)
    finally:
        robot.close()
        c.close()
    spec = robot.camera
    assert half.spec == spec.scaled(2) and half.depth.shape == (spec.height // 2, spec.width // 2)
    block = full.depth.reshape(spec.height // 2, 2, spec.width // 2, 2)
    smooth = (block.max(axis=(1, 3)) - block.min(axis=(1, 3)) < 0.05) & (half.depth < spec.max_depth)
    assert smooth.mean() > 0.5
    assert np.median(np.abs(half.depth[smooth] - block.mean(axis=(1, 3))[smooth])) < 0.02
    assert err.type == "error" and err["code"] == "malformed" and "scale" in err["message"]
    assert again.depth.shape == half.depth.shape


def test_brain_downscales_a_full_size_answer_to_a_scaled_capture():
    """A base that ignores `scale` (an older one) answers at full size: the brain's capture
    still returns the view at the asked scale, and asks with the scale field only above 1."""
    from wmnav_plan.interfaces import CameraSpec

    spec = CameraSpec(width=64, height=48)
    depth = np.arange(48 * 64, dtype=np.float32).reshape(48, 64) / 1000.0
    asked: list[dict] = []

    def answer(type_, fields, expect):
        asked.append(dict(fields))
        buffers = {"rgb": np.zeros((48, 64, 3), np.uint8), "depth": depth}
        return schema.Message("view", {"req": 1, "yaw_offset": fields["yaw_offset"], "stamp": 0.0, "labels": {}}, buffers)

    robot = LinkRobot.__new__(LinkRobot)  # no link: only the capture logic is under test
    robot.camera = spec
    robot._camera_request = answer
    v = robot.capture(0.25, 2)
    assert v.spec == spec.scaled(2) and v.depth[5, 7] == depth[11, 15] and v.yaw_offset == 0.25
    assert robot.capture(0.0).spec == spec
    assert asked == [{"yaw_offset": 0.25, "scale": 2}, {"yaw_offset": 0.0}]


def test_base_downscales_a_camera_that_cannot_capture_smaller():
    """BaseHardware.capture may return its full view for a scaled request: the server sends
    it downscaled; a hardware that honours the scale is passed through; scale 1 never passes
    a scale to the hardware."""
    from wmnav_plan.deploy.base_server import BaseServer
    from wmnav_plan.interfaces import CameraSpec, CameraView

    spec = CameraSpec(width=64, height=48)
    depth = np.arange(48 * 64, dtype=np.float32).reshape(48, 64) / 1000.0
    calls: list[tuple] = []

    class FullOnly:
        camera = spec

        def capture(self, yaw_offset, *scale):
            calls.append(scale)
            return CameraView(np.zeros((48, 64, 3), np.uint8), depth, yaw_offset, spec)

    class Honours(FullOnly):
        def capture(self, yaw_offset, *scale):
            calls.append(scale)
            return CameraView(np.zeros((24, 32, 3), np.uint8), depth[:24, :32].copy(), yaw_offset, spec.scaled(2))

    srv = BaseServer.__new__(BaseServer)  # no sockets: only the render path is under test
    srv.renders = 0
    srv.hw = FullOnly()
    v = srv._render(0.5, 2)
    assert v.spec == spec.scaled(2) and v.depth[3, 4] == depth[7, 9]
    assert srv._render(0.5).spec == spec
    srv.hw = Honours()
    assert srv._render(0.0, 2).depth[0, 0] == depth[0, 0]
    assert calls == [(2,), (), (2,)] and srv.renders == 3
