"""Where WMNav episodes touch walls and furniture: every contact with the stage of the step
(explore / goal), the executor routine it happened in (trajectory tracking, back-off, turning,
the final stop, ...), the command, the true pose and what was touched.

    nice -n 10 python3 bench/collisions.py --episodes out/procthor.json.gz --out /tmp/contacts.jsonl

The routine is read from the call stack at the control tick that reported the contact (the
robot is wrapped, the stack is not changed). Prints one line per episode with contacts and a
summary by routine and stage.
"""

from __future__ import annotations

import argparse
import inspect
import json
import time
from collections import Counter
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

ROUTINES = ("_track", "back_off", "rotate_by", "stop", "_turn_first", "execute")
_ENV = None


class ContactProbe:
    """A SimEnv seen through: records the executor routine of every tick with a new contact."""

    def __init__(self, env) -> None:
        self._env = env
        self.contacts: list[dict] = []
        self.step_index = 0

    def __getattr__(self, name):
        return getattr(self._env, name)

    def step(self, cmd):
        res = self._env.step(cmd)
        if res.contacts:
            names = [f.function for f in inspect.stack()[1:10]]
            routine = next((n for n in names if n in ROUTINES), names[0])
            gt = self._env.ground_truth_pose()
            events = self._env._tracker.events[-res.contacts:]
            self.contacts.append({"step": self.step_index, "routine": routine, "cmd": [cmd.v, cmd.omega],
                                  "true_pose": [gt.x, gt.y, gt.yaw],
                                  "touched": [f"{e.label.kind}:{e.label.category or ''}:{e.label.instance or ''}"
                                              for e in events]})
        return res


def run(job) -> dict:
    global _ENV
    ep, house, size, steps, executor = job
    from wmnav_plan.experiment.sim_setup import episode_seed
    from wmnav_plan.experiment.sim_episode import EpisodeSpec, run_sim_episode
    from wmnav_plan.interfaces import CameraSpec
    from wmnav_plan.policy.presets import build_agent
    from wmnav_plan.policy.stack import StackConfig
    from wmnav_plan.vlm.offline import OfflineVLM
    from wmnav_sim.env import SIM_PRESETS, SimEnv

    if _ENV is None:
        _ENV = SimEnv(replace(SIM_PRESETS["realistic"], camera=CameraSpec(width=size[0], height=size[1])))
    probe = ContactProbe(_ENV)
    seed = episode_seed(ep.episode_id)
    agent = build_agent("wmnav", OfflineVLM(), "f", seed=seed)
    spec = EpisodeSpec(house, tuple(ep.start), ep.object_category, ep.episode_id, ep.scene_id, ep.geodesic_distance)

    def on_step(rec) -> None:
        probe.step_index = rec.step + 1  # records count from 0: the next step is in progress

    t0 = time.perf_counter()
    res = run_sim_episode(spec, agent, probe, StackConfig(executor=executor), seed=seed, max_steps=steps,
                          on_step=on_step)
    stages = [r.stage for r in res.trace.records]
    for c in probe.contacts:
        k = min(c["step"], len(stages) - 1)
        c["stage"] = stages[k] if stages else ""
    m = res.metrics
    return {"episode_id": ep.episode_id, "scene_id": ep.scene_id, "category": ep.object_category,
            "success": bool(m["success"]), "spl": float(m["spl"]), "collisions": int(m["collisions"]), "failure_cause": str(m["failure_cause"]),
            "contacts": probe.contacts, "wall_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=Path, required=True, help="an episodes .json.gz")
    ap.add_argument("--limit", type=int, default=0, help="first N episodes (0 = all)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--executor", default="optimising")
    ap.add_argument("--out", type=Path, help="one JSON line per episode")
    args = ap.parse_args(argv)
    from wmnav_sim.episodes.habitat_format import load_dataset
    from wmnav_sim.episodes.scenes import resolve_scene

    ds = load_dataset(args.episodes)
    eps = ds.episodes[: args.limit or None]
    houses = {sid: resolve_scene(sid, args.episodes) for sid in {e.scene_id for e in eps}}
    size = tuple(int(a) for a in args.size.split("x"))
    rows = []
    out = args.out.open("w") if args.out else None
    with get_context("spawn").Pool(args.workers) as pool:
        for row in pool.imap_unordered(run, [(e, houses[e.scene_id], size, args.steps, args.executor) for e in eps]):
            rows.append(row)
            if out:
                out.write(json.dumps(row) + "\n")
                out.flush()
            if row["collisions"]:
                where = ", ".join(f"step {c['step']} {c['stage']} {c['routine']} {c['touched'][0]}" for c in row["contacts"])
                print(f"{row['episode_id']:>5s} {row['scene_id'][-24:]:24s} {row['collisions']} contacts: {where}", flush=True)
    contacts = [c for r in rows for c in r["contacts"]]
    print(f"{len(rows)} episodes: {sum(r['collisions'] for r in rows)} contacts in "
          f"{sum(r['collisions'] > 0 for r in rows)} episodes; success {sum(r['success'] for r in rows)}, "
          f"SR {sum(r['success'] for r in rows) / max(1, len(rows)):.2f} SPL {sum(r['spl'] for r in rows) / max(1, len(rows)):.3f}")
    print("by routine:", dict(Counter(c["routine"] for c in contacts)))
    print("by stage:", dict(Counter(c["stage"] for c in contacts)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
