"""The text-image memory's second image: the robot's travelled path on a top-down map with
text (WMNav, paper Table 2 row c), drawn from what the robot itself knows — its occupancy
map (perception.occupancy: free / occupied / unknown and the explored layer) and its EKF
pose estimates. Never ground truth.

The picture is robot-centred and heading-up: a square of `size_px` pixels covering `span_m`
metres, the robot at the centre facing the top edge (robot left = picture left). Drawn on it:
- the map: known free floor light grey, floor in WMNav's explored layer (seen up close) pale
  green, obstacles dark, unknown mid-grey (cells off the map are unknown);
- the travelled path as an orange polyline, a dot at every decision step's pose, the latest
  `numbered_steps` numbered with their step number, the first labelled "start";
- the robot as a blue arrow (its centroid on the robot's position, its tip forward);
- the six panorama directions (vocabulary.PANORAMA_HEADINGS_DEG) as dashed rays, each
  labelled with its angle (degrees CCW from the robot's heading, as in the mosaic);
- a legend line along the bottom edge.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from wmnav_plan.interfaces import Pose2D, VLMImage
from wmnav_plan.perception.occupancy import FREE, OCCUPIED, OccupancyMap
from wmnav_plan.vocabulary import PANORAMA_HEADINGS_DEG

CAPTION = "trajectory map"
"""Caption of the map's VLMImage (for logs; the offline VLM recognises the map by its pixels)."""

UNKNOWN_RGB = (150, 150, 150)
FREE_RGB = (228, 228, 228)
EXPLORED_RGB = (196, 232, 196)
OCCUPIED_RGB = (45, 45, 45)
PATH_RGB = (240, 120, 0)
ROBOT_RGB = (30, 90, 230)
RAY_RGB = (95, 95, 95)
TEXT_RGB = (0, 0, 0)
BOX_RGB = (255, 255, 255)

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_CLASS_RGB = np.array([UNKNOWN_RGB, FREE_RGB, EXPLORED_RGB, OCCUPIED_RGB], np.uint8)
"""Picture colour per map class: 0 unknown, 1 free, 2 explored free, 3 occupied."""


@dataclass(frozen=True)
class TrajectoryMapConfig:
    """How the trajectory map is drawn."""

    size_px: int = 384
    """Side of the square picture, pixels."""
    span_m: float = 12.0
    """Side of the square of the world it shows, metres (robot at the centre)."""
    path_width_px: int = 3
    """Thickness of the path polyline, pixels."""
    dot_radius_px: int = 5
    """Radius of a step dot, pixels."""
    numbered_steps: int = 8
    """How many of the latest step dots carry their step number (older ones stay plain)."""
    arrow_length_m: float = 0.9
    """Length of the robot arrow, metres."""
    ray_inner_m: float = 0.5
    """Distance from the robot where the direction rays start, metres."""
    label_radius_frac: float = 0.40
    """Distance of the direction labels' centres from the robot, as a fraction of size_px."""
    font_scale: float = 0.42
    """Scale of the direction labels (OpenCV Hershey simplex); the small texts use 0.8 of it."""
    legend: bool = True
    """Draw the legend line along the bottom edge."""

    def __post_init__(self) -> None:
        if self.size_px < 64 or self.span_m <= 0:
            raise ValueError(f"TrajectoryMapConfig needs size_px >= 64 and span_m > 0, got {self}")

    @property
    def metres_per_px(self) -> float:
        return self.span_m / self.size_px


def _centre(cfg: TrajectoryMapConfig) -> float:
    return (cfg.size_px - 1) / 2.0


def world_to_pixel(xy: np.ndarray, pose: Pose2D, cfg: TrajectoryMapConfig) -> np.ndarray:
    """World points (N, 2) -> picture (u, v) (N, 2) of the map centred on `pose`, heading-up."""
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    dx, dy = p[:, 0] - pose.x, p[:, 1] - pose.y
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    fwd, left = dx * c + dy * s, -dx * s + dy * c
    m, c0 = cfg.metres_per_px, _centre(cfg)
    return np.stack([c0 - left / m, c0 - fwd / m], axis=1)


def direction_pixel(angle_deg: float, radius_px: float, cfg: TrajectoryMapConfig) -> tuple[float, float]:
    """(u, v) at `radius_px` from the robot in the direction `angle_deg` CCW from its heading."""
    a, c0 = math.radians(angle_deg), _centre(cfg)
    return c0 - radius_px * math.sin(a), c0 - radius_px * math.cos(a)


