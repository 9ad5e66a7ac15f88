"""WMNav's ablations (the paper's Table 2 rows a-f, and g) beside frontier, random and
VLMnav-style exploration, on two datasets, with one goal detector shared by every agent.

    nice -n 10 python bench/ablations.py --out runs/ablations --workers 2 [--noise-sweep] [--resume]
    nice -n 10 python bench/ablations.py --out /tmp/abl --limit 3 --agents f,frontier --sets generated
    nice -n 10 python bench/ablations.py --out /tmp/abl --agents f,g,frontier --noise-sweep \
        --sweep-agents f --noise-rates 0.1       # the sweep for f alone, at 10 % only

Datasets (one episode per house, Habitat format, made with wmnav_sim.episodes; written to
OUT/datasets/<set>/episodes.json.gz, so `wmnav-plan eval --episodes` can rerun any cell):
- procthor: the shared ProcTHOR houses (../shared/procthor/houses beside the checkout), or,
  without that directory, the ProcTHOR houses shipped with wmnav_sim ("procthor:" references).
- generated: houses of wmnav_sim.house.generator, --generated N seeds (seeds as
  `wmnav-plan episodes --generate N --seed S` draws them), 4-12 rooms drawn per seed, so the
  goal is mostly out of sight of the start and room-type priors matter. House files are
  written to OUT/datasets/generated/houses/.
--limit N evaluates the first N episodes of each set (the dataset is built from just enough
houses; a larger limit later extends it with the same first episodes).

Every (set, agent[, hallucination rate]) cell is an eval directory OUT/runs/<set>/<cell>/
(config.toml, episodes.jsonl streamed one line per finished episode, results.json), run by
the eval machinery (experiment.eval_runner: same seeds, same rows as `wmnav-plan eval`), all
cells' episodes in one pool of --workers processes; `wmnav-plan report` reads any of them.
A killed run keeps its rows; rerun the same command with --resume to finish it. Each cell
records the code that ran it (code.json: commit, dirty, a hash of the uncommitted diff);
--resume from other code (another commit or another diff) is refused unless --mixed-code, so
one table's rows come from one version (a cell's config.toml compares only the settings).

Writes to OUT: results.json (per set and agent: SR, SPL, soft SPL with 95% intervals, failure
causes, steps, VLM calls, collisions, oscillation, false-positive stops; the settings, the
detector and the commit), ablations.md (a table per set beside the paper's Table 2),
ablations.png (SR / SPL per agent per set) and, with --noise-sweep, noise.json + noise.png
(SR per preset against the offline VLM's hallucination rate 0, 0.1, 0.2, 0.3 - or
--noise-rates, for the presets of --sweep-agents:
OfflineVLMConfig.false_detection_prob, per judgement of a view without the goal).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "procthor" / "houses"
"""The shared ProcTHOR houses (beside the checkout, as bench/agents.py finds them)."""

PRESET_KEYS = ("a", "b", "c", "d", "e", "f", "g")
"""WMNav presets (policy.presets.WMNAV_PRESETS) benchmarked, in table order."""
BASELINE_KEYS = ("frontier", "random", "vlmnav")
AGENT_KEYS = PRESET_KEYS + BASELINE_KEYS
SETS = ("procthor", "generated")
NOISE_RATES = (0.0, 0.1, 0.2, 0.3)
"""Hallucination rates of the noise sweep (0 = the main run's cells)."""
GENERATED_ROOMS = (4, 12)
"""Room counts of the generated houses (inclusive range, drawn per seed by the generator)."""

log = logging.getLogger("ablations")


class BenchError(ValueError):
    """Bad input; main prints it as one line and exits 2."""


def agent_of(key: str) -> tuple[str, str]:
    """(agent, preset) of an agent key: a preset letter is WMNav with that preset."""
    if key in PRESET_KEYS:
        return "wmnav", key
    if key in BASELINE_KEYS:
        return key, "f"
    raise BenchError(f"unknown agent {key!r}; known: {', '.join(AGENT_KEYS)}")


def cell_name(key: str, rate: float = 0.0) -> str:
    """Directory name of a cell: the agent key, with "@h<rate>" for a hallucination rate."""
    return key if not rate else f"{key}@h{rate:g}"


# -- datasets ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class DatasetSpec:
    """How a set's dataset is built (stored beside it; a different spec is a different set)."""

    name: str
    """"procthor" or "generated"."""
    seed: int = 0
    """Seed of the episode sampling (and of the generated houses' seeds)."""
    generated: int = 60
    """generated: number of house seeds."""
    min_rooms: int = GENERATED_ROOMS[0]
    """generated: fewest rooms."""
    max_rooms: int = GENERATED_ROOMS[1]
    """generated: most rooms."""


def procthor_sources() -> list[tuple[str, Any]]:
    """(name, source) of the ProcTHOR houses in name order: the shared directory's files,
    else the houses shipped with wmnav_sim ("procthor:<name>" references)."""
    if SHARED.is_dir():
        return [(f.stem, f) for f in sorted(SHARED.glob("*.json"))]
    try:
        from wmnav_sim.house.shipped import expand_ref
    except ModuleNotFoundError:
        raise BenchError(f"no ProcTHOR houses: {SHARED} is absent and this wmnav_sim ships none") from None
    return [(ref.split(":", 1)[1], ref) for ref in expand_ref("procthor:")]


def _procthor_house(source: Any, dataset_path: Path):
    from wmnav_sim.episodes.scenes import file_scene_id
    from wmnav_sim.house.io import load_house

    sid = source if isinstance(source, str) else file_scene_id(source, dataset_path)
    return sid, load_house(source)


def _generated_house(seed: int, spec: DatasetSpec, dataset_path: Path):
    from wmnav_sim.episodes.scenes import file_scene_id
    from wmnav_sim.house.generator import GeneratorConfig, generate_house
    from wmnav_sim.house.io import save_house

    house = generate_house(seed, GeneratorConfig(min_rooms=spec.min_rooms, max_rooms=spec.max_rooms))
    path = dataset_path.parent / "houses" / f"{house.id}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    save_house(house, path)
    return file_scene_id(path, dataset_path), house


def house_stream(spec: DatasetSpec, dataset_path: Path):
    """(scene_id, House) of the set's houses in order, loaded (or generated and saved) lazily;
    a house that cannot be built is logged and skipped."""
    from wmnav_sim.house.model import HouseError

    if spec.name == "procthor":
        items = [(name, lambda s=src: _procthor_house(s, dataset_path)) for name, src in procthor_sources()]
    elif spec.name == "generated":
        from wmnav_sim.episodes.cli import house_seeds

        items = [(f"seed {s}", lambda s=s: _generated_house(s, spec, dataset_path))
                 for s in house_seeds(spec.seed, spec.generated)]
    else:
        raise BenchError(f"unknown set {spec.name!r}; known: {', '.join(SETS)}")
    for what, make in items:
        try:
            yield make()
        except (HouseError, ValueError, OSError) as e:
            log.warning("%s: skipping %s: %s", spec.name, what, e)


def build_dataset(spec: DatasetSpec, dataset_path: Path, limit: int = 0):
    """Write the set's episodes (one per house) to `dataset_path` and return the Dataset:
    from every house for limit 0, else from the first houses that give `limit` episodes.
    Episodes are sampled per house with the house's own generator and numbered in house
    order, so a prefix of the houses gives a prefix of the same episodes, ids included."""
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
    from wmnav_sim.episodes.habitat_format import save_dataset

    dataset_path.parent.mkdir(parents=True, exist_ok=True)
    config = EpisodeConfig(per_house=1, seed=spec.seed)
    houses, productive = [], 0
    for item in house_stream(spec, dataset_path):
        houses.append(item)
        if limit:  # which houses give an episode (a house can be skipped), to stop at `limit`
            productive += bool(generate_episodes([item], config).episodes)
            if productive >= limit:
                break
    ds = generate_episodes(houses, config)
    if not ds.episodes:
        raise BenchError(f"set {spec.name}: no episodes from {len(houses)} houses")
    for sid, why in ds.skipped.items():
        log.info("%s: no episode in %s: %s", spec.name, sid, why)
    ds.meta["ablations_set"] = asdict(spec)
    ds.meta["rooms"] = {sid: len(h.rooms) for sid, h in houses}
    save_dataset(ds, dataset_path)
    return ds


def dataset_path(out: Path, name: str) -> Path:
    return out / "datasets" / name / "episodes.json.gz"


def ensure_dataset(spec: DatasetSpec, out: Path, limit: int) -> Path:
    """The set's dataset file in OUT: reused when it was built from the same spec and holds
    enough episodes for `limit`, else (re)built. Raises BenchError when OUT holds a dataset
    of another spec (choose another --out)."""
    from wmnav_sim.episodes.habitat_format import load_dataset

    path = dataset_path(out, spec.name)
    if path.exists():
        old = load_dataset(path)
        if old.meta.get("ablations_set") != asdict(spec):
            raise BenchError(f"{path} was built with {old.meta.get('ablations_set')}, not {asdict(spec)}; "
                             f"choose another --out")
        complete = len(old.meta.get("rooms", {})) >= _house_count(spec)
        if complete or (limit and len(old.episodes) >= limit):
            return path
    build_dataset(spec, path, limit)
    return path


def _house_count(spec: DatasetSpec) -> int:
    return len(procthor_sources()) if spec.name == "procthor" else spec.generated


# -- running ----------------------------------------------------------------------------------

@dataclass
class Cell:
    set: str
    key: str
    rate: float
    config: Any
    """Its experiment.config.ExperimentConfig."""
    out: Path
    info: dict[str, Any]
    """load_jobs' facts about the dataset."""
    store: Any = None
    rows: dict[str, dict] | None = None
    wanted: int = 0

    @property
    def name(self) -> str:
        return cell_name(self.key, self.rate)

    @property
    def tag(self) -> str:
        return f"{self.set}/{self.name}"


def resolve(args: argparse.Namespace) -> dict[str, Any]:
    """Checked settings of the arguments; raises BenchError."""
    from wmnav_sim.config import SIM_PRESETS as SIM_CONFIGS
    from wmnav_plan.policy.presets import DETECTORS

    agents = [a for a in str(args.agents).split(",") if a]
    sets = [s for s in str(args.sets).split(",") if s]
    for a in agents:
        agent_of(a)
    bad = [s for s in sets if s not in SETS]
    try:
        width, height = (int(v) for v in str(args.size).lower().split("x"))
    except ValueError:
        raise BenchError(f"--size must be WxH, e.g. 320x240, got {args.size!r}") from None
    checks = [
        (agents, "--agents is empty"),
        (sets and not bad, f"unknown set {', '.join(bad) or '(none)'}; known: {', '.join(SETS)}"),
        (args.detector in DETECTORS, f"unknown detector {args.detector!r}; known: {', '.join(DETECTORS)}"),
        (args.sim in SIM_CONFIGS, f"unknown sim preset {args.sim!r}; known: {', '.join(SIM_CONFIGS)}"),
        (16 <= width <= 4096 and 16 <= height <= 4096, f"bad camera size {width}x{height}"),
        (args.steps >= 1, f"--steps must be >= 1, got {args.steps}"),
        (args.limit >= 0, f"--limit must be >= 0, got {args.limit}"),
        (args.workers >= 1, f"--workers must be >= 1, got {args.workers}"),
        (args.generated >= 1, f"--generated must be >= 1, got {args.generated}"),
    ]
    for ok, msg in checks:
        if not ok:
            raise BenchError(msg)
    rates = _rates(args.noise_rates)
    chosen = [a for a in args.sweep_agents.split(",") if a] if args.sweep_agents else \
        [a for a in agents if a in PRESET_KEYS]
    bad = [a for a in chosen if a not in PRESET_KEYS or a not in agents]
    if args.noise_sweep and bad:
        raise BenchError(f"--sweep-agents must be WMNav presets (a-g) in --agents, got {', '.join(bad)}")
    sweep = [a for a in agents if a in PRESET_KEYS and a in chosen] if args.noise_sweep else []
    if args.noise_sweep and not sweep:
        raise BenchError("--noise-sweep needs a WMNav preset (a-g) in --agents")
    return {"agents": list(dict.fromkeys(agents)), "sets": list(dict.fromkeys(sets)), "width": width,
            "height": height, "sweep": sweep, "noise_rates": [0.0] + rates if sweep else [0.0]}


def _rates(text: str) -> list[float]:
    """--noise-rates: a comma list of hallucination rates in (0, 1], sorted, no repeats."""
    try:
        rates = sorted({float(t) for t in text.split(",") if t.strip()})
    except ValueError:
        raise BenchError(f"--noise-rates must be a comma list of numbers, got {text!r}") from None
    if not rates or not all(0.0 < r <= 1.0 for r in rates):
        raise BenchError(f"--noise-rates must be rates in (0, 1], got {text!r}")
    return rates


def make_cells(args: argparse.Namespace, s: dict[str, Any]) -> tuple[list[Cell], dict[str, list]]:
    """Every cell of the run (main cells first, then the sweep's), and each set's jobs."""
    from wmnav_plan.cli.eval_cmd import load_jobs
    from wmnav_plan.experiment.config import ExperimentConfig, override

    cells, jobs = [], {}
    for name in s["sets"]:
        spec = DatasetSpec(name, seed=args.seed, generated=args.generated)
        path = ensure_dataset(spec, args.out, args.limit)
        base = override(ExperimentConfig(), episodes=str(path.resolve()), sim=args.sim, width=s["width"],
                        height=s["height"], max_steps=args.steps, limit=args.limit, detector=args.detector,
                        executor=args.executor)
        jobs[name], info = load_jobs(base)
        info["selected_scenes"] = [j.episode.scene_id for j in jobs[name]]
        for rate in s["noise_rates"]:
            for key in (s["agents"] if not rate else s["sweep"]):
                agent, preset = agent_of(key)
                cfg = override(base, agent=agent, preset=preset, hallucination=rate)
                cells.append(Cell(name, key, rate, cfg, args.out / "runs" / name / cell_name(key, rate), info))
    return cells, jobs


CODE = "code.json"
"""Per cell: the commit (and dirty flag) of the checkout whose code ran its rows."""


def check_code(out: Path, code: dict[str, Any], has_rows: bool, mixed_ok: bool) -> None:
    """Refuse (BenchError) to add rows to a cell run by other code (see module doc); write
    the cell's code.json when it has none."""
    path = out / CODE
    old = None
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise BenchError(f"{path}: unreadable ({e})") from None
    if has_rows and not mixed_ok:
        if old is None:
            raise BenchError(f"{out} holds rows but no {CODE}: which code ran them is unknown; resume with "
                             f"--mixed-code to add rows anyway, or choose another --out")
        if not _same_code(old, code):
            def name(c):
                if "mixed" in c:
                    return "of several versions (--mixed-code)"
                return f"{str(c.get('commit'))[:12]}{' (dirty)' if c.get('dirty') else ''}"
            raise BenchError(f"{out} holds rows of code {name(old)}, this checkout is {name(code)}: resume from "
                             f"that code, or pass --mixed-code to mix them")
    if has_rows and old is not None and not _same_code(old, code):  # mixed, as asked
        write_json_atomic(path, {"commit": None, "dirty": None, "diff_sha1": None,
                                 "mixed": old.get("mixed", [old]) + [code]})
    elif old is None or not has_rows:
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, code)


