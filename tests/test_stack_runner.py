"""The robot-side stack (policy.stack) and the episode loop (policy.runner) on fakes: how the
stack is built (EKF start, executor choice), what observe and execute do (pure turns, the
executor, interrupted motions), and how run_episode steps, stops, records and survives an
agent's error. No simulator, no solver."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from test_executor import KinematicRobot
from test_navigability import make_view

from wmnav_plan.control.drive import PURE_TURN_R_M, Driver, ExecutionOutcome, ExecutionReport, PolarAction
from wmnav_plan.control.executor import ExecutorConfig, OptimisingExecutor
from wmnav_plan.control.naive import NaiveExecutor
from wmnav_plan.interfaces import (
    CameraSpec, Odometry, Panorama, Pose2D, PoseFix, RobotInterrupted, StepResult,
)
from wmnav_plan.perception.occupancy import FREE, OCCUPIED
from wmnav_plan.policy.records import StepRecord
from wmnav_plan.policy.runner import EpisodeTrace, run_episode
from wmnav_plan.policy.stack import StackConfig
from wmnav_plan.vlm.records import VLMCall

SPEC = CameraSpec(width=160, height=120)


def first_step(fix: Pose2D | None, std_xy: float = 0.02, std_yaw: float = 0.01) -> StepResult:
    """The StepResult a robot's reset gives: a pose fix at `fix`, or none."""
    return StepResult(0.0, Odometry(0.0, (0.0, 0.0, 0.0), 0.0, 0.0),
                      None if fix is None else PoseFix(fix, std_xy, std_yaw), 0)


class PanoramaRobot(KinematicRobot):
    """The kinematic robot with a fixed panorama: open floor, a wall 2 m ahead."""

    def capture_panorama(self) -> Panorama:
        views = tuple(make_view(SPEC, math.radians(h), boxes=((2.0, -3.0, 2.3, 3.0, 2.0),) if h == 0 else ())
                      for h in (0, 60, 120, 180, 240, 300))
        return Panorama(views, self.t)


class InterruptingRobot(KinematicRobot):
    """Raises RobotInterrupted on its first step."""

    def step(self, cmd):
        raise RobotInterrupted("link dropped")


class RecordingExecutor:
    """An executor that records its actions and reports a reached goal (replaces the
    optimising executor: no planning, no solves)."""

    name = "recording"

    def __init__(self, driver, occupancy, config) -> None:
        self.driver, self.occupancy, self.config = driver, occupancy, config
        self.actions: list[PolarAction] = []

    def execute(self, action: PolarAction) -> ExecutionReport:
        self.actions.append(action)
        return ExecutionReport(self.name, action, action.goal_from(self.driver.pose), reached=True,
                               reason=ExecutionOutcome.REACHED, collisions=2)

    def action_ended(self, start, end) -> None:
        self.ended = (start, end)


# -- StackConfig.build ---------------------------------------------------------------------
def test_an_unknown_executor_is_refused():
    with pytest.raises(ValueError, match="executor"):
        StackConfig(executor="teleport")


def test_the_ekf_starts_from_the_resets_pose_fix_before_a_start_guess():
    robot = KinematicRobot(Pose2D(1.0, 2.0, 0.5))
    stack = StackConfig().build(robot, first_step(Pose2D(1.0, 2.0, 0.5), std_xy=0.3, std_yaw=0.2),
                                start_guess=Pose2D(-4.0, 0.0, 0.0), optimising_cls=RecordingExecutor)
    assert (stack.pose.x, stack.pose.y, stack.pose.yaw) == pytest.approx((1.0, 2.0, 0.5))
    assert np.diag(stack.ekf.covariance) == pytest.approx([0.3 ** 2, 0.3 ** 2, 0.2 ** 2])  # the fix's own stds


def test_without_a_fix_the_ekf_starts_from_the_start_guess_with_the_configured_std():
    cfg = StackConfig(initial_std_xy=0.2, initial_std_yaw=0.1)
    stack = cfg.build(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), first_step(None), start_guess=Pose2D(-4.0, 3.0, 1.0),
                      optimising_cls=RecordingExecutor)
    assert (stack.pose.x, stack.pose.y, stack.pose.yaw) == pytest.approx((-4.0, 3.0, 1.0))
    assert np.diag(stack.ekf.covariance) == pytest.approx([0.2 ** 2, 0.2 ** 2, 0.1 ** 2])


