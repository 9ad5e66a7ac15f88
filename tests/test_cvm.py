"""Curiosity value map: projection geometry, min fusion, overlap mean, read-back, reset."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_navigability import make_view

from wmnav_plan.interfaces import CameraSpec, Pose2D
from wmnav_plan.perception.navigability import compute_navigability
from wmnav_plan.world_model.cvm import CuriosityValueMap, CVMConfig
from wmnav_plan.vocabulary import PANORAMA_HEADINGS_DEG

SPEC = CameraSpec(width=160, height=120)


def open_floor_navs(spec: CameraSpec = SPEC, headings=PANORAMA_HEADINGS_DEG):
    """Navigability of views of an open floor (free distance ~ the depth limit everywhere)."""
    return [compute_navigability(make_view(spec, math.radians(h))) for h in headings]


def cell_centres(cvm: CuriosityValueMap, window):
    i0, i1, j0, j1 = window
    x0, y0 = cvm.origin
    ys = y0 + (np.arange(i0, i1) + 0.5) * cvm.resolution
    xs = x0 + (np.arange(j0, j1) + 0.5) * cvm.resolution
    return np.meshgrid(xs, ys)


def test_grid_is_centred_on_the_first_position():
    cvm = CuriosityValueMap()
    cvm.areas_from_rays((3.0, 4.0), [(np.array([0.0]), np.array([1.0]))])
    assert cvm.shape == (1000, 1000)
    assert cvm.origin == pytest.approx((3.0 - 25.0, 4.0 - 25.0))
    assert np.all(cvm.array == 10.0)
    assert cvm.to_cell(3.0, 4.0) == (500, 500)


def test_a_ray_covers_the_cells_of_its_thick_segment():
    cvm = CuriosityValueMap(centre=(0.0, 0.0))
    p, a, length = (0.3, -0.2), 0.4, 2.0
    areas = cvm.areas_from_rays(p, [(np.array([a]), np.array([length]))])
    X, Y = cell_centres(cvm, areas.window)
    # distance of each cell centre to the segment
    dx, dy = math.cos(a), math.sin(a)
    t = np.clip((X - p[0]) * dx + (Y - p[1]) * dy, 0.0, length)
    dist = np.hypot(X - p[0] - t * dx, Y - p[1] - t * dy)
    m, res = areas.masks[0], cvm.resolution
    assert m[dist < 0.2 - res].all()
    assert not m[dist > 0.2 + res].any()


def test_rays_stop_at_the_effective_range():
    cvm = CuriosityValueMap(CVMConfig(effective_range=3.0), centre=(0.0, 0.0))
    areas = cvm.areas_from_rays((0.0, 0.0), [(np.array([0.0]), np.array([10.0]))])
    X, _ = cell_centres(cvm, areas.window)
    reach = X[areas.masks[0]].max()
    assert 3.0 + 0.2 - 2 * cvm.resolution < reach < 3.0 + 0.2 + cvm.resolution


def test_ninety_degree_view_covers_the_left_side():
    cvm = CuriosityValueMap()
    navs = open_floor_navs(headings=(90.0,))
    areas = cvm.areas(navs, Pose2D(0.0, 0.0, 0.0))
    X, Y = cell_centres(cvm, areas.window)
    m = areas.masks[0]
    r = np.hypot(X, Y)
    assert np.all(Y[m & (r > 0.35)] > 0)
    assert cvm.value_at(0.0, 2.0) == 10.0
    i0, _, j0, _ = areas.window
    covered = {(x, y): bool(m[cvm.to_cell(x, y)[0] - i0, cvm.to_cell(x, y)[1] - j0])
               for x, y in ((0.0, 2.0), (0.5, 2.5), (-0.5, 2.5), (2.0, 0.0), (0.0, -2.0), (-2.0, 0.0))}
    assert covered == {(0.0, 2.0): True, (0.5, 2.5): True, (-0.5, 2.5): True,
                       (2.0, 0.0): False, (0.0, -2.0): False, (-2.0, 0.0): False}
    # the same view with the robot turned to +y looks along -x
    areas = cvm.areas(navs, Pose2D(0.0, 0.0, math.pi / 2))
    X, Y = cell_centres(cvm, areas.window)
    assert np.all(X[areas.masks[0] & (np.hypot(X, Y) > 0.35)] < 0)
    np.testing.assert_allclose(areas.yaws, [-math.pi])  # wrapped to [-pi, pi)


def test_min_fusion_a_low_score_sticks():
    cvm = CuriosityValueMap()
    areas = cvm.areas(open_floor_navs(headings=(0.0,)), Pose2D(1.0, 1.0, 0.0))
    cvm.update(areas, [3.0])
    assert cvm.value_at(3.0, 1.0) == 3.0 and cvm.value_at(1.0, 3.0) == 10.0
    cvm.update(areas, [7.0])
    assert cvm.value_at(3.0, 1.0) == 3.0
    cvm.update(areas, [1.0])
    assert cvm.value_at(3.0, 1.0) == 1.0
    assert cvm.read(areas) == [pytest.approx(1.0)]


def test_neighbouring_views_overlap_goes_to_the_nearer_heading():
    cvm = CuriosityValueMap()
    navs = open_floor_navs(headings=(30.0, 90.0))  # FoV 79 deg: they share bearings 50.5..69.5 deg
    areas = cvm.areas(navs, Pose2D(0.0, 0.0, 0.0))
    cvm.update(areas, [2.0, 8.0])

    def at(deg: float, r: float = 2.0) -> float:
        return cvm.value_at(r * math.cos(math.radians(deg)), r * math.sin(math.radians(deg)))

    assert at(55.0) == 2.0 and at(65.0) == 8.0  # the overlap is split at 60 deg, not averaged
    assert at(10.0) == 2.0 and at(110.0) == 8.0 and at(-60.0) == 10.0
    # min fusion: a later higher pair does not raise a cell
    cvm.update(areas, [6.0, 6.0])
    assert at(55.0) == 2.0 and at(10.0) == 2.0 and at(110.0) == 6.0


def test_a_goal_between_two_empty_directions_reads_ten():
    """The paper: regions where the goal is directly visible get 10 (WMNav's overlap mean read
    a 10 between two 0s back as about 6.4)."""
    cvm = CuriosityValueMap()
    navs = open_floor_navs(headings=(30.0, 90.0, 150.0))
    areas = cvm.areas(navs, Pose2D(0.0, 0.0, 0.0))
    cvm.update(areas, [0.0, 10.0, 0.0])
    values = cvm.read(areas)
    assert values[0] < 2.0 and values[2] < 2.0
    assert values[1] > 8.0
    assert cvm.best_direction(areas) == 1


def test_goal_evidence_survives_earlier_low_scores():
    """A direction once scored 0 and later showing the goal is set back to 10, and wins."""
    cvm = CuriosityValueMap()
    navs = open_floor_navs(headings=(30.0, 90.0, 150.0))
    areas = cvm.areas(navs, Pose2D(0.0, 0.0, 0.0))
    cvm.update(areas, [0.0, 0.0, 5.0])
    assert cvm.best_direction(areas) == 2
    cvm.update(areas, [0.0, 10.0, 5.0])
    assert cvm.value_at(0.0, 2.0) == 10.0
    assert cvm.best_direction(areas) == 1
    # and a later ordinary score lowers it again by min fusion (the goal is no longer seen)
    cvm.update(areas, [0.0, 3.0, 5.0])
    assert cvm.value_at(0.0, 2.0) == 3.0
    # an explicit flag marks the goal even below the goal score
    cvm.update(areas, [0.0, 7.0, 5.0], goal_visible=[False, True, False])
    assert cvm.value_at(0.0, 2.0) == 10.0


def test_a_room_seen_empty_goes_to_zero_and_stays():
    """Regions seen without the goal (score 0 from the predictor) hold 0 against later scores."""
    cvm = CuriosityValueMap()
    areas = cvm.areas(open_floor_navs(headings=(90.0,)), Pose2D(0.0, 0.0, 0.0))
    cvm.update(areas, [0.0])
    cvm.update(areas, [9.0])
    assert cvm.read(areas) == [pytest.approx(0.0)]


def test_read_is_the_mean_over_each_area():
    cvm = CuriosityValueMap()
    navs = open_floor_navs(headings=(30.0, 90.0))
    areas = cvm.areas(navs, Pose2D(0.0, 0.0, 0.0))
    assert cvm.read(areas) == [10.0, 10.0]
    cvm.update(areas, [2.0, 8.0])
    both = areas.masks[0] & areas.masks[1]
    assert both.sum() > 0.1 * areas.masks[0].sum()
    # each direction reads its own part: the overlap belongs to the nearer heading
    np.testing.assert_allclose(cvm.read(areas), [2.0, 8.0], rtol=1e-5)
    cvm.update(areas, [2.0, 8.0])
    cvm.reset_disc(2.0 * math.cos(math.radians(10)), 2.0 * math.sin(math.radians(10)), 0.5)
    owner = cvm.owners(areas)
    i0, i1, j0, j1 = areas.window
    own0 = areas.masks[0] & (owner == 0)
    assert cvm.read(areas)[0] == pytest.approx(float(cvm.array[i0:i1, j0:j1][own0].mean()))
    assert 2.0 < cvm.read(areas)[0] < 10.0


def test_cells_seen_from_close_by_read_zero_unless_the_goal_was_seen_there():
    cvm = CuriosityValueMap()
    navs = open_floor_navs(headings=(30.0, 90.0))
    areas = cvm.areas(navs, Pose2D(0.0, 0.0, 0.0))
    cvm.update(areas, [6.0, 10.0])
    xs, ys = cell_centres(cvm, areas.window)
    near = np.hypot(xs, ys) < 1.5
    seen = cvm.read(areas, seen=near)
    plain = cvm.read(areas)
    assert plain[0] == pytest.approx(6.0) and 0.0 < seen[0] < 0.9 * plain[0]  # its near part reads 0
    assert seen[1] == pytest.approx(10.0)  # the goal's 10 is kept where it was seen
    assert cvm.read(areas, seen=np.zeros_like(near)) == plain
    with pytest.raises(ValueError, match="shape"):
        cvm.read(areas, seen=near[1:])


def test_read_back_from_a_new_pose_and_best_direction():
    cvm = CuriosityValueMap()
    navs = open_floor_navs()
    cvm.update(cvm.areas(navs, Pose2D(0.0, 0.0, 0.0)), [1.0, 1.0, 1.0, 1.0, 1.0, 9.0])
    assert cvm.best_direction(cvm.areas(navs, Pose2D(0.0, 0.0, 0.0))) == 5  # the 330-deg view
    # turned by 60 deg, the 270-deg view looks where the 330-deg one did
    areas = cvm.areas(navs, Pose2D(0.0, 0.0, math.radians(60)))
    values = cvm.read(areas)
    assert cvm.best_direction(areas) == 4
    assert values[4] > 5.0 and max(values[:4]) < 3.0


def test_empty_areas_read_zero_and_are_never_best():
    cvm = CuriosityValueMap(centre=(0.0, 0.0))
    rays = [(np.array([0.0, 0.1]), np.zeros(2)), (np.array([1.0]), np.array([1.5]))]
    areas = cvm.areas_from_rays((0.0, 0.0), rays)
    cvm.update(areas, [9.0, 1.0])
    assert areas.nonempty.tolist() == [False, True]
    assert cvm.read(areas) == [0.0, pytest.approx(1.0)]
    assert cvm.best_direction(areas) == 1
    blocked = cvm.areas_from_rays((0.0, 0.0), [(np.array([0.0]), np.zeros(1))])
    with pytest.raises(ValueError, match="no direction"):
        cvm.best_direction(blocked)


def test_reset_disc_restores_the_initial_value():
    cvm = CuriosityValueMap()
    areas = cvm.areas(open_floor_navs(headings=(0.0,)), Pose2D(0.0, 0.0, 0.0))
    cvm.update(areas, [0.0])
    cvm.reset_disc(2.0, 0.0)  # default radius 1.0
    assert cvm.value_at(2.0, 0.0) == 10.0 and cvm.value_at(2.9, 0.0) == 10.0
    assert cvm.value_at(2.0, 0.9) == 10.0 and cvm.value_at(2.0, 0.0) == 10.0
    assert cvm.value_at(0.85, 0.0) == 0.0 and cvm.value_at(2.75, 0.75) == 0.0
    X, Y = cell_centres(cvm, (0, cvm.shape[0], 0, cvm.shape[1]))
    d = np.hypot(X - 2.0, Y)
    assert np.all(cvm.array[d <= 1.0] == 10.0)
    i0, i1, j0, j1 = areas.window
    assert np.all(cvm.array[i0:i1, j0:j1][areas.masks[0] & (d[i0:i1, j0:j1] > 1.0)] == 0.0)


def test_off_the_map_and_bad_scores():
    cvm = CuriosityValueMap(CVMConfig(extent=10.0), centre=(0.0, 0.0))
    areas = cvm.areas_from_rays((20.0, 0.0), [(np.array([0.0]), np.array([2.0]))])
    cvm.update(areas, [0.0])
    assert cvm.read(areas) == [0.0] and np.all(cvm.array == 10.0)
    edge = cvm.areas_from_rays((4.5, 0.0), [(np.array([0.0]), np.array([3.0]))])  # cut at x = 5
    cvm.update(edge, [2.0])
    assert cvm.value_at(4.9, 0.0) == 2.0
    with pytest.raises(ValueError, match="scores"):
        cvm.update(edge, [1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        cvm.update(edge, [float("nan")])
    snap = cvm.snapshot()
    cvm.reset_disc(4.9, 0.0, 0.5)
    assert snap.values[cvm.to_cell(4.9, 0.0)] == 2.0 and cvm.value_at(4.9, 0.0) == 10.0


def test_full_panorama_at_both_sizes_updates_and_reads_back():
    """The 6-view panorama at 320x240 and 640x480 (timed in bench/timing_checks.py): on a
    fresh map the read-back ranks the views as their scores do, at both sizes alike."""
    pose, scores = Pose2D(0.0, 0.0, 0.0), [3.0, 5.0, 7.0, 2.0, 4.0, 6.0]
    reads = []
    for w, h in ((320, 240), (640, 480)):
        spec = CameraSpec(width=w, height=h)
        views = [make_view(spec, math.radians(a), walls_x=2.5 if a in (30.0, 330.0) else None)
                 for a in PANORAMA_HEADINGS_DEG]
        cvm = CuriosityValueMap()
        areas = cvm.areas([compute_navigability(v) for v in views], pose)
        cvm.update(areas, scores)
        reads.append(np.asarray(cvm.read(areas), dtype=float))
    for r in reads:
        np.testing.assert_allclose(r, scores)  # each direction reads back its own part only
        assert np.array_equal(np.argsort(r), np.argsort(scores))
    assert np.allclose(reads[0], reads[1], atol=0.05)


def test_mark_visited_zeroes_a_band_along_the_path():
    cvm = CuriosityValueMap(CVMConfig(visited_radius=0.5), centre=(0.0, 0.0))
    cvm.mark_visited([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0)])
    assert cvm.value_at(1.0, 0.0) == 0.0 and cvm.value_at(1.0, 0.4) == 0.0
    assert cvm.value_at(1.0, 0.7) == 10.0 and cvm.value_at(1.0, -0.7) == 10.0
    assert cvm.value_at(2.0, 1.0) == 0.0 and cvm.value_at(2.7, 1.0) == 10.0
    cvm.mark_visited([(-3.0, -3.0)])
    assert cvm.value_at(-3.0, -3.0) == 0.0 and cvm.value_at(-3.0, -2.3) == 10.0


# ------------------------------------------------------------------ edges and contracts
def test_config_validation_names_the_config():
    for bad in (CVMConfig(resolution=0.0), CVMConfig(extent=0.04), CVMConfig(rays_per_view=0),
                CVMConfig(ray_width=0.0)):
        with pytest.raises(ValueError, match="invalid CVMConfig"):
            CuriosityValueMap(bad)
    # the limits themselves are valid: a one-cell map, a single ray per view
    assert CuriosityValueMap(CVMConfig(extent=0.05), centre=(0.0, 0.0)).shape == (1, 1)
    CuriosityValueMap(CVMConfig(rays_per_view=1))


def test_an_unplaced_map_is_empty_and_ignores_marks():
    cvm = CuriosityValueMap()
    assert cvm.shape == (0, 0) and cvm.array.dtype == np.float32
    cvm.mark_visited([(1.0, 2.0)])  # before any update: nothing to mark, no error
    cvm.reset_disc(1.0, 2.0)
    assert cvm.shape == (0, 0)
    placed = CuriosityValueMap(centre=(0.0, 0.0))
    assert placed.array.dtype == np.float32
    placed.mark_visited(np.zeros((0, 2)))  # an empty path marks nothing
    assert np.all(placed.array == 10.0)


def test_value_at_covers_exactly_the_grid():
    """Every cell of a 1 m map (edge rows and columns included) reads its own value; one cell
    beyond any edge reads initial_value."""
    cvm = CuriosityValueMap(CVMConfig(extent=1.0, resolution=0.1), centre=(0.5, 0.5))
    cvm.mark_visited([(0.5, 0.5)], radius=2.0)  # the whole map to 0
    assert cvm.shape == (10, 10) and np.all(cvm.array == 0.0)
    for x, y in ((0.05, 0.05), (0.95, 0.05), (0.05, 0.95), (0.95, 0.95)):
        assert cvm.value_at(x, y) == 0.0, (x, y)
    for x, y in ((-0.05, 0.5), (1.05, 0.5), (0.5, -0.05), (0.5, 1.05)):
        assert cvm.value_at(x, y) == 10.0, (x, y)


def test_ray_angles_span_the_configured_fov_around_the_view():
    cfg = CVMConfig(rays_per_view=7, ray_span_factor=1.5)
    cvm = CuriosityValueMap(cfg)
    nav = open_floor_navs(headings=(60.0,))[0]
    theta = cvm.ray_angles(nav)
    half = 0.75 * math.radians(nav.spec.hfov_deg)
    np.testing.assert_allclose(theta, nav.yaw_offset + np.linspace(-half, half, 7))
    assert math.isclose(nav.yaw_offset, math.radians(60.0), abs_tol=1e-9)


def test_explicit_rays_shorter_than_a_metre_draw_and_zero_rays_do_not():
    cvm = CuriosityValueMap(centre=(0.0, 0.0))
    areas = cvm.areas_from_rays((0.0, 0.0), [(np.array([0.0, math.pi / 2]), np.array([0.8, 0.0])),
                                             (np.array([0.0, math.pi / 2]), np.array([0.0, 2.0]))])
    cvm.update(areas, [3.0, 5.0])
    assert cvm.value_at(0.6, 0.0) == 3.0  # a 0.8 m ray along +x
    assert cvm.value_at(0.0, 1.5) == 5.0  # the 2 m ray of the second direction along +y
    assert cvm.value_at(0.0, 0.6) == 5.0  # (not the first direction's zero-length ray)
    assert cvm.value_at(1.2, 0.0) == 10.0 and cvm.value_at(-0.6, 0.0) == 10.0
    with pytest.raises(ValueError, match="angles"):
        cvm.areas_from_rays((0.0, 0.0), [(np.zeros(2), np.ones(3))])


def test_the_window_holds_every_ray_whole():
    """Full-range rays in eight directions: no area touches its window's border (nothing is
    cut off), and each reaches effective_range + ray_width / 2 to within a cell."""
    cvm = CuriosityValueMap(centre=(0.0, 0.0))
    p = (0.013, -0.021)
    angles = np.arange(8) * math.pi / 4
    areas = cvm.areas_from_rays(p, [(np.array([a]), np.array([10.0])) for a in angles])
    X, Y = cell_centres(cvm, areas.window)
    d = np.hypot(X - p[0], Y - p[1])
    for m in areas.masks:
        assert not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())
        assert abs(d[m].max() - 3.2) < cvm.resolution


def owners_by_definition(cvm: CuriosityValueMap, areas) -> np.ndarray:
    """Reference for `owners`: per cell, the covering direction whose heading is nearest to
    the bearing of the cell centre from the areas' position; -1 where none covers it."""
    X, Y = cell_centres(cvm, areas.window)
    bearing = np.arctan2(Y - areas.position[1], X - areas.position[0])
    out = np.full(X.shape, -1)
    best = np.full(X.shape, np.inf)
    for k, (m, yaw) in enumerate(zip(areas.masks, areas.yaws)):
        gap = np.abs(np.angle(np.exp(1j * (bearing - yaw))))
        take = m & (gap < best)
        out[take], best[take] = k, gap[take]
    return out


