"""Goal clusters, the approach and the stop rule (policy.goal_memory) on their own, away from
the origin and with the robot turned (every distance and bearing depends on the pose)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmnav_plan.interfaces import Pose2D
from wmnav_plan.perception.occupancy import OccupancyConfig, OccupancyMap
from wmnav_plan.policy.goal_memory import (GoalMemory, GoalMemoryConfig, approach_move, blocked_on, facing_view,
                                           in_success_region, line_of_sight, target_in_sight)

P = Pose2D(3.0, -2.0, 0.7)


def polar(pose: Pose2D, r: float, bearing: float) -> tuple[float, float]:
    """The world point `r` metres from `pose` at robot-frame `bearing` (radians)."""
    a = pose.yaw + bearing
    return pose.x + r * math.cos(a), pose.y + r * math.sin(a)


# -- clusters --------------------------------------------------------------------------------
def test_sightings_are_weighted_by_inverse_squared_range_from_where_they_were_seen():
    mem = GoalMemory()
    c = mem.add((3.0, 2.0), 0, seen_from=(3.0, 1.0))      # from 1 m: weight 1
    assert c.best_range == pytest.approx(1.0) and c.blind_range == 0.0
    mem.add((3.4, 2.0), 1, seen_from=(3.4, 4.0))          # from 2 m: weight 1/4
    assert c.point == pytest.approx(((3.0 + 0.25 * 3.4) / 1.25, 2.0))
    assert c.best_range == pytest.approx(1.0) and c.last_step == 1 and len(c.points) == 2
    near = GoalMemory().add((5.0, 5.0), 0, seen_from=(5.0, 4.9))  # 0.1 m: counts as min_range
    assert near.best_range == pytest.approx(GoalMemoryConfig().min_range)
    unknown = GoalMemory().add((5.0, 5.0), 0)  # no place given: range 1 m
    assert unknown.best_range == pytest.approx(1.0)


def test_a_sighting_joins_the_nearest_cluster_within_merge_radius():
    mem = GoalMemory()
    a = mem.add((3.0, 2.0), 0)
    assert mem.add((3.0, 2.9), 1) is a                 # 0.9 m
    mem2 = GoalMemory()
    a = mem2.add((3.0, 2.0), 0)
    b = mem2.add((3.9, 2.5), 1)                        # 1.03 m (0.9 and 0.5 apart in x and y)
    assert b is not a and [c.id for c in mem2.clusters] == [0, 1]
    c = mem2.add((-3.0, -2.0), 2)                      # the mirror image of a is far from it
    assert c.id == 2 and len(mem2.clusters) == 3
    edge = GoalMemory()
    e = edge.add((0.5, 0.0), 0)
    assert edge.add((1.5, 0.0), 1) is e                # exactly merge_radius away: joins
    two = GoalMemory()
    first = two.add((0.0, 0.0), 0)
    two.add((2.0, 0.0), 1)
    assert two.add((1.0, 0.0), 2) is first             # equally near two: the earlier one
    tight = GoalMemory(GoalMemoryConfig(merge_radius=0.3))
    tight.add((0.0, 0.0), 0)
    tight.add((0.5, 0.0), 1)
    assert len(tight.clusters) == 2


def test_the_summary_lists_every_cluster():
    mem = GoalMemory()
    mem.add((3.0, 2.0), 0)
    mem.add((3.2, 2.0), 1)
    mem.add((-1.0, 4.0), 2)
    assert mem.summary() == [{"id": 0, "point": [pytest.approx(3.1), pytest.approx(2.0)], "sightings": 2, "spans": []},
                             {"id": 1, "point": [-1.0, 4.0], "sightings": 1, "spans": []}]


def test_given_up_places_are_judged_by_distance_in_both_axes():
    mem = GoalMemory()
    mem.given_up = [(3.0, 2.0)]
    assert mem.is_given_up((3.0, 2.9)) and mem.is_given_up((4.0, 2.0))  # the latter exactly 1 m
    assert not mem.is_given_up((3.9, 2.5)) and not mem.is_given_up((2.4, 2.9))
    assert not mem.is_given_up((-3.0, 2.0)) and not mem.is_given_up((3.0, -2.0))


def test_approach_ended_counts_a_failure_only_without_progress():
    for end, start, failed in (((3.0, 1.3), 3.0, 0),    # ended 0.7 m away, 2.3 m closer
                               ((3.0, 1.3), 0.8, 1),    # 0.7 m away (inside stop_distance) but only 0.1 closer
                               ((3.0, 0.5), 2.0, 0),    # 1.5 m away, 0.5 m closer than at the start
                               ((3.0, 0.5), 1.6, 1),    # 1.5 m away, only 0.1 m closer
                               ((-3.0, 0.5), 6.3, 1)):  # 6.2 m away, 0.1 closer (the mirror image: 1.5)
        mem = GoalMemory()
        c = mem.add((3.0, 2.0), 0)
        mem.approach_ended(c.id, start, Pose2D(*end, 0.0))
        assert c.failed_approaches == failed
    mem = GoalMemory()
    c = mem.add((3.0, 2.0), 0)
    mem.approach_ended(c.id + 5, 10.0, Pose2D(-3.0, -2.0, 0.0))  # a cluster no longer there: nothing
    assert c.failed_approaches == 0


def test_an_approach_ending_in_the_success_region_of_a_target_seen_twice_is_left_to_the_look():
    """No progress, but the robot now stands inside the success region (0.7 m off, in sight,
    seen from close): with the map, a target seen twice is not failed (the look from there
    decides); one seen once is (its point may be far off), and so is any without the map."""
    occ = OccupancyMap.from_layout(np.zeros((200, 200), np.int8), (-2.0, -7.0))
    end = Pose2D(3.0, 1.3, 0.0)
    for sightings, with_map, failed in ((2, True, 0), (1, True, 1), (2, False, 1)):
        mem = GoalMemory()
        for _ in range(sightings):
            c = mem.add((3.0, 2.0), 0, seen_from=(3.0, 1.0))
        assert in_success_region(mem, end, occ)
        mem.approach_ended(c.id, 0.8, end, occ if with_map else None)
        assert c.failed_approaches == failed, (sightings, with_map)
    far = Pose2D(3.0, 0.9, 0.0)  # 1.1 m off: outside, a failure as before
    mem = GoalMemory()
    for _ in range(2):
        c = mem.add((3.0, 2.0), 0, seen_from=(3.0, 1.0))
    mem.approach_ended(c.id, 1.2, far, occ)
    assert c.failed_approaches == 1


# -- views, approach, facing -----------------------------------------------------------------
@pytest.mark.parametrize("r, bearing_deg, inside", [
    (3.0, 0, True), (3.0, 35, True), (3.0, -35, True), (3.0, 45, False), (3.0, -45, False),
    (4.9, 0, True), (5.1, 0, False), (3.0, 180, False)])
def test_reject_in_view_drops_the_clusters_in_the_view(r, bearing_deg, inside):
    """A view at robot-frame bearing 1.0 rad, half FoV 40 deg, range 5 m; the robot off the
    origin and turned."""
    mem = GoalMemory()
    mem.add(polar(P, r, 1.0 + math.radians(bearing_deg)), 0)
    assert mem.reject_in_view(P, 1.0, math.radians(40), 5.0) == int(inside)
    assert (mem.clusters == []) is inside and mem.dropped == int(inside)
    mem.given_up = [polar(P, r, 1.0 + math.radians(bearing_deg))]
    assert mem.given_up_in_view(P, 1.0, math.radians(40), 5.0) is inside


def test_in_view_range_is_the_distance_from_the_robot():
    pose = Pose2D(3.0, -2.0, -math.pi / 2 - 1.0)  # the view (bearing 1.0) looks along -y
    mem = GoalMemory()
    mem.add((3.0, -6.5), 0)  # 4.5 m ahead in that view
    assert mem.reject_in_view(pose, 1.0, math.radians(40), 5.0) == 1


def test_approach_move_from_a_turned_pose_off_the_origin():
    mem = GoalMemory()
    goal = polar(P, 4.0, 0.9)
    mem.add(goal, 0, seen_from=polar(P, 0.0, 0.0))  # seen from 4 m: approached to standoff
    r, theta, d = approach_move(mem, P)
    assert d == pytest.approx(4.0) and theta == pytest.approx(0.9)
    assert r == pytest.approx(4.0 - mem.config.standoff)
    mem.add(goal, 1, seen_from=polar(P, 2.5, 0.9))  # now seen from 1.5 m: approached to approach_gap
    r, theta, d = approach_move(mem, P)
    assert r == pytest.approx(d - mem.config.approach_gap) and d == pytest.approx(4.0, abs=0.01)
    # already closer than the gap (or the standoff): no move forward
    close = GoalMemory()
    close.add(polar(P, 0.3, -2.0), 0, seen_from=(P.x, P.y))
    r, theta, d = approach_move(close, P)
    assert r == 0.0 and theta == pytest.approx(-2.0) and d == pytest.approx(0.3)
    far = GoalMemory()
    far.add(polar(P, 1.0, 2.5), 0, seen_from=polar(P, -2.5, 2.5))  # seen from 3.5 m away
    assert approach_move(far, P)[0] == 0.0
    assert approach_move(GoalMemory(), P) is None


def test_facing_view_from_a_turned_pose_off_the_origin():
    offsets = [math.radians(a) for a in (30, 90, 150, 210, 270, 330)]
    for k, a in enumerate(offsets):
        assert facing_view(offsets, P, polar(P, 2.0, a + 0.2)) == k


# -- line of sight and the success region ----------------------------------------------------
def test_line_of_sight_off_the_origin_and_short_segments():
    def wall(xs, ys):  # a wall along y = 4 for x in [2, 3]
        return (np.abs(ys - 4.0) < 0.05) & (xs >= 2.0) & (xs <= 3.0)
    assert not line_of_sight(wall, 2.5, 3.0, 2.5, 6.0, clearance=0.3, step=0.01)
    assert line_of_sight(wall, 2.5, 3.0, 2.6, 3.9, clearance=0.3, step=0.01)
    assert not line_of_sight(wall, 2.5, 3.0, 2.5, 4.5, clearance=0.3, step=0.01)  # the wall 0.5 m before the end

    def goal(xs, ys):  # the object itself: the last 0.15 m before the goal point (2.5, 3.9)
        return (ys >= 3.75) & (np.abs(xs - 2.5) < 0.1)
    assert line_of_sight(goal, 2.5, 3.0, 2.5, 3.9, clearance=0.3, step=0.01)
    assert not line_of_sight(wall, 2.0, 3.0, 3.0, 5.0, clearance=0.3, step=0.01)
    assert line_of_sight(wall, -2.5, 3.0, -2.5, 6.0, clearance=0.3, step=0.01)  # mirror in x: clear
    assert line_of_sight(wall, 2.5, -3.0, 2.5, -6.0, clearance=0.3, step=0.01)  # mirror in y: clear
    assert line_of_sight(lambda xs, ys: np.ones(len(xs), bool), 0.0, 0.0, 0.2, 0.0, clearance=0.3, step=0.01)
    assert line_of_sight(lambda xs, ys: np.ones(len(xs), bool), 0.0, 0.0, 0.3, 0.0, clearance=0.3, step=0.01)


def test_blocked_on_reads_occupied_cells_and_nothing_off_the_map():
    state = np.zeros((20, 30), np.int8)
    state[0, :] = state[-1, :] = 1
    state[:, 0] = state[:, -1] = 1
    occ = OccupancyMap.from_layout(state, (1.3, -2.7))
    blocked = blocked_on(occ)
    res = occ.resolution
    x0, y0 = occ.origin
    xs = np.array([x0 + 0.5 * res, x0 + 29.5 * res, x0 + 10 * res, x0 + 10 * res, x0 + 10 * res])
    ys = np.array([y0 + 10 * res, y0 + 10 * res, y0 + 0.5 * res, y0 + 19.5 * res, y0 + 10 * res])
    assert blocked(xs, ys).tolist() == [True, True, True, True, False]
    off_x = np.array([x0 - 0.5 * res, x0 + 30.5 * res, x0 + 10 * res, x0 + 10 * res])
    off_y = np.array([y0 + 10 * res, y0 + 10 * res, y0 - 0.5 * res, y0 + 20.5 * res])
    assert blocked(off_x, off_y).tolist() == [False] * 4
    assert blocked_on(OccupancyMap())(np.zeros(3), np.zeros(3)).tolist() == [False] * 3


def test_success_region_needs_a_close_sighting_within_stop_distance_off_the_origin():
    occ = OccupancyMap.from_layout(np.zeros((200, 200), np.int8), (-2.0, -7.0))
    assert not in_success_region(GoalMemory(), P, occ)
    close = GoalMemory()
    close.add(polar(P, 0.6, 0.3), 0, seen_from=polar(P, 0.0, 0.0))
    assert in_success_region(close, P, occ)
    gx, gy = close.target.point
    assert not in_success_region(close, Pose2D(gx - 0.6, gy - 0.6, P.yaw), occ)  # 0.85 m, 0.6 each way
    assert not in_success_region(close, Pose2D(-P.x, P.y, P.yaw), occ)
    afar = GoalMemory()
    afar.add(polar(P, 0.6, 0.3), 0, seen_from=polar(P, -3.0, 0.3))  # seen only from 3.6 m
    assert not in_success_region(afar, P, occ)


@pytest.mark.parametrize("shift", range(16))
def test_a_one_cell_wall_always_blocks_the_line_of_sight(shift):
    """A wall one cell (5 cm) thick between the robot and the goal, at any sub-cell offset of
    the robot: the line of sight samples finely enough never to step over it."""
    state = np.zeros((100, 100), np.int8)
    state[:, 50] = 1
    occ = OccupancyMap.from_layout(state, (0.0, 0.0))
    y = 2.5 + 0.005 * shift
    robot = Pose2D(2.5 - 0.3 + 0.005 * shift, y, 0.0)
    mem = GoalMemory()
    mem.add((robot.x + 0.78, y), 0, seen_from=(robot.x, y))
    assert not in_success_region(mem, robot, occ)


def _doorway(x0: float = 1.3, y0: float = -2.7) -> OccupancyMap:
    """A wall along row 60 (y = y0 + 3.0 m) with a 1.0 m door in columns 60-79 (x = x0 + 3.0
    to x0 + 4.0 m); occupied as a layout (inf top heights: walls)."""
    state = np.zeros((120, 140), np.int8)
    state[60, :] = 1
    state[60, 60:80] = 0
    return OccupancyMap.from_layout(state, (x0, y0))


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.37, -0.21)])
def test_a_sight_line_grazing_a_door_jamb_is_not_in_the_success_region(offset):
    """The robot in the hallway before a door, the target 0.75 m away inside the room and
    beside the door: the centre line passes the jamb 0.08 m off it (clear), but the object's
    near part is behind the wall; from the middle of the doorway it is in the region. The
    same at another map origin."""
    x0, y0 = 1.3 + offset[0], -2.7 + offset[1]
    occ = _doorway(x0, y0)
    wall_y, jamb_x = y0 + 3.025, x0 + 3.0
    target = (jamb_x - 0.15, wall_y + 0.38)
    mem = GoalMemory()
    mem.add(target, 0, seen_from=(jamb_x + 0.3, wall_y - 0.3))
    cfg = mem.config
    grazing = Pose2D(jamb_x + 0.28, wall_y - 0.25, 2.0)
    d = math.hypot(target[0] - grazing.x, target[1] - grazing.y)
    assert d < cfg.stop_distance
    blocked = blocked_on(occ, cfg.sight_height)
    assert line_of_sight(blocked, grazing.x, grazing.y, *target, cfg.los_clearance, 0.5 * occ.resolution)
    assert not target_in_sight(mem, occ, grazing.x, grazing.y)
    assert not in_success_region(mem, grazing, occ)
    inside = Pose2D(jamb_x + 0.45, wall_y + 0.05, 2.8)  # in the doorway, 0.69 m from the target
    assert math.hypot(target[0] - inside.x, target[1] - inside.y) < cfg.stop_distance
    assert target_in_sight(mem, occ, inside.x, inside.y)
    assert in_success_region(mem, inside, occ)
    narrow = GoalMemory(GoalMemoryConfig(sight_halfwidth=0.0))  # the band off: the old rule
    narrow.add(target, 0, seen_from=(jamb_x + 0.3, wall_y - 0.3))
    assert in_success_region(narrow, grazing, occ)


def test_the_sight_band_never_fails_at_the_robot_beside_a_wall():
    """A robot as close to a wall as the inflated map lets it (inflation radius), looking along
    the wall at a target 0.7 m ahead: the band's parallel on the wall side stays clear."""
    state = np.zeros((100, 100), np.int8)
    state[40, :] = 1
    occ = OccupancyMap.from_layout(state, (0.0, 0.0))
    res = occ.resolution
    y = 41 * res + OccupancyConfig().inflation_radius + 0.01
    mem = GoalMemory()
    mem.add((2.7, y), 0, seen_from=(2.0, y))
    assert GoalMemoryConfig().sight_halfwidth <= OccupancyConfig().inflation_radius
    assert in_success_region(mem, Pose2D(2.0, y, 0.0), occ)


