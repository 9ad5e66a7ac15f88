"""`wmnav-plan base`: the simulated base process of a deployment (docs/deploy.md).

The pybullet robot in a house, at 1x real time, behind the link: it publishes odometry and
pose fixes at 48 Hz, answers camera requests (a spin panorama by default, or the rig), takes
velocity commands, and stops the wheels by its watchdog's rules. It offers its episode (house,
start, goal) and the true pose to the brain for metrics. Binds loopback by default. Runs until
SIGINT/SIGTERM (or --duration), then writes --stats if given.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from pathlib import Path

from wmnav_plan.deploy.link import DEFAULT_BASE, LinkError, parse_endpoint
from wmnav_plan.experiment.config import ConfigError, ExperimentConfig, override

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bind", default=DEFAULT_BASE,
                   help=f"address to listen on, tcp://HOST:PORT (uses PORT..PORT+2; default {DEFAULT_BASE})")
    p.add_argument("--config", type=Path, help="a config.toml of an earlier run (its house and simulator)")
    p.add_argument("--house", help="a house file (our JSON or ProcTHOR JSON)")
    p.add_argument("--seed", type=int, help="generator seed of the built-in house (default 0)")
    p.add_argument("--rooms", type=int, help="rooms of the generated house (1-12)")
    p.add_argument("--goal", help="goal category the base offers (default: drawn from the house)")
    p.add_argument("--sim", help="realistic (default), odometry_only, ideal")
    p.add_argument("--size", help="camera resolution WxH (default 640x480)")
    p.add_argument("--episode-seed", type=int, dest="episode_seed", help="seed of the sensor noise (default 0)")
    p.add_argument("--start", help="start pose x,y,yaw (metres, radians; default the house's start)")
    p.add_argument("--panorama", choices=("spin", "rig"), default="spin",
                   help="spin in place with one camera (default) or render the six-camera rig (simulation)")
    p.add_argument("--keys", type=Path, help="the base's key folder (DIR/base of `wmnav-plan keys --out DIR`): "
                   "CurveZMQ, only allowed brains connect")
    p.add_argument("--allow", type=Path, help="allow-list directory of brain public keys (default KEYS/allowed)")
    p.add_argument("--insecure", action="store_true",
                   help="bind a non-loopback address without keys (anyone on the network can drive the base)")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--stats", type=Path, help="write the loop and watchdog figures (JSON) here on exit")


def _config(args: argparse.Namespace) -> ExperimentConfig:
    """The ExperimentConfig of --config (or the defaults) with the given flags applied."""
    from wmnav_plan.cli.run_cmd import parse_size

    cfg = ExperimentConfig.load(args.config) if args.config else ExperimentConfig()
    return override(cfg, house=args.house, house_seed=args.seed, rooms=args.rooms, goal=args.goal, sim=args.sim,
                    seed=args.episode_seed, **parse_size(args.size))


def _start(text: str | None, default) -> tuple[float, float, float]:
    if text is None:
        return tuple(float(a) for a in default)
    try:
        x, y, yaw = (float(a) for a in text.split(","))
    except ValueError:
        raise ConfigError(f"--start must be x,y,yaw, got {text!r}") from None
    return x, y, yaw


def run(args: argparse.Namespace) -> int:
    from wmnav_sim.house.io import HouseError

    from wmnav_plan.deploy.base_server import BaseConfig, BaseServer
    from wmnav_plan.experiment.sim_base import SimBase
    from wmnav_plan.experiment.sim_setup import SetupError, make_env, make_episode

    try:
        endpoints = parse_endpoint(args.bind)
        cfg = _config(args)
        spec, seed = make_episode(cfg)
        start = _start(args.start, spec.start)
    except (ConfigError, HouseError, SetupError, LinkError) as e:
        print(f"wmnav-plan base: {e}", file=sys.stderr)
        return 2
    try:
        security = _security(args, endpoints)
    except LinkError as e:
        print(f"wmnav-plan base: {e}", file=sys.stderr)
        return 2
    env = make_env(cfg)
    try:
        try:
            hw = SimBase(env, spec.house, start, spec.goal_category, seed=seed, scene_id=spec.scene_id,
                         geodesic_distance=spec.geodesic_distance if args.start is None else None)
        except (HouseError, ValueError) as e:
            print(f"wmnav-plan base: {e}", file=sys.stderr)
            return 2
        try:
            server = BaseServer(hw, endpoints, BaseConfig(panorama=args.panorama), security=security)
        except LinkError as e:
            print(f"wmnav-plan base: {e}", file=sys.stderr)
            return 2
        signal.signal(signal.SIGTERM, lambda *_: server.stop())
        signal.signal(signal.SIGINT, lambda *_: server.stop())
        print(f"base listening on {endpoints.requests} (ports {endpoints.port}-{endpoints.port + 2}, "
              f"{'CurveZMQ, ' + str(len(security.allowed)) + ' allowed key(s)' if security else 'NO AUTHENTICATION'}): house "
              f"{spec.house.id}, goal {spec.goal_category}, {args.sim or 'realistic'} simulator, "
              f"{cfg.camera.width}x{cfg.camera.height} camera, "
              f"{args.panorama} panorama", flush=True)
        server.run(args.duration)
        stats = server.stats()
        ev = stats["watchdog"]["events"]
        print(f"base stopped: {stats['ticks']} periods, watchdog stops "
              f"{', '.join(f'{k} {v}' for k, v in ev.items() if v) or 'none'}", flush=True)
        if args.stats:
            args.stats.write_text(json.dumps(stats, indent=1))
    finally:
        env.close()
    return 0


def _security(args: argparse.Namespace, endpoints):
    """CurveZMQ from --keys; no keys only on loopback, or with --insecure (logged loudly)."""
    from wmnav_plan.deploy.security import CurveServer

    if args.keys is not None:
        return CurveServer(args.keys, args.allow)
    if args.allow is not None:
        raise LinkError("--allow needs --keys")
    if not endpoints.loopback:
        if not args.insecure:
            raise LinkError(f"refusing to bind {endpoints.host} without keys: anyone who reaches the port could drive "
                            "the base and read its camera; give --keys (see `wmnav-plan keys`) or --insecure")
        log.warning("INSECURE: the base listens on %s WITHOUT authentication or encryption; anyone who can reach "
                    "ports %d-%d can drive the wheels and read the camera", endpoints.host, endpoints.port,
                    endpoints.port + 2)
    return None