def test_owners_split_overlaps_by_the_nearest_heading_anywhere():
    """Off the origin and across the +-pi seam: explicit rays' headings are their circular
    means, and each covered cell belongs to the nearest one."""
    cvm = CuriosityValueMap(centre=(0.0, 0.0))
    p = (1.37, -0.83)
    fan = np.linspace(-0.6, 0.6, 25)
    rays = [(2.6 + fan, np.full(25, 2.5)), (math.pi + fan, np.full(25, 2.5)), (-2.4 + fan, np.full(25, 2.0))]
    areas = cvm.areas_from_rays(p, rays)
    np.testing.assert_allclose(np.angle(np.exp(1j * (areas.yaws - [2.6, math.pi, -2.4]))), 0.0, atol=1e-9)
    overlap = areas.masks.sum(axis=0) > 1
    assert overlap.sum() > 100
    assert np.array_equal(cvm.owners(areas), owners_by_definition(cvm, areas))


def test_a_direction_that_owns_no_cell_reads_its_whole_area():
    """Two identical directions: the first owns every shared cell (ties go to the first); the
    second reads the mean over its whole area, not 0 (it is not blocked)."""
    cvm = CuriosityValueMap(centre=(0.0, 0.0))
    fan = (np.linspace(-0.3, 0.3, 9), np.full(9, 2.0))
    areas = cvm.areas_from_rays((0.0, 0.0), [fan, fan])
    assert not (cvm.owners(areas) == 1).any()
    cvm.update(areas, [4.0, 9.0])
    assert cvm.read(areas) == [pytest.approx(4.0), pytest.approx(4.0)]


