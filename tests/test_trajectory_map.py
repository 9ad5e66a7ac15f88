"""The text-image memory's map: the renderer on a synthetic occupancy map and path, and the
offline VLM reading it back from the pixels (where the robot came from, and that direction's
lower score)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from wmnav_plan.interfaces import Pose2D, VLMImage, VLMRequest
from wmnav_plan.vocabulary import PANORAMA_ANGLES
from wmnav_plan.perception.occupancy import OccupancyMap
from wmnav_plan.policy.trajectory_map import (
    CAPTION, EXPLORED_RGB, FREE_RGB, OCCUPIED_RGB, PATH_RGB, ROBOT_RGB, UNKNOWN_RGB, TrajectoryMapConfig,
    render_trajectory_map, trajectory_map_image, world_to_pixel,
)
from wmnav_plan.vlm.offline import OfflineVLM
from wmnav_plan.vlm.offline_memory import MemoryMapConfig, adjust_direction, read_map
from wmnav_plan.vlm.prompts import render

from test_offline_vlm import image, kitchen, mosaic, open_far

RES = 0.05
ANGLES = list(PANORAMA_ANGLES)


def house() -> OccupancyMap:
    """A 20 x 20 m map (origin 0, 0): a free 16 x 16 m room with walls, unknown outside, and
    a 1 m wide wall stub at x 14..15, y 9..11."""
    st = np.full((400, 400), -1, np.int8)
    st[40:360, 40:360] = 0
    st[40:42, 40:360] = st[358:360, 40:360] = 1
    st[40:360, 40:42] = st[40:360, 358:360] = 1
    st[180:220, 280:300] = 1
    return OccupancyMap.from_layout(st, (0.0, 0.0))


def came_along(pose: Pose2D, rel_deg: float, length: float = 3.5) -> np.ndarray:
    """A straight path that ends at `pose` and starts `length` m away in the direction
    `rel_deg` CCW from the robot's heading (so the robot came from that direction)."""
    a = pose.yaw + math.radians(rel_deg)
    s = np.linspace(length, 0.0, 15)
    return np.stack([pose.x + s * math.cos(a), pose.y + s * math.sin(a)], axis=1)


def pixel(img: np.ndarray, u: float, v: float) -> tuple[int, ...]:
    return tuple(int(c) for c in img[int(round(v)), int(round(u))])


def test_map_is_robot_centred_heading_up():
    cfg = TrajectoryMapConfig()
    pose = Pose2D(10.0, 10.0, math.radians(90))  # facing world +y
    img = render_trajectory_map(house(), pose, [], (), cfg)
    n, c, ppm = cfg.size_px, (cfg.size_px - 1) / 2, cfg.size_px / cfg.span_m
    assert img.shape == (n, n, 3) and img.dtype == np.uint8
    assert pixel(img, c, c) == ROBOT_RGB
    blue = np.all(img == ROBOT_RGB, axis=-1)
    blue[int(c) + 40:] = blue[:int(c) - 40] = False  # the arrow, not the legend's swatch
    vv, uu = np.nonzero(blue)
    assert vv.min() < c - 0.55 * 0.9 * ppm and vv.max() < c + 0.4 * 0.9 * ppm  # tip up
    assert abs(uu.mean() - c) < 1.5
    # facing +y: the wall stub at world x 14..15 (4-5 m to the robot's right) is on the right
    assert pixel(img, c + 4.5 * ppm, c - 0.7 * ppm) == OCCUPIED_RGB
    assert pixel(img, c - 4.5 * ppm, c - 1.0 * ppm) == FREE_RGB
    # the room's wall at y = 18 m is 8 m ahead: off the picture; 2.1 m left of x = 2 is unknown
    pose2 = Pose2D(3.0, 10.0, math.radians(90))
    img2 = render_trajectory_map(house(), pose2, [], (), cfg)
    assert pixel(img2, c - 2.5 * ppm, c - 1.0 * ppm) == UNKNOWN_RGB
    assert pixel(img2, c - 0.5 * ppm, c - 2.0 * ppm) == FREE_RGB


