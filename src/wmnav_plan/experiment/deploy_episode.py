"""One episode through the deployment link: the same agent and NavStack as `run`, on a
`LinkRobot` with the real-time driver and executor. Metrics that need ground truth come from
the base when it offers them (the simulated base sends its house, start and true pose);
scoring them imports wmnav_sim lazily, as sim_episode does.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from wmnav_plan.deploy.brain import LinkRobot
from wmnav_plan.deploy.realtime import RealtimeDriver, RealtimeExecutor
from wmnav_plan.interfaces import Agent, Pose2D, StepResult
from wmnav_plan.policy.records import StepRecord
from wmnav_plan.policy.runner import run_episode
from wmnav_plan.policy.stack import NavStack, StackConfig

from .sim_episode import EpisodeSpec, SimEpisodeResult, failure_cause


def episode_spec(robot: LinkRobot, goal: str) -> EpisodeSpec:
    """The episode the base offers (house rebuilt from its JSON when it sends one)."""
    ep = robot.episode or {}
    house = None
    if ep.get("house") is not None:
        from wmnav_sim.house.io import house_from_dict

        house = house_from_dict(ep["house"])
    start = tuple(ep.get("start") or (math.nan, math.nan, math.nan))
    return EpisodeSpec(house, start, goal or ep.get("goal_category", ""), episode_id=str(ep.get("episode_id", "0")),
                       scene_id=str(ep.get("scene_id", "")),
                       geodesic_distance=ep.get("geodesic_distance") if goal in ("", ep.get("goal_category")) else None)


def run_deploy_episode(robot: LinkRobot, first: StepResult, spec: EpisodeSpec, agent: Agent,
                       stack_config: StackConfig | None = None, max_steps: int = 40,
                       on_step: Callable[[StepRecord], None] | None = None,
                       on_stack: Callable[[NavStack], None] | None = None) -> SimEpisodeResult:
    """Run `agent` on a connected `robot` (after `robot.connect()` gave `first`)."""
    start_guess = Pose2D(*spec.start) if all(math.isfinite(a) for a in spec.start) else None
    stack = (stack_config or StackConfig()).build(robot, first, start_guess=start_guess, driver_cls=RealtimeDriver,
                                                  optimising_cls=RealtimeExecutor)
    if on_stack is not None:
        on_stack(stack)
    lock = threading.Lock()
    true_path: list[tuple[float, float, float]] = []
    est_path: list[tuple[float, float, float]] = []
    latest: dict[str, Any] = {}
    ekf = stack.ekf

    def on_state(msg) -> None:  # holds the EKF, not the stack (robot -> on_state -> stack -> robot: a cycle)
        truth = msg.get("truth")
        e = ekf.pose
        with lock:
            latest["state"] = msg
            if truth is not None:
                true_path.append(tuple(truth))
                est_path.append((e.x, e.y, e.yaw))

    def truth() -> Pose2D | None:
        st = robot.latest_state()
        t = None if st is None else st.get("truth")
        return None if t is None else Pose2D(*t)

    st0 = robot.latest_state()
    if st0 is not None and st0.get("truth") is not None:
        e0 = stack.pose
        true_path.append(tuple(st0["truth"]))
        est_path.append((e0.x, e0.y, e0.yaw))
    robot.attach(stack.ekf)
    robot.on_state = on_state
    robot.start()
    trace = run_episode(agent, stack, spec.goal_category, max_steps, truth=truth, on_step=on_step)
    with lock:
        tp = np.array(true_path).reshape(-1, 3)
        ep = np.array(est_path).reshape(-1, 3)
        st = latest.get("state") or robot.latest_state()
    metrics = _metrics(spec, trace, tp, ep, st)
    metrics["deploy"] = {"brain": robot.stats()}
    contacts = int(st["contacts"]) if st is not None else 0
    return SimEpisodeResult(spec, trace, stack, metrics, tp, ep, contacts)


def _metrics(spec: EpisodeSpec, trace, tp: np.ndarray, ep: np.ndarray, st) -> dict[str, Any]:
    last = trace.records[-3:]
    stuck = bool(last) and all((r.execution or {}).get("path_length_m", 1.0) < 0.05 for r in last)
    m: dict[str, Any] = {
        "episode_id": spec.episode_id, "scene_id": spec.scene_id, "object_category": spec.goal_category,
        "steps": trace.steps, "stopped": trace.stopped, "vlm_calls": trace.vlm_calls,
        "parse_failures": trace.parse_failures, "tokens_in": trace.tokens[0], "tokens_out": trace.tokens[1],
        "collisions": int(st["contacts"]) if st is not None else 0,
        "sim_time_s": float(st["t"]) if st is not None else math.nan, "wall_s": trace.wall_s, "error": trace.error,
    }
    if spec.house is None or len(tp) == 0:
        m.update(success=None, failure_cause="no ground truth from the base", ekf_pos_rmse_m=math.nan)
        return m
    from wmnav_sim.episodes.measures import GoalIndex

    index = GoalIndex(spec.house, spec.goal_category)
    d0 = spec.geodesic_distance
    if d0 is None:
        d0 = index.distance_to_goal(spec.start[0], spec.start[1])
    r = index.measure(max(d0, 1e-6), tp[:, :2], trace.stopped)
    n = min(len(ep), len(tp))
    err = np.hypot(*(ep[:n, :2] - tp[:n, :2]).T) if n else np.zeros(0)
    m.update({
        "success": bool(r.success), "spl": float(r.spl), "soft_spl": float(r.soft_spl),
        "distance_to_goal": float(r.distance_to_goal), "success_lenient": bool(r.lenient_success),
        "spl_lenient": float(r.lenient_spl), "geodesic_distance": float(d0), "path_length": float(r.path_length),
        "failure_cause": failure_cause(trace, bool(r.success), stuck),
        "ekf_pos_rmse_m": float(np.sqrt(np.mean(err ** 2))) if len(err) else math.nan,
    })
    return m