def test_a_target_is_not_in_sight_from_behind_where_it_was_seen_from():
    """A TV on a wall, its point on the wall (y = 0.3 below the wall line), seen from the south:
    from 0.5 m north of it (the next room, through the wall, which the line of sight's last
    los_clearance metres do not check) it is not in the success region; from the south, or from
    the side within 90 degrees of the sighting, it is."""
    state = np.zeros((120, 120), np.int8)
    state[66, :] = 1  # a wall along y = -0.7 + 3.3 .. 3.35
    occ = OccupancyMap.from_layout(state, (0.0, -0.7))
    tv = (3.0, 2.6)  # on the wall's south face
    mem = GoalMemory()
    mem.add(tv, 0, seen_from=(3.2, 1.9))  # from 0.73 m: close
    assert in_success_region(mem, Pose2D(3.1, 2.0, 1.6), occ)
    assert in_success_region(mem, Pose2D(2.45, 2.15, 0.7), occ)  # 66 degrees off the sighting
    behind = Pose2D(3.2, 3.05, -1.6)  # 0.5 m from the point, on the wall's far side
    assert math.hypot(behind.x - tv[0], behind.y - tv[1]) < mem.config.stop_distance
    assert not target_in_sight(mem, occ, behind.x, behind.y)
    assert not in_success_region(mem, behind, occ)
    unknown = GoalMemory()  # sightings without a robot position: no side known, no side rule
    unknown.add(tv, 0)
    assert target_in_sight(unknown, OccupancyMap.from_layout(np.zeros((120, 120), np.int8), (0.0, -0.7)),
                           behind.x, behind.y)


