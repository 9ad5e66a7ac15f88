"""VLM replies -> typed results, in three stages (never raising on reply text):

1. strict: the whole reply (surrounding whitespace aside) is one JSON object that conforms to
   the task's schema (`prompts.REPLY_SCHEMAS`; an action also within 0..n_markers);
2. tolerant: JSON-like objects anywhere in the reply (prose, ``` fences, single quotes,
   Python True/False/None, trailing or missing commas, bare keys, cut-off ends), read with
   aliased keys ("Flag", "goal flag", "marker", ...) and loose values ("7", 7.0, "30°",
   "yes", "Marker 3"), then plain-prose patterns ("Subtask: ...", "I choose marker 2");
3. fallback: a fixed value per task (`fallback_value`), counted in `ParseStats`.

A predict reply with some valid directions is tolerant: invalid or missing directions get
FALLBACK_SCORE. The predict fallback is a uniform FALLBACK_SCORE (WMNav picks a random
direction instead): it leaves the choice to the memory and keeps runs deterministic.
"""

from __future__ import annotations

import json
import logging
import math
import re
from dataclasses import dataclass, field
from typing import Any, Literal

from wmnav_plan.vocabulary import PANORAMA_ANGLES
from wmnav_plan.vlm.jsonish import MISSING, as_bool, as_int, as_text, get_key, read_values, walk
from wmnav_plan.vlm.prompts import BOX_SCALE, REPLY_SCHEMAS, reply_schema, schema_errors

log = logging.getLogger(__name__)

ANGLES: tuple[int, ...] = PANORAMA_ANGLES
"""The six panorama directions a predict reply scores, degrees."""
FALLBACK_SCORE = 5
"""Score given to a direction the reply does not score validly (and to all on fallback)."""
FALLBACK_MOVE = -1
"""explore_action fallback: not a marker; the agent makes its fallback move (WMNav: 0.2 m
forward)."""
MAX_REPLY_CHARS = 100_000
"""Only this many leading characters of a reply are examined."""

Status = Literal["strict", "tolerant", "fallback"]
STATUSES: tuple[str, ...] = ("strict", "tolerant", "fallback")


@dataclass(frozen=True)
class PredictParse:
    scores: dict[int, int]
    """Angle (deg, one of ANGLES) -> score 0..10, all six, in ANGLES order."""
    explanations: dict[int, str]
    """Angle -> explanation ("" when none was given)."""


@dataclass(frozen=True)
class PlanParse:
    subtask: str
    """The new subtask ("" on fallback)."""
    goal_flag: bool
    """True when the planner says the goal is in view and should be approached."""


@dataclass(frozen=True)
class ActionParse:
    action: int
    """Marker number 1..n; 0 = turn around (explore) / goal not there (goal); FALLBACK_MOVE."""
    reason: str
    """The model's reason ("" when none was given)."""
    box: tuple[int, int, int, int] | None = None
    """goal_action: the goal's box in the image, (left, top, right, bottom) on the 0..BOX_SCALE
    scale of both axes; None when the reply gives none or an invalid one."""


@dataclass(frozen=True)
class StopParse:
    stop: bool
    """Whether to stop now."""
    reason: str
    """The model's reason ("" when none was given)."""


ParseValue = PredictParse | PlanParse | ActionParse | StopParse


@dataclass(frozen=True)
class ParseOutcome:
    value: ParseValue
    """The parsed (or fallback) result."""
    status: Status
    """"strict", "tolerant" or "fallback"."""
    error: str = ""
    """"" when strict; otherwise why the stricter stages failed (and what was filled in)."""

    @property
    def ok(self) -> bool:
        """True unless the value is the fallback."""
        return self.status != "fallback"