def _same_code(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return "mixed" not in a and all(a.get(k) == b.get(k) for k in ("commit", "dirty", "diff_sha1"))


def write_json_atomic(path: Path, obj: Any) -> None:
    from wmnav_plan.experiment.eval_store import write_atomic

    write_atomic(path, json.dumps(obj, indent=1) + "\n")


def open_cells(cells: list[Cell], jobs: dict[str, list], resume: bool, code: dict[str, Any] | None = None,
               mixed_ok: bool = False) -> list:
    """Open each cell's eval directory (its finished rows kept when resuming; `check_code`
    with `code`, the checkout's commit) and return the jobs still to run, episode by
    episode across the cells (a killed run has every cell about equally far)."""
    from wmnav_plan.cli.eval_cmd import config_diff, config_toml
    from wmnav_plan.experiment.eval_runner import EpisodeJob
    from wmnav_plan.experiment.eval_store import EvalStore, StoreError

    todo: list[tuple[int, int, Any]] = []
    for ci, c in enumerate(cells):
        c.store = EvalStore(c.out)
        rows_file = c.store.episodes_path
        if code is not None and resume:  # before the store rewrites anything in the cell
            check_code(c.out, code, rows_file.exists() and rows_file.stat().st_size > 0, mixed_ok)
        try:
            done = c.store.open(config_toml(c.config), resume, lambda old, cfg=c.config: config_diff(cfg, old))
        except StoreError as e:
            raise BenchError(str(e)) from None
        if code is not None and not resume:
            check_code(c.out, code, False, mixed_ok)
        ids = {j.episode.episode_id for j in jobs[c.set]}
        c.rows = {r["episode_id"]: r for r in done if r["episode_id"] in ids}
        c.wanted = len(ids)
        for k, j in enumerate(jobs[c.set]):
            if j.episode.episode_id not in c.rows:
                todo.append((0 if not c.rate else 1, k, EpisodeJob(c.config, j.episode, j.house, tag=c.tag)))
    todo.sort(key=lambda t: (t[0], t[1]))
    return [t[2] for t in todo]


def run_jobs(todo: list, workers: int, cells: list[Cell]) -> int:
    """Run the jobs (eval_runner's backends), storing each row in its cell as it arrives;
    0, or 130 after Ctrl-C, 1 after a worker crash (finished rows kept either way)."""
    from wmnav_plan.experiment import eval_runner

    by_tag = {c.tag: c for c in cells}
    previous = signal.signal(signal.SIGINT, eval_runner.sigint_handler)
    t0 = time.perf_counter()
    status = 0
    try:
        rows = eval_runner.run_local(todo, workers) if workers > 1 else eval_runner.run_serial(todo)
        for i, row in enumerate(rows):
            c = by_tag[row.pop("job")]
            c.store.append(row)
            c.rows[row["episode_id"]] = row
            eta = (time.perf_counter() - t0) / (i + 1) * (len(todo) - i - 1)
            what = "ok " if row["success"] else f"no ({row['failure_cause']})"
            print(f"[{i + 1}/{len(todo)}] {c.tag:22s} ep {row['episode_id']:>3s} {row['object_category']:10s} "
                  f"{what} SPL {row['spl']:.2f} {row['steps']:2d} steps {row['wall_s']:5.1f} s | eta {eta:.0f} s",
                  flush=True)
    except KeyboardInterrupt:
        print("interrupted; finished episodes kept (rerun with --resume)", file=sys.stderr)
        status = 130
    except (eval_runner.WorkerCrashed, RuntimeError) as e:
        print(f"{e}; finished episodes kept (rerun with --resume)", file=sys.stderr)
        status = 1
    finally:
        signal.signal(signal.SIGINT, previous)
        for c in cells:
            c.store.close()
    return status


# -- results ----------------------------------------------------------------------------------

SUMMARY_KEYS = ("n_episodes", "success", "spl", "soft_spl", "success_lenient", "spl_lenient", "distance_to_goal",
                "failure_causes", "false_positive_stops", "oscillation", "steps", "path_length", "vlm",
                "collisions", "errors", "per_category")
"""The parts of eval.aggregate kept per agent in results.json."""


def summarise(rows: list[dict]) -> dict[str, Any]:
    from wmnav_plan.eval.aggregate import aggregate

    agg = aggregate(rows)
    out = {k: agg[k] for k in SUMMARY_KEYS}
    out["episode_wall_median_s"] = agg["timing"]["episode_wall_median_s"]
    return out


def git_commit() -> dict[str, Any]:
    """The checkout's commit, whether its tracked files differ from it, and a hash of that
    difference (so that a dirty checkout is still told apart from another)."""
    try:
        def git(*a: str) -> str:
            return subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True, text=True, check=True,
                                  timeout=30).stdout

        sha = git("rev-parse", "HEAD").strip()
        dirty = git("status", "--porcelain", "--untracked-files=no").strip()
        diff = hashlib.sha1(git("diff", "HEAD").encode()).hexdigest() if dirty else None
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None, "diff_sha1": None}
    return {"commit": sha, "dirty": bool(dirty), "diff_sha1": diff}


