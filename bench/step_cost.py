"""Where a decision step's wall time goes, stage by stage.

Usage:
    python bench/step_cost.py [--steps 10] [--sizes 320x240,640x480] [--houses gen0,h0000]
                              [--code LABEL=DIR ...] [--readme] [--profile] [--out FILE]

Each scenario (house x camera size) runs `wmnav-plan run`-like episodes (WMNav preset f,
offline VLM, optimising executor, realistic sim, the run recorder writing its pictures and
video to a temporary directory) until --steps decision steps are timed - the house's episode
of seed 0, then those of seeds 1, 2, ... if it ended sooner (a two-step episode gave a
"median" of its cold first step and one other) - in a subprocess of its own and one
simulator, with the stack's functions wrapped by timers. The process's first step, which
pays for the renderer's start-up, is also shown alone, and the median without it. Per
decision step it records the wall time of agent.step plus the recorder, the time inside
every stage (inclusive: the render inside a look-ahead capture counts in both) and the
number of renders. The stages:

    observe, panorama (the 6-view capture), render (Camera.render), gl (pybullet's
    getCameraImage inside it), depth_to_points (perception.depth.unproject), integrate
    (OccupancyMap.integrate), navigability, cvm (areas/update/read/best direction/reset),
    mosaic_markers (panorama and semantic mosaics, marker drawing), vlm (VLMClient.ask),
    proposer, execute, grid (planning grid from the map), ompl, trajopt, mpc (MPC ticks),
    physics (SimEnv.step), step_simulation (pybullet's stepSimulation inside it), ekf,
    lookahead (the executor's forward captures while driving), recording (RunRecorder.on_step)

"non_vlm" is a step's wall time less its VLM time. Stages that a code tree does not have are
skipped, so one script measures older and newer code alike: `--code before=/path/to/checkout`
(repeatable; default: this checkout as "current") runs every scenario against each tree with
its src/, sim/ and prompts/ first on the path. `--readme` also times the README's first
command (`wmnav-plan run --out DIR`) end to end. `--profile` saves a cProfile (top functions
by cumulative and own time) of the first scenario of the first tree beside the JSON.
Figures are medians over the steps of one run; the machine's load moves them.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_HOUSES = ROOT.parent / "shared" / "procthor" / "houses"

# (module, attribute path, stage)
HOOKS: list[tuple[str, str, str]] = [
    ("wmnav_plan.policy.stack", "NavStack.observe", "observe"),
    ("wmnav_plan.policy.stack", "NavStack.execute", "execute"),
    ("wmnav_sim.env", "SimEnv.capture_panorama", "panorama"),
    ("wmnav_sim.env", "SimEnv.capture", "capture"),
    ("wmnav_sim.env", "SimEnv.step", "physics"),
    ("wmnav_sim.world.camera", "Camera.render", "render"),
    ("pybullet", "getCameraImage", "gl"),
    ("pybullet", "stepSimulation", "step_simulation"),  # a leaf: see StageTimer.wrap_leaf
    ("wmnav_plan.perception.depth", "unproject", "depth_to_points"),
    ("wmnav_plan.perception.occupancy", "OccupancyMap.integrate", "integrate"),
    ("wmnav_plan.perception.navigability", "compute_navigability", "navigability"),
    ("wmnav_plan.world_model.cvm", "CuriosityValueMap.areas", "cvm"),
    ("wmnav_plan.world_model.cvm", "CuriosityValueMap.update", "cvm"),
    ("wmnav_plan.world_model.cvm", "CuriosityValueMap.read", "cvm"),
    ("wmnav_plan.world_model.cvm", "CuriosityValueMap.best_direction", "cvm"),
    ("wmnav_plan.world_model.cvm", "CuriosityValueMap.reset_disc", "cvm"),
    ("wmnav_plan.viz.mosaic", "panorama_mosaic", "mosaic_markers"),
    ("wmnav_plan.viz.mosaic", "semantic_mosaic", "mosaic_markers"),
    ("wmnav_plan.policy.wmnav", "draw_markers", "mosaic_markers"),  # imported by name there
    ("wmnav_plan.policy.detect", "draw_markers", "mosaic_markers"),
    ("wmnav_plan.vlm.client", "VLMClient.ask", "vlm"),
    ("wmnav_plan.policy.proposer", "ActionProposer.propose_exploration", "proposer"),
    ("wmnav_plan.policy.proposer", "ActionProposer.propose_goal", "proposer"),
    ("wmnav_plan.control.executor", "OptimisingExecutor.grid", "grid"),
    ("wmnav_plan.control.executor", "OptimisingExecutor._look", "lookahead"),
    ("wmnav_plan.planning.ompl_planner", "OMPLPlanner.plan", "ompl"),
    ("wmnav_plan.planning.trajopt", "TrajectoryOptimizer.solve", "trajopt"),
    ("wmnav_plan.control.mpc", "MPCController.step", "mpc"),
    ("wmnav_plan.estimation.ekf", "PoseEKF.step", "ekf"),
    ("wmnav_plan.experiment.run_outputs", "RunRecorder.on_step", "recording"),
]
MAX_EPISODES = 20
"""A scenario gives up collecting steps after this many episodes."""
LEAF_STAGES = frozenset({"step_simulation"})
"""Stages timed by StageTimer.wrap_leaf."""
STAGES = list(dict.fromkeys(h[2] for h in HOOKS))


# ---------------------------------------------------------------------------------- worker
class StageTimer:
    """Inclusive time and call count per stage, and exclusive time per call path."""

    def __init__(self) -> None:
        self._local = threading.local()
        self.reset()

    @property
    def frames(self) -> list[list]:
        """This thread's stack of open stages, [stage, t0, child_s] each. Per thread: the
        recorder draws its pictures in a background thread while the robot goes on, and one
        shared stack nested the main thread's renders inside the recorder's mosaics. A
        background thread's call paths start with "[thread]/"; its stages still count in
        the step's inclusive times (they overlap the main thread's)."""
        frames = getattr(self._local, "frames", None)
        if frames is None:
            frames = self._local.frames = []
            if threading.current_thread() is not threading.main_thread():
                frames.append(["[thread]", time.perf_counter(), 0.0])
        return frames

    def reset(self) -> None:
        self.incl: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.excl: dict[str, float] = defaultdict(float)

    def wrap(self, stage: str, fn):
        timer = self

        @functools.wraps(fn)
        def timed(*a, **k):
            outer = [f[0] for f in timer.frames]
            frame = [stage, time.perf_counter(), 0.0]
            timer.frames.append(frame)
            try:
                return fn(*a, **k)
            finally:
                el = time.perf_counter() - frame[1]
                timer.frames.pop()
                if stage not in outer:  # recursion / a stage inside itself counts once
                    timer.incl[stage] += el
                timer.calls[stage] += 1
                timer.excl["/".join(outer + [stage])] += el - frame[2]
                if timer.frames:
                    timer.frames[-1][2] += el

        timed.__wrapped_stage__ = stage  # type: ignore[attr-defined]
        return timed

    def wrap_leaf(self, stage: str, fn):
        """A cheaper wrapper for a stage called thousands of times a step that calls no other
        stage (pybullet's stepSimulation): the full wrapper's own ~20 us per call would add
        ~50 ms to a step's measured time."""
        timer, clock = self, time.perf_counter

        def timed(*a, **k):
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                el = clock() - t0
                timer.incl[stage] += el
                timer.calls[stage] += 1
                if timer.frames:
                    timer.frames[-1][2] += el
                    timer.excl["/".join([f[0] for f in timer.frames] + [stage])] += el

        timed.__wrapped_stage__ = stage  # type: ignore[attr-defined]
        return timed


def install_hooks(timer: StageTimer) -> list[str]:
    """Wrap every hook target that exists; returns the hooks installed."""
    import importlib

    installed = []
    for modname, attr, stage in HOOKS:
        try:
            mod = importlib.import_module(modname)
        except ImportError:
            continue
        owner, name = mod, attr
        if "." in attr:
            cls, name = attr.split(".")
            owner = getattr(mod, cls, None)
            if owner is None:
                continue
        orig = getattr(owner, name, None) if owner is mod else owner.__dict__.get(name)
        if orig is None:
            continue
        wrapped = (timer.wrap_leaf if stage in LEAF_STAGES else timer.wrap)(stage, orig)
        setattr(owner, name, wrapped)
        if owner is mod and not modname == "pybullet":  # functions imported by name elsewhere
            for other in list(sys.modules.values()):
                if getattr(other, "__name__", "").startswith(("wmnav_plan", "wmnav_sim")):
                    for k, v in list(vars(other).items()):
                        if v is orig:
                            setattr(other, k, wrapped)
        installed.append(f"{modname}:{attr}")
    return installed


def _import_everything() -> None:
    import importlib

    for modname in {h[0] for h in HOOKS}:
        try:
            importlib.import_module(modname)
        except ImportError:
            pass
    for modname in ("wmnav_plan.policy.wmnav", "wmnav_plan.experiment.sim_episode", "wmnav_plan.experiment.sim_setup",
                    "wmnav_plan.policy.presets", "wmnav_plan.vlm.backends.factory", "wmnav_plan.cli.run_cmd"):
        importlib.import_module(modname)


def run_scenario(house: str, size: str, steps: int, profile: Path | None) -> dict:
    """Decision steps in this process until `steps` are timed: the house's episode of seed 0,
    then (if it ended sooner) those of seeds 1, 2, ... (each drawing its goal category), in
    one simulator as eval's workers do; per-step timings."""
    _import_everything()
    from wmnav_plan.experiment.config import ExperimentConfig, make_agent, make_vlm, override
    from wmnav_plan.experiment.run_outputs import RunRecorder
    from wmnav_plan.experiment.sim_episode import run_sim_episode
    from wmnav_plan.experiment.sim_setup import make_env, make_episode

    timer = StageTimer()
    hooks = install_hooks(timer)
    width, height = (int(a) for a in size.split("x"))
    where = {"house_seed": int(house[3:] or 0)} if house.startswith("gen") else \
        {"house": str(SHARED_HOUSES / f"{house}.json")}
    base = override(ExperimentConfig(), max_steps=steps, width=width, height=height, **where)
    steps_out: list[dict] = []
    episodes: list[dict] = []
    t_step = [0.0]
    import contextlib
    import io

    prof = None
    if profile is not None:
        import cProfile

        prof = cProfile.Profile()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="step_cost_") as tmp, make_env(base) as env:
        for n in range(MAX_EPISODES):
            if len(steps_out) >= steps:
                break
            cfg = override(base, max_steps=steps - len(steps_out), seed=n)
            spec, seed = make_episode(cfg)
            agent = make_agent(cfg, make_vlm(cfg, seed), seed)
            orig_step = agent.step

            def step(orig_step=orig_step):
                timer.reset()
                t_step[0] = time.perf_counter()
                return orig_step()

            agent.step = step
            out = Path(tmp) / f"episode_{n}"
            out.mkdir()
            rec = RunRecorder(out, agent)

            def on_step(r, rec=rec, n=n) -> None:
                with contextlib.redirect_stdout(io.StringIO()):
                    rec.on_step(r)
                wall = time.perf_counter() - t_step[0]
                vlm_s = timer.incl.get("vlm", 0.0)
                act = [round(float(a), 3) for a in r.action] if r.action else None
                steps_out.append({"episode": n, "step": r.step, "stage": r.stage, "wall_s": wall,
                                  "decision": {"direction": r.direction, "choice": r.choice, "action": act,
                                               "stop": r.stop}, "vlm_s": vlm_s,
                                  "non_vlm_s": wall - vlm_s, "renders": timer.calls.get("gl", 0),
                                  "physics_steps": timer.calls.get("step_simulation", 0),
                                  "mpc_ticks": timer.calls.get("mpc", 0),
                                  "stages_s": dict(timer.incl), "calls": dict(timer.calls),
                                  "exclusive_s": dict(timer.excl)})

            t_ep = time.perf_counter()
            if prof is not None:
                prof.enable()
            result = run_sim_episode(spec, agent, env, cfg.stack, seed=seed, max_steps=cfg.episodes.max_steps,
                                     on_step=on_step, on_stack=rec.attach)
            if prof is not None:
                prof.disable()
            ep_s = time.perf_counter() - t_ep
            with contextlib.redirect_stdout(io.StringIO()):
                rec.finish(cfg, result)
            m = result.metrics
            episodes.append({"seed": n, "object_category": spec.goal_category, "episode_s": ep_s,
                             **{k: m[k] for k in ("success", "spl", "distance_to_goal", "steps", "path_length",
                                                  "collisions", "stopped", "failure_cause")}})
    episode_s = time.perf_counter() - t0
    if prof is not None:
        import pstats

        with open(profile, "w") as f:
            f.write(f"cProfile of bench/step_cost.py, house {house}, {size}, {len(steps_out)} steps\n\n")
            for key in ("cumulative", "tottime"):
                pstats.Stats(prof, stream=f).strip_dirs().sort_stats(key).print_stats(45)
    import wmnav_plan

    return {"house": house, "size": size, "code": str(Path(wmnav_plan.__file__).parents[1]), "hooks": hooks,
            "episode_s": episode_s, "steps": steps_out, "episodes": episodes,
            "metrics": {k: v for k, v in episodes[0].items() if k not in ("seed", "object_category", "episode_s")}}