@dataclass
class ParseStats:
    """How many replies of each task ended in each status."""

    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    """Task -> status -> number of replies."""

    def record(self, task: str, status: str) -> None:
        per = self.counts.setdefault(task, {s: 0 for s in STATUSES})
        per[status] = per.get(status, 0) + 1

    def merge(self, other: ParseStats) -> None:
        """Add `other`'s counts to these (in place)."""
        for task, per in other.counts.items():
            for status, n in per.items():
                mine = self.counts.setdefault(task, {s: 0 for s in STATUSES})
                mine[status] = mine.get(status, 0) + n

    def total(self, task: str | None = None, status: str | None = None) -> int:
        """Replies counted, optionally of one task and/or one status."""
        return sum(n for t, per in self.counts.items() if task in (None, t)
                   for s, n in per.items() if status in (None, s))

    def as_dict(self) -> dict[str, dict[str, int]]:
        """A plain copy: task -> {"strict": n, "tolerant": n, "fallback": n}."""
        return {t: {s: per.get(s, 0) for s in STATUSES} for t, per in sorted(self.counts.items())}

    @classmethod
    def from_dict(cls, data: dict[str, dict[str, int]]) -> ParseStats:
        return cls({t: {s: int(n) for s, n in per.items()} for t, per in data.items()})


def fallback_value(task: str) -> ParseValue:
    """The value a task's reply falls back to when it cannot be parsed."""
    if task == "predict":
        return PredictParse({a: FALLBACK_SCORE for a in ANGLES}, {a: "" for a in ANGLES})
    if task == "plan":
        return PlanParse("", False)
    if task == "explore_action":
        return ActionParse(FALLBACK_MOVE, "")
    if task == "goal_action":
        return ActionParse(0, "")
    if task == "stop":
        return StopParse(False, "")
    raise ValueError(f"unknown VLM task {task!r}; known: {sorted(REPLY_SCHEMAS)}")


class _Invalid(Exception):
    """The reply gives an answer, but an invalid one (do not look for another)."""


# -- loose values -----------------------------------------------------------------------------
def _as_score(v: Any) -> int | None:
    """An integer score 0..10 from 7, 7.0, 6.5 (rounded half up), "7", "7/10"; else None."""
    if isinstance(v, str):
        m = re.match(r"\s*(?:score\s*[:=]?\s*)?([-+]?\d{1,6}(?:\.\d{1,6})?)", v, re.I)
        v = float(m.group(1)) if m else None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    s = int(math.floor(v + 0.5))
    return s if 0 <= s <= 10 else None


def _as_angle(v: Any) -> int | None:
    """30, 30.0, "30", "30°", "30 deg", "angle_30" -> 30 when one of ANGLES; else None."""
    if isinstance(v, str) and len(v) > 24:
        return None
    a = as_int(v)
    return a if a in ANGLES else None


_ANGLE_KEYS = frozenset({"angle", "direction", "heading", "deg", "degrees", "angle_deg", "view", "yaw"})
_SCORE_KEYS = frozenset({"score", "value", "rating", "likelihood", "curiosity"})
_REASON_KEYS = frozenset({"explanation", "reason", "reasoning", "why", "description", "rationale"})
_SUBTASK_KEYS = frozenset({"subtask", "sub_task", "new_subtask", "next_subtask", "task"})
_FLAG_KEYS = frozenset({"goal_flag", "flag", "goalflag", "goal_found", "goal_visible", "is_goal"})
_ACTION_KEYS = frozenset({"action", "marker", "choice", "answer", "selected_marker", "chosen_marker",
                           "marker_number", "action_number", "selection", "selected_action"})
_BOX_KEYS = frozenset({"box", "bbox", "bounding_box", "goal_box", "box_2d"})
_STOP_KEYS = frozenset({"stop", "should_stop", "stop_decision", "decision", "done"})


_TURN_AROUND = re.compile(r"\bturn(?:ing)?\s*(?:a)?round\b", re.I)
_SCORE_TEXT = re.compile(r"\s*([-+]?\d{1,6}(?:\.\d{1,6})?)(?:\s*/\s*10)?\s*(?:$|[-:,;.\u2013\u2014(]\s*(.*))", re.S)