def test_without_a_fix_or_a_start_guess_there_is_no_stack():
    with pytest.raises(ValueError, match="no pose fix"):
        StackConfig().build(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), first_step(None))


def test_every_part_gets_its_own_config():
    from wmnav_plan.control.executor import ExecutorConfig
    from wmnav_plan.control.naive import NaiveConfig
    from wmnav_plan.estimation.ekf import EKFConfig
    from wmnav_plan.perception.occupancy import OccupancyConfig

    cfg = StackConfig(ekf=EKFConfig(initial_std_xy=0.4), occupancy=OccupancyConfig(resolution=0.1),
                      execution=ExecutorConfig(max_replans=1), naive=NaiveConfig(goal_tolerance=0.3))
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    opt = cfg.build(robot, first_step(Pose2D(0.0, 0.0, 0.0)), optimising_cls=RecordingExecutor)
    assert opt.ekf.config == cfg.ekf and opt.occupancy.config == cfg.occupancy and opt.executor.config == cfg.execution
    naive = replace(cfg, executor="naive").build(robot, first_step(Pose2D(0.0, 0.0, 0.0)))
    assert naive.executor.config == cfg.naive


def test_the_configured_executor_and_driver_are_built():
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    ticks = []

    class MyDriver(Driver):
        pass

    opt = StackConfig().build(robot, first_step(Pose2D(0.0, 0.0, 0.0)), on_tick=ticks.append, driver_cls=MyDriver,
                              optimising_cls=RecordingExecutor)
    assert type(opt.executor) is RecordingExecutor and type(opt.driver) is MyDriver
    assert opt.executor.driver is opt.driver and opt.executor.occupancy is opt.occupancy
    assert opt.driver.ekf is opt.ekf and opt.driver.robot is robot and opt.driver.on_tick == ticks.append
    naive = StackConfig(executor="naive").build(robot, first_step(Pose2D(0.0, 0.0, 0.0)), optimising_cls=RecordingExecutor)
    assert type(naive.executor) is NaiveExecutor and naive.executor.driver is naive.driver
    default = StackConfig().build(robot, first_step(Pose2D(0.0, 0.0, 0.0)))
    assert type(default.executor) is OptimisingExecutor and type(default.driver) is Driver


# -- NavStack ----------------------------------------------------------------------------------
def test_observe_maps_every_view_at_the_ekf_pose_and_reports_the_panorama():
    """The robot stands at the origin but the EKF believes (5, 0): the wall 2 m ahead goes on
    the map at x = 7, where the estimate puts it."""
    robot = PanoramaRobot(Pose2D(0.0, 0.0, 0.0))
    stack = StackConfig().build(robot, first_step(None), start_guess=Pose2D(5.0, 0.0, 0.0),
                                optimising_cls=RecordingExecutor)
    seen = []
    stack.on_observe = seen.append
    pano = stack.observe()
    assert seen == [pano] and len(pano.views) == 6
    occ = stack.occupancy
    assert occ.state[occ.to_cell(7.02, 0.0)] == OCCUPIED
    assert occ.state[occ.to_cell(6.0, 0.0)] == FREE
    for x, y in ((5.0, 1.5), (5.0, -1.5), (3.5, 0.0)):  # the views at 120, 240 and 180 deg too
        assert occ.state[occ.to_cell(x, y)] == FREE, (x, y)
    assert occ.state[occ.to_cell(2.02, 0.0)] != OCCUPIED  # where the true pose would put the wall


