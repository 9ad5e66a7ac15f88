"""Reading the few machine-readable facts the offline VLM takes from a prompt's text (the
templates of the package wmnav_prompts):

- `Goal category: <key>` (every prompt);
- `Layout: RxC mosaic, angles a b c ... (row-major)` (predict prompts);
- the previous subtask: the line after "previous subtask was:" (plan.txt), or an inline
  `Previous subtask: ...`; `Current subtask: ...` (explore_action, stop);
- the text history (predict_text_image): the non-empty lines after a header line that ends
  in ":" and mentions "earlier steps" or "history", up to the next blank line (an empty
  history leaves the line after the header blank);
- the scale of a map image (predict_text_image's image 2): "covers S m x S m".
Room types are recognised in free text by their plain names ("living room", "hallway", ...).
"""

from __future__ import annotations

import re

from wmnav_plan.vlm.errors import VLMUnreadableRequest
from wmnav_plan.vocabulary import GOAL_CATEGORIES, ROOM_NAMES

ROOM_PATTERNS: dict[str, re.Pattern[str]] = {
    "bedroom": re.compile(r"\bbed[ _]?rooms?\b", re.I),
    "bathroom": re.compile(r"\bbath[ _]?rooms?\b|\btoilets? rooms?\b", re.I),
    "kitchen": re.compile(r"\bkitchens?\b", re.I),
    "living_room": re.compile(r"\bliving[ _]?rooms?\b|\blounges?\b", re.I),
    "dining_room": re.compile(r"\bdining[ _]?rooms?\b", re.I),
    "hallway": re.compile(r"\bhall(?:way)?s?\b|\bcorridors?\b", re.I),
}
"""Room type -> how it is written in free text."""

_NONE_VALUES = {"", "none", "(none)", "n/a", "-", "null", "no subtask yet", "nothing yet"}


def goal_category(prompt: str) -> str:
    """The key on the `Goal category:` line. Raises VLMUnreadableRequest when missing or unknown."""
    m = re.search(r"^\s*Goal category:\s*(\S+)\s*$", prompt, re.M)
    if m is None:
        raise VLMUnreadableRequest("the prompt has no 'Goal category: <category>' line")
    goal = m.group(1)
    if goal not in GOAL_CATEGORIES:
        raise VLMUnreadableRequest(f"unknown goal category {goal!r} in the prompt; known: {list(GOAL_CATEGORIES)}")
    return goal


def mosaic_layout(prompt: str) -> tuple[int, int, list[int]]:
    """(rows, cols, angles row-major) from the `Layout:` line. Raises VLMUnreadableRequest when the line
    is missing or its angle count does not fill the grid."""
    m = re.search(r"^\s*Layout:\s*(\d+)\s*x\s*(\d+)\s+mosaic,\s*angles\s+([\d\s]+?)\s*\(row-major\)", prompt,
                  re.M | re.I)
    if m is None:
        raise VLMUnreadableRequest("the predict prompt has no 'Layout: RxC mosaic, angles ... (row-major)' line")
    rows, cols = int(m.group(1)), int(m.group(2))
    angles = [int(a) for a in m.group(3).split()]
    if rows < 1 or cols < 1 or len(angles) != rows * cols:
        raise VLMUnreadableRequest(f"layout {rows}x{cols} does not match its {len(angles)} angles")
    return rows, cols, angles


def _clean(value: str) -> str | None:
    value = value.strip().strip('"\u201c\u201d\'').strip().rstrip(".").strip()
    return None if value.lower() in _NONE_VALUES else value


def previous_subtask(prompt: str) -> str | None:
    """The previous subtask, or None when the prompt has none (or says none)."""
    lines = prompt.splitlines()
    for k, line in enumerate(lines):
        m = re.search(r"previous subtask(?: was)?\s*[:=]\s*(.*)$", line, re.I)
        if m is None:
            continue
        value = m.group(1)
        if not value.strip():
            value = next((x for x in lines[k + 1:] if x.strip()), "")
        return _clean(value)
    return None


def current_subtask(prompt: str) -> str | None:
    """The `Current subtask:` (or `Subtask:`) value, or None."""
    m = re.search(r"^\s*(?:current\s+)?subtask\s*:\s*(.*)$", prompt, re.M | re.I)
    return _clean(m.group(1)) if m else None


def history_entries(prompt: str) -> list[str]:
    """The text history's entries (one per non-empty line), oldest first; [] without one."""
    lines = prompt.splitlines()
    for k, line in enumerate(lines):
        s = line.strip().lower()
        if s.endswith(":") and ("earlier step" in s or "history" in s):
            entries = []
            for x in lines[k + 1:]:
                if not x.strip():
                    break
                entries.append(x.strip())
            return [e for e in entries if _clean(e) is not None]
    return []


def map_span(prompt: str) -> float | None:
    """The side of the square a map image covers, metres ("... covers 12 m x 12 m ..."), or
    None when the prompt gives none."""
    m = re.search(r"\bcovers\s+(\d+(?:\.\d+)?)\s*m\s*x\s*\d+(?:\.\d+)?\s*m\b", prompt, re.I)
    return float(m.group(1)) if m else None


def rooms_mentioned(text: str) -> list[str]:
    """Room types named in `text`, in order of first mention."""
    found = []
    for room, pat in ROOM_PATTERNS.items():
        m = pat.search(text)
        if m:
            found.append((m.start(), room))
    return [r for _, r in sorted(found)]
