"""Aggregating evaluation episodes (the rows of an eval's episodes.jsonl) into results.

Pure functions of the rows: no simulator, no files. Every number is computed from the
episodes given, with 95% intervals: Wilson score intervals for rates (success), Student-t
intervals for means (SPL, soft SPL, distance to goal), clipped to the metric's range. Success rules (Habitat's metric
names and definitions):

- success: Habitat ObjectNav: the agent called stop and its geodesic distance to the goal
  region is <= the success distance (0.1 m; the region is the navigable cells within 1.0 m
  of a goal instance, with it in sight).
- spl: Habitat SPL = success * d0 / max(d0, L), with the Habitat success above.
- soft_spl: Habitat soft SPL (no success rule: progress max(0, 1 - d_T / d0)).
- distance_to_goal: geodesic to the goal region at the end of the episode (no success rule).
- success_lenient / spl_lenient: WMNav's rule: within range at the end, stopped or not.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from scipy import stats

from wmnav_plan.eval.oscillation import OscillationConfig

_OSC = OscillationConfig()

Z95 = 1.959963984540054
"""Standard normal quantile of 0.975."""

RULES: dict[str, str] = {
    "success": "Habitat: stop called and distance_to_goal <= 0.1 m to the goal region "
               "(navigable cells within 1.0 m of a goal instance, in sight)",
    "spl": "Habitat SPL = success * d0 / max(d0, path_length), with the Habitat success",
    "soft_spl": "Habitat soft SPL = max(0, 1 - d_T / d0) * d0 / max(d0, path_length); no success rule",
    "distance_to_goal": "geodesic distance to the goal region at the end, metres; no success rule",
    "success_lenient": "WMNav: distance_to_goal <= 0.1 m at the end, stopped or not",
    "spl_lenient": "SPL with success_lenient",
    "oscillation": f"turn-backs / moves: a move (r >= {_OSC.min_move_m:g} m) whose world heading differs by "
                   f"> {_OSC.turn_back_deg:g} degrees from the previous move's and whose end point is within "
                   f"{_OSC.revisit_radius_m:g} m of the true path before it",
    "false_positive_stops": "episodes that called stop outside the success region / episodes",
}
"""Which success rule each metric of `aggregate` uses."""

TIMING_STAGES = ("observe", "predict", "plan", "propose", "act", "execute")
"""Stages of StepRecord.timing, in pipeline order (others are appended sorted)."""


def episode_sort_key(episode_id: str) -> tuple[int, int, str]:
    """Numeric ids in numeric order, then the others in string order."""
    s = str(episode_id)
    return (0, int(s), "") if s.isdigit() else (1, 0, s)


def sort_rows(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows sorted by episode_id (see episode_sort_key)."""
    return sorted(rows, key=lambda r: episode_sort_key(r["episode_id"]))


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial rate (None for n == 0)."""
    if n <= 0:
        return None
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def t_interval(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float] | None:
    """Student-t interval of a mean (None with fewer than 2 values); a constant sample gives
    a zero-width interval."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        return None
    m = float(np.mean(x))
    sd = float(np.std(x, ddof=1))
    if sd == 0.0:
        return m, m
    half = float(stats.t.ppf(0.5 + confidence / 2, len(x) - 1)) * sd / math.sqrt(len(x))
    return m - half, m + half


def rate(flags: Sequence[bool]) -> dict[str, Any]:
    """{"mean", "ci95" (Wilson), "n"} of booleans."""
    k, n = int(sum(bool(f) for f in flags)), len(flags)
    ci = wilson_interval(k, n)
    return {"mean": k / n if n else None, "ci95": list(ci) if ci else None, "n": n, "count": k}


def mean(values: Sequence[float], lower: float | None = None, upper: float | None = None) -> dict[str, Any]:
    """{"mean", "ci95" (Student t, clipped to the metric's range [lower, upper] when given),
    "n"} of the finite values (non-finite ones are counted under "non_finite", not averaged)."""
    x = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    ci = t_interval(x)
    if ci is not None:
        ci = (ci[0] if lower is None else max(lower, ci[0]), ci[1] if upper is None else min(upper, ci[1]))
    out: dict[str, Any] = {"mean": float(np.mean(x)) if x else None, "ci95": list(ci) if ci else None, "n": len(x)}
    if len(x) != len(values):
        out["non_finite"] = len(values) - len(x)
    return out


