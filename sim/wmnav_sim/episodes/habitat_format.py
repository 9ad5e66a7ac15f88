"""ObjectNav episodes files in Habitat's dataset format (json.gz).

Top level: {"episodes": [...], "goals_by_category": {...}, "category_to_task_category_id":
{...}, "category_to_scene_annotation_category_id": {...}, "wmnav": {...}}; habitat-lab 0.3's
`ObjectNavDatasetV1.from_json` reads it as it is (tests/test_habitat_compat.py checks what it
reads).
- episode: episode_id (str), scene_id (str: a house file path relative to the dataset
  file, "procthor:<name>" or "gen:<seed>"), start_position [x, y, z], start_rotation [x, y, z, w],
  object_category, goals [] (Habitat requires the field; the goals are under
  goals_by_category), info {geodesic_distance, euclidean_distance, closest_goal_object_id}.
- goals_by_category[f"{basename(scene_id)}_{category}"] (Habitat's key; a dataset whose
  scene ids share a base name cannot be written): list of {position, object_id,
  object_category, object_name, view_points: [{agent_state: {position, rotation}, iou}]}.
  Version 1 files keyed by the whole scene_id are still read.
- category_to_task_category_id and category_to_scene_annotation_category_id: the same keys
  (every goal category) and ids; Habitat asserts the two have the same keys.
- wmnav: format/version, the frame convention, the goals-key scheme, the generator
  arguments ("meta"), skipped houses and generation notes.

Frame (see `frames`): positions are Habitat's y-up frame, habitat = [x_world, z_world,
-y_world] (floor z = 0); rotations are quaternions [x, y, z, w] about Habitat +y by
yaw - pi/2, with the agent looking along its -z. Distances are metres.

Files are deterministic: JSON with sorted keys and fixed rounding (positions 1e-6 m,
quaternions 1e-9, iou 1e-4), gzip with mtime 0, so the same dataset gives identical bytes.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import posixpath
import zlib
from pathlib import Path
from typing import Any

from wmnav_sim.house.model import GOAL_CATEGORIES

from .frames import habitat_quat_to_yaw, habitat_to_world, world_to_habitat, yaw_to_habitat_quat
from .model import Dataset, Episode, EpisodeError, Goal, ViewPoint, goals_key

FORMAT = "wmnav-objectnav"
VERSION = 2
FRAME_DOC = {
    "habitat_position": "[x_world, z_world, -y_world]; world is x-y horizontal, z up, metres; floor z = 0",
    "habitat_rotation": "quaternion [x, y, z, w] about habitat +y by phi = yaw - pi/2 "
                        "(yaw radians CCW from world +x; the agent looks along its -z)",
}
GOALS_KEY_DOC = "goals_by_category key = f'{basename(scene_id)}_{object_category}' (Habitat's)"
QUAT_TOL = 1e-3
"""Largest accepted deviation of a rotation's norm from 1."""


def _r(v: float, nd: int) -> float:
    return round(float(v), nd) + 0.0  # + 0.0 turns -0.0 into 0.0


def _pos(x: float, y: float, z: float = 0.0) -> list[float]:
    return [_r(v, 6) for v in world_to_habitat(x, y, z)]


def _rot(yaw: float) -> list[float]:
    return [_r(v, 9) for v in yaw_to_habitat_quat(yaw)]


def dataset_to_dict(ds: Dataset) -> dict[str, Any]:
    """The Habitat-format dict of a dataset (see module docstring)."""
    episodes = [{
        "episode_id": e.episode_id, "scene_id": e.scene_id,
        "start_position": _pos(e.start[0], e.start[1]), "start_rotation": _rot(e.start[2]),
        "object_category": e.object_category, "goals": [],
        "info": {"geodesic_distance": _r(e.geodesic_distance, 6), "euclidean_distance": _r(e.euclidean_distance, 6),
                 "closest_goal_object_id": e.closest_goal_object_id},
    } for e in ds.episodes]
    goals = {key: [{
        "position": _pos(*g.position), "object_id": g.object_id, "object_category": g.object_category,
        "object_name": g.object_name,
        "view_points": [{"agent_state": {"position": _pos(v.x, v.y), "rotation": _rot(v.yaw)}, "iou": _r(v.iou, 4)}
                        for v in g.view_points],
    } for g in gs] for key, gs in ds.goals.items()}
    written: dict[str, Any] = {}
    owner: dict[str, str] = {}
    for e in ds.episodes:
        hkey = habitat_goals_key(e.scene_id, e.object_category)
        if owner.setdefault(hkey, e.scene_id) != e.scene_id:
            raise EpisodeError(f"scenes {owner[hkey]!r} and {e.scene_id!r} share the base name "
                               f"{posixpath.basename(e.scene_id)!r}: Habitat's goals keys would collide")
        written[hkey] = goals[goals_key(e.scene_id, e.object_category)]
    category_ids = {c: i for i, c in enumerate(GOAL_CATEGORIES)}
    return {
        "episodes": episodes,
        "goals_by_category": written,
        "category_to_task_category_id": category_ids,
        "category_to_scene_annotation_category_id": dict(category_ids),
        "wmnav": {"format": FORMAT, "version": VERSION, "frame": FRAME_DOC, "goals_key": GOALS_KEY_DOC,
                  "meta": ds.meta, "skipped": ds.skipped, "notes": ds.notes},
    }


