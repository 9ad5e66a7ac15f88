"""The control tick shared by both executors, the execution report, and the recovery
manoeuvres (stop, back off, rotate).

Every tick sends one command to the robot, feeds the odometry and any pose fix to the EKF,
and records the estimated pose; nothing here ever reads ground truth. A caller that wants
the true path (metrics, benchmarks) passes `on_tick`, which is called after every tick with
the robot's StepResult.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from wmnav_plan.estimation.ekf import PoseEKF
from wmnav_plan.interfaces import Pose2D, Robot, StepResult, VelocityCommand, wrap_angle

class ExecutionOutcome(StrEnum):
    """Why the execution of one action stopped (str-valued: reports and JSON keep the words)."""

    REACHED = "reached"
    """At the goal, within the executor's tolerance."""
    NO_PATH = "no_path"
    """The planner found no path to the goal (or to free space near it)."""
    START_BLOCKED = "start_blocked"
    """The robot's own cell is blocked on the map: no plan can start there."""
    COLLISION = "collision"
    """A contact ended the attempt."""
    STUCK = "stuck"
    """No progress for too long."""
    BLOCKED = "blocked"
    """The map changed under the trajectory: the last replan was not tracked."""
    TIMEOUT = "timeout"
    """Out of time for this action."""
    SOLVER_FAILURE = "solver_failure"
    """The trajectory optimiser or the MPC failed."""
    INTERRUPTED = "interrupted"
    """The robot's motion was cut short from outside (RobotInterrupted: a link drop, frozen
    odometry, an e-stop); the robot is stopped."""


STOP_REASONS = tuple(ExecutionOutcome)

PURE_TURN_R_M = 0.1
"""A polar action with r below this is a pure turn in place (no move), metres."""


@dataclass(frozen=True)
class PolarAction:
    """A decision in the robot frame: turn by theta, go r forward."""

    r: float
    """Distance, metres."""
    theta: float
    """Bearing from the current heading, radians CCW."""
    approach: bool = False
    """The move heads for a target: a located goal, or a frontier the agent chose on its map
    (the frontier baseline). The executor drives a detour to it if that is the way; a move to
    a marker on the floor in view (a local step) is not driven round a long detour
    (ExecutorConfig.max_detour)."""

    def goal_from(self, pose: Pose2D) -> tuple[float, float]:
        """The action's goal point in the world frame from `pose` (metres)."""
        a = pose.yaw + self.theta
        return pose.x + self.r * math.cos(a), pose.y + self.r * math.sin(a)


@dataclass
class ExecutionReport:
    """What happened while executing one polar action (estimated frame: the EKF's world)."""

    executor: str
    """"optimising" or "naive"."""
    action: PolarAction
    goal: tuple[float, float]
    """The action's goal point, world metres (from the pose estimate at the start)."""
    reached: bool = False
    reason: ExecutionOutcome | str = ""
    """Why it stopped (an ExecutionOutcome; "" until it has)."""
    goal_used: tuple[float, float] | None = None
    """The goal after snapping to free space, world metres."""
    planned_paths: list[np.ndarray] = field(default_factory=list)
    """Each (N, 2) OMPL path planned (one per (re)plan), world metres."""
    trajectories: list[np.ndarray] = field(default_factory=list)
    """Each optimised trajectory's knot states (K, 5): px, py, yaw, v, omega."""
    executed: list[tuple[float, float, float, float]] = field(default_factory=list)
    """(t, x, y, yaw) of the pose estimate after every tick."""
    commands: list[tuple[float, float]] = field(default_factory=list)
    """(v, omega) sent at every tick, m/s and rad/s."""
    ompl_ms: list[float] = field(default_factory=list)
    traj_ms: list[float] = field(default_factory=list)
    mpc_ms: list[float] = field(default_factory=list)
    tracking_errors: list[float] = field(default_factory=list)
    """Distance from the pose estimate to the reference position at the same time, metres."""
    collisions: int = 0
    """Contacts the robot reported during the execution."""
    replans: int = 0
    recoveries: list[str] = field(default_factory=list)
    """Recovery manoeuvres performed, in order (e.g. "back_off", "rotate")."""
    fallbacks: dict[str, int] = field(default_factory=dict)
    """Counted fallbacks, e.g. {"trajopt": 1, "mpc_ipopt": 3}."""
    looks: int = 0
    """Forward views captured and integrated during the execution."""
    looks_skipped: int = 0
    """Rechecks without a capture: the rest of the path ran through mapped space."""
    turns_first: int = 0
    """Turns in place to the path's direction before a trajectory (optimising executor)."""
    detail: str = ""
    wall_s: float = 0.0

    @property
    def duration_s(self) -> float:
        """Robot time spent, seconds."""
        return self.executed[-1][0] - self.executed[0][0] if len(self.executed) > 1 else 0.0

    @property
    def path_length(self) -> float:
        """Length of the estimated executed path, metres."""
        if len(self.executed) < 2:
            return 0.0
        xy = np.array([e[1:3] for e in self.executed])
        return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))

    @property
    def tracking_rmse(self) -> float:
        return float(np.sqrt(np.mean(np.square(self.tracking_errors)))) if self.tracking_errors else 0.0

    def count_fallback(self, name: str) -> None:
        self.fallbacks[name] = self.fallbacks.get(name, 0) + 1


