"""The eval runner's error paths (wmnav_plan.experiment.eval_runner): an episode that cannot
start is a failed row with "error" set (serially and in a worker), an exception a worker
cannot turn into a row stops the eval with that message, and a worker that dies is reported
as WorkerCrashed with every worker process gone afterwards."""

from __future__ import annotations

import multiprocessing as mp
import os

import pytest

from wmnav_plan.experiment.config import ExperimentConfig, override
from wmnav_plan.experiment.eval_runner import ROW_KEYS, EpisodeJob, WorkerCrashed, run_job, run_local, run_serial
from wmnav_plan.experiment.sim_setup import episode_seed
from wmnav_plan.eval.aggregate import aggregate
from wmnav_sim.episodes.model import Episode
from wmnav_sim.house.generator import GeneratorConfig, generate_house

CFG = override(ExperimentConfig(), agent="random", width=96, height=72, max_steps=2)
"""A VLM-free agent and a tiny camera: the error paths need no real episode."""


@pytest.fixture(scope="module")
def house():
    return generate_house(4, GeneratorConfig(n_rooms=2))


def outside_start_job(house, episode_id: str = "7") -> EpisodeJob:
    x0 = min(x for r in house.rooms for x, _ in r.polygon)
    ep = Episode(episode_id, "gen:4", (x0 - 5.0, 0.0, 0.0), "bed", 3.5, 3.0, "bed_0")
    return EpisodeJob(CFG, ep, house)


def check_error_row(row, job, match: str) -> None:
    ep = job.episode
    assert set(ROW_KEYS) <= set(row) and {"seed", "wall_s", "step_timing"} <= set(row)
    assert row["episode_id"] == ep.episode_id and row["seed"] == episode_seed(ep.episode_id)
    assert row["failure_cause"] == "setup_error" and match in row["error"]
    assert row["success"] is False and row["spl"] == 0.0 and row["steps"] == 0 and row["stopped"] is False
    assert row["distance_to_goal"] == row["geodesic_distance"] == ep.geodesic_distance


def test_an_episode_that_cannot_start_is_an_error_row(house):
    job = outside_start_job(house)
    row = run_job(job)
    check_error_row(row, job, "HouseError")
    assert "outside every room" in row["error"]
    rows = list(run_serial([job]))
    assert [r["error"] for r in rows] == [row["error"]]
    res = aggregate(rows)  # an error row counts as a failed episode
    assert res["n_episodes"] == 1 and res["success"]["mean"] == 0.0
    assert res["failure_causes"] == {"setup_error": {"count": 1, "fraction": 1.0}}


def test_a_worker_returns_the_error_row_and_goes_on(house):
    bad, good = outside_start_job(house, "7"), outside_start_job(house, "8")
    rows = list(run_local([bad, good], workers=1))
    assert sorted(r["episode_id"] for r in rows) == ["7", "8"]
    for r, job in zip(sorted(rows, key=lambda r: r["episode_id"]), (bad, good)):
        check_error_row(r, job, "outside every room")


def test_an_exception_in_a_worker_stops_the_eval_with_its_message(house):
    job = outside_start_job(house)
    cfg = override(ExperimentConfig(), vlm="openai", vlm_config="/no/such/vlm.toml")
    job = EpisodeJob(cfg, job.episode, None)  # raises before the try
    with pytest.raises(RuntimeError, match=r"episode 7: \w+Error: .*vlm.toml: no such file"):
        list(run_local([job], workers=1))
    assert not [p for p in mp.active_children() if p.is_alive()]


class _DiesWhenUnpickled:
    """An episode whose unpickling ends the receiving process at once (exit code 3)."""

    episode_id = "crash-1"

    def __reduce__(self):
        return (os._exit, (3,))


def test_a_crashed_worker_is_reported_and_every_worker_ends(house):
    crash = EpisodeJob(CFG, _DiesWhenUnpickled(), None)
    other = outside_start_job(house, "9")
    with pytest.raises(WorkerCrashed, match=r"worker \d died \(exit code 3\) while running episode crash-1"):
        list(run_local([crash, other], workers=2))
    assert not [p for p in mp.active_children() if p.is_alive()]
