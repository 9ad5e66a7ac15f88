"""Top-down picture of a house: rooms filled by type, walls, door openings, furniture
footprints coloured by category with short labels, the start pose, and optional overlays.

The picture is RGB uint8 with +y up: pixel column u grows with world x and row v shrinks
with world y. `TopdownFrame` maps world metres to pixels (for drawing on the picture); the
legend is a panel to the right of the map (and the picture may be padded below the map to
fit it), so it never moves the map's pixels.
"""

from __future__ import annotations

import errno
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from wmnav_plan.interfaces import RobotSpec

from .model import DISTRACTOR_CATEGORIES, GOAL_CATEGORIES, ROOM_TYPES, House, HouseError, HouseObject, Wall

Color = tuple[int, int, int]

ROOM_COLORS: dict[str, Color] = {
    "bedroom": (196, 218, 246), "bathroom": (196, 240, 236), "kitchen": (250, 238, 190),
    "living_room": (212, 238, 202), "dining_room": (248, 220, 196), "hallway": (226, 226, 226),
}
"""Floor fill per room type, RGB."""

CATEGORY_COLORS: dict[str, Color] = {
    "chair": (236, 140, 20), "bed": (200, 40, 60), "plant": (30, 150, 50), "toilet": (120, 70, 210),
    "tv_monitor": (20, 40, 170), "sofa": (190, 50, 160),
    "table": (150, 105, 60), "cabinet": (125, 120, 100), "fridge": (120, 175, 205), "shelf": (110, 80, 70),
    "dresser": (175, 135, 95), "counter": (150, 150, 150), "desk": (100, 80, 50), "other": (175, 175, 175),
}
"""Footprint fill per object category, RGB."""

LABELS: dict[str, str] = {
    "chair": "chair", "bed": "bed", "plant": "plant", "toilet": "toilet", "tv_monitor": "tv", "sofa": "sofa",
    "table": "table", "cabinet": "cab", "fridge": "fridge", "shelf": "shelf", "dresser": "dresser",
    "counter": "counter", "desk": "desk", "other": "other",
}
"""Short text label per object category."""

BACKGROUND: Color = (250, 250, 250)
WALL_COLOR: Color = (45, 45, 45)
DOOR_COLOR: Color = (235, 120, 20)
START_COLOR: Color = (220, 0, 0)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_SHIFT = 4  # sub-pixel bits for cv2 drawing


@dataclass(frozen=True)
class TopdownFrame:
    """Pixel geometry of a top-down picture."""

    x0: float
    """World x of the left edge of the map, metres."""
    y1: float
    """World y of the top edge of the map, metres."""
    resolution: float
    """Metres per pixel."""
    width: int
    """Map width, pixels (the legend panel lies to the right of it)."""
    height: int
    """Map height, pixels."""

    def world_to_pixel(self, xy: np.ndarray | tuple[float, float] | list) -> np.ndarray:
        """World (x, y) metres, shape (2,) or (N, 2), to continuous pixel (u, v) = (column,
        row) of the same shape; floor() gives the index of the pixel containing the point."""
        p = np.asarray(xy, dtype=float)
        return np.stack([(p[..., 0] - self.x0) / self.resolution, (self.y1 - p[..., 1]) / self.resolution], axis=-1)

    def pixel_to_world(self, uv: np.ndarray | tuple[float, float] | list) -> np.ndarray:
        """Continuous pixel (u, v) to world (x, y) metres (a pixel index + 0.5 is its centre)."""
        q = np.asarray(uv, dtype=float)
        return np.stack([self.x0 + q[..., 0] * self.resolution, self.y1 - q[..., 1] * self.resolution], axis=-1)


def topdown_frame(house: House, resolution: float = 0.02, margin: float = 0.5) -> TopdownFrame:
    """The frame of `render_topdown(house, resolution, margin=margin)`."""
    if resolution <= 0:
        raise ValueError(f"resolution must be positive, got {resolution}")
    xmin, ymin, xmax, ymax = house.bounds()
    w = int(math.ceil((xmax - xmin + 2 * margin) / resolution))
    h = int(math.ceil((ymax - ymin + 2 * margin) / resolution))
    if w * h > 40_000_000:
        raise HouseError(f"house {house.id}: top-down picture of {w}x{h} pixels is too large (resolution {resolution})")
    return TopdownFrame(xmin - margin, ymax + margin, resolution, w, h)


