"""Reading and writing houses.

Our own format is JSON: {"format": "wmnav-house", "version": 1, "id", "rooms", "walls",
"doors", "objects", "start", "wall_height", "wall_thickness", "source"}, with the fields of
the dataclasses in `model`. `load_house` also accepts ProcTHOR house JSON (detected by its
`floorPolygon` rooms) and imports it, and a shipped ProcTHOR house by name ("procthor:h0007",
see `shipped`). Every problem raises `HouseError` naming the file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from wmnav_plan.files import read_text

from .model import Door, House, HouseError, HouseObject, Room, Wall
from .shipped import PREFIX, is_shipped_ref, shipped_house_text
from .validate import validate_house

FORMAT = "wmnav-house"
VERSION = 1


def house_to_dict(house: House) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "version": VERSION,
        "id": house.id,
        "rooms": [{"id": r.id, "type": r.type, "polygon": [list(p) for p in r.polygon]} for r in house.rooms],
        "walls": [
            {"id": w.id, "room_id": w.room_id, "p0": list(w.p0), "p1": list(w.p1),
             "openings": [list(o) for o in w.openings]}
            for w in house.walls
        ],
        "doors": [
            {"id": d.id, "rooms": list(d.rooms), "p0": list(d.p0), "p1": list(d.p1), "height": d.height}
            for d in house.doors
        ],
        "objects": [
            {"id": o.id, "category": o.category, "center": list(o.center), "size": list(o.size),
             "yaw": o.yaw, "room_id": o.room_id, "source_type": o.source_type}
            for o in house.objects
        ],
        "start": list(house.start),
        "wall_height": house.wall_height,
        "wall_thickness": house.wall_thickness,
        "source": house.source,
    }


def _pt(v: Any, what: str) -> tuple[float, float]:
    if not (isinstance(v, (list, tuple)) and len(v) == 2):
        raise HouseError(f"{what}: expected [x, y], got {v!r}")
    x, y = float(v[0]), float(v[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise HouseError(f"{what}: non-finite coordinate {v!r}")
    return x, y


def _vec(v: Any, n: int, what: str) -> tuple[float, ...]:
    if not (isinstance(v, (list, tuple)) and len(v) == n):
        raise HouseError(f"{what}: expected {n} numbers, got {v!r}")
    out = tuple(float(a) for a in v)
    if not all(math.isfinite(a) for a in out):
        raise HouseError(f"{what}: non-finite value {v!r}")
    return out


def house_from_dict(d: dict[str, Any]) -> House:
    """Build a House from our JSON dict, checking it; raises HouseError."""
    if not isinstance(d, dict):
        raise HouseError("house JSON must be an object")
    if d.get("format") != FORMAT:
        raise HouseError(f"not a {FORMAT} file (format={d.get('format')!r})")
    if d.get("version") != VERSION:
        raise HouseError(f"unsupported {FORMAT} version {d.get('version')!r} (expected {VERSION})")
    try:
        rooms = tuple(
            Room(str(r["id"]), str(r["type"]), tuple(_pt(p, f"room {r['id']} polygon") for p in r["polygon"]))
            for r in d["rooms"]
        )
        walls = tuple(
            Wall(str(w["id"]), None if w.get("room_id") is None else str(w["room_id"]),
                 _pt(w["p0"], f"wall {w['id']} p0"), _pt(w["p1"], f"wall {w['id']} p1"),
                 tuple(_vec(o, 3, f"wall {w['id']} opening") for o in w.get("openings", ())))
            for w in d["walls"]
        )
        doors = tuple(
            Door(str(x["id"]), (str(x["rooms"][0]), None if x["rooms"][1] is None else str(x["rooms"][1])),
                 _pt(x["p0"], f"door {x['id']} p0"), _pt(x["p1"], f"door {x['id']} p1"), float(x.get("height", 2.1)))
            for x in d["doors"]
        )
        objects = tuple(
            HouseObject(str(o["id"]), str(o["category"]), _vec(o["center"], 3, f"object {o['id']} center"),
                        _vec(o["size"], 3, f"object {o['id']} size"), float(o.get("yaw", 0.0)),
                        o.get("room_id"), str(o.get("source_type", "")))
            for o in d["objects"]
        )
        house = House(
            id=str(d["id"]), rooms=rooms, walls=walls, doors=doors, objects=objects,
            start=_vec(d["start"], 3, "start"), wall_height=float(d.get("wall_height", 2.7)),
            wall_thickness=float(d.get("wall_thickness", 0.1)), source=dict(d.get("source", {})),
        )
    except HouseError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise HouseError(f"malformed house JSON ({type(e).__name__}: {e})") from None
    validate_house(house)
    return house


def save_house(house: House, path: str | Path) -> None:
    Path(path).write_text(json.dumps(house_to_dict(house), indent=1, sort_keys=False) + "\n")


def load_house(path: str | Path) -> House:
    """Load our house JSON or a ProcTHOR house JSON, from a file or a shipped house named
    "procthor:<name>" (see `shipped`); raises HouseError naming the file."""
    if is_shipped_ref(path):
        ref = str(path)
        p, source = Path(ref[len(PREFIX):]), ref
        text = shipped_house_text(ref)
    else:
        p = Path(path)
        source = str(p)
        text = read_text(p, HouseError)
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise HouseError(f"{source}: not valid JSON (line {e.lineno}: {e.msg})") from None
    except RecursionError:
        raise HouseError(f"{source}: not valid JSON (nested too deeply)") from None
    try:
        if isinstance(d, dict) and d.get("format") == FORMAT:
            return house_from_dict(d)
        if isinstance(d, dict) and isinstance(d.get("rooms"), list) and d["rooms"] and \
                isinstance(d["rooms"][0], dict) and "floorPolygon" in d["rooms"][0]:
            from .procthor import import_procthor  # local import: the importer pulls in the asset table

            return import_procthor(d, house_id=p.stem, source_path=source)
        raise HouseError("neither a wmnav-house file nor a ProcTHOR house")
    except HouseError as e:
        raise type(e)(f"{source}: {e}") from None
