"""Issue 14: only the brain may drive the base. CurveZMQ keys, the allow-list, the pinned base
key, loopback by default, and attacks on loopback: no key, a wrong key, a key not allowed, a
replayed or malformed command, a wrong pinned base key. Secrets never leak."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import time

import pytest
import zmq

from deploy_util import ROOT, BaseProcess, Client, RawBrain, cli, free_ports
from wmnav_plan.cli.main import main
from wmnav_plan.deploy import schema
from wmnav_plan.deploy.brain import BrainConfig, LinkRobot
from wmnav_plan.deploy.link import LinkError, parse_endpoint
from wmnav_plan.deploy.security import CurveClient, CurveServer, make_keys
from wmnav_plan.estimation.ekf import PoseEKF
from wmnav_plan.interfaces import VelocityCommand


def _secrets(keys) -> list[str]:
    out = []
    for p in keys.rglob("*.key_secret"):
        for line in p.read_text().splitlines():
            if "secret-key" in line:
                out.append(line.split('"')[1])
    return out


def test_keys_command_writes_private_secrets(tmp_path, capsys):
    assert main(["keys", "--out", str(tmp_path / "k")]) == 0
    printed = capsys.readouterr().out
    for rel in ("base/base.key", "base/base.key_secret", "base/allowed/brain.key", "brain/brain.key",
                "brain/brain.key_secret", "brain/base.key"):
        assert (tmp_path / "k" / rel).is_file(), rel
    for p in (tmp_path / "k").rglob("*.key_secret"):
        assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert stat.S_IMODE((tmp_path / "k" / "brain").stat().st_mode) == 0o700
    secrets = _secrets(tmp_path / "k")
    assert len(secrets) == 2 and not any(s in printed for s in secrets)
    # the pair and the pin match
    srv, cli_ = CurveServer(tmp_path / "k" / "base"), CurveClient(tmp_path / "k" / "brain")
    assert cli_.server_public == srv.public
    assert main(["keys", "--out", str(tmp_path / "k")]) == 2
    assert "already holds keys" in capsys.readouterr().err


def test_key_file_errors_name_the_file_not_the_key(tmp_path):
    keys = make_keys(tmp_path / "k")
    secret = _secrets(tmp_path / "k")
    p = keys["brain"] / "brain.key_secret"
    os.chmod(p, 0o644)
    with pytest.raises(LinkError, match="readable by others") as e:
        CurveClient(keys["brain"])
    assert not any(s in str(e.value) for s in secret)
    os.chmod(p, 0o600)
    p.write_text(p.read_text().replace("secret-key", "secret-kex"))
    with pytest.raises(LinkError, match="not a CurveZMQ secret certificate") as e:
        CurveClient(keys["brain"])
    assert not any(s in str(e.value) for s in secret)
    for f in keys["allowed"].glob("*.key"):
        f.unlink()
    with pytest.raises(LinkError, match="holds no"):
        CurveServer(keys["base"])


def test_non_loopback_without_keys_is_refused(capsys):
    port = free_ports()
    assert main(["base", "--bind", f"tcp://0.0.0.0:{port}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "refusing to bind 0.0.0.0 without keys" in err
    assert main(["deploy", "--base", f"tcp://192.0.2.1:{port}"]) == 2
    assert "refusing to talk to 192.0.2.1 without keys" in capsys.readouterr().err


@pytest.mark.slow
def test_insecure_bind_is_logged_loudly():
    port = free_ports()
    r = subprocess.run(cli("base", "--bind", f"tcp://0.0.0.0:{port}", "--insecure", "--size", "160x120",
                           "--duration", "1"), capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr[-500:]
    assert "INSECURE" in r.stderr and "WITHOUT authentication" in r.stderr
    assert "NO AUTHENTICATION" in r.stdout


@pytest.fixture(scope="module")
def curve(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys")
    keys = make_keys(d / "k")
    port = free_ports()
    with BaseProcess(port, "--keys", str(keys["base"])) as base:
        yield base, keys, d


def _allowed(keys) -> CurveClient:
    return CurveClient(keys["brain"])


def _base_figures(port, keys) -> tuple[dict, schema.Message]:
    c = Client(port, _allowed(keys))
    try:
        return c.stats(), state_once_secure(port, keys)
    finally:
        c.close()


def state_once_secure(port, keys) -> schema.Message:
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.SUB)
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.SUBSCRIBE, b"")
    _allowed(keys).client(s)
    s.connect(f"tcp://127.0.0.1:{port + 2}")
    try:
        assert s.poll(5000), "no state through CurveZMQ"
        return schema.decode(s.recv_multipart())
    finally:
        s.close(0)


def _attacker(port, security, seconds=1.5) -> tuple[bool, bool]:
    """A client that says hello and pushes turn commands; (got a reply, saw state)."""
    b = RawBrain(port, "attacker", security)
    try:
        try:
            b.hello(timeout=seconds)
            replied = True
        except TimeoutError:
            replied = False
        for k in range(20):
            try:
                b.send(1.0, 1.5, 0.0, seq=10 + k)
            except zmq.Again:  # no connection to send on: refused
                break
            time.sleep(0.02)
        saw = bool(b.sub.poll(300))
        return replied, saw
    finally:
        b.close()


class _Keys:
    """A valid CurveZMQ key pair that is not on the allow-list, pinning the real base key."""

    def __init__(self, server_public: bytes, public: bytes | None = None) -> None:
        pub, sec = zmq.curve_keypair()
        self.public, self._secret, self.server_public = public or pub, sec, server_public

    def client(self, sock) -> None:
        sock.curve_secretkey = self._secret
        sock.curve_publickey = self.public
        sock.curve_serverkey = self.server_public


@pytest.mark.slow
@pytest.mark.parametrize("who", ["no_key", "wrong_key", "not_allowed"])
def test_unauthorised_clients_are_refused_and_counted(curve, who):
    base, keys, _ = curve
    srv_pub = CurveServer(keys["base"]).public
    security = {"no_key": None, "wrong_key": _Keys(srv_pub, public=_allowed(keys).public),
                "not_allowed": _Keys(srv_pub)}[who]
    s0, st0 = _base_figures(base.port, keys)
    replied, saw_state = _attacker(base.port, security)
    time.sleep(0.3)
    s1, st1 = _base_figures(base.port, keys)
    assert not replied and not saw_state
    a0, a1 = s0["auth"], s1["auth"]
    assert a1["handshake_failures"] + a1["zap_denied"] > a0["handshake_failures"] + a0["zap_denied"]
    if who == "not_allowed":
        assert a1["zap_denied"] > a0["zap_denied"]
    assert s1["watchdog"]["applied"] == s0["watchdog"]["applied"]
    assert st1["truth"] == pytest.approx(st0["truth"], abs=1e-3)  # the wheels never moved


@pytest.mark.slow
def test_replayed_and_malformed_commands_from_an_allowed_client(curve):
    base, keys, _ = curve
    b = RawBrain(base.port, "allowed-1", _allowed(keys))
    try:
        assert b.hello().type == "hello_ack"
        st = b.state()
        captured = b.send(0.0, 1.5, st["t"], seq=1)
        time.sleep(0.6)  # the one command expires (watchdog), the base stops
        s0, st0 = _base_figures(base.port, keys)
        for _ in range(15):  # replay the captured command, heartbeats going
            b.push.send_multipart(captured)
            b.client.sock.send_multipart(schema.encode("hb", {"session": b.session, "seq": 1}))
            time.sleep(0.05)
        for junk in (b"\x00garbage",
                     b'{"schema": "wmnav-deploy", "version": %d, "type": "cmd", "v": 9}' % schema.SCHEMA_VERSION):
            b.push.send_multipart([junk])
            b.client.sock.send_multipart([junk])
        time.sleep(0.4)
        s1, st1 = _base_figures(base.port, keys)
    finally:
        b.close()
    r0, r1 = s0["watchdog"]["rejected"], s1["watchdog"]["rejected"]
    assert r1["replayed"] - r0["replayed"] >= 5
    assert r1["malformed"] - r0["malformed"] >= 2
    assert s1["watchdog"]["applied"] == s0["watchdog"]["applied"]
    assert abs(st1["omega"]) < 0.02 and st1["truth"] == pytest.approx(st0["truth"], abs=2e-3)


@pytest.mark.slow
def test_wrong_pinned_base_key_exits_2_without_a_command(curve, tmp_path, capsys):
    base, keys, _ = curve
    other = make_keys(tmp_path / "other")
    wrong = tmp_path / "wrong"
    shutil.copytree(keys["brain"], wrong)
    shutil.copy(other["brain"] / "base.key", wrong / "base.key")
    s0, _ = _base_figures(base.port, keys)
    rc = main(["deploy", "--base", base.url, "--keys", str(wrong), "--connect-timeout", "3",
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    s1, _ = _base_figures(base.port, keys)
    assert rc == 2 and len(err.splitlines()) == 1
    assert "refused the secure handshake" in err and "base.key" in err
    assert s1["watchdog"]["applied"] == s0["watchdog"]["applied"]
    assert s1["auth"]["handshake_failures"] > s0["auth"]["handshake_failures"]


@pytest.mark.slow
def test_allowed_brain_drives_and_secrets_never_leak(curve, tmp_path, capsys, caplog):
    base, keys, d = curve
    robot = LinkRobot(parse_endpoint(base.url), BrainConfig(), security=_allowed(keys))
    first = robot.connect()
    ekf = PoseEKF()
    ekf.reset(first.pose_fix.pose, 0.05, 0.05)
    robot.attach(ekf)
    robot.start()
    try:
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            robot.step(VelocityCommand(0.0, 1.0))
        assert state_once_secure(base.port, keys)["omega"] > 0.5
        assert robot.estop("test") is True
        robot.reset_estop()
    finally:
        robot.close()
    out = tmp_path / "run"
    with caplog.at_level("DEBUG"):
        rc = main(["-v", "deploy", "--base", base.url, "--keys", str(keys["brain"]), "--steps", "1",
                   "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err[-1000:]
    texts = [captured.out, captured.err, caplog.text, "".join(base.lines), "".join(base.errors)]
    texts += [p.read_bytes().decode("latin-1") for p in out.rglob("*") if p.is_file()]
    secrets = _secrets(d / "k")
    assert len(secrets) == 2
    for s in secrets:
        assert not any(s in t for t in texts), "a secret key leaked"
    assert "CurveZMQ" in "".join(base.lines) + "".join(base.errors)