def world_to_pixel(house: House, xy: np.ndarray | tuple[float, float] | list, resolution: float = 0.02,
                   margin: float = 0.5) -> np.ndarray:
    """Continuous pixel (u, v) of world points in `render_topdown(house, resolution, margin=margin)`."""
    return topdown_frame(house, resolution, margin).world_to_pixel(xy)


def _fix(frame: TopdownFrame, pts) -> np.ndarray:
    """World points to cv2 fixed-point pixel coordinates (pixel centres at integers)."""
    uv = frame.world_to_pixel(np.asarray(pts, dtype=float).reshape(-1, 2)) - 0.5
    return np.round(uv * (1 << _SHIFT)).astype(np.int32)


def _px(frame: TopdownFrame, p) -> tuple[int, int]:
    uv = frame.world_to_pixel(p)
    return int(math.floor(uv[0])), int(math.floor(uv[1]))


def _solid_and_open(w: Wall) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """(solid pieces, opening pieces) of a wall as (s0, s1) metres from p0."""
    cuts = sorted((max(0.0, a), min(w.length, b)) for a, b, _ in w.openings)
    solid, s = [], 0.0
    for a, b in cuts:
        if a > s:
            solid.append((s, a))
        s = max(s, b)
    if s < w.length:
        solid.append((s, w.length))
    return solid, cuts


def _wall_rect(w: Wall, a: float, b: float, half: float) -> np.ndarray:
    (x0, y0), (x1, y1) = w.p0, w.p1
    ux, uy = (x1 - x0) / w.length, (y1 - y0) / w.length
    nx, ny = -uy * half, ux * half
    pa, pb = (x0 + ux * a, y0 + uy * a), (x0 + ux * b, y0 + uy * b)
    return np.array([(pa[0] + nx, pa[1] + ny), (pb[0] + nx, pb[1] + ny), (pb[0] - nx, pb[1] - ny),
                     (pa[0] - nx, pa[1] - ny)])