def build_results(cells: list[Cell], settings: dict[str, Any]) -> dict[str, Any]:
    """results.json: per set the dataset and per agent its summary; the sweep per set and
    preset (rate -> SR); the settings; whether every cell is complete."""
    from wmnav_plan.eval.aggregate import RULES
    from wmnav_plan.experiment.run_outputs import versions
    from wmnav_plan.policy.presets import PAPER_TABLE2

    sets: dict[str, Any] = {}
    noise: dict[str, Any] = {}
    for c in cells:
        rows = list(c.rows.values())
        s = sets.setdefault(c.set, {"dataset": _dataset_facts(c), "agents": {}})
        if not c.rate:
            s["agents"][c.key] = {"agent": c.config.agent.name, "preset": c.config.agent.preset if c.key in PRESET_KEYS else None,
                                  "complete": len(rows) == c.wanted, **(summarise(rows) if rows else {"n_episodes": 0})}
        if c.key in settings["sweep"] and rows:
            noise.setdefault(c.set, {}).setdefault(c.key, {})[f"{c.rate:g}"] = summarise_noise(rows, c.wanted)
    return {
        "complete": all(len(c.rows) == c.wanted for c in cells),
        "settings": settings, **git_commit(), "versions": versions(),
        "sets": sets, "noise": noise,
        "paper_table2": {k: {"success": v[0] / 100, "spl": v[1] / 100} for k, v in PAPER_TABLE2.items()},
        "rules": dict(RULES),
        "intervals": "95%: Wilson score for rates, Student t for means (clipped to the metric's range)",
    }


