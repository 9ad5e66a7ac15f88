"""`wmnav-plan report DIR...`: runs side by side with 95% intervals, text and Markdown."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from wmnav_plan.cli.main import main
from wmnav_plan.experiment.eval_store import dumps_row


def fake_eval(d: Path, successes: list[bool], agent: str = "wmnav", complete: bool = True) -> Path:
    """An eval directory with hand-made rows (SPL 0.5 per success, DTG 0 or 3 m)."""
    d.mkdir(parents=True)
    (d / "config.toml").write_text(f'[agent]\nname = "{agent}"\npreset = "f"\n')
    rows = [{"episode_id": str(k), "scene_id": "gen:1", "object_category": "bed" if k % 2 else "chair",
             "success": ok, "spl": 0.5 if ok else 0.0, "soft_spl": 0.5 if ok else 0.1,
             "distance_to_goal": 0.0 if ok else 3.0, "success_lenient": ok, "steps": 4, "path_length": 6.0,
             "collisions": 0, "failure_cause": "" if ok else ("never_saw_goal" if k % 3 else "stuck"),
             "vlm_calls": 10, "parse_failures": 1, "wall_s": 1.0, "step_timing": {"observe": [0.1]}}
            for k, ok in enumerate(successes)]
    (d / "episodes.jsonl").write_bytes(b"".join(dumps_row(r) for r in rows))
    if complete:
        (d / "results.json").write_text(json.dumps({"complete": True, "episodes": rows}))
    return d


def test_text_report_side_by_side(tmp_path, capsys):
    a = fake_eval(tmp_path / "a", [True] * 7 + [False] * 3)
    b = fake_eval(tmp_path / "b", [True] + [False] * 3, agent="random", complete=False)
    assert main(["report", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    lines = {ln.split("  ")[0]: ln for ln in out.splitlines()}
    assert "0.700 [0.397, 0.892]" in lines["SR (Habitat)"]  # Wilson 7/10
    assert "0.250 [0.046, 0.699]" in lines["SR (Habitat)"]  # Wilson 1/4
    assert "wmnav f" in lines["agent"] and "random" in lines["agent"]
    assert "4 (partial)" in lines["episodes"]  # no results.json: a killed or running eval
    assert "0.350 [" in lines["SPL (Habitat)"]
    assert lines["failure: never_saw_goal"].split()[2:4] == ["2", "(20%)"]
    assert "bed: SR" in lines and "chair: SPL" in lines
    assert "Wilson" in out and "WMNav" in out


def test_markdown_report(tmp_path, capsys):
    a = fake_eval(tmp_path / "runA", [True, False, True, True])
    assert main(["report", "--markdown", str(a)]) == 0
    md = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("|")]
    assert md[0] == "| run | runA |" and md[1] == "|---|---:|"
    assert "| SR (Habitat) | 0.750 [0.301, 0.954] |" in md
    assert all(ln.count("|") == 3 for ln in md)


def test_report_of_a_real_eval(tmp_path, capsys):
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
    from wmnav_sim.episodes.habitat_format import save_dataset
    from wmnav_sim.episodes.scenes import gen_scene_id, generated_house

    ds = tmp_path / "eps.json.gz"
    save_dataset(generate_episodes([(gen_scene_id(8), generated_house(8))], EpisodeConfig(per_house=2, seed=4)), ds)
    out = tmp_path / "rand"
    assert main(["eval", "--episodes", str(ds), "--out", str(out), "--agent", "random", "--size", "128x96",
                 "--steps", "2"]) == 0
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    text = capsys.readouterr().out
    res = json.loads((out / "results.json").read_text())
    sr = next(ln for ln in text.splitlines() if ln.startswith("SR (Habitat)"))
    assert f"{res['success']['mean']:.3f}" in sr
    dtg = next(ln for ln in text.splitlines() if ln.startswith("DTG (m)"))
    assert f"{res['distance_to_goal']['mean']:.2f}" in dtg


@pytest.mark.parametrize("what", ["missing", "not_eval", "empty"])
def test_bad_directories(tmp_path, capsys, what):
    d = tmp_path / "d"
    if what != "missing":
        d.mkdir()
    if what == "empty":
        (d / "episodes.jsonl").write_text("")
    assert main(["report", str(d)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wmnav-plan report: ")


def test_later_runs_are_compared_with_the_first_episode_by_episode(tmp_path, capsys):
    """Episodes 0-3 in both runs (b has no episode 4): b won episode 1 and lost episode 2;
    the fallbacks are summed per run."""
    a = fake_eval(tmp_path / "a", [True, False, True, True, False])
    b = fake_eval(tmp_path / "b", [True, True, False, True])
    rows = [json.loads(ln) for ln in (b / "episodes.jsonl").read_text().splitlines()]
    rows[1]["fallbacks"], rows[3]["fallbacks"] = {"enclosed": 2}, {"enclosed": 1, "trajopt": 1}
    (b / "episodes.jsonl").write_bytes(b"".join(dumps_row(r) for r in rows))
    (b / "results.json").write_text(json.dumps({"complete": True, "episodes": rows}))
    assert main(["report", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("- b:"))
    assert line == "- b: 4 episodes in both, 1 won, 1 lost; won 1 (never_saw_goal); lost 2 (never_saw_goal)"
    lines = {ln.split("  ")[0]: ln for ln in out.splitlines()}
    assert lines["fallback: enclosed"].split()[2:] == ["0", "3", "in", "2", "ep."]
    assert main(["report", str(a)]) == 0
    assert "Episode by episode" not in capsys.readouterr().out
