"""Benchmark of the tracking MPC: time per tick and tracking error, per solver and backend.

Closed loop on a kinematic unicycle (commands clipped to the rate limits and held for one
period on an exact arc, a different integrator from the MPC's; the MPC sees the exact pose
and the applied speeds) over three references: a trajopt trajectory through the door of the
two-room test map, a slalom, and a westward drive across the +-pi heading wrap. Variants:
sqp (sqpmethod + qrqp, the default) interpreted and as generated C, and fatrop (the previous
default) for comparison. Per tick: the solve's wall time (`last_solve_ms`), the whole
`step()`'s wall and thread-CPU time (CPU time is what the tick costs when the machine is not
preempting it); median, p95, p99, max; tracking RMSE; fallbacks and rejections. Then: the
agreement of the C and the interpreted solver on the same closed loop, how much a second
Python thread gets done while each backend solves (the C solve releases the GIL), the
stand-alone C program `mpc_main` built and run, and (unless --no-sim) a few executions in
the pybullet simulator through the optimising executor with each backend.

    nice -n 10 python bench/mpc.py --out bench/results/mpc.json
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the fixed planning maps shared with the tests

from exec_maps import two_rooms  # noqa: E402
from test_mpc import unicycle as arc  # noqa: E402  (exact arc motion, a different integrator)

from wmnav_plan.control.mpc import MPCConfig, MPCController, TimedReference, export_c  # noqa: E402
from wmnav_plan.planning.ompl_planner import OMPLPlanner  # noqa: E402
from wmnav_plan.planning.trajopt import TrajectoryOptimizer  # noqa: E402

log = logging.getLogger("bench.mpc")
DT = 0.1
ACCEL, ALPHA = 1.0, 3.0


def references() -> dict[str, tuple[object, np.ndarray, float]]:
    """name -> (reference, start pose, t0)."""
    grid = two_rooms()
    plan = OMPLPlanner().plan(grid, (1.0, 1.0), (9.0, 7.0))
    traj = TrajectoryOptimizer().solve(grid, plan.path, np.array([1.0, 1.0, 0.3, 0.0, 0.0]))
    if not traj.usable:
        raise RuntimeError(f"trajectory optimisation failed: {traj.status}")
    t = np.arange(0.0, 20.0 + 1e-9, 0.02)
    ramp = np.clip(np.minimum(t, 20.0 - t) / 1.5, 0.0, 1.0)
    x = np.concatenate([[0.0], np.cumsum(0.3 * 0.5 * (ramp[1:] + ramp[:-1]) * np.diff(t))])
    y = 0.6 * np.sin(2 * math.pi * x / 3.0)
    yaw = np.unwrap(np.arctan2(np.gradient(y, t), np.maximum(np.gradient(x, t), 1e-9)))
    v = np.hypot(np.gradient(x, t), np.gradient(y, t))
    slalom = TimedReference(t, np.column_stack([x, y, yaw, v, np.gradient(yaw, t)]))
    tw = np.arange(0.0, 8.0 + 1e-9, 0.05)
    vw = np.minimum(0.3, np.minimum(tw, 8.0 - tw))
    xw = -np.concatenate([[0.0], np.cumsum(0.5 * (vw[1:] + vw[:-1]) * np.diff(tw))])
    west = TimedReference(tw, np.column_stack([xw, 0 * tw, np.full_like(tw, math.pi), vw, 0 * tw]))
    return {"trajopt_two_rooms": (traj, np.array([1.05, 0.96, 0.4]), 0.0),
            "slalom": (slalom, np.array([0.0, 0.05, 0.6]), 0.0),
            "west_wrap": (west, np.array([0.0, 0.03, -math.pi + 0.05]), 5.0)}


def closed_loop(mpc: MPCController, ref, start: np.ndarray, t0: float) -> dict:
    mpc.set_reference(ref, t0=t0)
    st, v, w = start.astype(float), 0.0, 0.0
    solve, wall, cpu, errs, cmds = [], [], [], [], []
    for k in range(int(ref.duration / DT) + 80):
        t = t0 + k * DT
        c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
        cmd = mpc.step((st[0], st[1], (st[2] + math.pi) % (2 * math.pi) - math.pi), v, w, t)
        w1, c1 = time.perf_counter_ns(), time.thread_time_ns()
        if mpc.done:
            break
        solve.append(mpc.last_solve_ms)
        wall.append((w1 - w0) * 1e-6)
        cpu.append((c1 - c0) * 1e-6)
        cmds.append((cmd.v, cmd.omega))
        v = float(np.clip(cmd.v, v - ACCEL * DT, v + ACCEL * DT))
        w = float(np.clip(cmd.omega, w - ALPHA * DT, w + ALPHA * DT))
        st = arc(st, v, w, DT)
        r = ref.sample(np.array([t + DT - t0]))[0]
        errs.append(math.hypot(st[0] - r[0], st[1] - r[1]))
    return {"solve": solve, "wall": wall, "cpu": cpu, "errs": errs, "cmds": cmds, "reached": mpc.reached}


def stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max()), "n": int(a.size)}


def run_variant(cfg: MPCConfig, refs: dict, repeats: int) -> dict:
    t_build = time.perf_counter()
    mpc = MPCController(cfg)
    build_s = time.perf_counter() - t_build
    solve, wall, cpu, per_ref = [], [], [], {}
    cmds = {}
    for name, (ref, start, t0) in refs.items():
        errs = None
        for _ in range(repeats):
            r = closed_loop(mpc, ref, start, t0)
            solve += r["solve"]
            wall += r["wall"]
            cpu += r["cpu"]
            errs = r["errs"]
            cmds[name] = r["cmds"]
        per_ref[name] = {"rmse_m": float(np.sqrt(np.mean(np.square(errs)))), "max_err_m": float(np.max(errs)),
                         "ticks": len(errs), "reached": bool(r["reached"])}
    all_errs_rmse = float(np.sqrt(np.mean([v["rmse_m"] ** 2 for v in per_ref.values()])))
    return {"config": {"solver": cfg.solver, "backend": mpc.backend, "max_iter": cfg.max_iter},
            "construct_s": build_s, "solve_ms": stats(solve), "tick_wall_ms": stats(wall),
            "tick_cpu_ms": stats(cpu), "tracking": per_ref, "rmse_m_all": all_errs_rmse,
            "fallbacks": mpc.fallbacks, "rejections": mpc.rejections, "failures": mpc.failures,
            "backend_fallbacks": mpc.backend_fallbacks, "_cmds": cmds}


def gil_probe(cfg: MPCConfig, refs: dict, ticks: int = 300) -> dict:
    """Ticks back to back in the main thread, alone and then beside a second Python thread
    that only counts: the tick latencies in both cases, and the counter's rate relative to its
    solo rate (the share of the time it got the GIL; a solve that releases the GIL lets it run
    on the other core meanwhile)."""
    ref, start, t0 = refs["slalom"]
    mpc = MPCController(cfg)
    stop = threading.Event()
    count = [0]

    def counter():
        n = 0
        while not stop.is_set():
            n += 1
        count[0] = n

    def loop() -> list[float]:
        lat = []
        mpc.set_reference(ref, t0=t0)
        st, v, w = start.astype(float), 0.0, 0.0
        for k in range(ticks):
            a = time.perf_counter_ns()
            cmd = mpc.step((st[0], st[1], (st[2] + math.pi) % (2 * math.pi) - math.pi), v, w, t0 + k * DT)
            lat.append((time.perf_counter_ns() - a) * 1e-6)
            v, w = cmd.v, cmd.omega
            st = arc(st, v, w, DT)
        return lat

    def counted(run) -> tuple[float, object]:
        stop.clear()
        th = threading.Thread(target=counter)
        t = time.perf_counter()
        th.start()
        out = run()
        stop.set()
        th.join()
        return count[0] / (time.perf_counter() - t), out

    alone = loop()
    solo_rate, _ = counted(lambda: time.sleep(1.0))
    rate, beside = counted(loop)
    return {"backend": mpc.backend, "tick_ms_alone": stats(alone), "tick_ms_beside_busy_thread": stats(beside),
            "busy_thread_rate_ratio": rate / solo_rate, "switch_interval_s": sys.getswitchinterval()}


def c_program(cfg: MPCConfig, ticks: int = 1000) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = export_c(cfg, tmp)
        build = subprocess.run(["cc", "-O2", "-std=c99", "-DCASADI_MAX_NUM_THREADS=4", "mpc_main.c", "wmnav_mpc.c",
                                "wmnav_mpc_nlp.c", "-lm", "-o", "mpc_main"], cwd=out, capture_output=True, text=True)
        if build.returncode != 0:
            return {"error": build.stderr[-500:]}
        run = subprocess.run([str(Path(out) / "mpc_main"), str(ticks)], capture_output=True, text=True, timeout=300)
        fields = dict(re.findall(r"(\w+)=([-+.\w]+)", run.stdout))
        return {"exit": run.returncode, "line": run.stdout.strip(), **fields}


def sim_runs(cfgs: dict[str, MPCConfig], actions: list[tuple[float, float]]) -> dict:
    from wmnav_plan.control.drive import Driver, PolarAction
    from wmnav_plan.control.executor import ExecutorConfig, OptimisingExecutor
    from wmnav_plan.estimation.ekf import PoseEKF
    from wmnav_plan.interfaces import CameraSpec
    from wmnav_plan.perception.occupancy import OccupancyMap
    from wmnav_sim.env import SIM_PRESETS, SimEnv
    from wmnav_sim.world.demo_house import demo_house

    out = {}
    with SimEnv(replace(SIM_PRESETS["realistic"], camera=CameraSpec(width=320, height=240))) as env:
        for name, cfg in cfgs.items():
            first = env.reset(demo_house(), seed=3)
            ekf = PoseEKF()
            ekf.reset(first.pose_fix.pose, 0.05, math.radians(3))
            occ = OccupancyMap()
            for view in env.capture_panorama().views:
                occ.integrate(view, ekf.pose)
            ex = OptimisingExecutor(Driver(env, ekf), occ, ExecutorConfig(mpc=cfg))
            mpc_ms, rmse, reached = [], [], []
            for r, bearing in actions:
                rep = ex.execute(PolarAction(r, bearing))
                mpc_ms += rep.mpc_ms
                rmse.append(rep.tracking_rmse)
                reached.append(rep.reached)
            out[name] = {"backend": ex.mpc.backend, "solve_ms": stats(mpc_ms), "tracking_rmse_m": rmse,
                         "reached": reached, "contacts": env.contact_count, "mpc_fallbacks": ex.mpc.fallbacks}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="closed loops per reference and variant")
    ap.add_argument("--cache-dir", default=None, help="compiled C solver cache (default: MPCConfig's)")
    ap.add_argument("--no-sim", action="store_true", help="skip the pybullet executions")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    refs = references()
    base = MPCConfig(cache_dir=args.cache_dir)
    variants = {"sqp_python": base, "sqp_c": replace(base, backend="c"),
                "fatrop_python": replace(base, solver="fatrop", max_iter=50)}
    results = {name: run_variant(cfg, refs, args.repeats) for name, cfg in variants.items()}
    a, b = results["sqp_c"].pop("_cmds"), results["sqp_python"].pop("_cmds")
    agreement = max(float(np.abs(np.subtract(a[k], b[k])).max()) for k in a)
    for r in results.values():
        r.pop("_cmds", None)
    gil = {name: gil_probe(variants[name], refs) for name in ("sqp_python", "sqp_c")}
    interval = sys.getswitchinterval()
    try:  # a shorter GIL switch interval bounds how long a GIL-hungry thread can hold up a tick
        sys.setswitchinterval(2e-4)
        gil["sqp_c_switch_0.2ms"] = gil_probe(variants["sqp_c"], refs)
    finally:
        sys.setswitchinterval(interval)
    prog = c_program(base)
    sim = {} if args.no_sim else sim_runs({"sqp_python": base, "sqp_c": variants["sqp_c"],
                                           "fatrop_python": variants["fatrop_python"]},
                                          [(1.2, 0.3), (1.5, -0.8), (1.0, 2.5)])
    summary = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                           "loadavg_at_end": os.getloadavg()},
               "variants": results, "c_vs_python_max_command_diff": agreement, "gil": gil,
               "c_program": prog, "sim": sim}
    print(f"{'variant':15s} {'solve med/p95/p99 ms':>24s} {'tick wall med/p99':>18s} {'tick cpu med/p99':>17s}"
          f" {'RMSE mm':>8s} fb rej")
    for name, r in results.items():
        s, w, c = r["solve_ms"], r["tick_wall_ms"], r["tick_cpu_ms"]
        print(f"{name:15s} {s['median']:7.3f} {s['p95']:7.3f} {s['p99']:7.3f}   {w['median']:7.3f} {w['p99']:7.3f}"
              f"   {c['median']:7.3f} {c['p99']:7.3f} {1e3 * r['rmse_m_all']:8.2f} {r['fallbacks']:2d} {r['rejections']:2d}")
    print(f"C vs interpreted, max command difference over the same closed loops: {agreement:.2e}")
    for name, g in gil.items():
        print(f"GIL {name}: tick median/p99 {g['tick_ms_alone']['median']:.3f}/{g['tick_ms_alone']['p99']:.3f} ms alone, "
              f"{g['tick_ms_beside_busy_thread']['median']:.3f}/{g['tick_ms_beside_busy_thread']['p99']:.3f} ms beside a "
              f"busy Python thread, which ran at {g['busy_thread_rate_ratio']:.2f} x its solo rate")
    print(f"stand-alone C: {prog.get('line', prog)}")
    for name, r in sim.items():
        print(f"sim {name}: solve med {r['solve_ms']['median']:.3f} p99 {r['solve_ms']['p99']:.3f} ms, "
              f"tracking RMSE {[round(x, 4) for x in r['tracking_rmse_m']]} m, reached {r['reached']}, "
              f"contacts {r['contacts']}")
    print(f"load average at the end: {summary['machine']['loadavg_at_end']}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
