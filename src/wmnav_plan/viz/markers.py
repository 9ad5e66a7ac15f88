"""Painting numbered action markers on a view (WMNav/VLMnav style): a red line from the bottom
centre of the image (the robot) to each marker, a white filled circle with a red border there,
and the marker's number in black. Where the markers go and how big they are is the policy's
decision (`policy.markers`)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from wmnav_plan.interfaces import Marker

RED = (255, 0, 0)
WHITE = (255, 255, 255)
BLACK = (0, 0, 0)


def paint_markers(rgb: np.ndarray, markers: Sequence[Marker], radius: int, thickness: int,
                  text_fraction: float = 1.1) -> np.ndarray:
    """A copy of `rgb` (uint8 (H, W, 3) RGB) with `markers` painted: circles of `radius`
    pixels, lines and borders `thickness` pixels wide, numbers `text_fraction` x radius high.
    Markers numbered >= 1 get a line from the bottom centre; "0" only its circle."""
    out = np.ascontiguousarray(np.asarray(rgb).copy())
    h, w = out.shape[:2]
    r = radius
    base = (int(round((w - 1) / 2.0)), h - 1)
    for m in markers:
        if m.number >= 1:
            cv2.line(out, base, (int(round(m.u)), int(round(m.v))), RED, thickness, cv2.LINE_AA)
    font = cv2.FONT_HERSHEY_SIMPLEX
    (_, unit_h), _ = cv2.getTextSize("0", font, 1.0, 1)
    for m in markers:
        c = (int(round(m.u)), int(round(m.v)))
        cv2.circle(out, c, r, WHITE, -1, cv2.LINE_AA)
        cv2.circle(out, c, r, RED, thickness, cv2.LINE_AA)
        text = str(m.number)
        scale = text_fraction * r / unit_h
        text_thick = max(1, int(round(scale * 2)))
        (tw, th), _ = cv2.getTextSize(text, font, scale, text_thick)
        if tw > 1.4 * r:  # two or more digits: shrink to fit the circle
            scale *= 1.4 * r / tw
            (tw, th), _ = cv2.getTextSize(text, font, scale, text_thick)
        cv2.putText(out, text, (c[0] - tw // 2, c[1] + th // 2), font, scale, BLACK, text_thick, cv2.LINE_AA)
    return out