# -- reachable_end: where a blocked final approach ends instead ------------------------------
OX, OY = 3.0, -2.0
"""The reachable_end scenes sit this far off the origin (every distance is measured from the
target's or the robot's own place)."""


def _at(x: float, y: float) -> tuple[float, float]:
    return x + OX, y + OY


def _sofa_scene(height: float = np.inf):
    """5 cm cells, x -1..4, y -2..2 (off the origin by OX, OY): a block from x = 1.0 to 1.7 m,
    y -0.5..0.5 (its top at `height`; a layout's cells are walls, inf), the target at (2.0, 0)
    just behind it, seen from close by; the robot at (0, 0), turned."""
    state = np.zeros((80, 100), np.int8)
    state[30:50, 40:54] = 1
    # the scene is sized for a 0.23 m inflation radius (robot 0.18 + one cell of margin)
    occ = OccupancyMap.from_layout(state, _at(-1.0, -2.0), OccupancyConfig(inflation_margin=0.05))
    occ.top_heights[state == 1] = height
    mem = GoalMemory()
    mem.add(_at(2.0, 0.0), 0, seen_from=_at(1.9, 0.6))
    return occ, mem, Pose2D(*_at(0.0, 0.0), 0.3)


def _qualifying(occ, mem, pose):
    """Path distance from the pose of every cell reachable_end may choose (free of the
    inflated layer, within stop_distance - REACH_MARGIN of the target, the target in sight),
    inf elsewhere: the same search written out cell by cell."""
    from wmnav_plan.planning.grid_search import cell_distances
    from wmnav_plan.policy.goal_memory import REACH_MARGIN

    free = ~occ.inflated
    i0, j0 = occ.to_cell(pose.x, pose.y)
    free[i0, j0] = True
    dist, _ = cell_distances(free, occ.resolution, (i0, j0))
    gx, gy = mem.target.point
    out = np.full(occ.shape, np.inf)
    ii, jj = np.nonzero(np.isfinite(dist))
    xs, ys = occ.frame.centres(ii, jj)
    for i, j, x, y in zip(ii, jj, xs, ys):
        if math.hypot(x - gx, y - gy) <= mem.config.stop_distance - REACH_MARGIN and target_in_sight(mem, occ, x, y):
            out[i, j] = dist[i, j]
    return out


