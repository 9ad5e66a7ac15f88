"""The offline VLM's judgement of views: PredictVLM's direction scores and PlanVLM's subtask,
from scene readings (vlm.scene_reading) and the commonsense priors (vlm.priors).

Direction score (predict), per tile:
- 10 when the goal is visible;
- 0 when there is no way on: floor covers less than `no_way_floor_frac` of the lower half;
- 0 when the tile shows the room the robot is in to its boundary (floor ends at walls or
  furniture in at least `seen_empty_enclosed` of the columns), no other room glimpsed
  through an opening, and no object that usually stands near the goal (a tile looking into
  another room keeps a commonsense score: that room is not seen whole from its doorway): a room seen and without the goal (the paper:
  "regions visited and found without the goal get 0");
- otherwise 1 + round(8 L), with L in [0, 1]:
    L = (1 - w_novelty - w_floor) max(here, doorway_discount * doorway)
        + w_novelty * novelty + w_floor * floor
  here: the rooms in view (weighted by pixel fraction) through P(goal | room), blended with
  weight w_object with the best P(goal | object) over the non-goal objects in view;
  doorway: the best P(goal | room) over rooms seen beyond the current one, scaled by how much
  of the view their floor covers (in full from `doorway_full_frac`); novelty: how much of the
  view shows other rooms (same scaling); the current room is the one under the robot in the
  whole panorama (most floor in the tiles' bottom bands), so it does not flip per tile; floor: the lower half's floor fraction (room to move);
  then, with a text history, minus `history_penalty` per recent entry that names the tile's
  room as a place seen (rooms only named beyond a doorway or in a commonsense clause do not
  count; see `seen_rooms`), never below 1, unless the tile also shows a room no recent entry
  names.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, replace

from wmnav_plan.vlm.priors import Priors
from wmnav_plan.vlm.prompt_reading import ROOM_NAMES, ROOM_PATTERNS, rooms_mentioned
from wmnav_plan.vlm.scene_reading import SceneReading

OBJECT_NAMES: dict[str, str] = {
    "tv_monitor": "TV monitor", "plant": "potted plant", "other": "piece of furniture",
}
"""Category -> plain name, where the key is not already one."""

PLURALS: dict[str, str] = {
    "tv_monitor": "TV monitors", "plant": "potted plants", "sofa": "sofas", "chair": "chairs", "bed": "beds",
    "toilet": "toilets",
}
"""Goal category -> plural plain name."""


def object_name(category: str) -> str:
    """The plain name of an object category ("tv_monitor" -> "TV monitor")."""
    return OBJECT_NAMES.get(category, category.replace("_", " "))


def _article(name: str) -> str:
    return ("an " if name[0] in "aeiou" else "a ") + name


def _likely(p: float) -> str:
    return "likely" if p >= 0.6 else "possible" if p >= 0.25 else "unlikely"


def _side(reading: SceneReading) -> str:
    if reading.goal_center is None:
        return ""
    x = reading.goal_center[0] / reading.width
    return " on the left" if x < 1 / 3 else " on the right" if x > 2 / 3 else " ahead"


@dataclass(frozen=True)
class WorldConfig:
    """Weights and thresholds of the direction scores and subtasks."""

    no_way_floor_frac: float = 0.2
    """Score 0 (no way on) below this floor fraction in the lower half (with the default
    camera, a wall across the view closer than about 1.1 m)."""
    unknown_room_likelihood: float = 0.15
    """The room term when no room type is in view."""
    doorway_full_frac: float = 0.15
    """Other rooms whose floor covers this fraction of a view count in full (doorway and
    novelty); less counts in proportion (a sliver through a doorway is weak evidence)."""
    doorway_discount: float = 0.85
    """A likely room seen through a doorway counts this much of being in it."""
    w_object: float = 0.3
    """Weight of the objects in view against the rooms in view."""
    w_novelty: float = 0.05
    """Weight of any other room in view (a new room to explore); small, so that a doorway
    never outscores standing in the room it leads to."""
    glimpse_min_frac: float = 0.002
    """Another room's floor covering at least this fraction of a tile is an opening seen (a
    doorway far off is small): such a tile is never "seen empty"."""
    seen_empty_enclosed: float = 0.9
    """Score 0 for a tile whose floor ends at a boundary in at least this share of columns,
    with no other room glimpsed and no goal (see the module doc)."""
    w_floor: float = 0.05
    """Weight of the free floor in the lower half."""
    history_recent: int = 3
    """How many of the latest history entries count as "recent"."""
    history_penalty: int = 1
    """Score taken off per recent history entry that names the tile's room as seen."""
    history_max_penalty: int = 3
    """Cap of the history penalty."""
    object_lead_prior: float = 0.6
    """An object in view with P(goal | object) at least this is named in the subtask ..."""
    object_lead_support: int = 10
    """... when that prior rests on at least this many rooms holding the object."""