def habitat_goals_key(scene_id: str, category: str) -> str:
    """Habitat's goals_by_category key of an episode: the scene_id's base name and category."""
    return f"{posixpath.basename(scene_id)}_{category}"


def dataset_bytes(ds: Dataset) -> bytes:
    """The gzip-compressed, deterministic file contents of a dataset."""
    text = json.dumps(dataset_to_dict(ds), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return gzip.compress(text.encode("utf-8"), compresslevel=9, mtime=0)


def save_dataset(ds: Dataset, path: str | Path) -> None:
    """Write a dataset to a .json.gz file (atomically: a temporary file renamed into place).
    Raises OSError if the file cannot be written, EpisodeError if Habitat's goals keys of two
    scenes would collide."""
    p = Path(path)
    data = dataset_bytes(ds)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:  # normal permissions (umask), unlike mkstemp's 0600
            f.write(data)
        os.replace(tmp, p)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise


def load_dataset(path: str | Path) -> Dataset:
    """Read and validate an episodes .json.gz file; raises EpisodeError naming the file and
    the first problem."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise EpisodeError(f"{p}: no such file") from None
    except OSError as e:
        raise EpisodeError(f"{p}: cannot read ({e.strerror or e})") from None
    try:
        text = gzip.decompress(raw).decode("utf-8")
    except (OSError, EOFError, zlib.error, UnicodeDecodeError) as e:
        raise EpisodeError(f"{p}: not a gzip-compressed episodes file ({e})") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise EpisodeError(f"{p}: not valid JSON (line {e.lineno}: {e.msg})") from None
    try:
        return dataset_from_dict(d)
    except EpisodeError as e:
        raise EpisodeError(f"{p}: {e}") from None


# -- validation -----------------------------------------------------------------------------

def _get(d: Any, key: str, where: str) -> Any:
    if not isinstance(d, dict):
        raise EpisodeError(f"{where}: expected an object, got {type(d).__name__}")
    if key not in d:
        raise EpisodeError(f"{where}: missing key {key!r}")
    return d[key]


def _nums(v: Any, n: int, what: str) -> list[float]:
    if not (isinstance(v, list) and len(v) == n and all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                                          for a in v)):
        raise EpisodeError(f"{what}: expected a list of {n} numbers, got {v!r}")
    if not all(math.isfinite(a) for a in v):
        raise EpisodeError(f"{what}: non-finite value in {v!r}")
    return [float(a) for a in v]


def _num(v: Any, what: str) -> float:
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise EpisodeError(f"{what}: expected a finite number, got {v!r}")
    return float(v)


def _str(v: Any, what: str) -> str:
    if isinstance(v, bool) or not isinstance(v, (str, int)):
        raise EpisodeError(f"{what}: expected a string, got {v!r}")
    return str(v)


def _category(v: Any, what: str) -> str:
    c = _str(v, what)
    if c not in GOAL_CATEGORIES:
        raise EpisodeError(f"{what}: unknown category {c!r} (known: {', '.join(GOAL_CATEGORIES)})")
    return c


def _yaw(q: Any, what: str) -> float:
    qq = _nums(q, 4, what)
    norm = math.sqrt(sum(a * a for a in qq))
    if abs(norm - 1.0) > QUAT_TOL:
        raise EpisodeError(f"{what}: not a unit quaternion (norm {norm:.4f})")
    try:
        return habitat_quat_to_yaw(qq)
    except ValueError as e:
        raise EpisodeError(f"{what}: {e}") from None


def _xy(v: Any, what: str) -> tuple[float, float, float]:
    return habitat_to_world(_nums(v, 3, what))


def _goal(g: Any, where: str) -> Goal:
    vps = []
    raw_vps = _get(g, "view_points", where)
    if not isinstance(raw_vps, list):
        raise EpisodeError(f"{where}: view_points must be a list")
    for k, v in enumerate(raw_vps):
        w = f"{where} view point {k}"
        state = _get(v, "agent_state", w)
        x, y, _z = _xy(_get(state, "position", w), f"{w} position")
        iou = _num(_get(v, "iou", w), f"{w} iou")
        if not 0.0 <= iou <= 1.0:
            raise EpisodeError(f"{w}: iou {iou} outside [0, 1]")
        vps.append(ViewPoint(x=x, y=y, yaw=_yaw(_get(state, "rotation", w), f"{w} rotation"), iou=iou))
    oid = _str(_get(g, "object_id", where), f"{where} object_id")
    return Goal(object_id=oid, object_category=_category(_get(g, "object_category", where), f"{where} object_category"),
                object_name=_str(g.get("object_name", oid), f"{where} object_name"),
                position=_xy(_get(g, "position", where), f"{where} position"), view_points=tuple(vps))


def dataset_from_dict(d: Any) -> Dataset:
    """Validate a Habitat-format dict and convert it to a world-frame Dataset; raises
    EpisodeError with the first problem."""
    raw_eps = _get(d, "episodes", "top level")
    raw_goals = _get(d, "goals_by_category", "top level")
    cat_ids = _get(d, "category_to_task_category_id", "top level")
    if not isinstance(raw_eps, list):
        raise EpisodeError("'episodes' must be a list")
    if not isinstance(raw_goals, dict) or not isinstance(cat_ids, dict):
        raise EpisodeError("'goals_by_category' and 'category_to_task_category_id' must be objects")
    for c in cat_ids:
        _category(c, "category_to_task_category_id")
    goals: dict[str, tuple[Goal, ...]] = {}
    for key, gs in raw_goals.items():
        if not isinstance(gs, list):
            raise EpisodeError(f"goals_by_category[{key!r}] must be a list")
        goals[key] = tuple(_goal(g, f"goals_by_category[{key!r}] goal {k}") for k, g in enumerate(gs))
    episodes, seen = [], set()
    goals_read: dict[str, tuple[Goal, ...]] = {}
    for k, e in enumerate(raw_eps):
        where = f"episode {k}"
        eid = _str(_get(e, "episode_id", where), f"{where} episode_id")
        where = f"episode {k} (id {eid})"
        if eid in seen:
            raise EpisodeError(f"{where}: duplicate episode_id")
        seen.add(eid)
        scene = _str(_get(e, "scene_id", where), f"{where} scene_id")
        cat = _category(_get(e, "object_category", where), f"{where} object_category")
        if cat not in cat_ids:
            raise EpisodeError(f"{where}: category {cat!r} missing from category_to_task_category_id")
        x, y, _z = _xy(_get(e, "start_position", where), f"{where} start_position")
        yaw = _yaw(_get(e, "start_rotation", where), f"{where} start_rotation")
        info = _get(e, "info", where)
        key = goals_key(scene, cat)
        hkey = habitat_goals_key(scene, cat)
        if hkey in goals:  # version 2 (Habitat's key); version 1 keyed by the whole scene_id
            goals_read[key] = goals[hkey]
        elif key in goals:
            goals_read[key] = goals[key]
        else:
            raise EpisodeError(f"{where}: no goals_by_category entry {hkey!r}")
        episodes.append(Episode(
            episode_id=eid, scene_id=scene, start=(x, y, yaw), object_category=cat,
            geodesic_distance=_num(_get(info, "geodesic_distance", f"{where} info"), f"{where} geodesic_distance"),
            euclidean_distance=_num(_get(info, "euclidean_distance", f"{where} info"), f"{where} euclidean_distance"),
            closest_goal_object_id=_str(_get(info, "closest_goal_object_id", f"{where} info"),
                                        f"{where} closest_goal_object_id")))
    wm = d.get("wmnav", {})
    if not isinstance(wm, dict):
        raise EpisodeError("'wmnav' must be an object")
    return Dataset(episodes=episodes, goals=goals_read, meta=dict(wm.get("meta", {})),
                   skipped=dict(wm.get("skipped", {})), notes=list(wm.get("notes", [])))
