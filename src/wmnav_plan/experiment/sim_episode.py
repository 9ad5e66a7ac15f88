"""One episode on the simulated robot: build the env and the stack, run the agent, and score
the run with the simulator's ground truth (Habitat's measures). This module attaches the
stack to the simulator, so it imports wmnav_sim (and so pybullet) when called.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from wmnav_plan.control.drive import ExecutionOutcome, fallback_counts
from wmnav_plan.eval.oscillation import oscillation
from wmnav_plan.interfaces import Agent, Pose2D
from wmnav_plan.policy.records import StepRecord
from wmnav_plan.policy.runner import EpisodeTrace, run_episode
from wmnav_plan.policy.stack import NavStack, StackConfig


@dataclass
class EpisodeSpec:
    house: Any
    """A wmnav_sim House."""
    start: tuple[float, float, float]
    """Start pose (x, y, yaw), world metres/radians."""
    goal_category: str
    episode_id: str = "0"
    scene_id: str = ""
    geodesic_distance: float | None = None
    """d0 for SPL, metres (computed from the house when None)."""


@dataclass
class SimEpisodeResult:
    spec: EpisodeSpec
    trace: EpisodeTrace
    stack: NavStack
    metrics: dict[str, Any]
    true_path: np.ndarray
    """(K, 3) true poses (x, y, yaw) at every control tick, from the start."""
    est_path: np.ndarray
    """(K, 3) EKF poses at the same ticks."""
    contacts: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


class FailureCause(StrEnum):
    """Why an episode failed (str-valued: episodes.jsonl and results.json keep the words)."""

    NONE = ""
    """It succeeded."""
    SETUP_ERROR = "setup_error"
    """The episode could not be set up (house, environment or agent)."""
    AGENT_ERROR = "agent_error"
    """The agent raised."""
    FALSE_POSITIVE_STOP = "false_positive_stop"
    """The agent stopped away from the goal."""
    NEVER_SAW_GOAL = "never_saw_goal"
    """The agent never located the goal."""
    STUCK = "stuck"
    """The last steps moved the robot (almost) nowhere."""
    PLANNER_FAILURE = "planner_failure"
    """The planner found no path at the end."""
    OUT_OF_STEPS = "out_of_steps"
    """The step budget ran out."""


def failure_cause(trace: EpisodeTrace, success: bool, stuck: bool) -> FailureCause:
    """Why an episode failed (NONE when it succeeded)."""
    if success:
        return FailureCause.NONE
    if trace.error:
        return FailureCause.AGENT_ERROR
    if trace.stopped:
        return FailureCause.FALSE_POSITIVE_STOP
    if not any(r.goal_flag or r.stage == "goal" for r in trace.records):
        return FailureCause.NEVER_SAW_GOAL
    if stuck:
        return FailureCause.STUCK
    if any((r.execution or {}).get("reason") == ExecutionOutcome.NO_PATH for r in trace.records[-3:]):
        return FailureCause.PLANNER_FAILURE
    return FailureCause.OUT_OF_STEPS


def run_sim_episode(spec: EpisodeSpec, agent: Agent, env, stack_config: StackConfig | None = None,
                    seed: int = 0, max_steps: int = 40,
                    on_step: Callable[[StepRecord], None] | None = None,
                    on_stack: Callable[[NavStack], None] | None = None) -> SimEpisodeResult:
    """Run `agent` in an open `wmnav_sim.env.SimEnv` from `spec`; score with ground truth."""
    from wmnav_sim.episodes.measures import GoalIndex

    first = env.reset(spec.house, spec.start, seed=seed)
    true_path: list[tuple[float, float, float]] = [tuple(spec.start)]
    est_path: list[tuple[float, float, float]] = []

    stack = (stack_config or StackConfig()).build(env, first, start_guess=Pose2D(*spec.start))
    ekf = stack.ekf

    # The tick callback holds the EKF, not the stack: a closure over the stack, kept by the
    # stack's own driver, was a reference cycle that kept every finished episode's solvers,
    # maps and grids alive until a full garbage collection (the soak's memory growth).
    def on_tick(_res) -> None:
        p = env.ground_truth_pose()
        true_path.append((p.x, p.y, p.yaw))
        e = ekf.pose
        est_path.append((e.x, e.y, e.yaw))

    stack.driver.on_tick = on_tick
    if on_stack is not None:
        on_stack(stack)
    e0 = stack.pose
    est_path.insert(0, (e0.x, e0.y, e0.yaw))
    step_start = [0]  # index in true_path of the pose at the start of each step (and after the last)

    def on_record(rec: StepRecord) -> None:
        step_start.append(len(true_path) - 1)
        if on_step is not None:
            on_step(rec)

    trace = run_episode(agent, stack, spec.goal_category, max_steps, truth=env.ground_truth_pose, on_step=on_record)

    index = GoalIndex(spec.house, spec.goal_category)
    d0 = spec.geodesic_distance
    if d0 is None:
        d0 = index.distance_to_goal(spec.start[0], spec.start[1])
    tp = np.array(true_path)
    m = index.measure(max(d0, 1e-6), tp[:, :2], trace.stopped)
    last = trace.records[-3:]
    stuck = bool(last) and all((r.execution or {}).get("path_length_m", 1.0) < 0.05 for r in last)
    ep = np.array(est_path)
    n = min(len(ep), len(tp))
    err = np.hypot(*(ep[:n, :2] - tp[:n, :2]).T) if n else np.zeros(0)
    osc = oscillation(trace.records, tp, step_start)
    metrics = {
        "episode_id": spec.episode_id, "scene_id": spec.scene_id, "object_category": spec.goal_category,
        "success": bool(m.success), "spl": float(m.spl), "soft_spl": float(m.soft_spl),
        "distance_to_goal": float(m.distance_to_goal), "success_lenient": bool(m.lenient_success),
        "spl_lenient": float(m.lenient_spl), "geodesic_distance": float(d0),
        "steps": trace.steps, "path_length": float(m.path_length), "collisions": env.contact_count,
        "stopped": trace.stopped, "failure_cause": failure_cause(trace, bool(m.success), stuck),
        "vlm_calls": trace.vlm_calls, "parse_failures": trace.parse_failures,
        "tokens_in": trace.tokens[0], "tokens_out": trace.tokens[1],
        "ekf_pos_rmse_m": float(np.sqrt(np.mean(err**2))) if len(err) else math.nan,
        "sim_time_s": float(env.time), "wall_s": trace.wall_s, "error": trace.error,
        "moves": osc["moves"], "turn_backs": osc["turn_backs"], "oscillation": osc["oscillation"],
        "fallbacks": fallback_counts(stack.reports),
    }
    return SimEpisodeResult(spec, trace, stack, metrics, tp, ep, env.contact_count)
