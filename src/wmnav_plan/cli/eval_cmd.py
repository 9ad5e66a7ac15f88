"""`wmnav-plan eval`: an agent on every episode of a Habitat-format episodes file.

    wmnav-plan eval --episodes eps.json.gz --out runs/eval_f [--agent wmnav --preset f]
                    [--limit N] [--workers N | --ray ADDRESS] [--in-flight N] [--resume]

Writes to --out: config.toml (the resolved configuration), episodes.jsonl (one line per
finished episode, appended as each finishes) and results.json (eval.aggregate of the
selected episodes, sorted by episode_id, with the configuration). --resume skips the
episodes already in episodes.jsonl; results never depend on --workers or Ray (see
experiment.eval_runner). Ctrl-C keeps every finished episode and writes partial results.
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import signal
import sys
import time
import tomllib
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import tomli_w

from wmnav_plan.errors import UserError
from wmnav_plan.experiment.eval_runner import EpisodeJob, EvalConfig, WorkerCrashed, make_vlm, sigint_handler
from wmnav_plan.experiment.eval_store import EvalStore, StoreError

log = logging.getLogger(__name__)
PROG = "wmnav-plan eval"
SEED_RULE = "episode seed = crc32(episode_id) & 0x7fffffff (env noise, agent, VLM); fresh agent and VLM per episode"


class EvalError(UserError):
    """Bad eval input (arguments, episodes file, houses); the message says what and why."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=Path, required=True, help="episodes file (Habitat json.gz)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--agent", default="wmnav", help="wmnav (default), vlmnav, frontier, random")
    p.add_argument("--preset", default="f", help="WMNav preset a-g (a-f: the paper's Table 2 rows; g: f + frontier-aware read-back; default f)")
    p.add_argument("--detector", default="vlm", help="goal detector of every agent: vlm (default) or semantic")
    p.add_argument("--hallucination", type=float, default=0.0,
                   help="offline VLM false-detection rate per judgement, 0-1 (default 0)")
    p.add_argument("--vlm", default="offline", help="VLM backend (default offline)")
    p.add_argument("--vlm-config", default="", help="VLM backend configuration file")
    p.add_argument("--executor", default="optimising", help="optimising (default) or naive")
    p.add_argument("--sim", default="realistic", help="realistic (default), odometry_only, ideal")
    p.add_argument("--size", default="320x240", help="camera resolution WxH (default 320x240)")
    p.add_argument("--steps", type=int, default=40, help="decision steps per episode (default 40)")
    p.add_argument("--category", action="append", default=[], metavar="CAT",
                   help="only episodes of this goal category (repeatable)")
    p.add_argument("--limit", type=int, default=0, help="at most N episodes, in file order (default all)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default 1)")
    p.add_argument("--ray", metavar="ADDRESS", help="run episodes as Ray tasks on this cluster ('auto' allowed)")
    p.add_argument("--in-flight", type=int, default=1, dest="in_flight", metavar="N",
                   help="episodes each worker runs at once on threads, for HTTP VLMs that wait on the "
                        "network (default 1; those envs render with TinyRenderer)")
    p.add_argument("--resume", action="store_true", help="continue the eval in --out, skipping finished episodes")


def resolve(args: argparse.Namespace) -> EvalConfig:
    """The EvalConfig of the arguments; raises EvalError for a bad value."""
    from wmnav_plan.policy.presets import AGENTS, DETECTORS, WMNAV_PRESETS
    from wmnav_plan.policy.stack import EXECUTORS
    from wmnav_sim.house.model import GOAL_CATEGORIES

    from wmnav_plan.experiment.run_config import SIM_CONFIGS

    try:
        width, height = (int(a) for a in str(args.size).lower().split("x"))
    except ValueError:
        raise EvalError(f"--size must be WxH, e.g. 320x240, got {args.size!r}") from None
    cfg = EvalConfig(episodes=str(Path(args.episodes).resolve()), agent=args.agent, preset=args.preset,
                     vlm=args.vlm, vlm_config=str(Path(args.vlm_config).resolve()) if args.vlm_config else "",
                     executor=args.executor, sim=args.sim, width=width, height=height, max_steps=args.steps,
                     categories=list(dict.fromkeys(args.category)), limit=args.limit, detector=args.detector,
                     hallucination=args.hallucination)
    bad = [c for c in cfg.categories if c not in GOAL_CATEGORIES]
    checks = [
        (cfg.agent in AGENTS, f"unknown agent {cfg.agent!r}; known: {', '.join(AGENTS)}"),
        (cfg.preset in WMNAV_PRESETS, f"unknown preset {cfg.preset!r}; known: {', '.join(WMNAV_PRESETS)}"),
        (not bad, f"unknown category {', '.join(map(repr, bad))}; known: {', '.join(GOAL_CATEGORIES)}"),
        (cfg.detector in DETECTORS, f"unknown detector {cfg.detector!r}; known: {', '.join(DETECTORS)}"),
        (0.0 <= cfg.hallucination <= 1.0, f"--hallucination must be in [0, 1], got {cfg.hallucination}"),
        (not cfg.hallucination or (cfg.vlm == "offline" and not cfg.vlm_config),
         "--hallucination needs the offline VLM (no --vlm-config)"),
        (cfg.executor in EXECUTORS, f"unknown executor {cfg.executor!r}; known: {', '.join(EXECUTORS)}"),
        (cfg.sim in SIM_CONFIGS, f"unknown sim preset {cfg.sim!r}; known: {', '.join(SIM_CONFIGS)}"),
        (16 <= width <= 4096 and 16 <= height <= 4096, f"bad camera size {width}x{height}"),
        (cfg.max_steps >= 1, f"--steps must be >= 1, got {cfg.max_steps}"),
        (cfg.limit >= 0, f"--limit must be >= 0, got {cfg.limit}"),
        (args.workers is None or args.workers >= 1, f"--workers must be >= 1, got {args.workers}"),
        (not (args.ray and args.workers), "use either --workers or --ray, not both"),
        (args.in_flight >= 1, f"--in-flight must be >= 1, got {args.in_flight}"),
        (not (args.ray and args.in_flight > 1), "--in-flight is for local workers, not Ray tasks"),
    ]
    for ok, msg in checks:
        if not ok:
            raise EvalError(msg)
    return cfg