def test_path_and_direction_labels_are_drawn_where_they_belong():
    cfg = TrajectoryMapConfig()
    pose = Pose2D(8.0, 9.0, math.radians(-40))
    path = came_along(pose, 210.0)
    steps = [(1, *path[0]), (2, *path[7])]
    img = render_trajectory_map(house(), pose, path, steps, cfg)
    n, c, ppm = cfg.size_px, (cfg.size_px - 1) / 2, cfg.size_px / cfg.span_m
    # the path runs from the robot towards 210 degrees (behind, to the right: +u, +v)
    for d in (1.0, 2.0, 3.0):
        a = math.radians(210.0)
        u, v = c - d * ppm * math.sin(a), c - d * ppm * math.cos(a)
        assert pixel(img, u, v) == PATH_RGB, d
        assert u > c and v > c
    # and nowhere towards 30 (the opposite way)
    a = math.radians(30.0)
    assert all(pixel(img, c - d * ppm * math.sin(a), c - d * ppm * math.cos(a)) != PATH_RGB for d in (1, 2, 3))
    # the start dot at the path's far end, with its text below it
    a, d = math.radians(210.0), 3.5
    su, sv = c - d * ppm * math.sin(a), c - d * ppm * math.cos(a)
    assert pixel(img, su, sv) == PATH_RGB
    below = img[int(sv) + cfg.dot_radius_px + 2:int(sv) + cfg.dot_radius_px + 16, int(su) - 15:int(su) + 16]
    assert np.any(np.all(below < 80, axis=-1))
    # each direction's label: a white box with black text at label_radius_frac from the robot
    for angle in ANGLES:
        a = math.radians(angle)
        r = cfg.label_radius_frac * n
        u, v = c - r * math.sin(a), c - r * math.cos(a)
        box = img[int(v) - 6:int(v) + 7, int(u) - 9:int(u) + 10]
        assert np.mean(np.all(box == (255, 255, 255), axis=-1)) > 0.3, angle
        assert np.any(np.all(box < 60, axis=-1)), angle
    # 90 is on the left, 270 on the right, 30 and 330 ahead
    assert CAPTION == trajectory_map_image(house(), pose, path, steps, cfg).caption
    im = trajectory_map_image(house(), pose, path, steps, cfg)
    assert im.semantic is None and im.labels == {} and np.array_equal(im.rgb, img)


@pytest.mark.parametrize("came_from", ANGLES)
@pytest.mark.parametrize("yaw_deg", [0.0, 137.0])
def test_reading_recovers_where_the_robot_came_from(came_from, yaw_deg):
    pose = Pose2D(10.0, 10.0, math.radians(yaw_deg))
    path = came_along(pose, came_from)
    img = render_trajectory_map(house(), pose, path, [(1, *path[0]), (2, *path[7])])
    r = read_map(img, ANGLES, 12.0)
    assert r is not None
    c = (img.shape[1] - 1) / 2
    assert math.hypot(r.robot_uv[0] - c, r.robot_uv[1] - c) < 2.0
    assert abs(((r.heading_deg - 90.0) + 180) % 360 - 180) < 8.0  # the arrow points up
    assert r.path_rgb is not None and np.abs(np.subtract(r.path_rgb, PATH_RGB)).max() < 40
    assert r.came_from == came_from
    assert r.sectors[came_from].path_share > 0.8
    opposite = (came_from + 180) % 360
    assert r.sectors[opposite].path_share == 0.0


def test_reading_without_a_path_and_of_other_pictures():
    pose = Pose2D(10.0, 10.0, 0.3)
    r = read_map(render_trajectory_map(house(), pose, [], ()), ANGLES, 12.0)
    assert r is not None and r.came_from is None and r.path_px == 0
    assert all(s.path_share == 0 for s in r.sectors.values())
    rng = np.random.default_rng(0)
    assert read_map(rng.integers(0, 256, (240, 320, 3), dtype=np.uint8), ANGLES, 12.0) is None
    grey = np.full((240, 320, 3), 200, np.uint8)
    assert read_map(grey, ANGLES, 12.0) is None  # no robot arrow
    s, text = adjust_direction(6, "A hallway.", r.sectors[30])
    assert (s, text) == (6, "A hallway.")