def summarise_noise(rows: list[dict], wanted: int) -> dict[str, Any]:
    from wmnav_plan.eval.aggregate import aggregate

    agg = aggregate(rows)
    return {"n_episodes": agg["n_episodes"], "complete": len(rows) == wanted, "success": agg["success"],
            "spl": agg["spl"], "false_positive_stops": agg["false_positive_stops"]}


def _dataset_facts(c: Cell) -> dict[str, Any]:
    meta = c.info["meta"]
    rooms = meta.get("rooms", {})
    used = Counter(rooms[sid] for sid in c.info["selected_scenes"] if sid in rooms)
    return {"path": c.info["path"], "episodes_in_file": c.info["episodes_in_file"], "selected": c.info["selected"],
            "scenes": c.info["scenes"], "spec": meta.get("ablations_set"),
            "rooms_per_house": {str(k): v for k, v in sorted(Counter(rooms.values()).items())},
            "rooms_per_house_evaluated": {str(k): v for k, v in sorted(used.items())}}


def _fmt(m: dict | None, digits: int = 2) -> str:
    if not m or m.get("mean") is None:
        return "-"
    s = f"{m['mean']:.{digits}f}"
    if m.get("ci95"):
        s += f" [{m['ci95'][0]:.{digits}f}, {m['ci95'][1]:.{digits}f}]"
    return s


