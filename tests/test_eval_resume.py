"""`wmnav-plan eval --resume`: a run killed with SIGKILL mid-run, then resumed, gives the
results of an uninterrupted run (no episode lost or duplicated); Ctrl-C keeps every
finished episode."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wmnav_plan.cli.main import main
from wmnav_plan.experiment.eval_store import read_rows

pytestmark = pytest.mark.slow
SMALL = ["--size", "128x96", "--steps", "2"]
"""Tiny episodes, the default (optimising) executor: its RRTConnect runs every attempt
whatever the load, so runs compare exactly."""
VOLATILE = ("wall_s", "step_timing")


def _dataset(path: Path) -> Path:
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
    from wmnav_sim.episodes.habitat_format import save_dataset
    from wmnav_sim.episodes.scenes import gen_scene_id, generated_house

    houses = [(gen_scene_id(s), generated_house(s)) for s in (3, 4)]
    save_dataset(generate_episodes(houses, EpisodeConfig(per_house=2, seed=1)), path)
    return path


def _eval(ds: Path, out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "wmnav_plan.cli.main", "eval", "--episodes", str(ds), "--out", str(out),
           *SMALL, *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_rows(out: Path, n: int, proc: subprocess.Popen, timeout: float = 900.0) -> None:
    """Wait for n stored rows; the timeout only ends a hang (a row takes seconds)."""
    t0 = time.monotonic()
    while len(read_rows(out / "episodes.jsonl")) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout, "eval made no progress"
        time.sleep(0.05)


def _stable(path: Path) -> list[dict]:
    res = json.loads(path.read_text())
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in res["episodes"]]


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("resume")
    ds = _dataset(tmp / "eps.json.gz")
    ref = tmp / "ref"
    assert main(["eval", "--episodes", str(ds), "--out", str(ref), *SMALL]) == 0
    return tmp, ds, ref


def test_sigkill_then_resume_gives_the_uninterrupted_results(setup):
    """Killed while two workers run, resumed with one: the uninterrupted run's results."""
    tmp, ds, ref = setup
    out = tmp / "killed"
    p = _eval(ds, out, "--workers", "2")
    try:
        _wait_rows(out, 1, p)
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the eval and its workers, as a power cut would
        p.communicate(timeout=30)
    kept = read_rows(out / "episodes.jsonl")
    assert 1 <= len(kept) < 4
    assert not (out / "results.json").exists()
    # a write cut short by the kill leaves a partial line: simulate the worst case too
    with open(out / "episodes.jsonl", "ab") as f:
        f.write(b'{"episode_id": "3", "success": tr')
    p = _eval(ds, out, "--resume")
    text, err = p.communicate(timeout=900)
    assert p.returncode == 0, err
    assert f"{len(kept)} already done, {4 - len(kept)} to run" in text
    rows = read_rows(out / "episodes.jsonl")
    assert sorted(r["episode_id"] for r in rows) == ["0", "1", "2", "3"]  # none lost, none twice
    assert _stable(out / "results.json") == _stable(ref / "results.json")
    a, b = (json.loads((d / "results.json").read_text()) for d in (out, ref))
    for key in ("success", "spl", "soft_spl", "distance_to_goal", "per_category", "failure_causes"):
        assert a[key] == b[key]


def test_ctrl_c_keeps_finished_episodes(setup):
    tmp, ds, ref = setup
    out = tmp / "interrupted"
    p = _eval(ds, out, "--workers", "2")
    try:
        _wait_rows(out, 1, p)
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground process group
        _, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130
    assert "interrupted" in err and "--resume" in err
    rows = read_rows(out / "episodes.jsonl")
    res = json.loads((out / "results.json").read_text())
    assert res["n_episodes"] == len(rows) >= 1
    assert res["complete"] is (len(rows) == 4)
    assert [r["episode_id"] for r in res["episodes"]] == sorted((r["episode_id"] for r in rows), key=int)
