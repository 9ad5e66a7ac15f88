"""The ProcTHOR houses shipped with wmnav_sim (package data, Apache-2.0: see
`wmnav_sim/data/procthor_houses/NOTICE.md`), addressed by name.

A reference is "procthor:<name>" (e.g. "procthor:h0007") for one house, or "procthor:" for all
of them, in name order. `io.load_house` accepts a reference wherever it accepts a path, so
`wmnav-plan house --house procthor:h0007`, `wmnav-plan run --house procthor:h0000` and the
scene_id "procthor:h0003" of an episodes file work on a fresh install.
"""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path

from .model import HouseError

PREFIX = "procthor:"
"""Prefix of a reference to a shipped house."""


def _dir() -> Traversable:
    return files("wmnav_sim") / "data" / "procthor_houses"


def shipped_dir() -> Path:
    """The directory of the shipped house files, for tools that read a directory of ProcTHOR
    JSON (the benchmarks; wmnav_sim is installed as plain files, not zipped)."""
    return Path(str(_dir()))


def is_shipped_ref(ref: object) -> bool:
    """Whether `ref` (a str or path) is a "procthor:..." reference rather than a file path."""
    return str(ref).startswith(PREFIX)


def shipped_names() -> list[str]:
    """Names of the shipped houses, sorted ("h0000", ...)."""
    return sorted(f.name.removesuffix(".json") for f in _dir().iterdir() if f.name.endswith(".json"))


def expand_ref(ref: str) -> list[str]:
    """The references a "procthor:..." reference stands for: all shipped houses for
    "procthor:", else the one given (checked). Raises HouseError for an unknown name."""
    name = ref[len(PREFIX):]
    if not name:
        return [PREFIX + n for n in shipped_names()]
    if name not in shipped_names():
        raise HouseError(f"{ref}: no such shipped house (shipped: {', '.join(shipped_names())}; "
                         f"{PREFIX} names them all)")
    return [ref]


def shipped_house_text(ref: str) -> str:
    """The JSON text of the shipped house `ref` ("procthor:<name>"); HouseError if unknown."""
    refs = expand_ref(ref)
    if refs != [ref]:
        raise HouseError(f"{ref}: names all the shipped houses; give one, e.g. {refs[0]}")
    return (_dir() / f"{ref[len(PREFIX):]}.json").read_text()
