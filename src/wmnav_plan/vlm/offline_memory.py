"""The offline VLM looking at the text-image memory's map (predict_text_image's image 2): a
top-down picture of where the robot has been, read from its pixels and the prompt's words
only, the way a VLM would look at it. Nothing but the RGB array is used: no occupancy map,
no pose, no caption.

What the prompt says about the picture, and how it is read here:
- "the robot is the blue arrow at the centre": the dominant strongly coloured hue at the
  picture's centre is the robot's; its connected blob nearest the centre is the arrow, its
  centroid the robot's position and its farthest pixel the tip (the heading);
- "the orange line is the path it has travelled": the path colour is the most frequent
  strongly coloured hue other than the robot's (found, not assumed);
- "light grey is free floor, pale green floor seen up close, mid-grey not seen yet":
  greyish pixels by brightness, pale pixels of a green hue;
- "it covers S m x S m": the picture's scale (from the prompt; without it, a fraction of
  the picture);
- the six directions: angles CCW from the arrow's heading (robot left = picture left).
Per direction, over the part of an annulus `inner_m`..`radius_m` around the robot nearest to
that direction (each pixel goes to the nearest direction, so six 60-degree sectors), it
measures the share of the nearby path lying there and the shares of the sector's floor seen
up close and not seen. A direction holding much of the nearby path is the way the robot came;
directions back along the path, or over more floor already seen up close than the least seen
direction, score lower.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class MemoryMapConfig:
    """How the offline VLM reads the trajectory map and how much it weighs it."""

    ink_saturation: float = 0.45
    """HSV saturation (0-1) from which a pixel is strong colour (the robot, the path)."""
    ink_value: float = 0.35
    """HSV value (0-1) from which a strongly saturated pixel counts as colour, not dark."""
    grey_saturation: float = 0.08
    """HSV saturation (0-1) below which a pixel is grey (floor, unknown, obstacle, text)."""
    floor_value: tuple[float, float] = (0.78, 0.97)
    """HSV value range (0-1) of a light-grey (free floor) pixel; above it is white (text boxes)."""
    unknown_value: tuple[float, float] = (0.43, 0.78)
    """HSV value range (0-1) of a mid-grey (not seen) pixel."""
    seen_hue_deg: tuple[float, float] = (90.0, 150.0)
    """Hue range (degrees) of a pale "seen up close" pixel (green)."""
    seen_value: float = 0.7
    """Lowest HSV value (0-1) of a pale "seen up close" pixel."""
    hue_tolerance_deg: float = 20.0
    """Pixels within this hue distance of a found colour count as that colour, degrees."""
    robot_core_frac: float = 0.012
    """The robot's colour is the dominant strong hue within this fraction of the picture's
    side from its centre (the prompt puts the arrow there)."""
    robot_search_frac: float = 0.08
    """The arrow's centroid must lie within this fraction of the picture's side from the centre."""
    min_robot_px: int = 12
    """Fewest pixels of an arrow (fewer: no robot found, the picture is not read as a map)."""
    min_grey_share: float = 0.5
    """Fewest share of greyish pixels for a picture to be read as a map (a camera view is not)."""
    min_path_px: int = 25
    """Fewest path pixels near the robot for the path to count (fewer: no way back is shown)."""
    radius_m: float = 3.0
    """Outer radius of the part of the map read per direction, metres."""
    inner_m: float = 0.45
    """Inner radius (the arrow itself is left out), metres."""
    fallback_radius_frac: float = 0.25
    """Outer radius as a fraction of the picture's side when the prompt gives no scale (the
    inner radius is then scaled alike)."""
    came_from_share: float = 0.35
    """A direction holding at least this share of the nearby path is "where the robot came
    from" (its explanation says so)."""
    path_penalty: float = 3.0
    """Score points taken off a direction holding all of the nearby path (linear in the share)."""
    seen_penalty: float = 1.0
    """Score points taken off a direction whose floor is all seen up close while another
    direction's is not seen at all (linear in the excess of its seen share over the least
    seen direction's: the explored layer covers every view's near floor, so a uniform share
    says nothing about which way to go)."""
    seen_note_frac: float = 0.3
    """Excess seen-up-close share (over the least seen direction's) from which the
    explanation says the way was already seen."""


