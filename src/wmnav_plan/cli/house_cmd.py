"""`wmnav-plan house`: generate a house from a seed or import one (ours or ProcTHOR), write
its JSON and a top-down picture, and print a one-line summary."""

from __future__ import annotations

import argparse
from pathlib import Path

from wmnav_plan.errors import OutputError


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    src.add_argument("--house", help="a house file to import (our JSON or ProcTHOR JSON), or a shipped "
                     "ProcTHOR house by name: procthor:h0007")
    p.add_argument("--rooms", type=int, default=None, help="number of rooms for the generator (1-12)")
    p.add_argument("--out", type=Path, default=Path("house_out"), help="output directory")


def run(args: argparse.Namespace) -> int:
    from wmnav_sim.house.io import HouseError, load_house, save_house
    from wmnav_sim.house.topdown import save_topdown

    if args.house is not None:
        house = load_house(args.house)
    else:
        from wmnav_sim.house.generator import GeneratorConfig, generate_house

        if args.rooms is not None and not 1 <= args.rooms <= 12:
            raise HouseError(f"--rooms must be 1-12, got {args.rooms}")
        house = generate_house(args.seed, GeneratorConfig(n_rooms=args.rooms))
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        save_house(house, args.out / "house.json")
        save_topdown(house, args.out / "topdown.png")
    except OSError as e:
        raise OutputError.of(args.out, e) from None
    cats = ", ".join(house.goal_categories()) or "none"
    print(f"{house.id}: {len(house.rooms)} rooms, {len(house.doors)} doors, {len(house.objects)} objects "
          f"(goal categories: {cats}) -> {args.out}/house.json, {args.out}/topdown.png")
    return 0
