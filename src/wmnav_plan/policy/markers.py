"""Where the numbered action markers go (WMNav/VLMnav style), a decision the policy makes: the
marker size on an image of a given size, the turn-around ("0") marker's pixel, and which
markers an annotated view carries. The pixels themselves are painted by `viz.markers`.

The turn-around action ("0") has no end point in the view: its marker sits at the bottom
centre of the image, raised so the whole circle is inside (where the robot stands, under the
start of every line); the prompt tells the VLM that 0 means turning around.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from wmnav_plan.interfaces import Marker
from wmnav_plan.viz.markers import paint_markers


class MarkerCandidate(Protocol):
    """What draw_markers needs of a candidate (policy.proposer.Candidate has it)."""

    number: int
    u: float
    v: float


@dataclass(frozen=True)
class MarkerStyle:
    radius_fraction: float = 0.04
    """Circle radius as a fraction of the image's smaller side (19 px at 640 x 480)."""
    min_radius: int = 7
    """Smallest circle radius, pixels (keeps numbers legible on small images)."""
    line_fraction: float = 0.18
    """Red line and circle border thickness as a fraction of the radius."""
    text_fraction: float = 1.1
    """Height of the number as a fraction of the radius."""


def marker_radius(height: int, width: int, style: MarkerStyle | None = None) -> int:
    """Circle radius for an image of this size, pixels."""
    s = style or MarkerStyle()
    return max(s.min_radius, int(round(s.radius_fraction * min(height, width))))


def marker_thickness(radius: int, style: MarkerStyle | None = None) -> int:
    """Line and circle-border thickness for markers of this radius, pixels."""
    return max(1, int(round((style or MarkerStyle()).line_fraction * radius)))


def turn_around_pixel(height: int, width: int, style: MarkerStyle | None = None) -> tuple[float, float]:
    """(u, v) of the turn-around ("0") marker: bottom centre, the circle just inside."""
    r = marker_radius(height, width, style)
    return (width - 1) / 2.0, float(height - 1 - r - marker_thickness(r, style))


def place_markers(height: int, width: int, candidates: Sequence[MarkerCandidate], turn_around: bool = False,
                  style: MarkerStyle | None = None) -> tuple[Marker, ...]:
    """The markers of the candidates on an image of this size, in drawing order (turn-around
    first, then 1..n). A candidate numbered 0 (the proposer's turn-around) or turn_around=True
    gives the "0" marker (at the candidate's pixel, or at turn_around_pixel when not given)."""
    numbered = sorted((c for c in candidates if c.number >= 1), key=lambda c: c.number)
    zero = [c for c in candidates if c.number == 0]
    markers: list[Marker] = []
    if zero or turn_around:
        u0, v0 = (zero[0].u, zero[0].v) if zero and np.isfinite([zero[0].u, zero[0].v]).all() \
            else turn_around_pixel(height, width, style)
        markers.append(Marker(0, float(u0), float(v0)))
    markers += [Marker(int(c.number), float(c.u), float(c.v)) for c in numbered]
    for m in markers:
        if not np.isfinite([m.u, m.v]).all():
            raise ValueError(f"marker {m.number} has no pixel ({m.u}, {m.v})")
    return tuple(markers)


def draw_markers(rgb: np.ndarray, candidates: Sequence[MarkerCandidate], turn_around: bool = False,
                 style: MarkerStyle | None = None) -> tuple[np.ndarray, tuple[Marker, ...]]:
    """A copy of `rgb` (uint8 (H, W, 3) RGB) with the candidates' markers drawn, and the
    markers as interfaces.Marker (see place_markers)."""
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8 (H, W, 3), got {img.dtype} {img.shape}")
    s = style or MarkerStyle()
    h, w = img.shape[:2]
    markers = place_markers(h, w, candidates, turn_around, s)
    r = marker_radius(h, w, s)
    return paint_markers(img, markers, r, marker_thickness(r, s), s.text_fraction), markers