def test_a_short_action_is_a_turn_in_place_and_a_longer_one_goes_to_the_executor():
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    stack = StackConfig().build(robot, first_step(Pose2D(0.0, 0.0, 0.0)), optimising_cls=RecordingExecutor)
    turn = stack.execute(PolarAction(PURE_TURN_R_M - 0.01, math.pi / 2))
    assert turn.executor == "turn" and turn.reached and turn.reason == ExecutionOutcome.REACHED
    assert turn.goal == (0.0, 0.0) and turn.action.theta == math.pi / 2
    assert robot.pose.yaw == pytest.approx(math.pi / 2, abs=0.05)
    assert math.hypot(robot.pose.x, robot.pose.y) < 0.01  # turned, did not drive
    assert abs(turn.commands[-1][0]) < 1e-9 and abs(robot.pose.yaw - stack.pose.yaw) < 0.05
    assert stack.executor.actions == []
    move = stack.execute(PolarAction(PURE_TURN_R_M, 0.3))
    assert stack.executor.actions == [PolarAction(PURE_TURN_R_M, 0.3)] and move.executor == "recording"
    assert stack.reports == [turn, move]
    assert stack.collisions == 2  # the executor's report counts, the turn had none


def test_a_turn_that_does_not_get_there_is_a_timeout_or_a_collision():
    frozen = KinematicRobot(Pose2D(0.0, 0.0, 0.0), frozen=True)
    stack = StackConfig().build(frozen, first_step(Pose2D(0.0, 0.0, 0.0)), optimising_cls=RecordingExecutor)
    rep = stack.execute(PolarAction(0.0, 1.0))
    assert not rep.reached and rep.reason == ExecutionOutcome.TIMEOUT and rep.collisions == 0

    class BumpingRobot(KinematicRobot):
        def step(self, cmd):
            res = super().step(cmd)
            return StepResult(res.time, res.odometry, res.pose_fix, 1 if cmd.omega else 0)

    stack = StackConfig().build(BumpingRobot(Pose2D(0.0, 0.0, 0.0)), first_step(Pose2D(0.0, 0.0, 0.0)),
                                optimising_cls=RecordingExecutor)
    rep = stack.execute(PolarAction(0.0, 1.0))
    assert not rep.reached and rep.reason == ExecutionOutcome.COLLISION and rep.collisions >= 1
    assert stack.collisions == rep.collisions


def test_a_turn_ends_stopped():
    """The turn's report ends with the stop's zero commands (the robot is not left spinning)."""
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    stack = StackConfig().build(robot, first_step(Pose2D(0.0, 0.0, 0.0)), optimising_cls=RecordingExecutor)
    rep = stack.execute(PolarAction(0.0, -1.0))
    assert rep.reached and rep.commands[-1] == (0.0, 0.0)


@pytest.mark.parametrize("r", [0.0, 0.05, 1.0])
def test_an_interrupted_motion_ends_with_its_reason_and_is_kept(r):
    robot = InterruptingRobot(Pose2D(1.0, 1.0, math.pi / 2))
    stack = StackConfig(executor="naive").build(robot, first_step(Pose2D(1.0, 1.0, math.pi / 2)))
    rep = stack.execute(PolarAction(r, 0.0))
    assert rep.reason == ExecutionOutcome.INTERRUPTED and not rep.reached and rep.detail == "link dropped"
    turn = r < PURE_TURN_R_M
    assert rep.executor == ("turn" if turn else "naive") and rep.action == PolarAction(r, 0.0)
    assert rep.goal == pytest.approx((1.0, 1.0 + (0.0 if turn else r)))  # a move's goal is where it was going
    assert stack.reports == [rep]


# -- run_episode -------------------------------------------------------------------------------
class ScriptedAgent:
    """An agent whose k-th step returns a record (stop at `stop_at`) or raises at `fail_at`."""

    name = "scripted"

    def __init__(self, stop_at: int | None = None, fail_at: int | None = None, calls=()) -> None:
        self.stop_at, self.fail_at, self.calls = stop_at, fail_at, list(calls)
        self.resets: list[tuple[str, object]] = []
        self.k = 0

    def reset(self, goal_category, stack) -> None:
        self.resets.append((goal_category, stack))
        self.k = 0

    def step(self) -> StepRecord:
        k, self.k = self.k, self.k + 1
        if k == self.fail_at:
            raise KeyError("no such marker")
        rec = StepRecord(k, vlm_calls=list(self.calls))
        rec.stop = k == self.stop_at
        return rec


