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
import sys
from pathlib import Path

import numpy as np

from wmnav_plan.experiment.run_config import ConfigError, RunConfig

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="a config.toml of an earlier run (flags override it)")
    p.add_argument("--house", help="a house file (our JSON or ProcTHOR JSON), or a shipped ProcTHOR house: procthor:h0000")
    p.add_argument("--seed", type=int, help="generator seed of the built-in house (default 0)")
    p.add_argument("--rooms", type=int, help="rooms of the generated house (1-12)")
    p.add_argument("--goal", help="goal category: chair, bed, plant, toilet, tv_monitor, sofa")
    p.add_argument("--agent", help="wmnav (default), vlmnav, frontier, random")
    p.add_argument("--preset", help="WMNav preset a-g (a-f: the paper's Table 2 rows; g: f + frontier-aware read-back; default f)")
    p.add_argument("--detector", help="goal detector of every agent: vlm (default) or semantic (the sim's camera)")
    p.add_argument("--vlm", help="VLM backend: offline (default), openai, gemini")
    p.add_argument("--vlm-config", type=Path, dest="vlm_config",
                   help="TOML file of the VLM backend's settings (see docs/vlm_backends.md)")
    p.add_argument("--executor", help="optimising (default) or naive")
    p.add_argument("--sim", help="realistic (default), odometry_only, ideal")
    p.add_argument("--size", help="camera resolution WxH (default 640x480)")
    p.add_argument("--steps", type=int, dest="max_steps", help="decision steps (default 40)")
    p.add_argument("--episode-seed", type=int, dest="episode_seed", help="seed of noise and choices (default 0)")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="output directory (default runs/demo)")


def resolve(args: argparse.Namespace) -> RunConfig:
    cfg = RunConfig.load(args.config) if args.config else RunConfig()
    for flag, field_ in (("house", "house"), ("seed", "house_seed"), ("rooms", "rooms"), ("goal", "goal"),
                         ("agent", "agent"), ("preset", "preset"), ("detector", "detector"), ("vlm", "vlm"), ("executor", "executor"),
                         ("sim", "sim"), ("max_steps", "max_steps"), ("episode_seed", "seed")):
        v = getattr(args, flag)
        if v is not None:
            setattr(cfg, field_, v)
    if args.vlm_config is not None:
        cfg.vlm_config = str(Path(args.vlm_config).resolve())
    if args.size:
        try:
            cfg.width, cfg.height = (int(a) for a in args.size.lower().split("x"))
        except ValueError:
            raise ConfigError(f"--size must be WxH, e.g. 320x240, got {args.size!r}") from None
    cfg.validate()
    return cfg


def run(args: argparse.Namespace) -> int:
    from wmnav_sim.house.io import HouseError

    from wmnav_plan.experiment.run_outputs import RunRecorder
    from wmnav_plan.experiment.sim_setup import SetupError, make_episode, make_env

    try:
        cfg = resolve(args)
        spec = make_episode(cfg)
    except (ConfigError, HouseError, SetupError) as e:
        print(f"wmnav-plan run: {e}", file=sys.stderr)
        return 2
    out: Path = args.out
    if (out / "meta.json").exists():
        print(f"wmnav-plan run: {out} already holds a run (meta.json); choose another --out", file=sys.stderr)
        return 2
    from wmnav_plan.vlm.backends.errors import BackendConfigError
    from wmnav_plan.policy.presets import needs_vlm
    from wmnav_plan.vlm.backends.factory import build_vlm, load_settings, usage_meter

    vlm_config = Path(cfg.vlm_config) if cfg.vlm_config else None
    try:
        vlm = build_vlm(cfg.vlm, vlm_config) if needs_vlm(cfg.agent, cfg.detector) else None
    except BackendConfigError as e:
        print(f"wmnav-plan run: {e}", file=sys.stderr)
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
        cfg.save(out / "config.toml")
        if vlm is not None and (cfg.vlm != "offline" or vlm_config):  # the resolved backend settings, no keys
            (out / "vlm.toml").write_text(load_settings(vlm_config).to_toml(cfg.vlm))
    except OSError as e:
        print(f"wmnav-plan run: cannot write to {out}: {e.strerror}", file=sys.stderr)
        return 2
    from wmnav_plan.policy.presets import build_agent

    from wmnav_plan.experiment.sim_episode import run_sim_episode
    from wmnav_plan.experiment.sim_setup import stack_config

    agent = build_agent(cfg.agent, vlm, cfg.preset, seed=cfg.seed, detector=cfg.detector)
    meter = usage_meter(vlm) if vlm is not None else None
    print(f"{spec.house.id}: find a {spec.goal_category} with {cfg.agent}"
          f"{' preset ' + cfg.preset if cfg.agent == 'wmnav' else ''} ({cfg.vlm} VLM, {cfg.executor} executor) "
          f"-> {out}", flush=True)
    rec = RunRecorder(out, agent)

    def on_step(r) -> None:
        rec.on_step(r)
        if meter is not None:
            meter.end_step(r.step)

    try:
        with make_env(cfg) as env:
            result = run_sim_episode(spec, agent, env, stack_config(cfg), seed=cfg.seed, max_steps=cfg.max_steps,
                                     on_step=on_step, on_stack=rec.attach)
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
