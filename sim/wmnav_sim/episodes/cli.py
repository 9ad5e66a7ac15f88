"""The `wmnav-plan episodes` sub-command: sample ObjectNav episodes into a Habitat json.gz.

    wmnav-plan episodes --generate N --seed S --out eps.json.gz
    wmnav-plan episodes --houses DIR_OR_FILE... [--per-house K] [--categories chair bed] --out eps.json.gz

Generated houses use seeds derived from S (numpy SeedSequence(S), N 32-bit words) and get
scene_id "gen:<seed>"; house files get their path relative to the output file. Bad input
(a missing or malformed house file given by name, an unknown category, no reachable goal in
any house, an unwritable output) raises a UserError, which `wmnav-plan` (and `main` here)
prints as one line on stderr, exit 2. A house that yields
no episodes, a valid house the ProcTHOR importer rejects for having no reachable goal (named
or found in a directory alike), any file found in a directory that cannot be loaded, or a
seed the generator fails on, is skipped with a warning line and listed under the file's
wmnav.skipped. Also runnable as `python -m wmnav_sim.episodes.cli`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from wmnav_plan.errors import UserError
from wmnav_sim.house.io import load_house
from wmnav_sim.house.model import GOAL_CATEGORIES, House, HouseError, NoReachableGoalError

from .generate import EpisodeConfig, generate_episodes
from .habitat_format import save_dataset
from .scenes import file_scene_id, gen_scene_id, generated_house, house_files

PROG = "wmnav-plan episodes"


class EpisodesCommandError(UserError):
    """A bad argument of the episodes command (an output path, a count, a seed)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the episodes options to a (sub-)parser."""
    parser.add_argument("--generate", type=int, metavar="N", help="number of generated houses")
    parser.add_argument("--seed", type=int, default=0, help="seed of house seeds and episode sampling (default 0)")
    parser.add_argument("--houses", nargs="+", metavar="PATH",
                        help="house JSON files (ours or ProcTHOR) or directories of *.json; procthor:h0007 names a "
                             "shipped ProcTHOR house, procthor: all of them")
    parser.add_argument("--per-house", type=int, default=10, metavar="K", help="episodes per house (default 10)")
    parser.add_argument("--categories", nargs="+", metavar="CAT",
                        help=f"goal categories to use (default all: {' '.join(GOAL_CATEGORIES)})")
    parser.add_argument("--out", required=True, metavar="FILE", help="output episodes file (.json.gz)")


def house_seeds(seed: int, n: int) -> list[int]:
    """The generator seeds of `--generate n --seed seed`."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(n, dtype=np.uint32)]


def run(args: argparse.Namespace) -> int:
    """Run the sub-command; 0 on success. Bad input raises a UserError (HouseError,
    EpisodeError or EpisodesCommandError), which `wmnav-plan` prints as one line (exit 2)."""
    out = Path(args.out)
    if not out.name.endswith(".json.gz"):
        raise EpisodesCommandError(f"{out}: output file must end in .json.gz")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise EpisodesCommandError(f"{out}: cannot write (directory {parent} does not exist)")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise EpisodesCommandError(f"{out}: cannot write (permission denied)")
    if args.generate is None and not args.houses:
        raise EpisodesCommandError("give --generate N and/or --houses PATH...")
    if args.generate is not None and args.generate < 1:
        raise EpisodesCommandError(f"--generate must be >= 1, got {args.generate}")
    if args.seed < 0:
        raise EpisodesCommandError(f"--seed must be >= 0, got {args.seed}")
    config = EpisodeConfig(per_house=args.per_house, seed=args.seed,
                           categories=tuple(args.categories) if args.categories else None)

    houses: list[tuple[str, House]] = []
    unloadable: dict[str, str] = {}
    if args.generate is not None:
        for s in house_seeds(args.seed, args.generate):
            try:
                houses.append((gen_scene_id(s), generated_house(s)))
            except HouseError as e:  # the generator gave up on this seed: not bad input
                unloadable[gen_scene_id(s)] = str(e)
    for path, in_dir in house_files(args.houses or []):
        try:
            houses.append((file_scene_id(path, out), load_house(path)))
        except HouseError as e:
            # a valid house without a reachable goal is skipped whether named or found in a
            # directory (users glob); a missing or malformed file named on the command line is an error
            if not in_dir and not isinstance(e, NoReachableGoalError):
                raise
            unloadable[file_scene_id(path, out)] = str(e)
    ds = generate_episodes(houses, config)
    ds.skipped.update(unloadable)

    if not ds.episodes:
        first = next(iter(ds.skipped.items()), ("", "no episodes"))
        raise EpisodesCommandError(f"no reachable goal in any of the {len(houses) + len(unloadable)} house(s), "
                                   f"nothing written (first: {first[0]}: {first[1]})")
    for scene_id, why in ds.skipped.items():
        print(f"{PROG}: warning: skipping {scene_id}: {why}", file=sys.stderr)
    ds.meta["command"] = {
        "generate": args.generate, "seed": args.seed, "per_house": args.per_house,
        "categories": list(config.categories) if config.categories else None,
        "houses": [sid for sid, _ in houses if not sid.startswith("gen:")],
    }
    try:
        save_dataset(ds, out)
    except OSError as e:
        raise EpisodesCommandError(f"{out}: cannot write ({e.strerror or e})") from None
    total = len(houses) + len(unloadable)
    print(f"wrote {len(ds.episodes)} episodes from {total - len(ds.skipped)} of {total} houses to {out}"
          + (f" ({len(ds.notes)} notes in its wmnav.notes)" if ds.notes else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    """As `wmnav-plan episodes ARGV`: a bad input's one line on stderr and exit code 2."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    add_arguments(parser)
    try:
        return run(parser.parse_args(argv))
    except UserError as e:
        print(e.line(PROG), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