@pytest.mark.parametrize("height", [np.inf, 0.5])
def test_a_blocked_final_approach_ends_at_the_nearest_place_by_path_with_the_target_in_sight(height):
    from wmnav_plan.policy.goal_memory import REACH_MARGIN, reachable_end

    occ, mem, pose = _sofa_scene(height)
    end = reachable_end(mem, pose, occ, _at(1.45, 0.0))  # the straight approach's end: in the block
    assert end is not None
    i, j = occ.to_cell(*end)
    assert not occ.inflated[i, j]
    assert math.dist(end, _at(2.0, 0.0)) <= mem.config.stop_distance - REACH_MARGIN + 1e-9
    assert target_in_sight(mem, occ, *end)
    q = _qualifying(occ, mem, pose)
    assert q[i, j] == pytest.approx(q.min())  # no qualifying place is nearer by path
    assert (end[0], end[1]) == pytest.approx(tuple(float(c[0]) for c in occ.frame.centres(np.array([i]), np.array([j]))))


def test_a_reachable_end_needs_no_other_place():
    from wmnav_plan.policy.goal_memory import reachable_end

    occ, mem, pose = _sofa_scene()
    assert reachable_end(mem, pose, occ, _at(0.6, 0.0)) is None  # before the block
    assert reachable_end(mem, pose, occ, _at(2.3, 0.0)) is None  # behind it, around the block


