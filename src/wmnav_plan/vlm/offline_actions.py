"""The offline VLM's choices on one view: the exploration marker, the marker at the goal, and
whether to stop.

explore_action, per marker, from the patch around its end point (u, v):
  value = w_goal * goal + w_bearing * toward + w_room * P(goal | floor room there)
          + w_new * (another room than the one the robot stands in)
          + w_target * (the room the subtask names) + w_far * (1 - v / H)
          - w_wall * wall fraction of the patch,
with goal = 1 - d / (3 tol) for goal pixels within 3 tol pixels of the end point, and toward =
1 - |u - u_goal| / (W / 2) for a goal in view (u_goal its centre column): the move most in
its direction when no marker reaches it (a goal seen far off, across a room). A marker is
poor when floor covers less than `poor_floor_frac` of its patch and no goal is near it; the
reply is 0 (turn around) when no marker is given or every marker is poor, else the best
marker (ties: the lower number). A marker numbered 0 (the drawn turn-around) is never
scored: choosing it is the reply 0.

goal_action: the marker whose end point is nearest to the goal (its pixels, or the floor line
below it: a ray ends at the wall under a TV), within `goal_tolerance` pixels (ties: nearest
to the goal's centroid), else the marker nearest to it (as the prompt asks); 0 when the goal
is not visible. With it, the box of the goal instance that marker points at
(scene_reading.goal_box).

stop: the goal is visible and close: max(its lowest pixel, the floor line below it) at least
`stop_min_bottom` of the way down, with at least `stop_min_frac` of the image (tuned on
views of ProcTHOR houses; see ActionConfig.stop_min_bottom).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmnav_plan.interfaces import Marker, SemanticLabel
from wmnav_plan.vlm.offline_world import object_name
from wmnav_plan.vlm.priors import Priors
from wmnav_plan.vlm.prompt_reading import ROOM_NAMES
from wmnav_plan.vlm.scene_reading import ReadingConfig, SceneReading, goal_distances, read_patch


@dataclass(frozen=True)
class ActionConfig:
    """Weights and thresholds of the marker choices and the stop decision."""

    patch_frac: float = 0.02
    """Half-size of the patch read around a marker's end point, as a fraction of the width."""
    patch_min_px: int = 3
    """... at least this many pixels."""
    goal_tolerance_frac: float = 0.03
    """A marker is at the goal within this distance to goal pixels (fraction of the width;
    19 px at 640: the ray ends on the floor just in front of the object)."""
    goal_tolerance_min_px: float = 4.0
    """... and at least this many pixels."""
    poor_floor_frac: float = 0.25
    """A marker whose patch has less floor than this (and no goal near) is poor."""
    w_goal: float = 1.0
    """Weight of goal pixels near the end point."""
    w_bearing: float = 0.5
    """Weight of heading towards a goal in view (its centre column; see the module doc)."""
    w_room: float = 0.3
    """Weight of P(goal | room) of the floor at the end point."""
    w_new: float = 0.25
    """Weight of reaching another room than the current one (a doorway)."""
    w_target: float = 0.25
    """Weight of reaching the room the current subtask names."""
    w_far: float = 0.2
    """Weight of the end point's height in the image (higher = farther = more exploration)."""
    w_wall: float = 0.3
    """Penalty weight of wall pixels around the end point."""
    unknown_room_prior: float = 0.15
    """P(goal | room) used for floor without a room type."""
    stop_min_bottom: float = 0.92
    """Stop: the goal's lowest pixel, or the floor line below it (a TV on a wall), at least this
    far down (0 top, 1 bottom): with the default camera (0.88 m up, pitched 14 degrees down,
    79 degrees wide at 4:3) the floor 1.0 m ahead images at 0.92, so a base that low is within
    the 1.0 m success distance. It was 0.86 (the floor 1.13 m ahead; tuned on 1497 views of 12
    ProcTHOR houses to stop within 1.0 m in 85 % of the views): in the ablation the presets
    without the two-stage proposer then stopped 1.1-1.5 m from the goal in a third of the
    ProcTHOR episodes (a: 5 of 15, b: 6); at 0.92, 2 and 2, SR 0.47 -> 0.67 and 0.40 -> 0.67."""
    stop_min_frac: float = 0.02
    """... with at least this fraction of the image covered by the goal."""


def _tolerance(width: int, cfg: ActionConfig) -> float:
    return max(cfg.goal_tolerance_min_px, cfg.goal_tolerance_frac * width)


