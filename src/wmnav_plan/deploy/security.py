"""CurveZMQ on the deployment link: key files, the base's allow-list, the brain's pinned
base key (docs/deploy.md, "Keys").

`make_keys(DIR)` writes two folders, one per machine:
- DIR/base/: base.key (public), base.key_secret (mode 0600), allowed/brain.key (the
  allow-list: public keys of the brains this base accepts);
- DIR/brain/: brain.key, brain.key_secret (0600), base.key (the base's public key, pinned).
Files use ZeroMQ's certificate format (zmq.auth.load_certificate reads them).

The base's sockets are CURVE servers; a ZAP handler (pyzmq's ThreadAuthenticator) accepts
only clients whose public key is in the allow-list directory, and counts the denials. A
secret key is read from its file and handed to libzmq; it never enters a message, a log
line, an output or an error text (errors name the file, never its content).
"""

from __future__ import annotations

import datetime
import logging
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator
from zmq.utils.monitor import recv_monitor_message

from .link import LinkError

log = logging.getLogger(__name__)

ZAP_DOMAIN = "wmnav"
"""The ZAP domain of the base's sockets."""

_HANDSHAKE_FAILED = (zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                     | zmq.EVENT_HANDSHAKE_FAILED_AUTH)


def _write_cert(path: Path, public: bytes, secret: bytes | None) -> None:
    kind = "Secret" if secret is not None else "Public"
    lines = [f"#   ****  Generated on {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M:%S} by wmnav-plan keys  ****",
             f"#   ZeroMQ CURVE {kind} Certificate",
             "#   Keep this file private: mode 0600, never copy it off this machine." if secret is not None
             else "#   Exchange securely, or upload with a secure transport.",
             "", "metadata", "curve", f'    public-key = "{public.decode()}"']
    if secret is not None:
        lines.append(f'    secret-key = "{secret.decode()}"')
    mode = 0o600 if secret is not None else 0o644
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "w") as f:
        f.write("\n".join(lines) + "\n")
    os.chmod(path, mode)


def make_keys(out: Path) -> dict[str, Path]:
    """Write a base and a brain key pair (see module docstring); refuses to overwrite."""
    base_dir, brain_dir = out / "base", out / "brain"
    for d in (base_dir, brain_dir):
        if (d / f"{d.name}.key_secret").exists():
            raise LinkError(f"{d} already holds keys; choose another --out (or delete them first)")
    (base_dir / "allowed").mkdir(parents=True, exist_ok=True)
    brain_dir.mkdir(parents=True, exist_ok=True)
    os.chmod(base_dir, 0o700)
    os.chmod(brain_dir, 0o700)
    base_pub, base_sec = zmq.curve_keypair()
    brain_pub, brain_sec = zmq.curve_keypair()
    _write_cert(base_dir / "base.key", base_pub, None)
    _write_cert(base_dir / "base.key_secret", base_pub, base_sec)
    _write_cert(base_dir / "allowed" / "brain.key", brain_pub, None)
    _write_cert(brain_dir / "brain.key", brain_pub, None)
    _write_cert(brain_dir / "brain.key_secret", brain_pub, brain_sec)
    _write_cert(brain_dir / "base.key", base_pub, None)
    return {"base": base_dir, "brain": brain_dir, "allowed": base_dir / "allowed"}


def _load(path: Path, secret: bool) -> tuple[bytes, bytes | None]:
    if not path.is_file():
        raise LinkError(f"no key file {path}")
    if secret:
        mode = stat.S_IMODE(path.stat().st_mode)
        if mode & 0o077:
            raise LinkError(f"{path} is readable by others (mode {mode:04o}); chmod 600 it")
    try:
        public, sec = zmq.auth.load_certificate(str(path))
    except (OSError, ValueError, zmq.ZMQError):
        raise LinkError(f"{path} is not a CurveZMQ certificate") from None
    if public is None or len(public) != 40 or (secret and (sec is None or len(sec) != 40)):
        raise LinkError(f"{path} is not a CurveZMQ {'secret' if secret else 'public'} certificate")
    return public, sec


@dataclass
class CurveServer:
    """The base's side: its key pair and the allow-list; `server(sock)` before bind."""

    keys: Path
    allow: Path | None = None
    public: bytes = field(init=False, repr=False)
    _secret: bytes = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.public, self._secret = _load(self.keys / "base.key_secret", secret=True)
        self.allow = self.allow or self.keys / "allowed"
        if not self.allow.is_dir():
            raise LinkError(f"no allow-list directory {self.allow}")
        self.allowed = sorted(p.name for p in self.allow.glob("*.key"))
        if not self.allowed:
            raise LinkError(f"the allow-list {self.allow} holds no *.key file: no brain could connect")
        self.auth: _CountingAuthenticator | None = None
        self._monitors: list[zmq.Socket] = []
        self.handshake_failures = 0
        self._verdicts = (0, 0)

    def start(self, ctx: zmq.Context) -> None:
        self.auth = _CountingAuthenticator(ctx)
        self.auth.start()
        self.auth.configure_curve(domain=ZAP_DOMAIN, location=str(self.allow))
        log.info("CurveZMQ: base key %s, %d allowed brain key(s) in %s", self.public.decode()[:8] + "...",
                 len(self.allowed), self.allow)

    def server(self, sock: zmq.Socket) -> None:
        sock.curve_secretkey = self._secret
        sock.curve_publickey = self.public
        sock.curve_server = True
        sock.zap_domain = ZAP_DOMAIN.encode()
        self._monitors.append(sock.get_monitor_socket(_HANDSHAKE_FAILED))

    def poll(self) -> None:
        """Count the handshakes that failed since the last call (no key, wrong key, denied)."""
        for m in self._monitors:
            while m.poll(0):
                try:
                    recv_monitor_message(m, zmq.NOBLOCK)
                except zmq.Again:
                    break
                self.handshake_failures += 1

    def stats(self) -> dict:
        self.poll()
        if self.auth is not None:
            self._verdicts = (self.auth.denied, self.auth.allowed)
        denied, allowed = self._verdicts
        return {"curve": True, "handshake_failures": self.handshake_failures, "zap_denied": denied,
                "zap_allowed": allowed}

    def stop(self) -> None:
        self.stats()  # keep the counts
        for m in self._monitors:
            m.close(0)
        self._monitors = []
        if self.auth is not None:
            self.auth.stop()
            self.auth = None


@dataclass
class CurveClient:
    """The brain's (or any allowed client's) side: its key pair and the pinned base key."""

    keys: Path
    public: bytes = field(init=False, repr=False)
    _secret: bytes = field(init=False, repr=False)
    server_public: bytes = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.public, self._secret = _load(self.keys / "brain.key_secret", secret=True)
        self.server_public, _ = _load(self.keys / "base.key", secret=False)

    def client(self, sock: zmq.Socket) -> None:
        sock.curve_secretkey = self._secret
        sock.curve_publickey = self.public
        sock.curve_serverkey = self.server_public


class _CountingAuthenticator(ThreadAuthenticator):
    """pyzmq's ZAP handler, counting its verdicts."""

    def __init__(self, ctx: zmq.Context) -> None:
        super().__init__(ctx, log=logging.getLogger("wmnav_plan.deploy.zap"))
        self.denied = 0
        self.allowed = 0

    def _send_zap_reply(self, request_id, status_code, status_text, user_id="anonymous") -> None:
        if status_code == b"200":
            self.allowed += 1
        else:
            self.denied += 1
            log.warning("CurveZMQ: a client was refused (%s)", status_text.decode(errors="replace")[:80])
        super()._send_zap_reply(request_id, status_code, status_text, user_id)
