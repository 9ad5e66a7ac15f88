"""View points and line of sight (wmnav_sim.episodes.viewpoints), tested directly on small
hand-built houses: which cells see an object past walls and furniture, which outline points
a view point sees, the lattice thinning and the sampled view points."""

from __future__ import annotations

import math

import numpy as np
import pytest
from houses import rect_house

from wmnav_sim.episodes.viewpoints import (
    _lattice_candidates, in_sight, outline_samples, sample_view_points, sight_obstacles, structure_mask, visibility,
)
from wmnav_sim.house.model import HouseObject
from wmnav_sim.house.navgrid import build_navgrid

CHAIR = HouseObject("chair_0", "chair", (2.0, 2.0, 0.45), (0.5, 0.5, 0.9))
"""A chair 0.75 m from the partition at x = 3 (footprint x 1.75-2.25, y 1.75-2.25)."""


def two_rooms(objects=(CHAIR,)):
    """Rooms a (x 0-3) and b (x 3-6), 4 m deep, sharing the wall x = 3 with a door at y 0.2-1.8
    (the structure is inflated by the robot radius: open at y 0.38-1.62)."""
    return rect_house([("a", "bedroom", (0.0, 0.0, 3.0, 4.0)), ("b", "living_room", (3.0, 0.0, 6.0, 4.0))],
                      doors=[("d0", "a", "b", (3.0, 0.2), (3.0, 1.8))], objects=objects, start=(1.025, 1.025, 0.0))


@pytest.fixture(scope="module")
def house_grid():
    h = two_rooms()
    g = build_navgrid(h)
    return h, g, structure_mask(h, g)


def cell(g, x, y):
    return g.to_cell(x, y)


def test_structure_is_the_walls_and_outside_not_the_furniture(house_grid):
    h, g, structure = house_grid
    assert structure[cell(g, 3.0, 3.0)] and structure[cell(g, -0.3, 2.0)]  # partition, outside the house
    assert not structure[cell(g, 2.0, 2.0)] and not structure[cell(g, 4.5, 2.0)]  # under the chair, open floor
    assert not structure[cell(g, 3.0, 1.0)]  # the door opening
    with pytest.raises(ValueError, match="default margin"):
        structure_mask(h, build_navgrid(h, margin=1.0))


def test_in_sight_drops_cells_behind_a_wall_and_keeps_the_rest(house_grid):
    h, g, structure = house_grid
    obs = sight_obstacles(g, structure, h, CHAIR)
    near = np.zeros(g.shape, dtype=bool)
    behind = [(3.4, 2.0), (3.3, 2.4), (3.5, 2.6)]  # room b, the line to the chair crosses the wall
    front = [(1.2, 2.0), (2.0, 2.9), (2.0, 1.1), (2.6, 2.0)]  # room a, open line to the chair
    for x, y in behind + front:
        near[cell(g, x, y)] = True
    got = in_sight(g, CHAIR, near, obs)
    assert got.dtype == bool and got.shape == g.shape
    assert not (got & ~near).any()  # only ever a subset of the cells asked about
    assert [bool(got[cell(g, x, y)]) for x, y in behind] == [False] * len(behind)
    assert [bool(got[cell(g, x, y)]) for x, y in front] == [True] * len(front)


def test_in_sight_sees_through_a_door_and_nothing_without_cells(house_grid):
    h, g, structure = house_grid
    obs = sight_obstacles(g, structure, h, CHAIR)
    near = np.zeros(g.shape, dtype=bool)
    door_view, blocked = cell(g, 3.5, 0.5), cell(g, 3.5, 3.5)  # the line to the chair passes the door / the wall
    near[door_view] = near[blocked] = True
    got = in_sight(g, CHAIR, near, obs)
    assert got[door_view] and not got[blocked]
    assert not in_sight(g, CHAIR, np.zeros(g.shape, dtype=bool), obs).any()
    # no obstacles at all: every cell asked about is in sight
    assert np.array_equal(in_sight(g, CHAIR, near, np.zeros(g.shape, dtype=bool)), near)


