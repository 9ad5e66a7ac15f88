"""The shared goal detector (policy.detect): the camera detector's goal pixels and location,
GoalVLM's box located by its depth, and the marker fallback near the box; from poses off the
origin (every location depends on the pose)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_navigability import cast

from wmnav_plan.perception.depth import unproject
from wmnav_plan.interfaces import CameraSpec, CameraView, Pose2D, SemanticLabel, VLMReply
from wmnav_plan.perception.navigability import compute_navigability
from wmnav_plan.policy.detect import (DetectorConfig, _box_pixels, box_point, goal_pixels, locate_in_view,
                                      semantic_views, sighting_blind_range, vlm_locate)
from wmnav_plan.policy.proposer import ActionProposer
from wmnav_plan.policy.records import StepRecord
from wmnav_plan.vlm.client import VLMClient
from wmnav_plan.vlm.prompts import BOX_SCALE

SPEC = CameraSpec(width=160, height=120)
BED, CHAIR, FLOOR = 3, 1, 2
LABELS = {CHAIR: SemanticLabel("object", "chair", "chair|1"), FLOOR: SemanticLabel("structure", "bed", "floor|0"),
          BED: SemanticLabel("object", "bed", "bed|1")}


def view_with(depth: np.ndarray, sem: np.ndarray | None = None, yaw: float = 0.0, spec: CameraSpec = SPEC) -> CameraView:
    return CameraView(np.zeros((spec.height, spec.width, 3), np.uint8), depth, yaw, spec,
                      semantic=sem, labels=dict(LABELS) if sem is not None else {})


def wall_view(d: float, patch=None, yaw: float = 0.0, spec: CameraSpec = SPEC) -> CameraView:
    """A wall `d` m ahead; `patch` (rows, cols) of it labelled as the bed, the rest as a
    chair (another object) and a structure labelled 'bed' (not an object)."""
    depth = cast(spec, yaw, walls_x=d) if abs(yaw) < 1e-9 else cast(spec, yaw, boxes=((-6, d, 6, d + 0.3, 3.0),))
    sem = np.full(depth.shape, CHAIR, np.int32)
    sem[:, : spec.width // 4] = FLOOR
    if patch is not None:
        sem[patch] = BED
    return view_with(depth, sem, yaw, spec)


# -- the camera detector ---------------------------------------------------------------------
def test_goal_pixels_are_objects_of_the_category_only():
    v = wall_view(2.0, (slice(10, 20), slice(60, 70)))
    mask = goal_pixels(v, "bed")
    assert mask.dtype == bool and mask.shape == v.depth.shape and mask.sum() == 100
    assert not goal_pixels(v, "toilet").any() and goal_pixels(v, "toilet").shape == v.depth.shape
    none = view_with(v.depth)
    assert goal_pixels(none, "bed").shape == v.depth.shape and not goal_pixels(none, "bed").any()


def test_the_camera_locates_the_goal_pixels_on_the_wall_from_a_turned_pose_off_the_origin():
    pose = Pose2D(-3.0, 4.0, 0.6)
    v = wall_view(2.0, (slice(20, 50), slice(90, 120)))  # right of the image centre
    xy = locate_in_view(v, pose, "bed")
    # the patch's points in the robot frame: 2 m ahead, to the right
    rx, ry = (xy[0] - pose.x) * math.cos(pose.yaw) + (xy[1] - pose.y) * math.sin(pose.yaw), \
        -(xy[0] - pose.x) * math.sin(pose.yaw) + (xy[1] - pose.y) * math.cos(pose.yaw)
    assert rx == pytest.approx(2.0, abs=0.02) and -0.9 < ry < -0.3
    cols = np.arange(90, 120) + 0.5
    expect_ry = -np.median((cols - SPEC.cx) / SPEC.fx) * 2.0
    assert ry == pytest.approx(expect_ry, abs=0.05)
    assert locate_in_view(v, pose, "bed", DetectorConfig(max_range=1.5)) is None
    assert semantic_views(_Pano([wall_view(2.0), v]), pose, "bed") == {1: pytest.approx(xy)}
    assert semantic_views(_Pano([v]), pose, "bed", DetectorConfig(max_range=1.5)) == {}


class _Pano:
    def __init__(self, views) -> None:
        self.views = tuple(views)


def test_min_pixels_scale_with_the_image_area_and_need_four_depth_returns():
    # 160 x 120 is a quarter of 320 x 240: 40 -> 10 pixels
    assert locate_in_view(wall_view(2.0, (slice(20, 22), slice(60, 65))), Pose2D(0, 0, 0), "bed") is not None
    assert locate_in_view(wall_view(2.0, (slice(20, 21), slice(60, 69))), Pose2D(0, 0, 0), "bed") is None
    small = CameraSpec(width=64, height=48)  # 40 x 0.04 = 1.6 -> at least 4 pixels
    assert locate_in_view(wall_view(2.0, (slice(10, 12), slice(30, 32)), spec=small), Pose2D(0, 0, 0), "bed")
    assert locate_in_view(wall_view(2.0, (slice(10, 11), slice(30, 33)), spec=small), Pose2D(0, 0, 0), "bed") is None
    # goal pixels without depth returns (beyond the depth limit) locate nothing
    far = wall_view(9.0, (slice(0, 30), slice(60, 100)))
    assert locate_in_view(far, Pose2D(0, 0, 0), "bed") is None


# -- GoalVLM's box ---------------------------------------------------------------------------
def to_box(u0: int, v0: int, u1: int, v1: int, spec: CameraSpec = SPEC) -> tuple[int, int, int, int]:
    """Pixel bounds (end-exclusive) as a box on the 0..BOX_SCALE grid (that maps back onto
    exactly those pixels)."""
    return (-(-u0 * BOX_SCALE // spec.width), -(-v0 * BOX_SCALE // spec.height),
            u1 * BOX_SCALE // spec.width, v1 * BOX_SCALE // spec.height)


def test_box_pixels_are_at_least_one_pixel_wide():
    v = wall_view(2.0)
    assert _box_pixels((500, 500, 500, 500), v, BOX_SCALE) == (80, 60, 81, 61)
    assert _box_pixels(to_box(10, 20, 30, 40), v, BOX_SCALE) == (10, 20, 30, 40)


def test_a_box_of_four_depth_returns_is_located():
    v = wall_view(2.0)
    box = to_box(80, 60, 82, 62)
    assert _box_pixels(box, v, BOX_SCALE) == (80, 60, 82, 62)
    fix = box_point(v, Pose2D(0, 0, 0), box, BOX_SCALE)
    assert fix is not None and not fix.far and fix.point[0] == pytest.approx(2.0, abs=0.02)
    assert box_point(v, Pose2D(0, 0, 0), to_box(80, 60, 83, 61), BOX_SCALE) is None  # three


@pytest.mark.parametrize("d", [1.2, 4.9])
def test_boxes_inside_the_depth_range_are_located_at_their_depth(d):
    v = wall_view(d)
    assert d < 2 or v.depth[0:20, 60:100].min() > 4.0  # (the z-depth there: within 1 m of the limit)
    fix = box_point(v, Pose2D(0, 0, 0), to_box(60, 0, 100, 20), BOX_SCALE)
    assert fix is not None and not fix.far and fix.point[0] == pytest.approx(d, abs=0.03)


def test_a_box_mostly_on_a_near_object_and_partly_beyond_the_limit_is_located_on_the_object():
    """The box's top-left 50 columns show an object 1.2 m away, its other 30 columns the open
    space above the floor beyond the depth limit: most of it has depth, so it is located."""
    depth = cast(SPEC, 0.0, walls_x=None, boxes=((1.2, -0.0, 1.5, 3.0, 2.0),))
    v = view_with(depth)
    assert (v.depth[0:20, 30:80] < 2.0).all() and (v.depth[0:20, 82:110] >= SPEC.max_depth - 1e-3).all()
    fix = box_point(v, Pose2D(0, 0, 0), to_box(30, 0, 110, 20), BOX_SCALE)
    assert fix is not None and not fix.far and fix.point[0] == pytest.approx(1.2, abs=0.05)


def test_a_far_box_keeps_the_bearing_of_its_centre_column():
    pose = Pose2D(1.0, -2.0, 0.3)
    level = CameraSpec(width=160, height=120, pitch_deg=0.0)  # a column is one bearing
    box = to_box(100, 0, 130, 20, level)  # right of centre, where depth reads the limit
    near = wall_view(3.0, spec=level)
    far = box_point(wall_view(9.0, spec=level), pose, box, BOX_SCALE)
    assert far.far and not box_point(near, pose, box, BOX_SCALE).far
    # the bearing of the middle of the box's points on a wall square to the view
    u0, v0, u1, v1 = _box_pixels(box, near, BOX_SCALE)
    assert (u0, u1) == (100, 130)
    pts = unproject(near, pose)
    inside = pts.hit & (pts.u >= u0) & (pts.u < u1) & (pts.v >= v0) & (pts.v < v1)
    mx, my = np.median(pts.world[inside, :2], axis=0)
    bearing = math.atan2(my - pose.y, mx - pose.x)
    assert math.atan2(far.point[1] - pose.y, far.point[0] - pose.x) == pytest.approx(bearing, abs=0.003)
    assert math.hypot(far.point[0] - pose.x, far.point[1] - pose.y) == pytest.approx(level.max_depth)
    assert bearing < pose.yaw - 0.1


def _ahead(point: tuple[float, float], pose: Pose2D) -> float:
    """How far ahead of the robot at `pose` a world point lies, metres."""
    return (point[0] - pose.x) * math.cos(pose.yaw) + (point[1] - pose.y) * math.sin(pose.yaw)


@pytest.mark.parametrize("pose", [Pose2D(-6.0, 4.0, 0.0), Pose2D(6.0, -4.0, math.pi / 2)])
def test_a_box_over_an_object_before_a_wall_is_located_at_the_objects_near_side(pose):
    """A sofa (0.8 m high) 1.0-1.8 m ahead and a wall at 2.5 m, the box drawn around the sofa
    (its top at the sofa's top) holds wall beside and behind it: the nearest quarter of the
    sofa's band is the sofa's front, wherever the robot is."""
    depth = cast(SPEC, 0.0, walls_x=2.5, boxes=((1.0, -0.8, 1.8, 0.8, 0.8),))
    v = view_with(depth)
    top = int(np.nonzero((depth[:, 50:110] < 2.0).any(axis=1))[0].min())
    fix = box_point(v, pose, to_box(50, top, 110, 120), BOX_SCALE)
    ahead = _ahead(fix.point, pose)
    side = -(fix.point[0] - pose.x) * math.sin(pose.yaw) + (fix.point[1] - pose.y) * math.cos(pose.yaw)
    assert 0.95 <= ahead < 1.3 and abs(side) < 0.3


# -- vlm_locate: the request, the record, the marker fallback near the box --------------------
class OneReply:
    name = "one"

    def __init__(self, reply) -> None:
        self.reply, self.requests = reply, []

    def complete(self, request):
        self.requests.append(request)
        return VLMReply(json.dumps(self.reply))


def floor_view() -> CameraView:
    depth = cast(SPEC, 0.0, walls_x=3.0)
    return view_with(depth, np.full(depth.shape, CHAIR, np.int32))


def locate(reply, view=None, pose=Pose2D(2.0, -1.0, 0.4)):
    view = view or floor_view()
    nav = compute_navigability(view)
    backend = OneReply(reply)
    rec = StepRecord(0)
    look = vlm_locate(VLMClient(backend), rec, ActionProposer(), view, nav, pose, "bed")
    return (look.point, look.chosen, look.candidates), rec, backend, view


def test_goalvlm_sees_the_view_with_its_labels_and_the_markers():
    (point, chosen, cands), rec, backend, view = locate({"action": 2, "reason": "bed"})
    (req,) = backend.requests
    img = req.images[0]
    assert img.semantic is view.semantic and img.labels == view.labels
    assert sorted(m.number for m in img.markers) == [c.number for c in cands]
    assert chosen.number == 2 and rec.choice == 2 and rec.goal_box is None
    assert rec.goal_located_by == "marker" and point == pytest.approx(chosen.endpoint(Pose2D(2.0, -1.0, 0.4)))


def test_not_there_records_nothing_located():
    (point, chosen, cands), rec, _, _ = locate({"action": 0, "reason": "no bed"})
    assert point is None and chosen is None and cands and rec.goal_located_by == "" and rec.choice == 0


def pixel_box(u: float, v: float, du: int = 0, dv: int = 0) -> list[int]:
    """A one-pixel box `du`, `dv` pixels from (u, v), on the 0..BOX_SCALE grid."""
    u0, v0 = int(u) + du, int(v) + dv
    return list(to_box(u0, v0, u0 + 1, v0 + 1))


@pytest.mark.parametrize("du, dv, near", [(0, 0, True), (12, 0, True), (-12, 0, True), (0, 12, True),
                                          (0, -12, True), (30, 0, False), (0, -40, False)])
def test_a_marker_locates_a_box_without_depth_only_near_it(du, dv, near):
    """A one-pixel box (too few depth returns, nothing beyond the limit) near the chosen
    marker: the marker's end point locates the goal when the box lies within 10 % of the
    image width (16 px) of it, else nothing is located though the goal was chosen."""
    (_, _, cands), _, _, _ = locate({"action": 0, "reason": "x"})
    m = cands[len(cands) // 2]
    box = pixel_box(m.u, m.v, du, dv)
    (point, chosen, _), rec, _, _ = locate({"action": m.number, "reason": "bed", "box": box})
    assert chosen.number == m.number and rec.goal_box == box
    assert (point is not None) is near and rec.goal_located_by == ("marker" if near else "")


def test_with_no_free_floor_goalvlm_is_asked_the_marker_free_look():
    """A bed 0.7 m ahead fills the view (the pitched camera sees no floor before it): no
    marker can be offered, so GoalVLM gets the goal_look prompt on the unmarked view; a 1
    with a box locates the bed by the box's depth, a 0 says "not there" but drops nothing
    (GoalLook.rejects: what hides the floor may hide the goal); markers on free floor and a 0
    do reject."""
    bed = wall_view(0.7, patch=(slice(0, 120), slice(40, 120)))
    pose = Pose2D(2.0, -1.0, 0.4)
    assert not ActionProposer().propose_goal(compute_navigability(bed), bed, pose)
    (point, chosen, cands), rec, backend, _ = locate({"action": 1, "reason": "a bed", "box": to_box(40, 0, 120, 120)},
                                                     bed, pose)
    (req,) = backend.requests
    assert req.task == "goal_action" and "no moves are marked" in req.prompt and req.images[0].markers == ()
    assert req.schema["properties"]["action"]["maximum"] == 1
    assert cands == [] and chosen is None and rec.goal_located_by == "box"
    assert math.hypot(point[0] - pose.x, point[1] - pose.y) == pytest.approx(0.7, abs=0.1)
    nav = compute_navigability(bed)
    for reply, present in (({"action": 1, "reason": "a bed", "box": to_box(40, 0, 120, 120)}, True),
                           ({"action": 0, "reason": "none"}, False), ({"action": 3, "reason": "?"}, False)):
        look = vlm_locate(VLMClient(OneReply(reply)), StepRecord(0), ActionProposer(), bed, nav, pose, "bed")
        assert look.present is present and not look.rejects
    floor = floor_view()
    look = vlm_locate(VLMClient(OneReply({"action": 0, "reason": "none"})), StepRecord(0), ActionProposer(), floor,
                      compute_navigability(floor), pose, "bed")
    assert look.candidates and not look.present and look.rejects


def test_the_blind_range_of_a_sighting_is_the_boxed_objects_only():
    rec = StepRecord(0)
    view = floor_view()
    rec.goal_located_by, rec.goal_low = "box", 1.4
    assert sighting_blind_range(rec, view) == pytest.approx(SPEC.out_of_view_below(1.4))
    assert SPEC.out_of_view_below(1.4) > 0
    rec.goal_located_by = "marker"
    assert sighting_blind_range(rec, view) == 0.0
    rec.goal_located_by, rec.goal_low = "box", None
    assert sighting_blind_range(rec, view) == 0.0


@pytest.mark.parametrize("pose", [Pose2D(0.0, 0.0, 0.0), Pose2D(3.0, -2.0, 2.0)])
def test_what_stands_in_front_of_the_boxed_goal_does_not_locate_it(pose):
    """A bin (0.4 m high, 0.8-1.1 m ahead) before a chair (0.9 m high, 2.0-2.4 m ahead; ProcTHOR
    h0013, where the bin's front was stopped at, 1.2 m short of the chair): the box drawn
    around the chair also holds the bin, lower in the image. The bin's range band does not
    reach the box's top, so the chair's band locates it, at its front; a bed seen along its
    length (one band from its foot on) is located at its foot (goal_band)."""
    depth = cast(SPEC, 0.0, walls_x=4.0, boxes=((0.8, -0.2, 1.1, 0.2, 0.4), (2.0, -0.3, 2.4, 0.3, 0.9)))
    v = view_with(depth)
    cols = slice(60, 100)
    top = int(np.nonzero(((depth[:, cols] > 1.9) & (depth[:, cols] < 2.6)).any(axis=1))[0].min())
    fix = box_point(v, pose, to_box(60, top, 100, 120), BOX_SCALE)
    ahead = _ahead(fix.point, pose)
    assert 1.95 <= ahead < 2.3
    # a dresser (0.86 m) before a plant (1.06 m, generated house 1407914241): nearly as tall
    # before the plant's right half, seen beside it (its left half) and above it
    dresser = cast(SPEC, 0.0, walls_x=4.0, boxes=((0.9, -0.4, 1.4, 0.0, 0.86), (1.75, -0.2, 2.15, 0.2, 1.06)))
    alone = cast(SPEC, 0.0, walls_x=4.0, boxes=((0.9, -0.4, 1.4, 0.0, 0.86),))
    rows, cols_ = np.nonzero(np.abs(dresser - alone) > 1e-6)  # the plant's pixels
    fix = box_point(view_with(dresser), pose, to_box(int(cols_.min()), int(rows.min()), int(cols_.max()) + 1,
                                                     int(rows.max()) + 1), BOX_SCALE)
    ahead = _ahead(fix.point, pose)
    assert 1.7 <= ahead < 2.0
    bed = cast(SPEC, 0.0, walls_x=4.0, boxes=((1.0, -0.5, 3.0, 0.5, 0.5),))
    top = int(np.nonzero((bed[:, cols] < 3.0).any(axis=1))[0].min())
    fix = box_point(view_with(bed), pose, to_box(60, top, 100, 120), BOX_SCALE)
    ahead = _ahead(fix.point, pose)
    assert 0.95 <= ahead < 1.4


def test_a_door_jamb_at_the_edge_of_the_box_does_not_locate_the_goal_behind_it():
    """A plant (0.94 m high, 0.85-1.25 m ahead) seen past a door jamb (0.55 m ahead, full
    height) at the box's left edge (generated house 3677149159, where the jamb was located and
    stopped at, outside the success region): the jamb's band reaches the box's top but holds
    few of its points, so the plant's band locates it."""
    depth = cast(SPEC, 0.0, walls_x=3.6, boxes=((0.5, 0.12, 0.6, 1.0, 3.0), (0.85, -0.2, 1.25, 0.2, 0.94)))
    v = view_with(depth)
    plant = (depth > 0.8) & (depth < 1.3)
    jamb = depth < 0.65
    rows, cols = np.nonzero(plant)
    u0 = int(np.nonzero(jamb[rows.min()])[0].max()) - 3  # a few jamb columns inside the box
    box = to_box(u0, int(rows.min()), int(cols.max()) + 1, 120)
    bu0, bv0, bu1, bv1 = _box_pixels(box, v, BOX_SCALE)
    share = jamb[bv0:bv1, bu0:bu1].mean()
    assert 0.02 < share < 0.2 and jamb[bv0, bu0:bu1].any()  # a sliver, up to the box's top
    fix = box_point(v, Pose2D(0.0, 0.0, 0.0), box, BOX_SCALE)
    assert 0.8 <= fix.point[0] < 1.05 and abs(fix.point[1]) < 0.25
