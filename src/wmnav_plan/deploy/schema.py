"""The deployment link's message schema, version 2 (docs/deploy.md describes it for a base
written in another language).

A message is a ZeroMQ multipart message: frame 0 is a UTF-8 JSON object (the header), frames
1..n are raw little-endian C-order numpy buffers described, in order, by the header's
`buffers` list ([{"name", "dtype", "shape"}]). Nothing is pickled. Every header carries
`schema` ("wmnav-deploy"), `version` (SCHEMA_VERSION) and `type`, plus the fields `FIELDS` lists
for its type (JSON numbers must be finite). `decode` checks all of it and raises
`SchemaError` (or `VersionMismatch`, checked first) naming what is wrong; it never returns a
message that does not follow the schema.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from wmnav_plan.interfaces import CameraSpec, CameraView, Panorama, Pose2D, PoseFix, RobotSpec, SemanticLabel

SCHEMA = "wmnav-deploy"
"""The `schema` field of every header."""
SCHEMA_VERSION = 2
"""The `version` field of every header; a peer speaking another version is refused. Version 2:
a state's fix carries `odom`, the cumulative odometry at the fix's instant."""
MAX_HEADER_BYTES = 8 << 20
"""Largest header accepted, bytes (a hello_ack carries the simulated house's JSON)."""
MAX_BUFFER_BYTES = 64 << 20
"""Largest total of a message's buffers, bytes (six 640x480 RGB-D-semantic views are ~22 MB)."""
DTYPES = ("uint8", "int32", "float32", "float64")
"""Buffer dtypes a message may carry (little-endian)."""


class SchemaError(ValueError):
    """A message that does not follow the schema; the text says what is wrong."""


class VersionMismatch(SchemaError):
    """A well-formed header of another schema version."""

    def __init__(self, theirs: Any) -> None:
        super().__init__(f"peer speaks schema version {theirs!r}, this side speaks {SCHEMA_VERSION}")
        self.theirs = theirs


_NUM = "number"
_INT = "int"
_OPT_DICT = "dict or null"
# message type -> required field -> kind; see docs/deploy.md for who sends what
FIELDS: dict[str, dict[str, Any]] = {
    # brain -> base, request socket (DEALER -> ROUTER)
    "hello": {"session": str, "req": _INT},
    "hb": {"session": str, "seq": _INT},
    "capture": {"req": _INT, "yaw_offset": _NUM},
    "panorama": {"req": _INT},
    "estop": {"req": _INT, "reason": str},
    "reset": {"req": _INT},
    "sim_fault": {"req": _INT, "fault": str, "seconds": _NUM},
    "stats": {"req": _INT},
    "bye": {"session": str},
    # brain -> base, command socket (PUSH -> PULL, latest only)
    "cmd": {"session": str, "seq": _INT, "base_t": _NUM, "v": _NUM, "omega": _NUM},
    # base -> brain, replies (ROUTER -> DEALER)
    "hello_ack": {"req": _INT, "base_session": str, "robot": dict, "camera": dict, "episode": _OPT_DICT,
                  "panorama": str, "odometry_hz": _NUM},
    "view": {"req": _INT, "yaw_offset": _NUM, "stamp": _NUM, "labels": dict},
    "pano": {"req": _INT, "stamp": _NUM, "views": list},
    "ack": {"req": _INT, "what": str, "estopped": bool},
    "error": {"req": _INT, "code": str, "message": str},
    "stats_ack": {"req": _INT, "stats": dict},
    # base -> brain, state socket (PUB -> SUB, latest only)
    "state": {"base_session": str, "seq": _INT, "t": _NUM, "odom": list, "odom_seq": _INT, "odom_t": _NUM,
              "v": _NUM, "omega": _NUM, "fix": _OPT_DICT, "contacts": _INT, "estopped": bool, "brain": str,
              "watchdog": dict},
}
"""Required fields of each message type (extra fields are allowed and ignored)."""

ERROR_CODES = ("version", "malformed", "busy", "estopped", "unsupported", "camera")
"""`code` of an error reply."""


@dataclass
class Message:
    type: str
    header: dict[str, Any]
    buffers: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Any:
        return self.header[key]

    def get(self, key: str, default: Any = None) -> Any:
        return self.header.get(key, default)


def encode(type_: str, fields: dict[str, Any] | None = None, buffers: dict[str, np.ndarray] | None = None,
           version: int = SCHEMA_VERSION) -> list[bytes]:
    """The frames of one message (`version` is for tests of a mismatched peer)."""
    if type_ not in FIELDS:
        raise ValueError(f"unknown message type {type_!r}")
    header: dict[str, Any] = {"schema": SCHEMA, "version": version, "type": type_}
    header.update(fields or {})
    frames: list[bytes] = []
    if buffers:
        specs = []
        for name, arr in buffers.items():
            a = np.ascontiguousarray(arr)
            if a.dtype.name not in DTYPES:
                raise ValueError(f"buffer {name}: dtype {a.dtype} is not one of {DTYPES}")
            a = a.astype(a.dtype.newbyteorder("<"), copy=False)
            specs.append({"name": name, "dtype": a.dtype.name, "shape": list(a.shape)})
            frames.append(a.tobytes())
        header["buffers"] = specs
    return [json.dumps(header, allow_nan=False, separators=(",", ":")).encode()] + frames


def _reject_constant(name: str) -> float:
    raise SchemaError(f"non-finite number {name} in header")


def _kind_ok(value: Any, kind: Any) -> bool:
    if kind == _NUM:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if kind == _INT:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == _OPT_DICT:
        return value is None or isinstance(value, dict)
    return isinstance(value, kind)


def decode(frames: list[bytes]) -> Message:
    """Parse and check one multipart message (see module docstring)."""
    if not frames:
        raise SchemaError("empty message")
    raw = frames[0]
    if len(raw) > MAX_HEADER_BYTES:
        raise SchemaError(f"header of {len(raw)} bytes exceeds {MAX_HEADER_BYTES}")
    try:
        header = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
    except SchemaError:
        raise
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise SchemaError(f"header is not JSON ({type(e).__name__})") from None
    if not isinstance(header, dict):
        raise SchemaError("header is not a JSON object")
    if header.get("schema") != SCHEMA:
        raise SchemaError(f"not a {SCHEMA} message (schema field {str(header.get('schema'))[:40]!r})")
    if header.get("version") != SCHEMA_VERSION:
        raise VersionMismatch(header.get("version"))
    type_ = header.get("type")
    if not isinstance(type_, str) or type_ not in FIELDS:
        raise SchemaError(f"unknown message type {str(type_)[:40]!r}")
    for name, kind in FIELDS[type_].items():
        if name not in header:
            raise SchemaError(f"{type_}: missing field {name!r}")
        if not _kind_ok(header[name], kind):
            raise SchemaError(f"{type_}: field {name!r} must be a {getattr(kind, '__name__', kind)}")
    buffers = _decode_buffers(type_, header, frames[1:])
    msg = Message(type_, header, buffers)
    if type_ == "state":
        _check_state(msg)
    return msg


def _decode_buffers(type_: str, header: dict, frames: list[bytes]) -> dict[str, np.ndarray]:
    specs = header.get("buffers", [])
    if not isinstance(specs, list) or len(specs) != len(frames):
        raise SchemaError(f"{type_}: {len(frames)} buffer frames but "
                          f"{len(specs) if isinstance(specs, list) else 'no'} buffer descriptions")
    total = sum(len(f) for f in frames)
    if total > MAX_BUFFER_BYTES:
        raise SchemaError(f"{type_}: {total} bytes of buffers exceed {MAX_BUFFER_BYTES}")
    out: dict[str, np.ndarray] = {}
    for spec, data in zip(specs, frames):
        if not isinstance(spec, dict) or not isinstance(spec.get("name"), str):
            raise SchemaError(f"{type_}: a buffer description lacks a name")
        name, dtype, shape = spec["name"], spec.get("dtype"), spec.get("shape")
        if dtype not in DTYPES:
            raise SchemaError(f"{type_}: buffer {name[:40]!r} has dtype {str(dtype)[:20]!r}, not one of {DTYPES}")
        if (not isinstance(shape, list) or len(shape) > 4
                or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape)):
            raise SchemaError(f"{type_}: buffer {name[:40]!r} has a bad shape")
        dt = np.dtype(dtype).newbyteorder("<")
        if math.prod(shape) * dt.itemsize != len(data):
            raise SchemaError(f"{type_}: buffer {name[:40]!r} holds {len(data)} bytes, its shape {shape} "
                              f"and dtype need {math.prod(shape) * dt.itemsize}")
        out[name] = np.frombuffer(data, dtype=dt).reshape(shape).astype(dt.newbyteorder("="), copy=False)
    return out


