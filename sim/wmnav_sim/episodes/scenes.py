"""Scene ids of episodes and the houses they name.

A scene_id is "gen:<seed>" (a house from `wmnav_sim.house.generator.generate_house` with that
integer seed), "procthor:<name>" (a ProcTHOR house shipped with wmnav_sim, see
`wmnav_sim.house.shipped`), or a house file path relative to the directory of the episodes
file, with "/" separators (our house JSON or ProcTHOR JSON, read by `io.load_house`).
"""

from __future__ import annotations

import os
from pathlib import Path

from wmnav_sim.house.io import load_house
from wmnav_sim.house.model import House, HouseError
from wmnav_sim.house.shipped import expand_ref, is_shipped_ref

from .model import EpisodeError

GEN_PREFIX = "gen:"


def generated_house(seed: int) -> House:
    """The generator's house for `seed`; EpisodeError if the generator is not installed."""
    try:
        from wmnav_sim.house.generator import generate_house  # lazy: written in parallel, heavy
    except ModuleNotFoundError as e:
        if e.name not in ("wmnav_sim.house.generator",):
            raise
        raise EpisodeError("the house generator (wmnav_sim.house.generator) is not available") from None
    return generate_house(int(seed))


def gen_scene_id(seed: int) -> str:
    return f"{GEN_PREFIX}{int(seed)}"


def file_scene_id(house_path: str | Path, dataset_path: str | Path) -> str:
    """scene_id of a house file: its path relative to the dataset file's directory (a shipped
    house's "procthor:<name>" as it is)."""
    if is_shipped_ref(house_path):
        return str(house_path)
    base = Path(dataset_path).resolve().parent
    return Path(os.path.relpath(Path(house_path).resolve(), base)).as_posix()


def resolve_scene(scene_id: str, dataset_path: str | Path) -> House:
    """The house a scene_id names (see module docstring). Raises EpisodeError for a malformed
    "gen:" id or a missing generator, HouseError for a missing or bad house file."""
    if scene_id.startswith(GEN_PREFIX):
        text = scene_id[len(GEN_PREFIX):]
        try:
            seed = int(text)
        except ValueError:
            raise EpisodeError(f"scene_id {scene_id!r}: expected gen:<integer seed>") from None
        return generated_house(seed)
    if is_shipped_ref(scene_id):
        return load_house(scene_id)
    return load_house(Path(dataset_path).resolve().parent / scene_id)


def house_files(paths: list[str | Path]) -> list[tuple[Path | str, bool]]:
    """House files from file paths and directories (their *.json, sorted by name), in the
    order given, each with whether it was found in a directory; "procthor:" stands for the
    directory of the shipped houses (its items stay "procthor:<name>" references) and
    "procthor:<name>" for one file. Duplicates dropped. Raises HouseError for a missing path,
    an unknown shipped name or a directory without *.json."""
    out: list[tuple[Path | str, bool]] = []
    seen: set[Path | str] = set()
    for p in paths:
        if is_shipped_ref(p):
            refs = expand_ref(str(p))
            for ref in refs:
                if ref not in seen:
                    seen.add(ref)
                    out.append((ref, refs != [str(p)]))
            continue
        p = Path(p)
        if p.is_dir():
            found = sorted(p.glob("*.json"))
            if not found:
                raise HouseError(f"{p}: directory has no *.json house files")
            items = [(f, True) for f in found]
        elif p.exists():
            items = [(p, False)]
        else:
            raise HouseError(f"{p}: no such file or directory")
        for f, in_dir in items:
            r = f.resolve()
            if r not in seen:
                seen.add(r)
                out.append((f, in_dir))
    return out
