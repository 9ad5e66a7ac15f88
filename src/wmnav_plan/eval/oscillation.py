"""Oscillation: how often an agent turns back toward ground it has already covered.

Per executed move (a step whose action has r >= PURE_TURN_R_M; pure turns in place are not
moves) two facts are checked against the previous move:

- its world heading (the estimated pose's yaw at the start of the step + the action's
  bearing theta) differs from the previous move's world heading by more than
  `turn_back_deg`, and
- its end point lies within `revisit_radius_m` of the true path driven before the move.

A move meeting both is a turn-back; `oscillation` = turn-backs / moves. The end point is the
action's goal point taken from the true pose at the start of the move (what the agent aimed
at, whether or not the executor got there), and the path before it is the simulator's true
path up to that pose: ground truth, so this is a metric for evaluation only, never an input
to an agent. Pure functions of the records and the path; no simulator imports.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from wmnav_plan.control.drive import PURE_TURN_R_M, PolarAction
from wmnav_plan.interfaces import Pose2D, wrap_angle


@dataclass(frozen=True)
class OscillationConfig:
    """Thresholds of a turn-back."""

    turn_back_deg: float = 150.0
    """A move turns back when its world heading differs from the previous move's by more than
    this, degrees."""
    revisit_radius_m: float = 0.5
    """... and its end point lies within this distance of the true path driven before it, metres."""
    min_move_m: float = PURE_TURN_R_M
    """Actions with r below this are pure turns, not moves, metres (the stack's own rule)."""


def distance_to_polyline(p: Sequence[float], path: np.ndarray) -> float:
    """Distance from point p (x, y) to the polyline through the (N, 2) points of `path`
    (a single point for N == 1; inf for N == 0), metres."""
    pts = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        return math.inf
    q = np.asarray(p, dtype=float)
    if len(pts) == 1:
        return float(np.hypot(*(q - pts[0])))
    a, b = pts[:-1], pts[1:]
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    t = np.where(den > 0, np.einsum("ij,ij->i", q - a, ab) / np.where(den > 0, den, 1.0), 0.0)
    c = a + np.clip(t, 0.0, 1.0)[:, None] * ab
    return float(np.min(np.hypot(*(c - q).T)))


def oscillation(records: Sequence[Any], true_path: np.ndarray, step_start: Sequence[int],
                config: OscillationConfig | None = None) -> dict[str, Any]:
    """Turn-backs of an episode (see module docstring).

    records: the episode's step records (attributes `action` = (r, theta) or None and
    `pose_est` = (x, y, yaw) at the start of the step, or None); true_path: (K, 3) true poses
    (x, y, yaw) at every control tick from the start; step_start[k]: the index in true_path
    of the pose at the start of step k. Returns {"moves", "turn_backs", "oscillation"
    (turn_backs / moves, None without moves)}."""
    cfg = config or OscillationConfig()
    tp = np.asarray(true_path, dtype=float).reshape(-1, 3)
    if len(step_start) < len(records):
        raise ValueError(f"step_start has {len(step_start)} entries for {len(records)} records")
    limit = math.radians(cfg.turn_back_deg)
    moves = turn_backs = 0
    prev_heading: float | None = None
    for rec, k0 in zip(records, step_start):
        if rec.action is None or rec.pose_est is None or rec.action[0] < cfg.min_move_m:
            continue
        if not 0 <= k0 < len(tp):
            raise ValueError(f"step start index {k0} outside the true path ({len(tp)} poses)")
        r, theta = float(rec.action[0]), float(rec.action[1])
        heading = wrap_angle(float(rec.pose_est[2]) + theta)
        moves += 1
        if prev_heading is not None and abs(wrap_angle(heading - prev_heading)) > limit:
            end = PolarAction(r, theta).goal_from(Pose2D(*tp[k0]))
            if distance_to_polyline(end, tp[: k0 + 1, :2]) <= cfg.revisit_radius_m:
                turn_backs += 1
        prev_heading = heading
    return {"moves": moves, "turn_backs": turn_backs, "oscillation": turn_backs / moves if moves else None}
