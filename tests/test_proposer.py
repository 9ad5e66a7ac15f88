"""Action proposer (exploration and goal stages) and marker drawing, on ray-cast depth views."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_navigability import make_view

from wmnav_plan.interfaces import CameraSpec, Pose2D
from wmnav_plan.perception.depth import unproject
from wmnav_plan.perception.navigability import compute_navigability
from wmnav_plan.perception.occupancy import OccupancyMap
from wmnav_plan.policy.proposer import ActionProposer, Candidate, ProposerConfig
from wmnav_plan.policy.markers import draw_markers, marker_radius, turn_around_pixel
from wmnav_plan.viz.markers import RED, WHITE

SPEC = CameraSpec(width=320, height=240)
POSE = Pose2D(0.0, 0.0, 0.0)


def setup(yaw_offset: float = 0.0, spec: CameraSpec = SPEC, **scene):
    view = make_view(spec, yaw_offset, **scene)
    return view, compute_navigability(view)


def ray_candidates(cands: list[Candidate]) -> list[Candidate]:
    return [c for c in cands if c.number >= 1]


def explored_left_of(size: float = 10.0) -> OccupancyMap:
    """A free 10 x 10 m map around the origin whose explored layer covers y > 0."""
    m = OccupancyMap.from_layout(np.zeros((200, 200), np.int8), (-size / 2, -size / 2))
    ys = -size / 2 + (np.arange(200) + 0.5) * 0.05
    m.explored[ys > 0, :] = True
    return m


@pytest.mark.parametrize("wall", [2.0, 4.0])
def test_lengths_follow_the_constants(wall):
    view, nav = setup(walls_x=wall)
    cands = ray_candidates(ActionProposer().propose_exploration(nav, view, POSE))
    assert len(cands) >= 4
    for c in cands:
        assert c.free == pytest.approx(wall / math.cos(c.theta), abs=0.04)
        assert c.r == pytest.approx(min(0.66 * c.free, 1.7))
        assert 0.75 < c.r <= 1.7
    if wall == 4.0:
        assert all(c.r == 1.7 for c in cands)


def test_short_rays_are_dropped():
    # a box straight ahead at 1 m: 0.66 x 1.0 <= 0.75, so no candidate points at it
    view, nav = setup(walls_x=4.0, boxes=((1.0, -0.4, 1.3, 0.4, 0.6),))
    cands = ray_candidates(ActionProposer().propose_exploration(nav, view, POSE))
    assert cands and all(c.r > 0.75 for c in cands)
    blocked = [c for c in cands if abs(math.atan2(0.4, 1.0)) > abs(c.theta)]
    assert blocked == []
    close_view, close_nav = setup(walls_x=1.0)
    assert ray_candidates(ActionProposer().propose_exploration(close_nav, close_view, POSE)) == []


def test_spacing_and_numbering_left_to_right():
    view, nav = setup(walls_x=3.0)
    prop = ActionProposer()
    cands = ray_candidates(prop.propose_exploration(nav, view, POSE))
    spacing = prop.min_spacing(nav)
    assert spacing == pytest.approx(0.9 * 79.0 / 360.0) and math.degrees(spacing) == pytest.approx(11.3, abs=0.1)
    assert len(cands) >= 5
    for a in cands:
        for b in cands:
            if a is not b:
                assert abs(a.theta - b.theta) >= spacing - 1e-9
    assert [c.number for c in cands] == list(range(1, len(cands) + 1))
    us = [c.u for c in cands]
    assert us == sorted(us)
    assert [c.theta for c in cands] == sorted((c.theta for c in cands), reverse=True)  # left = CCW


def test_unexplored_rays_are_preferred():
    view, nav = setup(walls_x=3.0)
    prop = ActionProposer()
    spacing = prop.min_spacing(nav)
    plain = ray_candidates(prop.propose_exploration(nav, view, POSE))
    cands = ray_candidates(prop.propose_exploration(nav, view, POSE, explored_left_of()))
    assert not any(c.explored for c in plain)
    left = [c for c in cands if c.explored]
    right = [c for c in cands if not c.explored]
    assert right and all(c.theta < 0.05 for c in right)
    assert all(c.theta > 0 for c in left)
    for e in left:
        for other in cands:
            if other is not e:
                assert abs(e.theta - other.theta) >= 2 * spacing - 1e-9
    assert len(left) < len([c for c in plain if c.theta > 0])
    assert len(right) >= len([c for c in plain if c.theta < 0])


def test_explored_probe_point_decides():
    view, nav = setup(walls_x=3.0)  # every candidate is 1.7 m long: probes at 1.36 m
    m = OccupancyMap.from_layout(np.zeros((200, 200), np.int8), (-5.0, -5.0))
    xs = -5.0 + (np.arange(200) + 0.5) * 0.05
    m.explored[:, (xs > 1.25) & (xs < 1.6)] = True  # a band ahead, 1.25..1.6 m
    cands = ray_candidates(ActionProposer().propose_exploration(nav, view, POSE, m))
    probes = np.array([0.8 * c.r * math.cos(c.theta) for c in cands])
    flags = np.array([c.explored for c in cands])
    assert np.all(flags[probes > 1.3]) and not np.any(flags[probes < 1.2])
    assert flags.any() and not flags.all()


def test_turn_around_after_the_cooldown():
    view, nav = setup(walls_x=3.0)
    prop = ActionProposer()
    for steps in (0, 1, 2):
        assert all(c.number != 0 for c in prop.propose_exploration(nav, view, POSE, None, steps))
    cands = prop.propose_exploration(nav, view, POSE, None, 3)
    assert cands[0].number == 0 and cands[0].is_turn_around and cands[0].theta == pytest.approx(math.pi)
    assert (cands[0].u, cands[0].v) == turn_around_pixel(SPEC.height, SPEC.width)
    assert [c.number for c in cands[1:]] == list(range(1, len(cands)))
    assert ActionProposer(ProposerConfig(turn_around_cooldown=5)).turn_around_available(4) is False


def test_goal_stage_is_unclipped_and_denser():
    view, nav = setup(walls_x=3.0)
    prop = ActionProposer()
    explore = ray_candidates(prop.propose_exploration(nav, view, POSE))
    goal = prop.propose_goal(nav, view, POSE)
    assert len(goal) > 1.5 * len(explore)
    for c in goal:
        assert c.r == c.free == pytest.approx(3.0 / math.cos(c.theta), abs=0.04)
        assert c.r > 1.7
    thetas = sorted(c.theta for c in goal)
    assert min(np.diff(thetas)) >= 0.1 - 1e-9
    assert max(np.diff(thetas)) < 0.1 + 2 * math.radians(118.5 / 59)  # sweep: no big holes
    assert [c.number for c in goal] == list(range(1, len(goal) + 1))
    assert [c.u for c in goal] == sorted(c.u for c in goal)
    # a near wall gives no exploration move but goal points on it
    near_view, near_nav = setup(walls_x=1.0)
    assert ray_candidates(prop.propose_exploration(near_nav, near_view, POSE)) == []
    near_goal = prop.propose_goal(near_nav, near_view)
    assert near_goal and all(c.r == pytest.approx(1.0 / math.cos(c.theta), abs=0.03) for c in near_goal)


def test_goal_marker_pixel_sees_the_wall_foot():
    yaw = math.radians(30)
    view, nav = setup(yaw, walls_x=2.5)
    pts = unproject(view)
    depth_at = {(int(u), int(v)): p for u, v, p in zip(pts.u, pts.v, pts.robot)}
    for c in ActionProposer().propose_goal(nav, view):
        p = depth_at[(int(round(c.u)), int(round(c.v)))]
        # the marker pixel's depth reading is the floor/wall corner at (r, theta)
        assert np.hypot(p[0], p[1]) == pytest.approx(c.r, abs=0.06)
        assert math.atan2(p[1], p[0]) == pytest.approx(c.theta, abs=0.02)
        assert p[2] < 0.25


def test_end_points_keep_off_the_image_edge():
    view, nav = setup(walls_x=3.0)
    prop = ActionProposer()
    margin = 0.05 * 240
    for c in ray_candidates(prop.propose_exploration(nav, view, POSE)) + prop.propose_goal(nav, view):
        assert margin <= c.u <= 319 - margin and margin <= c.v <= 239 - margin
    # with no margin the goal stage reaches further out to the sides
    wide = ActionProposer(ProposerConfig(edge_margin=0.0)).propose_goal(nav, view)
    assert max(abs(c.theta) for c in wide) > max(abs(c.theta) for c in prop.propose_goal(nav, view))


def test_view_mismatch_raises():
    view, nav = setup(walls_x=3.0)
    other = make_view(SPEC, 0.5)
    with pytest.raises(ValueError, match="not computed from this view"):
        ActionProposer().propose_exploration(nav, other, POSE)


@pytest.mark.parametrize("spec", [SPEC, CameraSpec(width=640, height=480)])
def test_markers_are_drawn_at_the_candidate_pixels(spec):
    view, nav = setup(spec=spec, walls_x=3.0)
    rgb = np.full((spec.height, spec.width, 3), (0, 90, 0), np.uint8)  # green background
    cands = ActionProposer().propose_exploration(nav, view, POSE, None, 3)
    out, markers = draw_markers(rgb, cands)
    assert np.all(rgb == (0, 90, 0)), "the input image is not modified"
    assert [m.number for m in markers] == [c.number for c in cands]
    assert all((m.u, m.v) == (c.u, c.v) for m, c in zip(markers, cands))
    r = marker_radius(spec.height, spec.width)
    base = np.array([(spec.width - 1) / 2, spec.height - 1])
    for c in cands:
        cu, cv = int(round(c.u)), int(round(c.v))
        # white fill beside the digit, red border on the rim, a dark digit at the centre
        assert tuple(out[cv + int(0.75 * r) - 1, cu]) == WHITE or tuple(out[cv - int(0.75 * r) + 1, cu]) == WHITE
        assert tuple(out[cv, cu + r]) == RED
        disc = out[cv - r // 2:cv + r // 2 + 1, cu - r // 2:cu + r // 2 + 1].reshape(-1, 3)
        assert np.any(np.all(disc < 60, axis=1))  # (anti-aliased) black digit
        if c.number >= 1:  # the line, beyond the circle and the turn-around marker
            mid = base + 0.5 * (np.array([c.u, c.v]) - base)
            assert tuple(out[int(round(mid[1])), int(round(mid[0]))]) == RED
    assert tuple(out[2, 2]) == (0, 90, 0)


def test_turn_around_marker_without_a_candidate():
    rgb = np.zeros((240, 320, 3), np.uint8)
    out, markers = draw_markers(rgb, [], turn_around=True)
    assert markers[0].number == 0
    u, v = turn_around_pixel(240, 320)
    r = marker_radius(240, 320)
    assert v + r < 239 and tuple(out[int(v), int(u) + r]) == RED
    none, nothing = draw_markers(rgb, [])
    assert nothing == () and np.all(none == 0)
    with pytest.raises(ValueError, match="uint8"):
        draw_markers(rgb.astype(float), [])


# -- mutation survivors: validation, ray geometry, the explored test, the turn-around -------
@pytest.mark.parametrize("field, bad, good", [("n_rays", 0, 1), ("min_length", -0.01, 0.0),
                                              ("max_length", 0.0, 0.5), ("explored_cross", 0, 1)])
def test_invalid_proposer_configs_are_rejected_one_field_at_a_time(field, bad, good):
    with pytest.raises(ValueError, match="ProposerConfig"):
        ActionProposer(ProposerConfig(**{field: bad}))
    assert getattr(ActionProposer(ProposerConfig(**{field: good})).config, field) == good


def test_rays_span_the_factor_times_the_fov_left_to_right():
    view, nav = setup(yaw_offset=0.4)
    theta = ActionProposer().ray_angles(nav)
    half = 0.5 * 1.5 * math.radians(SPEC.hfov_deg)
    assert theta[0] == pytest.approx(0.4 + half) and theta[-1] == pytest.approx(0.4 - half)
    assert np.all(np.diff(theta) < 0)


def test_the_turn_around_candidate_uses_the_marker_style():
    from wmnav_plan.policy.markers import MarkerStyle

    view, nav = setup(walls_x=4.0)
    style = MarkerStyle(radius_fraction=0.1)
    cands = ActionProposer(style=style).propose_exploration(nav, view, POSE, steps_since_turnaround=3)
    tu, tv = turn_around_pixel(SPEC.height, SPEC.width, style)
    assert cands[0] == Candidate(0, 0.0, math.pi, tu, tv, False, 0.0)
    assert tv != turn_around_pixel(SPEC.height, SPEC.width)[1]
    # by default no turn-around (steps_since_turnaround 0), whatever the cooldown above 0
    once = ActionProposer(ProposerConfig(turn_around_cooldown=1))
    assert all(c.number > 0 for c in once.propose_exploration(nav, view, POSE))


def test_lengths_equal_to_min_length_are_dropped_and_short_rays_never_offered():
    view, nav = setup(walls_x=4.0)  # (end points 1.1-1.2 m out are in the image)
    assert ray_candidates(ActionProposer(ProposerConfig(max_length=1.2)).propose_exploration(nav, view, POSE))
    for top in (1.2, 1.1):  # every length capped at min_length, or below it
        capped = ActionProposer(ProposerConfig(max_length=top, min_length=1.2))
        assert ray_candidates(capped.propose_exploration(nav, view, POSE)) == []
    view, nav = setup(walls_x=1.0)  # 0.66 x ~1 m: every ray too short
    assert ray_candidates(ActionProposer().propose_exploration(nav, view, POSE)) == []


def test_on_open_floor_selection_starts_from_the_leftmost_ray():
    """Equal lengths (all capped): rays are taken left to right, each at least min_spacing
    from the last; the first candidate is the leftmost ray whose end point is drawable."""
    view, nav = setup(walls_x=8.0)
    p = ActionProposer()
    cands = ray_candidates(p.propose_exploration(nav, view, POSE))
    theta = p.ray_angles(nav)
    free = nav.free_distance(theta)
    length = np.minimum(0.66 * free, 1.7)
    u, v = nav.polar_pixel(length, theta)
    ok = (length > 0.75) & nav.in_image(u, v, p._margin(nav))
    first = theta[np.flatnonzero(ok)[0]]
    assert cands[0].theta == pytest.approx(first)
    gaps = -np.diff([c.theta for c in cands])
    assert np.all(gaps >= p.min_spacing(nav) - 1e-9) and np.all(gaps < 2 * p.min_spacing(nav))


def test_goal_candidates_reach_a_wall_closer_than_a_metre_and_are_never_explored():
    view, nav = setup(walls_x=0.95)  # (about the nearest floor the camera sees)
    cands = ActionProposer().propose_goal(nav, view, POSE)
    assert cands and all(c.free == pytest.approx(0.95 / math.cos(c.theta), abs=0.03) for c in cands)
    assert any(c.free < 1.0 for c in cands) and not any(c.explored for c in cands)


def test_candidates_of_a_view_facing_backwards_wrap_to_plus_minus_pi():
    view, nav = setup(yaw_offset=math.pi, walls_x=None, boxes=((-4.3, -6.0, -4.0, 6.0, 2.0),))
    cands = ray_candidates(ActionProposer().propose_exploration(nav, view, POSE))
    assert len(cands) >= 4 and all(-math.pi <= c.theta < math.pi for c in cands)
    assert any(c.theta > 2.8 for c in cands) and any(c.theta < -2.8 for c in cands)
    for c in cands:  # the end points lie on the wall side of the robot
        x, _ = c.endpoint(POSE)
        assert x < -0.7


def probe_cell(occ: OccupancyMap, pose: Pose2D, length: float, theta: float) -> tuple[int, int]:
    a = pose.yaw + theta
    i, j = occ.cells(np.array([pose.x + 0.8 * length * math.cos(a)]), np.array([pose.y + 0.8 * length * math.sin(a)]))
    return int(i[0]), int(j[0])


@pytest.mark.parametrize("cells, explored", [
    ([(-1, 0), (-2, 0), (0, -1), (0, -2)], True),    # the negative arms only
    ([(1, 0), (2, 0), (0, 1)], True),                 # exactly explored_min on the positive arms
    ([(1, 0), (2, 0)], False),                        # too few
    ([(0, 0)], False),                                # the centre is no arm cell
    ([(3, 0), (-3, 0), (0, 3), (0, -3)], False),      # beyond the arm of 2
    ([(1, 0), (-1, 0), (0, 1), (0, -1)], True)])      # the inner cells
def test_the_explored_test_counts_the_cross_around_the_probe_point(cells, explored):
    occ = OccupancyMap.from_layout(np.zeros((120, 140), np.int8), (1.3, -2.7))
    pose = Pose2D(3.9, 0.2, 0.9)
    length, theta = np.array([1.5]), np.array([-0.4])
    i, j = probe_cell(occ, pose, 1.5, -0.4)
    for di, dj in cells:
        occ.explored[i + di, j + dj] = True
    got = ActionProposer()._explored(occ, pose, length, theta)
    assert got.tolist() == [explored]


def test_the_explored_test_does_not_wrap_around_the_maps_edges():
    occ = OccupancyMap.from_layout(np.zeros((40, 50), np.int8), (0.0, 0.0))
    occ.explored[-2:, :] = occ.explored[:, -2:] = True  # the far edges
    pose = Pose2D(0.5 * 0.05, 0.5 * 0.05, 0.0)         # in cell (0, 0)
    for theta in (0.0, math.pi / 2):
        i, j = probe_cell(occ, pose, 0.01, theta)
        assert (i, j) == (0, 0)
        assert ActionProposer()._explored(occ, pose, np.array([0.01]), np.array([theta])).tolist() == [False]
    far = Pose2D(49.5 * 0.05, 39.5 * 0.05, 0.0)        # in cell (39, 49): its cross is explored
    occ2 = OccupancyMap.from_layout(np.zeros((40, 50), np.int8), (0.0, 0.0))
    occ2.explored[:2, :] = occ2.explored[:, :2] = True  # the near edges
    assert ActionProposer()._explored(occ2, far, np.array([0.01]), np.array([0.0])).tolist() == [False]


def test_a_single_ray_is_tested_too():
    occ = OccupancyMap.from_layout(np.zeros((120, 140), np.int8), (1.3, -2.7))
    occ.explored[:] = True
    assert ActionProposer()._explored(occ, Pose2D(3.9, 0.2, 0.9), np.array([1.5]), np.array([-0.4])).tolist() == [True]


def test_end_points_keep_the_configured_margin_off_the_image_edge():
    view, nav = setup(walls_x=4.0)
    p = ActionProposer(ProposerConfig(edge_margin=0.3))
    m = 0.3 * min(SPEC.width, SPEC.height)
    cands = ray_candidates(p.propose_exploration(nav, view, POSE))
    assert cands and all(m <= c.u <= SPEC.width - 1 - m and m <= c.v <= SPEC.height - 1 - m for c in cands)
    wide = ray_candidates(ActionProposer().propose_exploration(nav, view, POSE))
    assert min(c.u for c in wide) < m


def test_the_longest_rays_are_taken_first():
    """A wall slanting away to the right: lengths grow left to right (below the cap); the
    greedy selection keeps the longest ray and spaces the others from it."""
    view, nav = setup(walls_x=None, boxes=tuple((1.4 + 0.1 * k, 0.9 - 0.15 * k, 1.5 + 0.1 * k, 1.05 - 0.15 * k, 2.0)
                                                for k in range(14)))
    p = ActionProposer()
    theta = p.ray_angles(nav)
    length = np.minimum(0.66 * nav.free_distance(theta), 1.7)
    u, v = nav.polar_pixel(length, theta)
    ok = (length > 0.75) & nav.in_image(u, v, p._margin(nav))
    assert len(set(np.round(length[ok], 2))) > 5  # lengths differ
    # the module doc's rule, written out: by decreasing length, keep a ray at least min_spacing
    # from every ray kept before it
    kept = []
    for k in sorted(np.flatnonzero(ok), key=lambda k: (-length[k], k)):
        if all(abs(theta[k] - theta[j]) >= p.min_spacing(nav) - 1e-9 for j in kept):
            kept.append(k)
    cands = ray_candidates(p.propose_exploration(nav, view, POSE))
    assert sorted(c.theta for c in cands) == pytest.approx(sorted(theta[kept]))


def test_the_explored_test_counts_cross_cells_on_the_maps_first_row_and_column():
    occ = OccupancyMap.from_layout(np.zeros((40, 50), np.int8), (0.0, 0.0))
    for i, j in ((0, 1), (0, 2), (1, 0), (2, 0)):
        occ.explored[i, j] = True
    pose = Pose2D(0.5 * 0.05, 0.5 * 0.05, 0.0)  # in cell (0, 0)
    assert ActionProposer()._explored(occ, pose, np.array([0.01]), np.array([0.0])).tolist() == [True]
    occ.explored[0, 1] = occ.explored[0, 2] = False  # (1, 0), (2, 0): column 0 only, 2 < 3
    occ.explored[0, 1] = True
    assert ActionProposer()._explored(occ, pose, np.array([0.01]), np.array([0.0])).tolist() == [True]
