"""Ground-truth measures (wmnav_sim.episodes.measures) and the SPL formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmnav_plan.metrics import soft_spl, spl
from wmnav_sim.episodes.measures import GoalIndex, HouseGoals, MeasureConfig, measure_config_for, path_length
from wmnav_sim.episodes.model import EpisodeError
from wmnav_sim.house.model import HouseError, HouseObject
from houses import rect_house

RES = 0.05




def chair(oid: str, x: float, y: float) -> HouseObject:
    return HouseObject(oid, "chair", (x, y, 0.45), (0.5, 0.5, 0.9))


@pytest.fixture(scope="module")
def room() -> GoalIndex:
    """A 6 x 4 m room with one chair at (1.5, 2.0): footprint x 1.25-1.75, y 1.75-2.25."""
    h = rect_house([("a", "living_room", (0.0, 0.0, 6.0, 4.0))], objects=[chair("chair_0", 1.5, 2.0)],
                   start=(4.025, 2.025, 0.0))
    return GoalIndex(h, "chair")


def test_zero_in_goal_region_and_geodesic_elsewhere(room: GoalIndex):
    g = room.grid
    ii, jj = np.nonzero(room.region)
    for k in (0, len(ii) // 2, len(ii) - 1):
        assert room.distance_to_goal(*g.to_world(ii[k], jj[k])) == 0.0
    # elsewhere: the single-source geodesic from the point to the nearest region cell
    for p in [(5.025, 2.025), (4.525, 0.525), (3.025, 3.475)]:
        from_p = g.distance_field([p])
        assert room.distance_to_goal(*p) == pytest.approx(float(np.min(from_p[room.region])), abs=1e-9)
    # and it is the straight distance to the footprint minus the 1.0 m goal radius (to a cell)
    assert room.distance_to_goal(5.025, 2.025) == pytest.approx(5.025 - 1.75 - 1.0, abs=RES)


def test_goal_region_is_within_goal_radius(room: GoalIndex):
    g = room.grid
    ii, jj = np.nonzero(room.region)
    xy = np.array([g.to_world(i, j) for i, j in zip(ii, jj)])
    # distance from each region cell centre to the footprint box (x 1.25-1.75, y 1.75-2.25)
    dx = np.maximum(np.maximum(1.25 - xy[:, 0], xy[:, 0] - 1.75), 0.0)
    dy = np.maximum(np.maximum(1.75 - xy[:, 1], xy[:, 1] - 2.25), 0.0)
    d = np.hypot(dx, dy)
    assert d.max() <= 1.0 + 1e-9
    assert d.max() >= 1.0 - RES  # reaches out to the radius
    assert np.all(g.navigable[room.region])


def test_off_grid_positions_snap_then_fall_back(room: GoalIndex):
    g = room.grid
    # pressed into the right wall (inner face at x = 5.95): not navigable, snaps to a cell nearby
    p = (5.9, 2.025)
    assert not g.is_navigable(*p)
    q = g.nearest_navigable(*p, 0.3)
    assert q is not None and math.dist(p, q) <= 0.3
    assert room.distance_to_goal(*p) == pytest.approx(room.distance_to_goal(*q), abs=1e-9)
    # far outside the house: the Euclidean fallback to the nearest goal-region cell centre
    ii, jj = np.nonzero(room.region)
    x_max = max(g.to_world(i, j)[0] for i, j in zip(ii, jj))
    assert room.distance_to_goal(20.0, 2.025) == pytest.approx(20.0 - x_max, abs=RES)


def test_success_rules(room: GoalIndex):
    at_goal = (2.525, 2.025)  # 0.775 m from the footprint
    near = (2.775, 2.025)     # just outside the region (1.025 m): within 0.1 m of it
    far = (3.025, 2.025)      # 1.275 m from the footprint: 0.3 m short
    assert room.distance_to_goal(*at_goal) == 0.0
    assert 0.0 < room.distance_to_goal(*near) <= 0.1
    assert room.distance_to_goal(*far) == pytest.approx(0.3, abs=RES)
    assert room.success(True, *at_goal) and room.success(True, *near)
    assert not room.success(False, *at_goal)
    assert room.lenient_success(*at_goal) and room.lenient_success(*near)
    assert not room.success(True, *far) and not room.lenient_success(*far)
    strict = GoalIndex(room.house, "chair", MeasureConfig(success_distance=0.0), room.grid, room.component)
    assert strict.success(True, *at_goal) and not strict.success(True, *near)


def test_closest_goal_and_unreachable():
    rooms = [("a", "living_room", (0.0, 0.0, 6.0, 4.0)), ("b", "bedroom", (6.0, 0.0, 9.0, 4.0))]
    objs = [chair("chair_0", 1.0, 2.0), chair("chair_1", 5.0, 2.0), chair("chair_2", 7.5, 2.0)]
    idx = GoalIndex(rect_house(rooms, objects=objs, start=(3.025, 2.025, 0.0)), "chair")
    assert idx.unreachable == ("chair_2",)  # no door to room b
    assert set(idx.regions) == {"chair_0", "chair_1"}
    assert idx.closest_goal(2.425, 2.025) == "chair_0"
    assert idx.closest_goal(3.825, 2.025) == "chair_1"
    # in the closed room: no reachable cell within 0.3 m, so the Euclidean fallback
    d = idx.distance_to_goal(7.525, 0.525)
    assert d == idx.euclidean_to_goal(7.525, 0.525) and 1.5 < d < 2.5
    assert not idx.lenient_success(7.525, 0.525)


def test_unknown_category_and_missing_instances():
    h = rect_house([("a", "living_room", (0.0, 0.0, 6.0, 4.0))], objects=[chair("chair_0", 1.5, 2.0)])
    with pytest.raises(EpisodeError, match="unknown goal category 'lamp'"):
        GoalIndex(h, "lamp")
    hg = HouseGoals(h)
    beds = hg.index("bed")
    assert not beds.reachable and math.isinf(beds.distance_to_goal(3.0, 2.0))
    assert beds.closest_goal(3.0, 2.0) is None
    bad = rect_house([("a", "living_room", (0.0, 0.0, 6.0, 4.0))], start=(0.0, 0.0, 0.0))
    with pytest.raises(HouseError, match="start .* is not navigable"):
        GoalIndex(bad, "chair")


def test_path_length():
    assert path_length([(0.0, 0.0), (3.0, 4.0), (3.0, 5.0)]) == pytest.approx(6.0)
    assert path_length(np.array([[1.0, 1.0, 0.3]])) == 0.0
    assert path_length([(0.0, 0.0, 9.0), (0.0, 2.0, -9.0)]) == pytest.approx(2.0)  # x, y only
    with pytest.raises(ValueError):
        path_length([1.0, 2.0])


def test_spl_and_soft_spl_hand_values():
    assert spl(True, 5.0, 8.0) == pytest.approx(0.625)
    assert spl(True, 5.0, 4.0) == 1.0  # shorter than the geodesic (grid overestimate): capped
    assert spl(False, 5.0, 5.0) == 0.0
    assert soft_spl(1.0, 5.0, 8.0) == pytest.approx(0.8 * 0.625)
    assert soft_spl(0.0, 5.0, 10.0) == pytest.approx(0.5)
    assert soft_spl(6.0, 5.0, 8.0) == 0.0  # ended further than it started
    assert soft_spl(math.inf, 5.0, 8.0) == 0.0
    for bad in [(True, 0.0, 1.0), (True, -1.0, 1.0), (True, 1.0, -0.5), (True, math.nan, 1.0)]:
        with pytest.raises(ValueError):
            spl(*bad)
    with pytest.raises(ValueError):
        soft_spl(-1.0, 5.0, 1.0)


def test_measure_combines(room: GoalIndex):
    path = [(5.025, 2.025), (4.025, 2.025), (2.525, 2.025)]
    d0 = room.distance_to_goal(*path[0])
    m = room.measure(d0, path, stopped=True)
    assert m.success and m.lenient_success and m.distance_to_goal == 0.0
    assert m.path_length == pytest.approx(2.5)
    assert m.spl == pytest.approx(d0 / 2.5)
    assert m.soft_spl == pytest.approx(d0 / 2.5)
    m2 = room.measure(d0, path[:2], stopped=False)
    assert not m2.success and not m2.lenient_success and m2.spl == 0.0 and m2.lenient_spl == 0.0
    assert m2.soft_spl == pytest.approx((1.0 - m2.distance_to_goal / d0) * d0 / max(d0, 1.0))


def test_regions_of_two_instances_are_united_and_keep_their_sight_obstacles():
    rooms = [("a", "living_room", (0.0, 0.0, 6.0, 4.0))]
    objs = [chair("chair_0", 1.0, 2.0), chair("chair_1", 5.0, 2.0)]
    h = rect_house(rooms, objects=objs, start=(3.025, 1.025, 0.0))
    idx = GoalIndex(h, "chair")
    assert idx.category == "chair"
    assert np.array_equal(idx.region, idx.regions["chair_0"] | idx.regions["chair_1"])
    assert idx.distance_to_goal(1.025, 1.025) == 0.0 and idx.distance_to_goal(5.025, 1.025) == 0.0
    from wmnav_sim.episodes.viewpoints import sight_obstacles

    for o in objs:
        assert np.array_equal(idx.obstacles[o.id], sight_obstacles(idx.grid, idx.structure, h, o))
    # the straight-line field: per cell, the distance to the nearest region cell centre
    ys, xs = np.nonzero(idx.region)
    g = idx.grid
    for p in [(3.025, 2.025), (3.025, 0.225), (0.225, 3.775)]:
        i, j = g.to_cell(*p)
        cx, cy = g.to_world(i, j)
        want = float(np.min(np.hypot(g.origin[0] + (xs + 0.5) * g.resolution - cx,
                                     g.origin[1] + (ys + 0.5) * g.resolution - cy)))
        assert idx.euclid_field[i, j] == pytest.approx(want, abs=0.01)
        assert idx.euclidean_to_goal(cx, cy) == pytest.approx(want, abs=1e-9)


def test_eye_height_decides_what_hides_the_goal():
    """A 1.2 m cabinet in front of a TV on the wall (z 1.0-1.5): from in front of the cabinet
    the TV is seen over it with a 1.4 m eye, not with a 0.88 m one (goal radius 1.5 m)."""
    tv = HouseObject("tv_0", "tv_monitor", (3.0, 3.9, 1.25), (1.0, 0.1, 0.5))
    cabinet = HouseObject("cab", "cabinet", (3.0, 3.0, 0.6), (3.0, 0.2, 1.2))
    h = rect_house([("a", "living_room", (0.0, 0.0, 6.0, 4.0))], objects=[tv, cabinet], start=(3.025, 1.025, 0.0))
    low = GoalIndex(h, "tv_monitor", MeasureConfig(goal_radius=1.5))
    high = GoalIndex(h, "tv_monitor", MeasureConfig(goal_radius=1.5, eye_height=1.4))
    assert high.region.sum() > low.region.sum()
    probe = (3.025, 2.525)  # in front of the cabinet, 1.3 m from the TV
    assert high.distance_to_goal(*probe) == 0.0 and low.distance_to_goal(*probe) > 0.0


def test_measure_config_follows_the_dataset_settings():
    meta = {"config": {"goal_radius": 1.5, "resolution": 0.1, "robot_radius": 0.2, "robot_height": 1.1,
                       "eye_height": 1.3, "seed": 4, "junk": "x"}}
    c = measure_config_for(meta, success_distance=0.2)
    assert (c.goal_radius, c.resolution, c.robot_radius, c.robot_height, c.eye_height, c.success_distance) == (
        1.5, 0.1, 0.2, 1.1, 1.3, 0.2)
    assert measure_config_for({"config": {"goal_radius": "far"}}) == MeasureConfig()
    assert measure_config_for(None) == MeasureConfig()


def test_start_snaps_to_the_nearest_navigable_cell_only_within_its_reach():
    """A start 0.1 m from the wall (inside the robot's inflation): snapped within 0.25 m, so its
    component is the room's; one in the wall's middle is not."""
    rooms = [("a", "living_room", (0.0, 0.0, 6.0, 4.0)), ("b", "bedroom", (6.0, 0.0, 9.0, 4.0))]
    h = rect_house(rooms, objects=[chair("chair_0", 7.5, 2.0)], start=(8.9, 2.025, 0.0))  # in b, by its wall
    idx = GoalIndex(h, "chair")
    assert idx.component[idx.grid.to_cell(7.525, 1.025)] and not idx.component[idx.grid.to_cell(3.025, 2.025)]
    from wmnav_sim.episodes.measures import start_component

    with pytest.raises(HouseError, match="no navigable cell within 0.05 m"):
        start_component(idx.grid, h, snap=0.05)
    wide = start_component(idx.grid, h, snap=0.5)
    assert np.array_equal(wide, idx.component)


def test_off_grid_closest_goal_measure_end_and_shared_index():
    """The closest instance by straight line from a cell with no reachable neighbour; the
    measures read the path's last point; HouseGoals' indexes use its config and share its grid."""
    rooms = [("a", "living_room", (0.0, 0.0, 6.0, 4.0)), ("b", "bedroom", (6.0, 0.0, 9.0, 4.0))]
    objs = [chair("chair_0", 1.0, 2.0), chair("chair_1", 5.0, 2.0)]
    h = rect_house(rooms, objects=objs, start=(3.025, 2.025, 0.0))
    idx = GoalIndex(h, "chair")
    assert idx.closest_goal(7.525, 3.525) == "chair_1"  # room b: no door, the Euclidean fallback
    assert idx.closest_goal(-0.4, 2.0) == "chair_0"  # outside the house, beside chair_0
    path = [(3.025, 2.025), (1.025, 1.025), (3.025, 1.025), (4.525, 2.025)]
    d0 = idx.distance_to_goal(*path[0])
    m = idx.measure(d0, path, stopped=False)
    assert m.distance_to_goal == idx.distance_to_goal(4.525, 2.025) == 0.0
    assert m.lenient_success and not m.success and m.lenient_spl == pytest.approx(d0 / max(d0, m.path_length))
    hg = HouseGoals(h, MeasureConfig(goal_radius=0.5))
    near = hg.index("chair")
    assert near.grid is hg.grid and near.region.sum() < idx.region.sum()
    assert near.distance_to_goal(1.025, 1.025) > 0.0 == idx.distance_to_goal(1.025, 1.025)
    assert np.array_equal(near.component, hg.component) and near.structure is hg.structure
