"""What a finished episode leaves behind in a long-lived process (the soak's memory growth).

A reference cycle through an episode's stack (its driver's tick callback closing over the
stack) kept every finished episode's solvers, occupancy map and planning grids alive until
CPython's rare full collection, while the heap grew and stayed fragmented: ~13 MB per episode
in bench/soak.py. These tests run with the cyclic collector off, so anything a cycle holds
stays alive and fails them; reference counting alone must free a finished episode.

What is freed then stays with the process as free heap unless it is handed back: the loops that
run episode after episode drop the finished episode first and then call `release_freed_heap`
(experiment/heap.py), without which the soak's worker grew by ~68 MB per 100 episodes at a
constant heap in use.
"""

from __future__ import annotations

import gc
import platform
import weakref
from contextlib import contextmanager
from dataclasses import replace

import pybullet as p
import pytest

from houses import rect_house
from wmnav_plan.experiment import eval_runner, gym_env, heap, sim_episode
from wmnav_plan.experiment.config import ExperimentConfig, override
from wmnav_plan.experiment.sim_episode import EpisodeSpec, run_sim_episode
from wmnav_plan.interfaces import CameraSpec
from wmnav_plan.policy.presets import build_agent
from wmnav_plan.vlm.offline import OfflineVLM
from wmnav_sim.episodes.model import Episode
from wmnav_sim.house.model import HouseObject


@contextmanager
def no_cyclic_gc():
    was = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _house(hid="mem", chair_x=4.0):
    return rect_house([("r0", "living_room", (0.0, 0.0, 5.0, 4.0))],
                      objects=[HouseObject("c0", "chair", (chair_x, 3.0, 0.45), (0.5, 0.5, 0.9))], hid=hid)


@pytest.fixture(scope="module")
def env():
    from wmnav_sim.env import SIM_PRESETS, SimEnv

    with SimEnv(replace(SIM_PRESETS["realistic"], camera=CameraSpec(width=96, height=72))) as e:
        yield e


def test_a_finished_episode_is_freed_by_reference_counting(env):
    house = _house()
    with no_cyclic_gc():
        agent = build_agent("wmnav", OfflineVLM(), "f", seed=0)
        res = run_sim_episode(EpisodeSpec(house, house.start, "chair"), agent, env, seed=0, max_steps=2)
        assert res.trace.steps >= 1 and not res.metrics["error"]
        ex = res.stack.executor
        refs = {"stack": weakref.ref(res.stack), "driver": weakref.ref(res.stack.driver),
                "occupancy": weakref.ref(res.stack.occupancy), "mpc": weakref.ref(ex.mpc),
                "trajopt": weakref.ref(ex.trajopt), "agent": weakref.ref(agent)}
        del res, ex, agent
        alive = [k for k, r in refs.items() if r() is not None]
    assert alive == [], f"kept alive by a reference cycle after the episode: {alive}"


def test_resets_keep_the_pybullet_world_the_same_size(env):
    a, b = _house("mem_a", 4.0), _house("mem_b", 1.0)
    counts = []
    for k in range(6):
        h = (a, b)[k % 2]
        env.reset(h, h.start, seed=k)
        counts.append(p.getNumBodies(physicsClientId=env.client))
    assert counts[2:] == counts[:2] * 2, f"bodies after each rebuild: {counts}"


def test_a_dropped_gym_env_is_freed_with_its_episode():
    from wmnav_plan.experiment.gym_env import ObjectNavEnv

    with no_cyclic_gc():
        e = ObjectNavEnv(width=32, height=24, max_steps=2)
        e.reset(seed=1, options={"episode": 0})
        e.reset(seed=2, options={"episode": 0})
        e.close()
        refs = {"env": weakref.ref(e), "stack": weakref.ref(e._stack)}
        del e
        alive = [k for k, r in refs.items() if r() is not None]
    assert alive == [], f"kept alive by a reference cycle after close(): {alive}"


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024.0


def test_release_freed_heap_hands_back_free_pages_between_live_chunks():
    if platform.libc_ver()[0] != "glibc":
        assert heap.release_freed_heap() is False  # no malloc_trim: nothing to call
        return
    heap.release_freed_heap()
    blocks = [bytes(1500) for _ in range(40_000)]  # ~60 MB of malloc'd chunks in the heap
    kept = blocks[::64]  # one chunk in 64 stays: the free space between them cannot shrink the heap's top
    del blocks
    before = _rss_mb()
    assert heap.release_freed_heap() is True
    after = _rss_mb()
    assert before - after > 30.0, f"RSS {before:.0f} -> {after:.0f} MB after malloc_trim"
    assert len(kept) == 625


def _trim_spy(monkeypatch, module, refs: dict):
    """Replace module.release_freed_heap by one that records which of `refs` were alive when called."""
    alive_at_trim = []

    def spy() -> bool:
        alive_at_trim.append(sorted(k for k, r in refs.items() if r() is not None))
        return heap.release_freed_heap()

    monkeypatch.setattr(module, "release_freed_heap", spy)
    return alive_at_trim


def test_run_job_drops_the_episode_before_handing_its_heap_back(monkeypatch):
    house = _house("mem_job")
    refs: dict = {}
    real = sim_episode.run_sim_episode

    def run(spec, agent, *a, **kw):
        res = real(spec, agent, *a, **kw)
        refs.update(result=weakref.ref(res), stack=weakref.ref(res.stack), agent=weakref.ref(agent))
        return res

    monkeypatch.setattr(sim_episode, "run_sim_episode", run)
    alive_at_trim = _trim_spy(monkeypatch, eval_runner, refs)
    cfg = override(ExperimentConfig(), agent="random", width=96, height=72, max_steps=2)
    job = eval_runner.EpisodeJob(cfg, Episode("m1", house.id, house.start, "chair", 3.0, 2.5, "c0"), house)
    try:
        with no_cyclic_gc():
            row = eval_runner.run_job(job)
    finally:
        eval_runner.close_envs()
    assert not row["error"] and row["steps"] >= 1
    assert alive_at_trim == [[]], f"alive when the heap was handed back: {alive_at_trim}"


def test_gym_reset_drops_the_last_stack_before_handing_its_heap_back(monkeypatch):
    refs: dict = {}
    alive_at_trim = _trim_spy(monkeypatch, gym_env, refs)
    e = gym_env.ObjectNavEnv(width=32, height=24, max_steps=2)
    try:
        with no_cyclic_gc():
            e.reset(seed=1, options={"episode": 0})
            assert alive_at_trim == []  # nothing to hand back at the first reset
            refs["stack"] = weakref.ref(e._stack)
            e.reset(seed=2, options={"episode": 0})
    finally:
        e.close()
    assert alive_at_trim == [[]], f"alive when the heap was handed back: {alive_at_trim}"
