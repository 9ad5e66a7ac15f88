"""The base process's real-time loop around a `BaseHardware` (docs/deploy.md).

Every `period_s` (48 Hz by default) the loop: reads the waiting requests and the latest
command, lets the watchdog decide what the wheels get (braking them on any stop event),
advances the hardware by one period, stamps when the wheels were measured at zero,
publishes the state (cumulative odometry, the latest pose fix with the odometry of its
instant, contacts, watchdog counters), and renders at most one camera view. A panorama from
the rig is rendered one view per period; a spin panorama turns the base in place on its own
odometry, capturing at each heading, as a one-camera robot must. The loop keeps wall-clock
time: a late period is caught up, a lag of more than `max_lag_s` is dropped (counted).

Requests are bounded per period (`max_messages`), so a flood cannot stop the loop; malformed
messages are rejected and counted and, like every other stop event, stop the wheels.
"""

from __future__ import annotations

import logging
import math
import secrets
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import zmq

from wmnav_plan.interfaces import CameraSpec, CameraView, Panorama, Pose2D, PoseFix, RobotSpec, wrap_angle

from wmnav_plan.vocabulary import PANORAMA_HEADINGS_DEG

from . import schema
from .link import Endpoints, LinkError, configure, recv_routed
from .schema import SchemaError, VersionMismatch, encode
from .watchdog import Watchdog, WatchdogConfig

log = logging.getLogger(__name__)

PANORAMA_MODES = ("spin", "rig")


@dataclass(frozen=True)
class OdometryState:
    """The base's own dead reckoning from its wheel encoders since it started."""

    t: float
    """Base clock of the latest encoder reading, seconds."""
    pose: tuple[float, float, float]
    """Integrated (x, y, yaw) in the odometry frame (the base's pose at start = origin), m, rad."""
    v: float
    """Measured forward speed, m/s."""
    omega: float
    """Measured turn rate, rad/s."""
    seq: int
    """Readings so far (it stops growing when the encoders freeze)."""


class BaseHardware(Protocol):
    """What the loop needs from a base: the simulated one is wmnav_sim.base.SimBase; a real
    base implements the same on its motor driver, encoders, localiser and camera."""

    spec: RobotSpec
    camera: CameraSpec

    @property
    def time(self) -> float:
        """Base clock, seconds (starts at 0)."""
        ...

    def advance(self, v: float, omega: float, dt: float) -> None:
        """Drive (v, omega), within the acceleration limits, for dt seconds of base time."""
        ...

    def brake(self) -> None:
        """Wheel targets to zero at once (no ramp)."""
        ...

    def wheels_stopped(self) -> bool:
        """Whether both wheels are measured at (near) zero rate."""
        ...

    def odometry(self) -> OdometryState: ...

    def poll_fix(self) -> PoseFix | None:
        """A pose fix that arrived since the last call, if any, measured at the latest encoder
        reading (the loop stamps it with `odometry()` of the same period)."""
        ...

    @property
    def contacts(self) -> int:
        """Contacts (bumper events) since start."""
        ...

    def capture(self, yaw_offset: float, scale: int = 1) -> CameraView:
        """One view at yaw_offset (radians) from the current heading, at
        `camera.scaled(scale)`; a camera that cannot capture smaller returns its full view
        (the server downscales it). Only called with `scale` when it is above 1."""
        ...

    def truth(self) -> Pose2D | None:
        """The true pose for metrics (a simulated base), None on a real base."""
        ...

    def episode(self) -> dict | None:
        """The episode the base offers (simulation: house, start, goal), None on a real base."""
        ...

    def fault(self, name: str, seconds: float) -> bool:
        """Inject a simulated fault ("freeze_odometry"); False when not supported."""
        ...


@dataclass(frozen=True)
class BaseConfig:
    period_s: float = 1.0 / 48.0
    """Loop period (odometry and state rate 48 Hz), seconds. The simulated base advances its
    physics by the period, carrying a fraction of a physics step over to the next one."""
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    panorama: str = "spin"
    """"spin" (turn in place, one camera) or "rig" (six views at once, simulation only)."""
    max_messages: int = 200
    """Requests read per period at most (the rest wait)."""
    max_lag_s: float = 0.25
    """A loop more than this behind the wall clock drops the lag instead of catching up, s."""
    spin_tolerance: float = 0.03
    """Heading tolerance of a spin panorama's stops, radians."""
    spin_timeout_s: float = 30.0
    """A spin panorama that has not finished after this long is aborted, seconds."""

    def __post_init__(self) -> None:
        if self.panorama not in PANORAMA_MODES:
            raise ValueError(f"panorama must be one of {PANORAMA_MODES}, got {self.panorama!r}")


