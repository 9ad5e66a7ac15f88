"""Episodes files as habitat-lab 0.3.x reads them (`ObjectNavDatasetV1.from_json`).

habitat-lab needs habitat-sim (and magnum), which cannot be installed from PyPI here, so the
test asserts what its reader reads rather than calling it: the two category maps with the same
keys, every episode's `goals` field and its goals under `goals_by_category[f"{basename(scene_id)}
_{object_category}"]`, and only keyword arguments its attrs classes accept. (Checked once by
hand with habitat-lab 0.3.3's own reader and stand-in habitat-sim modules: both file kinds
below load, with every episode's goals.)
"""

from __future__ import annotations

import gzip
import json
import posixpath

import pytest

from wmnav_sim.episodes import cli
from wmnav_sim.episodes.habitat_format import (dataset_from_dict, dataset_to_dict, habitat_goals_key,
                                               load_dataset)
from wmnav_sim.episodes.model import EpisodeError, goals_key
from wmnav_sim.house.io import save_house

from test_episodes import three_rooms

# habitat-lab 0.3.x attrs fields (keyword arguments the reader passes the JSON objects to)
EPISODE_FIELDS = {"episode_id", "scene_id", "scene_dataset_config", "additional_obj_config_paths", "start_position",
                  "start_rotation", "info", "goals", "start_room", "shortest_paths", "object_category"}
EPISODE_REQUIRED = {"episode_id", "scene_id", "start_position", "start_rotation", "goals", "object_category"}
GOAL_FIELDS = {"position", "radius", "object_id", "object_name", "object_name_id", "object_category", "room_id",
               "room_name", "view_points"}
VIEW_FIELDS = {"agent_state", "iou"}
AGENT_STATE_FIELDS = {"position", "rotation"}


def _run(argv: list[str]) -> int:
    return cli.main(argv)  # as `wmnav-plan episodes`: a bad input is one line and exit 2


def check_habitat_objectnav(d: dict) -> int:
    """Assert what ObjectNavDatasetV1.from_json requires of a parsed episodes file; returns
    the number of goals the episodes resolve to."""
    task = d["category_to_task_category_id"]
    annotation = d.get("category_to_scene_annotation_category_id", d.get("category_to_mp3d_category_id"))
    assert isinstance(task, dict) and isinstance(annotation, dict)
    assert len(task) == len(annotation) and set(task) == set(annotation)
    assert isinstance(d["episodes"], list) and d["episodes"]
    assert isinstance(d["goals_by_category"], dict)
    for key, goals in d["goals_by_category"].items():
        assert isinstance(goals, list), key
        for g in goals:
            assert set(g) <= GOAL_FIELDS and "position" in g, (key, set(g) - GOAL_FIELDS)
            assert len(g["position"]) == 3
            for v in g["view_points"]:
                assert set(v) == VIEW_FIELDS
                assert set(v["agent_state"]) <= AGENT_STATE_FIELDS and "position" in v["agent_state"]
                assert len(v["agent_state"]["position"]) == 3 and len(v["agent_state"]["rotation"]) == 4
    n_goals = 0
    for e in d["episodes"]:
        assert EPISODE_REQUIRED <= set(e) <= EPISODE_FIELDS, set(e) ^ EPISODE_FIELDS
        assert e["goals"] is not None
        assert e["object_category"] in task
        assert len(e["start_position"]) == 3 and len(e["start_rotation"]) == 4
        key = f"{posixpath.basename(e['scene_id'])}_{e['object_category']}"  # Habitat's goals_key
        assert key in d["goals_by_category"], key
        n_goals += len(d["goals_by_category"][key])
    return n_goals


def test_episodes_file_meets_habitat_lab_reader(tmp_path, capsys):
    hdir = tmp_path / "houses" / "mine"
    hdir.mkdir(parents=True)
    save_house(three_rooms(), hdir / "three.json")
    out = tmp_path / "eps.json.gz"
    assert _run(["--houses", str(hdir / "three.json"), "procthor:h0007", "--generate", "1", "--per-house", "3",
                 "--out", str(out)]) == 0
    d = json.loads(gzip.decompress(out.read_bytes()))
    assert {e["scene_id"].split(":")[0] for e in d["episodes"]} == {"houses/mine/three.json", "procthor", "gen"}
    assert check_habitat_objectnav(d) >= len(d["episodes"])
    assert d["category_to_scene_annotation_category_id"] == d["category_to_task_category_id"]
    # and our own reader gives every episode its goals back
    ds = load_dataset(out)
    assert all(ds.goals_for(e) for e in ds.episodes)


def test_version_1_files_still_load(tmp_path):
    """Version 1 keyed goals by the whole scene_id and had no annotation map or episode goals."""
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes

    ds = generate_episodes([("houses/three.json", three_rooms())], EpisodeConfig(per_house=4, seed=1))
    d = dataset_to_dict(ds)
    v2 = dataset_from_dict(json.loads(json.dumps(d)))
    d.pop("category_to_scene_annotation_category_id")
    for e in d["episodes"]:
        e.pop("goals")
    d["goals_by_category"] = {goals_key(e["scene_id"], e["object_category"]): d["goals_by_category"][
        habitat_goals_key(e["scene_id"], e["object_category"])] for e in d["episodes"]}
    assert all(k.startswith("houses/") for k in d["goals_by_category"])
    back = dataset_from_dict(d)
    assert [back.goals_for(e) for e in back.episodes] == [v2.goals_for(e) for e in v2.episodes]


def test_scenes_sharing_a_base_name_cannot_be_written(tmp_path, capsys):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        save_house(three_rooms(), tmp_path / sub / "three.json")
    out = tmp_path / "eps.json.gz"
    assert _run(["--houses", str(tmp_path / "a"), str(tmp_path / "b"), "--per-house", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "share the base name 'three.json'" in err[0]
    assert not out.exists()
    with pytest.raises(EpisodeError):
        from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes

        dataset_to_dict(generate_episodes([("a/three.json", three_rooms()), ("b/three.json", three_rooms())],
                                          EpisodeConfig(per_house=2, seed=1)))
