"""Running evaluation episodes: one job per episode, in this process, in local worker
processes, or as Ray tasks. Every backend yields the same rows for the same jobs.

Determinism: an episode's seed derives from its episode_id only (`episode_seed`), each
episode gets a fresh agent and a fresh VLM, and the worker's env (reused across its
episodes) is reset with that seed, so nothing carries over from the episodes a worker ran
before. Jobs carry the House itself, so workers (and Ray nodes) need no access to the files.
(The optimising executor's RRTConnect runs all its attempts whatever the machine load; an
anytime OMPL planner would be only as repeatable as its wall-clock budget.)

Episodes in flight: for VLMs behind HTTP, whose calls wait on the network, one process (the
serial backend or each local worker) can run `in_flight` episodes at once, each on a thread
of its own with its own env, so the robots compute while the others wait for replies. The
envs of such threads render with TinyRenderer (the EGL plugin serves one env per process,
and hides its output process-wide while it renders); depth and labels agree between the
two renderers, so results stay those of one episode at a time within rendering noise.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
from contextlib import contextmanager
from dataclasses import dataclass, replace
from multiprocessing.connection import wait
from typing import Any

from .config import ExperimentConfig, make_agent, make_vlm, needs_vlm
from .heap import release_freed_heap
from .sim_episode import FailureCause

log = logging.getLogger(__name__)


class WorkerCrashed(RuntimeError):
    """A worker process died while running an episode."""


@dataclass
class EpisodeJob:
    config: ExperimentConfig
    episode: Any
    """A wmnav_sim.episodes.Episode."""
    house: Any
    """The wmnav_sim House its scene_id resolves to."""
    tag: str = ""
    """The caller's label of the job, copied into its row as "job" when not empty (a run
    mixing configurations tells its rows apart by it)."""


# -- one episode, in whatever process runs it -------------------------------------------------

_ENVS: dict[int | None, tuple[tuple, Any]] = {}
"""The env of each episode slot of this process (None: episodes one at a time; 0..n-1: the
threads of `_episode_pool`), with its sim settings; reused across the slot's episodes."""
_ENVS_LOCK = threading.Lock()
_SLOT = threading.local()
"""`k`: the episode slot of a thread of `_episode_pool` (absent: no slot, the default renderer)."""


def _env_for(cfg: ExperimentConfig):
    from .sim_setup import make_env

    slot = getattr(_SLOT, "k", None)
    sim = cfg.simulator if slot is None else replace(cfg.simulator, renderer="tiny")
    with _ENVS_LOCK:
        held = _ENVS.get(slot)
        if held is not None and held[0] == sim:
            return held[1]
        if held is not None:
            held[1].close()
        env = make_env(replace(cfg, simulator=sim))
        _ENVS[slot] = (sim, env)
        return env


def close_envs() -> None:
    with _ENVS_LOCK:
        for _, env in _ENVS.values():
            env.close()
        _ENVS.clear()


class EpisodeCancelled(RuntimeError):
    """The eval is ending (closed or interrupted): the episode stops at its next step."""


def run_job(job: EpisodeJob, cancel: threading.Event | None = None) -> dict[str, Any]:
    """Run one episode and return its episodes.jsonl row. An episode that cannot start
    (e.g. its start puts the robot in collision) is a failed row with "error" set. With
    `cancel` set, the episode ends after its current step (an error row nobody stores)."""
    from .sim_episode import run_sim_episode
    from .sim_setup import episode_seed, spec_of

    cfg, ep = job.config, job.episode
    seed = episode_seed(ep.episode_id)
    t0 = time.perf_counter()
    vlm = make_vlm(cfg, seed) if needs_vlm(cfg) else None
    agent = make_agent(cfg, vlm, seed)
    try:
        res = run_sim_episode(spec_of(ep, job.house), agent, _env_for(cfg), cfg.stack, seed=seed,
                              max_steps=cfg.episodes.max_steps,
                              on_step=None if cancel is None else _cancelled_by(cancel))
    except Exception as e:  # noqa: BLE001 - one broken episode must not end the eval
        log.warning("episode %s could not run: %s: %s", ep.episode_id, type(e).__name__, e)
        row = _error_row(ep, seed, f"{type(e).__name__}: {e}", time.perf_counter() - t0)
    else:
        row = _result_row(res, job, seed, t0)
        del res  # the episode's stack, before its freed heap goes back to the system
    finally:
        if hasattr(vlm, "close"):
            vlm.close()
    del agent, vlm
    release_freed_heap()  # a worker runs episode after episode: see experiment/heap.py
    return row


