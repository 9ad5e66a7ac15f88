"""The execution layer end to end: one polar action in pybullet reaches its goal without a
contact (both executors), and each failure mode triggers its recovery (on a kinematic fake
robot, where failures can be forced)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmnav_plan.control.drive import Driver, PolarAction
from wmnav_plan.control.executor import ExecutorConfig, OptimisingExecutor
from wmnav_plan.control.naive import NaiveExecutor
from wmnav_plan.estimation.ekf import PoseEKF
from wmnav_plan.grid import polyline_length
from wmnav_plan.interfaces import (
    CameraSpec, Odometry, Pose2D, PoseFix, RobotSpec, StepResult, VelocityCommand, wrap_angle,
)
from wmnav_plan.perception.occupancy import OccupancyConfig, OccupancyMap
from wmnav_plan.planning.trajopt import Trajectory

SMALL = CameraSpec(width=160, height=120)


# -- a kinematic robot implementing the Robot protocol (no camera) --------------------------
class KinematicRobot:
    """Unicycle integrating the commanded (v, omega) exactly; options force failures."""

    camera = SMALL

    def __init__(self, pose: Pose2D, *, frozen: bool = False, contact_at: float | None = None,
                 fix_rate: float = 1.0, speed_scale: float = 1.0) -> None:
        self.spec = RobotSpec()
        self.pose = pose
        self.t = 0.0
        self.frozen = frozen
        self.contact_at = contact_at
        self.fix_rate = fix_rate
        self._next_fix = 0.0
        self.travelled = 0.0
        self.speed_scale = speed_scale

    def step(self, cmd: VelocityCommand) -> StepResult:
        dt = self.spec.control_dt
        v = float(np.clip(cmd.v, -self.spec.v_max, self.spec.v_max))
        w = float(np.clip(cmd.omega, -self.spec.omega_max, self.spec.omega_max))
        v, w = v * self.speed_scale, w * self.speed_scale
        if self.frozen:
            v = w = 0.0
        p = self.pose
        yaw = p.yaw + 0.5 * w * dt
        self.pose = Pose2D(p.x + v * dt * math.cos(yaw), p.y + v * dt * math.sin(yaw), wrap_angle(p.yaw + w * dt))
        self.travelled += abs(v) * dt
        self.t += dt
        contacts = 0
        if self.contact_at is not None and self.travelled >= self.contact_at:
            contacts, self.contact_at = 1, None
        fix = None
        if self.fix_rate and self.t >= self._next_fix:
            self._next_fix += 1.0 / self.fix_rate
            fix = PoseFix(self.pose, 0.02, 0.02)
        odo = Odometry(dt, (v * dt, 0.0, w * dt), v, w)
        return StepResult(self.t, odo, fix, contacts)

    def capture(self, yaw_offset: float = 0.0, scale: int = 1):
        raise RuntimeError("this fake robot has no camera")

    def capture_panorama(self):
        raise RuntimeError("this fake robot has no camera")


def open_map(walls: list[tuple[float, float, float, float]] = ()) -> OccupancyMap:
    """An occupancy map of a 10 x 10 m area with everything free and given wall rectangles
    (x0, y0, x1, y1) occupied."""
    res = OccupancyConfig().resolution
    state = np.zeros((200, 200), dtype=np.int8)
    for x0, y0, x1, y1 in walls:
        state[int((y0 + 5.0) / res):int((y1 + 5.0) / res) + 1, int((x0 + 5.0) / res):int((x1 + 5.0) / res) + 1] = 1
    return OccupancyMap.from_layout(state, (-5.0, -5.0))


def make(robot, occ, **cfg):
    ekf = PoseEKF()
    ekf.reset(robot.pose, 0.01, 0.01)
    return OptimisingExecutor(Driver(robot, ekf), occ, ExecutorConfig(recheck_s=None, **cfg))


# -- failure modes -------------------------------------------------------------------------
def test_reaches_goal_around_a_wall_on_kinematic_robot():
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    ex = make(robot, open_map([(1.0, -1.0, 1.2, 1.0)]))  # a wall across the straight line
    rep = ex.execute(PolarAction(2.5, 0.0))
    assert rep.reached, rep.detail
    assert math.dist((robot.pose.x, robot.pose.y), (2.5, 0.0)) < 0.15
    path = rep.planned_paths[0]
    assert np.max(np.abs(path[:, 1])) > 1.0  # it went around the wall
    assert rep.collisions == 0 and rep.trajectories and rep.mpc_ms


def test_no_path_rotates_towards_the_goal_and_reports():
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    box = [(1.5, -1.5, 3.5, -1.3), (1.5, 1.3, 3.5, 1.5), (1.5, -1.5, 1.7, 1.5), (3.3, -1.5, 3.5, 1.5)]
    robot2 = KinematicRobot(Pose2D(0.0, 0.0, math.pi / 2))
    ex2 = make(robot2, open_map(box))
    rep2 = ex2.execute(PolarAction(2.5, -math.pi / 2))  # goal (2.5, 0) inside the box
    assert not rep2.reached and rep2.reason == "no_path"
    assert "rotate" in rep2.recoveries
    assert abs(wrap_angle(robot2.pose.yaw - 0.0)) < 0.1  # now facing the goal


def test_a_long_detour_for_a_short_move_is_not_driven():
    """A wall 5 m long between the robot and a goal 1.5 m ahead: the only way is around its
    end (about 6 m), more than max_detour x 1.5 m + detour_slack (4 m): not driven, reported as
    no path (a "detour" fallback), the robot turned to the goal; with no limit, or for a move
    approaching a located goal (ProcTHOR h0005, ep 5: refused, the approaches to a TV 2.5 m
    off failed twice and the TV was given up), it is
    driven."""
    wall = [(0.7, -4.9, 0.8, 2.5)]
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    rep = make(robot, open_map(wall)).execute(PolarAction(1.5, 0.0))
    assert rep.reason == "no_path" and rep.fallbacks == {"detour": 1} and not rep.planned_paths
    assert math.hypot(robot.pose.x, robot.pose.y) < 0.05 and "detour" in rep.detail
    for action, cfg in ((PolarAction(1.5, 0.0), {"max_detour": None}), (PolarAction(1.5, 0.0, approach=True), {})):
        free = KinematicRobot(Pose2D(0.0, 0.0, 0.0))  # no limit, or a move approaching a located goal
        rep = make(free, open_map(wall), **cfg).execute(action)
        assert rep.reached and polyline_length(rep.planned_paths[0]) > 4.0


def test_collision_backs_off_and_replans():
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0), contact_at=0.5)
    ex = make(robot, open_map())
    rep = ex.execute(PolarAction(2.0, 0.0))
    assert rep.collisions == 1
    assert "back_off" in rep.recoveries
    assert rep.replans >= 1 and len(rep.planned_paths) >= 2
    assert rep.reached  # the (fake) obstacle is gone after the back-off


def test_back_off_reverses_only_as_far_as_the_map_shows_room_behind():
    """The camera looks forward: a back-off sees behind only through the map. With a mapped
    cabinet 0.4 m behind the robot's centre it reverses only until its footprint (inflation
    radius + back_off_margin) would reach it; with one 0.3 m behind it does not reverse at all
    but turns in place; a cabinet in
    front (the one just touched) does not stop it."""
    radius = OccupancyConfig().inflation_radius + ExecutorConfig().back_off_margin
    for gap, refused in ((0.4, False), (0.3, True)):
        robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0), contact_at=0.02)
        ex = make(robot, open_map([(-gap - 0.3, -0.5, -gap, 0.5)]))
        cells = ex.occupancy.occupied_near(0.0, 0.0, 1.0)
        nearest = float(np.min(np.hypot(cells[:, 0], cells[:, 1])))  # the cabinet's nearest cell centre
        assert ex.reverse_room(0.15) == pytest.approx(max(nearest - radius, 0.0), abs=0.026)
        rep = ex.execute(PolarAction(1.0, 0.0))
        assert rep.collisions == 1
        assert rep.recoveries[0] == ("back_off_refused" if refused else "back_off")
        if refused:
            assert rep.recoveries[1] == "rotate"  # a quarter turn in place instead
        min_x = min(e[1] for e in rep.executed)
        assert min_x > -gap + RobotSpec().radius  # never reversed into it
        assert rep.reached
    front = make(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), open_map([(0.15, -0.5, 0.4, 0.5)]))
    assert front.reverse_room(0.15) == pytest.approx(0.15)
    assert make(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), open_map()).reverse_room(0.15) == pytest.approx(0.15)


def test_back_off_does_not_reverse_into_unseen_space():
    """Behind the robot nothing was ever seen (unknown cells from 0.2 m back): with
    back_off_into_unknown False no reverse; by default unknown cells do not block."""
    res = OccupancyConfig().resolution
    state = np.zeros((200, 200), dtype=np.int8)
    state[:, :int(4.8 / res)] = -1  # x < -0.2 unknown
    for into_unknown, room in ((False, 0.0), (True, 0.15)):
        ex = make(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), OccupancyMap.from_layout(state, (-5.0, -5.0)),
                  back_off_into_unknown=into_unknown)
        assert ex.reverse_room(0.15) == pytest.approx(room, abs=0.026)
    # facing the other way, the unknown side is ahead: the back-off has its full room
    ex = make(KinematicRobot(Pose2D(0.0, 0.0, math.pi)), OccupancyMap.from_layout(state, (-5.0, -5.0)),
              back_off_into_unknown=False)
    assert ex.reverse_room(0.15) == pytest.approx(0.15)


def test_back_off_treats_the_unseen_edge_of_a_mapped_obstacle_as_the_obstacle():
    """A bed mapped from 0.4 m behind whose nearer edge was never seen (unknown cells from
    0.3 m): they block the back-off like the bed; the same unknown cells with no obstacle
    next to them do not, and without them the bed itself leaves more room."""
    radius = OccupancyConfig().inflation_radius + ExecutorConfig().back_off_margin
    cases = (((86, 92), (92, 94), 0.325 - radius), ((86, 86), (92, 94), 0.15), ((86, 92), (92, 92), 0.425 - radius))
    for (b0, b1), (u0, u1), room in cases:
        state = np.zeros((200, 200), dtype=np.int8)  # column j has its centre at x = -5 + (j + 0.5) 0.05
        state[90:110, b0:b1] = 1  # the bed: x centres -0.675 .. -0.425
        state[90:110, u0:u1] = -1  # its unseen edge: -0.375, -0.325
        ex = make(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), OccupancyMap.from_layout(state, (-5.0, -5.0)))
        assert ex.reverse_room(0.15) == pytest.approx(room, abs=0.026), (b0, b1, u0, u1)


def test_stuck_backs_off_rotates_and_gives_up_after_replans():
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0), frozen=True)
    ex = make(robot, open_map(), max_replans=1, stuck_window_s=1.0)
    rep = ex.execute(PolarAction(1.5, 0.0))
    assert not rep.reached and rep.reason == "stuck"
    assert rep.recoveries.count("back_off") == 2 and "rotate" in rep.recoveries


class HiddenWallRobot(KinematicRobot):
    """A robot facing a wall it cannot see (nearer than the camera's min_depth, so not in the
    map): a contact whenever its front passes x = wall_x."""

    def __init__(self, pose: Pose2D, wall_x: float) -> None:
        super().__init__(pose)
        self.wall_x = wall_x
        self.touches = 0

    def step(self, cmd: VelocityCommand) -> StepResult:
        res = super().step(cmd)
        if self.pose.x + self.spec.radius > self.wall_x:
            self.pose = Pose2D(self.wall_x - self.spec.radius, self.pose.y, self.pose.yaw)
            self.touches += 1
            return StepResult(res.time, res.odometry, res.pose_fix, 1)
        return res


def test_a_goal_to_the_side_turns_in_place_first():
    """The ProcTHOR contacts: the robot 0.06 m from a wall it faces (invisible: nearer than the
    depth camera measures), the goal 2 m to its right. It turns in place to the path first and
    never touches the wall; a goal ahead needs no turn."""
    robot = HiddenWallRobot(Pose2D(0.0, 0.0, 0.0), wall_x=0.24)
    rep = make(robot, open_map()).execute(PolarAction(2.0, -math.pi / 2))
    assert rep.reached and rep.collisions == 0 and robot.touches == 0, rep.detail
    assert rep.turns_first == 1 and math.dist((robot.pose.x, robot.pose.y), (0.0, -2.0)) < 0.15
    off = make(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), open_map(), turn_first_deg=None)
    assert off.execute(PolarAction(2.0, -math.pi / 2)).turns_first == 0
    straight = make(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), open_map()).execute(PolarAction(1.5, 0.3))
    assert straight.reached and straight.turns_first == 0


def test_trajopt_failure_falls_back_to_the_plain_path(monkeypatch):
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    ex = make(robot, open_map())

    def failing(grid, path, x0):
        return Trajectory(np.zeros(2), np.zeros((2, 5)), np.zeros((1, 2)), status="infeasible")

    monkeypatch.setattr(ex.trajopt, "solve", failing)
    rep = ex.execute(PolarAction(1.5, 0.4))
    assert rep.fallbacks.get("trajopt") == 1
    assert rep.reached and rep.collisions == 0


def test_mpc_solver_failure_is_reported_not_raised(monkeypatch):
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    ex = make(robot, open_map())
    monkeypatch.setattr(ex.mpc, "_solve_checked", lambda solver: None)  # both solvers fail
    rep = ex.execute(PolarAction(1.5, 0.0))
    assert not rep.reached and rep.reason == "solver_failure"
    assert rep.fallbacks.get("mpc_ipopt", 0) >= 1


def test_a_slow_robot_times_out_and_stops():
    """Tracking is given timeout_factor x the trajectory's duration + a margin; a robot that
    moves at a fifth of the commanded speed (so it is not stuck) runs out of it."""
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0), speed_scale=0.2)
    ex = make(robot, open_map(), timeout_factor=1.0, timeout_margin_s=0.5)
    rep = ex.execute(PolarAction(2.0, 0.0))
    assert not rep.reached and rep.reason == "timeout"
    assert rep.replans == 0 and len(rep.planned_paths) == 1  # a timeout is not retried
    assert 0.1 < robot.pose.x < 1.5  # it moved, but not all the way
    assert rep.commands[-1] == (0.0, 0.0)  # stopped


def test_a_start_deep_in_an_obstacle_is_start_blocked_after_every_replan():
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    ex = make(robot, open_map([(-1.0, -1.0, 1.0, 1.0)]), max_replans=2)  # the robot stands in a 2 m block
    rep = ex.execute(PolarAction(3.0, 0.0))
    assert not rep.reached and rep.reason == "start_blocked"
    assert rep.replans == 2 and len(rep.ompl_ms) == 3 and rep.planned_paths == []
    assert rep.detail.count("start_invalid") == 3
    assert rep.detail.count("capture failed") >= 2  # it looked again before each replan
    assert (robot.pose.x, robot.pose.y) == (0.0, 0.0) and robot.travelled == 0.0


def test_unknown_cells_block_planning_only_when_unknown_is_not_free():
    """An unknown strip across the straight line: driven through by default, planned around
    with unknown_is_free=False; a goal outside the map is padded as free or as blocked."""
    occ = open_map()
    res = occ.resolution
    state = np.zeros(occ.shape, dtype=np.int8)
    state[int(3.5 / res):int(6.5 / res), int(6.0 / res):int(6.4 / res)] = -1  # x 1.0-1.4, y -1.5..1.5
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    through = make(robot, OccupancyMap.from_layout(state, (-5.0, -5.0))).execute(PolarAction(2.5, 0.0))
    assert through.reached and np.max(np.abs(through.planned_paths[0][:, 1])) < 0.05
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    ex = make(robot, OccupancyMap.from_layout(state, (-5.0, -5.0)), unknown_is_free=False)
    around = ex.execute(PolarAction(2.5, 0.0))
    assert around.reached, around.detail
    assert np.max(np.abs(around.planned_paths[0][:, 1])) > 1.5  # round the strip's end
    outside = (7.0, 0.0)  # beyond the 10 x 10 m map
    blocked_pad = ex.grid(extra=outside)
    assert not blocked_pad.is_valid(*outside)
    free_pad = make(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), open_map()).grid(extra=outside)
    assert free_pad.is_valid(*outside)
    assert blocked_pad.blocked.shape == free_pad.blocked.shape


class SeeingRobot(KinematicRobot):
    """A kinematic robot with a depth camera that ray-casts a scene (tests/test_occupancy.py)."""

    def __init__(self, pose: Pose2D, scene) -> None:
        super().__init__(pose)
        self.scene = scene
        self.captures = 0
        self.scales: list[int] = []

    def capture(self, yaw_offset: float = 0.0, scale: int = 1):
        from test_occupancy import view_of

        self.captures += 1
        self.scales.append(scale)
        return view_of(self.scene, self.camera.scaled(scale), self.pose, yaw_offset)


@pytest.mark.parametrize("prior", ["free", "unknown"])
def test_look_ahead_sees_an_unmapped_box_and_replans_around_it(prior):
    """A box stands on the straight line. The map says all is free (a wrong prior, so the
    look-ahead must look at every recheck), or it knows nothing (the default look-ahead
    looks because the path runs through unknown space): the forward view marks the box, the
    rest of the path is found blocked, and the replan goes round it (the robot never enters
    the box)."""
    from test_occupancy import Scene

    box = (1.8, -0.4, 2.2, 0.4, 1.0)
    robot = SeeingRobot(Pose2D(0.0, 0.0, 0.0), Scene(room=None, boxes=[box]))
    ekf = PoseEKF()
    ekf.reset(robot.pose, 0.01, 0.01)
    layout = np.full((200, 200), 0 if prior == "free" else -1, dtype=np.int8)
    occ = OccupancyMap.from_layout(layout, (-5.0, -5.0), OccupancyConfig(stride=1))
    ex = OptimisingExecutor(Driver(robot, ekf), occ, ExecutorConfig(recheck_s=0.5,
                                                                    look_into_unknown=prior == "unknown"))
    rep = ex.execute(PolarAction(3.5, 0.0))
    assert rep.reached, (rep.reason, rep.detail)
    assert robot.captures >= 2 and rep.replans >= 1 and len(rep.planned_paths) >= 2
    assert np.max(np.abs(rep.planned_paths[0][:, 1])) < 0.05  # first straight through the box
    last = rep.planned_paths[-1]
    inside = (last[:, 0] > box[0]) & (last[:, 0] < box[2]) & (last[:, 1] > box[1]) & (last[:, 1] < box[3])
    assert not inside.any()
    xs = np.array([e[1] for e in rep.executed])
    ys = np.array([e[2] for e in rep.executed])
    assert not np.any((xs > box[0] - 0.1) & (xs < box[2] + 0.1) & (np.abs(ys) < box[3] + 0.1))
    front = [occ.state[occ.to_cell(x, 0.0)] for x in np.arange(1.7, 2.0, occ.resolution)]
    assert 1 in front  # the box's front face is on the map now


@pytest.mark.parametrize("look", [True, False])
def test_after_turning_first_the_robot_looks_along_its_path(look):
    """The goal is 2 m to the robot's right, a box on the way 1 m off that the map does not
    hold (unknown there: the panorama saw that bearing only with a view's edge). The robot turns in place
    to the path, looks (ExecutorConfig.look_after_turn), finds the path blocked and goes
    round the box; without the look it drives through it (no look-ahead while driving here)."""
    from test_occupancy import Scene

    box = (-0.4, -1.4, 0.4, -1.0, 1.0)
    robot = SeeingRobot(Pose2D(0.0, 0.0, 0.0), Scene(room=None, boxes=[box]))
    ekf = PoseEKF()
    ekf.reset(robot.pose, 0.01, 0.01)
    occ = OccupancyMap.from_layout(np.full((200, 200), -1, np.int8), (-5.0, -5.0), OccupancyConfig(stride=1))
    ex = OptimisingExecutor(Driver(robot, ekf), occ, ExecutorConfig(recheck_s=None, look_after_turn=look))
    rep = ex.execute(PolarAction(2.0, -math.pi / 2))
    assert rep.reached and rep.turns_first >= 1, (rep.reason, rep.detail)
    xs = np.array([e[1] for e in rep.executed])
    ys = np.array([e[2] for e in rep.executed])
    through = np.any((xs > box[0]) & (xs < box[2]) & (ys > box[1]) & (ys < box[3]))
    assert (robot.captures > 0) == look
    assert through != look
    if look:
        assert rep.replans == 1 and len(rep.planned_paths) == 2


def test_look_ahead_asks_for_the_maps_resolution_and_still_sees_the_box():
    """With the map's default stride (2 at 320 x 240) the look-ahead asks the camera for a
    view at half the resolution (`OccupancyConfig.capture_scale`), not the full one: the box
    on the straight line is still mapped from it and the replan goes round it."""
    from test_occupancy import Scene

    box = (1.8, -0.4, 2.2, 0.4, 1.0)
    robot = SeeingRobot(Pose2D(0.0, 0.0, 0.0), Scene(room=None, boxes=[box]))
    robot.camera = CameraSpec(width=320, height=240)
    ekf = PoseEKF()
    ekf.reset(robot.pose, 0.01, 0.01)
    occ = OccupancyMap.from_layout(np.full((200, 200), -1, dtype=np.int8), (-5.0, -5.0), OccupancyConfig())
    ex = OptimisingExecutor(Driver(robot, ekf), occ, ExecutorConfig(recheck_s=0.5))
    rep = ex.execute(PolarAction(3.5, 0.0))
    assert rep.reached, (rep.reason, rep.detail)
    assert robot.captures >= 1 and set(robot.scales) == {2}
    last = rep.planned_paths[-1]
    inside = (last[:, 0] > box[0]) & (last[:, 0] < box[2]) & (last[:, 1] > box[1]) & (last[:, 1] < box[3])
    assert rep.replans >= 1 and not inside.any()
    front = [occ.state[occ.to_cell(x, 0.0)] for x in np.arange(1.7, 2.0, occ.resolution)]
    assert 1 in front


# -- pybullet ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def env():
    from wmnav_sim.env import SIM_PRESETS, SimEnv
    from dataclasses import replace

    with SimEnv(replace(SIM_PRESETS["realistic"], camera=CameraSpec(width=320, height=240))) as e:
        yield e


def _run(env, make_executor, action):
    from wmnav_sim.world.demo_house import demo_house

    house = demo_house()
    first = env.reset(house, seed=3)
    ekf = PoseEKF()
    ekf.reset(first.pose_fix.pose, 0.05, math.radians(3))
    occ = OccupancyMap()
    for v in env.capture_panorama().views:
        occ.integrate(v, ekf.pose)
    truth = []
    drv = Driver(env, ekf, on_tick=lambda r: truth.append(env.ground_truth_pose()))
    start = env.ground_truth_pose()
    rep = make_executor(drv, occ).execute(action)
    return rep, start, truth


@pytest.mark.parametrize("name", ["optimising", "naive"])
def test_one_execution_in_pybullet_reaches_its_goal_without_contact(env, name):
    make_ex = (lambda d, o: OptimisingExecutor(d, o)) if name == "optimising" else (lambda d, o: NaiveExecutor(d))
    action = PolarAction(1.2, 0.3)
    rep, start, truth = _run(env, make_ex, action)
    goal = action.goal_from(start)
    assert rep.reached, (rep.reason, rep.detail)
    assert env.contact_count == 0 and rep.collisions == 0
    assert math.dist((truth[-1].x, truth[-1].y), goal) < 0.25
    if name == "optimising":
        assert rep.trajectories and rep.tracking_rmse < 0.1
        assert len(rep.mpc_ms) == len(rep.tracking_errors) > 0  # one MPC solve per control tick


class CountingRobot(KinematicRobot):
    """A kinematic robot whose camera counts the captures asked of it (and gives none)."""

    def __init__(self, pose: Pose2D) -> None:
        super().__init__(pose)
        self.captures = 0

    def capture(self, yaw_offset: float = 0.0, scale: int = 1):
        self.captures += 1
        raise RuntimeError("this fake robot has no camera")


def _looking(occ: OccupancyMap, **cfg) -> tuple[CountingRobot, object]:
    robot = CountingRobot(Pose2D(0.0, 0.0, 0.0))
    ekf = PoseEKF()
    ekf.reset(robot.pose, 0.01, 0.01)
    rep = OptimisingExecutor(Driver(robot, ekf), occ, ExecutorConfig(recheck_s=0.5, **cfg)).execute(
        PolarAction(2.5, 0.0))
    assert rep.reached, rep.detail
    return robot, rep


def test_looks_ahead_only_while_the_path_ahead_enters_unknown_space():
    robot, rep = _looking(open_map())  # everything mapped: nothing a view could add
    assert robot.captures == 0 and rep.looks_skipped >= 4
    robot, rep = _looking(open_map(), look_into_unknown=False)
    assert robot.captures >= 4 and rep.looks_skipped == 0
    occ = open_map()
    unknown = occ.state.copy()
    unknown[:, int((2.6 + 5.0) / occ.resolution):] = -1  # unknown from 0.1 m beyond the goal on
    robot, rep = _looking(OccupancyMap.from_layout(unknown, occ.origin))
    assert robot.captures >= 4  # the end of the path stays within the robot's radius of unknown cells
    unknown[:, int((2.9 + 5.0) / occ.resolution):] = -1  # 0.4 m beyond: farther than the radius
    unknown[:, int((2.6 + 5.0) / occ.resolution):int((2.9 + 5.0) / occ.resolution)] = 0
    robot, rep = _looking(OccupancyMap.from_layout(unknown, occ.origin))
    assert robot.captures == 0


def test_looks_ahead_while_the_path_ahead_passes_near_a_mapped_obstacle():
    """A wall 0.38 m beside the path (inside the inflation radius + look_near_occupied) is
    looked at again on the way; one 0.7 m away, or with look_near_occupied None, is not."""
    near = OccupancyConfig().inflation_radius + ExecutorConfig().look_near_occupied
    assert 0.38 < near < 0.65
    robot, rep = _looking(open_map([(0.5, 0.38, 2.0, 0.5)]))
    assert robot.captures >= 2 and rep.reached
    robot, rep = _looking(open_map([(0.5, 0.38, 2.0, 0.5)]), look_near_occupied=None)
    assert robot.captures == 0
    robot, rep = _looking(open_map([(0.5, 0.7, 2.0, 0.8)]))
    assert robot.captures == 0 and rep.looks_skipped >= 4


def test_planning_keeps_off_the_unknown_continuation_of_a_mapped_wall_end():
    """A door frame mapped as a short wall stub ending in unknown cells (issue 13's first
    contact): with unknown_is_free the cells beside the stub's unknown continuation are
    blocked for planning (plan_unknown_edge 0.1 m = 2 cells), far unknown cells stay free;
    the default (0) plans with the mapped stub alone."""
    state = np.zeros((200, 200), dtype=np.int8)
    state[:, 110:] = -1  # x >= 0.5 m unknown
    state[100, 100:110] = 1  # the stub: x 0.0-0.5 m along y = 0.0-0.05, ending where the map does
    occ = OccupancyMap.from_layout(state, (-5.0, -5.0))
    reach = int(occ.config.inflation_radius / occ.resolution + 0.5)  # cells the inflation adds
    on = make(KinematicRobot(Pose2D(0.0, -1.0, 0.0)), occ, plan_unknown_edge=0.1).grid()
    off = make(KinematicRobot(Pose2D(0.0, -1.0, 0.0)), occ).grid()  # the default: off
    assert off.blocked[100, 109 + reach] and not off.blocked[100, 110 + reach]
    assert on.blocked[100, 111 + reach] and not on.blocked[100, 112 + reach]  # 2 unknown cells more
    assert not on.blocked[150, 180] and not off.blocked[150, 180]  # unknown, far from the stub
    assert np.array_equal(on.blocked[:, :100], off.blocked[:, :100])  # nothing changes on the mapped side
    strict = make(KinematicRobot(Pose2D(0.0, -1.0, 0.0)), occ, unknown_is_free=False).grid()
    assert strict.blocked[150, 180]


def test_a_contact_is_marked_on_the_map_ahead_and_the_replan_avoids_it():
    """A contact no camera saw (the fake robot's, 0.5 m along +x): the map gets occupied cells
    on the footprint's rim ahead (contact_mark_deg), and the replan's path leaves the straight
    line round them; with contact_mark_deg=None the map is unchanged and the replan goes straight."""
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0), contact_at=0.5)
    ex = make(robot, open_map())
    rep = ex.execute(PolarAction(2.0, 0.0))
    assert rep.collisions == 1 and rep.reached, rep.detail
    occ = np.argwhere(ex.occupancy.state == 1)
    xs, ys = ex.occupancy.frame.centres(occ[:, 0], occ[:, 1])
    assert len(xs) >= 5 and np.all((xs > 0.5) & (xs < 0.8)) and np.all(np.abs(ys) < 0.2)
    assert np.max(np.abs(rep.planned_paths[1][:, 1])) > 0.2  # round the marked cells
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0), contact_at=0.5)
    ex = make(robot, open_map(), contact_mark_deg=None)
    rep = ex.execute(PolarAction(2.0, 0.0))
    assert rep.collisions == 1 and not (ex.occupancy.state == 1).any()
    assert np.max(np.abs(rep.planned_paths[1][:, 1])) < 0.05


def test_reachable_says_which_goals_the_planner_would_refuse():
    """A sealed room (walls all round, the robot outside it) on the map: goals inside it are
    walled off, goals in the robot's open area and off the map (unknown = free, the grid padded
    to them) are reachable; the same goals as `execute` finds them (no_path without moving)."""
    from test_occupancy import Scene

    layout = np.zeros((200, 200), dtype=np.int8)
    layout[120:161, 120] = layout[120:161, 160] = 1  # a 2 x 2 m sealed room at x, y = 1..3 m
    layout[120, 120:161] = layout[160, 120:161] = 1
    robot = SeeingRobot(Pose2D(-2.0, -1.0, 0.0), Scene(room=None, boxes=[]))
    ekf = PoseEKF()
    ekf.reset(robot.pose, 0.01, 0.01)
    occ = OccupancyMap.from_layout(layout, (-5.0, -5.0), OccupancyConfig(stride=1))
    ex = OptimisingExecutor(Driver(robot, ekf), occ)
    goals = [(2.0, 2.0), (-1.0, 1.0), (7.5, -1.0), (2.0, 3.6)]
    assert ex.reachable(goals).tolist() == [False, True, True, True]
    assert ex.reachable(np.zeros((0, 2))).tolist() == []
    rep = ex.execute(PolarAction(math.hypot(4.0, 3.0), math.atan2(3.0, 4.0)))  # to (2, 2)
    assert rep.reason == "no_path" and "walled off" in rep.detail
    assert NaiveExecutor(Driver(robot, ekf)).reachable(goals).tolist() == [True] * 4


def test_after_three_actions_that_left_the_robot_in_place_it_plans_with_the_smaller_margin():
    """A robot standing in a corridor 0.6 m wide (two walls along it; the robot is 0.36 m
    across) that the map's inflation (radius + 0.10 m) closes: every goal along it is walled
    off. After three actions in a row that left it where it was (squeeze_stall 3) planning
    uses radius + squeeze_margin (counted as "squeezed") and the robot drives out, without a
    contact; once it has moved, the full inflation holds again. squeeze_stall None never
    squeezes."""
    layout = np.zeros((120, 120), dtype=np.int8)
    layout[53, :] = layout[66, :] = 1  # wall cells at y = -0.35..-0.30 and 0.30..0.35 m
    occ = OccupancyMap.from_layout(layout, (-3.0, -3.0), OccupancyConfig(stride=1))
    goal = PolarAction(1.5, 0.0)
    robot = KinematicRobot(Pose2D(0.0, 0.0, 0.0))
    ex = make(robot, occ)
    assert not ex.reachable([(1.5, 0.0)])[0]
    assert ex.execute(goal).reason in ("no_path", "start_blocked") and robot.pose.x == 0.0
    for k in range(3):
        assert not ex.squeezed
        ex.action_ended((0.0, 0.0), (0.0, 0.0))
    assert ex.squeezed and ex.reachable([(1.5, 0.0)])[0]
    rep = ex.execute(goal)
    assert rep.reached and rep.fallbacks.get("squeezed") == 1 and rep.collisions == 0
    assert math.dist((robot.pose.x, robot.pose.y), (1.5, 0.0)) < 0.15
    ex.action_ended((0.0, 0.0), (robot.pose.x, robot.pose.y))
    assert not ex.squeezed and not ex.reachable([(3.0, 0.0)])[0]
    never = make(KinematicRobot(Pose2D(0.0, 0.0, 0.0)), occ, squeeze_stall=None)
    for _ in range(5):
        never.action_ended((0.0, 0.0), (0.0, 0.0))
    assert not never.reachable([(1.5, 0.0)])[0]


def test_after_two_actions_that_left_the_robot_in_place_planning_ignores_the_presumed_cells():
    """A footstool top cut by the lower image edge is presumed to reach on towards the robot
    (OccupancyConfig.below_frame): planning keeps off it. Two actions in a row that leave the
    robot where it was (presumed_stall 2) drop the presumption for planning (counted as
    "presumed_dropped"), until an action moves the robot again; presumed_stall None keeps it."""
    from test_occupancy import Scene, omap, view_of

    here = Pose2D(0.0, 0.0, 0.0)
    occ = omap(below_frame=0.4)
    occ.integrate(view_of(Scene(None, [(0.25, -0.4, 1.0, 0.4, 0.11)]), CameraSpec(width=320, height=240), here), here)
    cell = occ.to_cell(0.3, 0.0)
    assert occ.presumed.any() and not occ.inflated[cell]
    assert np.array_equal(occ.inflated_unknown_edge(0.0, presumed=False), occ.inflated)
    ex = make(KinematicRobot(here), occ)
    grid_cell = lambda g: g.blocked[g.to_cell(0.3, 0.0)]  # noqa: E731
    assert grid_cell(ex.grid())
    ex.action_ended((0.0, 0.0), (0.02, 0.0))  # a turn in place
    assert grid_cell(ex.grid()) and not ex.presumed_dropped
    ex.action_ended((0.02, 0.0), (0.0, 0.01))  # a move that found no path
    assert ex.presumed_dropped and not grid_cell(ex.grid())
    rep = ex.execute(PolarAction(0.0001, 0.0))
    assert rep.fallbacks.get("presumed_dropped") == 1
    ex.action_ended((0.0, 0.0), (0.5, 0.0))  # moved: the presumption counts again
    assert not ex.presumed_dropped and grid_cell(ex.grid())
    never = make(KinematicRobot(here), occ, presumed_stall=None)
    for _ in range(5):
        never.action_ended((0.0, 0.0), (0.0, 0.0))
    assert grid_cell(never.grid())


def _door_with_a_post_seen_from_afar(post_is_there: bool, robot_x: float = -2.4, **cfg):
    """A wall across the map at x = 2.0-2.1 with a 1 m door (y -0.5..0.5), on the map from a
    prior (strong evidence); a post 6 cm wide in the middle of the door, seen once from 4.4 m
    (weak: the map's inflation closes the door with it). The robot, 4.4 m before the door,
    sees the post again while it drives (or finds nothing there: a misreading)."""
    from test_occupancy import Scene

    walls = [(2.0, -10.0, 2.1, -0.5, 2.0), (2.0, 0.5, 2.1, 10.0, 2.0)]
    post = (2.02, -0.03, 2.08, 0.03, 0.8)
    cfg_map = OccupancyConfig(stride=1)
    res = cfg_map.resolution
    layout = np.full((400, 400), -1, dtype=np.int8)  # 20 x 20 m: the views never grow it past the wall's ends
    for x0, y0, x1, y1, _ in walls:
        layout[int((y0 + 10.0) / res):int((y1 + 10.0) / res), int((x0 + 10.0) / res):int((x1 + 10.0) / res) + 1] = 1
    occ = OccupancyMap.from_layout(layout, (-10.0, -10.0), cfg_map)
    start = Pose2D(-2.4, 0.0, 0.0)
    from test_occupancy import view_of

    occ.integrate(view_of(Scene(None, walls + [post]), SMALL, start), start)
    assert occ.weak[occ.to_cell(2.02, 0.0)] and occ.state[occ.to_cell(2.02, 1.0)] == 1 and not occ.weak[occ.to_cell(2.02, 1.0)]
    robot = SeeingRobot(Pose2D(robot_x, 0.0, 0.0), Scene(None, walls + ([post] if post_is_there else [])))
    ekf = PoseEKF()
    ekf.reset(robot.pose, 0.01, 0.01)
    ex = OptimisingExecutor(Driver(robot, ekf), occ, ExecutorConfig(recheck_s=0.5, **cfg))
    return ex, robot, occ, post


def test_a_door_closed_only_by_a_cell_seen_from_afar_is_driven_through_when_nothing_is_there():
    """With weak_drop the move through the door plans again without the weak post (counted)
    and reaches its goal beyond the door; the look-ahead finds nothing there. Without it
    there is no path."""
    ex, robot, occ, _ = _door_with_a_post_seen_from_afar(False)
    assert ex.reachable([(2.8, 0.0)])[0]
    rep = ex.execute(PolarAction(5.2, 0.0))
    assert rep.reached, (rep.reason, rep.detail)
    assert rep.fallbacks.get("weak_dropped") == 1 and rep.collisions == 0
    assert robot.pose.x > 2.5
    ex, robot, _, _ = _door_with_a_post_seen_from_afar(False, weak_drop=None)
    assert not ex.reachable([(2.8, 0.0)])[0]
    rep = ex.execute(PolarAction(5.2, 0.0))
    assert rep.reason == "no_path" and "weak_dropped" not in rep.fallbacks and robot.pose.x < -2.3


def test_a_weak_cell_too_near_for_a_view_to_verify_is_not_dropped():
    """0.4 m before the post (within the camera's min_depth), seen only from afar, it stays:
    no view could show it, and the move through the door has no path. 1.5 m before it, it is
    dropped as from 4.4 m."""
    assert 2.02 - 1.6 < SMALL.min_depth < 2.02 - 0.5
    ex, robot, _, _ = _door_with_a_post_seen_from_afar(False, robot_x=1.6)
    assert not ex.reachable([(2.8, 0.0)])[0]
    rep = ex.execute(PolarAction(1.2, 0.0))
    assert rep.reason == "no_path" and rep.collisions == 0 and robot.pose.x < 1.65
    ex, robot, _, _ = _door_with_a_post_seen_from_afar(False, robot_x=0.5)
    assert ex.reachable([(2.8, 0.0)])[0]
    rep = ex.execute(PolarAction(2.3, 0.0))
    assert rep.reached and rep.fallbacks.get("weak_dropped") == 1, (rep.reason, rep.detail)


def test_a_post_seen_from_afar_and_then_from_close_by_stops_the_move_before_it():
    """The post is there: the looks on the way see it from close by, it becomes strong, the
    path through the door is blocked, and the robot ends short of it without touching it."""
    ex, robot, occ, post = _door_with_a_post_seen_from_afar(True)
    rep = ex.execute(PolarAction(5.2, 0.0))
    assert not rep.reached and rep.fallbacks.get("weak_dropped") == 1
    assert occ.state[occ.to_cell(2.02, 0.0)] == 1 and not occ.weak[occ.to_cell(2.02, 0.0)]
    xs = np.array([e[1] for e in rep.executed])
    ys = np.array([e[2] for e in rep.executed])
    gap = np.hypot(np.clip(xs, post[0], post[2]) - xs, np.clip(ys, post[1], post[3]) - ys)
    assert gap.min() > robot.spec.radius + 0.05, gap.min()
    assert robot.pose.x < 2.0
