"""`wmnav-plan eval`: metrics on a tiny dataset against hand-computed SPL, results.json,
workers=1 vs 2, an env reused across episodes vs a fresh one, bad input."""

from __future__ import annotations

import gzip
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from wmnav_plan.cli.main import main
from wmnav_plan.experiment.eval_store import read_rows

SMALL = ["--size", "128x96", "--steps", "3"]
"""Tiny episodes, the default (optimising) executor: its RRTConnect runs every attempt
whatever the load, so runs compare exactly."""
VOLATILE = ("wall_s", "step_timing")
"""Row fields measured in wall time (the only ones that may differ between runs)."""


def make_dataset(path: Path, seeds=(1, 2), per_house: int = 2) -> Path:
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
    from wmnav_sim.episodes.habitat_format import save_dataset
    from wmnav_sim.episodes.scenes import gen_scene_id, generated_house

    houses = [(gen_scene_id(s), generated_house(s)) for s in seeds]
    save_dataset(generate_episodes(houses, EpisodeConfig(per_house=per_house, seed=0)), path)
    return path


def stable(rows):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("ds") / "eps.json.gz")


@pytest.fixture(scope="module")
def serial(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("eval") / "serial"
    assert main(["eval", "--episodes", str(dataset), "--out", str(out), *SMALL]) == 0
    return out


def test_metrics_match_hand_computed_spl(serial, dataset):
    from wmnav_sim.episodes.habitat_format import load_dataset

    ds = load_dataset(dataset)
    geo = {e.episode_id: e.geodesic_distance for e in ds.episodes}
    rows = read_rows(serial / "episodes.jsonl")
    assert sorted(r["episode_id"] for r in rows) == sorted(geo)
    for r in rows:
        d0, length = geo[r["episode_id"]], r["path_length"]
        assert r["geodesic_distance"] == pytest.approx(d0)
        assert r["spl"] == pytest.approx((1.0 if r["success"] else 0.0) * d0 / max(d0, length), abs=1e-9)
        progress = max(0.0, 1.0 - r["distance_to_goal"] / d0)
        assert r["soft_spl"] == pytest.approx(progress * d0 / max(d0, length), abs=1e-9)
        assert 1 <= r["steps"] <= 3
        assert r["success"] == (r["failure_cause"] == "")
        assert r["vlm_calls"] >= r["steps"] - 1 >= 0
        for key in ("scene_id", "object_category", "collisions", "parse_failures", "wall_s"):
            assert key in r
    res = json.loads((serial / "results.json").read_text())
    n = len(rows)
    assert res["n_episodes"] == n and res["complete"]
    assert res["success"]["mean"] == pytest.approx(sum(r["success"] for r in rows) / n)
    assert res["spl"]["mean"] == pytest.approx(sum(r["spl"] for r in rows) / n)
    assert res["soft_spl"]["mean"] == pytest.approx(sum(r["soft_spl"] for r in rows) / n)
    assert res["distance_to_goal"]["mean"] == pytest.approx(sum(r["distance_to_goal"] for r in rows) / n)
    assert res["success_lenient"]["mean"] == pytest.approx(sum(r["success_lenient"] for r in rows) / n)
    lo, hi = res["success"]["ci95"]
    assert 0.0 <= lo <= res["success"]["mean"] <= hi <= 1.0
    assert [e["episode_id"] for e in res["episodes"]] == sorted(geo, key=int)
    assert sum(c["n_episodes"] for c in res["per_category"].values()) == n
    assert sum(c["count"] for c in res["failure_causes"].values()) == n - sum(r["success"] for r in rows)
    assert res["vlm"]["calls"] == sum(r["vlm_calls"] for r in rows)
    for name, f in res["fallbacks"].items():  # the executions' counted fallbacks, summed
        assert f["total"] == sum(r["fallbacks"].get(name, 0) for r in rows)
        assert f["episodes"] == sum(name in r["fallbacks"] for r in rows)
    assert all(isinstance(k, int) for r in rows for k in r["fallbacks"].values())
    assert set(res["timing"]["step_median_s"]) >= {"observe", "execute"}
    assert res["config"]["experiment"]["agent"]["name"] == "wmnav" and res["config"]["wmnav"]["memory"] == "cvm"
    assert "Habitat" in res["rules"]["success"] and "WMNav" in res["rules"]["success_lenient"]


@pytest.mark.slow
def test_two_workers_give_the_same_results(serial, dataset, tmp_path):
    out = tmp_path / "two"
    assert main(["eval", "--episodes", str(dataset), "--out", str(out), *SMALL, "--workers", "2"]) == 0
    a = json.loads((serial / "results.json").read_text())
    b = json.loads((out / "results.json").read_text())
    assert stable(a["episodes"]) == stable(b["episodes"])
    for key in ("success", "spl", "soft_spl", "distance_to_goal", "per_category", "failure_causes", "vlm"):
        assert a[key] == b[key]


def test_reused_env_gives_the_results_of_a_fresh_one(dataset):
    """The second episode in an env that ran the first (same house) equals it in a new env."""
    from wmnav_plan.cli.eval_cmd import load_jobs
    from wmnav_plan.experiment import eval_runner as er
    from wmnav_plan.experiment.config import ExperimentConfig, override

    cfg = override(ExperimentConfig(), episodes=str(dataset), width=128, height=96, max_steps=3)
    jobs, _ = load_jobs(cfg)
    same_house = [j for j in jobs if j.episode.scene_id == jobs[0].episode.scene_id][:2]
    assert len(same_house) == 2
    try:
        er.run_job(same_house[0])
        reused = er.run_job(same_house[1])
    finally:
        er.close_envs()
    fresh = er.run_job(same_house[1])
    er.close_envs()
    assert stable([reused]) == stable([fresh])


def test_seed_depends_on_the_episode_id_only():
    from wmnav_plan.experiment.sim_setup import episode_seed

    assert episode_seed("7") == episode_seed("7") != episode_seed("8")
    assert 0 < episode_seed("") < 2**31


def test_limit_category_and_output_dir_checks(dataset, tmp_path, capsys):
    out = tmp_path / "lim"
    assert main(["eval", "--episodes", str(dataset), "--out", str(out), *SMALL, "--limit", "1",
                 "--agent", "random"]) == 0
    assert len(read_rows(out / "episodes.jsonl")) == 1
    capsys.readouterr()
    # the directory holds results: without --resume it is refused
    assert main(["eval", "--episodes", str(dataset), "--out", str(out), *SMALL, "--agent", "random"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume" in err[0]
    # with --resume but another configuration it is refused too
    assert main(["eval", "--episodes", str(dataset), "--out", str(out), *SMALL, "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "agent" in err[0]
    # a larger limit on resume runs only the new episode
    assert main(["eval", "--episodes", str(dataset), "--out", str(out), *SMALL, "--limit", "2",
                 "--agent", "random", "--resume"]) == 0
    assert "1 already done, 1 to run" in capsys.readouterr().out
    assert [r["episode_id"] for r in read_rows(out / "episodes.jsonl")] == ["0", "1"]
    cat = json.loads((out / "results.json").read_text())["episodes"][0]["object_category"]
    out2 = tmp_path / "cat"
    assert main(["eval", "--episodes", str(dataset), "--out", str(out2), *SMALL, "--agent", "random",
                 "--category", cat, "--limit", "1"]) == 0
    assert {r["object_category"] for r in read_rows(out2 / "episodes.jsonl")} == {cat}


def _bad(tmp_path: Path, dataset: Path) -> dict[str, list[str]]:
    notgz = tmp_path / "plain.json.gz"
    notgz.write_text("{}")
    badjson = tmp_path / "bad.json.gz"
    badjson.write_bytes(gzip.compress(b'{"episodes": ['))
    d = json.loads(gzip.decompress(dataset.read_bytes()))
    for e in d["episodes"]:
        e["scene_id"] = "houses/missing.json"
    d["goals_by_category"] = {f"houses/missing.json_{k.split('_', 1)[1]}": v
                              for k, v in d["goals_by_category"].items()}
    missing_house = tmp_path / "nohouse.json.gz"
    missing_house.write_bytes(gzip.compress(json.dumps(d).encode()))
    (tmp_path / "houses").mkdir()
    (tmp_path / "houses" / "missing.json").write_text("{not json")
    a = ["--episodes", str(dataset)]
    return {
        "unknown agent": a + ["--agent", "robot"],
        "unknown preset": a + ["--preset", "z"],
        "unknown VLM": a + ["--vlm", "oracle"],
        "unknown category": a + ["--category", "piano"],
        "missing episodes file": ["--episodes", str(tmp_path / "none.json.gz")],
        "not gzip": ["--episodes", str(notgz)],
        "malformed JSON": ["--episodes", str(badjson)],
        "unreadable house": ["--episodes", str(missing_house)],
        "bad size": a + ["--size", "big"],
        "workers and ray": a + ["--workers", "2", "--ray", "auto"],
    }


def test_bad_input_is_one_line_and_exit_code_2(dataset, tmp_path, capsys):
    for what, args in _bad(tmp_path, dataset).items():
        code = main(["eval", *args, "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2, what
        assert len(err) == 1 and err[0].startswith("wmnav-plan eval: "), (what, err)
        assert not (tmp_path / "out").exists(), what
    # a single run's directory is not an eval's
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "meta.json").write_text("{}")
    assert main(["eval", "--episodes", str(dataset), "--out", str(run_dir), "--resume"]) == 2
    assert "meta.json" in capsys.readouterr().err


def test_bad_input_from_the_command_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "wmnav_plan.cli.main", "eval", "--episodes",
                        str(tmp_path / "none.json.gz"), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "no such file" in lines[0]


def test_aggregate_intervals_and_causes():
    from wmnav_plan.eval.aggregate import aggregate, t_interval, wilson_interval

    lo, hi = wilson_interval(7, 10)  # textbook value: 0.3968, 0.8922
    assert lo == pytest.approx(0.3968, abs=1e-4) and hi == pytest.approx(0.8922, abs=1e-4)
    assert wilson_interval(0, 5)[0] == 0.0 and wilson_interval(5, 5)[1] == 1.0
    lo, hi = t_interval([1.0, 2.0, 3.0, 4.0])  # mean 2.5, sd 1.291, t(3) = 3.1824
    assert (lo + hi) / 2 == pytest.approx(2.5) and hi - 2.5 == pytest.approx(3.1824 * 1.2910 / 2, abs=1e-3)
    assert t_interval([1.0]) is None
    rows = [
        {"episode_id": "10", "object_category": "bed", "success": True, "spl": 0.5, "soft_spl": 0.5,
         "distance_to_goal": 0.0, "steps": 3, "path_length": 4.0, "failure_cause": ""},
        {"episode_id": "2", "object_category": "bed", "success": False, "spl": 0.0, "soft_spl": 0.2,
         "distance_to_goal": 2.0, "steps": 5, "path_length": 3.0, "failure_cause": "out_of_steps"},
        {"episode_id": "3", "object_category": "chair", "success": False, "spl": 0.0, "soft_spl": 0.0,
         "distance_to_goal": math.inf, "steps": 1, "path_length": 0.0, "failure_cause": "stuck"},
    ]
    rows[0]["fallbacks"], rows[1]["fallbacks"] = {"trajopt": 2, "enclosed": 1}, {"trajopt": 1}
    res = aggregate(rows)
    assert res["fallbacks"] == {"enclosed": {"total": 1, "episodes": 1}, "trajopt": {"total": 3, "episodes": 2}}
    assert res["success"]["mean"] == pytest.approx(1 / 3)
    assert res["per_category"]["bed"]["spl"]["mean"] == pytest.approx(0.25)
    assert res["per_category"]["chair"]["n_episodes"] == 1
    assert res["distance_to_goal"] == {"mean": 1.0, "ci95": [0.0, pytest.approx(13.706, abs=1e-3)], "n": 2,
                                       "non_finite": 1}
    assert res["failure_causes"] == {"out_of_steps": {"count": 1, "fraction": 1 / 3},
                                     "stuck": {"count": 1, "fraction": 1 / 3}}
    assert 0.0 <= res["spl"]["ci95"][0]  # clipped to the metric's range


def test_store_ignores_a_partial_last_line_and_cuts_it(tmp_path):
    from wmnav_plan.experiment.eval_store import EvalStore, dumps_row

    out = tmp_path / "s"
    out.mkdir()
    (out / "config.toml").write_text("[eval]\n")
    (out / "episodes.jsonl").write_bytes(dumps_row({"episode_id": "0", "x": 1}) + b'{"episode_id": "1", "x"')
    assert [r["episode_id"] for r in read_rows(out / "episodes.jsonl")] == ["0"]
    store = EvalStore(out)
    done = store.open("[eval]\n", resume=True, same_config=lambda old: "")
    assert [r["episode_id"] for r in done] == ["0"]
    store.append({"episode_id": "1", "x": 2})
    store.close()
    assert [r["x"] for r in read_rows(out / "episodes.jsonl")] == [1, 2]
    assert (out / "episodes.jsonl").read_bytes().count(b"\n") == 2


def test_store_has_one_writer_at_a_time(tmp_path):
    from wmnav_plan.experiment.eval_store import EvalStore, StoreError

    first = EvalStore(tmp_path / "s")
    first.open("[eval]\n", resume=False, same_config=lambda old: "")
    with pytest.raises(StoreError, match="another eval is writing"):
        EvalStore(tmp_path / "s").open("[eval]\n", resume=True, same_config=lambda old: "")
    first.close()
    EvalStore(tmp_path / "s").open("[eval]\n", resume=True, same_config=lambda old: "")