# -- per-task readers of parsed values --------------------------------------------------------
def _predict_entries(value: Any, found: dict[int, tuple[int, str]]) -> int:
    """Add the valid (angle -> score, explanation) entries in `value`; returns invalid ones."""
    invalid = 0

    def add(angle: Any, score: Any, why: Any) -> None:
        nonlocal invalid
        a, s = _as_angle(angle), _as_score(score)
        if a is None or s is None:
            invalid += 1
        elif a not in found:
            found[a] = (s, as_text(why))

    for node in walk(value):
        if not isinstance(node, dict):
            continue
        angle = get_key(node, _ANGLE_KEYS)
        if angle is not MISSING:
            add(angle, get_key(node, _SCORE_KEYS), get_key(node, _REASON_KEYS))
            continue
        for k, v in node.items():
            if _as_angle(k) is not None:
                if isinstance(v, dict):
                    add(k, get_key(v, _SCORE_KEYS), get_key(v, _REASON_KEYS))
                elif isinstance(v, str):
                    m = _SCORE_TEXT.match(v)
                    if m:  # "7", "7/10", "7 - an open doorway"; other text is no score
                        add(k, m.group(1), m.group(2))
                elif not isinstance(v, list):
                    add(k, v, "")
    return invalid


def _plan_from(value: Any) -> PlanParse | None:
    for node in walk(value):
        if isinstance(node, dict) and (sub := get_key(node, _SUBTASK_KEYS)) is not MISSING:
            if not isinstance(sub, str):
                raise _Invalid(f"subtask is a {type(sub).__name__}, not text")
            flag = get_key(node, _FLAG_KEYS)
            goal_flag = False if flag is MISSING else as_bool(flag)
            if goal_flag is None:
                raise _Invalid(f"goal flag {flag!r} is not a yes/no")
            return PlanParse(sub.strip(), goal_flag)
    return None


def _action_from(value: Any, n_markers: int | None, turn_around: bool) -> ActionParse | None:
    for node in walk(value):
        if isinstance(node, dict) and (raw := get_key(node, _ACTION_KEYS)) is not MISSING:
            action = 0 if turn_around and isinstance(raw, str) and _TURN_AROUND.search(raw) else as_int(raw)
            box = None if turn_around else as_box(get_key(node, _BOX_KEYS))
            return ActionParse(_check_action(action, raw, n_markers), as_text(get_key(node, _REASON_KEYS)), box)
    return None


def as_box(v: Any) -> tuple[int, int, int, int] | None:
    """(left, top, right, bottom) from four numbers 0..BOX_SCALE (or numeric strings) with
    left < right and top < bottom; else None (a bad box is dropped, the answer kept)."""
    if not isinstance(v, (list, tuple)) or len(v) != 4:
        return None
    out = []
    for x in v:
        if isinstance(x, str):
            try:
                x = float(x.strip())
            except ValueError:
                return None
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            return None
        if not 0 <= x <= BOX_SCALE:
            return None
        out.append(int(round(x)))
    left, top, right, bottom = out
    return (left, top, right, bottom) if left < right and top < bottom else None


def _check_action(action: int | None, raw: Any, n_markers: int | None) -> int:
    if action is None or action < 0 or (n_markers is not None and action > n_markers):
        raise _Invalid(f"action {raw!r} is not a number in 0..{n_markers if n_markers is not None else 'n'}")
    return action


def _stop_from(value: Any) -> StopParse | None:
    for node in walk(value):
        if isinstance(node, dict) and (raw := get_key(node, _STOP_KEYS)) is not MISSING:
            stop = as_bool(raw)
            if stop is None:
                raise _Invalid(f"stop {raw!r} is not a yes/no")
            return StopParse(stop, as_text(get_key(node, _REASON_KEYS)))
    return None