def test_in_sight_follows_the_nearest_point_of_a_turned_footprint():
    """A 2 x 0.3 m bench turned 90 deg (x 1.35-1.65, y 1.0-3.0): from (1.0, 3.4) its nearest
    point is the corner (1.35, 3.0); a pillar on the line to the centre must not hide it, one
    on the line to that corner does."""
    bench = HouseObject("bench", "sofa", (1.5, 2.0, 0.4), (2.0, 0.3, 0.8), yaw=math.pi / 2)
    h = rect_house([("a", "living_room", (0.0, 0.0, 3.0, 4.0))], objects=(bench,))
    g = build_navgrid(h)
    viewer = cell(g, 1.0, 3.4)
    near = np.zeros(g.shape, dtype=bool)
    near[viewer] = True
    obs = np.zeros(g.shape, dtype=bool)
    vx, vy = g.to_world(*viewer)
    obs[cell(g, (vx + 1.5) / 2, (vy + 2.0) / 2)] = True  # mid-way to the centre
    assert in_sight(g, bench, near, obs)[viewer]
    obs[cell(g, (vx + 1.35) / 2, (vy + 3.0) / 2)] = True  # mid-way to the nearest corner
    assert not in_sight(g, bench, near, obs)[viewer]


def test_sight_obstacles_count_furniture_only_as_tall_as_the_object_or_the_eye(house_grid):
    _h, g, structure = house_grid
    tv = HouseObject("tv_0", "tv_monitor", (1.0, 3.5, 1.1), (0.9, 0.1, 0.5))  # z 0.85-1.35
    low = HouseObject("table", "coffee_table", (1.0, 1.0, 0.2), (0.6, 0.6, 0.4))  # top 0.4
    tall = HouseObject("wardrobe", "wardrobe", (2.0, 1.0, 1.0), (0.6, 0.6, 2.0))  # top 2.0
    high = HouseObject("shelf", "shelf", (1.0, 2.0, 1.7), (0.6, 0.3, 0.4))  # bottom 1.5, above the eye
    h = two_rooms(objects=(CHAIR, tv, low, tall, high))
    obs = sight_obstacles(g, structure, h, CHAIR)
    assert obs[cell(g, 2.0, 1.0)]  # the wardrobe hides the chair
    assert not obs[cell(g, 1.0, 1.0)]  # the chair is seen over the coffee table
    assert not obs[cell(g, 1.0, 2.0)]  # and under the shelf
    assert not obs[cell(g, 2.0, 2.0)]  # never its own footprint
    assert obs[cell(g, 3.0, 3.0)]  # the walls
    obs_tv = sight_obstacles(g, structure, h, tv)  # the TV's bottom is 0.85: the chair (top 0.9) covers it
    assert obs_tv[cell(g, 2.0, 2.0)] and not obs_tv[cell(g, 1.0, 1.0)]
    assert not obs_tv[cell(g, 1.0, 3.5)]


def test_outline_samples_lie_on_the_edges_with_outward_unit_normals():
    obj = HouseObject("bed_0", "bed", (1.0, 1.0, 0.3), (2.0, 1.0, 0.6), yaw=0.3)
    pts, normals = outline_samples(obj, spacing=0.1)
    assert len(pts) == len(normals) == 20 + 10 + 20 + 10
    np.testing.assert_allclose(np.hypot(*normals.T), 1.0)
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    local = np.stack([c * (pts[:, 0] - 1.0) + s * (pts[:, 1] - 1.0), -s * (pts[:, 0] - 1.0) + c * (pts[:, 1] - 1.0)], 1)
    on_edge = np.isclose(np.abs(local[:, 0]), 1.0) | np.isclose(np.abs(local[:, 1]), 0.5)
    assert on_edge.all()
    outward = (pts + 0.01 * normals - np.array([1.0, 1.0]))
    inward = (pts - 0.01 * normals - np.array([1.0, 1.0]))
    assert np.all(np.hypot(*outward.T) > np.hypot(*inward.T))
    few, _ = outline_samples(obj, spacing=10.0)
    assert len(few) == 8  # at least two per edge


