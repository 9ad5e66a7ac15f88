"""The text-image memory (preset c) with and without the offline VLM reading its map: the same
episodes and seeds, once with the offline VLM as it is ("map": it reads image 2, the
trajectory map, vlm.offline_memory) and once with the map never recognised ("ignored":
MemoryMapConfig.min_grey_share above 1, so the reply is that of the mosaic and the text
history alone, as before the map existed). The agent sends the same two images in both.

    nice -n 10 python bench/text_image_memory.py --episodes out/gen.json.gz --limit 16

Prints per variant: SR, SPL, mean steps, oscillation (turn-backs / moves, eval.oscillation)
and how often a predict reply named the way the robot came from; writes the rows to --out.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import replace
from pathlib import Path

VARIANTS = ("map", "ignored")


def run(episodes: str, limit: int, variants: list[str], max_steps: int) -> list[dict]:
    from wmnav_plan.cli.eval_cmd import load_jobs
    from wmnav_plan.experiment.config import ExperimentConfig, override
    from wmnav_plan.experiment.sim_episode import EpisodeSpec, run_sim_episode
    from wmnav_plan.experiment.sim_setup import episode_seed, make_env
    from wmnav_plan.policy.presets import build_agent
    from wmnav_plan.vlm.offline import OfflineVLM, OfflineVLMConfig
    from wmnav_plan.vlm.offline_memory import MemoryMapConfig

    cfg = override(ExperimentConfig(), episodes=episodes, preset="c", limit=limit, max_steps=max_steps,
                   width=320, height=240)
    jobs, _ = load_jobs(cfg)
    configs = {"map": OfflineVLMConfig(),
               "ignored": OfflineVLMConfig(memory_map=replace(MemoryMapConfig(), min_grey_share=1.1))}
    rows = []
    with make_env(cfg) as env:
        for job in jobs:
            ep = job.episode
            seed = episode_seed(ep.episode_id)
            for v in variants:
                agent = build_agent("wmnav", OfflineVLM(replace(configs[v], seed=seed)), "c", seed=seed)
                spec = EpisodeSpec(job.house, tuple(ep.start), ep.object_category, ep.episode_id, ep.scene_id,
                                   ep.geodesic_distance)
                res = run_sim_episode(spec, agent, env, seed=seed, max_steps=max_steps)
                m = res.metrics
                came = sum("came from this way" in c.reply for r in res.trace.records for c in r.vlm_calls
                           if c.task == "predict")
                row = {"variant": v, "episode_id": ep.episode_id, "success": bool(m["success"]), "spl": m["spl"],
                       "steps": m["steps"], "moves": m["moves"], "turn_backs": m["turn_backs"],
                       "came_from_replies": came, "error": res.trace.error or ""}
                rows.append(row)
                print(json.dumps(row), flush=True)
    return rows


def summary(rows: list[dict], variant: str) -> str:
    rs = [r for r in rows if r["variant"] == variant]
    if not rs:
        return f"{variant}: no episodes"
    n = len(rs)
    moves = sum(r["moves"] for r in rs)
    return (f"{variant:8s} n={n}  SR {sum(r['success'] for r in rs) / n:.2f}  SPL {sum(r['spl'] for r in rs) / n:.2f}"
            f"  steps {sum(r['steps'] for r in rs) / n:.1f}  oscillation {sum(r['turn_backs'] for r in rs)}/{moves}"
            f" = {sum(r['turn_backs'] for r in rs) / max(moves, 1):.2f}  'came from' replies "
            f"{sum(r['came_from_replies'] for r in rs)}  errors {sum(bool(r['error']) for r in rs)}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", required=True, help="a Habitat-format episodes file (wmnav-plan episodes)")
    ap.add_argument("--limit", type=int, default=16, help="first N episodes (default 16)")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated, of: " + ", ".join(VARIANTS))
    ap.add_argument("--max-steps", type=int, default=40)
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON lines here")
    args = ap.parse_args(argv)
    variants = [v for v in args.variants.split(",") if v]
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not Path(args.episodes).is_file():
        print(f"error: unknown variants {bad}" if bad else f"error: no episodes file {args.episodes}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING)
    rows = run(args.episodes, args.limit, variants, args.max_steps)
    if args.out:
        args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    for v in variants:
        print(summary(rows, v))
    return 0


if __name__ == "__main__":
    sys.exit(main())