# -- prose ------------------------------------------------------------------------------------
_PROSE_SCORE = re.compile(
    r"(?<![\d.])(30|90|150|210|270|330)[ \t]*(?:°|º|deg(?:rees?)?\b)?[ \t]*(?:\)|\*\*)?[ \t]*[:=\-\u2013\u2014,|]+"
    r"[ \t]*(?:\*\*)?[ \t]*(?:score[ \t]*(?:[:=]|of|is)?[ \t]*)?([-+]?\d{1,6}(?:\.\d{1,6})?)(?:[ \t]*/[ \t]*10)?"
    r"(?![\d.]*[ \t]*(?:°|deg))[ \t.,;:|\-\u2013\u2014)*]*([^\n]*)", re.I)
_PROSE_SUBTASK = re.compile(r"sub[\s_-]*task\W{0,3}\s*[:=\-]\s*[\"'*]*(.+?)[\"'*]*\s*$", re.I | re.M)
_PROSE_FLAG = re.compile(r"\b(?:goal[\s_-]*)?flag\W{0,3}\s*[:=\-]?\s*[\"'*]*(\w+)", re.I)
_PROSE_STOP = re.compile(r"\bstop\W{0,3}\s*[:=]\s*[\"'*]*(\w+)", re.I)
_PROSE_CHOICE = re.compile(
    r"\b(?:action|answer|choos(?:e|ing)|chose|choice|select(?:ed|ing)?|pick(?:ed|ing)?|go(?:ing)? (?:with|for)"
    r"|final)\b[^0-9\n]{0,24}?(?<![\d.])([-+]?\d{1,6})(?![\d.]*\s*(?:markers|options|m\b|°))", re.I)


def _prose(task: str, text: str, n_markers: int | None) -> ParseValue | None:
    """A plan, stop or action answer written as prose, or None."""
    if task == "plan":
        m = _PROSE_SUBTASK.search(text)
        if m is None:
            return None
        flag = _PROSE_FLAG.search(text)
        goal_flag = as_bool(flag.group(1)) if flag else False
        if goal_flag is None:
            raise _Invalid(f"goal flag {flag.group(1)!r} is not a yes/no")
        return PlanParse(m.group(1).strip(), goal_flag)
    if task == "stop":
        m = _PROSE_STOP.search(text)
        stop = as_bool(m.group(1) if m else text)
        return None if stop is None else StopParse(stop, "")
    m = _PROSE_CHOICE.search(text)
    if m is None:
        markers = set(re.findall(r"\bmarker\s*#?\s*(\d{1,6})\b", text, re.I))
        numbers = set(re.findall(r"(?<![\w.])[-+]?\d{1,6}(?![\w.]*\d)", text))
        pick = markers if len(markers) == 1 else numbers if len(numbers) == 1 and len(text) < 400 else None
        if pick is None:
            if task == "explore_action" and _TURN_AROUND.search(text):
                return ActionParse(0, text.strip())
            return None
        raw = pick.pop()
    else:
        raw = m.group(1)
    return ActionParse(_check_action(int(raw), raw, n_markers), text.strip() if len(text) < 400 else "")


def _prose_scores(text: str, found: dict[int, tuple[int, str]]) -> None:
    """Add the "30°: 7 - a hallway" lines of a prose predict reply to `found`."""
    for m in _PROSE_SCORE.finditer(text):
        s = _as_score(m.group(2))
        if s is not None and int(m.group(1)) not in found:
            found[int(m.group(1))] = (s, m.group(3).strip(" \t|*"))


def _predict_value(found: dict[int, tuple[int, str]]) -> PredictParse:
    return PredictParse({a: found.get(a, (FALLBACK_SCORE, ""))[0] for a in ANGLES},
                        {a: found.get(a, (FALLBACK_SCORE, ""))[1] for a in ANGLES})