def test_areas_at_the_map_corners_are_cut_to_the_grid():
    """Near the lower-left and upper-right corners the rays are cut at the map's edge; the edge
    rows and columns are covered and updated; a position off the map warns and draws nothing."""
    cvm = CuriosityValueMap(CVMConfig(extent=10.0), centre=(0.0, 0.0))
    low = cvm.areas_from_rays((-4.8, -4.8), [(np.array([-3 * math.pi / 4]), np.array([2.0]))])
    cvm.update(low, [2.0])
    assert low.window[0] == 0 and low.window[2] == 0 and low.masks[0][0, 0]
    assert cvm.value_at(-4.98, -4.98) == 2.0
    high = cvm.areas_from_rays((4.8, 4.8), [(np.array([math.pi / 4]), np.array([2.0]))])
    assert high.masks.shape[1:] == (high.window[1] - high.window[0], high.window[3] - high.window[2])
    cvm.update(high, [3.0])
    assert high.window[1] == cvm.shape[0] and high.window[3] == cvm.shape[1]
    assert cvm.value_at(4.98, 4.98) == 3.0


def test_off_the_map_in_one_axis_only_warns(caplog):
    cvm = CuriosityValueMap(CVMConfig(extent=10.0), centre=(0.0, 0.0))
    with caplog.at_level("WARNING", logger="wmnav_plan.world_model.cvm"):
        areas = cvm.areas_from_rays((20.0, 0.0), [(np.array([0.0]), np.array([2.0]))])
    assert "off the" in caplog.text and not areas.nonempty.any()


