"""Settings of the house generator (`GeneratorConfig`), apart from the generator so that the
layout, floor-plan, placer and furnishing modules can take them without importing it."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

from wmnav_plan.interfaces import RobotSpec


def _default_areas() -> dict[str, tuple[float, float]]:
    return {"living_room": (14.0, 28.0), "kitchen": (7.0, 13.0), "dining_room": (9.0, 15.0),
            "bedroom": (9.0, 16.0), "bathroom": (3.5, 7.0)}


def _default_min_sides() -> dict[str, float]:
    return {"living_room": 3.2, "kitchen": 2.2, "dining_room": 2.8, "bedroom": 2.6, "bathroom": 1.6}


@dataclass
class GeneratorConfig:
    """Settings of the house generator (metres unless noted)."""

    n_rooms: int | None = None
    """Number of rooms; None draws it from the seed, uniformly in [min_rooms, max_rooms]."""
    min_rooms: int = 1
    """Smallest number of rooms drawn when n_rooms is None."""
    max_rooms: int = 12
    """Largest number of rooms drawn when n_rooms is None."""
    room_area: dict[str, tuple[float, float]] = field(default_factory=_default_areas)
    """Floor area range per room type (all but hallway), square metres."""
    min_room_side: dict[str, float] = field(default_factory=_default_min_sides)
    """Shortest allowed side of a room per type (all but hallway), metres."""
    max_aspect: float = 2.6
    """Largest allowed long/short side ratio of a room other than the hallway."""
    hallway_min_rooms: int = 6
    """Houses with at least this many rooms get a hallway with rooms along both sides."""
    hallway_width: tuple[float, float] = (1.3, 1.6)
    """Range of the hallway width, metres."""
    strip_depth: tuple[float, float] = (3.0, 4.2)
    """Range of the depth of the room strips on both sides of the hallway, metres."""
    max_notch: float = 1.6
    """A room strip shorter than the hallway by less than this is stretched to its end, metres."""
    door_width: float = 1.0
    """Clear width of every door opening, metres (>= 0.9)."""
    door_height: float = 2.1
    """Height of the top of door openings above the floor, metres."""
    door_jamb: float = 0.15
    """Least wall between a door opening and the end of its wall segment, metres."""
    extra_door_prob: float = 0.35
    """Chance of an extra door (beyond the spanning tree) between two public rooms or a
    public room and the hallway."""
    door_clearance: float = 0.9
    """Depth of the keep-clear zone in front of each door opening, into both rooms, metres."""
    wall_height: float = 2.7
    """Wall height, metres."""
    wall_thickness: float = 0.1
    """Full wall thickness, metres."""
    robot_radius: float = RobotSpec().radius
    """Robot radius used by the connectivity check, metres."""
    robot_height: float = RobotSpec().height
    """Robot height used by the connectivity check (objects whose bottom is lower block), metres."""
    grid_resolution: float = 0.05
    """Cell size of the navigation grid of the connectivity check, metres."""
    goal_reach: float = 1.0
    """A goal object must have a navigable, connected cell within this distance of its footprint, metres."""
    min_room_reachable_fraction: float = 0.9
    """Least fraction of a room's navigable cells that must be connected to the start."""
    start_clearance: float = 0.45
    """Least distance from the start to any wall or blocking object, metres."""
    max_attempts: int = 40
    """Layouts drawn before giving up with HouseError."""
    furnish_attempts: int = 4
    """Refurnishing rounds per layout (for rooms failing the connectivity rule or a room
    whose essential furniture does not fit)."""

    def validate(self) -> None:
        """Raise ValueError for settings the generator cannot honour."""
        if self.door_width < 0.9:
            raise ValueError(f"door_width must be >= 0.9 m, got {self.door_width}")
        if self.n_rooms is not None and self.n_rooms < 1:
            raise ValueError(f"n_rooms must be >= 1, got {self.n_rooms}")
        if not 1 <= self.min_rooms <= self.max_rooms:
            raise ValueError(f"need 1 <= min_rooms <= max_rooms, got {self.min_rooms}, {self.max_rooms}")
        if self.hallway_width[0] < self.door_width + 2 * self.door_jamb - 1e-9:
            raise ValueError("hallway_width must leave room for a door and its jambs at the hallway's end")
        if self.max_attempts < 1 or self.furnish_attempts < 1:
            raise ValueError("max_attempts and furnish_attempts must be >= 1")
        if self.wall_thickness <= 0 or self.wall_height <= self.door_height:
            raise ValueError("need wall_thickness > 0 and wall_height > door_height")


def config_to_dict(cfg: GeneratorConfig) -> dict:
    """The config as plain JSON data (tuples become lists), as stored in House.source."""
    return json.loads(json.dumps(asdict(cfg)))
