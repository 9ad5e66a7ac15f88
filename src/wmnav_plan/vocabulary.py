"""The words the stack, the prompts and the simulator share: the ObjectNav goal categories,
the room types, and the panorama's headings. One definition each; the prompt templates get
them as fields (`vlm.prompts.render`), never as literal text."""

from __future__ import annotations

GOAL_CATEGORIES: tuple[str, ...] = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
"""The ObjectNav goal categories (HM3D names), the keys used everywhere."""

GOAL_NAMES: dict[str, str] = {
    "chair": "chair",
    "bed": "bed",
    "plant": "potted plant",
    "toilet": "toilet",
    "tv_monitor": "TV monitor",
    "sofa": "sofa",
}
"""Goal category key -> the plain name used in prompt wording."""

ROOM_TYPES: tuple[str, ...] = ("bedroom", "bathroom", "kitchen", "living_room", "dining_room", "hallway")
"""Room types (houses, the offline VLM's priors)."""

ROOM_NAMES: dict[str, str] = {
    "bedroom": "bedroom", "bathroom": "bathroom", "kitchen": "kitchen", "living_room": "living room",
    "dining_room": "dining room", "hallway": "hallway",
}
"""Room type -> its plain name in text."""

PANORAMA_HEADINGS_DEG: tuple[float, ...] = (30.0, 90.0, 150.0, 210.0, 270.0, 330.0)
"""Headings of the six panorama views, degrees CCW from the robot's heading (WMNav)."""

PANORAMA_ANGLES: tuple[int, ...] = tuple(int(round(h)) for h in PANORAMA_HEADINGS_DEG)
"""The same headings as the whole degrees a predict prompt and its reply name."""

MOSAIC_SHAPE: tuple[int, int] = (2, 3)
"""Rows and columns of the panorama mosaic PredictVLM sees (views row-major)."""

