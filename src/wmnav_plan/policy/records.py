"""The per-step record of an agent (what it saw, asked, was told, chose and did), kept as
plain data so that it serialises to one JSON line."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any

from wmnav_plan.control.drive import ExecutionReport
from wmnav_plan.vlm.records import VLMCall


class StopReason(StrEnum):
    """Why an agent called stop (str-valued: the step log keeps the words)."""

    NONE = ""
    """It did not stop."""
    IN_SUCCESS_REGION = "in_success_region"
    """The target goal, seen from close by, is within the stop distance and in line of sight
    (policy.goal_memory)."""
    STOP_VLM = "stop_vlm"
    """The VLM's stop vote said stop."""


@dataclass
class StepRecord:
    step: int
    """0-based decision step."""
    stage: str = "explore"
    """"explore" or "goal" (the two-stage proposer's stage at this step)."""
    vlm_calls: list[VLMCall] = field(default_factory=list)
    scores: list[float] | None = None
    """PredictVLM's six scores (0-10), in PANORAMA_HEADINGS_DEG order."""
    explanations: list[str] | None = None
    cvm_values: list[float] | None = None
    """The CVM read back per direction after the update."""
    frontier_values: list[float] | None = None
    """CVM presets: the frontier term per direction (WMNavConfig.frontier_weight), 0..1."""
    direction: int | None = None
    """Index of the chosen direction (0..5)."""
    subtask: str = ""
    goal_flag: bool = False
    candidates: list[dict[str, Any]] = field(default_factory=list)
    """The proposed actions: number, r (m), theta (rad, robot frame), explored."""
    choice: int | None = None
    """The marker number chosen (0 = turn around / none; -1 = fallback move)."""
    action: tuple[float, float] | None = None
    """The executed polar action (r m, theta rad)."""
    goal_point: tuple[float, float] | None = None
    """The target goal cluster's point, world metres (estimated frame)."""
    goal_box: list[int] | None = None
    """GoalVLM's box around the goal (left, top, right, bottom, 0..1000), when it gave one."""
    goal_low: float | None = None
    """Height of the boxed goal's lower edge above the floor, metres (with goal_located_by
    "box")."""
    goal_far_point: tuple[float, float] | None = None
    """With goal_located_by "far": the point at the depth limit along the goal's bearing."""
    goal_located_by: str = ""
    """How this step's goal sighting was located: "box" (the box's depth), "marker" (the
    chosen marker's end point), "camera" (the semantic detector), "far" (boxed beyond the
    depth limit: a bearing only) or "" (none)."""
    goal_clusters: list[dict[str, Any]] = field(default_factory=list)
    """Every goal cluster after this step: id, point (x, y), sightings."""
    goal_views: list[int] = field(default_factory=list)
    """Directions where the detector saw the goal this step (indices 0..5)."""
    turned_around: bool = False
    """The explore stage turned around (the move was proposed on an opposite view)."""
    map_move: bool = False
    """No view offered a move: the move goes towards the nearest reachable frontier of the
    occupancy map (WMNavConfig.map_fallback)."""
    goal_unconfirmed: bool = False
    """Inside the success region, the look at the target did not find the goal: no stop,
    and the approach counts as failed (GoalMemory.approach_failed)."""
    stop: bool = False
    stop_reason: StopReason = StopReason.NONE
    """Why the agent stopped at this step (NONE when it did not)."""
    pose_est: tuple[float, float, float] | None = None
    """EKF pose at the start of the step (x, y, yaw)."""
    pose_true: tuple[float, float, float] | None = None
    """Ground-truth pose at the start of the step, when the robot has one (sim; metrics only)."""
    execution: dict[str, Any] | None = None
    """Summary of the ExecutionReport (see summarise_execution)."""
    timing: dict[str, float] = field(default_factory=dict)
    """Wall seconds per stage of this step: observe, predict, plan, propose, act, execute."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def summarise_execution(rep: ExecutionReport) -> dict[str, Any]:
    """The parts of an execution report worth a log line (paths stay in maps.npz)."""
    import numpy as np

    def med(xs):
        return float(np.median(xs)) if xs else None

    return {
        "executor": rep.executor, "reached": rep.reached, "reason": rep.reason,
        "goal": list(rep.goal), "goal_used": list(rep.goal_used) if rep.goal_used else None,
        "collisions": rep.collisions, "replans": rep.replans, "recoveries": rep.recoveries,
        "fallbacks": rep.fallbacks, "looks": rep.looks, "looks_skipped": rep.looks_skipped, "turns_first": rep.turns_first, "duration_s": rep.duration_s, "path_length_m": rep.path_length,
        "ompl_ms": med(rep.ompl_ms), "traj_ms": med(rep.traj_ms), "mpc_ms": med(rep.mpc_ms),
        "tracking_rmse_m": rep.tracking_rmse, "wall_s": rep.wall_s, "detail": rep.detail.strip(),
    }
