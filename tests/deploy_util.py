"""Helpers of the deployment tests: a base process on free loopback ports, a raw client,
and a TCP proxy whose link can be cut."""

from __future__ import annotations

import os
import random
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import zmq

from wmnav_plan.deploy import schema

ROOT = Path(__file__).resolve().parents[1]


def free_ports(n: int = 3) -> int:
    """A port P with P..P+n-1 free on 127.0.0.1."""
    for _ in range(200):
        p = random.randint(20000, 60000 - n)
        socks = []
        try:
            for k in range(n):
                s = socket.socket()
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind(("127.0.0.1", p + k))
                socks.append(s)
            return p
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free ports")


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "wmnav_plan.cli.main", *args]


class BaseProcess:
    """`wmnav-plan base` on loopback, started and waited for."""

    def __init__(self, port: int, *extra: str, size: str = "160x120", panorama: str = "rig",
                 timeout: float = 60.0) -> None:
        self.port = port
        self.url = f"tcp://127.0.0.1:{port}"
        self.proc = subprocess.Popen(cli("base", "--bind", self.url, "--size", size, "--panorama", panorama, *extra),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        self.lines: list[str] = []
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"base exited: {self.proc.wait()} {self.proc.stderr.read()[-2000:]}")
            self.lines.append(line)
            if line.startswith("base listening"):
                break
        else:
            raise RuntimeError("base did not start")
        self.errors: list[str] = []
        threading.Thread(target=self._drain, args=(self.proc.stdout, self.lines), daemon=True).start()
        threading.Thread(target=self._drain, args=(self.proc.stderr, self.errors), daemon=True).start()

    @staticmethod
    def _drain(stream, into: list[str]) -> None:
        for line in stream:
            into.append(line)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def __enter__(self) -> BaseProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class Client:
    """A raw request client (DEALER) for stats, e-stop and faults."""

    def __init__(self, port: int, security=None) -> None:
        self.ctx = zmq.Context.instance()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.setsockopt(zmq.SNDTIMEO, 1000)  # no peer (a refused handshake): raise, do not hang
        if security is not None:
            security.client(self.sock)
        self.sock.connect(f"tcp://127.0.0.1:{port}")
        self.req = 1000

    def request(self, type_: str, timeout: float = 10.0, **fields) -> schema.Message:
        self.req += 1
        try:
            self.sock.send_multipart(schema.encode(type_, {"req": self.req, **fields}))
        except zmq.Again:
            raise TimeoutError(f"could not send {type_}: no connected peer") from None
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if self.sock.poll(100):
                msg = schema.decode(self.sock.recv_multipart())
                if msg.get("req") == self.req:
                    return msg
        raise TimeoutError(f"no reply to {type_}")

    def stats(self) -> dict:
        return self.request("stats")["stats"]

    def close(self) -> None:
        self.sock.close(0)


def state_once(port: int, timeout: float = 5.0) -> schema.Message:
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.SUB)
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.SUBSCRIBE, b"")
    s.connect(f"tcp://127.0.0.1:{port + 2}")
    try:
        if not s.poll(timeout * 1e3):
            raise TimeoutError("no state")
        return schema.decode(s.recv_multipart())
    finally:
        s.close(0)


class Proxy:
    """Forwards 127.0.0.1:listen+k -> 127.0.0.1:target+k (k = 0, 1, 2); `cut(seconds)` closes
    every connection and refuses new ones for that long (a dropped link)."""

    def __init__(self, listen: int, target: int) -> None:
        self.listen, self.target = listen, target
        self._down_until = 0.0
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        self._stop = False
        self._servers = []
        for k in range(3):
            srv = socket.socket()
            srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            srv.bind(("127.0.0.1", listen + k))
            srv.listen(16)
            srv.settimeout(0.1)
            self._servers.append(srv)
            threading.Thread(target=self._accept, args=(srv, target + k), daemon=True).start()

    def _accept(self, srv: socket.socket, port: int) -> None:
        while not self._stop:
            try:
                c, _ = srv.accept()
            except (TimeoutError, OSError):
                continue
            if time.monotonic() < self._down_until:
                c.close()
                continue
            try:
                u = socket.create_connection(("127.0.0.1", port))
            except OSError:
                c.close()
                continue
            with self._lock:
                self._conns += [c, u]
            threading.Thread(target=self._pump, args=(c, u), daemon=True).start()

    def _pump(self, a: socket.socket, b: socket.socket) -> None:
        try:
            while not self._stop:
                r, _, _ = select.select([a, b], [], [], 0.1)
                for s in r:
                    data = s.recv(65536)
                    if not data:
                        raise OSError
                    (b if s is a else a).sendall(data)
        except (OSError, ValueError):  # ValueError: `cut` closed a socket under select (fd -1)
            pass
        finally:
            for s in (a, b):
                try:
                    s.close()
                except OSError:
                    pass

    def cut(self, seconds: float) -> None:
        self._down_until = time.monotonic() + seconds
        with self._lock:
            conns, self._conns = self._conns, []
        for c in conns:
            try:
                c.shutdown(socket.SHUT_RDWR)
                c.close()
            except OSError:
                pass

    def close(self) -> None:
        self._stop = True
        self.cut(0)
        for s in self._servers:
            s.close()


