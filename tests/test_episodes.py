"""ObjectNav episodes: Habitat json.gz format, frames, generation filters, CLI, loading."""

from __future__ import annotations

import gzip
import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from wmnav_sim.episodes import cli
from wmnav_sim.episodes.frames import (habitat_quat_to_yaw, habitat_to_world, quat_rotate, world_to_habitat,
                                       yaw_to_habitat_quat)
from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
from wmnav_sim.episodes.habitat_format import dataset_bytes, dataset_to_dict, load_dataset, save_dataset
from wmnav_sim.episodes.measures import HouseGoals, MeasureConfig, measure_config_for
from wmnav_sim.episodes.model import EpisodeError
from wmnav_sim.episodes.scenes import file_scene_id, resolve_scene
from wmnav_sim.house.io import save_house
from wmnav_sim.house.model import House, HouseError, HouseObject
from houses import rect_house




def three_rooms(hid: str = "three") -> House:
    """Living room and bedroom joined by a hallway (doors at its two ends), a chair, a bed,
    a sofa and a table; start in the hallway."""
    return rect_house(
        [("a", "living_room", (0.0, 0.0, 5.0, 4.0)), ("b", "hallway", (5.0, 0.0, 7.0, 8.0)),
         ("c", "bedroom", (0.0, 4.0, 5.0, 8.0))],
        [("d0", "a", "b", (5.0, 0.5), (5.0, 1.5)), ("d1", "b", "c", (5.0, 6.5), (5.0, 7.5))],
        [HouseObject("chair_0", "chair", (1.0, 3.5, 0.45), (0.5, 0.5, 0.9), source_type="ArmChair"),
         HouseObject("bed_0", "bed", (1.5, 6.0, 0.3), (1.6, 2.0, 0.6)),
         HouseObject("sofa_0", "sofa", (3.0, 0.5, 0.4), (2.0, 0.9, 0.8)),
         HouseObject("table_0", "table", (3.0, 2.2, 0.4), (1.0, 0.8, 0.8))],
        start=(6.025, 4.025, 0.0), hid=hid)


@pytest.fixture(scope="module")
def house() -> House:
    return three_rooms()


@pytest.fixture(scope="module")
def dataset(house):
    return generate_episodes([("houses/three.json", house)], EpisodeConfig(per_house=30, seed=7))


# -- frames -------------------------------------------------------------------------------

