"""Commonsense priors of the offline VLM: P(goal | room type) and P(goal | object seen).

Source: computed by bench/make_priors.py from the 60 shared ProcTHOR houses (allenai/procthor,
Apache-2.0): add-one smoothed presence probabilities over rooms, objects assigned to the room
polygon that contains them; plants, dining rooms and hallways (absent there) carry
hand-set commonsense values. The table and its provenance ship as
wmnav_plan/vlm/data/priors.json.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
from dataclasses import dataclass
from pathlib import Path

from wmnav_plan.vocabulary import GOAL_CATEGORIES, ROOM_TYPES

UNKNOWN_PRIOR = 0.1
"""P(goal | a room type or object category the table lacks): low, non-zero."""


@dataclass(frozen=True)
class Priors:
    """Lookup of the two prior tables."""

    room_table: dict[str, dict[str, float]]
    """room type -> goal category -> P(goal in a room of that type)."""
    object_table: dict[str, dict[str, float]]
    """object category -> goal category -> P(goal in a room that holds that object)."""
    provenance: dict
    """Where the numbers come from (source, method, counts, date)."""

    def room(self, room_type: str, goal: str) -> float:
        """P(goal | room type)."""
        return float(self.room_table.get(room_type, {}).get(goal, UNKNOWN_PRIOR))

    def obj(self, category: str, goal: str) -> float:
        """P(goal | an object of `category` is in view); 1 for the goal itself."""
        if category == goal:
            return 1.0
        return float(self.object_table.get(category, {}).get(goal, UNKNOWN_PRIOR))

    def object_support(self, category: str) -> int:
        """How many rooms holding `category` the object priors rest on (0 when unknown)."""
        return int(self.provenance.get("rooms_with_object", {}).get(category, 0))

    def best_room(self, goal: str) -> str:
        """The room type where `goal` is most likely."""
        return max(self.room_table, key=lambda r: self.room(r, goal))


def _check(table: dict) -> None:
    for key in ("room", "object", "provenance"):
        if key not in table:
            raise ValueError(f"priors table lacks {key!r}")
    for part in ("room", "object"):
        for row, probs in table[part].items():
            for goal in GOAL_CATEGORIES:
                p = probs.get(goal)
                if not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
                    raise ValueError(f"priors {part}[{row!r}][{goal!r}] = {p!r} is not a probability")


def load_priors(path: Path | None = None) -> Priors:
    """The priors from `path` (a priors.json), or the packaged table when None. Raises
    ValueError for a malformed table."""
    if path is None:
        return _packaged()
    return _from_text(Path(path).read_text(encoding="utf-8"))


def _from_text(text: str) -> Priors:
    table = json.loads(text)
    _check(table)
    return Priors(room_table=table["room"], object_table=table["object"], provenance=table["provenance"])


@functools.cache
def _packaged() -> Priors:
    text = importlib.resources.files("wmnav_plan.vlm.data").joinpath("priors.json").read_text(encoding="utf-8")
    return _from_text(text)
