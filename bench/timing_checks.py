"""Wall-clock figures that used to be bounds inside tests (tests check behaviour only; speed
is measured here). Prints one line per figure, medians over a few repetitions, and the
aims the figures are compared with (a figure above its aim is flagged, exit code 1).

    python bench/timing_checks.py            # all figures, ~1 min on a quiet machine
    python bench/timing_checks.py --only cvm,parsing

Figures: navigability per view and the CVM update of a 6-view panorama (320x240, 640x480),
house generation (12 seeds, 1-12 rooms), reply parsing (fuzz of 1500 replies and each
pathological huge reply), RRT* / Informed RRT* path quality within a 0.2 s budget.
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' scene helpers


def _median_s(fn, n: int) -> float:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def navigability_and_cvm() -> list[tuple[str, float, float]]:
    from test_navigability import make_view

    from wmnav_plan.interfaces import PANORAMA_HEADINGS_DEG, CameraSpec, Pose2D
    from wmnav_plan.perception.navigability import compute_navigability
    from wmnav_plan.world_model.cvm import CuriosityValueMap

    out = []
    for w, h in ((320, 240), (640, 480)):
        spec = CameraSpec(width=w, height=h)
        view = make_view(spec, walls_x=3.0, boxes=((1.2, 0.4, 1.6, 0.9, 0.6),))
        compute_navigability(view)  # warm the geometry cache
        out.append((f"navigability {w}x{h} per view", _median_s(lambda: compute_navigability(view), 20), 0.2))
        views = [make_view(spec, math.radians(a), walls_x=2.5 if a in (30.0, 330.0) else None)
                 for a in PANORAMA_HEADINGS_DEG]
        cvm, pose, scores = CuriosityValueMap(), Pose2D(0.0, 0.0, 0.0), [3.0, 5.0, 7.0, 2.0, 4.0, 6.0]
        cvm.update(cvm.areas([compute_navigability(v) for v in views], pose), scores)

        def panorama():
            areas = cvm.areas([compute_navigability(v) for v in views], pose)
            cvm.update(areas, scores)
            cvm.read(areas)

        out.append((f"navigability + CVM areas/update/read {w}x{h}, 6 views", _median_s(panorama, 5), 1.0))
    return out


def generator() -> list[tuple[str, float, float]]:
    from wmnav_sim.house.generator import GeneratorConfig, generate_house

    ts = []
    for s in range(100, 112):
        t0 = time.perf_counter()
        generate_house(s, GeneratorConfig(n_rooms=1 + s % 12))
        ts.append(time.perf_counter() - t0)
    return [("house generation, 12 seeds of 1-12 rooms (median)", statistics.median(ts), 0.3)]


def parsing() -> list[tuple[str, float, float]]:
    from test_parsing import TASKS, _cut_json, _soup

    from wmnav_plan.vlm.parsing import parse_reply

    rng = random.Random(1234)
    makers = [lambda: bytes(rng.randrange(256) for _ in range(rng.randrange(200))).decode("latin-1"),
              lambda: _soup(rng), lambda: _cut_json(rng),
              lambda: rng.choice("{[") * rng.randrange(1, 3000) + rng.choice(["", "]", "}", '"a"'])]
    texts = [(makers[i % len(makers)](), TASKS[i % len(TASKS)], rng.choice([None, 0, 1, 4, 8])) for i in range(1500)]
    t0 = time.perf_counter()
    for text, task, n in texts:
        parse_reply(task, text, n_markers=n)
    out = [("parse 1500 fuzzed replies", time.perf_counter() - t0, 10.0)]
    huge = {"braces": "{" * 100_000, "brackets": "[" * 100_000, "nested": '{"a": [' * 20_000,
            "long string": '{"reason": "' + "x" * 1_000_000, "long number": "7" * 1_000_000,
            "quotes": '"' * 200_000, "repeated prose": "Marker 3 " * 100_000, "keys": '{"angle": 30, ' * 20_000,
            "nul": "\x00" * 500_000}
    for name, text in huge.items():
        worst = max(_median_s(lambda: parse_reply(task, text, n_markers=4), 1) for task in TASKS)
        out.append((f"parse a huge reply ({name}), slowest task", worst, 1.0))
    return out


def rrtstar() -> list[tuple[str, float, float]]:
    from exec_maps import two_rooms

    from wmnav_plan.planning.grid_search import shortest_path_length
    from wmnav_plan.planning.ompl_planner import OMPLPlanner, PlannerConfig

    rooms, start, goal = two_rooms(), (1.0, 1.0), (9.0, 7.0)
    optimum = shortest_path_length(rooms, start, goal)
    out = []
    for name in ("rrtstar", "informed_rrtstar"):
        ratios = [OMPLPlanner(PlannerConfig(planner=name, time_budget=0.2, seed=s)).plan(rooms, start, goal).length
                  / optimum for s in (1, 2, 3)]
        out.append((f"{name} length / optimum within 0.2 s (median of 3 seeds)", statistics.median(ratios), 1.05))
    return out


FIGURES = {"cvm": navigability_and_cvm, "generator": generator, "parsing": parsing, "rrtstar": rrtstar}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default=",".join(FIGURES), help=f"comma-separated subset of {','.join(FIGURES)}")
    args = ap.parse_args(argv)
    names = [n for n in args.only.split(",") if n]
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        print(f"timing_checks: unknown figure(s) {', '.join(unknown)}; known: {', '.join(FIGURES)}", file=sys.stderr)
        return 2
    slow = 0
    for n in names:
        for label, value, aim in FIGURES[n]():
            unit = "" if n == "rrtstar" else " s"
            flag = "ABOVE AIM" if value > aim else "ok"
            slow += value > aim
            print(f"{label:62s} {value:10.4f}{unit}  (aim <= {aim}{unit}) {flag}")
    return 1 if slow else 0


if __name__ == "__main__":
    sys.exit(main())