def test_adjust_keeps_goal_and_blocked_scores():
    from wmnav_plan.vlm.offline_memory import SectorReading

    back = SectorReading(210, 1.0, 0.0, 0.0)
    assert adjust_direction(10, "A bed.", back)[0] == 10
    assert adjust_direction(0, "A wall.", back)[0] == 0
    s, text = adjust_direction(7, "A hallway.", back, MemoryMapConfig(path_penalty=4.0))
    assert s == 3 and "came from this way" in text
    assert adjust_direction(2, "x", back)[0] == 1  # never below 1
    seen = SectorReading(90, 0.0, 1.0, 0.0)
    cfg = MemoryMapConfig(seen_penalty=2.0)
    assert adjust_direction(5, "A room.", seen, cfg, least_seen=1.0) == (5, "A room.")  # all alike seen
    s, text = adjust_direction(5, "A room.", seen, cfg, least_seen=0.0)
    assert s == 3 and "already seen up close" in text


def _predict(vlm: OfflineVLM, images: list[VLMImage], goal: str = "sofa") -> dict:
    prompt = render("predict_text_image", goal=goal, history="Step 1: went towards 30 degrees.", map_span="12")
    return json.loads(vlm.complete(VLMRequest("predict", prompt, images)).text)


@pytest.mark.parametrize("came_from", [150, 270])
def test_offline_predict_scores_the_way_back_lower(came_from):
    tiles = [open_far(kitchen())] * 6  # six alike views (a kitchen that goes on): only the map tells them apart
    mos = image(mosaic(tiles))
    vlm = OfflineVLM()
    base = {d["angle"]: d for d in _predict(vlm, [mos])["directions"]}
    assert len({d["score"] for d in base.values()}) == 1 and base[came_from]["score"] > 1
    pose = Pose2D(10.0, 10.0, 1.0)
    path = came_along(pose, came_from)
    map_img = trajectory_map_image(house(), pose, path, [(1, *path[0])])
    after = {d["angle"]: d for d in _predict(vlm, [mos, map_img])["directions"]}
    assert after[came_from]["score"] < base[came_from]["score"]
    assert "came from this way" in after[came_from]["explanation"]
    for a in ANGLES:
        if a != came_from:
            assert after[a] == base[a]
    # a map without a path changes nothing; a second camera view (with semantics) is no map
    empty = trajectory_map_image(house(), pose, [], ())
    assert _predict(vlm, [mos, empty]) == _predict(vlm, [mos])
    assert _predict(vlm, [mos, image(kitchen())]) == _predict(vlm, [mos])


# -- the picture's parts, one by one -----------------------------------------------------------
def _is(img: np.ndarray, rgb) -> np.ndarray:
    return np.all(img == np.array(rgb, np.uint8), axis=-1)


def _dark(img: np.ndarray) -> np.ndarray:
    return np.all(img < 80, axis=-1)


def ppm_of(cfg: TrajectoryMapConfig) -> float:
    return 1.0 / cfg.metres_per_px


def test_the_config_refuses_tiny_pictures_and_empty_spans():
    for bad in (dict(size_px=63), dict(span_m=0.0), dict(span_m=-1.0)):
        with pytest.raises(ValueError, match="size_px >= 64 and span_m > 0"):
            TrajectoryMapConfig(**bad)
    assert TrajectoryMapConfig(size_px=64, span_m=0.5).metres_per_px == pytest.approx(0.5 / 64)


