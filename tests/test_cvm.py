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