def test_a_target_behind_a_wall_has_no_place_to_end_but_behind_low_furniture_it_has():
    """The robot on the far side (x = 3.5) of a 5 cm partition at x = 2.3 (wall to wall) from the target at
    (2.0, 0): every place within reach of the target on the robot's side sees it through the
    partition, so a wall leaves none (None: the approach goes as it was); a low partition does
    not hide it."""
    from wmnav_plan.policy.goal_memory import reachable_end

    state = np.zeros((80, 100), np.int8)
    state[:, 66] = 1  # x 2.30-2.35, across the map
    for height, found in ((np.inf, False), (0.5, True)):
        occ = OccupancyMap.from_layout(state, _at(-1.0, -2.0))
        occ.top_heights[state == 1] = height
        mem = GoalMemory()
        mem.add(_at(2.0, 0.0), 0, seen_from=_at(2.0, 0.5))
        end = reachable_end(mem, Pose2D(*_at(3.5, 0.0), math.pi), occ, _at(2.55, 0.0))
        assert (end is not None) is found, height
        if found:
            assert end[0] - OX > 2.35 and math.dist(end, _at(2.0, 0.0)) <= 0.7 + 1e-9


def test_reachable_end_without_a_target_a_map_or_the_robot_on_it_is_none():
    from wmnav_plan.policy.goal_memory import reachable_end

    occ, mem, pose = _sofa_scene()
    assert reachable_end(GoalMemory(), pose, occ, _at(1.45, 0.0)) is None
    assert reachable_end(mem, pose, OccupancyMap(), _at(1.45, 0.0)) is None
    assert reachable_end(mem, Pose2D(*_at(-5.0, 0.0), 0.0), occ, _at(1.45, 0.0)) is None
    touching = Pose2D(*_at(0.76, 0.0), 0.0)  # on an inflated cell by the block: its own cell counts as free
    assert occ.inflated[occ.to_cell(touching.x, touching.y)]
    assert reachable_end(mem, touching, occ, _at(1.45, 0.0)) is not None