def test_the_map_is_placed_to_the_cell_off_the_origin_and_turned():
    """A map whose origin is not (0, 0), a turned robot: the free/occupied edge of a wall at
    world x = 7.0 (cells from 7.0 on) shows where world_to_pixel puts it, to a pixel; the
    explored floor is pale green; off the map is unknown."""
    st = np.zeros((200, 200), np.int8)  # 5 cm cells from (-3, -4): x -3..7, y -4..6
    st[:, 180:] = 1  # x >= 6.0
    st[:, :20] = -1  # x < -2.0 unknown
    st[180:, 20:180] = 1  # y >= 5.0
    occ = OccupancyMap.from_layout(st, (-3.0, -4.0))
    occ.explored[100:120, 100:120] = True  # x 2.0-3.0, y 1.0-2.0
    pose = Pose2D(4.5, 1.0, 0.7)
    cfg = TrajectoryMapConfig(legend=False)
    img = render_trajectory_map(occ, pose, [], (), cfg)
    fwd = np.array([math.cos(pose.yaw), math.sin(pose.yaw)])
    for y in (0.0, 1.0, 2.0):
        for x, rgb in ((5.97, FREE_RGB), (6.03, OCCUPIED_RGB), (-1.97, FREE_RGB), (-2.03, UNKNOWN_RGB)):
            if abs(np.dot([x - pose.x, y - pose.y], fwd)) < 1.5:  # away from the rays and labels
                (u, v), = world_to_pixel(np.array([[x, y]]), pose, cfg)
                assert pixel(img, u, v) == rgb, (x, y)
    for x in (3.0, 4.0):
        for y, rgb in ((4.97, FREE_RGB), (5.03, OCCUPIED_RGB)):
            (u, v), = world_to_pixel(np.array([[x, y]]), pose, cfg)
            assert pixel(img, u, v) == rgb, (x, y)
    (u, v), = world_to_pixel(np.array([[2.5, 1.5]]), pose, cfg)
    assert pixel(img, u, v) == EXPLORED_RGB
    far = render_trajectory_map(occ, Pose2D(12.0, 8.0, 0.7), [], (), cfg)
    assert pixel(far, cfg.size_px - 20, 20) == UNKNOWN_RGB  # nothing of the map up there: unknown


def test_the_robot_arrow_has_its_centroid_at_the_centre():
    cfg = TrajectoryMapConfig()
    img = render_trajectory_map(house(), Pose2D(10.0, 10.0, 0.0), [], (), cfg)
    c = (cfg.size_px - 1) / 2
    blue = _is(img, ROBOT_RGB)
    blue[int(c) + 40:] = blue[:int(c) - 40] = False
    vv, uu = np.nonzero(blue)
    assert abs(uu.mean() - c) < 0.5 and abs(vv.mean() - c) < 0.8


def test_each_direction_label_says_its_own_angle():
    """The labels' white boxes: a two-digit angle's box is narrower than a three-digit one's,
    so 90 (left) is narrower than 270 (right), 30 (ahead left) than 330 (ahead right)."""
    cfg = TrajectoryMapConfig()
    img = render_trajectory_map(house(), Pose2D(10.0, 10.0, 0.0), [], (), cfg)
    n, c = cfg.size_px, (cfg.size_px - 1) / 2
    r = cfg.label_radius_frac * n

    def box_width(angle):
        a = math.radians(angle)
        u, v = c - r * math.sin(a), c - r * math.cos(a)
        row = _is(img, (255, 255, 255))[int(round(v)), int(u) - 30:int(u) + 31]
        return int(row.sum())

    assert box_width(90) < box_width(270) and box_width(30) < box_width(330)  # not mirrored left-right
    assert box_width(30) < box_width(150) and box_width(90) < box_width(210)  # nor front-back


