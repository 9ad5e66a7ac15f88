"""Soak: many WMNav episodes in long-lived worker processes, with a noisy, hallucinating offline
VLM that also sends malformed replies, on the realistic simulator (noisy biased odometry +
1 Hz pose fixes). Reports crashes (a worker process that died), episodes ended by an exception
(the episode runner raised, or the agent recorded an error), collisions, failure causes, and
each worker's resident memory after every episode, taken once the episode's objects are
dropped and their freed heap handed back (`release_freed_heap`, as the eval workers do); growth
per 100 episodes from a least-squares line over the episodes after the first `--warmup`.

    nice -n 15 python3 bench/soak.py --n 200 --workers 1 --out /tmp/soak.json

Episodes alternate between generated houses (4-10 rooms) and ProcTHOR houses (the 60 shared
ones beside the checkout when present, else the 8 shipped with wmnav_sim), sampled with the
package's episode generator; each episode gets a fresh agent and VLM seeded from its index.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "procthor" / "houses"
_ENV = None


def rss_mb() -> float:
    """This process's resident set size, MB (Linux /proc)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


def episodes(n: int, seed: int):
    """n (scene_id, house, episode) triples, generated and ProcTHOR houses alternating."""
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
    from wmnav_sim.house.generator import GeneratorConfig, generate_house
    from wmnav_sim.house.io import HouseError, load_house
    from wmnav_sim.house.shipped import shipped_dir

    rng = np.random.default_rng(seed)
    files = sorted((SHARED if SHARED.is_dir() else shipped_dir()).glob("*.json"))
    procthor = []
    for f in files:
        try:
            procthor.append((f"procthor/{f.name}", load_house(f)))
        except HouseError:
            continue
    gen = []
    for k in range(max(4, n // 4)):
        s = int(rng.integers(2**31))
        try:
            gen.append((f"gen:{s}", generate_house(s, GeneratorConfig(n_rooms=int(rng.integers(4, 11))))))
        except HouseError:
            continue
    per = max(1, math.ceil(n / (2 * len(procthor))))
    ds_p = generate_episodes(procthor, EpisodeConfig(per_house=per, seed=seed))
    ds_g = generate_episodes(gen, EpisodeConfig(per_house=max(1, math.ceil(n / (2 * len(gen)))), seed=seed))
    houses = dict(procthor) | dict(gen)
    p, g = list(ds_p.episodes), list(ds_g.episodes)
    rng.shuffle(p)
    rng.shuffle(g)
    out = []
    while len(out) < n and (p or g):
        for src in (g, p):
            if src and len(out) < n:
                e = src.pop()
                out.append((e.scene_id, houses[e.scene_id], e))
    return out


def run_one(job) -> dict:
    """One episode in this worker; never raises for the episode itself (a worker that dies is
    a crash, seen by the parent)."""
    global _ENV
    index, scene_id, house, ep, size, steps, noise = job
    from wmnav_plan.experiment.heap import release_freed_heap
    from wmnav_plan.experiment.sim_episode import EpisodeSpec, run_sim_episode
    from wmnav_plan.interfaces import CameraSpec
    from wmnav_plan.policy.presets import build_agent
    from wmnav_plan.vlm.offline import OfflineVLM, OfflineVLMConfig
    from wmnav_sim.env import SIM_PRESETS, SimEnv

    if _ENV is None:
        _ENV = SimEnv(replace(SIM_PRESETS["realistic"], camera=CameraSpec(width=size[0], height=size[1])))
    vlm = OfflineVLM(OfflineVLMConfig(seed=index, **noise))
    agent = build_agent("wmnav", vlm, "f", seed=index)
    spec = EpisodeSpec(house, tuple(ep.start), ep.object_category, ep.episode_id, scene_id, ep.geodesic_distance)
    t0 = time.perf_counter()
    row = {"index": index, "scene_id": scene_id, "episode_id": ep.episode_id, "category": ep.object_category,
           "pid": os.getpid()}
    try:
        res = run_sim_episode(spec, agent, _ENV, seed=index, max_steps=steps)
        m = res.metrics
        row.update(exception="", agent_error=m["error"] or "", success=bool(m["success"]),
                   collisions=int(m["collisions"]), failure_cause=str(m["failure_cause"]), steps=int(m["steps"]),
                   parse_failures=int(m["parse_failures"]), vlm_calls=int(m["vlm_calls"]))
    except Exception as e:  # noqa: BLE001 - counted: an episode ended by an exception
        row.update(exception=f"{type(e).__name__}: {e}", agent_error="", success=False, collisions=0,
                   failure_cause="exception", steps=0, parse_failures=0, vlm_calls=0)
    row["wall_s"] = time.perf_counter() - t0
    res = agent = vlm = None  # the episode's objects, then its freed heap back to the system (as run_job does)
    row["heap_released"] = release_freed_heap()
    row["rss_mb"] = rss_mb()
    return row


def source_commit() -> str:
    """The checkout's commit, with "+dirty" when tracked files differ from it ("" outside git)."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return ""
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def growth_per_100(rows: list[dict], warmup: int) -> dict[str, float]:
    """Per worker pid: slope of RSS against the worker's episode count x 100 (MB), after warmup."""
    out = {}
    for pid in sorted({r["pid"] for r in rows}):
        rs = [r["rss_mb"] for r in sorted((r for r in rows if r["pid"] == pid), key=lambda r: r["done"])]
        ys = np.array(rs[warmup:])
        if len(ys) >= 3:
            out[str(pid)] = float(np.polyfit(np.arange(len(ys)), ys, 1)[0] * 100.0)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200, help="episodes (default 200)")
    ap.add_argument("--workers", type=int, default=1, help="worker processes, each kept for the whole soak")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", default="320x240", help="camera WxH (default 320x240)")
    ap.add_argument("--steps", type=int, default=40, help="decision steps per episode (default 40)")
    ap.add_argument("--warmup", type=int, default=5, help="episodes per worker left out of the RSS slope")
    ap.add_argument("--time-limit", type=float, default=0.0, help="stop submitting after this many minutes (0 = none)")
    ap.add_argument("--out", type=Path, help="write the summary (and every row) as JSON here")
    args = ap.parse_args(argv)
    size = tuple(int(a) for a in args.size.split("x"))
    noise = dict(score_noise_std=1.5, false_detection_prob=0.05, missed_detection_prob=0.05,
                 wrong_marker_prob=0.1, malformed_prob=0.15)
    jobs = [(k, sid, h, e, size, args.steps, noise) for k, (sid, h, e) in enumerate(episodes(args.n, args.seed))]
    print(f"soak: {len(jobs)} episodes, {args.workers} worker(s), {args.size}, {args.steps} steps, VLM noise {noise}",
          flush=True)
    commit = source_commit()  # read before the run: edits made while it runs are not what it ran
    t0 = time.perf_counter()
    rows: list[dict] = []
    crashes = 0
    pending = list(jobs)
    while pending:
        pool = ProcessPoolExecutor(args.workers, mp_context=get_context("spawn"))
        futs = {}
        try:
            for job in pending:
                futs[pool.submit(run_one, job)] = job
            for fut in as_completed(futs):
                job = futs[fut]
                try:
                    row = fut.result()
                except BrokenProcessPool:
                    raise
                except Exception as e:  # noqa: BLE001 - a pickling or worker-side failure
                    row = {"index": job[0], "scene_id": job[1], "exception": f"{type(e).__name__}: {e}",
                           "failure_cause": "exception", "collisions": 0, "success": False, "pid": -1,
                           "rss_mb": math.nan, "wall_s": 0.0, "agent_error": ""}
                row["done"] = len(rows)
                rows.append(row)
                pending.remove(job)
                print(f"{len(rows):4d}/{len(jobs)} {row['scene_id'][-24:]:24s} {row.get('category', ''):10s} "
                      f"{'ok ' if row['success'] else 'no '} {row['failure_cause'] or '-':20s} "
                      f"coll {row['collisions']} rss {row['rss_mb']:.0f} MB {row['wall_s']:.0f} s "
                      f"{row['exception'][:60]}", flush=True)
                if args.time_limit and time.perf_counter() - t0 > 60 * args.time_limit:
                    for f in futs:
                        f.cancel()
                    pending = []
                    break
        except BrokenProcessPool:
            crashes += 1
            print(f"worker crashed (crash {crashes}); restarting the pool", flush=True)
            if crashes > 5:
                break
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    done = [r for r in rows if "rss_mb" in r]
    summary = {
        "episodes": len(rows), "planned": len(jobs), "crashes": crashes,
        "ended_by_exception": sum(bool(r["exception"]) for r in rows),
        "agent_errors": sum(bool(r.get("agent_error")) for r in rows),
        "success_rate": float(np.mean([r["success"] for r in rows])) if rows else math.nan,
        "collisions": int(sum(r["collisions"] for r in rows)),
        "episodes_with_collisions": sum(r["collisions"] > 0 for r in rows),
        "failure_causes": dict(Counter(r["failure_cause"] for r in rows if r["failure_cause"])),
        "parse_failures": int(sum(r.get("parse_failures", 0) for r in rows)),
        "vlm_calls": int(sum(r.get("vlm_calls", 0) for r in rows)),
        "rss_mb_first": {str(p): next(r["rss_mb"] for r in done if r["pid"] == p) for p in {r["pid"] for r in done}},
        "rss_mb_last": {str(p): [r["rss_mb"] for r in done if r["pid"] == p][-1] for p in {r["pid"] for r in done}},
        "rss_growth_mb_per_100": growth_per_100(done, args.warmup),
        "wall_s": time.perf_counter() - t0, "commit": commit,
        "config": {k: str(v) for k, v in vars(args).items()}, "vlm_noise": noise,
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "config"}, indent=1))
    if args.out:
        args.out.write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    return 0 if crashes == 0 and summary["ended_by_exception"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
