"""The brain's side of the link: `LinkRobot`, a `Robot` whose base is another process.

A fast loop (its own thread, every `fast_period_s` = 50 ms) reads the latest base state,
steps the attached EKF with the odometry since the previous tick (the base publishes
cumulative odometry, so a dropped state message loses nothing) and the pose fix when a new
one came, at the odometry of the fix's own instant (however late the state arrives), sends
the current velocity command (or zero when none is due: holding the base), and a heartbeat
every `heartbeat_s`. It runs whatever the agent is doing: a VLM call, OMPL or the
trajectory optimiser in the calling thread delays no tick.

`step(cmd)` hands a command to the fast loop (sent at once) and returns at the next control
boundary (every control_dt = 2 fast ticks) with the odometry of that period; a command not
renewed within `command_hold_s` is replaced by zero. `capture` and `capture_panorama` are
requests answered by the base.

Faults: no state for `state_timeout_s` (link down), odometry not advancing while the base
clock does (frozen encoders), the base e-stopped, or a base restart. The fast loop then holds
the base (zero commands) and logs why once; `step` waits up to `link_timeout_s` for the fault
to clear and raises RobotInterrupted (the action ends, the episode goes on), or LinkDown (the
episode ends with its outputs saved) when it does not clear or the base restarted.
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zmq

from wmnav_plan.interfaces import (
    CameraView, Odometry, Panorama, RobotInterrupted, StepResult, VelocityCommand, wrap_angle,
)

from wmnav_plan.vocabulary import PANORAMA_HEADINGS_DEG

from . import schema
from .link import Endpoints, configure
from .schema import Message, SchemaError, VersionMismatch, encode

log = logging.getLogger(__name__)


class LinkDown(RuntimeError):
    """The link to the base is gone for good (or the base restarted): the episode ends."""


class BaseRefused(Exception):
    """No usable base at the address (none answered, another schema version, wrong key);
    the text is one line for the user."""


@dataclass(frozen=True)
class BrainConfig:
    fast_period_s: float = 0.05
    """Fast-loop period (EKF, command keep-alive), seconds; control_dt must be a multiple."""
    heartbeat_s: float = 0.2
    """Heartbeat period, seconds."""
    command_hold_s: float = 0.15
    """A command handed to `step` is re-sent for at most this long, then zero, seconds."""
    state_timeout_s: float = 0.5
    """No base state for this long = link down, seconds."""
    odometry_timeout_s: float = 0.5
    """Odometry not advancing for this long of base time = frozen encoders, seconds."""
    connect_timeout_s: float = 10.0
    """How long to wait for the base's hello reply at start, seconds."""
    request_timeout_s: float = 30.0
    """How long to wait for a camera reply (a spin panorama takes ~10 s), seconds."""
    link_timeout_s: float = 10.0
    """How long a fault may last before the episode ends, seconds."""


@dataclass
class _State:
    msg: Message
    received: float