def fallback_counts(reports) -> dict[str, int]:
    """The fallbacks of `reports` (ExecutionReports) summed per name, names sorted."""
    out: dict[str, int] = {}
    for rep in reports:
        for name, n in rep.fallbacks.items():
            out[name] = out.get(name, 0) + int(n)
    return dict(sorted(out.items()))


class Driver:
    """One robot + its EKF: ticks, and the recovery manoeuvres built on them."""

    def __init__(self, robot: Robot, ekf: PoseEKF, on_tick: Callable[[StepResult], None] | None = None) -> None:
        self.robot = robot
        self.ekf = ekf
        self.on_tick = on_tick
        self.v_meas = 0.0
        self.omega_meas = 0.0
        self.time = 0.0

    @property
    def pose(self) -> Pose2D:
        return self.ekf.pose

    def estimate(self, res: StepResult) -> None:
        """Fuse one tick's odometry and pose fix into the EKF (a robot whose own fast loop
        steps the EKF overrides this with nothing)."""
        self.ekf.step(res.odometry, res.pose_fix)

    def tick(self, cmd: VelocityCommand, report: ExecutionReport) -> StepResult:
        res = self.robot.step(cmd)
        self.estimate(res)
        self.v_meas, self.omega_meas, self.time = res.odometry.v, res.odometry.omega, res.time
        p = self.ekf.pose
        report.executed.append((res.time, p.x, p.y, p.yaw))
        report.commands.append((cmd.v, cmd.omega))
        report.collisions += res.contacts
        if self.on_tick is not None:
            self.on_tick(res)
        return res

    def stop(self, report: ExecutionReport, max_ticks: int = 20) -> None:
        """Command zero until the measured speeds are ~0 (at most max_ticks)."""
        for _ in range(max_ticks):
            self.tick(VelocityCommand(0.0, 0.0), report)
            if abs(self.v_meas) < 0.01 and abs(self.omega_meas) < 0.02:
                return

    def back_off(self, report: ExecutionReport, distance: float = 0.15, speed: float = 0.1) -> None:
        """Stop, then reverse `distance` metres on odometry (the bumper side is the front)."""
        self.stop(report)
        start = self.pose
        for _ in range(int(3 * distance / speed / self.robot.spec.control_dt) + 5):
            p = self.pose
            if math.hypot(p.x - start.x, p.y - start.y) >= distance:
                break
            res = self.tick(VelocityCommand(-speed, 0.0), report)
            if res.contacts:
                break
        self.stop(report)
        report.recoveries.append("back_off")

    def rotate_by(self, report: ExecutionReport, angle: float, tol: float = 0.03,
                  timeout_s: float | None = None) -> bool:
        """Turn in place by `angle` radians on the pose estimate (P control within the turn-
        rate limit); True when within tol. Stops on a contact."""
        spec = self.robot.spec
        target = wrap_angle(self.pose.yaw + angle)
        limit = timeout_s if timeout_s is not None else abs(angle) / (0.5 * spec.omega_max) + 3.0
        for _ in range(int(limit / spec.control_dt) + 1):
            err = wrap_angle(target - self.pose.yaw)
            if abs(err) < tol and abs(self.omega_meas) < 0.1:
                return True
            w = float(np.clip(2.5 * err, -spec.omega_max, spec.omega_max))
            if abs(w) < 0.15 and abs(err) >= tol:
                w = math.copysign(0.15, err)
            if self.tick(VelocityCommand(0.0, w), report).contacts:
                self.stop(report)
                return False
        return abs(wrap_angle(target - self.pose.yaw)) < tol


class Stopwatch:
    """Wall-clock milliseconds of a block: `with Stopwatch() as sw: ...; sw.ms`."""

    def __enter__(self) -> Stopwatch:
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.ms = 1e3 * (time.perf_counter() - self._t)