def _carries_another(o: HouseObject, house: House) -> bool:
    """Whether another object stands on this one (its centre above this footprint, its
    bottom at or above this top): only the upper one is labelled."""
    fp = np.array(o.footprint())
    lo, hi = fp.min(axis=0), fp.max(axis=0)
    top = o.z_range[1]
    return any(q is not o and lo[0] <= q.center[0] <= hi[0] and lo[1] <= q.center[1] <= hi[1]
               and q.z_range[0] >= top - 0.05 for q in house.objects)


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float, color: Color, center: bool = False) -> None:
    thick = 1
    if center:
        (tw, th), _ = cv2.getTextSize(text, _FONT, scale, thick)
        org = (org[0] - tw // 2, org[1] + th // 2)
    cv2.putText(img, text, org, _FONT, scale, color, thick, cv2.LINE_AA)


def render_topdown(house: House, resolution: float = 0.02, *, margin: float = 0.5,
                   paths: list[tuple[np.ndarray, Color]] | None = None,
                   points: list[tuple[tuple[float, float], Color, str]] | None = None,
                   labels: bool = True, legend: bool = True,
                   start: tuple[float, float, float] | None = None) -> np.ndarray:
    """The top-down picture, uint8 RGB (H, W, 3), +y up; see `topdown_frame` for its pixels.

    paths: world-frame polylines ((N, 2) metres) with their RGB colour; points: world (x, y)
    with an RGB colour and a text label ("" for none). labels: category names on the objects.
    legend: a panel to the right listing the room types and object categories present.
    start: the start pose (x, y, yaw) drawn as the arrow; the house's own start if None (an
    episode's start is usually elsewhere)."""
    fr = topdown_frame(house, resolution, margin)
    ppm = 1.0 / resolution  # pixels per metre
    img = np.empty((fr.height, fr.width, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    for r in house.rooms:
        cv2.fillPoly(img, [_fix(fr, r.polygon)], ROOM_COLORS.get(r.type, (235, 235, 235)), cv2.LINE_8, _SHIFT)
    half = house.wall_thickness / 2.0
    for w in house.walls:
        if w.length <= 0:
            continue
        for a, b in _solid_and_open(w)[0]:
            cv2.fillPoly(img, [_fix(fr, _wall_rect(w, a, b, half))], WALL_COLOR, cv2.LINE_8, _SHIFT)
    for d in house.doors:
        thick = max(1, int(round(0.5 * house.wall_thickness * ppm)))
        cv2.line(img, _px(fr, d.p0), _px(fr, d.p1), DOOR_COLOR, thick, cv2.LINE_AA)
    scale = float(np.clip(0.32 * (0.02 / resolution), 0.25, 1.0))
    objs = sorted(house.objects, key=lambda o: o.z_range[1])  # higher tops drawn last (TV over its stand)
    for o in objs:
        poly = _fix(fr, o.footprint())
        cv2.fillPoly(img, [poly], CATEGORY_COLORS.get(o.category, (175, 175, 175)), cv2.LINE_8, _SHIFT)
        cv2.polylines(img, [poly], True, (30, 30, 30), 1, cv2.LINE_AA, _SHIFT)
    if labels:
        for o in objs:
            if not _carries_another(o, house):
                _text(img, LABELS.get(o.category, o.category[:6]), _px(fr, o.center[:2]), scale, (15, 15, 15),
                      center=True)
    for pts, color in paths or []:
        p = np.asarray(pts, dtype=float).reshape(-1, 2)
        if len(p) >= 2:
            cv2.polylines(img, [_fix(fr, p)], False, tuple(int(c) for c in color),
                          max(1, int(round(0.04 * ppm))), cv2.LINE_AA, _SHIFT)
    for (x, y), color, label in points or []:
        c = _px(fr, (x, y))
        cv2.circle(img, c, max(2, int(round(0.08 * ppm))), tuple(int(v) for v in color), -1, cv2.LINE_AA)
        if label:
            _text(img, label, (c[0] + int(0.1 * ppm), c[1] - int(0.1 * ppm)), scale, tuple(int(v) for v in color))
    sx, sy, syaw = house.start if start is None else start
    tip = (sx + 0.5 * math.cos(syaw), sy + 0.5 * math.sin(syaw))
    cv2.circle(img, _px(fr, (sx, sy)), max(2, int(round(RobotSpec().radius * ppm))), START_COLOR, max(1, int(0.03 * ppm)), cv2.LINE_AA)
    cv2.arrowedLine(img, _px(fr, (sx, sy)), _px(fr, tip), START_COLOR, max(1, int(round(0.04 * ppm))), cv2.LINE_AA,
                    tipLength=0.35)
    return _add_legend(img, house) if legend else img


def _add_legend(img: np.ndarray, house: House) -> np.ndarray:
    present = {o.category for o in house.objects}
    cats = [c for c in GOAL_CATEGORIES + DISTRACTOR_CATEGORIES if c in present]
    rows: list[tuple[str, Color, str]] = [("Rooms", (0, 0, 0), "title")]
    types = {r.type for r in house.rooms}
    rows += [(t.replace("_", " "), ROOM_COLORS[t], "box") for t in ROOM_TYPES if t in types]
    rows += [("Objects", (0, 0, 0), "title")]
    rows += [(c + (" (goal)" if c in GOAL_CATEGORIES else ""), CATEGORY_COLORS[c], "box") for c in cats]
    rows += [("door", DOOR_COLOR, "line"), ("start", START_COLOR, "arrow")]
    step, pad, panel_w = 18, 8, 170
    need_h = pad * 2 + step * (len(rows) + 1)
    h = max(img.shape[0], need_h)
    out = np.empty((h, img.shape[1] + panel_w, 3), dtype=np.uint8)
    out[:] = (255, 255, 255)
    out[: img.shape[0], : img.shape[1]] = img
    x = img.shape[1] + pad
    y = pad + step
    _text(out, house.id, (x, y), 0.45, (0, 0, 0))
    for name, color, kind in rows:
        y += step
        if kind == "title":
            _text(out, name, (x, y), 0.42, (0, 0, 0))
            continue
        if kind == "box":
            cv2.rectangle(out, (x, y - 11), (x + 14, y + 1), color, -1)
            cv2.rectangle(out, (x, y - 11), (x + 14, y + 1), (60, 60, 60), 1)
        elif kind == "line":
            cv2.line(out, (x, y - 5), (x + 14, y - 5), color, 3)
        else:
            cv2.arrowedLine(out, (x, y - 5), (x + 14, y - 5), color, 2, tipLength=0.5)
        _text(out, name, (x + 22, y), 0.38, (20, 20, 20))
    return out


def save_topdown(house: House, path: str | Path, **kw) -> None:
    """Write `render_topdown(house, **kw)` as an image file (format from the suffix)."""
    img = render_topdown(house, **kw)
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise OSError(errno.EIO, f"cannot write image {path}")