def test_the_dashed_rays_run_from_ray_inner_m_along_each_direction():
    cfg = TrajectoryMapConfig(legend=False)
    img = render_trajectory_map(OccupancyMap(), Pose2D(0.0, 0.0, 0.0), [], (), cfg)  # all unknown
    n, c, m = cfg.size_px, (cfg.size_px - 1) / 2, cfg.metres_per_px
    r_in, r_out = cfg.ray_inner_m / m, cfg.label_radius_frac * n - 10
    lum = img[..., 0].astype(int)

    def ink(angle, rr):  # the darkest of the 2 x 2 pixels around the point: RAY_RGB, not unknown
        a = math.radians(angle)
        v, u = int(math.floor(c - rr * math.cos(a))), int(math.floor(c - rr * math.sin(a)))
        return lum[v:v + 2, u:u + 2].min() <= 120

    for angle in list(ANGLES) + [0, 60, 120, 180, 240, 300]:
        along = [ink(angle, rr) for rr in np.arange(r_in + 1, r_out - 1, 1.0)]
        if angle in ANGLES:
            assert np.mean(along) > 0.5, angle  # drawn (dashed: below)
        else:
            assert not any(along[10:]), angle  # nothing between the directions (past the arrow's tip)
        if angle in ANGLES:
            before = [ink(angle, rr) for rr in np.arange(0.7 * cfg.arrow_length_m / m, r_in - 2, 1.0)]
            assert not any(before), angle  # nothing between the arrow and ray_inner_m
    for angle in ANGLES:
        assert any(ink(angle, rr) for rr in (r_in, r_in + 1, r_in + 2)), angle  # the first dash at ray_inner_m
        past = [ink(angle, rr) for rr in np.arange(cfg.label_radius_frac * n + 16, cfg.label_radius_frac * n + 30)]
        assert not any(past), angle  # nothing beyond the label
    # the dashes of the ray straight to the right (270): 3 px drawn, 3 px not, every 6 px
    row = lum[int(round(c)), int(round(c + r_in)) + 2:int(c + r_out) - 2]
    gaps = np.flatnonzero(np.diff((row > 120).astype(int)) == 1)
    assert len(gaps) > 10 and set(np.diff(gaps)) <= {5, 6, 7} and np.mean(np.diff(gaps)) == pytest.approx(6.0, abs=0.2)


def test_a_path_of_two_points_is_drawn_open_and_a_pose_column_is_ignored():
    cfg = TrajectoryMapConfig(legend=False)
    pose = Pose2D(10.0, 10.0, 0.0)
    c, ppm = (cfg.size_px - 1) / 2, 1 / cfg.metres_per_px
    two = render_trajectory_map(house(), pose, [(7.0, 10.0), (10.0, 10.0)], (), cfg)
    assert pixel(two, c, c + 2.0 * ppm) == PATH_RGB  # 2 m behind the robot
    # an L: from (7, 13) to (7, 10) to the robot; open, so no chord from its end back to its start
    path = np.array([(7.0, 13.0, 0.3), (7.0, 10.0, 0.1), (10.0, 10.0, 0.0)])  # (x, y, yaw) rows
    img = render_trajectory_map(house(), pose, path, (), cfg)
    assert np.array_equal(img, render_trajectory_map(house(), pose, path[:, :2], (), cfg))
    assert pixel(img, c - 1.5 * ppm, c + 3.0 * ppm) == PATH_RGB  # on the leg x = 7 (3 m behind, 1.5 m left)
    (u, v), = world_to_pixel(np.array([[8.5, 11.5]]), pose, cfg)  # the chord's middle
    assert pixel(img, u, v) != PATH_RGB


def test_the_latest_steps_are_numbered_beside_their_dots_and_the_first_says_start():
    import cv2

    cfg = TrajectoryMapConfig(legend=False, numbered_steps=3)
    pose = Pose2D(10.0, 10.0, 0.0)
    # eight steps 0.7 m apart on a line 2.5 m to the robot's left (world +y), 3 m behind to 1.9 m ahead
    steps = [(k, 7.0 + 0.7 * k, 12.5) for k in range(8)]
    img = render_trajectory_map(house(), pose, [], steps, cfg)
    r = cfg.dot_radius_px
    for k, x, y in steps:
        (u, v), = world_to_pixel(np.array([[x, y]]), pose, cfg)
        assert pixel(img, u, v) == PATH_RGB
        right_above = bool(_dark(img[int(v) - r - 12:int(v) - r + 4, int(u) + r:int(u) + r + 14]).any())
        assert right_above is (k >= 5), k  # steps 5, 6, 7 numbered, 1 to 4 plain, 0 is "start"
        orange = np.argwhere(_is(img[int(v) - 3 * r:int(v) + 3 * r, int(u) - 3 * r:int(u) + 3 * r], PATH_RGB))
        assert np.abs(orange - 3 * r).max() <= r + 1  # a dot of dot_radius_px
        if k == 0:
            win = img[int(v) + r:int(v) + r + 20, int(u) - 25:int(u) + 26]
            dark = np.argwhere(_dark(win))
            assert len(dark) > 20  # "start", below the dot, written on the map (no white box):
            width = dark[:, 1].max() - dark[:, 1].min() + 1
            assert width == pytest.approx(cv2.getTextSize("start", cv2.FONT_HERSHEY_SIMPLEX, 0.8 * cfg.font_scale, 1)[0][0], abs=3)
            rows = slice(dark[:, 0].min(), dark[:, 0].max() + 1)
            cols = slice(dark[:, 1].min(), dark[:, 1].max() + 1)
            assert _is(win[rows, cols], FREE_RGB).any()  # the floor shows between the letters
            assert not right_above
    # a different set of numbers: the number drawn is the step's own, outlined on the map
    other = render_trajectory_map(house(), pose, [], [(k + 10 * (k == 7), x, y) for k, x, y in steps], cfg)
    (u, v), = world_to_pixel(np.array([[steps[7][1], 12.5]]), pose, cfg)
    box = (slice(int(v) - r - 12, int(v) - r + 4), slice(int(u) + r, int(u) + r + 30))
    assert _dark(other[box]).sum() > _dark(img[box]).sum()  # "17" has more ink than "7"
    assert _is(img[box], FREE_RGB).any()