def test_an_episode_resets_the_agent_and_ends_at_its_stop():
    agent, stack, seen = ScriptedAgent(stop_at=2), object(), []
    trace = run_episode(agent, stack, "bed", max_steps=10, on_step=seen.append)
    assert agent.resets == [("bed", stack)]
    assert [r.step for r in trace.records] == [0, 1, 2] and trace.steps == 3
    assert trace.stopped and trace.error == "" and seen == trace.records


def test_an_episode_without_a_stop_ends_at_the_step_budget():
    agent = ScriptedAgent()
    trace = run_episode(agent, object(), "bed", max_steps=4)
    assert trace.steps == 4 and agent.k == 4 and not trace.stopped and trace.error == ""


def test_a_stop_at_the_last_allowed_step_counts():
    trace = run_episode(ScriptedAgent(stop_at=3), object(), "bed", max_steps=4)
    assert trace.steps == 4 and trace.stopped


def test_the_default_step_budget_is_40():
    assert run_episode(ScriptedAgent(), object(), "bed").steps == 40


def test_an_agent_error_ends_the_episode_and_keeps_the_steps_before_it(caplog):
    agent, seen = ScriptedAgent(fail_at=2), []
    with caplog.at_level("ERROR", logger="wmnav_plan.policy.runner"):
        trace = run_episode(agent, object(), "bed", max_steps=10, on_step=seen.append)
    assert "step 2 of scripted failed" in caplog.text and "no such marker" in caplog.text  # with the traceback
    assert [r.step for r in trace.records] == [0, 1] and seen == trace.records
    assert trace.error == "step 2: KeyError: 'no such marker'" and not trace.stopped
    assert agent.k == 3  # nothing after the failed step


def test_ground_truth_goes_into_the_records_only():
    """truth() is read at the start of every step (before the agent moves); the agent is
    never given it."""
    poses = iter([Pose2D(0.0, 0.0, 0.0), Pose2D(1.0, 2.0, 0.5), Pose2D(3.0, 4.0, -1.0)])
    trace = run_episode(ScriptedAgent(stop_at=2), object(), "bed", max_steps=5, truth=lambda: next(poses))
    assert [r.pose_true for r in trace.records] == [(0.0, 0.0, 0.0), (1.0, 2.0, 0.5), (3.0, 4.0, -1.0)]
    assert run_episode(ScriptedAgent(stop_at=0), object(), "bed").records[0].pose_true is None


def test_the_trace_counts_calls_failures_and_tokens_over_all_steps():
    calls = [VLMCall("predict", "p", "r", "strict", 100, 10), VLMCall("plan", "p", "", "error", 7, 0),
             VLMCall("explore_action", "p", "x", "fallback", 50, 5), VLMCall("goal", "p", "1", "tolerant", 1, 2)]
    trace = run_episode(ScriptedAgent(stop_at=2, calls=calls), object(), "bed", max_steps=10)
    assert trace.vlm_calls == 3 * 4
    assert trace.parse_failures == 3 * 2  # "fallback" and "error", not "tolerant"
    assert trace.tokens == (3 * 158, 3 * 17)
    assert EpisodeTrace().tokens == (0, 0) and EpisodeTrace().steps == 0


def test_the_episodes_wall_time_is_its_own_duration():
    import time

    t0 = time.perf_counter()
    trace = run_episode(ScriptedAgent(stop_at=1), object(), "bed")
    outer = time.perf_counter() - t0
    assert 0.0 < trace.wall_s <= outer