# -- stages -----------------------------------------------------------------------------------
def _strict(task: str, text: str, n_markers: int | None) -> ParseValue:
    """The value of an exact reply; raises _Invalid saying why it is not one."""
    if len(text) > MAX_REPLY_CHARS:
        raise _Invalid(f"reply longer than {MAX_REPLY_CHARS} characters")
    try:
        obj = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise _Invalid(f"not one JSON object ({exc})") from None
    errors = schema_errors(obj, reply_schema(task, n_markers=n_markers))
    if not errors and task == "predict" and len({d["angle"] for d in obj["directions"]}) != len(ANGLES):
        errors = ["$.directions: an angle appears twice"]
    if errors:
        raise _Invalid("; ".join(errors[:3]))
    if task == "predict":
        return _predict_value({d["angle"]: (d["score"], d["explanation"].strip()) for d in obj["directions"]})
    if task == "plan":
        return PlanParse(obj["subtask"].strip(), obj["goal_flag"])
    if task == "stop":
        return StopParse(obj["stop"], obj["reason"].strip())
    return ActionParse(obj["action"], obj["reason"].strip(), as_box(obj.get("box")))


def _tolerant(task: str, text: str, n_markers: int | None) -> tuple[ParseValue, str]:
    """The value read loosely, with a note on what was filled in; raises _Invalid."""
    found: dict[int, tuple[int, str]] = {}
    invalid = 0
    for candidate in read_values(text):
        if task == "predict":
            invalid += _predict_entries(candidate, found)
            if len(found) == len(ANGLES):
                break
            continue
        value = (_plan_from(candidate) if task == "plan" else _stop_from(candidate) if task == "stop"
                 else _action_from(candidate, n_markers, task == "explore_action"))
        if value is not None:
            return value, ""
    if task == "predict":
        notes = [f"{invalid} invalid direction entries"] if invalid else []
        if not found:
            _prose_scores(text, found)
            notes.append("read from prose")
        if not found:
            raise _Invalid("no valid direction scores found")
        missing = [a for a in ANGLES if a not in found]
        notes += [f"filled {missing} with {FALLBACK_SCORE}"] if missing else []
        return _predict_value(found), "; ".join(notes)
    value = _prose(task, text, n_markers)
    if value is None:
        raise _Invalid("no answer found")
    return value, "read from prose"


def _reply_text(text: Any) -> str:
    if isinstance(text, str):
        return text
    if isinstance(text, (bytes, bytearray)):
        return bytes(text).decode("utf-8", errors="replace")
    return "" if text is None else str(text)


def parse_reply(task: str, text: str, *, n_markers: int | None = None,
                stats: ParseStats | None = None) -> ParseOutcome:
    """Parse one reply of `task` ("predict", "plan", "explore_action", "goal_action", "stop").
    `n_markers` bounds the action tasks' answers (None: any action >= 0). Counts the outcome
    in `stats`. Raises only for an unknown task or a bad n_markers, never for the text."""
    fallback = fallback_value(task)
    if n_markers is not None and (isinstance(n_markers, bool) or not isinstance(n_markers, int) or n_markers < 0):
        raise ValueError(f"n_markers must be an int >= 0 or None, got {n_markers!r}")
    text = _reply_text(text)
    try:
        outcome = ParseOutcome(_strict(task, text, n_markers), "strict")
    except Exception as strict_exc:  # _Invalid, or (a last guard) anything odd text may cause
        try:
            value, note = _tolerant(task, text[:MAX_REPLY_CHARS], n_markers)
            outcome = ParseOutcome(value, "tolerant", "; ".join(filter(None, [f"not strict: {strict_exc}", note])))
        except _Invalid as exc:
            outcome = ParseOutcome(fallback, "fallback", f"not strict: {strict_exc}; not tolerant: {exc}")
        except Exception as exc:  # the reader is bounded; this is a last guard for odd text
            outcome = ParseOutcome(fallback, "fallback", f"not strict: {strict_exc}; reader failed: {exc!r}")
    if outcome.status == "fallback":
        log.info("%s reply unparsable (%s): %.200r", task, outcome.error, text)
    elif outcome.status == "tolerant":
        log.debug("%s reply parsed tolerantly (%s)", task, outcome.error)
    if stats is not None:
        stats.record(task, outcome.status)
    return outcome
