"""The robot-side stack every agent drives: EKF pose, occupancy/explored map, and an
executor, built from one config around a Robot.

`observe()` captures the panorama and integrates its views into the map at the EKF pose;
`execute(action)` runs one polar action through the chosen executor; `turn(angle)` rotates in
place. The pose everything uses is the EKF's; ground truth never enters here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from wmnav_plan.control.drive import PURE_TURN_R_M, Driver, ExecutionOutcome, ExecutionReport, PolarAction
from wmnav_plan.control.executor import ExecutorConfig, OptimisingExecutor
from wmnav_plan.control.naive import NaiveConfig, NaiveExecutor
from wmnav_plan.estimation.ekf import EKFConfig, PoseEKF
from wmnav_plan.interfaces import Panorama, Pose2D, Robot, RobotInterrupted, StepResult
from wmnav_plan.perception.occupancy import OccupancyConfig, OccupancyMap

from .frontier import frontier_reachable, nearest_frontier

EXECUTORS = ("optimising", "naive")


@dataclass(frozen=True)
class StackConfig:
    """How the robot side is built (see module docstring)."""

    executor: str = "optimising"
    """"optimising" (OMPL -> CasADi -> MPC) or "naive" (turn, then drive straight)."""
    ekf: EKFConfig = field(default_factory=EKFConfig)
    occupancy: OccupancyConfig = field(default_factory=OccupancyConfig)
    execution: ExecutorConfig = field(default_factory=ExecutorConfig)
    naive: NaiveConfig = field(default_factory=NaiveConfig)
    initial_std_xy: float = 0.05
    """Initial position uncertainty when the EKF starts from a known start pose, metres."""
    initial_std_yaw: float = math.radians(3.0)
    """Initial heading uncertainty, radians."""
    enclosed_margin: float | None = 0.03
    """When, after a panorama, the robot can reach no frontier group of enclosed_min_cells
    on the map inflated as configured (OccupancyConfig.inflation_margin) while the map has
    one elsewhere, or while it has none but can reach one on the map inflated by the robot's
    radius + this, the map is inflated by the robot's radius + this instead, for every reader
    (the executor's planning, the agents' frontiers and reachability), until a frontier is
    reachable again at the configured margin; executions meanwhile count the fallback
    "enclosed" (None = never). The map places walls and furniture up to a cell or two nearer
    than they are, so a passage the robot fits through can close on the inflated map and
    leave it a pocket: generated episode 30 (a dining room's table and chairs 0.72 m from a
    wall, the only way to the TV) went back and forth inside one for 34 steps while moving,
    where the executor's squeeze_stall (the robot not moving) never triggers. The second
    case: a start between a fridge and a kitchen island 0.64 m apart (ProcTHOR h0033), where
    the configured inflation leaves every frontier group smaller than enclosed_min_cells."""
    enclosed_min_cells: int = 20
    """See enclosed_margin: smaller frontier groups (a gap behind furniture) do not count,
    cells."""
    squeezed_frontier_cells: int | None = 1
    """nearest_frontier's smallest group while the executor plans squeezed (the robot has
    stood still for ExecutorConfig.squeeze_stall actions) and no group of the usual size is
    reachable, cells (None = the usual size always): the way out of a pocket can show as a few
    frontier cells where the unknown beyond it meets the free cells only at a corner. In
    ProcTHOR h0033 (benchmark episode 28) the robot, walled in at the squeeze margin by
    furniture on three sides, turned in place 10 times in a row while a 0.1 m corridor led to
    6 such cells."""

    def __post_init__(self) -> None:
        if self.executor not in EXECUTORS:
            raise ValueError(f"executor must be one of {EXECUTORS}, got {self.executor!r}")
        if self.enclosed_margin is not None and self.enclosed_margin < 0:
            raise ValueError(f"enclosed_margin must be >= 0 or None, got {self.enclosed_margin}")
        if self.enclosed_min_cells < 1:
            raise ValueError(f"enclosed_min_cells must be >= 1, got {self.enclosed_min_cells}")
        if self.squeezed_frontier_cells is not None and self.squeezed_frontier_cells < 1:
            raise ValueError(f"squeezed_frontier_cells must be >= 1 or None, got {self.squeezed_frontier_cells}")

    def build(self, robot: Robot, first: StepResult, start_guess: Pose2D | None = None,
              on_tick: Callable[[StepResult], None] | None = None, driver_cls: type[Driver] = Driver,
              optimising_cls: type[OptimisingExecutor] = OptimisingExecutor) -> NavStack:
        """Build around `robot` after its reset; the EKF starts from the reset's pose fix, or
        from `start_guess` (a known start) when there is none. `driver_cls` and
        `optimising_cls` replace the lock-step driver and executor (the real-time deployment
        uses its own, wmnav_plan.deploy.realtime)."""
        ekf = PoseEKF(self.ekf)
        if first.pose_fix is not None:
            ekf.reset(first.pose_fix.pose, first.pose_fix.std_xy, first.pose_fix.std_yaw)
        elif start_guess is not None:
            ekf.reset(start_guess, self.initial_std_xy, self.initial_std_yaw)
        else:
            raise ValueError("the robot gave no pose fix at reset and no start pose was given")
        occ = OccupancyMap(self.occupancy)
        driver = driver_cls(robot, ekf, on_tick=on_tick)
        if self.executor == "optimising":
            executor = optimising_cls(driver, occ, self.execution)
        else:
            executor = NaiveExecutor(driver, self.naive)
        return NavStack(robot, ekf, occ, driver, executor, enclosed_margin=self.enclosed_margin,
                        enclosed_min_cells=self.enclosed_min_cells,
                        squeezed_frontier_cells=self.squeezed_frontier_cells)


@dataclass
class NavStack:
    robot: Robot
    ekf: PoseEKF
    occupancy: OccupancyMap
    driver: Driver
    executor: OptimisingExecutor | NaiveExecutor
    reports: list[ExecutionReport] = field(default_factory=list)
    """Every execution so far, in order."""
    on_observe: Callable[[Panorama], None] | None = None
    """Called with every panorama observed (for logs and pictures)."""
    enclosed_margin: float | None = None
    """See StackConfig.enclosed_margin."""
    enclosed_min_cells: int = 20
    """See StackConfig.enclosed_min_cells."""
    squeezed_frontier_cells: int | None = None
    """See StackConfig.squeezed_frontier_cells."""

    @property
    def pose(self) -> Pose2D:
        return self.ekf.pose

    def observe(self) -> Panorama:
        pano = self.robot.capture_panorama()
        pose = self.ekf.pose
        for view in pano.views:
            self.occupancy.integrate(view, pose)
        self.update_enclosed()
        if self.on_observe is not None:
            self.on_observe(pano)
        return pano

    def execute(self, action: PolarAction) -> ExecutionReport:
        """Execute a polar action; a pure turn (r < PURE_TURN_R_M) rotates in place. A motion
        cut short from outside (RobotInterrupted) ends with the reason "interrupted"."""
        turn = action.r < PURE_TURN_R_M
        kind = "turn" if turn else self.executor.name
        start = (self.pose.x, self.pose.y)
        try:
            if turn:
                rep = ExecutionReport("turn", action, start)
                rep.reached = self.driver.rotate_by(rep, action.theta)
                rep.reason = ExecutionOutcome.REACHED if rep.reached else (
                    ExecutionOutcome.COLLISION if rep.collisions else ExecutionOutcome.TIMEOUT)
                self.driver.stop(rep)
            else:
                rep = self.executor.execute(action)
        except RobotInterrupted as e:
            rep = ExecutionReport(kind, action, start if turn else action.goal_from(self.pose),
                                  reason=ExecutionOutcome.INTERRUPTED, detail=str(e))
        if self.enclosed:
            rep.count_fallback("enclosed")
        self.reports.append(rep)
        self.executor.action_ended(start, (self.pose.x, self.pose.y))
        return rep

    @property
    def enclosed(self) -> bool:
        """Whether the map is inflated by enclosed_margin now (see StackConfig.enclosed_margin)."""
        occ = self.occupancy
        return occ.inflation_margin != occ.config.inflation_margin

    def update_enclosed(self) -> None:
        """Inflate the map by enclosed_margin when the robot is enclosed, by the configured
        margin otherwise (see StackConfig.enclosed_margin); observe() calls it."""
        if self.enclosed_margin is None:
            return
        occ, p = self.occupancy, self.pose
        occ.set_inflation_margin(None)
        reach = frontier_reachable(occ, p.x, p.y, self.enclosed_min_cells)
        if reach is True:
            return
        occ.set_inflation_margin(self.enclosed_margin)
        if reach is None and frontier_reachable(occ, p.x, p.y, self.enclosed_min_cells) is not True:
            occ.set_inflation_margin(None)

    def nearest_frontier(self) -> tuple[float, float] | None:
        """World (x, y) of the nearest frontier group the robot can reach from the pose
        estimate (policy.frontier.nearest_frontier), on the map inflated as the executor
        plans now (its squeeze margin once the robot has stood still a while: a frontier
        the configured inflation closes off is then reachable, as the executor's plans are;
        then also a smaller group, StackConfig.squeezed_frontier_cells, when no usual one is),
        or None."""
        occ, p = self.occupancy, self.pose
        margin = self.executor.planning_margin
        small = self.squeezed_frontier_cells if self.executor.squeezed else None
        own = occ.inflation_margin
        if margin is not None and margin != own:
            occ.set_inflation_margin(margin)
        try:
            target = nearest_frontier(occ, p.x, p.y)
            if target is None and small is not None:
                target = nearest_frontier(occ, p.x, p.y, min_size=small)
            return target
        finally:
            if occ.inflation_margin != own:
                occ.set_inflation_margin(own)

    def reachable(self, points) -> np.ndarray:
        """bool (N,): which world points (N, 2) the executor can plan to from the pose
        estimate (a move to the others would end "no_path" where it stands)."""
        return self.executor.reachable(points)

    @property
    def collisions(self) -> int:
        return sum(r.collisions for r in self.reports)