def test_reachable_asks_the_built_executor_at_the_ekf_pose():
    """NavStack.reachable is the executor's: with the optimising executor a wall seen 2 m ahead
    walls off nothing in front of it but the far side of a sealed box is refused; the naive
    executor says yes to everything."""
    robot = PanoramaRobot(Pose2D(0.0, 0.0, 0.0))
    stack = StackConfig().build(robot, first_step(Pose2D(0.0, 0.0, 0.0)))
    stack.observe()
    occ = stack.occupancy
    assert stack.reachable([(1.0, 0.0), (1.0, 1.0)]).tolist() == [True, True]
    i, j = occ.to_cell(-3.0, 3.0)
    state = occ.state.copy()
    state[i - 30:i + 31, j - 30:j + 31] = OCCUPIED
    state[i - 29:i + 30, j - 29:j + 30] = FREE  # a sealed box around (-3, 3), 3 m across (beyond the snap radius)
    stack.occupancy = stack.executor.occupancy = type(occ).from_layout(state, occ.origin)
    assert stack.reachable([(-3.0, 3.0), (1.0, 0.0)]).tolist() == [False, True]
    naive = StackConfig(executor="naive").build(robot, first_step(Pose2D(0.0, 0.0, 0.0)))
    assert naive.reachable([(-3.0, 3.0)]).tolist() == [True]


def test_enclosed_by_the_inflation_the_map_is_inflated_less_and_only_the_plan_that_needs_it_uses_it():
    """A robot in a room whose one way out (0.5 m wide; the robot is 0.36 m across) the
    map's inflation closes: after a panorama's map update the stack inflates by radius +
    enclosed_margin, so the corridor beyond is reachable. A move inside the room still plans
    with the configured inflation (fallback "enclosed" only); the move out plans on the
    smaller one ("enclosed_plan" too) without a contact; from the corridor, whose frontier
    the configured inflation reaches, the map is inflated as configured again.
    enclosed_margin None never changes the inflation."""
    from test_frontier import pocket

    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    stack = StackConfig(execution=ExecutorConfig(recheck_s=None)).build(robot, first_step(Pose2D(0.0, 0.0, 0.0)))
    stack.occupancy = stack.executor.occupancy = pocket()
    assert not stack.enclosed and not stack.reachable([(2.5, 0.0)])[0]
    stack.update_enclosed()
    assert stack.enclosed and stack.reachable([(2.5, 0.0)])[0]
    inside = stack.execute(PolarAction(0.5, math.pi / 2))
    assert inside.reached and inside.fallbacks == {"enclosed": 1}, (inside.fallbacks, inside.detail)
    p = stack.pose
    out = stack.execute(PolarAction(math.hypot(2.5 - p.x, p.y), math.atan2(-p.y, 2.5 - p.x) - p.yaw))  # to (2.5, 0)
    assert out.reached and out.collisions == 0, out.detail
    assert out.fallbacks.get("enclosed") == 1 and out.fallbacks.get("enclosed_plan") == 1
    assert math.dist((robot.pose.x, robot.pose.y), (2.5, 0.0)) < 0.15
    stack.update_enclosed()
    assert not stack.enclosed and stack.occupancy.inflation_margin == pytest.approx(0.10)
    never = StackConfig(enclosed_margin=None).build(KinematicRobot(Pose2D(0.0, 0.0, 0.0)),
                                                    first_step(Pose2D(0.0, 0.0, 0.0)))
    never.occupancy = never.executor.occupancy = pocket()
    never.update_enclosed()
    assert not never.enclosed and not never.reachable([(2.5, 0.0)])[0]
    with pytest.raises(ValueError, match="enclosed_margin"):
        StackConfig(enclosed_margin=-0.1)


def test_with_only_small_frontiers_on_the_inflated_map_the_stack_inflates_less_where_that_reaches_a_big_one():
    """The inflation as configured closes the room's opening and leaves the walled corridor
    beyond it a frontier of 18 cells (below enclosed_min_cells, 20): the map has no frontier
    group at all, so the first rule (one elsewhere, none reachable) cannot tell. Inflated by
    radius + enclosed_margin the opening is open and the corridor's end is 22 cells: the
    stack takes that inflation. Where even that leaves only small groups (a corridor 1.3 m
    across: 18 cells), or from where the configured inflation reaches a big group, the map
    stays as configured."""
    from test_frontier import narrow_pocket

    def stack_on(occ, at=(0.0, 0.0)):
        robot = KinematicRobot(Pose2D(at[0], at[1], 0.0))
        stack = StackConfig(execution=ExecutorConfig(recheck_s=None)).build(robot, first_step(Pose2D(at[0], at[1], 0.0)))
        stack.occupancy = stack.executor.occupancy = occ
        stack.update_enclosed()
        return stack

    stack = stack_on(narrow_pocket())
    assert stack.enclosed and stack.occupancy.inflation_margin == pytest.approx(0.03)
    assert stack.reachable([(2.0, 0.0)])[0]
    assert not stack_on(narrow_pocket(1.3)).enclosed
    assert stack_on(narrow_pocket(1.3)).occupancy.inflation_margin == pytest.approx(0.10)
    assert stack_on(narrow_pocket(1.6)).enclosed  # 20 cells as configured, not reachable: the first rule
    assert not stack_on(narrow_pocket(1.6), at=(2.0, 0.0)).enclosed
    with pytest.raises(ValueError, match="enclosed_min_cells"):
        StackConfig(enclosed_min_cells=0)


