"""`wmnav-plan run`: one navigation episode on the simulated robot.

Embedded defaults: a generated house (seed 0), a goal category it has, the WMNav agent
(preset f) with the offline VLM, the optimising executor, noisy odometry with 1 Hz pose fixes.
Writes to --out: config.toml (the resolved configuration; `--config` reads it back),
meta.json (episode, metrics, versions), steps.jsonl (one record per decision step),
maps.npz (occupancy/explored per step, CVM, true and estimated paths), topdown.png (planned
vs executed path), panorama_NN.jpg (the scored mosaic of each step over the annotated
chosen-direction image), cvm_NN.png (CVM heatmaps) and episode.mp4 (one frame per step).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from wmnav_plan.errors import OutputError
from wmnav_plan.vocabulary import GOAL_CATEGORIES

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="a config.toml of an earlier run or eval (flags override it)")
    p.add_argument("--house", help="a house file (our JSON or ProcTHOR JSON), or a shipped ProcTHOR house: procthor:h0000")
    p.add_argument("--seed", type=int, dest="house_seed", help="generator seed of the built-in house (default 0)")
    p.add_argument("--rooms", type=int, help="rooms of the generated house (1-12)")
    p.add_argument("--goal", help="goal category: " + ", ".join(GOAL_CATEGORIES))
    p.add_argument("--episodes", help="an episodes file (Habitat json.gz): run one of its episodes")
    p.add_argument("--episode-id", dest="episode_id", help="with --episodes: the episode to run (default the first)")
    p.add_argument("--agent", help="wmnav (default), vlmnav, frontier, random")
    p.add_argument("--preset", help="WMNav preset a-g (a-f: the paper's Table 2 rows; g: f + frontier-aware read-back; default f)")
    p.add_argument("--detector", help="goal detector of every agent: vlm (default) or semantic (the sim's camera)")
    p.add_argument("--vlm", help="VLM backend: offline (default), openai, gemini")
    p.add_argument("--vlm-config", dest="vlm_config",
                   help="TOML file of the VLM backend's settings (see docs/vlm_backends.md)")
    p.add_argument("--executor", help="optimising (default) or naive")
    p.add_argument("--sim", help="simulator preset: realistic (default), odometry_only, ideal")
    p.add_argument("--size", help="camera resolution WxH (default 640x480)")
    p.add_argument("--steps", type=int, dest="max_steps", help="decision steps (default 40)")
    p.add_argument("--episode-seed", type=int, dest="seed", help="seed of noise and choices (default 0)")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="output directory (default runs/demo)")


FLAGS = ("house", "house_seed", "rooms", "goal", "episodes", "episode_id", "agent", "preset", "detector", "vlm",
         "vlm_config", "executor", "sim", "max_steps", "seed")
"""The flags that are overrides of the experiment config (experiment.config.FLAT names)."""


def resolve(args: argparse.Namespace):
    """The ExperimentConfig of --config (or the defaults) with the given flags applied."""
    from wmnav_plan.experiment.config import ExperimentConfig, override

    cfg = ExperimentConfig.load(args.config) if args.config else ExperimentConfig()
    return override(cfg, **{k: getattr(args, k) for k in FLAGS}, **parse_size(args.size))


def parse_size(size: str | None) -> dict[str, int]:
    """{"width": W, "height": H} of a WxH flag ({} when not given)."""
    from wmnav_plan.experiment.config import ConfigError

    if not size:
        return {}
    try:
        w, h = (int(a) for a in str(size).lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size must be WxH, e.g. 320x240, got {size!r}") from None
    return {"width": w, "height": h}


def run(args: argparse.Namespace) -> int:
    from wmnav_plan.experiment.config import make_agent, make_vlm, needs_vlm
    from wmnav_plan.experiment.run_outputs import RunRecorder
    from wmnav_plan.experiment.sim_episode import run_sim_episode
    from wmnav_plan.experiment.sim_setup import make_env, make_episode
    from wmnav_plan.vlm.backends.factory import load_settings, usage_meter

    cfg = resolve(args)
    spec, seed = make_episode(cfg)
    out: Path = args.out
    if (out / "meta.json").exists():
        raise OutputError(f"{out} already holds a run (meta.json); choose another --out")
    vlm = make_vlm(cfg, seed) if needs_vlm(cfg) else None
    v = cfg.vlm
    try:
        out.mkdir(parents=True, exist_ok=True)
        cfg.save(out / "config.toml")
        if vlm is not None and (v.backend != "offline" or v.settings):  # the resolved backend settings, no keys
            (out / "vlm.toml").write_text(load_settings(Path(v.settings) if v.settings else None).to_toml(v.backend))
    except OSError as e:
        raise OutputError.of(out, e) from None
    agent = make_agent(cfg, vlm, seed)
    meter = usage_meter(vlm) if vlm is not None else None
    a = cfg.agent
    print(f"{spec.house.id}: find a {spec.goal_category} with {a.name}"
          f"{' preset ' + a.preset if a.name == 'wmnav' else ''} ({v.backend} VLM, {cfg.stack.executor} executor) "
          f"-> {out}", flush=True)
    rec = RunRecorder(out, agent, meter)

    try:
        with make_env(cfg) as env:
            result = run_sim_episode(spec, agent, env, cfg.stack, seed=seed, max_steps=cfg.episodes.max_steps,
                                     on_step=rec.on_step, on_stack=rec.attach)
    finally:
        if hasattr(vlm, "close"):
            vlm.close()
    if meter is not None:
        _write_usage(out, vlm, meter, result.metrics)
    rec.finish(cfg, result)
    m = result.metrics
    print(f"{'success' if m['success'] else 'failure' + (' (' + m['failure_cause'] + ')')}: "
          f"{m['steps']} steps, SPL {m['spl']:.2f}, distance to goal {m['distance_to_goal']:.2f} m, "
          f"path {m['path_length']:.1f} m, {m['collisions']} collisions, {m['vlm_calls']} VLM calls, "
          f"{m['turn_backs']} of {m['moves']} moves turned back", flush=True)
    if meter is not None:
        print(f"VLM usage: {m['vlm_retries']} retries, {m['vlm_errors']} calls without a reply, "
              f"{m['vlm_cache_hits']} cache hits, ${m['vlm_cost_usd']:.4f}", flush=True)
    print(f"wrote {out}/: config.toml meta.json steps.jsonl maps.npz topdown.png panorama_*.jpg "
          f"{'cvm_*.png ' if getattr(agent, 'cvm', None) is not None else ''}episode.mp4"
          f"{' vlm.toml usage.json' if meter is not None else ''}")
    return 0


def _write_usage(out: Path, vlm, meter, metrics: dict) -> None:
    """usage.json (per call, step, task and episode) and the episode totals in the metrics."""
    t = meter.totals()
    metrics.update(vlm_cost_usd=t.cost_usd, vlm_retries=t.retries, vlm_errors=t.errors, vlm_cache_hits=t.cache_hits)
    usage = meter.summary()
    retrier = getattr(vlm, "retrier", None) or getattr(getattr(vlm, "inner", None), "retrier", None)
    if retrier is not None:
        usage["attempts_used"], usage["budget_left"] = retrier.attempts, retrier.budget_left
    if hasattr(vlm, "stats"):
        usage["cache"] = vlm.stats()
    (out / "usage.json").write_text(json.dumps(usage, indent=1))
