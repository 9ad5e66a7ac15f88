"""Habitat's ObjectNav path-efficiency formulas, pure functions of distances (metres).

- spl = success * d0 / max(d0, L)
- soft_spl = max(0, 1 - d_T / d0) * d0 / max(d0, L)

with d0 the geodesic from the start to the goal, L the length of the path actually driven
and d_T the geodesic distance to the goal at the end. No simulator imports: the evaluation
uses these on its own bookkeeping.
"""

from __future__ import annotations

import math


def _check(d0: float, path_length: float) -> None:
    if not (math.isfinite(d0) and d0 > 0.0):
        raise ValueError(f"start-to-goal distance d0 must be finite and > 0, got {d0!r}")
    if not (math.isfinite(path_length) and path_length >= 0.0):
        raise ValueError(f"path length must be finite and >= 0, got {path_length!r}")


def spl(success: bool, d0: float, path_length: float) -> float:
    """Success weighted by path length, in [0, 1]. d0 and path_length in metres."""
    _check(d0, path_length)
    return (1.0 if success else 0.0) * d0 / max(d0, path_length)


def soft_spl(distance_to_goal: float, d0: float, path_length: float) -> float:
    """Soft SPL, in [0, 1]: progress towards the goal instead of binary success.
    distance_to_goal (metres, >= 0) may be inf (then the progress term is 0)."""
    _check(d0, path_length)
    if math.isnan(distance_to_goal) or distance_to_goal < 0.0:
        raise ValueError(f"distance to goal must be >= 0, got {distance_to_goal!r}")
    progress = max(0.0, 1.0 - distance_to_goal / d0)
    return progress * d0 / max(d0, path_length)