@dataclass(frozen=True)
class SectorReading:
    """What the map shows in one direction."""

    angle: int
    """The direction, degrees CCW from the robot's heading."""
    path_share: float
    """Share of the path pixels near the robot that lie in this sector (0-1; 0 with no path)."""
    seen_frac: float
    """Share of the sector's map pixels (floor, seen, unknown) that are floor seen up close."""
    unknown_frac: float
    """Share of the sector's map pixels that are not seen yet."""


@dataclass(frozen=True)
class MapReading:
    """The map as read."""

    robot_uv: tuple[float, float]
    """The arrow's centroid, pixels (u right, v down)."""
    heading_deg: float
    """Direction of the arrow's tip in the picture, degrees CCW from the +u axis (90 = up)."""
    path_rgb: tuple[int, int, int] | None
    """Mean colour of the pixels read as the path, or None when no path colour was found."""
    path_px: int
    """Path pixels in the read annulus around the robot."""
    sectors: dict[int, SectorReading]
    """Angle -> what lies that way."""

    @property
    def least_seen(self) -> float:
        """The smallest seen-up-close share over the directions."""
        return min((s.seen_frac for s in self.sectors.values()), default=0.0)

    @property
    def came_from(self) -> int | None:
        """The direction holding the largest share of the nearby path, when there is a path."""
        if self.path_px == 0:
            return None
        return max(self.sectors.values(), key=lambda s: s.path_share).angle


def _hue_dist(h: np.ndarray, ref: float) -> np.ndarray:
    d = np.abs(h - ref) % 360.0
    return np.minimum(d, 360.0 - d)