@dataclass(frozen=True)
class Direction:
    """One direction of the predict reply."""

    angle: int
    """Heading of the tile, degrees."""
    score: int
    """0..10."""
    explanation: str
    """What the model "sees" and why it scores so."""


# -- history -------------------------------------------------------------------------------
_BEYOND = re.compile(r"\b(?:doorways?|doors?|openings?|way)\s+(?:in)?to(?:wards)?\s+(?:a|an|the)\s+"
                     r"|\b(?:towards|into)\s+(?:a|an|the)\s+", re.I)
_PRIOR = re.compile(r"\b(?:likely|possible|unlikely|usually|often)\s+(?:found\s+|kept\s+)?in\s+", re.I)


def seen_rooms(entry: str) -> set[str]:
    """Rooms a history entry names as seen or explored: every room named, except those named
    only as the far side of a doorway ("a doorway to a kitchen", "towards the kitchen") or in
    a commonsense clause ("beds are likely in bedrooms")."""
    kept = entry
    for pat in ROOM_PATTERNS.values():
        for lead in (_BEYOND, _PRIOR):
            kept = re.sub(r"(?:" + lead.pattern + r")(?:" + pat.pattern + r")", " ", kept, flags=re.I)
    return set(rooms_mentioned(kept))


def recent_room_counts(entries: list[str], recent: int) -> Counter[str]:
    """Room type -> how many of the last `recent` history entries name it as seen."""
    counts: Counter[str] = Counter()
    for e in entries[-recent:] if recent > 0 else []:
        counts.update(seen_rooms(e))
    return counts


# -- predict -------------------------------------------------------------------------------
def likelihood_terms(reading: SceneReading, priors: Priors, cfg: WorldConfig) -> dict[str, float]:
    """The terms of L (here, doorway, novelty, floor), each in [0, 1]."""
    g = reading.goal
    total = sum(reading.room_frac.values())
    room = (sum(f * priors.room(r, g) for r, f in reading.room_frac.items()) / total if total > 0
            else cfg.unknown_room_likelihood)
    objs = [o for o in reading.object_frac if o != g]
    here = room if not objs else (1 - cfg.w_object) * room + cfg.w_object * max(priors.obj(o, g) for o in objs)
    others = reading.other_rooms if reading.current_room is not None else {}
    scale = {r: min(1.0, f / cfg.doorway_full_frac) for r, f in others.items()}
    door = max((priors.room(r, g) * s for r, s in scale.items()), default=0.0)
    novelty = min(1.0, sum(others.values()) / cfg.doorway_full_frac)
    return {"here": here, "doorway": door, "novelty": novelty, "floor": reading.lower_floor_frac}


def commonsense_score(reading: SceneReading, priors: Priors, cfg: WorldConfig) -> int:
    """1..9 from the likelihood terms."""
    t = likelihood_terms(reading, priors, cfg)
    lik = ((1.0 - cfg.w_novelty - cfg.w_floor) * max(t["here"], cfg.doorway_discount * t["doorway"])
           + cfg.w_novelty * t["novelty"] + cfg.w_floor * t["floor"])
    return int(min(9, max(1, 1 + round(8.0 * min(1.0, max(0.0, lik))))))


def describe(reading: SceneReading, priors: Priors) -> str:
    """ "I see ...; <goals> are <likely> in <rooms>." for a tile without the goal."""
    g = reading.goal
    things = []
    here = reading.current_room or reading.dominant_room
    if here is not None:
        name = ROOM_NAMES[here]
        things.append(_article(f"{name} floor") if here in reading.floor_room_frac else f"{name} walls")
    others = sorted((r for r in reading.other_rooms if r != here), key=lambda r: -reading.room_frac[r])[:2]
    things += [f"a doorway to {_article(ROOM_NAMES[r])}" for r in others]
    objs = sorted((o for o in reading.object_frac if o != g), key=lambda o: -reading.object_frac[o])[:2]
    things += [_article(object_name(o)) for o in objs]
    if not things:
        return f"Nothing recognisable; a {object_name(g)} could be anywhere beyond."
    seen = ", ".join(things[:-1]) + (" and " if len(things) > 1 else "") + things[-1]
    rooms = [r for r in ([here] if here else []) + others]
    if rooms:
        best = max(rooms, key=lambda r: priors.room(r, g))
        why = f"{PLURALS[g]} are {_likely(priors.room(best, g))} in {ROOM_NAMES[best]}s"
    else:
        best_o = max(objs, key=lambda o: priors.obj(o, g))
        why = f"{PLURALS[g]} are {_likely(priors.obj(best_o, g))} near {object_name(best_o)}s"
    return f"I see {seen}; {why}."


