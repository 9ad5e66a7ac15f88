"""Time ObjectNav episode generation per house.

    python bench/episodes_timing.py [--generated N] [--procthor N] [--per-house K] [--seed S]

Uses generated houses when `wmnav_sim.house.generator` exists and the shared ProcTHOR houses
(../shared/procthor/houses beside the checkout; else the 8 shipped with wmnav_sim) when the importer (`wmnav_sim.house.procthor`) exists.
Per house it times loading/generating the house and `generate_episodes` (nav grid, goal
regions, view points, sampling), then prints medians and the 90th percentiles, seconds.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

import numpy as np

from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
from wmnav_sim.episodes.scenes import gen_scene_id, generated_house
from wmnav_sim.house.io import load_house
from wmnav_sim.house.model import HouseError

PROCTHOR = Path(__file__).resolve().parents[2] / "shared" / "procthor" / "houses"


def _have(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def _bench(name: str, make, ids: list, config: EpisodeConfig) -> None:
    t_house, t_eps, n_eps, skipped, cells, rejected = [], [], [], 0, [], 0
    for k in ids:
        t0 = time.perf_counter()
        try:
            scene_id, house = make(k)
        except HouseError:
            rejected += 1
            continue
        t1 = time.perf_counter()
        ds = generate_episodes([(scene_id, house)], config)
        t2 = time.perf_counter()
        t_house.append(t1 - t0)
        t_eps.append(t2 - t1)
        n_eps.append(len(ds.episodes))
        skipped += len(ds.skipped)
        xmin, ymin, xmax, ymax = house.bounds()
        cells.append((xmax - xmin + 1.0) * (ymax - ymin + 1.0) / config.resolution ** 2)
    print(f"{name}: {len(ids)} houses ({rejected} rejected by the loader), {sum(n_eps)} episodes, {skipped} skipped, "
          f"grid median {np.median(cells) / 1e3:.0f}k cells")
    for label, t in [("house load/generate", t_house), ("generate_episodes", t_eps)]:
        print(f"  {label:20s} median {np.median(t):.3f} s   p90 {np.percentile(t, 90):.3f} s   max {max(t):.3f} s")
    print(f"  per episode          median {np.median(np.array(t_eps) / np.maximum(n_eps, 1)) * 1e3:.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generated", type=int, default=20, help="generated houses to time (default 20)")
    ap.add_argument("--procthor", type=int, default=60, help="ProcTHOR houses to time (default 60)")
    ap.add_argument("--per-house", type=int, default=10, help="episodes per house (default 10)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    config = EpisodeConfig(per_house=args.per_house, seed=args.seed)
    ran = False
    if _have("wmnav_sim.house.generator") and args.generated > 0:
        _bench("generated", lambda s: (gen_scene_id(s), generated_house(s)), list(range(args.generated)), config)
        ran = True
    from wmnav_sim.house.shipped import shipped_dir

    files = sorted((PROCTHOR if PROCTHOR.is_dir() else shipped_dir()).glob("h*.json"))[:args.procthor]
    if _have("wmnav_sim.house.procthor") and files:
        _bench("procthor", lambda p: (p.name, load_house(p)), files, config)
        ran = True
    if not ran:
        print("neither the house generator nor the ProcTHOR importer is available: nothing to time")


if __name__ == "__main__":
    main()