def explore_choice(semantic: np.ndarray, labels: dict[int, SemanticLabel], markers: tuple[Marker, ...],
                   whole: SceneReading, priors: Priors, cfg: ActionConfig, target_room: str | None,
                   reading_cfg: ReadingConfig | None = None) -> tuple[int, str]:
    """(action, reason) for explore_action; `whole` is the reading of the full image."""
    g = whole.goal
    markers = tuple(m for m in markers if m.number >= 1)  # a drawn "0" is the turn-around itself
    if not markers:
        return 0, "No move is marked in this view, so the robot should turn around."
    radius = max(cfg.patch_min_px, int(round(cfg.patch_frac * whole.width)))
    tol = _tolerance(whole.width, cfg)
    dists = goal_distances(semantic, labels, g, [(m.u, m.v) for m in markers])
    best: tuple[float, int] | None = None
    notes: dict[int, str] = {}
    for m, d in zip(markers, dists):
        patch = read_patch(semantic, labels, g, m.u, m.v, radius, reading_cfg)
        goal = max(0.0, 1.0 - d / (3.0 * tol)) if whole.goal_visible else 0.0
        toward = (max(0.0, 1.0 - abs(m.u - whole.goal_center[0]) / (0.5 * whole.width))
                  if whole.goal_visible and whole.goal_center is not None else 0.0)
        if patch.floor_frac < cfg.poor_floor_frac and goal == 0.0:
            continue
        room = patch.dominant_room
        p_room = priors.room(room, g) if room else cfg.unknown_room_prior
        new = room is not None and whole.current_room is not None and room != whole.current_room
        target = room is not None and room == target_room
        value = (cfg.w_goal * goal + cfg.w_bearing * toward + cfg.w_room * p_room + cfg.w_new * new + cfg.w_target * target
                 + cfg.w_far * (1.0 - m.v / whole.height) - cfg.w_wall * patch.wall_frac)
        if goal > 0:
            notes[m.number] = f"it ends next to the {object_name(g)}"
        elif toward > 0.5:
            notes[m.number] = f"it heads towards the {object_name(g)} in view"
        elif target or new:
            notes[m.number] = f"it leads into the {ROOM_NAMES[room]}"
        elif room:
            notes[m.number] = f"it goes farthest across the {ROOM_NAMES[room]} floor"
        else:
            notes[m.number] = "it goes farthest across open floor"
        if best is None or value > best[0] + 1e-12:
            best = (value, m.number)
    if best is None:
        return 0, "Every marked move ends against a wall or furniture, so the robot should turn around."
    return best[1], f"Marker {best[1]}: {notes[best[1]]}."


def goal_choice(semantic: np.ndarray, labels: dict[int, SemanticLabel], markers: tuple[Marker, ...],
                whole: SceneReading, cfg: ActionConfig) -> tuple[int, str]:
    """(action, reason) for goal_action."""
    g = object_name(whole.goal)
    if not whole.goal_visible or whole.goal_center is None:
        return 0, f"There is no {g} in this view after all."
    markers = tuple(m for m in markers if m.number >= 1)
    if not markers:
        return 0, f"No marked move reaches the {g}."
    tol = _tolerance(whole.width, cfg)
    dists = goal_distances(semantic, labels, whole.goal, [(m.u, m.v) for m in markers])
    cu, cv_ = whole.goal_center
    near = [(d, math.hypot(m.u - cu, m.v - cv_), m.number) for m, d in zip(markers, dists) if d <= tol]
    if not near:  # the prompt asks for the marker closest to it, near or not
        _, number = min((d, m.number) for m, d in zip(markers, dists))
        return number, f"The {g} is in view; marker {number} is the move closest to it."
    _, _, number = min(near)
    return number, f"Marker {number} ends on the floor right at the {g}."


def stop_decision(whole: SceneReading, cfg: ActionConfig) -> tuple[bool, str]:
    """(stop, reason) for stop."""
    g = object_name(whole.goal)
    if not whole.goal_visible:
        return False, f"No {g} is visible."
    close = max(whole.goal_bottom, whole.goal_base) >= cfg.stop_min_bottom and whole.goal_frac >= cfg.stop_min_frac
    if close:
        return True, f"The {g} is right in front of the robot, filling {100 * whole.goal_frac:.0f}% of the view."
    return False, f"A {g} is visible but still some way off."
