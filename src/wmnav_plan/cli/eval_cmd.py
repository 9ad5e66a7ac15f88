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
from dataclasses import replace
from pathlib import Path
from typing import Any

from wmnav_plan.errors import UserError
from wmnav_plan.experiment.config import ExperimentConfig, make_vlm, needs_vlm, override, to_plain, wmnav_config
from wmnav_plan.experiment.eval_runner import EpisodeJob, WorkerCrashed, sigint_handler
from wmnav_plan.experiment.eval_store import EvalStore

log = logging.getLogger(__name__)
PROG = "wmnav-plan eval"
SEED_RULE = "episode seed = crc32(episode_id) & 0x7fffffff (env noise, agent, VLM); fresh agent and VLM per episode"


class EvalError(UserError):
    """Bad eval input (arguments, episodes file, houses); the message says what and why."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=Path, help="episodes file (Habitat json.gz); required without --config")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--config", type=Path, help="a config.toml of an earlier eval or run (flags override it)")
    p.add_argument("--agent", help="wmnav (default), vlmnav, frontier, random")
    p.add_argument("--preset", help="WMNav preset a-g (a-f: the paper's Table 2 rows; g: f + frontier-aware read-back; default f)")
    p.add_argument("--detector", help="goal detector of every agent: vlm (default) or semantic")
    p.add_argument("--hallucination", type=float,
                   help="offline VLM false-detection rate per judgement, 0-1 (default 0)")
    p.add_argument("--vlm", help="VLM backend (default offline)")
    p.add_argument("--vlm-config", dest="vlm_config", help="VLM backend configuration file")
    p.add_argument("--executor", help="optimising (default) or naive")
    p.add_argument("--sim", help="simulator preset: realistic (default), odometry_only, ideal")
    p.add_argument("--size", help=f"camera resolution WxH (default {DEFAULT_SIZE} without --config)")
    p.add_argument("--steps", type=int, dest="max_steps", help="decision steps per episode (default 40)")
    p.add_argument("--category", action="append", dest="categories", metavar="CAT",
                   help="only episodes of this goal category (repeatable)")
    p.add_argument("--limit", type=int, help="at most N episodes, in file order (default all)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default 1)")
    p.add_argument("--ray", metavar="ADDRESS", help="run episodes as Ray tasks on this cluster ('auto' allowed)")
    p.add_argument("--in-flight", type=int, default=1, dest="in_flight", metavar="N",
                   help="episodes each worker runs at once on threads, for HTTP VLMs that wait on the "
                        "network (default 1; those envs render with TinyRenderer)")
    p.add_argument("--resume", action="store_true", help="continue the eval in --out, skipping finished episodes")


DEFAULT_SIZE = "320x240"
"""The camera size of an eval without --config or --size."""
FLAGS = ("episodes", "agent", "preset", "detector", "hallucination", "vlm", "vlm_config", "executor", "sim",
         "max_steps", "categories", "limit")
"""The flags that are overrides of the experiment config (experiment.config.FLAT names)."""


def resolve(args: argparse.Namespace) -> ExperimentConfig:
    """The ExperimentConfig of --config (or the defaults) with the given flags applied;
    raises a UserError for a bad value."""
    from wmnav_plan.cli.run_cmd import parse_size

    cfg = ExperimentConfig.load(args.config) if args.config else ExperimentConfig()
    size = args.size or (None if args.config else DEFAULT_SIZE)
    cfg = override(cfg, **{k: getattr(args, k) for k in FLAGS}, **parse_size(size))
    checks = [
        (bool(cfg.episodes.dataset), "--episodes is required (or a --config that names one)"),
        (args.workers is None or args.workers >= 1, f"--workers must be >= 1, got {args.workers}"),
        (not (args.ray and args.workers), "use either --workers or --ray, not both"),
        (args.in_flight >= 1, f"--in-flight must be >= 1, got {args.in_flight}"),
        (not (args.ray and args.in_flight > 1), "--in-flight is for local workers, not Ray tasks"),
    ]
    for ok, msg in checks:
        if not ok:
            raise EvalError(msg)
    return cfg


def config_toml(cfg: ExperimentConfig) -> str:
    """The eval's config.toml: the whole experiment config."""
    return cfg.to_toml()