def _result_row(res, job: EpisodeJob, seed: int, t0: float) -> dict[str, Any]:
    m = res.metrics
    timing: dict[str, list[float]] = {}
    for rec in res.trace.records:
        for stage, s in rec.timing.items():
            timing.setdefault(stage, []).append(float(s))
    row = {k: m[k] for k in ROW_KEYS}
    row.update(seed=seed, wall_s=time.perf_counter() - t0, step_timing=timing)
    if job.tag:
        row["job"] = job.tag
    return row


def _cancelled_by(cancel: threading.Event):
    def on_step(_rec) -> None:
        if cancel.is_set():
            raise EpisodeCancelled("the eval is ending")

    return on_step


def job_key(job: EpisodeJob) -> tuple[str, str]:
    """What tells a job's row from the others' (episode_id and tag)."""
    return job.episode.episode_id, job.tag


def row_key(row: dict[str, Any]) -> tuple[str, str]:
    return row["episode_id"], row.get("job", "")


ROW_KEYS = ("episode_id", "scene_id", "object_category", "success", "spl", "soft_spl", "distance_to_goal",
            "steps", "path_length", "collisions", "failure_cause", "vlm_calls", "parse_failures",
            "success_lenient", "spl_lenient", "geodesic_distance", "stopped", "tokens_in", "tokens_out",
            "ekf_pos_rmse_m", "sim_time_s", "error", "moves", "turn_backs", "oscillation", "fallbacks")
"""Metrics of sim_episode copied into each row (plus seed, wall_s and step_timing)."""


def _error_row(ep, seed: int, error: str, wall_s: float) -> dict[str, Any]:
    return {"episode_id": ep.episode_id, "scene_id": ep.scene_id, "object_category": ep.object_category,
            "success": False, "spl": 0.0, "soft_spl": 0.0, "distance_to_goal": ep.geodesic_distance, "steps": 0,
            "path_length": 0.0, "collisions": 0, "failure_cause": FailureCause.SETUP_ERROR, "vlm_calls": 0,
            "parse_failures": 0, "success_lenient": False, "spl_lenient": 0.0,
            "geodesic_distance": ep.geodesic_distance, "stopped": False, "tokens_in": 0, "tokens_out": 0,
            "ekf_pos_rmse_m": None, "sim_time_s": 0.0, "error": error, "moves": 0, "turn_backs": 0,
            "oscillation": None, "fallbacks": {}, "seed": seed, "wall_s": wall_s, "step_timing": {}}


# -- Ctrl-C: never between receiving a finished episode and storing it ------------------------

class _Shield:
    depth = 0
    pending = False


def sigint_handler(signum, frame) -> None:
    """SIGINT handler for the eval's main thread: KeyboardInterrupt, deferred while `shielded`."""
    if _Shield.depth:
        _Shield.pending = True
    else:
        raise KeyboardInterrupt


@contextmanager
def shielded() -> Iterator[None]:
    """A section that Ctrl-C does not cut (with `sigint_handler` installed): an interrupt
    inside it is raised when it ends. Backends yield each row inside one, so the caller
    stores it before the interrupt lands."""
    _Shield.depth += 1
    try:
        yield
    finally:
        _Shield.depth -= 1
        if not _Shield.depth and _Shield.pending:
            _Shield.pending = False
            raise KeyboardInterrupt


# -- backends: each yields rows as episodes finish ---------------------------------------------

def run_serial(jobs: list[EpisodeJob], in_flight: int = 1) -> Iterator[dict[str, Any]]:
    """In this process, one after the other (or `in_flight` at a time, see run_in_flight)."""
    try:
        if in_flight > 1:
            yield from run_in_flight(jobs, in_flight)
            return
        for job in jobs:
            row = run_job(job)
            with shielded():
                yield row
    finally:
        close_envs()


def _episode_pool(in_flight: int) -> ThreadPoolExecutor:
    """Threads for episodes in flight, each its own env slot (0..in_flight-1)."""
    slots = iter(range(in_flight))
    lock = threading.Lock()

    def take_slot() -> None:
        with lock:
            _SLOT.k = next(slots)

    return ThreadPoolExecutor(max_workers=in_flight, thread_name_prefix="episode", initializer=take_slot)


def run_in_flight(jobs: list[EpisodeJob], in_flight: int) -> Iterator[dict[str, Any]]:
    """In this process, up to `in_flight` episodes at once, each on a thread with its own env
    (see the module docstring); yields rows as episodes finish. Closing the iterator starts no
    more and ends the episodes running after their current step."""
    todo = list(reversed(jobs))
    running: set[Future] = set()
    cancel = threading.Event()
    with _episode_pool(in_flight) as pool:
        try:
            while todo or running:
                while todo and len(running) < in_flight:
                    running.add(pool.submit(run_job, todo.pop(), cancel))
                done, running = wait_futures(running, return_when=FIRST_COMPLETED)
                for f in done:
                    row = f.result()
                    with shielded():
                        yield row
        finally:
            todo.clear()
            cancel.set()  # the episodes still running end after their current step


