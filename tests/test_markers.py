"""Where the action markers go (policy.markers): the turn-around marker's place, which markers
an image carries, and that a marker style is honoured everywhere (tests/test_proposer.py has
the markers drawn at the proposer's candidate pixels)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from wmnav_plan.policy.markers import MarkerStyle, draw_markers, marker_radius, marker_thickness, place_markers, turn_around_pixel
from wmnav_plan.viz.markers import RED, WHITE

BIG = MarkerStyle(radius_fraction=0.1, line_fraction=0.4, text_fraction=0.6)


@dataclass
class Cand:
    number: int
    u: float
    v: float


def painted(img: np.ndarray) -> np.ndarray:
    return img.any(axis=2)


@pytest.mark.parametrize("h, w", [(240, 320), (121, 161), (480, 640)])
@pytest.mark.parametrize("style", [None, BIG])
def test_the_turn_around_marker_sits_at_the_bottom_centre_just_inside(h, w, style):
    u, v = turn_around_pixel(h, w, style)
    r = marker_radius(h, w, style)
    t = marker_thickness(r, style)
    assert u == (w - 1) / 2.0  # the middle column, as the lines' start (viz.markers)
    assert v == h - 1 - r - t  # the circle with its border ends inside the last row
    img, markers = draw_markers(np.zeros((h, w, 3), np.uint8), [], turn_around=True, style=style)
    rows = np.flatnonzero(painted(img).any(axis=1))
    cols = np.flatnonzero(painted(img).any(axis=0))
    assert rows[-1] >= h - 1 - t  # down at the edge ...
    assert abs((v - rows[0]) - (rows[-1] - v)) <= 1  # ... and not clipped by it
    assert abs((cols[0] + cols[-1]) - (w - 1)) <= 1  # centred
    assert markers[0].number == 0 and (markers[0].u, markers[0].v) == (u, v)


def test_a_style_changes_the_turn_around_pixel():
    assert turn_around_pixel(240, 320, BIG)[1] < turn_around_pixel(240, 320)[1]  # a bigger circle sits higher


def test_thickness_is_at_least_one_pixel():
    assert marker_thickness(2) == 1 and marker_thickness(2, MarkerStyle(line_fraction=0.01)) == 1
    assert marker_thickness(20) == round(0.18 * 20)


def test_only_the_markers_asked_for_are_placed():
    cands = [Cand(2, 100.0, 60.0), Cand(1, 50.0, 60.0)]
    plain = place_markers(240, 320, cands)
    assert [m.number for m in plain] == [1, 2]  # no "0" unless asked, numbered in order
    asked = place_markers(240, 320, cands, turn_around=True)
    assert [m.number for m in asked] == [0, 1, 2] and (asked[0].u, asked[0].v) == turn_around_pixel(240, 320)


def test_the_proposers_turn_around_candidate_keeps_its_pixel_when_it_has_one():
    own = place_markers(240, 320, [Cand(1, 50.0, 60.0), Cand(0, 10.0, 20.0)])
    assert [(m.number, m.u, m.v) for m in own] == [(0, 10.0, 20.0), (1, 50.0, 60.0)]
    nan = place_markers(240, 320, [Cand(0, math.nan, math.nan)], style=BIG)
    assert (nan[0].u, nan[0].v) == turn_around_pixel(240, 320, BIG)


def test_a_numbered_marker_without_a_pixel_is_an_error():
    with pytest.raises(ValueError, match="marker 2 has no pixel"):
        place_markers(240, 320, [Cand(1, 5.0, 5.0), Cand(2, math.inf, 5.0)])


@pytest.mark.parametrize("bad", [np.zeros((120, 160), np.uint8), np.zeros((120, 160, 4), np.uint8),
                                 np.zeros((120, 160, 3), np.float32)])
def test_only_rgb_bytes_are_drawn_on(bad):
    with pytest.raises(ValueError, match="uint8"):
        draw_markers(bad, [Cand(1, 50.0, 50.0)])


def test_a_marker_style_sets_the_drawn_sizes():
    """A bigger radius gives bigger white discs; at the same radius, a bigger line fraction
    more red and a smaller text fraction a smaller (black) number; the turn-around marker
    moves with the style."""
    black = np.zeros((240, 320, 3), np.uint8)
    cands = [Cand(3, 160.0, 80.0)]
    same_r = MarkerStyle(radius_fraction=BIG.radius_fraction)
    d_img, d_mk = draw_markers(black, cands, turn_around=True)
    s_img, _ = draw_markers(black, cands, turn_around=True, style=same_r)
    b_img, b_mk = draw_markers(black, cands, turn_around=True, style=BIG)
    assert (b_mk[0].u, b_mk[0].v) == turn_around_pixel(240, 320, BIG) != (d_mk[0].u, d_mk[0].v)

    def counts(img, rgb):
        return int(np.all(img == np.array(rgb, np.uint8), axis=2).sum())

    r = marker_radius(240, 320, BIG)
    assert r > 2 * marker_radius(240, 320)
    assert counts(s_img, WHITE) > 2 * counts(d_img, WHITE)
    assert counts(b_img, RED) > 1.5 * counts(s_img, RED)

    def number_share(img):  # dark pixels inside the numbered disc's border
        y, x = np.ogrid[:240, :320]
        disc = (x - 160) ** 2 + (y - 80) ** 2 < (r - 6) ** 2
        return float((img.sum(axis=2) < 100)[disc].mean())

    assert 0 < number_share(b_img) < 0.7 * number_share(s_img)
