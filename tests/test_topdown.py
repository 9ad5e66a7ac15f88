"""Tests of the top-down house picture (sim/wmnav_sim/house/topdown.py)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union
from shapely.prepared import prep

from wmnav_sim.house.generator import GeneratorConfig, generate_house
from wmnav_sim.house.model import Door, House, HouseObject, Room, Wall
from wmnav_sim.house.topdown import (
    BACKGROUND, CATEGORY_COLORS, DOOR_COLOR, ROOM_COLORS, START_COLOR, WALL_COLOR, render_topdown, save_topdown,
    topdown_frame, world_to_pixel,
)


@pytest.fixture(scope="module")
def house() -> House:
    return generate_house(4, GeneratorConfig(n_rooms=8))


def _tiny() -> House:
    """One 4 x 3 m bedroom with a bed against the north wall and a door in the south wall."""
    room = Room("r", "bedroom", ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)))
    walls = (Wall("w0", "r", (0.0, 0.0), (4.0, 0.0), ((1.0, 2.0, 2.1),)), Wall("w1", "r", (4.0, 0.0), (4.0, 3.0)),
             Wall("w2", "r", (0.0, 3.0), (4.0, 3.0)), Wall("w3", "r", (0.0, 0.0), (0.0, 3.0)))
    bed = HouseObject("bed_0", "bed", (2.0, 1.95, 0.3), (1.6, 2.0, 0.6), 0.0, "r")
    return House("tiny", (room,), walls, (Door("d", ("r", None), (1.0, 0.0), (2.0, 0.0)),), (bed,), (3.3, 0.6, math.pi / 2))


def _rgb(img, frame, xy) -> tuple[int, int, int]:
    u, v = np.floor(frame.world_to_pixel(xy)).astype(int)
    return tuple(int(c) for c in img[v, u])


def test_frame_geometry_and_y_up():
    h = _tiny()
    fr = topdown_frame(h, resolution=0.1, margin=0.5)
    assert (fr.width, fr.height) == (50, 40)
    np.testing.assert_allclose(fr.world_to_pixel((0.0, 3.0)), (5.0, 5.0))
    np.testing.assert_allclose(fr.world_to_pixel([(4.0, 0.0), (2.0, 1.0)]), [(45.0, 35.0), (25.0, 25.0)])
    assert fr.world_to_pixel((1.0, 2.0))[1] < fr.world_to_pixel((1.0, 1.0))[1]  # +y is up
    np.testing.assert_allclose(fr.pixel_to_world(fr.world_to_pixel([(1.3, 2.7), (0.1, 0.2)])), [(1.3, 2.7), (0.1, 0.2)])
    np.testing.assert_allclose(world_to_pixel(h, (2.0, 1.0), resolution=0.1, margin=0.5), (25.0, 25.0))


def test_tiny_house_picture():
    h = _tiny()
    img = render_topdown(h, resolution=0.02, labels=False, legend=False)
    fr = topdown_frame(h, resolution=0.02)
    assert img.dtype == np.uint8 and img.shape == (fr.height, fr.width, 3)
    assert _rgb(img, fr, (2.0, 1.95)) == CATEGORY_COLORS["bed"]
    assert _rgb(img, fr, (1.0, 1.0)) == ROOM_COLORS["bedroom"]
    assert _rgb(img, fr, (3.0, 3.0)) == WALL_COLOR  # solid north wall
    assert _rgb(img, fr, (0.5, 0.0)) == WALL_COLOR  # south wall beside the door
    assert _rgb(img, fr, (1.5, 0.0)) == DOOR_COLOR  # the opening
    assert _rgb(img, fr, (-0.3, -0.3)) == BACKGROUND
    assert _rgb(img, fr, (3.3, 0.6 + 0.3)) == START_COLOR  # arrow along +y from the start


def test_an_episode_start_replaces_the_house_start():
    h = _tiny()
    fr = topdown_frame(h, resolution=0.02)
    img = render_topdown(h, resolution=0.02, labels=False, legend=False, start=(1.0, 1.0, 0.0))
    assert _rgb(img, fr, (1.0 + 0.3, 1.0)) == START_COLOR  # arrow along +x from the given start
    assert _rgb(img, fr, (3.3, 0.6 + 0.3)) != START_COLOR  # the house's own start is not drawn


def test_generated_house_colours(house):
    img = render_topdown(house, resolution=0.02, labels=False, legend=False)
    fr = topdown_frame(house, resolution=0.02)
    assert img.shape == (fr.height, fr.width, 3)
    for o in house.objects:
        covered_by_higher = any(q is not o and q.z_range[1] > o.z_range[1]
                                and Polygon(q.footprint()).contains(Point(o.center[:2])) for q in house.objects)
        if not covered_by_higher:
            assert _rgb(img, fr, o.center[:2]) == CATEGORY_COLORS[o.category], o.id
    # Floor away from furniture, walls and the start shows the room's colour.
    rng = np.random.default_rng(0)
    furniture = prep(unary_union([Polygon(o.footprint()).buffer(0.05) for o in house.objects]))
    checked = 0
    for r in house.rooms:
        poly = Polygon(r.polygon).buffer(-0.15)
        x0, y0, x1, y1 = poly.bounds
        hits = total = 0
        for x, y in rng.uniform((x0, y0), (x1, y1), size=(200, 2)):
            p = Point(x, y)
            if not poly.contains(p) or math.dist((x, y), house.start[:2]) < 0.7:
                continue
            if furniture.contains(p):
                continue
            total += 1
            hits += _rgb(img, fr, (x, y)) == ROOM_COLORS[r.type]
        assert hits == total, f"{r.id}: {hits}/{total}"
        checked += total
    assert checked > 500
    for d in house.doors:
        mid = ((d.p0[0] + d.p1[0]) / 2, (d.p0[1] + d.p1[1]) / 2)
        assert _rgb(img, fr, mid) == DOOR_COLOR


def test_labels_and_legend(house):
    plain = render_topdown(house, resolution=0.02, labels=False, legend=False)
    labelled = render_topdown(house, resolution=0.02, labels=True, legend=False)
    assert plain.shape == labelled.shape and np.any(plain != labelled)
    fr = topdown_frame(house, resolution=0.02)
    bed = house.objects_of("bed")[0]
    u, v = np.floor(fr.world_to_pixel(np.array(bed.footprint()))).astype(int).T
    patch = labelled[v.min() + 2:v.max() - 1, u.min() + 2:u.max() - 1].reshape(-1, 3)
    share = np.mean(np.all(patch == CATEGORY_COLORS["bed"], axis=1))
    assert share > 0.8  # mostly bed colour, with a label in it
    full = render_topdown(house, resolution=0.02)
    assert full.shape[1] > fr.width and full.shape[0] >= fr.height
    np.testing.assert_array_equal(full[: fr.height, : fr.width], labelled)  # legend beside the map


def test_overlays(house):
    fr = topdown_frame(house, resolution=0.02)
    r = house.rooms[0]
    cx = (min(p[0] for p in r.polygon) + max(p[0] for p in r.polygon)) / 2
    cy = (min(p[1] for p in r.polygon) + max(p[1] for p in r.polygon)) / 2
    path = np.array([(cx - 1.0, cy), (cx + 1.0, cy)])
    img = render_topdown(house, resolution=0.02, labels=False, legend=False,
                         paths=[(path, (255, 0, 255))], points=[((cx, cy + 0.5), (0, 255, 255), "goal")])
    assert _rgb(img, fr, (cx + 0.3, cy)) == (255, 0, 255)
    assert _rgb(img, fr, (cx, cy + 0.5)) == (0, 255, 255)


def test_save_topdown(tmp_path, house):
    p = tmp_path / "house.png"
    save_topdown(house, p, resolution=0.05)
    back = cv2.imread(str(p))
    assert back is not None
    np.testing.assert_array_equal(back[:, :, ::-1], render_topdown(house, resolution=0.05))
    with pytest.raises(OSError):
        save_topdown(house, tmp_path / "no_such_dir" / "x.png")