def config_toml(cfg: EvalConfig) -> str:
    from wmnav_plan.policy.presets import wmnav_config

    from wmnav_plan.experiment.run_config import _plain

    d: dict[str, Any] = {"eval": asdict(cfg)}
    if cfg.agent == "wmnav":
        d["wmnav"] = _plain(asdict(wmnav_config(cfg.preset)))
    return tomli_w.dumps(d)


def config_diff(cfg: EvalConfig, old_text: str) -> str:
    """"" when a stored config.toml describes the same eval as cfg (the limit may differ),
    else the first differing field (a field the stored file lacks has its default there)."""
    try:
        old = tomllib.loads(old_text).get("eval", {})
    except tomllib.TOMLDecodeError:
        return "its config.toml is not valid TOML"
    new, default = asdict(cfg), asdict(EvalConfig())
    for f in fields(EvalConfig):
        if f.name != "limit" and old.get(f.name, default[f.name]) != new[f.name]:
            return f"{f.name}: {old.get(f.name)!r} there, {new[f.name]!r} now"
    return ""


def load_jobs(cfg: EvalConfig) -> tuple[list[EpisodeJob], dict[str, Any]]:
    """The selected episodes with their houses, and facts about the dataset; raises
    EvalError for a missing or malformed file, an unknown scene or an unreadable house."""
    from wmnav_sim.episodes.habitat_format import load_dataset
    from wmnav_sim.episodes.measures import MeasureConfig, measure_config_for
    from wmnav_sim.episodes.model import EpisodeError
    from wmnav_sim.episodes.scenes import resolve_scene
    from wmnav_sim.house.model import HouseError

    try:
        ds = load_dataset(cfg.episodes)
    except EpisodeError as e:
        raise EvalError(str(e)) from None
    eps = [e for e in ds.episodes if not cfg.categories or e.object_category in cfg.categories]
    if cfg.limit:
        eps = eps[:cfg.limit]
    if not eps:
        raise EvalError(f"{cfg.episodes}: no episodes" + (f" of {', '.join(cfg.categories)}" if cfg.categories else ""))
    if measure_config_for(ds.meta) != MeasureConfig():
        log.warning("%s was generated with other grid/goal settings than the measures use (%s); "
                    "geodesics may not match", cfg.episodes, ds.meta.get("config"))
    houses: dict[str, Any] = {}
    for ep in eps:
        if ep.scene_id not in houses:
            try:
                houses[ep.scene_id] = resolve_scene(ep.scene_id, cfg.episodes)
            except (HouseError, EpisodeError, OSError) as e:
                raise EvalError(f"scene {ep.scene_id!r} (episode {ep.episode_id}): {e}") from None
    info = {"path": cfg.episodes, "episodes_in_file": len(ds.episodes), "selected": len(eps),
            "scenes": len(houses), "meta": ds.meta}
    return [EpisodeJob(cfg, ep, houses[ep.scene_id]) for ep in eps], info


