"""Timing of the simulated world: house build, physics rate, render time per view.

Usage: python bench/sim_timing.py [--repeats 7] [--out timing.json] [--no-egl]

For each house (a generated one if wmnav_sim.house.generator exists, the hand-built demo
house, and one ProcTHOR house if the importer and data are present) it reports, as medians
over repeats:
- build_s: SimEnv.reset with a house it has not built (new client + bodies + robot);
- physics_steps_per_s: raw pybullet stepSimulation calls per second with the robot in the
  house, and env_substeps_per_s: physics steps per second through SimEnv.step (with wheel
  control, odometry and contact checks), plus the real-time factor at 240 Hz;
- render_s[renderer][WxH]: one capture() (RGB + depth + segmentation and their conversion),
  for TinyRenderer and the EGL plugin at 320x240 and 640x480.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import pybullet as p

from wmnav_plan.interfaces import CameraSpec, VelocityCommand
from wmnav_sim.env import SimConfig, SimEnv
from wmnav_sim.world.demo_house import demo_house

SIZES = ((320, 240), (640, 480))


def _houses() -> list[tuple[str, object]]:
    houses = []
    try:
        from wmnav_sim.house.generator import generate_house
        houses.append(("generated_seed0", generate_house(0)))
    except ImportError:
        print("generator not available; skipping the generated house", file=sys.stderr)
    houses.append(("demo", demo_house()))
    try:
        from wmnav_sim.house.io import load_house
        houses.append(("procthor_h0000", load_house("procthor:h0000")))  # shipped with wmnav_sim
    except Exception as e:  # noqa: BLE001 - report and go on without it
        print(f"ProcTHOR house not loaded: {e}", file=sys.stderr)
    return houses


def _median_time(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def bench_house(name: str, house, repeats: int, egl: bool) -> dict:
    res: dict = {"house": name, "rooms": len(house.rooms), "walls": len(house.walls), "objects": len(house.objects)}
    builds = []
    for _ in range(repeats):
        with SimEnv(SimConfig(camera=CameraSpec(width=320, height=240))) as env:
            t = time.perf_counter()
            env.reset(house)
            builds.append(time.perf_counter() - t)
    res["build_s"] = statistics.median(builds)

    with SimEnv(SimConfig()) as env:
        env.reset(house)
        n_raw = 2400
        raw = _median_time(lambda: [p.stepSimulation(physicsClientId=env.client) for _ in range(n_raw)], max(3, repeats // 2))
        res["physics_steps_per_s"] = n_raw / raw
        env.reset(house)
        n_ctl = 50
        cmd = VelocityCommand(0.2, 0.3)

        def drive():
            for _ in range(n_ctl):
                env.step(cmd)
            env.reset(house)
        ctl = _median_time(drive, max(3, repeats // 2))
        res["env_substeps_per_s"] = n_ctl * env.substeps / ctl
        res["physics_hz"] = env.config.physics_hz
        res["realtime_factor"] = res["env_substeps_per_s"] / env.config.physics_hz

    res["render_s"] = {}
    for renderer in ("tiny", "egl") if egl else ("tiny",):
        res["render_s"][renderer] = {}
        for w, h in SIZES:
            try:
                with SimEnv(SimConfig(renderer=renderer, camera=CameraSpec(width=w, height=h))) as env:
                    env.reset(house)
                    env.capture()  # warm-up (EGL context, mesh upload)
                    k = [0]

                    def shot():
                        env.capture(k[0] * math.radians(60.0))
                        k[0] += 1
                    res["render_s"][renderer][f"{w}x{h}"] = _median_time(shot, repeats)
            except RuntimeError as e:
                print(f"{renderer} renderer unavailable: {e}", file=sys.stderr)
                res["render_s"][renderer][f"{w}x{h}"] = None
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="repeats per measurement (median reported)")
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    ap.add_argument("--no-egl", action="store_true", help="skip the EGL renderer")
    args = ap.parse_args(argv)
    results = []
    for name, house in _houses():
        r = bench_house(name, house, args.repeats, not args.no_egl)
        results.append(r)
        print(f"{name}: {r['rooms']} rooms, {r['walls']} wall faces, {r['objects']} objects")
        print(f"  build {r['build_s'] * 1e3:.1f} ms | physics {r['physics_steps_per_s']:.0f} steps/s raw, "
              f"{r['env_substeps_per_s']:.0f} through SimEnv.step "
              f"({r['realtime_factor']:.0f}x real time at {r['physics_hz']:.0f} Hz)")
        for renderer, sizes in r["render_s"].items():
            txt = ", ".join(f"{s} {'n/a' if v is None else f'{v * 1e3:.1f} ms'}" for s, v in sizes.items())
            print(f"  render {renderer}: {txt} per view")
    if args.out:
        args.out.write_text(json.dumps({"repeats": args.repeats, "results": results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
