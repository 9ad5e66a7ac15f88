"""bench/ablations.py: its dataset builders, its tables and plots on synthetic rows, and one
short end-to-end run through its entry point (slow)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from wmnav_plan.cli.main import main as cli_main
from wmnav_plan.experiment.config import ExperimentConfig, override

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def abl():
    spec = importlib.util.spec_from_file_location("ablations_bench", ROOT / "bench" / "ablations.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_generated_houses_have_4_to_12_rooms(abl, tmp_path):
    spec = abl.DatasetSpec("generated", seed=3, generated=12)
    houses = list(abl.house_stream(spec, tmp_path / "episodes.json.gz"))
    rooms = [len(h.rooms) for _, h in houses]
    assert len(houses) == 12 and all(4 <= n <= 12 for n in rooms), rooms
    assert len(set(rooms)) > 2  # drawn per seed, not one size
    assert all((tmp_path / sid).exists() for sid, _ in houses)  # scene ids resolve next to the dataset
    narrow = abl.DatasetSpec("generated", seed=3, generated=4, min_rooms=5, max_rooms=6)
    assert all(5 <= len(h.rooms) <= 6 for _, h in abl.house_stream(narrow, tmp_path / "n" / "episodes.json.gz"))


def test_dataset_prefix_is_stable_across_limits(abl, tmp_path):
    from wmnav_sim.episodes.habitat_format import load_dataset
    from wmnav_sim.episodes.scenes import resolve_scene

    spec = abl.DatasetSpec("generated", seed=1, generated=10, min_rooms=4, max_rooms=5)
    one = abl.build_dataset(spec, tmp_path / "a" / "episodes.json.gz", limit=1)
    two = abl.build_dataset(spec, tmp_path / "b" / "episodes.json.gz", limit=2)
    assert len(one.episodes) == 1 and len(two.episodes) == 2
    e1, e2 = one.episodes[0], two.episodes[0]
    assert (e1.episode_id, e1.scene_id, e1.start, e1.object_category) == (e2.episode_id, e2.scene_id, e2.start,
                                                                         e2.object_category)
    path = tmp_path / "b" / "episodes.json.gz"
    ds = load_dataset(path)
    assert ds.meta["ablations_set"]["name"] == "generated"
    for ep in ds.episodes:
        assert 4 <= len(resolve_scene(ep.scene_id, path).rooms) <= 5
    # the same OUT with another spec is refused, the same spec is reused
    out = tmp_path / "out"
    abl.build_dataset(spec, abl.dataset_path(out, "generated"), limit=1)
    assert abl.ensure_dataset(spec, out, 1) == abl.dataset_path(out, "generated")
    with pytest.raises(abl.BenchError, match="choose another --out"):
        abl.ensure_dataset(abl.DatasetSpec("generated", seed=2, generated=10), out, 1)


def test_procthor_houses_from_the_shared_directory(abl, tmp_path, monkeypatch):
    """A shared directory beside the checkout is read file by file (a stand-in directory with
    two of the shipped houses, so the test runs on a fresh clone as well)."""
    import shutil

    import wmnav_sim

    shipped = Path(wmnav_sim.__file__).parent / "data" / "procthor_houses"
    shared = tmp_path / "shared"
    shared.mkdir()
    for name in ("h0002.json", "h0000.json"):
        shutil.copy(shipped / name, shared / name)
    monkeypatch.setattr(abl, "SHARED", shared)
    assert [n for n, _ in abl.procthor_sources()] == ["h0000", "h0002"]
    sid, house = next(iter(abl.house_stream(abl.DatasetSpec("procthor"), tmp_path / "episodes.json.gz")))
    assert sid.endswith(".json") and (tmp_path / sid).resolve() == (abl.SHARED / Path(sid).name).resolve()
    assert len(house.rooms) >= 1


def test_procthor_falls_back_to_the_shipped_houses(abl, tmp_path, monkeypatch):
    monkeypatch.setattr(abl, "SHARED", tmp_path / "absent")
    sources = abl.procthor_sources()
    assert sources and all(isinstance(src, str) and src.startswith("procthor:") for _, src in sources)
    sid, house = next(iter(abl.house_stream(abl.DatasetSpec("procthor"), tmp_path / "episodes.json.gz")))
    assert sid == sources[0][1] and len(house.rooms) >= 1  # the reference is the scene id


def _rows(n, success_every, moves=4, backs=1, fp_every=0):
    out = []
    for i in range(n):
        ok = i % success_every == 0
        cause = "" if ok else ("false_positive_stop" if fp_every and i % fp_every == 1 else "never_saw_goal")
        out.append({"episode_id": str(i), "scene_id": f"houses/h{i}.json", "object_category": "bed", "success": ok,
                    "spl": 0.5 if ok else 0.0, "soft_spl": 0.6 if ok else 0.1, "distance_to_goal": 0.0 if ok else 3.0,
                    "success_lenient": ok, "spl_lenient": 0.5 if ok else 0.0, "steps": 10 + i, "path_length": 8.0,
                    "collisions": 0, "failure_cause": cause, "vlm_calls": 30, "parse_failures": 0,
                    "moves": moves, "turn_backs": backs, "oscillation": backs / moves, "wall_s": 12.0,
                    "step_timing": {}})
    return out


def _cells(abl, tmp_path):
    info = {"path": "x", "episodes_in_file": 6, "selected": 6, "scenes": 6,
            "meta": {"rooms": {f"houses/h{i}.json": 4 + i for i in range(6)}},
            "selected_scenes": [f"houses/h{i}.json" for i in range(6)]}
    cells = []
    for set_name in ("procthor", "generated"):
        for key, every, rate in (("a", 3, 0.0), ("f", 2, 0.0), ("frontier", 1, 0.0), ("f", 3, 0.1),
                                 ("f", 6, 0.3)):
            agent, preset = abl.agent_of(key)
            c = abl.Cell(set_name, key, rate, override(ExperimentConfig(), agent=agent, preset=preset, hallucination=rate),
                         tmp_path / set_name / abl.cell_name(key, rate), info)
            c.rows = {r["episode_id"]: r for r in _rows(6, every, fp_every=2)}
            c.wanted = 6 if key != "a" else 8
            cells.append(c)
    return cells


def test_results_tables_and_plots_from_synthetic_rows(abl, tmp_path):
    settings = {"detector": "vlm", "steps": 40, "width": 320, "height": 240,
                "sim": "realistic", "executor": "optimising", "sweep": ["f"], "noise_rates": [0.0, 0.1, 0.2, 0.3]}
    res = abl.build_results(_cells(abl, tmp_path), settings)
    assert not res["complete"]  # cell "a" wants 8 episodes and has 6
    f = res["sets"]["generated"]["agents"]["f"]
    assert f["success"]["mean"] == pytest.approx(0.5) and f["success"]["count"] == 3
    assert f["false_positive_stops"]["count"] == 3  # odd ids fail as false-positive stops
    assert f["oscillation"]["share"]["mean"] == pytest.approx(0.25) and f["oscillation"]["moves"] == 24
    assert res["sets"]["generated"]["agents"]["a"]["complete"] is False
    assert res["sets"]["generated"]["dataset"]["rooms_per_house_evaluated"] == {str(k): 1 for k in range(4, 10)}
    assert set(res["noise"]["procthor"]["f"]) == {"0", "0.1", "0.3"}
    assert res["noise"]["procthor"]["f"]["0.3"]["success"]["mean"] == pytest.approx(1 / 6)
    assert res["paper_table2"]["f"] == {"success": pytest.approx(0.722), "spl": pytest.approx(0.333)}

    paths = abl.write_outputs(res, tmp_path)
    assert [p.name for p in paths] == ["results.json", "ablations.md", "ablations.png", "noise.json", "noise.png"]
    assert json.loads(paths[0].read_text())["sets"]["procthor"]["agents"]["f"]["n_episodes"] == 6
    md = paths[1].read_text()
    assert "## procthor" in md and "## generated" in md
    row_f = next(line for line in md.splitlines() if line.startswith("| f |"))
    assert "0.50 [" in row_f and "0.722" in row_f and "0.333" in row_f and "(6/24)" in row_f
    assert "| a (partial) |" in md and "| frontier |" in md
    assert "b > a" not in md and "f > e" not in md  # only orderings between agents that ran
    assert "| f | 0.50 [" in md  # the sweep table, rate 0 = the main cell
    for png in (paths[2], paths[4]):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert json.loads(paths[3].read_text())["noise"]["generated"]["f"]["0.1"]["n_episodes"] == 6


def test_orderings_are_checked_on_point_estimates(abl, tmp_path):
    settings = {"detector": "semantic", "steps": 40, "width": 320, "height": 240,
                "sim": "realistic", "executor": "optimising", "sweep": [], "noise_rates": [0.0]}
    cells = [c for c in _cells(abl, tmp_path) if not c.rate]
    b = abl.Cell("procthor", "b", 0.0, override(ExperimentConfig(), preset="b"), tmp_path / "b", cells[0].info)
    b.rows, b.wanted = {r["episode_id"]: r for r in _rows(6, 6)}, 6
    md = abl.markdown(abl.build_results(cells + [b], settings))
    assert "b > a: does not hold (0.17 vs 0.33)" in md
    assert "Detector `semantic` for every agent" in md
    assert "Hallucination sweep" not in md


def test_bad_arguments_exit_2(abl, tmp_path, capsys):
    for argv in (["--agents", "f,zz"], ["--sets", "hm3d"], ["--detector", "oracle"], ["--size", "big"],
                 ["--agents", "frontier", "--noise-sweep"], ["--limit", "-1"],
                 ["--agents", "f", "--noise-sweep", "--noise-rates", "0.1,x"],
                 ["--agents", "f", "--noise-sweep", "--noise-rates", "0,0.1"],
                 ["--agents", "f,frontier", "--noise-sweep", "--sweep-agents", "frontier"],
                 ["--agents", "f", "--noise-sweep", "--sweep-agents", "g"]):
        assert abl.main(["--out", str(tmp_path / "o")] + argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("ablations: ") and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_the_sweep_takes_its_rates_and_presets(abl, tmp_path):
    ap = abl.argparse.Namespace(out=tmp_path, agents="f,g,frontier", sets="procthor", limit=2, generated=3, seed=0,
                                workers=1, size="320x240", steps=5, detector="vlm", sim="realistic",
                                executor="optimising", noise_sweep=True, noise_rates="0.2,0.1,0.2", sweep_agents="f",
                                resume=False)
    s = abl.resolve(ap)
    assert s["sweep"] == ["f"] and s["noise_rates"] == [0.0, 0.1, 0.2]
    s = abl.resolve(abl.argparse.Namespace(**{**vars(ap), "sweep_agents": "", "noise_rates": "0.3"}))
    assert s["sweep"] == ["f", "g"] and s["noise_rates"] == [0.0, 0.3]
    s = abl.resolve(abl.argparse.Namespace(**{**vars(ap), "noise_sweep": False}))
    assert s["sweep"] == [] and s["noise_rates"] == [0.0]


def test_eval_cli_checks_detector_and_hallucination(tmp_path, capsys):
    base = ["eval", "--episodes", str(tmp_path / "none.json.gz"), "--out", str(tmp_path / "o")]
    assert cli_main(base + ["--detector", "oracle"]) == 2
    assert "agent.detector must be one of" in capsys.readouterr().err
    assert cli_main(base + ["--hallucination", "1.5"]) == 2
    assert "false_detection_prob must be in [0, 1]" in capsys.readouterr().err


def test_make_vlm_hallucination_is_the_offline_false_detection_rate():
    from wmnav_plan.experiment.config import ConfigError, make_vlm

    vlm = make_vlm(override(ExperimentConfig(), hallucination=0.2), seed=7)
    assert vlm.config.false_detection_prob == 0.2 and vlm.config.seed == 7
    assert make_vlm(ExperimentConfig()).config.false_detection_prob == 0.0
    with pytest.raises(ConfigError, match="vlm.offline must be the defaults unless the backend is offline"):
        override(ExperimentConfig(), vlm="gemini", hallucination=0.1)


@pytest.mark.slow
def test_end_to_end_two_short_episodes_and_resume(abl, tmp_path, capsys):
    out = tmp_path / "abl"
    argv = ["--out", str(out), "--sets", "generated", "--agents", "f,random", "--limit", "1", "--steps", "3",
            "--size", "128x96", "--workers", "1", "--generated", "4"]
    assert abl.main(argv) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["complete"] and res["settings"]["detector"] == "vlm" and res["settings"]["steps"] == 3
    assert len(res["commit"]) == 40
    agents = res["sets"]["generated"]["agents"]
    assert set(agents) == {"f", "random"} and all(a["n_episodes"] == 1 for a in agents.values())
    assert agents["f"]["vlm"]["calls_per_episode"]["mean"] > 0
    for a in agents.values():
        assert a["oscillation"]["rows_without"] == 0 and a["oscillation"]["moves"] >= 0
    rows = [json.loads(line) for line in (out / "runs" / "generated" / "f" / "episodes.jsonl").read_text().splitlines()]
    assert len(rows) == 1 and "job" not in rows[0] and "oscillation" in rows[0] and "moves" in rows[0]
    assert json.loads((out / "runs" / "generated" / "f" / "code.json").read_text())["commit"] == res["commit"]
    for name in ("ablations.md", "ablations.png"):
        assert (out / name).stat().st_size > 0
    # the cells are eval directories: `wmnav-plan report` reads them
    capsys.readouterr()
    assert cli_main(["report", str(out / "runs" / "generated" / "f"), str(out / "runs" / "generated" / "random")]) == 0
    assert "oscillation" in capsys.readouterr().out
    # rerun without --resume is refused; with it nothing is left to run and the results are the same
    assert abl.main(argv) == 2
    assert abl.main(argv + ["--resume"]) == 0
    assert "(0 to run)" in capsys.readouterr().out
    again = json.loads((out / "results.json").read_text())
    assert again["sets"] == res["sets"]


def test_error_bars_never_negative(abl):
    """A rate of 1.0 whose interval ends a rounding error below it (as Wilson's can) gives a
    zero upper bar, not a negative one (matplotlib refuses those: the plot raised after a
    330-episode run)."""
    v, lo, hi = abl._errorbar({"mean": 1.0, "ci95": [0.8, 1.0 - 1e-15]})
    assert (v, hi) == (1.0, 0.0) and lo == pytest.approx(0.2)
    assert abl._errorbar({"mean": 0.5, "ci95": [0.4, 0.7]})[1:] == pytest.approx((0.1, 0.2))


def test_resume_refuses_rows_of_other_code(abl, tmp_path):
    """A cell records the code that ran it; resuming it from another commit or another
    uncommitted diff is refused (a clear BenchError) unless mixing is asked for, which the
    cell then records."""
    cell = tmp_path / "cell"
    here = {"commit": "a" * 40, "dirty": False, "diff_sha1": None}
    abl.check_code(cell, here, has_rows=False, mixed_ok=False)  # a new cell: recorded
    assert json.loads((cell / abl.CODE).read_text()) == here
    abl.check_code(cell, here, has_rows=True, mixed_ok=False)  # the same code resumes
    other = {"commit": "b" * 40, "dirty": False, "diff_sha1": None}
    dirty = {"commit": "a" * 40, "dirty": True, "diff_sha1": "c" * 40}
    for code in (other, dirty):
        with pytest.raises(abl.BenchError, match="holds rows of code aaaaaaaaaaaa, this checkout is"):
            abl.check_code(cell, code, has_rows=True, mixed_ok=False)
    assert json.loads((cell / abl.CODE).read_text()) == here  # untouched by a refusal
    abl.check_code(cell, dirty, has_rows=True, mixed_ok=True)
    assert json.loads((cell / abl.CODE).read_text())["mixed"] == [here, dirty]
    with pytest.raises(abl.BenchError, match="of several versions"):  # mixed stays mixed
        abl.check_code(cell, here, has_rows=True, mixed_ok=False)
    legacy = tmp_path / "legacy"  # rows written before cells recorded their code
    legacy.mkdir()
    with pytest.raises(abl.BenchError, match="no code.json"):
        abl.check_code(legacy, here, has_rows=True, mixed_ok=False)
    abl.check_code(legacy, here, has_rows=False, mixed_ok=False)  # an empty cell is just taken
    assert json.loads((legacy / abl.CODE).read_text()) == here


def test_git_commit_names_a_dirty_diff(abl):
    code = abl.git_commit()
    assert set(code) == {"commit", "dirty", "diff_sha1"}
    assert (code["diff_sha1"] is None) == (not code["dirty"])