# ---------------------------------------------------------------------------------- driver
def _env_for(tree: Path, tmp: Path) -> dict[str, str]:
    """Environment whose Python finds the tree's packages first (prompts/ as wmnav_prompts)."""
    link_dir = tmp / f"prompts_{abs(hash(str(tree)))}"
    link_dir.mkdir(exist_ok=True)
    link = link_dir / "wmnav_prompts"
    if not link.exists():
        link.symlink_to(tree / "prompts")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tree / "src"), str(tree / "sim"), str(link_dir)])
    return env


def summarise(res: dict) -> dict:
    st = res["steps"]
    med = lambda xs: statistics.median(xs) if xs else 0.0  # noqa: E731
    out = {"steps": len(st), "wall_s": med([s["wall_s"] for s in st]), "non_vlm_s": med([s["non_vlm_s"] for s in st]),
           "vlm_s": med([s["vlm_s"] for s in st]), "renders": med([s["renders"] for s in st]),
           "episode_s": res["episode_s"], "stages_s": {}, "stages_mean_s": {}}
    # the process's first step pays once for the renderer's start-up (~0.3 s of the first
    # renders, measured): shown on its own, and the median without it beside the median of all
    out["episodes"] = len(res.get("episodes", [])) or 1
    out["first_non_vlm_s"] = st[0]["non_vlm_s"] if st else 0.0
    out["non_vlm_s_warm"] = med([s["non_vlm_s"] for s in st[1:]])
    for name in STAGES:
        vals = [s["stages_s"].get(name, 0.0) for s in st]
        if any(v > 0 for v in vals):
            out["stages_s"][name] = med(vals)
            out["stages_mean_s"][name] = statistics.fmean(vals)
    return out