@dataclass
class _CameraJob:
    peer: bytes
    req: int
    kind: str
    """"view", "rig" or "spin"."""
    yaw_offset: float = 0.0
    scale: int = 1
    """"view": the requested 1/scale of the camera's resolution."""
    views: list[CameraView] = field(default_factory=list)
    stamp: float = 0.0
    start_yaw: float = 0.0
    started: float = 0.0


class BaseServer:
    """Binds the three sockets of `endpoints` and runs the loop (`run`, or `tick` by tick)."""

    def __init__(self, hardware: BaseHardware, endpoints: Endpoints, config: BaseConfig | None = None,
                 context: zmq.Context | None = None, security=None) -> None:
        self.hw = hardware
        self.endpoints = endpoints
        self.config = cfg = config or BaseConfig()
        self.watchdog = Watchdog(cfg.watchdog)
        self.session = secrets.token_hex(8)
        self.ctx = context or zmq.Context.instance()
        self.security = security
        self._socks: list[zmq.Socket] = []
        if security is not None:
            security.start(self.ctx)
        try:
            self.router = self._bind(zmq.ROUTER, endpoints.requests)
            self.pull = self._bind(zmq.PULL, endpoints.commands, conflate=True)
            self.pub = self._bind(zmq.PUB, endpoints.state)
        except zmq.ZMQError as e:
            self.close()
            raise LinkError(f"cannot bind {endpoints.requests} (ports {endpoints.port}-{endpoints.port + 2}): "
                            f"{e.strerror}") from None
        self._seq = 0
        self._fix_seq = 0
        self._fix: dict | None = None
        self._jobs: deque[_CameraJob] = deque()
        self._job: _CameraJob | None = None
        self._stop = False
        self._next: float | None = None
        self.ticks = 0
        self.overruns = 0
        self.starts: deque[float] = deque(maxlen=200_000)
        """Monotonic start time of every loop period."""
        self.busy_ms: deque[float] = deque(maxlen=200_000)
        """Work time of every period (without the sleep), ms."""
        self.command_arrivals: deque[float] = deque(maxlen=200_000)
        """Monotonic arrival time of every accepted command."""
        self.first_command: float | None = None
        self.renders = 0
        self.t_started = time.monotonic()

    def _bind(self, kind: int, addr: str, conflate: bool = False) -> zmq.Socket:
        s = configure(self.ctx.socket(kind), conflate=conflate)
        self._socks.append(s)
        if self.security is not None:
            self.security.server(s)
        if kind == zmq.ROUTER:
            s.setsockopt(zmq.ROUTER_MANDATORY, 0)
        s.bind(addr)
        return s

    # -- the loop ---------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask `run` to end after the current period (signal-safe)."""
        self._stop = True

    def run(self, duration_s: float | None = None) -> None:
        t_end = None if duration_s is None else time.monotonic() + duration_s
        log.info("base %s: listening on %s (ports %d-%d), %s panorama, %.0f Hz", self.session,
                 self.endpoints.requests, self.endpoints.port, self.endpoints.port + 2, self.config.panorama,
                 1.0 / self.config.period_s)
        try:
            while not self._stop and (t_end is None or time.monotonic() < t_end):
                self.tick()
        finally:
            self.shutdown()

    def tick(self) -> None:
        cfg, wd, hw = self.config, self.watchdog, self.hw
        now = time.monotonic()
        if self._next is None:
            self._next = now
        self.starts.append(now)
        n_events = len(wd.log)
        if self.security is not None:
            self.security.poll()
        self._read_requests(now)
        self._read_commands(now)
        v, w = wd.update(now)
        if len(wd.log) > n_events:
            hw.brake()
            if self._job is not None and self._job.kind == "spin":
                self._fail_job(self._job, f"spin aborted: {wd.log[-1].event}")
                self._job = None
        spin = self._spin_command()
        if spin is not None:
            v, w = spin
        elif wd.brain_state != "alive":
            v, w = 0.0, 0.0
        if wd.estopped:
            v, w = 0.0, 0.0
        hw.advance(v, w, cfg.period_s)
        if (v, w) != (0.0, 0.0) and wd.estopped:
            wd.applied_after_estop += 1
        self._next += cfg.period_s
        if hw.wheels_stopped():
            wd.stopped_at(max(time.monotonic(), self._next))
        self._publish()
        self._camera_step()
        self.ticks += 1
        done = time.monotonic()
        self.busy_ms.append(1e3 * (done - now))
        lag = done - self._next
        if lag > cfg.max_lag_s:
            self.overruns += 1
            self._next = done
        elif lag < 0:
            time.sleep(-lag)

    def shutdown(self) -> None:
        """Stop the wheels (counted), tell the brain, close the sockets. Idempotent."""
        if not self._socks:
            return
        now = time.monotonic()
        self.watchdog.shutdown(now)
        self.hw.brake()
        for _ in range(3):
            self.hw.advance(0.0, 0.0, self.config.period_s)
        if self.hw.wheels_stopped():
            self.watchdog.stopped_at(time.monotonic())
        try:
            self._publish()
        except zmq.ZMQError:
            pass
        self.close()
        log.info("base %s: shut down; watchdog %s", self.session, self.watchdog.summary()["events"])

    def close(self) -> None:
        for s in self._socks:
            s.close(0)
        self._socks = []
        if self.security is not None:
            self.security.stop()

    # -- inputs -----------------------------------------------------------------------------
    def _read_requests(self, now: float) -> None:
        for _ in range(self.config.max_messages):
            got = recv_routed(self.router)
            if got is None:
                return
            peer, frames = got
            try:
                msg = schema.decode(frames)
            except VersionMismatch as e:
                self.watchdog.reject("version")
                log.warning("base: a peer speaks schema version %r (this base: %d)", e.theirs, schema.SCHEMA_VERSION)
                self._reply(peer, "error", {"req": -1, "code": "version",
                                            "message": f"base speaks schema version {schema.SCHEMA_VERSION}"})
                continue
            except SchemaError as e:
                self._malformed(now, f"request: {e}", peer)
                continue
            self._handle(peer, msg, now)

    def _handle(self, peer: bytes, msg: schema.Message, now: float) -> None:
        wd, t = self.watchdog, msg.type
        if t == "hb":
            wd.heartbeat(msg["session"], now)
        elif t == "hello":
            wd.hello(msg["session"], now)
            log.info("base: brain %s connected", msg["session"])
            self._reply(peer, "hello_ack", {
                "req": msg["req"], "base_session": self.session, "robot": schema.spec_to_dict(self.hw.spec),
                "camera": schema.spec_to_dict(self.hw.camera), "episode": self.hw.episode(),
                "panorama": self.config.panorama, "odometry_hz": 1.0 / self.config.period_s})
        elif t == "capture":
            scale = msg.get("scale", 1)
            try:
                self.hw.camera.scaled(scale)
            except ValueError as e:
                self._reply(peer, "error", {"req": msg["req"], "code": "malformed", "message": f"capture: {e}"[:200]})
                return
            self._jobs.append(_CameraJob(peer, msg["req"], "view", float(msg["yaw_offset"]), int(scale)))
        elif t == "panorama":
            self._jobs.append(_CameraJob(peer, msg["req"], self.config.panorama))
        elif t == "estop":
            wd.estop(now)
            log.warning("base: EMERGENCY STOP (%s); motion refused until a reset", str(msg["reason"])[:80])
            self._reply(peer, "ack", {"req": msg["req"], "what": "estop", "estopped": True})
        elif t == "reset":
            wd.reset_estop()
            log.warning("base: e-stop reset")
            self._reply(peer, "ack", {"req": msg["req"], "what": "reset", "estopped": False})
        elif t == "stats":
            self._reply(peer, "stats_ack", {"req": msg["req"], "stats": self.stats()})
        elif t == "sim_fault":
            ok = self.hw.fault(msg["fault"], float(msg["seconds"]))
            if ok:
                log.warning("base: simulated fault %s for %.1f s", msg["fault"], msg["seconds"])
                self._reply(peer, "ack", {"req": msg["req"], "what": "sim_fault", "estopped": wd.estopped})
            else:
                self._reply(peer, "error", {"req": msg["req"], "code": "unsupported",
                                            "message": f"fault {str(msg['fault'])[:40]!r} is not supported"})
        elif t == "bye":
            wd.brain_left(msg["session"], now)
            log.info("base: brain %s left", msg["session"])
        else:
            self._malformed(now, f"a {t} message is not a request", peer)

    def _read_commands(self, now: float) -> None:
        for _ in range(self.config.max_messages):
            try:
                frames = self.pull.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return
            try:
                msg = schema.decode(frames)
            except VersionMismatch:
                self.watchdog.reject("version")
                continue
            except SchemaError as e:
                self._malformed(now, f"command: {e}")
                continue
            if msg.type != "cmd":
                self._malformed(now, f"command socket: a {msg.type} message")
                continue
            spec = self.hw.spec
            v, w = float(msg["v"]), float(msg["omega"])
            if abs(v) > 2 * spec.v_max or abs(w) > 2 * spec.omega_max:
                self._malformed(now, f"command ({v:.3g}, {w:.3g}) far beyond the limits")
                continue
            why = self.watchdog.command(msg["session"], msg["seq"], float(msg["base_t"]), v, w, now, self.hw.time)
            if not why:
                self.command_arrivals.append(now)
                if self.first_command is None:
                    self.first_command = now
            else:
                log.debug("base: command rejected (%s)", why)

    def _malformed(self, now: float, why: str, peer: bytes | None = None) -> None:
        self.watchdog.malformed(now)
        n = self.watchdog.rejected["malformed"]
        if n <= 5 or n % 1000 == 0:  # a flood must not flood the log too
            log.warning("base: malformed message rejected (%d so far), wheels stopped: %s", n, why[:200])
        if peer is not None:
            self._reply(peer, "error", {"req": -1, "code": "malformed", "message": why[:200]})

    def _reply(self, peer: bytes, type_: str, fields: dict, buffers: dict | None = None) -> None:
        self._send(peer, encode(type_, fields, buffers))

    def _send(self, peer: bytes, frames: list[bytes]) -> None:
        try:
            self.router.send_multipart([peer, *frames], zmq.NOBLOCK)
        except zmq.ZMQError as e:  # peer gone or its queue full: it will ask again
            log.debug("base: reply dropped (%s)", e)

    # -- outputs ----------------------------------------------------------------------------
    def _publish(self) -> None:
        hw, wd = self.hw, self.watchdog
        fix = hw.poll_fix()
        odo = hw.odometry()
        if fix is not None:  # stamped with the odometry of its instant: the brain applies it there
            self._fix_seq += 1
            self._fix = schema.fix_to_dict(self._fix_seq, hw.time, fix, odo.pose)
        self._seq += 1
        fields = {"base_session": self.session, "seq": self._seq, "t": hw.time, "odom": list(odo.pose),
                  "odom_seq": odo.seq, "odom_t": odo.t, "v": odo.v, "omega": odo.omega, "fix": self._fix,
                  "contacts": hw.contacts, "estopped": wd.estopped, "brain": wd.brain_state,
                  "watchdog": {"events": wd.events, "rejected": wd.rejected},
                  "busy": self._job is not None and self._job.kind == "spin"}
        truth = hw.truth()
        if truth is not None:
            fields["truth"] = [truth.x, truth.y, truth.yaw]
        self.pub.send_multipart(encode("state", fields), zmq.NOBLOCK)

    # -- camera -----------------------------------------------------------------------------
    def _camera_step(self) -> None:
        if self._job is None:
            if not self._jobs:
                return
            self._job = self._jobs.popleft()
            self._job.started = time.monotonic()
            self._job.stamp = self.hw.time
            self._job.start_yaw = self.hw.odometry().pose[2]
        job = self._job
        try:
            if job.kind == "view":
                view = self._render(job.yaw_offset, job.scale)
                self._reply(job.peer, "view", {"req": job.req, "stamp": job.stamp, **schema.view_fields(view)},
                            schema.view_buffers(view))
                self._job = None
            elif job.kind == "rig":
                job.views.append(self._render(math.radians(PANORAMA_HEADINGS_DEG[len(job.views)])))
                if len(job.views) == len(PANORAMA_HEADINGS_DEG):
                    self._send(job.peer, schema.panorama_message(job.req, Panorama(tuple(job.views), job.stamp)))
                    self._job = None
            elif job.kind == "spin":
                self._spin_capture(job)
        except Exception as e:  # a camera failure is answered, never fatal to the loop
            log.warning("base: camera failed: %s", e)
            self._fail_job(job, f"camera failed: {type(e).__name__}: {e}")
            self._job = None

    def _render(self, yaw_offset: float, scale: int = 1) -> CameraView:
        self.renders += 1
        if scale == 1:
            return self.hw.capture(yaw_offset)
        view = self.hw.capture(yaw_offset, scale)
        return view.downscaled(scale) if view.spec == self.hw.camera else view

    def _fail_job(self, job: _CameraJob, why: str) -> None:
        self._reply(job.peer, "error", {"req": job.req, "code": "camera", "message": why[:200]})

    # spin panorama: targets 30, 90, ..., 330 deg and back to 360 (the start heading)
    def _spin_target(self, job: _CameraJob) -> float:
        k = len(job.views)
        deg = PANORAMA_HEADINGS_DEG[k] if k < len(PANORAMA_HEADINGS_DEG) else 360.0
        return math.radians(deg)

    def _spin_turned(self, job: _CameraJob) -> float:
        """Angle turned since the spin began, radians in [0, 2 pi) continued past 2 pi."""
        turned = wrap_angle(self.hw.odometry().pose[2] - job.start_yaw) % (2 * math.pi)
        if len(job.views) >= 3 and turned < math.pi / 2:  # wrapped past a full turn
            turned += 2 * math.pi
        return turned

    def _spin_command(self) -> tuple[float, float] | None:
        job = self._job
        if job is None or job.kind != "spin" or self.watchdog.estopped:
            return None
        err = self._spin_target(job) - self._spin_turned(job)
        spec = self.hw.spec
        w = float(np.clip(2.5 * err, -spec.omega_max, spec.omega_max))
        if abs(err) >= self.config.spin_tolerance and abs(w) < 0.15:
            w = math.copysign(0.15, err)
        return 0.0, (w if abs(err) >= self.config.spin_tolerance else 0.0)

    def _spin_capture(self, job: _CameraJob) -> None:
        if time.monotonic() - job.started > self.config.spin_timeout_s:
            raise RuntimeError(f"spin panorama did not finish in {self.config.spin_timeout_s:.0f} s")
        err = self._spin_target(job) - self._spin_turned(job)
        if abs(err) >= self.config.spin_tolerance or abs(self.hw.odometry().omega) > 0.1:
            return
        if len(job.views) < len(PANORAMA_HEADINGS_DEG):
            view = self._render(0.0)
            view.yaw_offset = wrap_angle(self._spin_turned(job))
            job.views.append(view)
            return
        self._send(job.peer, schema.panorama_message(job.req, Panorama(tuple(job.views), job.stamp)))
        self._job = None

    # -- figures ----------------------------------------------------------------------------
    def stats(self) -> dict:
        st = np.diff(np.array(self.starts)) * 1e3 if len(self.starts) > 1 else np.zeros(0)
        arr = np.diff(np.array(self.command_arrivals)) * 1e3 if len(self.command_arrivals) > 1 else np.zeros(0)

        def pct(a: np.ndarray) -> dict:
            if len(a) == 0:
                return {}
            return {"n": int(len(a)), "median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
                    "max": float(np.max(a))}

        return {"session": self.session, "ticks": self.ticks, "overruns": self.overruns, "renders": self.renders,
                "period_ms": pct(st), "busy_ms": pct(np.array(self.busy_ms)), "command_gap_ms": pct(arr),
                "startup_to_first_command_s": None if self.first_command is None
                else self.first_command - self.t_started,
                "first_command_monotonic_s": self.first_command,  # this host's CLOCK_MONOTONIC
                "watchdog": self.watchdog.summary(), "time": self.hw.time,
                "auth": self.security.stats() if self.security is not None else {"curve": False}}