def _finite_list(v: Any, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_kind_ok(x, _NUM) for x in v)


def _check_state(msg: Message) -> None:
    if not _finite_list(msg["odom"], 3):
        raise SchemaError("state: odom must be [x, y, yaw]")
    fix = msg["fix"]
    if fix is not None:
        if not (_kind_ok(fix.get("seq"), _INT) and _kind_ok(fix.get("t"), _NUM) and _finite_list(fix.get("pose"), 3)
                and _finite_list(fix.get("odom"), 3) and _kind_ok(fix.get("std_xy"), _NUM)
                and _kind_ok(fix.get("std_yaw"), _NUM) and fix["std_xy"] > 0 and fix["std_yaw"] > 0):
            raise SchemaError("state: fix must be {seq, t, pose [x, y, yaw], odom [x, y, yaw], std_xy > 0, "
                              "std_yaw > 0}")
    truth = msg.get("truth")
    if truth is not None and not _finite_list(truth, 3):
        raise SchemaError("state: truth must be [x, y, yaw]")


# -- payload helpers ----------------------------------------------------------------------
def spec_to_dict(spec: RobotSpec | CameraSpec) -> dict[str, Any]:
    return asdict(spec)


def robot_spec_from(d: dict[str, Any]) -> RobotSpec:
    try:
        return RobotSpec(**{k: float(v) for k, v in d.items()})
    except (TypeError, ValueError) as e:
        raise SchemaError(f"hello_ack: bad robot spec ({e})") from None