def _map_classes(occ: OccupancyMap, pose: Pose2D, cfg: TrajectoryMapConfig) -> np.ndarray:
    """uint8 (size, size) class per picture pixel (see _CLASS_RGB), sampled nearest-cell."""
    n = cfg.size_px
    if occ.shape[0] == 0 or occ.shape[1] == 0:
        return np.zeros((n, n), np.uint8)
    cls = np.zeros(occ.shape, np.uint8)
    state = occ.state
    cls[state == FREE] = 1
    cls[(state == FREE) & occ.explored] = 2
    cls[state == OCCUPIED] = 3
    (x0, y0), res, m, c0 = occ.origin, occ.resolution, cfg.metres_per_px, _centre(cfg)
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    # picture (u, v) -> robot (fwd, left) = ((c0 - v) m, (c0 - u) m) -> world -> cell (j, i)
    k = m / res
    mat = np.array([
        [k * s, -k * c, (pose.x - x0) / res + k * c0 * (c - s) - 0.5],
        [-k * c, -k * s, (pose.y - y0) / res + k * c0 * (s + c) - 0.5],
    ], dtype=np.float64)
    return cv2.warpAffine(cls, mat, (n, n), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _text(img: np.ndarray, text: str, centre: tuple[float, float], scale: float, box: bool = True) -> None:
    """`text` centred at `centre`, black, on a white box (box) or with a white outline."""
    (tw, th), base = cv2.getTextSize(text, _FONT, scale, 1)
    x, y = int(round(centre[0] - tw / 2)), int(round(centre[1] + th / 2))
    if box:
        cv2.rectangle(img, (x - 3, y - th - 3), (x + tw + 2, y + base), BOX_RGB, -1)
    else:
        cv2.putText(img, text, (x, y), _FONT, scale, BOX_RGB, 3, cv2.LINE_AA)
    cv2.putText(img, text, (x, y), _FONT, scale, TEXT_RGB, 1, cv2.LINE_AA)


def render_trajectory_map(occupancy: OccupancyMap, pose: Pose2D, path: np.ndarray | Sequence,
                          steps: Sequence[tuple[int, float, float]] = (),
                          config: TrajectoryMapConfig | None = None) -> np.ndarray:
    """uint8 (size, size, 3) RGB picture (see the module doc).

    `pose`: the robot's estimated pose (the centre and heading of the picture); `path`: the
    estimated positions travelled so far, (N, 2+) world metres, oldest first; `steps`: the
    (step number, x, y) of each decision step's pose, oldest first (the first is "start")."""
    cfg = config or TrajectoryMapConfig()
    n = cfg.size_px
    img = np.ascontiguousarray(_CLASS_RGB[_map_classes(occupancy, pose, cfg)])
    m, c0 = cfg.metres_per_px, _centre(cfg)
    small = 0.8 * cfg.font_scale

    # direction rays (under everything else), dashed
    r_in, r_out = cfg.ray_inner_m / m, cfg.label_radius_frac * n - 10
    for a in PANORAMA_HEADINGS_DEG:
        k, dash = 0, 6.0
        while r_in + k * dash < r_out:
            p0 = direction_pixel(a, r_in + k * dash, cfg)
            p1 = direction_pixel(a, min(r_out, r_in + (k + 0.5) * dash), cfg)
            cv2.line(img, _pt(p0), _pt(p1), RAY_RGB, 1, cv2.LINE_AA)
            k += 1

    # the travelled path and the step dots
    pts = np.asarray(path, dtype=float)
    pts = pts.reshape(len(pts), -1)[:, :2] if pts.size else np.zeros((0, 2))
    if len(pts) >= 2:
        uv = np.round(world_to_pixel(pts, pose, cfg) * 16).astype(np.int32)
        cv2.polylines(img, [uv], False, PATH_RGB, cfg.path_width_px, cv2.LINE_AA, shift=4)
    numbered = {s[0] for s in list(steps)[-cfg.numbered_steps:]}
    for idx, (number, x, y) in enumerate(steps):
        u, v = world_to_pixel(np.array([[x, y]]), pose, cfg)[0]
        cv2.circle(img, _pt((u, v)), cfg.dot_radius_px, PATH_RGB, -1, cv2.LINE_AA)
        if idx == 0:
            _text(img, "start", (u, v + cfg.dot_radius_px + 8), small, box=False)
        elif number in numbered:
            _text(img, str(number), (u + cfg.dot_radius_px + 6, v - cfg.dot_radius_px - 2), small, box=False)

    # the robot: a filled triangle with its centroid on the robot, tip forward (up)
    length = cfg.arrow_length_m / m
    tip = (c0, c0 - 2.0 / 3.0 * length)
    half = 0.3 * length
    back = c0 + 1.0 / 3.0 * length
    tri = np.array([tip, (c0 - half, back), (c0 + half, back)])
    cv2.fillPoly(img, [np.round(tri * 16).astype(np.int32)], ROBOT_RGB, cv2.LINE_AA, shift=4)

    # direction labels
    for a in PANORAMA_HEADINGS_DEG:
        _text(img, f"{int(round(a))}", direction_pixel(a, cfg.label_radius_frac * n, cfg), cfg.font_scale)

    if cfg.legend:
        band = int(round(2.2 * cv2.getTextSize("Ag", _FONT, small, 1)[0][1])) + 6
        cv2.rectangle(img, (0, n - band), (n - 1, n - 1), BOX_RGB, -1)
        x, y = 4, n - band // 2
        for rgb, word in ((PATH_RGB, "path"), (ROBOT_RGB, "robot"), (FREE_RGB, "free"),
                          (EXPLORED_RGB, "seen up close"), (OCCUPIED_RGB, "obstacle"), (UNKNOWN_RGB, "unknown")):
            cv2.rectangle(img, (x, y - 4), (x + 9, y + 4), rgb, -1)
            cv2.rectangle(img, (x, y - 4), (x + 9, y + 4), TEXT_RGB, 1)
            (tw, th), _ = cv2.getTextSize(word, _FONT, small, 1)
            cv2.putText(img, word, (x + 13, y + th // 2), _FONT, small, TEXT_RGB, 1, cv2.LINE_AA)
            x += 13 + tw + 9
        scale_px = int(round(1.0 / m))
        cv2.line(img, (n - 6 - scale_px, y), (n - 6, y), TEXT_RGB, 2)
        _text(img, "1 m", (n - 6 - scale_px / 2, y - 9), 0.7 * small, box=False)
    return img


def _pt(p: tuple[float, float] | np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def trajectory_map_image(occupancy: OccupancyMap, pose: Pose2D, path: np.ndarray | Sequence,
                         steps: Sequence[tuple[int, float, float]] = (),
                         config: TrajectoryMapConfig | None = None) -> VLMImage:
    """The picture as a VLMImage: no semantic image (a map has none), caption CAPTION."""
    return VLMImage(render_trajectory_map(occupancy, pose, path, steps, config), None, {}, (), CAPTION)