def _core(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return {
        "n_episodes": len(rows),
        "success": rate([r["success"] for r in rows]),
        "spl": mean([r["spl"] for r in rows], 0.0, 1.0),
        "soft_spl": mean([r["soft_spl"] for r in rows], 0.0, 1.0),
        "distance_to_goal": mean([r["distance_to_goal"] for r in rows], 0.0),
        "success_lenient": rate([r.get("success_lenient", False) for r in rows]),
        "spl_lenient": mean([r.get("spl_lenient", 0.0) for r in rows], 0.0, 1.0),
    }


def per_category(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The core metrics per object_category (categories sorted by name)."""
    cats = sorted({r["object_category"] for r in rows})
    return {c: _core([r for r in rows if r["object_category"] == c]) for c in cats}


def failure_causes(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Failed episodes per cause (by the Habitat success): count and fraction of all
    episodes, most frequent first."""
    n = len(rows)
    counts = Counter(r.get("failure_cause") or "unknown" for r in rows if not r["success"])
    return {c: {"count": k, "fraction": k / n} for c, k in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))}


def timing(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-step medians by stage over every step of every episode (seconds), from the rows'
    "step_timing" ({stage: [seconds per step]}), and the median episode wall time."""
    per_stage: dict[str, list[float]] = {}
    for r in rows:
        for stage, xs in (r.get("step_timing") or {}).items():
            per_stage.setdefault(stage, []).extend(float(x) for x in xs)
    order = [s for s in TIMING_STAGES if s in per_stage] + sorted(set(per_stage) - set(TIMING_STAGES))
    walls = [float(r["wall_s"]) for r in rows if r.get("wall_s") is not None]
    return {
        "step_median_s": {s: float(np.median(per_stage[s])) for s in order},
        "step_count": {s: len(per_stage[s]) for s in order},
        "episode_wall_median_s": float(np.median(walls)) if walls else None,
        "episode_wall_total_s": float(np.sum(walls)) if walls else 0.0,
    }


def oscillation_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Turn-backs (eval.oscillation) over the episodes: "share" = all turn-backs / all
    moves (pooled over every move of every episode, Wilson interval, moves treated as
    independent), "per_episode" = the mean of the episodes' own shares (Student t, episodes
    without a move left out), and the counts. Rows without the fields (older runs) are
    counted under "rows_without"."""
    have = [r for r in rows if r.get("moves") is not None]
    moves = int(sum(int(r["moves"]) for r in have))
    backs = int(sum(int(r.get("turn_backs") or 0) for r in have))
    ci = wilson_interval(backs, moves)
    return {
        "share": {"mean": backs / moves if moves else None, "ci95": list(ci) if ci else None, "n": moves,
                  "count": backs},
        "per_episode": mean([r["oscillation"] for r in have if r.get("oscillation") is not None], 0.0, 1.0),
        "moves": moves, "turn_backs": backs, "rows_without": len(rows) - len(have),
    }


def fallback_summary(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Per executor fallback name (the rows' "fallbacks"): {"total": times counted,
    "episodes": episodes that counted it}, names sorted. Rows without the field (older runs)
    add nothing."""
    out: dict[str, dict[str, int]] = {}
    for r in rows:
        for name, k in (r.get("fallbacks") or {}).items():
            s = out.setdefault(name, {"total": 0, "episodes": 0})
            s["total"] += int(k)
            s["episodes"] += int(k) > 0
    return dict(sorted(out.items()))


def aggregate(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Results of a set of episodes (see module docstring): core metrics with intervals,
    per_category, failure_causes, vlm, collisions, oscillation, false_positive_stops, steps,
    path_length, fallbacks and timing."""
    rows = sort_rows(rows)
    n = len(rows)
    out = _core(rows)
    out["per_category"] = per_category(rows)
    out["failure_causes"] = failure_causes(rows)
    calls = [int(r.get("vlm_calls", 0)) for r in rows]
    out["vlm"] = {
        "calls": int(sum(calls)), "calls_per_episode": mean(calls, 0.0),
        "parse_failures": int(sum(int(r.get("parse_failures", 0)) for r in rows)),
        "tokens_in": int(sum(int(r.get("tokens_in", 0)) for r in rows)),
        "tokens_out": int(sum(int(r.get("tokens_out", 0)) for r in rows)),
    }
    coll = [int(r.get("collisions", 0)) for r in rows]
    out["collisions"] = {"total": int(sum(coll)), "per_episode": mean(coll, 0.0),
                         "episodes_with_collisions": rate([c > 0 for c in coll])}
    out["oscillation"] = oscillation_summary(rows)
    out["false_positive_stops"] = rate([r.get("failure_cause") == "false_positive_stop" for r in rows])
    out["steps"] = mean([r["steps"] for r in rows], 0.0)
    out["path_length"] = mean([r["path_length"] for r in rows], 0.0)
    out["fallbacks"] = fallback_summary(rows)
    out["errors"] = int(sum(1 for r in rows if r.get("error")))
    out["timing"] = timing(rows)
    out["rules"] = dict(RULES)
    out["intervals"] = "95%: Wilson score for rates, Student t for means (clipped to the metric's range)"
    out["n_episodes"] = n
    return out
