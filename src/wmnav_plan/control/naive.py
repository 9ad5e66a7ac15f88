"""The naive executor (what WMNav and VLMnav do in Habitat, on wheels): turn theta in place,
then drive r straight holding the heading, both closed-loop on the pose estimate; stop at a
contact. No map, no planning."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from wmnav_plan.interfaces import VelocityCommand, wrap_angle

from .drive import Driver, ExecutionOutcome, ExecutionReport, PolarAction


@dataclass(frozen=True)
class NaiveConfig:
    """Settings of `NaiveExecutor`."""

    speed: float = 0.5
    """Cruise speed, m/s (clipped to the robot's limit)."""
    k_heading: float = 2.0
    """Heading-hold gain while driving, (rad/s)/rad."""
    goal_tolerance: float = 0.05
    """Done when the remaining distance is below this, metres."""
    back_off_on_contact: bool = True
    """Reverse a little after a contact (as the optimising executor does)."""


class NaiveExecutor:
    name = "naive"

    def __init__(self, driver: Driver, config: NaiveConfig | None = None) -> None:
        self.driver = driver
        self.config = config or NaiveConfig()

    planning_margin = None
    """The naive executor plans nothing (OptimisingExecutor.planning_margin)."""
    squeezed = False
    """Nor squeezes (OptimisingExecutor.squeezed)."""

    def reachable(self, goals) -> np.ndarray:
        """bool (N,): all True (the naive executor drives without a map or a plan)."""
        return np.ones(len(np.asarray(goals, dtype=float).reshape(-1, 2)), dtype=bool)

    def action_ended(self, start: tuple[float, float], end: tuple[float, float]) -> None:
        """Nothing to note (OptimisingExecutor.action_ended: the naive executor has no map)."""

    def execute(self, action: PolarAction) -> ExecutionReport:
        t0 = time.perf_counter()
        d, cfg, spec = self.driver, self.config, self.driver.robot.spec
        start = d.pose
        goal = action.goal_from(start)
        rep = ExecutionReport(self.name, action, goal, goal_used=goal)
        if not d.rotate_by(rep, wrap_angle(action.theta)):
            rep.reason = ExecutionOutcome.COLLISION if rep.collisions else ExecutionOutcome.TIMEOUT
            return self._finish(rep, t0)
        heading = wrap_angle(start.yaw + action.theta)
        p0 = d.pose
        v_cap = min(cfg.speed, spec.v_max)
        max_ticks = int((action.r / max(v_cap, 1e-3) + 5.0) / spec.control_dt)
        for _ in range(max_ticks):
            p = d.pose
            along = (p.x - p0.x) * math.cos(heading) + (p.y - p0.y) * math.sin(heading)
            remaining = action.r - along
            if remaining < cfg.goal_tolerance:
                rep.reached, rep.reason = True, ExecutionOutcome.REACHED
                break
            v = min(v_cap, math.sqrt(2.0 * spec.accel_max * 0.8 * max(remaining, 0.0)))
            w = float(np.clip(cfg.k_heading * wrap_angle(heading - p.yaw), -spec.omega_max, spec.omega_max))
            if d.tick(VelocityCommand(v, w), rep).contacts:
                rep.reason = ExecutionOutcome.COLLISION
                if cfg.back_off_on_contact:
                    d.back_off(rep)
                break
        else:
            rep.reason = ExecutionOutcome.TIMEOUT
        d.stop(rep)
        return self._finish(rep, t0)

    @staticmethod
    def _finish(rep: ExecutionReport, t0: float) -> ExecutionReport:
        rep.wall_s = time.perf_counter() - t0
        return rep
