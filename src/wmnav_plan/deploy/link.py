"""Endpoints and sockets of the deployment link.

One address `tcp://HOST:PORT` names three sockets on consecutive ports:
- PORT: requests and replies (brain DEALER -> base ROUTER): hello, heartbeat, camera,
  e-stop, reset;
- PORT + 1: velocity commands (brain PUSH -> base PULL, CONFLATE: only the latest counts);
- PORT + 2: base state (base PUB -> brain SUB, CONFLATE: odometry is cumulative, so the
  latest message loses nothing).
"""

from __future__ import annotations

import ipaddress
import re
import socket
from dataclasses import dataclass

import zmq

from .schema import Message, SchemaError, decode

DEFAULT_BASE = "tcp://127.0.0.1:5555"
"""Where `wmnav-plan base` binds and `wmnav-plan deploy` connects by default (loopback)."""


class LinkError(Exception):
    """The link cannot be set up (bad address, port in use, keys); the text says why."""


@dataclass(frozen=True)
class Endpoints:
    host: str
    port: int

    @property
    def requests(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    @property
    def commands(self) -> str:
        return f"tcp://{self.host}:{self.port + 1}"

    @property
    def state(self) -> str:
        return f"tcp://{self.host}:{self.port + 2}"

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)


_URL = re.compile(r"^tcp://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-*]+):(\d{1,5})$")


def parse_endpoint(url: str) -> Endpoints:
    """`tcp://HOST:PORT` -> Endpoints (ports PORT..PORT+2)."""
    m = _URL.match(url.strip())
    if not m:
        raise LinkError(f"address must look like tcp://HOST:PORT, got {url!r}")
    port = int(m.group(2))
    if not 1 <= port <= 65533:
        raise LinkError(f"port must be 1-65533 (the link uses PORT, PORT+1, PORT+2), got {port}")
    return Endpoints(m.group(1), port)


def is_loopback(host: str) -> bool:
    h = host.strip("[]")
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        try:
            return ipaddress.ip_address(socket.gethostbyname(h)).is_loopback
        except (OSError, ValueError):
            return False


def recv_message(sock: zmq.Socket, flags: int = zmq.NOBLOCK) -> Message | None:
    """One message from `sock` (None when none is waiting); raises SchemaError for a bad one."""
    try:
        frames = sock.recv_multipart(flags, copy=True)
    except zmq.Again:
        return None
    return decode(frames)


def recv_routed(sock: zmq.Socket) -> tuple[bytes, list[bytes]] | None:
    """(peer identity, frames) from a ROUTER socket, None when nothing is waiting."""
    try:
        frames = sock.recv_multipart(zmq.NOBLOCK, copy=True)
    except zmq.Again:
        return None
    if len(frames) < 2:
        return frames[0] if frames else b"", []
    return frames[0], frames[1:]


def configure(sock: zmq.Socket, conflate: bool = False) -> zmq.Socket:
    sock.setsockopt(zmq.LINGER, 0)
    if conflate:
        sock.setsockopt(zmq.CONFLATE, 1)
    sock.setsockopt(zmq.RECONNECT_IVL, 100)
    sock.setsockopt(zmq.RECONNECT_IVL_MAX, 1000)
    return sock


__all__ = ["DEFAULT_BASE", "Endpoints", "LinkError", "SchemaError", "configure", "is_loopback", "parse_endpoint",
           "recv_message", "recv_routed"]