def read_map(rgb: np.ndarray, angles: Sequence[int], span_m: float | None,
             cfg: MemoryMapConfig | None = None) -> MapReading | None:
    """Read a trajectory map (uint8 (H, W, 3) RGB); None when the picture does not look like
    one (not mostly grey, or no robot arrow near its centre)."""
    cfg = cfg or MemoryMapConfig()
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8 or min(img.shape[:2]) < 32:
        return None
    h, w = img.shape[:2]
    hsv = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2HSV_FULL).astype(np.float32)
    hue, sat, val = hsv[..., 0] * (360.0 / 256.0), hsv[..., 1] / 255.0, hsv[..., 2] / 255.0
    grey = sat < cfg.grey_saturation
    if grey.mean() < cfg.min_grey_share:
        return None
    ink = (sat >= cfg.ink_saturation) & (val >= cfg.ink_value)

    # the robot: the dominant strong hue at the centre, its blob nearest the centre
    vv, uu = np.mgrid[0:h, 0:w]
    cu, cv_ = (w - 1) / 2.0, (h - 1) / 2.0
    near = ink & (np.hypot(uu - cu, vv - cv_) <= max(1.5, cfg.robot_core_frac * max(h, w)))
    if not near.any():
        return None
    hist = np.bincount((hue[near] // 10).astype(int) % 36, minlength=36)
    robot_hue = _peak_hue(hue[near], hist)
    robot = ink & (_hue_dist(hue, robot_hue) <= cfg.hue_tolerance_deg)
    n, lab, stats, cents = cv2.connectedComponentsWithStats(robot.astype(np.uint8), connectivity=8)
    cands = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= cfg.min_robot_px]
    if not cands:
        return None
    k = min(cands, key=lambda k: math.hypot(cents[k][0] - cu, cents[k][1] - cv_))
    ru, rv = float(cents[k][0]), float(cents[k][1])
    if math.hypot(ru - cu, rv - cv_) > cfg.robot_search_frac * max(h, w):
        return None
    arrow = lab == k
    au, av = uu[arrow], vv[arrow]
    far = int(np.argmax(np.hypot(au - ru, av - rv)))
    heading = math.degrees(math.atan2(-(av[far] - rv), au[far] - ru))

    # the path: the most frequent strong hue other than the robot's
    other = ink & ~robot
    path = np.zeros_like(ink)
    path_rgb = None
    if other.sum() > 0:
        hist = np.bincount((hue[other] // 10).astype(int) % 36, minlength=36)
        path_hue = _peak_hue(hue[other], hist)
        if _hue_dist(np.array([path_hue]), robot_hue)[0] > cfg.hue_tolerance_deg:
            path = other & (_hue_dist(hue, path_hue) <= cfg.hue_tolerance_deg)
            path_rgb = tuple(int(c) for c in img[path].mean(axis=0).round()) if path.any() else None

    floor = grey & (val >= cfg.floor_value[0]) & (val < cfg.floor_value[1])
    unknown = grey & (val >= cfg.unknown_value[0]) & (val < cfg.unknown_value[1])
    seen = (~grey & ~ink & (val >= cfg.seen_value) & (hue >= cfg.seen_hue_deg[0])
            & (hue <= cfg.seen_hue_deg[1]))

    # sectors: each annulus pixel goes to the nearest direction
    if span_m is not None and span_m > 0:
        px_per_m = max(h, w) / span_m
        r_out, r_in = cfg.radius_m * px_per_m, cfg.inner_m * px_per_m
    else:
        r_out = cfg.fallback_radius_frac * max(h, w)
        r_in = r_out * cfg.inner_m / cfg.radius_m
    r = np.hypot(uu - ru, vv - rv)
    ring = (r >= r_in) & (r <= r_out)
    rel = (np.degrees(np.arctan2(-(vv - rv), uu - ru)) - heading) % 360.0
    angs = np.asarray(angles, dtype=float)
    dist = np.abs(rel[..., None] - angs) % 360.0
    nearest = np.argmin(np.minimum(dist, 360.0 - dist), axis=-1)
    path_ring = path & ring
    n_path = int(path_ring.sum())
    if n_path < cfg.min_path_px:
        n_path = 0
    sectors = {}
    for idx, a in enumerate(angles):
        sec = ring & (nearest == idx)
        n_map = int((sec & (floor | seen | unknown)).sum())
        share = float((path_ring & sec).sum()) / n_path if n_path else 0.0
        sectors[int(a)] = SectorReading(int(a), share, float((sec & seen).sum()) / n_map if n_map else 0.0,
                                        float((sec & unknown).sum()) / n_map if n_map else 0.0)
    return MapReading((ru, rv), heading, path_rgb, n_path, sectors)


def _peak_hue(hues: np.ndarray, hist: np.ndarray) -> float:
    """The circular mean hue of the pixels in the fullest 10-degree bin and its neighbours."""
    b = int(np.argmax(hist))
    sel = _hue_dist(hues, b * 10.0 + 5.0) <= 15.0
    a = np.radians(hues[sel])
    return float(np.degrees(math.atan2(np.sin(a).mean(), np.cos(a).mean())) % 360.0)


def adjust_direction(score: int, explanation: str, sector: SectorReading,
                     cfg: MemoryMapConfig | None = None, least_seen: float = 0.0) -> tuple[int, str]:
    """The direction's score and explanation after looking at the map: the goal in view (10)
    and no way on (0) stay; otherwise minus path_penalty x path share and seen_penalty x
    (seen-up-close share - `least_seen`, the least seen direction's share), rounded, never
    below 1; the explanation names what the map shows."""
    cfg = cfg or MemoryMapConfig()
    if score >= 10 or score <= 0:
        return score, explanation
    excess = max(0.0, sector.seen_frac - least_seen)
    penalty = int(round(cfg.path_penalty * sector.path_share + cfg.seen_penalty * excess))
    notes = []
    if sector.path_share >= cfg.came_from_share:
        notes.append("The map shows the robot came from this way.")
    elif excess >= cfg.seen_note_frac:
        notes.append("The map shows the floor this way was already seen up close.")
    text = " ".join([explanation] + notes) if notes else explanation
    return max(1, score - penalty), text