ORDERINGS = (("f", ">", "e"), ("e", ">", "d"), ("b", ">", "a"), ("c", "<", "b"))
"""The paper's Table 2 orderings of SR checked as point estimates (issue 10's targets)."""


def markdown(results: dict[str, Any]) -> str:
    """ablations.md: per set a table (ours beside the paper's Table 2 columns), the paper's
    orderings as point estimates, and the noise sweep when present."""
    st = results["settings"]
    paper = results["paper_table2"]
    lines = ["# WMNav ablations", "",
             f"Detector `{st['detector']}` for every agent; "
             f"{st['steps']} steps, {st['width']}x{st['height']}, sim `{st['sim']}`, executor `{st['executor']}`, "
             f"offline VLM. Commit `{results.get('commit')}`{' (dirty)' if results.get('dirty') else ''}. "
             "SR: Habitat's rule; 95% intervals (Wilson for rates, Student t for means). Paper: WMNav Table 2, "
             "HM3D v0.2 (Gemini), for the shape of the table, not a like-for-like comparison.", ""]
    for name, s in results["sets"].items():
        d = s["dataset"]
        lines += [f"## {name}: {d['selected']} episodes in {d['scenes']} houses"
                  f" (rooms per house: {', '.join(f'{k}: {v}' for k, v in d['rooms_per_house_evaluated'].items())})",
                  "", "| agent | n | SR | SPL | soft SPL | paper SR | paper SPL | false-pos. stops | oscillation "
                  "| steps | VLM calls/ep | collisions | failure causes |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
        for key, a in s["agents"].items():
            if not a.get("n_episodes"):
                lines.append(f"| {key} | 0 |" + " - |" * 10 + " |")
                continue
            p = paper.get(key)
            osc, fp = a["oscillation"], a["false_positive_stops"]
            causes = ", ".join(f"{c} {v['count']}" for c, v in a["failure_causes"].items())
            cols = [f"{key}{'' if a['complete'] else ' (partial)'}", str(a["n_episodes"]), _fmt(a["success"]),
                    _fmt(a["spl"]), _fmt(a["soft_spl"]), f"{p['success']:.3f}" if p else "-",
                    f"{p['spl']:.3f}" if p else "-", f"{fp['count']} ({_fmt(fp)})",
                    f"{_fmt(osc['share'])} ({osc['turn_backs']}/{osc['moves']})", _fmt(a["steps"], 1),
                    _fmt(a["vlm"]["calls_per_episode"], 1), str(a["collisions"]["total"]), causes]
            lines.append("| " + " | ".join(cols) + " |")
        checks = []
        for x, op, y in ORDERINGS:
            ax, ay = s["agents"].get(x), s["agents"].get(y)
            if ax and ay and ax.get("n_episodes") and ay.get("n_episodes"):
                vx, vy = ax["success"]["mean"], ay["success"]["mean"]
                ok = vx > vy if op == ">" else vx < vy
                checks.append(f"{x} {op} {y}: {'holds' if ok else 'does not hold'} ({vx:.2f} vs {vy:.2f})")
        if checks:
            lines += ["", "Paper's orderings (SR, point estimates): " + "; ".join(checks) + "."]
        lines.append("")
    if results["noise"]:
        rates = [f"{r:g}" for r in st["noise_rates"]]
        lines += ["## Hallucination sweep (SR)", "",
                  "Offline VLM false-detection rate per judgement of a view without the goal.", ""]
        for name, per in results["noise"].items():
            lines += [f"### {name}", "", "| preset | " + " | ".join(f"rate {r}" for r in rates) + " |",
                      "|---|" + "---:|" * len(rates)]
            for key, by_rate in per.items():
                lines.append(f"| {key} | " + " | ".join(_fmt(by_rate[r]["success"]) if r in by_rate else "-"
                                                      for r in rates) + " |")
            lines.append("")
    return "\n".join(lines)


def _errorbar(m: dict) -> tuple[float, float, float]:
    v = m.get("mean") if m else None
    if v is None:
        return math.nan, 0.0, 0.0
    lo, hi = m.get("ci95") or (v, v)
    return v, max(0.0, v - lo), max(0.0, hi - v)  # an interval's rounding can put its end a hair inside the mean


def plot_ablations(results: dict[str, Any], path: Path) -> None:
    """ablations.png: SR and SPL (95% intervals) per agent, one panel per set."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    sets = list(results["sets"].items())
    fig, axes = plt.subplots(len(sets), 1, figsize=(10, 3.6 * len(sets)), squeeze=False)
    for ax, (name, s) in zip(axes[:, 0], sets):
        keys = [k for k, a in s["agents"].items() if a.get("n_episodes")]
        x = np.arange(len(keys))
        for off, metric, colour in ((-0.2, "success", "tab:blue"), (0.2, "spl", "tab:orange")):
            vals = [_errorbar(s["agents"][k][metric]) for k in keys]
            ax.bar(x + off, [v[0] for v in vals], 0.4, yerr=np.array([[v[1] for v in vals], [v[2] for v in vals]]),
                   capsize=3, color=colour, label="SR" if metric == "success" else "SPL")
        for k, key in enumerate(keys):
            p = results["paper_table2"].get(key)
            if p:
                ax.plot([k - 0.4, 0.0 + k], [p["success"]] * 2, color="navy", lw=1.5, ls=":")
                ax.plot([k, k + 0.4], [p["spl"]] * 2, color="saddlebrown", lw=1.5, ls=":")
        n = max((s["agents"][k]["n_episodes"] for k in keys), default=0)
        ax.set_xticks(x, keys)
        ax.set_ylim(0, 1)
        ax.set_ylabel("rate")
        ax.set_title(f"{name} ({n} episodes; dotted: paper's Table 2)")
        ax.legend(loc="upper right")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"detector {results['settings']['detector']}, {results['settings']['steps']} steps")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_noise(results: dict[str, Any], path: Path) -> None:
    """noise.png: SR (95% intervals) per preset against the hallucination rate, one panel per set."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(results["noise"].items())
    fig, axes = plt.subplots(1, len(sets), figsize=(5.5 * len(sets), 4), squeeze=False)
    for ax, (name, per) in zip(axes[0], sets):
        for k, (key, by_rate) in enumerate(per.items()):
            rates = sorted(by_rate, key=float)
            vals = [_errorbar(by_rate[r]["success"]) for r in rates]
            dodge = 0.004 * (k - (len(per) - 1) / 2)  # presets side by side, so the intervals stay readable
            ax.errorbar([float(r) + dodge for r in rates], [v[0] for v in vals],
                        yerr=[[v[1] for v in vals], [v[2] for v in vals]], marker="o", capsize=3, label=key)
        ax.set_xlabel("hallucination rate (false detections per judgement)")
        ax.set_ylabel("SR")
        ax.set_ylim(0, 1)
        ax.set_title(name)
        ax.grid(alpha=0.3)
        ax.legend(title="preset")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(results: dict[str, Any], out: Path) -> list[Path]:
    from wmnav_plan.experiment.eval_store import _clean, write_atomic

    paths = [out / "results.json", out / "ablations.md", out / "ablations.png"]
    write_atomic(paths[0], json.dumps(_clean(results), indent=1, allow_nan=False) + "\n")
    write_atomic(paths[1], markdown(results) + "\n")
    plot_ablations(results, paths[2])
    if results["noise"]:
        paths += [out / "noise.json", out / "noise.png"]
        write_atomic(paths[3], json.dumps(_clean({"settings": results["settings"], "commit": results.get("commit"),
                                                  "noise": results["noise"]}), indent=1, allow_nan=False) + "\n")
        plot_noise(results, paths[4])
    return paths


def print_summary(results: dict[str, Any]) -> None:
    for name, s in results["sets"].items():
        print(f"\n{name}: agent  n    SR    SPL   sSPL  FPstop  osc   steps  VLM/ep  coll")
        for key, a in s["agents"].items():
            if not a.get("n_episodes"):
                continue
            osc = a["oscillation"]["share"]["mean"]
            print(f"  {key:9s} {a['n_episodes']:4d} {a['success']['mean']:.3f} {a['spl']['mean']:.3f} "
                  f"{a['soft_spl']['mean']:.3f} {a['false_positive_stops']['mean']:.3f} "
                  f"{'-' if osc is None else f'{osc:.3f}':>5s} {a['steps']['mean']:6.1f} "
                  f"{a['vlm']['calls_per_episode']['mean']:7.1f} {a['collisions']['total']:5d}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--agents", default=",".join(AGENT_KEYS), help=f"comma list from {','.join(AGENT_KEYS)} (default all)")
    ap.add_argument("--sets", default=",".join(SETS), help=f"comma list from {','.join(SETS)} (default both)")
    ap.add_argument("--limit", type=int, default=0, help="episodes per set, first N (default 0 = all)")
    ap.add_argument("--generated", type=int, default=60, help="generated houses (seeds) in that set (default 60)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the datasets (default 0)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--size", default="320x240", help="camera WxH (default 320x240)")
    ap.add_argument("--steps", type=int, default=40, help="decision steps per episode (default 40)")
    ap.add_argument("--detector", default="vlm", help="goal detector of every agent: vlm (default) or semantic")
    ap.add_argument("--sim", default="realistic", help="simulator preset (default realistic)")
    ap.add_argument("--executor", default="optimising", help="optimising (default) or naive")
    ap.add_argument("--noise-sweep", action="store_true",
                    help="also run the presets at the hallucination rates of --noise-rates")
    ap.add_argument("--noise-rates", default=",".join(f"{r:g}" for r in NOISE_RATES[1:]),
                    help=f"comma list of the sweep's rates (default {','.join(f'{r:g}' for r in NOISE_RATES[1:])})")
    ap.add_argument("--sweep-agents", default="",
                    help="comma list of the presets swept (default: every preset in --agents)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out, skipping finished episodes")
    ap.add_argument("--mixed-code", action="store_true",
                    help="with --resume: add rows to cells that other code (another commit or diff) ran")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from wmnav_plan.cli.eval_cmd import EvalError
    from wmnav_sim.episodes.model import EpisodeError
    from wmnav_sim.house.model import HouseError

    t0 = time.perf_counter()
    try:
        s = resolve(args)
        cells, jobs = make_cells(args, s)
        todo = open_cells(cells, jobs, args.resume, git_commit(), args.mixed_code)
    except (BenchError, EvalError, HouseError, EpisodeError) as e:
        print(f"ablations: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    settings = {"agents": s["agents"], "sets": s["sets"], "detector": args.detector,
                "sim": args.sim, "executor": args.executor,
                "width": s["width"], "height": s["height"], "steps": args.steps, "limit": args.limit,
                "generated_houses": args.generated, "generated_rooms": list(GENERATED_ROOMS), "seed": args.seed,
                "vlm": "offline", "sweep": s["sweep"], "noise_rates": s["noise_rates"],
                "noise_model": "OfflineVLMConfig.false_detection_prob (seeded per episode)",
                "workers": args.workers, "episodes_per_house": 1}
    print(f"{len(cells)} cells, {sum(c.wanted for c in cells)} episodes ({len(todo)} to run) on "
          f"{args.workers} worker{'s' if args.workers > 1 else ''} -> {args.out}", flush=True)
    status = run_jobs(todo, args.workers, cells) if todo else 0
    from wmnav_plan.cli.eval_cmd import build_results as cell_results

    for c in cells:
        c.store.close()
        if c.rows:
            c.store.write_results(cell_results(c.config, c.info, list(c.rows.values()), len(c.rows) == c.wanted))
    results = build_results(cells, settings)
    results["wall_s"] = time.perf_counter() - t0
    paths = write_outputs(results, args.out)
    print_summary(results)
    print(f"\nwrote {', '.join(str(p) for p in paths)} ({time.perf_counter() - t0:.0f} s)")
    return status


if __name__ == "__main__":
    sys.exit(main())