def test_quaternion_forward_maps_back_to_heading():
    for yaw in np.linspace(-math.pi, math.pi, 13, endpoint=False):
        q = yaw_to_habitat_quat(float(yaw))
        assert math.isclose(sum(a * a for a in q), 1.0, abs_tol=1e-12)
        f = quat_rotate(q, (0.0, 0.0, -1.0))  # habitat agent forward
        fw = habitat_to_world(f)  # back to world (x, y, z)
        assert fw == pytest.approx((math.cos(yaw), math.sin(yaw), 0.0), abs=1e-12)
        # up stays up; the rotation is proper
        assert quat_rotate(q, (0.0, 1.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
        assert math.isclose(math.remainder(habitat_quat_to_yaw(q) - yaw, 2 * math.pi), 0.0, abs_tol=1e-12)
    assert habitat_quat_to_yaw([0.0, 0.0, 0.0, 1.0]) == pytest.approx(math.pi / 2)  # identity looks along world +y


def test_position_conversion_is_a_proper_rotation():
    m = np.array([world_to_habitat(*e) for e in np.eye(3)]).T  # columns: images of world axes
    assert np.linalg.det(m) == pytest.approx(1.0)
    assert world_to_habitat(1.5, -2.0, 0.3) == [1.5, 0.3, 2.0]
    assert habitat_to_world(world_to_habitat(1.5, -2.0, 0.3)) == (1.5, -2.0, 0.3)


# -- format -------------------------------------------------------------------------------

def test_file_has_all_habitat_keys_and_types(dataset, house, tmp_path):
    path = tmp_path / "eps.json.gz"
    save_dataset(dataset, path)
    d = json.loads(gzip.decompress(path.read_bytes()))
    assert set(d) == {"episodes", "goals_by_category", "category_to_task_category_id",
                      "category_to_scene_annotation_category_id", "wmnav"}
    assert d["wmnav"]["format"] == "wmnav-objectnav" and "frame" in d["wmnav"]
    assert d["wmnav"]["meta"]["config"]["seed"] == 7
    hg = HouseGoals(house)
    g = hg.grid
    for e in d["episodes"]:
        assert set(e) == {"episode_id", "scene_id", "start_position", "start_rotation", "object_category", "goals",
                          "info"}
        assert isinstance(e["episode_id"], str) and e["scene_id"] == "houses/three.json"
        assert len(e["start_position"]) == 3 and e["start_position"][1] == 0.0
        q = e["start_rotation"]
        assert len(q) == 4 and math.isclose(math.sqrt(sum(a * a for a in q)), 1.0, abs_tol=1e-6)
        assert q[0] == 0.0 and q[2] == 0.0
        x, y, _ = habitat_to_world(e["start_position"])
        assert g.is_navigable(x, y) and hg.component[g.to_cell(x, y)]
        assert set(e["info"]) == {"geodesic_distance", "euclidean_distance", "closest_goal_object_id"}
        assert f"three.json_{e['object_category']}" in d["goals_by_category"]  # Habitat's key: the base name
    assert set(d["goals_by_category"]) == {"three.json_chair", "three.json_bed", "three.json_sofa"}
    objs = {o.id: o for o in house.objects}
    for key, goals in d["goals_by_category"].items():
        for goal in goals:
            assert set(goal) == {"position", "object_id", "object_category", "object_name", "view_points"}
            assert key.endswith("_" + goal["object_category"])
            o = objs[goal["object_id"]]
            assert habitat_to_world(goal["position"]) == pytest.approx(o.center)
            assert len(goal["view_points"]) >= 5
            region = hg.index(goal["object_category"]).regions[o.id]
            for vp in goal["view_points"]:
                assert 0.0 < vp["iou"] <= 1.0
                vx, vy, _ = habitat_to_world(vp["agent_state"]["position"])
                assert g.is_navigable(vx, vy) and region[g.to_cell(vx, vy)]
                # within 1.0 m of the footprint (axis-aligned boxes here)
                ddx = max(abs(vx - o.center[0]) - o.size[0] / 2, 0.0)
                ddy = max(abs(vy - o.center[1]) - o.size[1] / 2, 0.0)
                assert math.hypot(ddx, ddy) <= 1.0 + 1e-9
                # faces the object
                yaw = habitat_quat_to_yaw(vp["agent_state"]["rotation"])
                to_obj = math.atan2(o.center[1] - vy, o.center[0] - vx)
                assert abs(math.remainder(yaw - to_obj, 2 * math.pi)) < 1e-6
    chair = d["goals_by_category"]["three.json_chair"][0]
    assert chair["object_name"] == "ArmChair"


def test_view_point_iou_is_computed(dataset):
    ious = [v.iou for g in dataset.goals.values() for x in g for v in x.view_points]
    # a box shows at most two faces: at most about half its outline; varied, not constant
    assert max(ious) <= 0.55 and min(ious) < 0.3 and len(set(ious)) > 5


def test_round_trip_load_dataset(dataset, tmp_path):
    path = tmp_path / "eps.json.gz"
    save_dataset(dataset, path)
    back = load_dataset(path)
    assert len(back.episodes) == len(dataset.episodes)
    for a, b in zip(dataset.episodes, back.episodes):
        assert (a.episode_id, a.scene_id, a.object_category, a.closest_goal_object_id) == \
               (b.episode_id, b.scene_id, b.object_category, b.closest_goal_object_id)
        assert b.start == pytest.approx(a.start, abs=1e-6)
        assert b.geodesic_distance == pytest.approx(a.geodesic_distance, abs=1e-6)
    assert set(back.goals) == set(dataset.goals)
    for k in dataset.goals:
        for ga, gb in zip(dataset.goals[k], back.goals[k]):
            assert gb.object_id == ga.object_id and len(gb.view_points) == len(ga.view_points)
            assert gb.position == pytest.approx(ga.position, abs=1e-6)
    assert back.meta == json.loads(json.dumps(dataset.meta))
    assert measure_config_for(back.meta) == EpisodeConfig(per_house=30, seed=7).measure_config()
    assert measure_config_for({}) == MeasureConfig()
    assert back.goals_for(back.episodes[0])[0].object_category == back.episodes[0].object_category


# -- generation ---------------------------------------------------------------------------

def test_deterministic_and_seed_dependent(house):
    cfg = EpisodeConfig(per_house=12, seed=3)
    a = dataset_bytes(generate_episodes([("h", house)], cfg))
    b = dataset_bytes(generate_episodes([("h", house)], EpisodeConfig(per_house=12, seed=3)))
    c = dataset_bytes(generate_episodes([("h", house)], EpisodeConfig(per_house=12, seed=4)))
    assert a == b and a != c


def test_filters_and_reachability(dataset, house):
    hg = HouseGoals(house)
    assert len(dataset.episodes) == 30 and not dataset.skipped
    for e in dataset.episodes:
        assert 1.0 <= e.geodesic_distance <= 30.0
        assert 0.0 < e.euclidean_distance <= e.geodesic_distance * 1.0001
        idx = hg.index(e.object_category)
        # recomputed independently: single-source geodesic from the start to the goal region
        from_start = hg.grid.distance_field([e.start[:2]])
        assert e.geodesic_distance == pytest.approx(float(np.min(from_start[idx.region])), abs=1e-9)
        assert e.closest_goal_object_id in idx.regions
    counts = Counter(e.object_category for e in dataset.episodes)
    assert set(counts) == {"chair", "bed", "sofa"} and max(counts.values()) - min(counts.values()) <= 1
    assert len({e.start for e in dataset.episodes}) == len(dataset.episodes)


@pytest.mark.parametrize("which", ["three_rooms", "partition"])
def test_near_straight_episodes_are_rare(which, house):
    # with p the fraction of valid starts that are near-straight (geodesic/euclid < 1.1) and
    # q = 0.1 the chance of keeping one, they should make q p / (q p + 1 - p) of the episodes
    if which == "partition":  # one room, a partition with a 1 m gap at the top; chair bottom left
        house = rect_house([("a", "living_room", (0.0, 0.0, 8.0, 6.0))], walls=[((4.0, 0.0), (4.0, 5.0))],
                           objects=[HouseObject("chair_0", "chair", (1.5, 1.0, 0.45), (0.5, 0.5, 0.9))],
                           start=(6.025, 3.025, 0.0))
    idx = HouseGoals(house).index("chair")
    valid = np.isfinite(idx.field) & (idx.field >= 1.0)
    p = float(np.mean(idx.field[valid] / idx.euclid_field[valid] < 1.1))
    expected = 0.1 * p / (0.1 * p + 1.0 - p)
    n = 300
    ds = generate_episodes([("h", house)], EpisodeConfig(per_house=n, seed=1, categories=("chair",)))
    assert len(ds.episodes) == n
    frac = float(np.mean([e.geodesic_distance / e.euclidean_distance < 1.1 for e in ds.episodes]))
    sigma = math.sqrt(expected * (1 - expected) / n)
    assert abs(frac - expected) < 4 * sigma + 1e-3, (frac, expected, p)
    assert frac < 0.75 * p
    if which == "three_rooms":
        assert 0.15 < p < 0.5 and frac < 0.1


def test_skips_and_errors(house):
    empty = rect_house([("a", "living_room", (0.0, 0.0, 4.0, 4.0))], hid="empty")
    ds = generate_episodes([("h", house), ("e", empty)], EpisodeConfig(per_house=2))
    assert "e" in ds.skipped and "no goal object" in ds.skipped["e"]
    assert {e.scene_id for e in ds.episodes} == {"h"}
    only_bed = generate_episodes([("h", house)], EpisodeConfig(per_house=4, categories=("bed", "toilet")))
    assert {e.object_category for e in only_bed.episodes} == {"bed"}
    with pytest.raises(EpisodeError, match="unknown goal category 'lamp'"):
        EpisodeConfig(categories=("lamp",))
    with pytest.raises(EpisodeError, match="duplicate scene ids"):
        generate_episodes([("h", house), ("h", house)])
    # no start is far enough from the only goal
    far = generate_episodes([("h", house)], EpisodeConfig(per_house=2, categories=("chair",), min_geodesic=29.0))
    assert not far.episodes and "no goal category reachable" in far.skipped["h"]


def test_other_houses_do_not_change_a_house_episodes(house):
    other = three_rooms("other")
    alone = generate_episodes([("h", house)], EpisodeConfig(per_house=5))
    both = generate_episodes([("x", other), ("h", house)], EpisodeConfig(per_house=5))
    assert [e.start for e in alone.episodes] == [e.start for e in both.episodes if e.scene_id == "h"]


# -- CLI and loading ----------------------------------------------------------------------

def _run(argv: list[str]) -> int:
    return cli.main(argv)  # through `wmnav-plan episodes`, which prints a bad input's one line


def test_cli_houses_byte_identical(house, tmp_path, capsys):
    hdir = tmp_path / "houses"
    hdir.mkdir()
    save_house(house, hdir / "three.json")
    save_house(three_rooms("copy"), hdir / "copy.json")
    outs = [tmp_path / "a.json.gz", tmp_path / "b.json.gz", tmp_path / "c.json.gz"]
    assert _run(["--houses", str(hdir), "--per-house", "4", "--seed", "5", "--out", str(outs[0])]) == 0
    assert _run(["--houses", str(hdir), "--per-house", "4", "--seed", "5", "--out", str(outs[1])]) == 0
    assert _run(["--houses", str(hdir), "--per-house", "4", "--seed", "6", "--out", str(outs[2])]) == 0
    assert "wrote 8 episodes from 2 of 2 houses" in capsys.readouterr().out
    assert outs[0].read_bytes() == outs[1].read_bytes() != outs[2].read_bytes()
    ds = load_dataset(outs[0])
    assert ds.scene_ids() == ["houses/copy.json", "houses/three.json"]
    h = resolve_scene("houses/three.json", outs[0])
    assert h.id == house.id and h.objects == house.objects
    assert file_scene_id(hdir / "three.json", outs[0]) == "houses/three.json"
    assert ds.meta["command"]["per_house"] == 4


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_cli_bad_input(house, tmp_path, capsys):
    good = tmp_path / "h.json"
    save_house(house, good)
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{not json")
    empty = tmp_path / "empty.json"
    save_house(rect_house([("a", "living_room", (0.0, 0.0, 4.0, 4.0))], hid="empty"), empty)
    out = str(tmp_path / "o.json.gz")
    cases = [
        (["--houses", str(tmp_path / "missing.json"), "--out", out], "missing.json"),
        (["--houses", str(bad_json), "--out", out], "bad.json"),
        (["--houses", str(good), "--categories", "chair", "lamp", "--out", out], "lamp"),
        (["--houses", str(empty), "--out", out], "no reachable goal"),
        (["--houses", str(good), "--out", str(tmp_path / "nodir" / "o.json.gz")], "nodir"),
        (["--houses", str(good), "--out", str(tmp_path / "o.json")], ".json.gz"),
        (["--out", out], "--houses"),
    ]
    for argv, needle in cases:
        assert _run(argv) == 2, argv
        line = _one_error_line(capsys)
        assert needle in line and line.startswith("wmnav-plan episodes: "), line
    assert not Path(out).exists()


def test_cli_warns_about_skipped_house(house, tmp_path, capsys):
    good, empty = tmp_path / "h.json", tmp_path / "empty.json"
    save_house(house, good)
    save_house(rect_house([("a", "living_room", (0.0, 0.0, 4.0, 4.0))], hid="empty"), empty)
    assert _run(["--houses", str(good), str(empty), "--per-house", "2", "--out", str(tmp_path / "o.json.gz")]) == 0
    err = capsys.readouterr().err
    assert "warning: skipping empty.json" in err
    assert load_dataset(tmp_path / "o.json.gz").skipped.keys() == {"empty.json"}
    # in a directory, a file that cannot be loaded is skipped (named), not fatal
    hdir = tmp_path / "dir"
    hdir.mkdir()
    save_house(house, hdir / "good.json")
    (hdir / "broken.json").write_text("[1, 2")
    assert _run(["--houses", str(hdir), "--per-house", "2", "--out", str(tmp_path / "d.json.gz")]) == 0
    captured = capsys.readouterr()
    assert "warning: skipping dir/broken.json" in captured.err and "not valid JSON" in captured.err
    assert "from 1 of 2 houses" in captured.out


def _write(path: Path, d) -> Path:
    path.write_bytes(gzip.compress(json.dumps(d).encode(), mtime=0))
    return path


def test_load_dataset_errors(dataset, tmp_path):
    d = dataset_to_dict(dataset)
    (tmp_path / "plain.json.gz").write_text("hello")
    with pytest.raises(EpisodeError, match="not a gzip"):
        load_dataset(tmp_path / "plain.json.gz")
    (tmp_path / "trunc.json.gz").write_bytes(gzip.compress(b'{"episodes": [')[:-3])
    with pytest.raises(EpisodeError, match="trunc.json.gz"):
        load_dataset(tmp_path / "trunc.json.gz")
    (tmp_path / "j.json.gz").write_bytes(gzip.compress(b"{oops"))
    with pytest.raises(EpisodeError, match="not valid JSON"):
        load_dataset(tmp_path / "j.json.gz")
    with pytest.raises(EpisodeError, match="no such file"):
        load_dataset(tmp_path / "nothere.json.gz")

    def broken(edit) -> Path:
        dd = json.loads(json.dumps(d))
        edit(dd)
        return _write(tmp_path / "x.json.gz", dd)

    cases = [
        (lambda dd: dd.pop("goals_by_category"), "missing key 'goals_by_category'"),
        (lambda dd: dd["episodes"][2].pop("start_rotation"), "episode 2 .*missing key 'start_rotation'"),
        (lambda dd: dd["episodes"][0].update(object_category="lamp"), "unknown category 'lamp'"),
        (lambda dd: dd["episodes"][1].update(start_rotation=[0, 0.5, 0, 0.5]), "not a unit quaternion"),
        (lambda dd: dd["episodes"][1].update(start_position=[1, 2]), "list of 3 numbers"),
        (lambda dd: dd["episodes"][1].update(episode_id=dd["episodes"][0]["episode_id"]), "duplicate episode_id"),
        (lambda dd: dd["episodes"][0].update(scene_id="elsewhere.json"), "no goals_by_category entry"),
        (lambda dd: dd["episodes"][0]["info"].pop("geodesic_distance"), "missing key 'geodesic_distance'"),
        (lambda dd: next(iter(dd["goals_by_category"].values()))[0]["view_points"][0].update(iou=2.0), "outside"),
    ]
    for edit, pattern in cases:
        with pytest.raises(EpisodeError, match=pattern):
            load_dataset(broken(edit))


def test_resolve_scene_errors(tmp_path):
    with pytest.raises(EpisodeError, match="gen:<integer seed>"):
        resolve_scene("gen:abc", tmp_path / "d.json.gz")
    with pytest.raises(HouseError, match="no such file"):
        resolve_scene("nothing.json", tmp_path / "d.json.gz")


def test_generated_houses(tmp_path):
    out = tmp_path / "gen.json.gz"
    assert _run(["--generate", "2", "--seed", "1", "--per-house", "3", "--out", str(out)]) == 0
    ds = load_dataset(out)
    assert all(s.startswith("gen:") for s in ds.scene_ids()) and len(ds.scene_ids()) >= 1
    h = resolve_scene(ds.scene_ids()[0], out)
    hg = HouseGoals(h)
    for e in ds.episodes:
        if e.scene_id == ds.scene_ids()[0]:
            assert hg.index(e.object_category).distance_to_goal(*e.start[:2]) == pytest.approx(
                e.geodesic_distance, abs=1e-5)


def test_procthor_houses_by_name(tmp_path, capsys):
    """Shipped ProcTHOR houses by name: "procthor:h0003" for one, "procthor:" for all; the scene
    ids stay names, so the file resolves wherever it is moved."""
    out = tmp_path / "p.json.gz"
    assert _run(["--houses", "procthor:h0003", "--per-house", "4", "--out", str(out)]) == 0
    ds = load_dataset(out)
    assert len(ds.episodes) == 4 and ds.scene_ids() == ["procthor:h0003"]
    assert resolve_scene(ds.episodes[0].scene_id, out).id == "h0003"
    assert resolve_scene("procthor:h0003", tmp_path / "elsewhere" / "x.json.gz").id == "h0003"
    from wmnav_sim.house.shipped import shipped_names

    every = tmp_path / "all.json.gz"
    assert _run(["--houses", "procthor:", "procthor:h0003", "--per-house", "1", "--out", str(every)]) == 0
    assert load_dataset(every).scene_ids() == [f"procthor:{n}" for n in shipped_names()]
    assert _run(["--houses", "procthor:h9999", "--out", str(every)]) == 2
    assert "no such shipped house" in _one_error_line(capsys)


def _sealed_procthor(path: Path) -> Path:
    """A valid ProcTHOR house whose only goal (a bed) is walled off from the start."""
    from test_procthor import crafted

    d = crafted(door=False)
    d["objects"] = [o for o in d["objects"] if o["id"] != "3|0"]
    path.write_text(json.dumps(d))
    return path


def test_named_house_without_reachable_goal_is_skipped_like_in_a_directory(house, tmp_path, capsys):
    """Users glob: `--houses a.json b.json` skips (and lists) a valid house without a reachable
    goal, as the directory form does; a malformed or missing named file is still exit 2."""
    hdir = tmp_path / "houses"
    hdir.mkdir()
    save_house(house, hdir / "good.json")
    _sealed_procthor(hdir / "sealed.json")
    named, in_dir = tmp_path / "named.json.gz", tmp_path / "dir.json.gz"
    assert _run(["--houses", str(hdir / "good.json"), str(hdir / "sealed.json"), "--per-house", "2",
                 "--out", str(named)]) == 0
    captured = capsys.readouterr()
    assert "warning: skipping houses/sealed.json" in captured.err and "no reachable goal" in captured.err
    assert "from 1 of 2 houses" in captured.out
    assert _run(["--houses", str(hdir), "--per-house", "2", "--out", str(in_dir)]) == 0
    capsys.readouterr()
    a, b = load_dataset(named), load_dataset(in_dir)
    assert a.skipped.keys() == b.skipped.keys() == {"houses/sealed.json"}
    assert [e.start for e in a.episodes] == [e.start for e in b.episodes]
    # only that house: nothing to write, exit 2; a malformed or missing named file: exit 2
    assert _run(["--houses", str(hdir / "sealed.json"), "--out", str(named)]) == 2
    assert "no reachable goal in any of the 1 house(s)" in _one_error_line(capsys)
    (hdir / "broken.json").write_text("[1, 2")
    for bad in (hdir / "broken.json", hdir / "missing.json"):
        assert _run(["--houses", str(hdir / "good.json"), str(bad), "--out", str(named)]) == 2
        assert bad.name in _one_error_line(capsys)
