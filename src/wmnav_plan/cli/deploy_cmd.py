"""`wmnav-plan deploy`: the brain process of a deployment (docs/deploy.md).

The same agent, NavStack and outputs as `wmnav-plan run`, on the base at --base through the
link: the fast loop (EKF, command keep-alive) runs in its own thread at 20 Hz, the MPC at
10 Hz, while the agent observes, asks the VLM and plans. Ground-truth metrics come from the
base when it offers them (the simulated one does). Exit 2 with one line when no base answers,
the base speaks another schema version, or the arguments are bad.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from wmnav_plan.deploy.link import DEFAULT_BASE, LinkError, parse_endpoint
from wmnav_plan.errors import OutputError
from wmnav_plan.experiment.config import ConfigError, ExperimentConfig, override

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--base", default=DEFAULT_BASE, help=f"the base's address, tcp://HOST:PORT (default {DEFAULT_BASE})")
    p.add_argument("--config", type=Path, help="a config.toml of an earlier run (its agent settings)")
    p.add_argument("--goal", help="goal category (default: the one the base offers)")
    p.add_argument("--agent", help="wmnav (default), vlmnav, frontier, random")
    p.add_argument("--preset", help="WMNav preset a-f (paper Table 2; default f)")
    p.add_argument("--vlm", help="VLM backend: offline (default), openai, gemini")
    p.add_argument("--vlm-config", type=Path, dest="vlm_config", help="TOML file of the VLM backend's settings")
    p.add_argument("--executor", help="optimising (default) or naive")
    p.add_argument("--detector", help="goal detector of every agent: vlm (default) or semantic (the sim's camera)")
    p.add_argument("--steps", type=int, dest="max_steps", help="decision steps (default 40)")
    p.add_argument("--episode-seed", type=int, dest="episode_seed", help="seed of the agent's choices (default 0)")
    p.add_argument("--mpc-backend", choices=("c", "python"), default="c", dest="mpc_backend",
                   help="the MPC solver: generated C (default; the interpreted one without a compiler) or python")
    p.add_argument("--keys", type=Path, help="the brain's key folder (DIR/brain of `wmnav-plan keys --out DIR`), "
                   "with the base's public key pinned")
    p.add_argument("--insecure", action="store_true", help="talk to a non-loopback base without keys")
    p.add_argument("--connect-timeout", type=float, default=10.0, dest="connect_timeout",
                   help="seconds to wait for the base at start (default 10)")
    p.add_argument("--out", type=Path, default=Path("runs/deploy"), help="output directory (default runs/deploy)")


def resolve(args: argparse.Namespace) -> ExperimentConfig:
    """The ExperimentConfig of --config (or the defaults) with the given flags applied."""
    cfg = ExperimentConfig.load(args.config) if args.config else ExperimentConfig()
    return override(cfg, goal=args.goal, agent=args.agent, preset=args.preset, vlm=args.vlm,
                    vlm_config=args.vlm_config, executor=args.executor, detector=args.detector,
                    max_steps=args.max_steps, seed=args.episode_seed)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from wmnav_plan.deploy.brain import BaseRefused, BrainConfig, LinkRobot

    def fail(msg: str) -> int:
        print(f"wmnav-plan deploy: {msg}", file=sys.stderr)
        return 2

    try:
        endpoints = parse_endpoint(args.base)
        cfg = resolve(args)
    except (ConfigError, LinkError) as e:
        return fail(str(e))
    if not args.connect_timeout > 0:
        return fail(f"--connect-timeout must be positive, got {args.connect_timeout}")
    out: Path = args.out
    if (out / "meta.json").exists():
        return fail(f"{out} already holds a run (meta.json); choose another --out")
    from wmnav_plan.experiment.config import make_vlm, needs_vlm
    from wmnav_plan.vlm.backends.errors import BackendConfigError
    from wmnav_plan.vlm.backends.factory import usage_meter

    try:
        vlm = make_vlm(cfg, cfg.episodes.seed) if needs_vlm(cfg) else None
    except BackendConfigError as e:
        return fail(str(e))
    from wmnav_plan.deploy.security import CurveClient

    try:
        security = CurveClient(args.keys) if args.keys is not None else None
    except LinkError as e:
        return fail(str(e))
    if security is None and not endpoints.loopback:
        if not args.insecure:
            return fail(f"refusing to talk to {endpoints.host} without keys: the link would carry commands and "
                        "camera images in the clear; give --keys (see `wmnav-plan keys`) or --insecure")
        log.warning("INSECURE: talking to %s WITHOUT authentication or encryption", endpoints.host)
    robot = LinkRobot(endpoints, replace(BrainConfig(), connect_timeout_s=args.connect_timeout), security=security)
    try:
        try:
            first = robot.connect()
        except BaseRefused as e:
            return fail(str(e))
        return _episode(args, cfg, robot, first, vlm, usage_meter)
    finally:
        robot.close()
        if hasattr(vlm, "close"):
            vlm.close()


def _episode(args, cfg: ExperimentConfig, robot, first, vlm, usage_meter) -> int:
    from wmnav_plan.experiment.config import make_agent
    from wmnav_plan.experiment.deploy_episode import episode_spec, run_deploy_episode
    from wmnav_plan.experiment.run_outputs import RunRecorder

    out: Path = args.out
    spec = episode_spec(robot, cfg.episodes.goal)
    if not spec.goal_category:
        print("wmnav-plan deploy: the base offers no goal; give --goal", file=sys.stderr)
        return 2
    ep = robot.episode or {}
    cfg = override(cfg, goal=spec.goal_category)
    if robot.camera is not None:
        cfg = override(cfg, width=robot.camera.width, height=robot.camera.height)
    try:
        out.mkdir(parents=True, exist_ok=True)
        cfg.save(out / "config.toml")
        (out / "deploy.json").write_text(json.dumps({
            "base": args.base, "base_session": robot.base_session, "brain_session": robot.session,
            "panorama": robot.panorama_mode, "house_id": ep.get("house_id"), "scene_id": ep.get("scene_id"),
            "start": ep.get("start")}, indent=1))
    except OSError as e:
        raise OutputError.of(out, e) from None
    agent = make_agent(cfg, vlm, cfg.episodes.seed)
    meter = usage_meter(vlm) if vlm is not None else None
    a = cfg.agent
    print(f"brain -> {args.base}: find a {spec.goal_category} with {a.name}"
          f"{' preset ' + a.preset if a.name == 'wmnav' else ''} ({cfg.vlm.backend} VLM, {cfg.stack.executor} executor, "
          f"{robot.panorama_mode} panorama) -> {out}", flush=True)
    rec = RunRecorder(out, agent, meter)

    from dataclasses import replace

    ex = cfg.stack.execution
    sc = replace(cfg.stack, execution=replace(ex, mpc=replace(ex.mpc, backend=args.mpc_backend)))
    result = run_deploy_episode(robot, first, spec, agent, sc, max_steps=cfg.episodes.max_steps,
                                on_step=rec.on_step, on_stack=rec.attach)
    try:
        result.metrics["deploy"]["base"] = robot.base_stats(timeout=2.0)
    except (TimeoutError, RuntimeError) as e:
        result.metrics["deploy"]["base"] = {"error": str(e)}
    if meter is not None:
        from wmnav_plan.cli.run_cmd import _write_usage

        _write_usage(out, vlm, meter, result.metrics)
    rec.finish(cfg, result)
    m = result.metrics
    if m.get("success") is None:
        print(f"done: {m['steps']} steps, {m['collisions']} contacts (the base gives no ground truth)")
    else:
        print(f"{'success' if m['success'] else 'failure' + (' (' + m['failure_cause'] + ')')}: "
              f"{m['steps']} steps, SPL {m['spl']:.2f}, distance to goal {m['distance_to_goal']:.2f} m, "
              f"path {m['path_length']:.1f} m, {m['collisions']} collisions, {m['vlm_calls']} VLM calls", flush=True)
    if m.get("error"):
        print(f"episode ended early: {m['error']}", flush=True)
    b = m["deploy"]["brain"]
    print(f"fast loop: {b['ticks']} ticks, period median {b.get('period_ms', {}).get('median', 0):.1f} ms, "
          f"p99 {b.get('period_ms', {}).get('p99', 0):.1f} ms; link faults {b['faults'] or 'none'}", flush=True)
    print(f"wrote {out}/: config.toml deploy.json meta.json steps.jsonl maps.npz "
          f"{'topdown.png ' if spec.house is not None else ''}panorama_*.jpg episode.mp4")
    return 0