def test_bad_goal_flags_are_named():
    cvm = CuriosityValueMap()
    areas = cvm.areas(open_floor_navs(headings=(0.0, 60.0)), Pose2D(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="goal flags"):
        cvm.update(areas, [1.0, 2.0], goal_visible=[True])


def polyline_distance(X: np.ndarray, Y: np.ndarray, pts: np.ndarray) -> np.ndarray:
    d = np.hypot(X - pts[0, 0], Y - pts[0, 1])
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        t = np.clip(((X - a[0]) * ab[0] + (Y - a[1]) * ab[1]) / float(ab @ ab), 0.0, 1.0)
        d = np.minimum(d, np.hypot(X - a[0] - t * ab[0], Y - a[1] - t * ab[1]))
    return d


@pytest.mark.parametrize("pts, radius", [([(101.3, 98.7), (102.9, 99.4), (102.2, 101.1)], 0.5),
                                         ([(100.37, 99.21)], 0.6), ([(95.3, 95.2), (96.1, 95.4)], 0.4)])
def test_mark_visited_zeroes_what_lies_within_the_radius_and_nothing_else(pts, radius):
    """Against the distance of every cell centre to the path (map centred far from the world
    origin; the last path runs along the map's lower-left edge): cells nearer than radius less
    0.8 cell are 0, cells farther than radius plus 0.8 cell untouched."""
    cvm = CuriosityValueMap(CVMConfig(extent=10.0, visited_radius=1.5), centre=(100.0, 100.0))
    pts = np.asarray(pts)
    cvm.mark_visited(pts, radius=radius)
    X, Y = cell_centres(cvm, (0, cvm.shape[0], 0, cvm.shape[1]))
    d = polyline_distance(X, Y, pts)
    tol = 0.8 * cvm.resolution if len(pts) > 1 else 0.75 * cvm.resolution
    assert np.all(cvm.array[d < radius - tol] == 0.0)
    assert np.all(cvm.array[d > radius + tol] == 10.0)


def test_reset_disc_uses_its_radius_anywhere_on_the_map():
    cvm = CuriosityValueMap(CVMConfig(extent=10.0, goal_reset_radius=1.0), centre=(100.0, 100.0))
    cvm.mark_visited([(100.0, 100.0)], radius=20.0)  # all 0
    cvm.reset_disc(101.0, 99.0, 0.5)
    X, Y = cell_centres(cvm, (0, cvm.shape[0], 0, cvm.shape[1]))
    d = np.hypot(X - 101.0, Y - 99.0)
    assert np.array_equal(cvm.array == 10.0, d <= 0.5)
    cvm.reset_disc(95.02, 95.02)  # at the lower-left corner, the default radius
    d = np.hypot(X - 95.02, Y - 95.02)
    assert np.array_equal(cvm.array == 10.0, (d <= 1.0) | (np.hypot(X - 101.0, Y - 99.0) <= 0.5))


def test_snapshot_places_the_copy():
    cvm = CuriosityValueMap(CVMConfig(extent=2.0, resolution=0.1), centre=(3.0, -1.0))
    snap = cvm.snapshot()
    assert snap.origin == pytest.approx((2.0, -2.0)) and snap.resolution == 0.1
    assert snap.values.shape == (20, 20)