def predict_direction(angle: int, reading: SceneReading, priors: Priors, cfg: WorldConfig,
                      recent_rooms: Counter[str] | None = None) -> Direction:
    """Score and explain one tile."""
    g = reading.goal
    if reading.goal_visible:
        if reading.goal_center is None:
            return Direction(angle, 10, f"I see a {object_name(g)} in this direction.")
        pct = 100 * reading.goal_frac
        return Direction(angle, 10, f"I see a {object_name(g)}{_side(reading)} "
                                    f"({pct:.0f}% of the view)." if pct >= 1 else
                                    f"I see part of a {object_name(g)}{_side(reading)}, small in the view.")
    if reading.lower_floor_frac < cfg.no_way_floor_frac:
        what = reading.lower_blocker
        if what is None:
            return Direction(angle, 0, "No floor to move on in this direction.")
        what = "a wall" if what == "wall" else _article(object_name(what))
        return Direction(angle, 0, f"{what[0].upper() + what[1:]} close ahead; no floor to move on.")
    glimpsed = [r for r, f in reading.floor_room_frac.items()
                if r != reading.current_room and cfg.glimpse_min_frac <= f < 0.5 * reading.floor_frac]
    in_own_room = reading.dominant_room is None or reading.dominant_room == reading.current_room
    if (in_own_room and reading.enclosed >= cfg.seen_empty_enclosed and not glimpsed
            and not _object_lead(reading, priors, cfg)):
        room = reading.dominant_room
        where = f"The {ROOM_NAMES[room]}" if room else "The room"
        return Direction(angle, 0, f"{where} is seen to its walls this way and holds no {object_name(g)}; "
                                   f"no opening leads on.")
    score = commonsense_score(reading, priors, cfg)
    text = describe(reading, priors)
    room = reading.dominant_room
    if recent_rooms and room is not None and recent_rooms[room] > 0 and all(
            recent_rooms[r] > 0 for r in reading.other_rooms):
        penalty = min(cfg.history_max_penalty, cfg.history_penalty * recent_rooms[room])
        score = max(1, score - penalty)
        text += f" The {ROOM_NAMES[room]} was explored recently."
    return Direction(angle, score, text)


def _object_lead(reading: SceneReading, priors: Priors, cfg: WorldConfig) -> list[str]:
    """Non-goal objects in view that usually stand near the goal (well-supported priors)."""
    g = reading.goal
    return [o for o in reading.object_frac if o != g and priors.obj(o, g) >= cfg.object_lead_prior
            and priors.object_support(o) >= cfg.object_lead_support]


def with_current_room(readings: list[SceneReading]) -> list[SceneReading]:
    """The readings of a panorama's tiles with one current room: the room with most floor in
    the tiles' bottom bands together (the floor around the robot)."""
    total: Counter[str] = Counter()
    for r in readings:
        total.update(r.bottom_room_frac)
    current = max(total, key=total.__getitem__) if total else None
    return [replace(r, current_room=current) for r in readings]


# -- plan ----------------------------------------------------------------------------------
def plan_subtask(reading: SceneReading, priors: Priors, cfg: WorldConfig,
                 previous: str | None) -> tuple[str, bool]:
    """(subtask, goal_flag): go to the goal when visible; else through a doorway towards the
    most promising room in view, or explore it; keep `previous` when nothing better shows (no
    room in view, no way on, or the previous subtask already names that room in the same
    way)."""
    g = reading.goal
    if reading.goal_visible:
        return f"go to the {object_name(g)}{_side(reading)}", True
    rooms = dict(reading.room_frac)
    blocked = reading.lower_floor_frac < cfg.no_way_floor_frac
    if not rooms or (blocked and previous):
        return previous or "look around for a way into another room", False
    best = max(rooms, key=lambda r: (priors.room(r, g), rooms[r]))
    through = reading.current_room is not None and best != reading.current_room
    prev_rooms = rooms_mentioned(previous) if previous else []
    if previous and prev_rooms and prev_rooms[0] == best and bool(_BEYOND.search(previous)) == through:
        return previous, False
    if through:
        return f"go through the doorway towards the {ROOM_NAMES[best]}", False
    lead = _object_lead(reading, priors, cfg)
    if lead:
        o = max(lead, key=lambda x: priors.obj(x, g))
        return f"explore the {ROOM_NAMES[best]} around the {object_name(o)}", False
    return f"explore the {ROOM_NAMES[best]}", False