TURNING_BRAIN = """
import sys
from wmnav_plan.deploy.brain import LinkRobot
from wmnav_plan.deploy.link import parse_endpoint
from wmnav_plan.estimation.ekf import PoseEKF
from wmnav_plan.interfaces import RobotInterrupted, VelocityCommand
r = LinkRobot(parse_endpoint(sys.argv[1]))
first = r.connect()
ekf = PoseEKF(); ekf.reset(first.pose_fix.pose, 0.05, 0.05); r.attach(ekf); r.start()
print("moving", flush=True)
while True:
    try:
        r.step(VelocityCommand(0.0, 1.2))
    except RobotInterrupted:  # a loaded machine may starve the link for a moment
        pass
"""
"""A brain process that turns the base at 1.2 rad/s until it is killed."""


def start_turning_brain(base: "BaseProcess", timeout: float = 10.0) -> subprocess.Popen:
    """Start TURNING_BRAIN on `base` and wait (up to `timeout` s) until the base turns."""
    proc = subprocess.Popen([sys.executable, "-c", TURNING_BRAIN, base.url], stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)
    assert proc.stdout.readline().strip() == "moving"
    t_end = time.monotonic() + timeout
    while abs(state_once(base.port)["omega"]) < 0.8 and time.monotonic() < t_end:
        time.sleep(0.05)
    return proc


def kill9(proc: subprocess.Popen) -> float:
    t = time.monotonic()
    os.kill(proc.pid, 9)
    return t


class RawBrain:
    """A minimal brain on raw sockets: hello, heartbeats, commands with chosen fields."""

    def __init__(self, port: int, session: str = "rawbrain", security=None) -> None:
        self.client = Client(port, security)
        self.session = session
        ctx = zmq.Context.instance()
        self.push = ctx.socket(zmq.PUSH)
        self.push.setsockopt(zmq.LINGER, 0)
        self.push.setsockopt(zmq.SNDTIMEO, 1000)
        self.sub = ctx.socket(zmq.SUB)
        self.sub.setsockopt(zmq.LINGER, 0)
        self.sub.setsockopt(zmq.CONFLATE, 1)
        self.sub.setsockopt(zmq.SUBSCRIBE, b"")
        if security is not None:
            security.client(self.push)
            security.client(self.sub)
        self.push.connect(f"tcp://127.0.0.1:{port + 1}")
        self.sub.connect(f"tcp://127.0.0.1:{port + 2}")
        self.seq = 0

    def hello(self, timeout: float = 10.0) -> schema.Message:
        return self.client.request("hello", timeout=timeout, session=self.session)

    def state(self, timeout: float = 5.0) -> schema.Message:
        if not self.sub.poll(timeout * 1e3):
            raise TimeoutError("no state")
        return schema.decode(self.sub.recv_multipart())

    def drive(self, v: float, omega: float, seconds: float, period: float = 0.05) -> schema.Message:
        """Heartbeats and commands for `seconds`; the last state."""
        t_end = time.monotonic() + seconds
        st = self.state()
        while time.monotonic() < t_end:
            self.send(v, omega, st["t"])
            self.client.sock.send_multipart(schema.encode("hb", {"session": self.session, "seq": self.seq}))
            time.sleep(period)
            if self.sub.poll(0):
                st = schema.decode(self.sub.recv_multipart())
        return st

    def send(self, v: float, omega: float, base_t: float, seq: int | None = None) -> list[bytes]:
        if seq is None:
            self.seq += 1
            seq = self.seq
        frames = schema.encode("cmd", {"session": self.session, "seq": seq, "base_t": base_t, "v": v, "omega": omega})
        self.push.send_multipart(frames)
        return frames

    def close(self) -> None:
        self.client.close()
        self.push.close(0)
        self.sub.close(0)
