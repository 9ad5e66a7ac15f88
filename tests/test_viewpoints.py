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
    """Rooms a (x 0-3) and b (x 3-6), 4 m deep, sharing the wall x = 3 with a door at y 0.2-1.8."""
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


def test_hits_counts_every_edge_cell_as_the_grid_and_beyond_as_an_obstacle(house_grid):
    from wmnav_sim.episodes.viewpoints import _hits

    _h, g, _s = house_grid
    h, w = g.shape
    free = np.zeros(g.shape, dtype=bool)
    (x0, y0), (x1, y1) = g.to_world(0, 0), g.to_world(h - 1, w - 1)  # centres of the corner cells
    r = g.resolution
    xs = np.array([x0, x1, x0, x1, x0 - r, x1 + r, x0, x1])
    ys = np.array([y0, y0, y1, y1, y0, y1, y0 - r, y1 + r])
    assert _hits(g, free, xs, ys).tolist() == [False] * 4 + [True] * 4
    blocked = free.copy()
    blocked[0, w - 1] = True
    assert _hits(g, blocked, xs[:4], ys[:4]).tolist() == [False, True, False, False]


def _segment_reference(g, obstacles, a, b) -> bool:
    """Whether the segment a -> b, up to half a cell before b, stays off obstacles and the
    grid: sampled every tenth of a cell (an independent check of the module's sampling)."""
    length = math.dist(a, b)
    end = max(0.0, 1.0 - 0.5 * g.resolution / max(length, 1e-9))
    for t in np.linspace(0.0, end, max(2, int(length / (g.resolution / 10)) + 2)):
        i, j = g.to_cell(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
        if not (0 <= i < g.shape[0] and 0 <= j < g.shape[1]) or obstacles[i, j]:
            return False
    return True


def test_in_sight_matches_a_brute_force_reference_on_scattered_obstacles():
    """A turned, oblong object; sparse one-cell obstacles around it. Per cell: the nearest
    footprint point found by dense sampling, the segment to it sampled finely."""
    obj = HouseObject("sofa_0", "sofa", (2.2, 1.6, 0.4), (1.2, 0.5, 0.8), yaw=0.6)
    h = rect_house([("a", "living_room", (0.0, 0.0, 4.5, 3.5))], objects=(obj,))
    g = build_navgrid(h)
    rng = np.random.default_rng(5)
    obstacles = rng.random(g.shape) < 0.02
    own = np.zeros(g.shape, dtype=np.uint8)
    g.fill_polygon(own, obj.footprint())
    obstacles &= own == 0
    cells = np.zeros(g.shape, dtype=bool)
    ii, jj = np.mgrid[0:g.shape[0]:3, 0:g.shape[1]:3]
    cells[ii.ravel(), jj.ravel()] = True
    cells &= (own == 0) & ~obstacles
    got = in_sight(g, obj, cells, obstacles)
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    uu, vv = np.meshgrid(np.linspace(-0.6, 0.6, 121), np.linspace(-0.25, 0.25, 51))
    fx = obj.center[0] + c * uu.ravel() - s * vv.ravel()
    fy = obj.center[1] + s * uu.ravel() + c * vv.ravel()
    agree = total = 0
    for i, j in zip(*np.nonzero(cells)):
        x, y = g.to_world(i, j)
        d = np.hypot(fx - x, fy - y)
        k = int(np.argmin(d))
        if d[k] > 1.5:  # beyond the goal region's reach: the module's half-cell steps cut corners
            got[i, j] = cells[i, j] = False
            continue
        want = _segment_reference(g, obstacles, (x, y), (fx[k], fy[k]))
        agree += bool(got[i, j]) == want
        total += 1
    assert total > 200 and 0.2 < got[cells].mean() < 0.95  # a mixed picture
    assert agree >= 0.98 * total, (agree, total)


def test_visibility_matches_a_brute_force_reference_on_scattered_obstacles():
    obj = HouseObject("bed_0", "bed", (2.0, 1.7, 0.3), (1.4, 0.9, 0.6), yaw=-0.4)
    h = rect_house([("a", "bedroom", (0.0, 0.0, 4.0, 3.5))], objects=(obj,))
    g = build_navgrid(h)
    rng = np.random.default_rng(11)
    obstacles = rng.random(g.shape) < 0.03
    own = np.zeros(g.shape, dtype=np.uint8)
    g.fill_polygon(own, obj.footprint())
    obstacles &= own == 0
    pts, normals = outline_samples(obj)
    agree = total = seen = 0
    for viewer in [(0.5, 0.5), (3.5, 3.0), (0.4, 3.0), (3.6, 0.4), (2.0, 0.3), (2.0, 3.2)]:
        got = visibility(g, obstacles, viewer, pts, normals)
        for k in range(len(pts)):
            faces = (viewer[0] - pts[k, 0]) * normals[k, 0] + (viewer[1] - pts[k, 1]) * normals[k, 1] > 0
            want = faces and _segment_reference(g, obstacles, viewer, pts[k])
            agree += bool(got[k]) == want
            seen += want
            total += 1
    assert 0.1 * total < seen < 0.6 * total
    assert agree >= 0.98 * total, (agree, total)


@pytest.mark.parametrize("fn", ["in_sight", "visibility"])
def test_a_single_obstacle_cell_anywhere_on_the_line_hides_the_object(fn):
    """One pillar cell at each position between viewer and object in turn: always hidden (the
    line is sampled finely enough not to step over one cell)."""
    obj = HouseObject("chair_0", "chair", (3.0, 2.0, 0.45), (0.5, 0.5, 0.9))
    h = rect_house([("a", "living_room", (0.0, 0.0, 4.0, 4.0))], objects=(obj,))
    g = build_navgrid(h)
    viewer = g.to_world(*g.to_cell(0.6, 2.0))
    pts, normals = outline_samples(obj)
    mid = int(np.argmin(np.hypot(pts[:, 0] - 2.75, pts[:, 1] - 2.0)))
    cells = np.zeros(g.shape, dtype=bool)
    cells[g.to_cell(*viewer)] = True
    for x in np.arange(viewer[0] + g.resolution, 2.7, g.resolution):
        obs = np.zeros(g.shape, dtype=bool)
        obs[g.to_cell(x, viewer[1])] = True
        if fn == "in_sight":
            assert not in_sight(g, obj, cells, obs)[g.to_cell(*viewer)], x
        else:
            assert not visibility(g, obs, viewer, pts, normals)[mid], x


def test_sight_obstacle_heights_at_their_boundaries(house_grid):
    """Bottom exactly at eye height: not in the way (seen under); top exactly at the cover
    height min(object top, eye): in the way."""
    _h, g, structure = house_grid
    under = HouseObject("shelf", "shelf", (1.0, 1.0, 1.08), (0.4, 0.4, 0.4))  # bottom 0.88
    level = HouseObject("box", "box", (1.0, 3.0, 0.44), (0.4, 0.4, 0.88))  # top 0.88
    short = HouseObject("crate", "box", (0.6, 2.0, 0.435), (0.3, 0.3, 0.87))  # top 0.87
    obs = sight_obstacles(g, structure, two_rooms(objects=(CHAIR, under, level, short)), CHAIR, eye_height=0.88)
    assert not obs[cell(g, 1.0, 1.0)] and obs[cell(g, 1.0, 3.0)] and not obs[cell(g, 0.6, 2.0)]


def test_outline_samples_stay_on_the_edges_and_skip_a_flat_side():
    obj = HouseObject("bed_0", "bed", (1.0, 1.0, 0.3), (2.0, 1.0, 0.6))
    pts, _n = outline_samples(obj, spacing=0.1)
    eps = 1e-9
    assert np.all((pts[:, 0] >= -eps) & (pts[:, 0] <= 2.0 + eps) & (pts[:, 1] >= 0.5 - eps) & (pts[:, 1] <= 1.5 + eps))
    on_bottom = np.sort(pts[np.isclose(pts[:, 1], 0.5), 0])
    np.testing.assert_allclose(on_bottom, 0.05 + 0.1 * np.arange(20))  # centred in equal steps
    flat = HouseObject("panel", "tv_monitor", (1.0, 1.0, 1.0), (0.0, 0.6, 0.5))  # no depth
    fp, fn = outline_samples(flat, spacing=0.1)
    assert np.allclose(fp[:, 0], 1.0) and len(fp) >= 12
    east, west = np.isclose(fn[:, 0], 1.0), np.isclose(fn[:, 0], -1.0)
    assert east.sum() == west.sum() == len(fp) // 2  # both long edges, none lost after a flat one
    for side in (east, west):
        assert fp[side, 1].min() < 0.8 and fp[side, 1].max() > 1.2



def corner_house(c: float):
    """A living room x, y in [0, c] inside an L-shaped bedroom that wraps round its top-right
    corner (the bedroom's concave corner is the living room's corner (c, c)); a door in the
    wall x = c at y 0.2-1.0; a sofa in the living room's corner, 0.025 m off both walls."""
    from wmnav_sim.house.model import Door, House, Room, Wall

    a = ((0.0, 0.0), (c, 0.0), (c, c), (0.0, c))
    bed = ((0.0, c), (c, c), (c, 0.0), (6.0, 0.0), (6.0, 6.0), (0.0, 6.0))
    walls = []
    for rid, poly in (("a", a), ("b", bed)):
        for k in range(len(poly)):
            p, q = poly[k], poly[(k + 1) % len(poly)]
            ops = ()
            if abs(p[0] - c) < 1e-9 and abs(q[0] - c) < 1e-9:  # the face x = c: the door
                s0, s1 = sorted((abs(0.2 - p[1]), abs(1.0 - p[1])))
                ops = ((s0, s1, 2.1),)
            walls.append(Wall(f"{rid}_w{k}", rid, p, q, ops))
    sofa = HouseObject("sofa_0", "sofa", (c - 0.5, c - 0.5, 0.4), (0.95, 0.95, 0.8))
    return House("corner", (Room("a", "living_room", a), Room("b", "bedroom", bed)), tuple(walls),
                 (Door("d0", ("a", "b"), (c, 0.2), (c, 1.0)),), (sofa,), (1.025, 1.025, 0.0))


@pytest.mark.parametrize("c", [3.0, 3.02, 3.07, 3.16, 3.32])
def test_the_goal_region_does_not_leak_round_the_corner_of_two_walls(c):
    """A sofa in the corner where two walls meet: no cell of the bedroom behind the corner
    counts as at the goal (the rasterised walls leave the corner's outer square open and the
    sofa's footprint covers the inner cells; before the wall lines were checked, 51-215
    bedroom cells did, depending on how the corner falls on the grid), and the living room
    in front of the sofa does."""
    from wmnav_sim.episodes.measures import GoalIndex

    idx = GoalIndex(corner_house(c), "sofa")
    g = idx.grid
    ii, jj = np.nonzero(idx.region)
    xs, ys = g.frame.centres(ii, jj)
    assert not np.any((xs > c) | (ys > c))
    assert idx.region[cell(g, c - 1.3, c - 0.5)] and idx.region[cell(g, c - 0.5, c - 1.3)]


def test_crosses_walls_counts_a_touch_and_skips_the_door_opening():
    from wmnav_sim.episodes.viewpoints import crosses_walls, wall_segments

    walls = wall_segments(two_rooms())  # partition x = 3 with the door at y 0.2-1.8
    x0, y0, x1, y1 = np.array([[2.5, 2.0, 3.5, 2.0],  # through the partition
                               [2.5, 1.0, 3.5, 1.0],  # through the door
                               [2.5, 3.5, 3.0, 4.0],  # ends on the corner of the partition and the back wall
                               [1.0, 1.0, 2.0, 2.0]]).T  # inside room a
    assert crosses_walls(walls, x0, y0, x1, y1).tolist() == [True, False, True, False]
    assert crosses_walls(np.zeros((0, 4)), x0, y0, x1, y1).tolist() == [False] * 4