def camera_spec_from(d: dict[str, Any]) -> CameraSpec:
    try:
        ints = {"width", "height"}
        return CameraSpec(**{k: (int(v) if k in ints else float(v)) for k, v in d.items()})
    except (TypeError, ValueError) as e:
        raise SchemaError(f"hello_ack: bad camera spec ({e})") from None


def fix_to_dict(seq: int, t: float, fix: PoseFix, odom: tuple[float, float, float]) -> dict[str, Any]:
    """A state's `fix`: measured at base time t, when the cumulative odometry read `odom` (the
    brain applies it at that point of its odometry, however late the state reaches it)."""
    p = fix.pose
    return {"seq": seq, "t": t, "pose": [p.x, p.y, p.yaw], "odom": [float(a) for a in odom],
            "std_xy": fix.std_xy, "std_yaw": fix.std_yaw}


def fix_from_dict(d: dict[str, Any]) -> PoseFix:
    return PoseFix(Pose2D(*(float(a) for a in d["pose"])), float(d["std_xy"]), float(d["std_yaw"]))


def _labels_to_dict(labels: dict[int, SemanticLabel]) -> dict[str, Any]:
    return {str(k): asdict(v) for k, v in labels.items()}


def _labels_from(d: Any, what: str) -> dict[int, SemanticLabel]:
    if not isinstance(d, dict):
        raise SchemaError(f"{what}: labels must be an object")
    try:
        return {int(k): SemanticLabel(**v) for k, v in d.items()}
    except (TypeError, ValueError) as e:
        raise SchemaError(f"{what}: bad labels ({e})") from None


def view_buffers(view: CameraView, suffix: str = "") -> dict[str, np.ndarray]:
    out = {f"rgb{suffix}": view.rgb, f"depth{suffix}": view.depth.astype(np.float32, copy=False)}
    if view.semantic is not None:
        out[f"semantic{suffix}"] = view.semantic.astype(np.int32, copy=False)
    return out


def view_fields(view: CameraView) -> dict[str, Any]:
    return {"yaw_offset": float(view.yaw_offset), "labels": _labels_to_dict(view.labels)}


def view_from(msg_fields: dict[str, Any], buffers: dict[str, np.ndarray], spec: CameraSpec,
              suffix: str = "", what: str = "view") -> CameraView:
    rgb, depth = buffers.get(f"rgb{suffix}"), buffers.get(f"depth{suffix}")
    sem = buffers.get(f"semantic{suffix}")
    shape = (spec.height, spec.width)
    if rgb is None or depth is None:
        raise SchemaError(f"{what}: rgb{suffix} and depth{suffix} buffers are required")
    if (rgb.dtype != np.uint8 or rgb.shape != shape + (3,) or depth.dtype != np.float32 or depth.shape != shape
            or (sem is not None and (sem.dtype != np.int32 or sem.shape != shape))):
        raise SchemaError(f"{what}: images must be {spec.width}x{spec.height} (uint8 rgb, float32 depth, int32 semantic)")
    yaw = msg_fields.get("yaw_offset")
    if not _kind_ok(yaw, _NUM):
        raise SchemaError(f"{what}: yaw_offset must be a number")
    return CameraView(rgb, depth, float(yaw), spec, sem, _labels_from(msg_fields.get("labels", {}), what))


def panorama_message(req: int, pano: Panorama) -> list[bytes]:
    buffers: dict[str, np.ndarray] = {}
    views = []
    for i, v in enumerate(pano.views):
        buffers.update(view_buffers(v, str(i)))
        views.append(view_fields(v))
    return encode("pano", {"req": req, "stamp": float(pano.stamp), "views": views}, buffers)


def panorama_from(msg: Message, spec: CameraSpec, n_views: int) -> Panorama:
    views = msg["views"]
    if len(views) != n_views or not all(isinstance(v, dict) for v in views):
        raise SchemaError(f"pano: {len(views)} views, expected {n_views}")
    return Panorama(tuple(view_from(v, msg.buffers, spec, str(i), f"pano view {i}") for i, v in enumerate(views)),
                    float(msg["stamp"]))