def test_the_stacks_nearest_frontier_is_found_on_the_map_inflated_as_the_executor_plans():
    """pocket(): the corridor's frontier lies beyond an opening the configured inflation
    closes, so there is none to go to; once the robot has stood still for squeeze_stall
    executions the executor plans on radius + squeeze_margin, and the stack's nearest
    frontier is the corridor's, found on that inflation. The map's own inflation is left as
    it was."""
    from test_frontier import pocket

    stack = StackConfig(enclosed_margin=None, execution=ExecutorConfig(recheck_s=None)).build(
        KinematicRobot(Pose2D(0.0, 0.0, 0.0)), first_step(Pose2D(0.0, 0.0, 0.0)))
    stack.occupancy = stack.executor.occupancy = pocket()
    assert stack.executor.planning_margin is None and stack.nearest_frontier() is None
    for _ in range(stack.executor.config.squeeze_stall):
        stack.executor.action_ended((0.0, 0.0), (0.0, 0.0))
    assert stack.executor.planning_margin == pytest.approx(0.03)
    f = stack.nearest_frontier()
    assert f is not None and f[0] > 1.05 and abs(f[1]) <= 0.55
    assert stack.occupancy.inflation_margin == pytest.approx(0.10)
    stack.executor.action_ended((0.0, 0.0), (0.5, 0.0))  # it moved: plans as configured again
    assert stack.executor.planning_margin is None and stack.nearest_frontier() is None


def test_once_squeezed_a_small_frontier_group_counts_when_no_usual_one_is_reachable():
    """A walled room, all seen but one unknown cell 1 m from the robot: its four free
    neighbours are a frontier group below nearest_frontier's usual 8 cells, so there is no
    frontier. After three actions that left the robot in place (the executor squeezed) the
    small group is the target; squeezed_frontier_cells None keeps the usual size."""
    from wmnav_plan.perception.occupancy import UNKNOWN, OccupancyMap

    state = np.full((80, 80), UNKNOWN, dtype=np.int8)  # 4 x 4 m from (-2, -2)
    state[16:64, 16:64] = OCCUPIED
    state[20:60, 20:60] = FREE  # the room, walled 0.2 m thick
    state[40, 50] = UNKNOWN  # one unseen cell at (0.525, 0.025), 1 m from the robot at (-0.5, 0)
    for small in (1, None):
        robot = KinematicRobot(Pose2D(-0.5, 0.0, 0.0))
        stack = StackConfig(execution=ExecutorConfig(recheck_s=None), squeezed_frontier_cells=small).build(
            robot, first_step(Pose2D(-0.5, 0.0, 0.0)))
        stack.occupancy = stack.executor.occupancy = OccupancyMap.from_layout(state, (-2.0, -2.0))
        assert stack.nearest_frontier() is None
        for _ in range(3):
            stack.executor.action_ended((-0.5, 0.0), (-0.5, 0.0))
        assert stack.executor.squeezed
        got = stack.nearest_frontier()
        if small is None:
            assert got is None
        else:
            assert got is not None and math.dist(got, (0.525, 0.025)) < 0.1
    with pytest.raises(ValueError, match="squeezed_frontier_cells"):
        StackConfig(squeezed_frontier_cells=0)