class LinkRobot:
    """`Robot` over the link (see module docstring). `connect()`, then `attach(ekf)` and
    `start()`; `close()` at the end."""

    def __init__(self, endpoints: Endpoints, config: BrainConfig | None = None, context: zmq.Context | None = None,
                 security=None) -> None:
        self.endpoints = endpoints
        self.config = config or BrainConfig()
        self.ctx = context or zmq.Context.instance()
        self.security = security
        self.session = secrets.token_hex(8)
        self._socks: list[zmq.Socket] = []
        self.req = self._connect(zmq.DEALER, endpoints.requests)
        self.hb = self._connect(zmq.DEALER, endpoints.requests)
        self.push = self._connect(zmq.PUSH, endpoints.commands, conflate=True)
        self.sub = self._connect(zmq.SUB, endpoints.state, conflate=True)
        self.sub.setsockopt(zmq.SUBSCRIBE, b"")
        self._req_lock = threading.Lock()
        self._req_id = 0
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closing = False
        self.ekf = None
        self.on_state: Callable[[Message], None] | None = None
        """Called in the fast loop at every control boundary with the latest state (metrics)."""
        self.spec = None
        self.camera = None
        self.episode: dict | None = None
        self.base_session = ""
        self.panorama_mode = ""
        # fast-loop state
        self._state: _State | None = None
        self._last_odom: tuple[float, float, float] | None = None
        self._last_odom_t = 0.0
        self._period_odom: tuple[float, float, float] | None = None
        self._period_t = 0.0
        self._period_n = 0
        self._period_result: StepResult | None = None
        self._contacts_seen = 0
        self._contacts_new = 0
        self._fix_seq = 0
        self._odom_seq = -1
        self._odom_seq_t = 0.0
        self._cmd = VelocityCommand(0.0, 0.0)
        self._cmd_t = -math.inf
        self._new_cmd = False
        self._cmd_seq = 0
        self._hb_seq = 0
        self.fault = ""
        """Why the base is held ("" = healthy)."""
        self._fault_epoch = 0
        self.faults: dict[str, int] = {}
        """Faults seen, by kind."""
        self.tick_starts: deque[float] = deque(maxlen=200_000)
        """Monotonic start of every fast tick."""
        self.tick_work_ms: deque[float] = deque(maxlen=200_000)
        self.sent: int = 0
        self.overruns = 0

    def _connect(self, kind: int, addr: str, conflate: bool = False) -> zmq.Socket:
        s = configure(self.ctx.socket(kind), conflate=conflate)
        if self.security is not None:
            self.security.client(s)
        s.connect(addr)
        self._socks.append(s)
        return s

    # -- start-up -----------------------------------------------------------------------
    def connect(self) -> StepResult:
        """Hello -> hello_ack, then the first state. The first reading (a pose fix when the
        base has one). Raises BaseRefused with one line for the user."""
        where = self.endpoints.requests
        monitor = self.req.get_monitor_socket(zmq.EVENT_CONNECTED | zmq.EVENT_HANDSHAKE_SUCCEEDED) \
            if self.security is not None else None
        try:
            ack = self._request("hello", {"session": self.session}, timeout=self.config.connect_timeout_s,
                                expect="hello_ack")
        except VersionMismatch as e:
            raise BaseRefused(f"the base at {where} speaks schema version {e.theirs}, this brain speaks "
                              f"{schema.SCHEMA_VERSION}; run the same wmnav-plan version on both") from None
        except TimeoutError:
            if monitor is not None and _connected_without_handshake(monitor):
                raise BaseRefused(f"the base at {where} refused the secure handshake: the pinned base key "
                                  f"({self.security.keys / 'base.key'}) is not that base's, or this brain's key "
                                  "is not on its allow-list") from None
            raise BaseRefused(f"no base answered at {where} within {self.config.connect_timeout_s:.0f} s "
                              "(is `wmnav-plan base` running there, with matching keys?)") from None
        except SchemaError as e:
            raise BaseRefused(f"the base at {where} answered with a malformed message ({e})") from None
        finally:
            if monitor is not None:
                self.req.disable_monitor()
                monitor.close(0)
        self.spec = schema.robot_spec_from(ack["robot"])
        self.camera = schema.camera_spec_from(ack["camera"])
        self.episode = ack["episode"]
        self.base_session = ack["base_session"]
        self.panorama_mode = ack["panorama"]
        if abs(round(self.spec.control_dt / self.config.fast_period_s) * self.config.fast_period_s
               - self.spec.control_dt) > 1e-9:
            raise BaseRefused(f"the base's control period {self.spec.control_dt} s is not a multiple of the "
                              f"brain's fast period {self.config.fast_period_s} s")
        t_end = time.monotonic() + self.config.connect_timeout_s
        while time.monotonic() < t_end:
            msg = self._drain_state()
            if msg is not None and msg["base_session"] == self.base_session:
                self._state = _State(msg, time.monotonic())
                break
            time.sleep(0.01)
        else:
            raise BaseRefused(f"the base at {where} answered but sends no state on port {self.endpoints.port + 2}")
        st = self._state.msg
        self._last_odom = self._period_odom = tuple(st["odom"])
        self._last_odom_t = self._period_t = float(st["odom_t"])
        self._odom_seq, self._odom_seq_t = st["odom_seq"], float(st["t"])
        self._contacts_seen = st["contacts"]
        fix = None
        if st["fix"] is not None:
            self._fix_seq = st["fix"]["seq"]
            fix = schema.fix_from_dict(st["fix"])
            # the EKF starts at the fix: its first tick integrates the odometry since the fix
            self._last_odom = tuple(st["fix"]["odom"])
            self._last_odom_t = min(float(st["fix"]["t"]), self._last_odom_t)
        return StepResult(float(st["t"]), Odometry(0.0, (0.0, 0.0, 0.0), 0.0, 0.0), fix, 0)

    def attach(self, ekf) -> None:
        """The EKF the fast loop steps (the stack's)."""
        self.ekf = ekf

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="fast-loop", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Hold the base, say goodbye, stop the fast loop, close the sockets. Idempotent."""
        if not self._socks:
            return
        with self._cv:
            self._closing = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            self._send_cmd(VelocityCommand(0.0, 0.0))
            self.req.send_multipart(encode("bye", {"session": self.session}), zmq.NOBLOCK)
            time.sleep(0.05)  # let the goodbye leave before the sockets close
        except zmq.ZMQError:
            pass
        for s in self._socks:
            s.close(0)
        self._socks = []

    # -- Robot protocol -------------------------------------------------------------------
    def step(self, cmd: VelocityCommand) -> StepResult:
        if self.fault:
            self._await_recovery()
        with self._cv:
            self._cmd, self._cmd_t, self._new_cmd = cmd, time.monotonic(), True
            target = self._period_n + 1
            self._cv.notify_all()
            deadline = time.monotonic() + 4 * self.spec.control_dt + self.config.state_timeout_s
            while self._period_n < target and not self.fault and not self._closing:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
            result, fault = self._period_result, self.fault
        if fault or self._period_n < target:
            self._await_recovery()
        assert result is not None
        return result

    def capture(self, yaw_offset: float = 0.0, scale: int = 1) -> CameraView:
        spec = self.camera.scaled(scale)
        fields: dict = {"yaw_offset": float(yaw_offset)}
        if scale != 1:
            fields["scale"] = int(scale)
        msg = self._camera_request("capture", fields, "view")
        depth = msg.buffers.get("depth")
        if scale != 1 and depth is not None and depth.shape == (self.camera.height, self.camera.width):
            # a base that does not know `scale` answers at full size
            return schema.view_from(msg.header, msg.buffers, self.camera).downscaled(scale)
        return schema.view_from(msg.header, msg.buffers, spec)

    def capture_panorama(self) -> Panorama:
        msg = self._camera_request("panorama", {}, "pano")
        return schema.panorama_from(msg, self.camera, len(PANORAMA_HEADINGS_DEG))

    # -- other requests -------------------------------------------------------------------
    def estop(self, reason: str = "brain") -> bool:
        """Emergency stop; True once the base acknowledged it."""
        ack = self._request("estop", {"reason": reason}, timeout=2.0, expect="ack")
        return bool(ack["estopped"])

    def reset_estop(self) -> None:
        self._request("reset", {}, timeout=2.0, expect="ack")

    def base_stats(self, timeout: float = 5.0) -> dict:
        return self._request("stats", {}, timeout=timeout, expect="stats_ack")["stats"]

    def latest_state(self) -> Message | None:
        st = self._state
        return None if st is None else st.msg

    def stats(self) -> dict:
        st = np.diff(np.array(self.tick_starts)) * 1e3 if len(self.tick_starts) > 1 else np.zeros(0)
        work = np.array(self.tick_work_ms)
        out = {"ticks": len(self.tick_starts), "overruns": self.overruns, "commands_sent": self.sent,
               "faults": dict(self.faults)}
        if len(st):
            out["period_ms"] = {"median": float(np.median(st)), "p99": float(np.percentile(st, 99)),
                                "max": float(st.max()), "n": int(len(st))}
        if len(work):
            out["work_ms"] = {"median": float(np.median(work)), "p99": float(np.percentile(work, 99))}
        return out

    # -- internals: requests ----------------------------------------------------------------
    def _request(self, type_: str, fields: dict, timeout: float, expect: str, resend_after_fault: bool = False) -> Message:
        """Send a request, wait for the reply with its req id. Raises TimeoutError, SchemaError
        (VersionMismatch), or RuntimeError for an error reply. With `resend_after_fault`, a
        request whose wait saw a link fault come and go is sent again (its reply may have been
        lost with the connection)."""
        with self._req_lock:
            epoch = self._fault_epoch
            self._req_id += 1
            req = self._req_id
            self.req.send_multipart(encode(type_, {"req": req, **fields}), zmq.NOBLOCK)
            t_end = time.monotonic() + timeout
            while True:
                left = t_end - time.monotonic()
                if left <= 0 or self._closing:
                    raise TimeoutError(f"no {expect} reply within {timeout:.1f} s")
                if resend_after_fault and epoch != self._fault_epoch and not self.fault:
                    epoch = self._fault_epoch
                    self._req_id += 1
                    req = self._req_id
                    log.info("asking the base again for %s after a link fault", expect)
                    self.req.send_multipart(encode(type_, {"req": req, **fields}), zmq.NOBLOCK)
                    t_end = time.monotonic() + timeout
                if not self.req.poll(min(left, 0.1) * 1e3):
                    continue
                msg = schema.decode(self.req.recv_multipart())
                if msg.type == "error" and msg["code"] == "version":
                    raise VersionMismatch(str(msg["message"])[:60])
                if msg.get("req") != req:
                    continue  # a late reply to an earlier request
                if msg.type == "error":
                    raise RuntimeError(f"base refused {type_}: {msg['code']}: {msg['message']}")
                if msg.type != expect:
                    raise SchemaError(f"expected {expect}, got {msg.type}")
                return msg

    def _camera_request(self, type_: str, fields: dict, expect: str) -> Message:
        for attempt in range(3):
            try:
                return self._request(type_, fields, self.config.request_timeout_s, expect, resend_after_fault=True)
            except TimeoutError:
                if not self.fault:
                    raise LinkDown(f"the base sent no {expect} within {self.config.request_timeout_s:.0f} s") from None
                try:
                    self._await_recovery()
                except RobotInterrupted:
                    continue  # recovered: ask again
        raise LinkDown(f"no {expect} from the base after 3 attempts")

    def _await_recovery(self) -> None:
        """Wait for the fault to clear: RobotInterrupted when it does, LinkDown when not."""
        t_end = time.monotonic() + self.config.link_timeout_s
        with self._cv:
            why = self.fault or "no control period completed in time"
            while (self.fault or self._state is None) and not self._closing and time.monotonic() < t_end:
                self._cv.wait(0.05)
            still = self.fault
        if "restarted" in why or "restarted" in still:
            raise LinkDown(f"the base restarted (new session): {why}")
        if still:
            raise LinkDown(f"{still} for more than {self.config.link_timeout_s:.0f} s")
        raise RobotInterrupted(f"{why}; resumed")

    # -- internals: the fast loop -----------------------------------------------------------
    def _drain_state(self) -> Message | None:
        latest = None
        for _ in range(100):
            try:
                frames = self.sub.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break
            try:
                msg = schema.decode(frames)
            except SchemaError as e:
                self._set_fault("base state unreadable: " + str(e)[:100], "malformed_state")
                continue
            if msg.type == "state":
                latest = msg
        return latest

    def _run(self) -> None:
        cfg = self.config
        per_control = max(1, round(self.spec.control_dt / cfg.fast_period_s))
        next_t = time.monotonic()
        next_hb = next_t
        k = 0
        while True:
            with self._cv:
                while not self._closing and not self._new_cmd and time.monotonic() < next_t:
                    self._cv.wait(max(0.0, next_t - time.monotonic()))
                if self._closing:
                    return
                send_now, self._new_cmd = self._new_cmd, False
            if send_now and not self.fault:
                self._send_cmd(self._cmd)
            now = time.monotonic()
            if now < next_t:
                continue
            self.tick_starts.append(now)
            self._tick(k % per_control == per_control - 1)
            if now >= next_hb:
                self._send_hb()
                next_hb = now + cfg.heartbeat_s
            k += 1
            next_t += cfg.fast_period_s
            done = time.monotonic()
            self.tick_work_ms.append(1e3 * (done - now))
            if done - next_t > cfg.fast_period_s:
                self.overruns += 1
                next_t = done

    def _tick(self, boundary: bool) -> None:
        cfg = self.config
        now = time.monotonic()
        msg = self._drain_state()
        if msg is not None:
            if msg["base_session"] != self.base_session:
                self._set_fault(f"the base restarted (session {msg['base_session']} instead of "
                                f"{self.base_session})", "base_restarted")
            else:
                self._state = _State(msg, now)
                self._integrate(msg)
        st = self._state
        fault, kind = "", ""
        if "restarted" in self.fault:
            fault, kind = self.fault, "base_restarted"
        elif st is None or now - st.received > cfg.state_timeout_s:
            fault, kind = f"link down: no base state for {cfg.state_timeout_s:.1f} s", "link_down"
        elif st.msg["estopped"]:
            fault, kind = "the base is emergency-stopped", "estopped"
        elif float(st.msg["t"]) - self._odom_seq_t > cfg.odometry_timeout_s:
            fault, kind = "odometry frozen: no encoder reading while the base clock runs", "odometry_frozen"
        if fault:
            self._set_fault(fault, kind)
        elif self.fault:
            log.warning("base healthy again (was: %s)", self.fault)
            with self._cv:
                self.fault = ""
                self._cv.notify_all()
        # the command: a fresh one from step(), else zero (hold)
        if not self.fault:
            cmd = self._cmd if now - self._cmd_t <= cfg.command_hold_s else VelocityCommand(0.0, 0.0)
            self._send_cmd(cmd)
        if boundary and st is not None:
            self._close_period(st.msg)

    def _integrate(self, msg: Message) -> None:
        """Step the EKF with the odometry since the last tick and a new fix. The fix is applied
        at the odometry of its own instant (the state carries it): the odometry up to there,
        the fix, then the rest. A state that reaches a busy brain late, or after states it
        never saw, thus corrects the pose the robot had when the fix was measured, not the
        pose it has reached since."""
        if msg["odom_seq"] != self._odom_seq:
            self._odom_seq, self._odom_seq_t = msg["odom_seq"], float(msg["t"])
        odom = tuple(msg["odom"])
        t = float(msg["odom_t"])
        self._contacts_new += max(0, msg["contacts"] - self._contacts_seen)
        self._contacts_seen = msg["contacts"]
        f = msg["fix"]
        if f is not None and f["seq"] > self._fix_seq:
            self._fix_seq = f["seq"]
            self._predict_to(tuple(f["odom"]), min(max(float(f["t"]), self._last_odom_t), t), msg,
                             schema.fix_from_dict(f))
        self._predict_to(odom, t, msg)

    def _predict_to(self, odom: tuple[float, float, float], t: float, msg: Message, fix=None) -> None:
        """The EKF from the last odometry reading to `odom` (base time t), then `fix` if given.
        (A fix from before the last reading would be reached by a backward delta: the same
        rigid composition, so its pose is still the right one.)"""
        delta = _relative(self._last_odom, odom)
        dt = max(0.0, t - self._last_odom_t)
        self._last_odom, self._last_odom_t = odom, t
        if self.ekf is not None and (dt > 0 or fix is not None):
            self.ekf.step(Odometry(dt, delta, float(msg["v"]), float(msg["omega"])), fix)

    def _close_period(self, msg: Message) -> None:
        odom, t = tuple(msg["odom"]), float(msg["odom_t"])
        delta = _relative(self._period_odom, odom)
        res = StepResult(float(msg["t"]), Odometry(max(0.0, t - self._period_t), delta, float(msg["v"]),
                                                   float(msg["omega"])), None, self._contacts_new)
        self._period_odom, self._period_t, self._contacts_new = odom, t, 0
        if self.on_state is not None:
            self.on_state(msg)
        with self._cv:
            self._period_result = res
            self._period_n += 1
            self._cv.notify_all()

    def _set_fault(self, why: str, kind: str) -> None:
        if why != self.fault:
            if not self.fault:
                self._fault_epoch += 1
                self.faults[kind] = self.faults.get(kind, 0) + 1
                log.warning("holding the base: %s", why)
            with self._cv:
                self.fault = why
                self._cv.notify_all()

    def _send_cmd(self, cmd: VelocityCommand) -> None:
        st = self._state
        if st is None:
            return
        self._cmd_seq += 1
        try:
            self.push.send_multipart(encode("cmd", {"session": self.session, "seq": self._cmd_seq,
                                                    "base_t": float(st.msg["t"]), "v": float(cmd.v),
                                                    "omega": float(cmd.omega)}), zmq.NOBLOCK)
            self.sent += 1
        except zmq.Again:
            pass

    def _send_hb(self) -> None:
        self._hb_seq += 1
        try:
            self.hb.send_multipart(encode("hb", {"session": self.session, "seq": self._hb_seq}), zmq.NOBLOCK)
        except zmq.Again:
            pass
        # drain anything the base sent to this socket (error replies) so it never fills up
        while True:
            try:
                self.hb.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break


def _connected_without_handshake(monitor: zmq.Socket) -> bool:
    """Whether the monitored socket connected but never completed a handshake."""
    from zmq.utils.monitor import recv_monitor_message

    connected = handshake = False
    while monitor.poll(0):
        ev = recv_monitor_message(monitor, zmq.NOBLOCK)["event"]
        connected |= ev == zmq.EVENT_CONNECTED
        handshake |= ev == zmq.EVENT_HANDSHAKE_SUCCEEDED
    return connected and not handshake


def _relative(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """Pose b in the frame of pose a (dx, dy, dyaw)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[2] - a[2])
