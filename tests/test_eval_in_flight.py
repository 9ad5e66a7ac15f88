"""Episodes in flight (eval_runner.run_in_flight and run_local's in_flight): several episodes
of one process on threads give the rows that one at a time gives."""

from __future__ import annotations

from dataclasses import replace

import pytest

from wmnav_plan.experiment import eval_runner
from wmnav_plan.experiment.config import ExperimentConfig, override
from wmnav_plan.experiment.eval_runner import EpisodeJob, run_local, run_serial
from wmnav_sim.episodes.model import Episode
from wmnav_sim.house.generator import GeneratorConfig, generate_house

CFG = override(ExperimentConfig(), agent="random", width=96, height=72, max_steps=3)
CFG = replace(CFG, simulator=replace(CFG.simulator, renderer="tiny"))
"""Threads render with TinyRenderer: so does the one-at-a-time reference."""
SAME = ("episode_id", "success", "spl", "steps", "path_length", "distance_to_goal", "collisions", "sim_time_s",
        "stopped", "failure_cause")


@pytest.fixture(scope="module")
def jobs():
    house = generate_house(4, GeneratorConfig(n_rooms=2))
    x, y, yaw = house.start
    cat = house.goal_categories()[0]
    return [EpisodeJob(CFG, Episode(f"e{k}", "gen:4", (x, y, yaw + 0.7 * k), cat, 3.0, 2.5, ""), house)
            for k in range(3)]


def _rows(rows) -> list[tuple]:
    return sorted(tuple(r[k] for k in SAME) for r in rows)


def test_episodes_in_flight_give_the_rows_of_one_at_a_time(jobs):
    one = list(run_serial(jobs))
    assert all(not r["error"] for r in one) and sum(r["steps"] for r in one) >= 3
    assert _rows(run_serial(jobs, in_flight=3)) == _rows(one)
    assert _rows(run_local(jobs, workers=1, in_flight=2)) == _rows(one)
    assert not eval_runner._ENVS  # every slot's env closed


def test_closing_the_iterator_ends_the_episodes_in_flight(jobs):
    it = run_serial(jobs, in_flight=2)
    first = next(it)
    it.close()  # the other episode stops after its current step; no more start
    assert first["episode_id"] in {j.episode.episode_id for j in jobs}
    assert not eval_runner._ENVS
