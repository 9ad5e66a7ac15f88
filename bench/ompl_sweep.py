"""OMPL planning time against path quality, per planner setting, on ground-truth grids.

    python bench/ompl_sweep.py [--houses 6] [--per-house 10] [--settings 4:1.0,2:0.3,1:0.3] [--repeat N] [--out FILE]

Problems: generated houses (seeds 0..houses-1), the ground-truth navigable cells at 5 cm as
the planning grid (`wmnav_sim.house.navgrid`, the benchmark's only use of ground truth),
start and goal drawn among navigable cells of one component 1-5 m apart (the executor's
range). Per setting: median and p90 of `PlanResult.solve_ms` (the whole `plan` call) and of
the path length over the grid optimum (`planning.grid_search.shortest_path_length`, a
16-neighbour Dijkstra refined by string pulling, independent of OMPL). The same problems and
seed for every setting; medians of one run (the machine's load moves the times). A setting is
ATTEMPTS:RANGE (PlannerConfig.attempts and .range, metres), or ATTEMPTS:RANGE:ompl for OMPL's
default motion validator instead of the skipping one (PlannerConfig.skip_vouched_points
False: the same paths, for timing the two in one run); --attempts A,B (the old form) means
A:1.0,B:1.0. --repeat N plans every problem N times per setting, the settings interleaved
round by round, and takes each problem's median time (less noise from the machine's load).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from wmnav_plan.planning.grid_search import shortest_path_length
from wmnav_plan.planning.gridmap import GridMap
from wmnav_plan.planning.ompl_planner import OMPLPlanner, PlannerConfig
from wmnav_sim.house.generator import generate_house
from wmnav_sim.house.navgrid import build_navgrid


def problems(n_houses: int, per_house: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for h in range(n_houses):
        ng = build_navgrid(generate_house(h), 0.05)
        grid = GridMap(blocked=~ng.navigable, resolution=0.05, origin=ng.origin)
        cells = np.argwhere(ng.navigable)
        found, tries = 0, 0
        while found < per_house and tries < 1000:
            tries += 1
            a, b = cells[rng.integers(len(cells), size=2)]
            pa, pb = ng.to_world(*a), ng.to_world(*b)
            if not 1.0 <= math.dist(pa, pb) <= 5.0 or ng.component_at(*pa) != ng.component_at(*pb):
                continue
            try:
                opt = shortest_path_length(grid, pa, pb)
            except ValueError:
                continue
            if math.isfinite(opt):
                out.append((grid, pa, pb, opt))
                found += 1
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--houses", type=int, default=6)
    ap.add_argument("--per-house", type=int, default=10)
    ap.add_argument("--settings", default="4:1.0,2:0.3,1:0.3",
                    help="comma list of ATTEMPTS:RANGE (PlannerConfig.attempts and .range)")
    ap.add_argument("--attempts", help="comma list of attempts at range 1.0 (instead of --settings)")
    ap.add_argument("--repeat", type=int, default=1, help="rounds over all settings (median time per problem)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    probs = problems(args.houses, args.per_house)
    res: dict = {"problems": len(probs), "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                 "settings": {}}
    print(f"{len(probs)} problems")
    spec = ",".join(f"{a}:1.0" for a in args.attempts.split(",")) if args.attempts else args.settings
    settings = []
    for item in spec.split(","):
        parts = item.split(":")
        att, rng, skip = int(parts[0]), float(parts[1]), not (len(parts) > 2 and parts[2] == "ompl")
        name = f"attempts={att},range={rng:g}" + ("" if skip else ",validator=ompl")
        settings.append((name, OMPLPlanner(PlannerConfig(attempts=att, range=rng, skip_vouched_points=skip))))
    times = {name: [[] for _ in probs] for name, _ in settings}
    results: dict = {}
    for _ in range(max(1, args.repeat)):
        for name, planner in settings:
            for k, (grid, pa, pb, opt) in enumerate(probs):
                r = planner.plan(grid, pa, pb)
                times[name][k].append(r.solve_ms)
                results.setdefault(name, {})[k] = (r.success, r.length / opt if r.success else math.nan)
    res["repeat"] = max(1, args.repeat)
    for name, _ in settings:
        ok = [k for k, (success, _) in results[name].items() if success]
        ms = [statistics.median(times[name][k]) for k in ok]
        ratio = [results[name][k][1] for k in ok]
        failed = len(probs) - len(ok)
        row = {"ms_median": statistics.median(ms), "ms_p90": float(np.percentile(ms, 90)),
               "ratio_median": statistics.median(ratio), "ratio_p90": float(np.percentile(ratio, 90)),
               "ratio_max": max(ratio), "failed": failed}
        res["settings"][name] = row
        print(f"{name}: {row['ms_median']:6.2f} ms median ({row['ms_p90']:.1f} p90), "
              f"length / optimum {row['ratio_median']:.4f} median, {row['ratio_p90']:.4f} p90, "
              f"{row['ratio_max']:.3f} max, {failed} failed")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
