"""Agents compared on ObjectNav episodes of the shared ProcTHOR houses (the 8 shipped with
wmnav_sim where ../shared is absent), or of a dataset file:
WMNav (preset f), preset a, frontier and random exploration, all on the pybullet robot with
the EKF pose and the optimising executor, the offline VLM for the VLM agents.

    python bench/agents.py --limit 32 --workers 2 --out /tmp/agents.json

Episodes: Habitat-format, made here with wmnav_sim.episodes (one per house, seed 0) unless
--episodes FILE is given. Prints SR, SPL, soft SPL, DTG, mean steps, VLM calls per episode,
collisions and failure causes per agent, and writes every episode's metrics to --out.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections import Counter
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "procthor" / "houses"
AGENTS = {"f": ("wmnav", "f"), "a": ("wmnav", "a"), "frontier": ("frontier", "f"), "random": ("random", "f"),
          "vlmnav": ("vlmnav", "f"), "b": ("wmnav", "b"), "c": ("wmnav", "c"), "d": ("wmnav", "d"),
          "e": ("wmnav", "e"), "g": ("wmnav", "g")}


def make_dataset(limit: int, seed: int, per_house: int):
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
    from wmnav_sim.house.io import HouseError, load_house

    from wmnav_sim.house.shipped import shipped_dir

    houses = []
    for f in sorted((SHARED if SHARED.is_dir() else shipped_dir()).glob("*.json")):
        try:
            houses.append((f"procthor/{f.name}", load_house(f)))
        except HouseError:
            continue
    ds = generate_episodes(houses, EpisodeConfig(per_house=per_house, seed=seed))
    return ds, {sid: h for sid, h in houses}


_ENV = None


def _worker_init() -> None:
    logging.basicConfig(level=logging.ERROR)


def run_one(job):
    """One (agent, episode) in a worker process; the env is reused across jobs."""
    global _ENV
    from wmnav_plan.experiment.sim_episode import EpisodeSpec, run_sim_episode
    from wmnav_plan.interfaces import CameraSpec
    from wmnav_plan.policy.presets import build_agent
    from wmnav_plan.vlm.offline import OfflineVLM
    from wmnav_sim.env import SIM_PRESETS, SimEnv

    key, house, ep, size, max_steps, renderer = job
    if _ENV is None:
        _ENV = SimEnv(replace(SIM_PRESETS["realistic"], camera=CameraSpec(width=size[0], height=size[1]),
                              renderer=renderer))
    agent_name, preset = AGENTS[key]
    seed = int(ep.episode_id.split("_")[-1]) if ep.episode_id.split("_")[-1].isdigit() else 0
    agent = build_agent(agent_name, OfflineVLM(), preset=preset, seed=seed)
    spec = EpisodeSpec(house, ep.start, ep.object_category, ep.episode_id, ep.scene_id, ep.geodesic_distance)
    t0 = time.perf_counter()
    res = run_sim_episode(spec, agent, _ENV, seed=seed, max_steps=max_steps)
    m = dict(res.metrics)
    m["agent"] = key
    m["wall_s"] = time.perf_counter() - t0
    return m


def summarise(rows):
    out = {}
    for key in sorted({r["agent"] for r in rows}, key=list(AGENTS).index):
        rs = [r for r in rows if r["agent"] == key]
        out[key] = {
            "n": len(rs),
            "success": float(np.mean([r["success"] for r in rs])),
            "success_lenient": float(np.mean([r["success_lenient"] for r in rs])),
            "spl": float(np.mean([r["spl"] for r in rs])),
            "soft_spl": float(np.mean([r["soft_spl"] for r in rs])),
            "distance_to_goal": float(np.mean([r["distance_to_goal"] for r in rs])),
            "steps_mean": float(np.mean([r["steps"] for r in rs])),
            "vlm_calls_mean": float(np.mean([r["vlm_calls"] for r in rs])),
            "parse_failures": int(sum(r["parse_failures"] for r in rs)),
            "collisions": int(sum(r["collisions"] for r in rs)),
            "ekf_pos_rmse_m_median": float(np.median([r["ekf_pos_rmse_m"] for r in rs])),
            "failure_causes": dict(Counter(r["failure_cause"] for r in rs if r["failure_cause"])),
            "wall_s_median": float(np.median([r["wall_s"] for r in rs])),
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="f,a,frontier,random", help=f"comma list from {', '.join(AGENTS)}")
    ap.add_argument("--limit", type=int, default=32, help="episodes (default 32)")
    ap.add_argument("--per-house", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=Path, help="a Habitat-format dataset instead of the shared houses")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--size", default="320x240", help="camera WxH (default 320x240 for speed)")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--renderer", default="tiny", help="tiny (default) or egl (one EGL env per worker process)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    size = tuple(int(a) for a in args.size.split("x"))
    keys = args.agents.split(",")
    if args.episodes:
        from wmnav_sim.episodes.habitat_format import load_dataset
        from wmnav_sim.episodes.scenes import resolve_scene

        ds = load_dataset(args.episodes)
        houses = {sid: resolve_scene(sid, args.episodes) for sid in ds.scene_ids()}
    else:
        ds, houses = make_dataset(args.limit, args.seed, args.per_house)
    episodes = list(ds.episodes)[: args.limit]
    jobs = [(k, houses[ep.scene_id], ep, size, args.steps, args.renderer) for ep in episodes for k in keys]
    log_file = args.out.with_suffix(".jsonl").open("w") if args.out else None
    print(f"{len(episodes)} episodes x {len(keys)} agents = {len(jobs)} runs, {args.workers} workers", flush=True)
    t0 = time.perf_counter()
    rows = []
    with get_context("spawn").Pool(args.workers, initializer=_worker_init) as pool:
        for i, m in enumerate(pool.imap_unordered(run_one, jobs)):
            rows.append(m)
            if log_file is not None:
                log_file.write(json.dumps(m) + "\n")
                log_file.flush()
            print(f"{i + 1:4d}/{len(jobs)} {m['agent']:9s} {m['episode_id']:28s} {m['object_category']:10s} "
                  f"{'ok ' if m['success'] else 'no '} spl {m['spl']:.2f} steps {m['steps']:2d} "
                  f"{m['failure_cause']}", flush=True)
    summary = summarise(rows)
    print("\nagent      n    SR   SPL  sSPL   DTG  steps  VLM/ep  coll  failure causes")
    for k, s in summary.items():
        print(f"{k:9s} {s['n']:3d} {s['success']:.2f}  {s['spl']:.2f}  {s['soft_spl']:.2f} {s['distance_to_goal']:5.2f} "
              f"{s['steps_mean']:6.1f} {s['vlm_calls_mean']:7.1f} {s['collisions']:5d}  {s['failure_causes']}")
    print(f"wall {time.perf_counter() - t0:.0f} s")
    if args.out:
        args.out.write_text(json.dumps({"summary": summary, "episodes": rows,
                                        "config": {k: str(v) for k, v in vars(args).items()}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
