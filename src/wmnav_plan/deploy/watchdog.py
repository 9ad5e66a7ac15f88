"""The base's watchdog: which command the wheels get, and when they must stop.

Pure logic on a monotonic clock (seconds), so that a real base can reuse it and tests can
drive it. The wheels are brought to zero (a brake, not the acceleration-limited ramp) when
- commands stop arriving: the latest accepted command is older than `command_timeout_s`;
- the brain's heartbeat stops: no heartbeat for `heartbeat_timeout_s` (motion is then refused
  until heartbeats resume);
- a malformed message arrives (any socket);
- an emergency stop arrives (motion refused until a reset);
- the base shuts down.
Each is an *event*, counted in `events` and kept in `log` with its time, so that the base can
stamp when the wheels were actually at zero. Commands that are refused are counted in
`rejected` by reason (malformed, stale, replayed, foreign session, estopped, no brain).
"""

from __future__ import annotations

from dataclasses import dataclass, field

EVENTS = ("command_timeout", "heartbeat_lost", "malformed", "estop", "shutdown", "brain_left")
REJECTIONS = ("malformed", "stale", "replayed", "foreign", "estopped", "no_brain", "version", "flood")


@dataclass(frozen=True)
class WatchdogConfig:
    command_timeout_s: float = 0.15
    """A command drives the wheels for at most this long after it arrived, seconds (the brain
    sends one every 50 ms)."""
    heartbeat_timeout_s: float = 0.6
    """Without a heartbeat for this long the brain counts as gone, seconds (it sends one every
    200 ms)."""
    stale_command_s: float = 1.0
    """A command that quotes a base time older than this is stale (e.g. queued during a link
    drop), seconds of base time."""


@dataclass
class StopEvent:
    event: str
    """One of EVENTS."""
    t: float
    """When the watchdog fired, monotonic seconds."""
    moving: bool
    """Whether the wheels had a non-zero command then."""
    t_zero: float | None = None
    """When the wheels were measured at zero afterwards, monotonic seconds."""
    last_command: float | None = None
    """When the last command had arrived, monotonic seconds."""

    @property
    def latency_s(self) -> float | None:
        return None if self.t_zero is None else self.t_zero - self.t


@dataclass
class Watchdog:
    config: WatchdogConfig = field(default_factory=WatchdogConfig)
    session: str = ""
    """The brain whose commands count ("" = none yet: commands are refused)."""
    estopped: bool = False
    events: dict[str, int] = field(default_factory=lambda: dict.fromkeys(EVENTS, 0))
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECTIONS, 0))
    log: list[StopEvent] = field(default_factory=list)
    applied: int = 0
    """Commands accepted."""
    applied_after_estop: int = 0
    """Commands accepted while an e-stop was in force (must stay 0)."""
    _cmd: tuple[float, float] = (0.0, 0.0)
    _cmd_t: float | None = None
    _hb_t: float | None = None
    _brain_alive: bool = False
    _seq: int = -1

    # -- inputs ---------------------------------------------------------------------------
    def hello(self, session: str, now: float) -> None:
        """A brain (re)connected: its session's commands count from now on."""
        if session != self.session:
            self._seq = -1
        self.session = session
        self._hb_t = now
        self._brain_alive = True

    def heartbeat(self, session: str, now: float) -> bool:
        if session != self.session:
            return False
        self._hb_t = now
        self._brain_alive = True
        return True

    def command(self, session: str, seq: int, base_t: float, v: float, omega: float, now: float,
                base_now: float) -> str:
        """Offer a command; "" when accepted, else the rejection reason (counted)."""
        reason = ""
        if self.estopped:
            reason = "estopped"
        elif not self.session or not self._brain_alive:
            reason = "no_brain"
        elif session != self.session:
            reason = "foreign"
        elif seq <= self._seq:
            reason = "replayed"
        elif base_now - base_t > self.config.stale_command_s or base_t > base_now + 1e-6:
            reason = "stale"
        if reason:
            self.rejected[reason] += 1
            return reason
        self._seq = seq
        self._cmd, self._cmd_t = (v, omega), now
        self.applied += 1
        return ""

    def reject(self, reason: str) -> None:
        self.rejected[reason] += 1

    def malformed(self, now: float) -> None:
        self.rejected["malformed"] += 1
        self._fire("malformed", now)

    def estop(self, now: float) -> None:
        self.estopped = True
        self._fire("estop", now)

    def reset_estop(self) -> None:
        self.estopped = False

    def brain_left(self, session: str, now: float) -> None:
        if session == self.session:
            self._brain_alive = False
            self._fire("brain_left", now)

    def shutdown(self, now: float) -> None:
        self._fire("shutdown", now)

    # -- output ---------------------------------------------------------------------------
    def update(self, now: float) -> tuple[float, float]:
        """Fire the timeouts due at `now`; the (v, omega) the wheels should get."""
        c = self.config
        if self._brain_alive and self._hb_t is not None and now - self._hb_t > c.heartbeat_timeout_s:
            self._brain_alive = False
            self._fire("heartbeat_lost", now)
        if self._cmd_t is not None and now - self._cmd_t > c.command_timeout_s:
            self._fire("command_timeout", now)
        return self._cmd

    @property
    def brain_state(self) -> str:
        return "none" if not self.session else ("alive" if self._brain_alive else "lost")

    def stopped_at(self, now: float) -> None:
        """The wheels were measured at zero at `now`: stamp the events waiting for it."""
        for ev in reversed(self.log):
            if ev.t_zero is not None:
                break
            ev.t_zero = now

    def _fire(self, event: str, now: float) -> None:
        moving = self._cmd != (0.0, 0.0)
        self.events[event] += 1
        self.log.append(StopEvent(event, now, moving, None, self._cmd_t))
        self._cmd, self._cmd_t = (0.0, 0.0), None

    def summary(self) -> dict:
        lat = [e.latency_s for e in self.log if e.moving and e.latency_s is not None]
        return {"events": dict(self.events), "rejected": dict(self.rejected), "applied": self.applied,
                "applied_after_estop": self.applied_after_estop, "estopped": self.estopped,
                "brain": self.brain_state,
                "stops": [{"event": e.event, "t": e.t, "t_zero": e.t_zero, "moving": e.moving,
                           "latency_s": e.latency_s, "last_command": e.last_command,
                           "since_last_command_s": None if e.last_command is None else e.t - e.last_command}
                          for e in self.log[-50:]],
                "max_stop_latency_s": max(lat) if lat else None}