def _stub_scene(sighted: bool = True):
    """5 cm cells, x -1..3, y -1.5..1.5 (off the origin): the target at (1.5, 0), seen from
    close by (1.2, 0); a tall stub (a stray mark) at x 1.15-1.20, y 0.15-0.25, beside the
    straight approach's end (0.95, 0), which stays reachable (robot radius, no margin) but
    sees the target only through the stub (the sight band is 0.2 m either side)."""
    state = np.zeros((60, 80), np.int8)
    state[33:35, 43:44] = 1
    occ = OccupancyMap.from_layout(state, _at(-1.0, -1.5), OccupancyConfig(inflation_margin=0.0))
    mem = GoalMemory(GoalMemoryConfig(sighted_end=sighted))
    mem.add(_at(1.5, 0.0), 0, seen_from=_at(1.2, 0.0))
    return occ, mem


def test_a_final_approach_out_of_sight_of_the_target_ends_where_it_is_in_sight():
    from wmnav_plan.policy.goal_memory import REACH_MARGIN, sighted_end

    occ, mem = _stub_scene()
    pose = Pose2D(*_at(0.0, 0.0), 0.0)
    aim = _at(0.95, 0.0)
    assert not occ.inflated[occ.to_cell(*aim)] and not target_in_sight(mem, occ, *aim)
    end = sighted_end(mem, pose, occ, aim)
    assert end is not None and end != pytest.approx(aim, abs=0.05)
    assert not occ.inflated[occ.to_cell(*end)]
    assert math.dist(end, _at(1.5, 0.0)) <= mem.config.stop_distance - REACH_MARGIN + 1e-9
    assert target_in_sight(mem, occ, *end)
    r, theta, _ = approach_move(mem, pose, occ)
    assert (pose.x + r * math.cos(theta), pose.y + r * math.sin(theta)) == pytest.approx(end)
    # standing within approach_gap, out of sight: a move to the sighted place, not none
    close = Pose2D(*_at(1.05, 0.05), 0.0)
    assert not target_in_sight(mem, occ, close.x, close.y)
    r, theta, _ = approach_move(mem, close, occ)
    assert r > 0.05 and target_in_sight(mem, occ, close.x + r * math.cos(theta), close.y + r * math.sin(theta))
    # with a margin: ending up to 5 cm off the place chosen, the robot is still in sight
    for dx, dy in ((0.05, 0.0), (-0.05, 0.0), (0.0, 0.05), (0.0, -0.05)):
        assert target_in_sight(mem, occ, end[0] + dx, end[1] + dy)
    # an end in sight needs no other place; with the rule off the straight approach stands
    assert sighted_end(mem, pose, occ, _at(0.95, -0.3)) is None
    off, mem_off = _stub_scene(sighted=False)
    r, theta, _ = approach_move(mem_off, pose, off)
    assert (r, theta) == pytest.approx((0.95, 0.0))
    assert approach_move(mem_off, close, off)[0] == 0.0


