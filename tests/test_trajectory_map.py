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
    CAPTION, FREE_RGB, OCCUPIED_RGB, PATH_RGB, ROBOT_RGB, UNKNOWN_RGB, TrajectoryMapConfig,
    render_trajectory_map, trajectory_map_image,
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
