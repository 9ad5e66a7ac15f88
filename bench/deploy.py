"""Deployment figures (issue 11): brain + base in real time against the lock-step run, the
fast loop's rate while the slow loop works, the MPC solve (generated C vs interpreted), the
watchdog's stop latency over repeated kill -9 of a moving brain, commands applied after an
e-stop, RSS and start-up times. Measures and prints; --out writes the JSON.

    nice -n 10 python3 bench/deploy.py --episodes 10 --steps 15 --kills 50 --out /tmp/deploy.json

Sections can be skipped (--episodes 0, --kills 0, --no-mpc). Every process is started by this
script on loopback ports it picked, and killed by its pid.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from deploy_util import BaseProcess, Client, RawBrain, cli, free_ports, kill9, start_turning_brain  # noqa: E402


def pct(a, q=(50, 99)) -> dict:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return {}
    return {"n": int(a.size), **{f"p{k}": float(np.percentile(a, k)) for k in q}, "max": float(a.max())}


def peak_rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


# -- episodes: deploy vs lock-step -----------------------------------------------------------
def episodes(n: int, steps: int, size: str, work: Path) -> dict:
    rows = []
    for seed in range(n):
        port = free_ports()
        t0 = time.monotonic()
        base = BaseProcess(port, "--seed", str(seed), size=size, panorama="rig", timeout=120)
        base_start = time.monotonic() - t0
        base_pid = base.proc.pid
        out = work / f"deploy_{seed}"
        t1 = time.monotonic()
        log_path = work / f"deploy_{seed}.log"
        with log_path.open("w") as log_file:  # a file, not a pipe: a full pipe would block the brain
            brain = subprocess.Popen(cli("deploy", "--base", base.url, "--steps", str(steps), "--out", str(out)),
                                     stdout=log_file, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        brain_rss = base_rss = 0.0
        while brain.poll() is None:
            brain_rss = max(brain_rss, peak_rss_mb(brain.pid))
            base_rss = max(base_rss, peak_rss_mb(base_pid))
            time.sleep(0.5)
        brain_wall = time.monotonic() - t1
        base.stop()
        if brain.returncode != 0:
            rows.append({"seed": seed, "error": log_path.read_text()[-500:]})
            continue
        meta = json.loads((out / "meta.json").read_text())
        m = meta["metrics"]
        dep = m["deploy"]
        first_cmd = dep["base"].get("startup_to_first_command_s")
        first_abs = dep["base"].get("first_command_monotonic_s")  # same clock as ours (one host)
        lock_out = work / f"run_{seed}"
        subprocess.run(cli("run", "--seed", str(seed), "--size", size, "--steps", str(steps), "--out", str(lock_out)),
                       cwd=ROOT, capture_output=True, text=True, check=True)
        lm = json.loads((lock_out / "meta.json").read_text())["metrics"]
        mpc = [json.loads(line).get("execution", {}) or {} for line in (out / "steps.jsonl").read_text().splitlines()]
        rows.append({
            "seed": seed, "goal": m["object_category"], "deploy_success": m["success"], "run_success": lm["success"],
            "deploy_steps": m["steps"], "run_steps": lm["steps"], "deploy_path_m": m["path_length"],
            "run_path_m": lm["path_length"], "deploy_wall_s": brain_wall, "sim_time_s": m["sim_time_s"],
            "fast_period_ms": dep["brain"].get("period_ms"), "fast_overruns": dep["brain"]["overruns"],
            "link_faults": dep["brain"]["faults"], "base_period_ms": dep["base"].get("period_ms"),
            "command_gap_ms": dep["base"].get("command_gap_ms"), "watchdog": dep["base"]["watchdog"]["events"],
            "mpc_ms_median_per_step": [e.get("mpc_ms") for e in mpc if e.get("mpc_ms")],
            "brain_peak_rss_mb": brain_rss, "base_peak_rss_mb": base_rss, "base_startup_s": base_start,
            "base_start_to_first_command_s": first_cmd, "brain_start_to_first_command_s":
                None if first_abs is None else first_abs - t1,
        })
        r = rows[-1]
        print(f"  seed {seed} {r['goal']}: deploy {'S' if r['deploy_success'] else 'F'} ({r['deploy_steps']} steps, "
              f"{r['deploy_wall_s']:.0f} s) | run {'S' if r['run_success'] else 'F'} ({r['run_steps']} steps) | fast "
              f"p99 {r['fast_period_ms']['p99']:.1f} ms | command gap p99 {r['command_gap_ms']['p99']:.1f} ms", flush=True)
    ok = [r for r in rows if "error" not in r]
    fast = [r["fast_period_ms"]["p99"] for r in ok]
    summary = {
        "episodes": len(rows), "errors": len(rows) - len(ok),
        "deploy_sr": float(np.mean([r["deploy_success"] for r in ok])) if ok else math.nan,
        "run_sr": float(np.mean([r["run_success"] for r in ok])) if ok else math.nan,
        "same_outcome": int(sum(r["deploy_success"] == r["run_success"] for r in ok)),
        "fast_period_p99_ms_per_episode": pct(fast),
        "fast_period_median_ms": float(np.median([r["fast_period_ms"]["median"] for r in ok])) if ok else math.nan,
        "command_gap_p99_ms_per_episode": pct([r["command_gap_ms"]["p99"] for r in ok]),
        "brain_peak_rss_mb": pct([r["brain_peak_rss_mb"] for r in ok]),
        "base_peak_rss_mb": pct([r["base_peak_rss_mb"] for r in ok]),
        "brain_start_to_first_command_s": pct([r["brain_start_to_first_command_s"] for r in ok
                                               if r["brain_start_to_first_command_s"] is not None]),
        "base_startup_s": pct([r["base_startup_s"] for r in ok]),
    }
    return {"rows": rows, "summary": summary}


# -- MPC solve: generated C vs interpreted, same problem -------------------------------------
def mpc(ticks: int = 250) -> dict:
    from wmnav_plan.control.mpc import MPCConfig, MPCController, TimedReference

    t = np.arange(0, 30.0, 0.05)
    xy = np.column_stack([0.35 * t, 0.8 * np.sin(0.35 * t)])
    d = np.gradient(xy, t, axis=0)
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    v = np.hypot(d[:, 0], d[:, 1])
    w = np.gradient(yaw, t)
    ref = TimedReference(t, np.column_stack([xy, yaw, v, w]))
    out = {}
    for backend in ("c", "python"):
        ctl = MPCController(MPCConfig(backend=backend))
        ctl.set_reference(ref, 0.0)
        x = np.array([0.0, 0.0, yaw[0]])
        vm = wm = 0.0
        ms = []
        for k in range(ticks):
            cmd = ctl.step(tuple(x), vm, wm, 0.1 * k)
            if ctl.last_status in ("ok", "fallback") and k > 0:  # the first solve builds/loads
                ms.append(ctl.last_solve_ms)
            vm, wm = cmd.v, cmd.omega
            x = x + 0.1 * np.array([vm * math.cos(x[2]), vm * math.sin(x[2]), wm])
        out[backend] = {"solve_ms": pct(ms), "backend_fallbacks": getattr(ctl, "backend_fallbacks", None)}
    return out


# -- watchdog: kill -9 a moving brain --------------------------------------------------------
def kills(n: int) -> dict:
    port = free_ports()
    lat, since_cmd, trig = [], [], []
    with BaseProcess(port, size="160x120", panorama="rig") as base:
        c = Client(port)
        for i in range(n):
            proc = start_turning_brain(base)
            time.sleep(float(np.random.default_rng(i).uniform(0.0, 0.3)))  # kill at a random phase
            t_kill = kill9(proc)
            proc.wait()
            time.sleep(0.8)
            stops = [s for s in c.stats()["watchdog"]["stops"] if s["t"] >= t_kill - 0.05 and s["moving"]]
            if stops and stops[0]["t_zero"] is not None:
                lat.append(1e3 * (stops[0]["t_zero"] - t_kill))
                trig.append(1e3 * (stops[0]["t"] - t_kill))
                since_cmd.append(1e3 * (stops[0]["t_zero"] - stops[0]["last_command"]))
            print(f"  kill {i + 1}/{n}: wheels at zero {lat[-1] if lat else math.nan:.0f} ms after the kill",
                  end="\r", flush=True)
        print()
        c.close()
    return {"kills": n, "measured": len(lat), "stop_latency_ms": pct(lat, (50, 95, 99)),
            "trigger_after_kill_ms": pct(trig), "zero_after_last_command_ms": pct(since_cmd)}


def estops(n: int) -> dict:
    port = free_ports()
    applied_after, rejected, max_omega = 0, 0, 0.0
    with BaseProcess(port, size="160x120", panorama="rig") as base:
        b, c = RawBrain(port, "bench"), Client(port)
        b.hello()
        for _ in range(n):
            b.drive(0.0, 1.0, 0.6)
            c.request("estop", reason="bench")
            s0 = c.stats()["watchdog"]
            t_end = time.monotonic() + 1.0
            while time.monotonic() < t_end:
                st = b.drive(0.0, 1.0, 0.1)
                if time.monotonic() > t_end - 0.7:  # after the brake has had 300 ms
                    max_omega = max(max_omega, abs(st["omega"]))
            s1 = c.stats()["watchdog"]
            applied_after += s1["applied_after_estop"] - s0["applied_after_estop"] + (s1["applied"] - s0["applied"])
            rejected += s1["rejected"]["estopped"] - s0["rejected"]["estopped"]
            c.request("reset")
        b.close()
        c.close()
        base.stop()
    return {"estops": n, "commands_applied_after_estop": applied_after, "commands_refused": rejected,
            "max_turn_rate_after_estop_rad_s": max_omega}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--steps", type=int, default=15)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--kills", type=int, default=50)
    ap.add_argument("--estops", type=int, default=10)
    ap.add_argument("--no-mpc", action="store_true")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    res: dict = {"cpus": os.cpu_count()}
    if not args.no_mpc:
        print("MPC solve, same closed loop, 250 ticks (the first left out):")
        res["mpc"] = mpc()
        for k, v in res["mpc"].items():
            print(f"  {k}: median {v['solve_ms']['p50']:.3f} ms, p99 {v['solve_ms']['p99']:.3f} ms "
                  f"(backend fallbacks {v['backend_fallbacks']})")
    if args.kills:
        print(f"watchdog: kill -9 of a turning brain x {args.kills}:")
        res["kills"] = kills(args.kills)
        k = res["kills"]["stop_latency_ms"]
        print(f"  wheels at zero after the kill: median {k['p50']:.0f} ms, p95 {k['p95']:.0f}, p99 {k['p99']:.0f}, "
              f"max {k['max']:.0f} ms ({res['kills']['measured']}/{args.kills} measured)")
    if args.estops:
        print(f"e-stop x {args.estops} while a brain keeps commanding:")
        res["estops"] = estops(args.estops)
        print(f"  {res['estops']}")
    if args.episodes:
        print(f"episodes: deploy (real time, rig panorama) vs run (lock-step), {args.episodes} generated houses, "
              f"{args.steps} steps, {args.size}:")
        with tempfile.TemporaryDirectory(prefix="deploy_bench_") as d:
            res["episodes"] = episodes(args.episodes, args.steps, args.size, Path(d))
        print(json.dumps(res["episodes"]["summary"], indent=1))
    if args.out:
        args.out.write_text(json.dumps(res, indent=1, default=str))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