def test_a_span_brings_the_object_within_stop_distance_from_beside_its_end():
    """A TV 1.4 m wide high on a wall (x = 0), located at its middle (y = 0); the robot beside its
    end at (0.45, 0.9): 1.0 m from the located point (outside the stop distance), 0.47 m
    from the TV's end. With the sighting's span the object's nearest part is its end, so the
    robot is inside the success region; without it, not. Off the origin, on an empty map."""
    from wmnav_plan.policy.goal_memory import nearest_part

    occ = OccupancyMap.from_layout(np.zeros((120, 120), np.int8), _at(-3.0, -3.0))
    robot = Pose2D(*_at(0.45, 0.9), 2.0)
    plain, spanned = GoalMemory(), GoalMemory()
    plain.add(_at(0.0, 0.0), 0, seen_from=_at(1.2, 0.0))
    spanned.add(_at(0.0, 0.0), 0, seen_from=_at(1.2, 0.0), span=(_at(0.0, -0.7), _at(0.0, 0.7)), blind_range=1.0)
    low = GoalMemory()  # an object not above the camera's view: its span is not kept
    low.add(_at(0.0, 0.0), 0, seen_from=_at(1.2, 0.0), span=(_at(0.0, -0.7), _at(0.0, 0.7)))
    assert low.target.spans == [] and not in_success_region(low, robot, occ)
    assert not in_success_region(plain, robot, occ)
    assert in_success_region(spanned, robot, occ)
    qx, qy = nearest_part(spanned.target, robot.x, robot.y)
    assert (float(qx), float(qy)) == pytest.approx(_at(0.0, 0.7))
    # the span is one object's width: from 1.0 m beyond its end the robot is outside again
    assert not in_success_region(spanned, Pose2D(*_at(0.0, 1.75), 0.0), occ)
    assert spanned.summary()[0]["spans"] == [[list(_at(0.0, -0.7)), list(_at(0.0, 0.7))]]


def test_nearest_part_of_many_points_is_the_point_or_the_nearest_span_point():
    from wmnav_plan.policy.goal_memory import nearest_part

    mem = GoalMemory()
    mem.add((5.0, 5.0), 0, seen_from=(5.0, 3.0), span=((4.0, 5.0), (6.0, 5.0)), blind_range=1.2)
    mem.add((5.1, 5.3), 1, seen_from=(5.0, 3.0))  # no span: the cluster keeps the first one
    xs, ys = np.array([3.0, 5.0, 7.5, 5.05]), np.array([5.0, 3.0, 6.0, 5.5])
    qx, qy = nearest_part(mem.target, xs, ys)
    cx, cy = mem.target.point
    assert qx.tolist() == pytest.approx([4.0, 5.0, 6.0, cx]) and qy.tolist() == pytest.approx([5.0, 5.0, 5.0, cy])


def test_surface_span_takes_the_object_above_the_floor_along_its_main_axis():
    from wmnav_plan.policy.detect import SPAN_MAX, surface_span

    rng = np.random.default_rng(3)
    y = rng.uniform(2.0, 3.4, 400)  # a TV 1.4 m wide along y at x = 7.0, 1.2-1.8 m up
    tv = np.column_stack([7.0 + rng.normal(0, 0.01, 400), y, rng.uniform(1.2, 1.8, 400)])
    floor = np.column_stack([rng.uniform(5.5, 7.0, 300), rng.uniform(2.0, 3.4, 300), np.zeros(300)])
    a, b = sorted(surface_span(np.vstack([tv, floor])), key=lambda q: q[1])
    assert a[0] == pytest.approx(7.0, abs=0.03) and b[0] == pytest.approx(7.0, abs=0.03)
    assert a[1] == pytest.approx(2.14, abs=0.06) and b[1] == pytest.approx(3.26, abs=0.06)  # 10th / 90th percentile
    assert surface_span(floor) is None  # nothing above the floor
    long = np.column_stack([np.linspace(0, 2 * SPAN_MAX, 50), np.zeros(50), np.ones(50)])
    assert surface_span(long) is None  # longer than one object
    assert surface_span(np.zeros((0, 3))) is None


def test_a_goal_given_up_is_taken_up_again_once_when_seen_from_another_side():
    """Given up after two approaches that ended beside (0.5, 0) and (0.6, 0.3): a sighting
    from 1.0 m of those places is still ignored, one from 2.5 m away (another side) takes it
    up again, and after two more failures it stays given up (max_regains 1), whatever side
    it is seen from. Without the places of the failed approaches it is never taken up."""
    mem = GoalMemory()
    c = mem.add((0.0, 1.0), 0, seen_from=(0.0, 3.0))
    assert not mem.approach_failed(c, (0.5, 0.0)) and mem.approach_failed(c, (0.6, 0.3))
    assert mem.is_given_up((0.0, 1.0)) and mem.clusters == []
    assert mem.add((0.1, 1.0), 1, seen_from=(1.2, 0.6)) is None  # 0.67 m from (0.6, 0.3)
    again = mem.add((0.1, 1.1), 2, seen_from=(-2.0, 2.5))
    assert again is not None and mem.target is again and mem.regained == 1 and not mem.is_given_up((0.0, 1.0))
    assert not mem.approach_failed(again, (-1.0, 2.0)) and mem.approach_failed(again, (-1.1, 2.0))
    assert mem.add((0.1, 1.0), 3, seen_from=(3.0, -1.0)) is None and mem.regained == 1
    bare = GoalMemory()
    d = bare.add((0.0, 1.0), 0, seen_from=(0.0, 3.0))
    bare.approach_failed(d)
    bare.approach_failed(d)
    assert bare.add((0.0, 1.0), 1, seen_from=(-3.0, 1.0)) is None
    off = GoalMemory(GoalMemoryConfig(max_regains=0))
    e = off.add((0.0, 1.0), 0, seen_from=(0.0, 3.0))
    off.approach_failed(e, (0.5, 0.0))
    off.approach_failed(e, (0.5, 0.0))
    assert off.add((0.0, 1.0), 1, seen_from=(-3.0, 1.0)) is None