def config_diff(cfg: ExperimentConfig, old_text: str) -> str:
    """"" when a stored config.toml describes the same eval as cfg (the limit may differ),
    else the first differing key."""
    try:
        old = ExperimentConfig.from_toml(old_text, "its config.toml")
    except UserError as e:
        return str(e)
    a, b = _flat(to_plain(replace(old, episodes=replace(old.episodes, limit=0)))), \
        _flat(to_plain(replace(cfg, episodes=replace(cfg.episodes, limit=0))))
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            return f"{k}: {a.get(k)!r} there, {b.get(k)!r} now"
    return ""


def _flat(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def load_jobs(cfg: ExperimentConfig) -> tuple[list[EpisodeJob], dict[str, Any]]:
    """The selected episodes as jobs, and facts about the dataset (see
    experiment.sim_setup.load_episodes)."""
    from wmnav_plan.experiment.sim_setup import load_episodes

    pairs, info = load_episodes(cfg)
    return [EpisodeJob(cfg, ep, house) for ep, house in pairs], info


def run(args: argparse.Namespace) -> int:
    cfg = resolve(args)
    if needs_vlm(cfg):  # a bad backend or its configuration fails here, not in a worker
        vlm = make_vlm(cfg)
        if hasattr(vlm, "close"):
            vlm.close()
    if args.ray and importlib.util.find_spec("ray") is None:
        raise EvalError("--ray needs Ray: pip install 'wmnav-plan[ray]'")
    jobs, info = load_jobs(cfg)
    if args.ray:
        from wmnav_plan.experiment.eval_runner import connect_ray

        try:
            print(f"Ray cluster at {args.ray}: {connect_ray(args.ray)}", flush=True)
        except ConnectionError as e:
            raise EvalError(str(e)) from None
    store = EvalStore(args.out)
    done_rows = store.open(config_toml(cfg), args.resume, lambda old: config_diff(cfg, old))
    wanted = {j.episode.episode_id for j in jobs}
    done = {r["episode_id"]: r for r in done_rows if r["episode_id"] in wanted}
    if len(done_rows) > len(done):
        log.info("%d finished episodes in %s are outside this selection (kept, not aggregated)",
                 len(done_rows) - len(done), store.episodes_path)
    todo = [j for j in jobs if j.episode.episode_id not in done]
    where = f"Ray at {args.ray}" if args.ray else f"{args.workers or 1} worker{'s' if (args.workers or 1) > 1 else ''}"
    a = cfg.agent
    print(f"{len(jobs)} episodes ({len(done)} already done, {len(todo)} to run) with {a.name}"
          f"{' preset ' + a.preset if a.name == 'wmnav' else ''} ({cfg.vlm.backend} VLM, "
          f"{cfg.camera.width}x{cfg.camera.height}, {cfg.episodes.max_steps} steps) on {where} -> {args.out}",
          flush=True)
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


def build_results(cfg: ExperimentConfig, info: dict[str, Any], rows: list[dict[str, Any]], complete: bool) -> dict:
    """results.json: the aggregate of the rows, the configuration and the rows by episode_id."""
    from wmnav_plan.eval.aggregate import aggregate, sort_rows
    from wmnav_plan.experiment.run_outputs import versions

    out = aggregate(rows)
    out["complete"] = complete
    out["n_selected"] = info["selected"]
    out["config"] = {"experiment": to_plain(cfg), "seeds": SEED_RULE,
                     "wmnav": to_plain(wmnav_config(cfg)) if cfg.agent.name == "wmnav" else None,
                     "dataset": {k: info[k] for k in ("path", "episodes_in_file", "scenes", "meta")},
                     "versions": versions()}
    out["episodes"] = sort_rows(rows)
    return out