WORKER_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""Thread pools limited to one thread in a worker process (as Ray does for a one-CPU task):
N workers on N cores must not oversubscribe them."""


def _worker_main(conn, log_level: int, in_flight: int = 1) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends us
    for var in WORKER_THREADS:  # before numpy is first imported in this process
        os.environ[var] = "1"
    logging.basicConfig(level=log_level, format="%(levelname)s %(name)s: %(message)s")
    send_lock = threading.Lock()

    def run_and_send(job: EpisodeJob) -> None:
        try:
            msg = ("ok", run_job(job))
        except Exception as e:  # noqa: BLE001 - report to the parent, which stops the eval
            msg = ("error", f"episode {job.episode.episode_id}: {type(e).__name__}: {e}")
        with send_lock:
            conn.send(msg)

    pool = _episode_pool(in_flight) if in_flight > 1 else None
    try:
        while True:
            job = conn.recv()
            if job is None:
                break
            if pool is None:
                run_and_send(job)
            else:
                pool.submit(run_and_send, job)
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        if pool is not None:
            pool.shutdown(wait=True)
        close_envs()


def run_local(jobs: list[EpisodeJob], workers: int, in_flight: int = 1) -> Iterator[dict[str, Any]]:
    """In `workers` spawned processes, each reusing one env per episode slot and running up
    to `in_flight` episodes at once; yields rows as they finish. Closing the iterator (or an
    exception in the caller) terminates the workers."""
    ctx = mp.get_context("spawn")
    procs, conns = [], []
    for _ in range(min(workers, len(jobs))):
        parent, child = ctx.Pipe()
        p = ctx.Process(target=_worker_main, args=(child, logging.getLogger().level, in_flight), daemon=True)
        p.start()
        child.close()
        procs.append(p)
        conns.append(parent)
    todo = list(reversed(jobs))
    busy: dict[int, dict[tuple[str, str], EpisodeJob]] = {k: {} for k in range(len(conns))}

    def feed(k: int) -> None:
        while todo and len(busy[k]) < in_flight:
            job = todo.pop()
            busy[k][job_key(job)] = job
            conns[k].send(job)

    try:
        for k in busy:
            feed(k)
        while any(busy.values()):
            active = [k for k in busy if busy[k]]
            ready = wait([conns[k] for k in active] + [procs[k].sentinel for k in active])
            for k in active:
                if conns[k] in ready:
                    with shielded():
                        try:
                            status, value = conns[k].recv()
                        except EOFError:  # it died: its end of the pipe closed before it sent a row
                            raise _crashed(procs[k], k, list(busy[k].values())) from None
                        if status != "ok":
                            raise RuntimeError(value)
                        busy[k].pop(row_key(value), None)
                        feed(k)
                        yield value
                elif procs[k].sentinel in ready:
                    raise _crashed(procs[k], k, list(busy[k].values()))
        for c in conns:
            c.send(None)
        for p in procs:
            p.join(timeout=10)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
        for c in conns:
            c.close()


def _crashed(proc, k: int, jobs: list[EpisodeJob]) -> WorkerCrashed:
    proc.join(timeout=5)  # reap it, so that its exit code is known
    return WorkerCrashed(f"worker {k} died (exit code {proc.exitcode}) while running episode "
                         f"{', '.join(j.episode.episode_id for j in jobs)}")


def connect_ray(address: str, timeout_s: float = 5.0) -> str:
    """Connect this process to the Ray cluster at `address` ("auto" = the local cluster's
    address file; "host:port" is probed first, so an unreachable one fails in seconds);
    returns a one-line description. Raises ConnectionError."""
    import socket

    import ray

    if ray.is_initialized():
        ray.shutdown()
    host, sep, port = address.rpartition(":")
    if sep and host and port.isdigit() and "://" not in address:
        try:
            socket.create_connection((host, int(port)), timeout=timeout_s).close()
        except OSError as e:
            raise ConnectionError(f"cannot reach the Ray cluster at {address}: {e.strerror or e}") from None
    try:
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    except Exception as e:  # noqa: BLE001 - Ray raises several types for a missing cluster
        raise ConnectionError(f"cannot connect to the Ray cluster at {address!r}: "
                              f"{' '.join(str(e).split())[:300]}") from None
    return f"{int(ray.cluster_resources().get('CPU', 0))} CPUs"


def run_ray(jobs: list[EpisodeJob]) -> Iterator[dict[str, Any]]:
    """As Ray tasks (one CPU each) on the cluster `connect_ray` connected to; yields rows as
    they finish, cancels the rest and disconnects when closed."""
    import ray

    task = ray.remote(num_cpus=1, max_retries=0)(run_job)
    pending = [task.remote(job) for job in jobs]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                with shielded():
                    yield ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        ray.shutdown()