def test_approach_ended_records_where_a_failed_approach_ended():
    mem = GoalMemory()
    c = mem.add((3.0, 0.0), 0, seen_from=(0.0, 0.0))
    mem.approach_ended(c.id, 3.0, Pose2D(0.1, 0.0, 0.0))
    assert c.failed_approaches == 1 and c.failed_at == [(0.1, 0.0)]


@pytest.mark.parametrize("height", [0.5, np.inf])
def test_an_approach_to_a_target_seen_from_afar_ends_where_it_can_be_looked_at(height):
    """The sofa scene's target seen only from 4.5 m, the robot at x = -0.5: the approach to
    0.6 m short of it (standoff 0.6) ends inside the block, so it is re-aimed at the nearest
    reachable place by path from which a look counts as close (within look_distance - 0.1 of
    the target), beyond blind + 0.1 of it, with the target in sight over what is lower than
    the map's tallest obstacles: in front of a low block (0.5 m, a bed under a TV), beside a
    tall one (a layout's walls)."""
    from wmnav_plan.policy.goal_memory import REACH_MARGIN, reachable_look

    occ, _, _ = _sofa_scene(height)
    mem = GoalMemory(GoalMemoryConfig(standoff=0.6))
    mem.add(_at(2.0, 0.0), 0, seen_from=_at(-2.5, 0.0))
    pose = Pose2D(*_at(-0.5, 0.0), 0.2)
    r, theta, d = approach_move(mem, pose, occ)
    end = (pose.x + r * math.cos(pose.yaw + theta), pose.y + r * math.sin(pose.yaw + theta))
    assert end == pytest.approx(reachable_look(mem, pose, occ, _at(1.4, 0.0)))
    i, j = occ.to_cell(*end)
    assert not occ.inflated[i, j]
    rng = math.dist(end, _at(2.0, 0.0))
    assert mem.blind(mem.target) + REACH_MARGIN - 1e-9 <= rng <= mem.look_distance(mem.target) - REACH_MARGIN + 1e-9
    if height == 0.5:
        assert end[0] - OX < 1.0 - 0.2 and abs(end[1] - OY) < 0.3  # in front of the low block
    else:
        assert abs(end[1] - OY) > 0.5  # beside the tall one
    assert reachable_look(mem, pose, occ, _at(0.3, 0.0)) is None  # a reachable end stays


def test_a_tv_on_a_wall_seen_along_the_wall_is_not_in_sight_from_behind_the_wall():
    """ProcTHOR 41's numbers: a TV on a bedroom's west wall (x = 7.72), seen from 2 m south of
    it in the bedroom, looking along the wall; its span (the visible width) runs along the
    wall. From the kitchen west of the wall, 0.7 m from its point and within 90 degrees of
    the sighting's direction, it is behind the span's line: not in sight. From the bedroom
    in front of it, it is; and without the span's robot position no side is known."""
    occ = OccupancyMap.from_layout(np.zeros((200, 200), np.int8), (3.0, 3.0))  # nothing mapped in the way
    point, seen_from, span = (7.88, 6.64), (7.94, 4.68), ((7.938, 7.709), (7.859, 6.639))
    mem = GoalMemory()
    mem.add(point, 0, seen_from=seen_from, blind_range=1.5, span=span)
    kitchen = (7.26, 6.34)
    assert (kitchen[0] - point[0]) * (seen_from[0] - point[0]) + (kitchen[1] - point[1]) * (seen_from[1] - point[1]) > 0
    assert not target_in_sight(mem, occ, *kitchen)
    assert target_in_sight(mem, occ, 8.6, 6.5)  # in the bedroom, facing it
    assert target_in_sight(mem, occ, 7.90, 6.2)  # on the span's line, within the tolerance
    unknown = GoalMemory()
    unknown.add(point, 0, blind_range=1.5, span=span)
    assert target_in_sight(unknown, occ, *kitchen)