def test_the_legend_names_every_colour_left_to_right_with_a_one_metre_scale():
    cfg = TrajectoryMapConfig()
    pose = Pose2D(10.0, 10.0, 0.0)
    img = render_trajectory_map(house(), pose, [], (), cfg)
    plain = render_trajectory_map(house(), pose, [], (), TrajectoryMapConfig(legend=False))
    n = cfg.size_px
    changed = np.flatnonzero(np.any(img != plain, axis=(1, 2)))
    band = img[changed.min():]
    assert changed.max() == n - 1 and 12 < n - changed.min() < 40  # a band along the bottom edge
    assert np.mean(_is(band, (255, 255, 255))) > 0.6
    row = band[len(band) // 2]
    starts = []
    for rgb in (PATH_RGB, ROBOT_RGB, FREE_RGB, EXPLORED_RGB, OCCUPIED_RGB, UNKNOWN_RGB):
        cols = np.flatnonzero(_is(row[None], rgb)[0])
        assert 6 <= len(cols) <= 10, rgb  # a swatch about 8 px wide
        starts.append(cols[0])
        sw = _is(band, rgb)[:, cols[0]:cols[-1] + 1]
        assert 6 <= sw.any(axis=1).sum() <= 9, rgb  # and about 7 px high, in a black frame:
        framed = band[:, cols[0] - 1]
        assert _dark(framed[None])[0].sum() >= 8, rgb
    assert starts == sorted(starts) and min(np.diff(starts)) > 25  # in order, each with its word
    import cv2

    words = ("path", "robot", "free", "seen up close", "obstacle", "unknown")
    for word, s0, s1 in zip(words, starts, starts[1:] + [n - 6 - int(ppm_of(cfg)) - 4]):
        ink = np.flatnonzero(_dark(band[:, s0 + 11:s1 - 1]).any(axis=0))
        tw = cv2.getTextSize(word, cv2.FONT_HERSHEY_SIMPLEX, 0.8 * cfg.font_scale, 1)[0][0]
        assert ink[-1] - ink[0] + 1 == pytest.approx(tw, abs=3), word  # the word, by its width
    # the scale: a black line 1 m long ending 6 px from the right edge, "1 m" above it
    ppm = 1 / cfg.metres_per_px
    right = n - 6 - int(ppm) - 8  # the scale's region: right of the last word
    runs = [np.flatnonzero(_is(r[None], (0, 0, 0))[0][right:]) + right for r in band]
    line = max(runs, key=len)
    assert len(line) == pytest.approx(ppm, abs=3) and n - 6 <= line[-1] <= n - 5
    assert np.all(np.diff(line) == 1)  # one unbroken line
    above = band[:len(band) // 2 - 2, int(n - 6 - ppm):n - 6]
    assert np.sum(np.all(above < 200, axis=-1)) > 5  # the small "1 m" above the line


def test_the_image_carries_no_markers_and_its_config():
    im = trajectory_map_image(house(), Pose2D(10.0, 10.0, 0.0), [], (), TrajectoryMapConfig(size_px=128))
    assert im.rgb.shape == (128, 128, 3) and im.markers == () and im.caption == CAPTION