def time_readme(tree: Path, env: dict[str, str]) -> dict:
    with tempfile.TemporaryDirectory(prefix="step_cost_readme_") as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "wmnav_plan.cli.main", "run", "--out", f"{tmp}/demo"], env=env,
                              capture_output=True, text=True)
        wall = time.perf_counter() - t0
    last = proc.stdout.strip().splitlines()[-2:] if proc.stdout else []
    return {"wall_s": wall, "returncode": proc.returncode, "summary": last,
            "error": proc.stderr.strip().splitlines()[-1:] if proc.returncode else []}


def print_table(results: dict) -> None:
    trees = list(results["trees"])
    scen = results["trees"][trees[0]]["scenarios"]
    for key in scen:
        print(f"\n== {key} (median per decision step, seconds)")
        cols = [results["trees"][t]["scenarios"].get(key) for t in trees]
        print(f"{'':18s}" + "".join(f"{t:>12s}" for t in trees))
        rows = ["steps", "episodes", "wall_s", "non_vlm_s", "non_vlm_s_warm", "first_non_vlm_s", "vlm_s", "renders",
                "episode_s"]
        for r in rows:
            print(f"{r:18s}" + "".join(f"{(c['summary'].get(r, float('nan')) if c else float('nan')):12.3f}"
                                       for c in cols))
        for name in STAGES:
            vals = [c["summary"]["stages_mean_s"].get(name) if c else None for c in cols]
            if any(v is not None for v in vals):
                print(f"  {name:16s}" + "".join(f"{v:12.3f}" if v is not None else f"{'-':>12s}" for v in vals)
                      + "   (mean)")
        for t, c in zip(trees, cols):
            if c:
                for e in c.get("episodes") or [c["metrics"]]:
                    print(f"  metrics[{t}]: {e}")
    if any("readme" in results["trees"][t] for t in trees):
        print("\n== README first command (wmnav-plan run --out DIR), wall seconds")
        for t in trees:
            r = results["trees"][t].get("readme")
            if r:
                print(f"  {t:12s} {r['wall_s']:8.1f} s  rc={r['returncode']}  {' | '.join(r['summary'])}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10, help="decision steps per scenario (default 10)")
    ap.add_argument("--sizes", default="320x240,640x480")
    ap.add_argument("--houses", default="gen0,h0000",
                    help="genN = the generator's house of seed N; hNNNN = a shared ProcTHOR house")
    ap.add_argument("--code", action="append", default=[], metavar="LABEL=DIR",
                    help="a checkout to measure (repeatable; default current=this checkout)")
    ap.add_argument("--readme", action="store_true", help="also time the README's first command")
    ap.add_argument("--profile", action="store_true", help="save a cProfile of the first scenario")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "step_cost.json")
    ap.add_argument("--worker", nargs=4, metavar=("HOUSE", "SIZE", "STEPS", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--worker-profile", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        house, size, steps, out = args.worker
        logging_quiet()
        res = run_scenario(house, size, int(steps), args.worker_profile)
        Path(out).write_text(json.dumps(res))
        return 0

    trees = []
    for item in args.code or [f"current={ROOT}"]:
        label, _, d = item.partition("=")
        if not d or not (Path(d) / "src" / "wmnav_plan").is_dir():
            print(f"step_cost: --code wants LABEL=DIR with DIR a checkout, got {item!r}", file=sys.stderr)
            return 2
        trees.append((label, Path(d).resolve()))
    results: dict = {"command": " ".join([Path(sys.argv[0]).name] + (argv if argv is not None else sys.argv[1:])),
                     "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "cpus": os.cpu_count(),
                     "trees": {}}
    for label, _ in trees:
        results["trees"][label] = {"scenarios": {}}
    args.out.parent.mkdir(parents=True, exist_ok=True)  # the profile is written beside it first
    with tempfile.TemporaryDirectory(prefix="step_cost_drv_") as tmpd:
        tmp = Path(tmpd)
        first = True
        # scenarios outer, trees inner: the trees see the same machine load as far as possible
        for house in args.houses.split(","):
            for size in args.sizes.split(","):
                key = f"{house}@{size}"
                for label, tree in trees:
                    env = _env_for(tree, tmp)
                    outf = tmp / f"{label}_{key}.json"
                    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", house, size, str(args.steps),
                           str(outf)]
                    prof = None
                    if args.profile and first:
                        prof = args.out.with_name(args.out.stem + "_profile.txt")
                        cmd += ["--worker-profile", str(prof)]
                    print(f"[{label}] {key} ...", file=sys.stderr, flush=True)
                    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
                    if proc.returncode != 0:
                        print(f"[{label}] {key} failed:\n{proc.stderr[-3000:]}", file=sys.stderr)
                        continue
                    res = json.loads(outf.read_text())
                    res["summary"] = summarise(res)
                    results["trees"][label]["scenarios"][key] = res
                    first = False
        if args.readme:
            for label, tree in trees:
                print(f"[{label}] README command ...", file=sys.stderr, flush=True)
                results["trees"][label]["readme"] = time_readme(tree, _env_for(tree, tmp))
    args.out.write_text(json.dumps(results, indent=1))
    print_table(results)
    print(f"\nwrote {args.out}")
    return 0


def logging_quiet() -> None:
    import logging

    logging.basicConfig(level=logging.WARNING)


if __name__ == "__main__":
    raise SystemExit(main())