def _fail(msg: str) -> int:
    print(f"{PROG}: {' '.join(str(msg).split())}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from wmnav_plan.policy.presets import needs_vlm

    try:
        cfg = resolve(args)
        if needs_vlm(cfg.agent, cfg.detector):  # a bad backend or its configuration fails here, not in a worker
            vlm = make_vlm(cfg.vlm, cfg.vlm_config, cfg.hallucination)
            if hasattr(vlm, "close"):
                vlm.close()
        if args.ray and importlib.util.find_spec("ray") is None:
            raise EvalError("--ray needs Ray: pip install 'wmnav-plan[ray]'")
        jobs, info = load_jobs(cfg)
    except (EvalError, ValueError) as e:
        return _fail(e)
    if args.ray:
        from wmnav_plan.experiment.eval_runner import connect_ray

        try:
            print(f"Ray cluster at {args.ray}: {connect_ray(args.ray)}", flush=True)
        except ConnectionError as e:
            return _fail(e)
    store = EvalStore(args.out)
    try:
        done_rows = store.open(config_toml(cfg), args.resume, lambda old: config_diff(cfg, old))
    except StoreError as e:
        return _fail(e)
    wanted = {j.episode.episode_id for j in jobs}
    done = {r["episode_id"]: r for r in done_rows if r["episode_id"] in wanted}
    if len(done_rows) > len(done):
        log.info("%d finished episodes in %s are outside this selection (kept, not aggregated)",
                 len(done_rows) - len(done), store.episodes_path)
    todo = [j for j in jobs if j.episode.episode_id not in done]
    where = f"Ray at {args.ray}" if args.ray else f"{args.workers or 1} worker{'s' if (args.workers or 1) > 1 else ''}"
    print(f"{len(jobs)} episodes ({len(done)} already done, {len(todo)} to run) with {cfg.agent}"
          f"{' preset ' + cfg.preset if cfg.agent == 'wmnav' else ''} ({cfg.vlm} VLM, {cfg.width}x{cfg.height}, "
          f"{cfg.max_steps} steps) on {where} -> {args.out}", flush=True)
    previous = signal.signal(signal.SIGINT, sigint_handler)
    t0 = time.perf_counter()
    status = 0
    try:
        for row in _backend(args, todo):
            store.append(row)
            done[row["episode_id"]] = row
            _progress(row, done, len(jobs), t0, len(done) - (len(jobs) - len(todo)))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; {len(done)} of {len(jobs)} episodes kept in {store.episodes_path} "
              f"(--resume continues)", file=sys.stderr)
        status = 130
    except (WorkerCrashed, RuntimeError) as e:
        print(f"{PROG}: {e}; {len(done)} finished episodes kept (--resume continues)", file=sys.stderr)
        status = 1
    finally:
        signal.signal(signal.SIGINT, previous)
        store.close()
        if done:
            store.write_results(build_results(cfg, info, list(done.values()), complete=len(done) == len(jobs)))
    if status == 0:
        print(f"wrote {store.results_path} ({len(done)} episodes, {time.perf_counter() - t0:.1f} s)", flush=True)
    return status


def _backend(args: argparse.Namespace, todo: list[EpisodeJob]):
    from wmnav_plan.experiment import eval_runner

    if not todo:
        if args.ray:
            import ray

            ray.shutdown()
        return iter(())
    if args.ray:
        return eval_runner.run_ray(todo)
    if (args.workers or 1) > 1:
        return eval_runner.run_local(todo, args.workers, args.in_flight)
    return eval_runner.run_serial(todo, args.in_flight)


def _progress(row: dict[str, Any], done: dict[str, dict], total: int, t0: float, ran: int) -> None:
    n = len(done)
    sr = sum(r["success"] for r in done.values()) / n
    spl = sum(r["spl"] for r in done.values()) / n
    elapsed = time.perf_counter() - t0
    eta = elapsed / max(ran, 1) * (total - n)
    what = "success" if row["success"] else f"failure ({row['failure_cause']})"
    scene = row["scene_id"] if row["scene_id"].startswith("gen:") else Path(row["scene_id"]).stem
    print(f"[{n:{len(str(total))}d}/{total}] {row['episode_id']} {scene} {row['object_category']}: "
          f"{what}, SPL {row['spl']:.2f}, {row['steps']} steps, {row['wall_s']:.1f} s | "
          f"SR {sr:.3f} SPL {spl:.3f} | eta {eta:.0f} s", flush=True)


def build_results(cfg: EvalConfig, info: dict[str, Any], rows: list[dict[str, Any]], complete: bool) -> dict:
    """results.json: the aggregate of the rows, the configuration and the rows by episode_id."""
    from wmnav_plan.eval.aggregate import aggregate, sort_rows
    from wmnav_plan.policy.presets import wmnav_config

    from wmnav_plan.experiment.run_config import _plain
    from wmnav_plan.experiment.run_outputs import versions

    out = aggregate(rows)
    out["complete"] = complete
    out["n_selected"] = info["selected"]
    out["config"] = {"eval": asdict(cfg), "seeds": SEED_RULE,
                     "wmnav": _plain(asdict(wmnav_config(cfg.preset))) if cfg.agent == "wmnav" else None,
                     "dataset": {k: info[k] for k in ("path", "episodes_in_file", "scenes", "meta")},
                     "versions": versions()}
    out["episodes"] = sort_rows(rows)
    return out