def test_visibility_hides_the_far_side_and_what_a_wall_covers(house_grid):
    h, g, structure = house_grid
    pts, normals = outline_samples(CHAIR)
    obs = sight_obstacles(g, structure, h, CHAIR)
    west = visibility(g, obs, (1.0, 2.0), pts, normals)
    assert west.any() and np.all(np.isclose(pts[west, 0], 1.75))  # only the west face (no far side)
    assert np.all(west[np.isclose(pts[:, 0], 1.75)])  # the whole west face
    corner = visibility(g, obs, (1.0, 1.0), pts, normals)
    assert corner[np.isclose(pts[:, 0], 1.75)].all() and corner[np.isclose(pts[:, 1], 1.75)].all()
    assert not corner[np.isclose(pts[:, 0], 2.25)].any()
    assert not visibility(g, obs, (4.0, 2.0), pts, normals).any()  # behind the partition
    assert not visibility(g, obs, (2.0, 2.0), pts, normals).any()  # inside: no edge faces the viewer
    pillar = obs.copy()
    pillar[cell(g, 1.4, 2.0)] = True  # one cell on the way to the middle of the west face
    seen = visibility(g, pillar, (1.0, 2.0), pts, normals)
    assert 0 < seen.sum() < west.sum() and not seen[np.argmin(np.hypot(pts[:, 0] - 1.75, pts[:, 1] - 2.0))]


def test_lattice_keeps_one_cell_per_square_nearest_its_centre(house_grid):
    _h, g, _s = house_grid
    region = np.zeros(g.shape, dtype=bool)
    region[10:30, 10:30] = True  # a 1 x 1 m block aligned with the grid origin
    ii, jj = _lattice_candidates(g, region, spacing=0.5)
    assert len(ii) == 4 and region[ii, jj].all()
    x, y = (jj + 0.5) * g.resolution, (ii + 0.5) * g.resolution
    centres = {(round(float(a)), round(float(b))) for a, b in zip(np.floor(x / 0.5), np.floor(y / 0.5))}
    assert len(centres) == 4  # one per square
    d = np.hypot(x - (np.floor(x / 0.5) + 0.5) * 0.5, y - (np.floor(y / 0.5) + 0.5) * 0.5)
    assert np.all(d <= g.resolution * math.sqrt(2) / 2 + 1e-9)  # the cell nearest the square's centre
    e_i, e_j = _lattice_candidates(g, np.zeros(g.shape, dtype=bool), 0.5)
    assert len(e_i) == len(e_j) == 0


def test_view_points_face_the_object_sorted_by_angle_and_capped(house_grid):
    h, g, structure = house_grid
    obs = sight_obstacles(g, structure, h, CHAIR)
    region = np.zeros(g.shape, dtype=bool)
    for x in np.arange(1.0, 4.0, 0.05):
        for y in np.arange(1.9, 2.9, 0.05):  # room b's part sees the chair only through the wall
            if g.free[cell(g, x, y)] and math.dist((x, y), (2.0, 2.0)) > 0.45:
                region[cell(g, x, y)] = True
    vps = sample_view_points(g, CHAIR, region, obs, spacing=0.25)
    assert vps
    angles = [math.atan2(v.y - 2.0, v.x - 2.0) for v in vps]
    assert angles == sorted(angles)
    for v in vps:
        assert 0.0 < v.iou <= 1.0
        assert v.x < 3.0  # none behind the partition: they see no outline point
        assert abs(math.remainder(v.yaw - math.atan2(2.0 - v.y, 2.0 - v.x), math.tau)) < 1e-9
        assert region[cell(g, v.x, v.y)]
    capped = sample_view_points(g, CHAIR, region, obs, spacing=0.25, cap=3)
    assert len(capped) == 3 and set(capped) <= set(vps)
    assert capped[0] == vps[0] and capped[-1] == vps[-1]  # spread from the first to the last in angle
    assert sample_view_points(g, CHAIR, np.zeros(g.shape, dtype=bool), obs) == ()


def test_goal_region_and_distance_do_not_count_a_cell_behind_a_wall():
    """Through `in_sight`: a cell 0.55 m from the chair but behind the partition is not at
    the goal (cells of room b that see the chair through the door are)."""
    from wmnav_sim.episodes.measures import GoalIndex

    chair = HouseObject("chair_0", "chair", (2.5, 2.0, 0.45), (0.5, 0.5, 0.9))  # 0.25 m from the wall
    idx = GoalIndex(two_rooms(objects=(chair,)), "chair")
    g = idx.grid
    assert idx.region[cell(g, 2.5, 1.2)] and idx.distance_to_goal(2.525, 1.225) == 0.0
    assert not idx.region[cell(g, 3.3, 2.0)]
    assert idx.distance_to_goal(3.325, 2.025) > 0.0
