"""Import every shared ProcTHOR house and tabulate what the importer made of it.

Usage: python bench/procthor_import.py [--houses DIR] [--repeat N]

Prints one row per house (rooms, objects, goal categories present, repairs and warnings) and a
summary: clean imports, imports with repairs (by kind), rejections (with the reason) and the
median import time (JSON already parsed; the best of --repeat runs per house).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import Counter
from pathlib import Path

from wmnav_sim.house.model import GOAL_CATEGORIES, HouseError
from wmnav_sim.house.procthor import import_procthor_with_report
from wmnav_sim.house.shipped import shipped_dir

DEFAULT_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "procthor" / "houses"
SHORT = {"chair": "ch", "bed": "bd", "plant": "pl", "toilet": "to", "tv_monitor": "tv", "sofa": "so"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--houses", type=Path, default=DEFAULT_DIR if DEFAULT_DIR.is_dir() else shipped_dir(),
                    help="directory of ProcTHOR house JSON files (default: the 60 shared houses, else the 8 "
                         "shipped with wmnav_sim)")
    ap.add_argument("--repeat", type=int, default=3, help="timing runs per house (best is kept)")
    args = ap.parse_args()
    files = sorted(args.houses.glob("*.json"))
    if not files:
        raise SystemExit(f"no house JSON files in {args.houses}")

    times: list[float] = []
    clean, repaired, rejected = [], Counter(), []
    kinds: Counter[str] = Counter()
    warned: Counter[str] = Counter()
    small_doors = n_doors = 0
    small_regions: list[str] = []
    print(f"{'house':8s} {'rooms':>5s} {'objs':>4s} {'goals':17s} {'reach m2':>8s}  repairs / warnings")
    for path in files:
        raw = json.loads(path.read_text())
        best, result = float("inf"), None
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            try:
                result = import_procthor_with_report(raw, house_id=path.stem, source_path=str(path))
            except HouseError as e:
                result = e
            best = min(best, time.perf_counter() - t0)
        times.append(best)
        if isinstance(result, HouseError):
            rejected.append((path.stem, str(result)))
            print(f"{path.stem:8s} {len(raw['rooms']):5d} {'-':>4s} {'-':17s} {'-':>8s}  REJECTED: {result}")
            continue
        house, rep = result
        n_doors += len(house.doors)
        small_doors += len(rep.narrow_doors)
        goals = " ".join(SHORT[c] for c in GOAL_CATEGORIES if c in house.goal_categories())
        notes = rep.repairs() + rep.warnings()
        print(f"{path.stem:8s} {len(house.rooms):5d} {len(house.objects):4d} {goals:17s} "
              f"{rep.reachable_area:8.1f}  {'; '.join(notes) if notes else 'clean'}")
        if rep.reachable_area < 5.0:
            small_regions.append(f"{path.stem} ({rep.reachable_area:.1f})")
        if rep.clean:
            clean.append(path.stem)
        for line in rep.repairs():
            kinds[line.split(":")[0] if ":" in line else " ".join(line.split()[:2])] += 1
            repaired[path.stem] += 1
        for line in rep.warnings():
            warned[line.split(":")[0]] += 1

    n = len(files)
    only_warned = n - len(clean) - len(repaired) - len(rejected)
    print()
    print(f"houses: {n}")
    print(f"  clean (no repair, no warning): {len(clean)}")
    print(f"  with repairs: {len(repaired)}  ({', '.join(f'{k}: {v}' for k, v in sorted(kinds.items()))})")
    print(f"  warnings only: {only_warned}  (houses with a warning of each kind: "
          f"{', '.join(f'{k}: {v}' for k, v in sorted(warned.items()))})")
    reasons = Counter(msg.split(": ", 2)[-1].split(" (")[0] for _, msg in rejected)
    print(f"  rejected: {len(rejected)}  ({', '.join(h for h, _ in rejected)}; "
          f"{'; '.join(f'{r} x{c}' for r, c in reasons.items())})")
    print(f"start regions under 5 m^2: {', '.join(small_regions) or 'none'}")
    print(f"doors: {n_doors} in imported houses, {small_doors} narrower than 0.9 m")
    print(f"import time: median {statistics.median(times) * 1e3:.1f} ms, max {max(times) * 1e3:.1f} ms "
          f"(best of {args.repeat}, JSON parsed beforehand)")


if __name__ == "__main__":
    main()
