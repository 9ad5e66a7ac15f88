"""Seeded procedural houses: `generate_house(seed, config) -> House`.

A house is a layout of axis-aligned rectangular rooms with doors (`layout`), furnished room
by room (`furnish`), and accepted only when it passes the connectivity rule below; the same
seed and config always give the same house (all randomness comes from
numpy.random.default_rng([seed, attempt])).

Connectivity rule (checked on `navgrid.build_navgrid(house, resolution=grid_resolution,
robot_radius=robot_radius, robot_height=robot_height)`):

1. the start pose is navigable, in a room, at least `start_clearance` from any wall or
   blocking object;
2. every room has navigable cells connected to the start, and at least
   `min_room_reachable_fraction` of the room's navigable cells are connected to it (no
   furniture walls off part of a room);
3. every goal-category object has a navigable cell connected to the start within
   `goal_reach` metres of its footprint (`NavGrid.within_of_object`).

A house failing 2 or 3 is repaired by refurnishing the offending rooms with a new draw (up
to `furnish_attempts` times); then the layout is drawn again, up to `max_attempts` layouts,
after which `HouseError` is raised.
"""

from __future__ import annotations

import logging
import math

import cv2
import numpy as np

from .furnish import furnish_room
from .generator_config import GeneratorConfig, config_to_dict
from .layout import Layout, plan_layout
from .model import House, HouseError, HouseObject, Room
from .navgrid import NavGrid, build_navgrid
from .placer import Item

log = logging.getLogger(__name__)


# -- assembly ------------------------------------------------------------------------------
def _assemble(house_id: str, layout: Layout, furniture: list[list[Item]], cfg: GeneratorConfig,
              start: tuple[float, float, float], source: dict) -> House:
    counts: dict[str, int] = {}
    objects = []
    for room, items in zip(layout.rooms, furniture):
        for it in items:
            k = counts.get(it.category, 0)
            counts[it.category] = k + 1
            objects.append(HouseObject(f"{it.category}_{k}", it.category, it.center, it.size, round(it.yaw, 6),
                                       room.id, f"generator:{it.source_type}"))
    rooms = tuple(Room(r.id, r.type, r.rect.polygon()) for r in layout.rooms)
    return House(id=house_id, rooms=rooms, walls=layout.build_walls(cfg.door_height),
                 doors=layout.build_doors(cfg.door_height), objects=tuple(objects), start=start,
                 wall_height=cfg.wall_height, wall_thickness=cfg.wall_thickness, source=source)


def _room_masks(house: House, grid: NavGrid) -> list[np.ndarray]:
    masks = []
    for r in house.rooms:
        m = np.zeros(grid.shape, dtype=np.uint8)
        grid.fill_polygon(m, r.polygon)
        masks.append(m.astype(bool))
    return masks


def _choose_start(house: House, grid: NavGrid, masks: list[np.ndarray], rng: np.random.Generator,
                  cfg: GeneratorConfig) -> tuple[float, float, float] | None:
    """A pose in the largest navigable component, in a living room or hallway if possible,
    at least start_clearance from obstacles; None if there is no such cell."""
    labels = grid.component_labels()
    if labels.max() == 0:
        return None
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    main = labels == int(np.argmax(sizes))
    clear = cv2.distanceTransform(grid.free.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * grid.resolution
    ok = main & (clear - 0.5 * grid.resolution >= cfg.start_clearance)
    order = sorted(range(len(house.rooms)), key=lambda i: (house.rooms[i].type not in ("living_room", "hallway"),
                                                           float(rng.random())))
    for i in order:
        ii, jj = np.nonzero(ok & masks[i])
        if len(ii):
            k = int(rng.integers(len(ii)))
            x, y = grid.to_world(int(ii[k]), int(jj[k]))
            yaw = float(rng.uniform(-math.pi, math.pi))
            return round(x, 4), round(y, 4), round(yaw, 4)
    return None


def _bad_rooms(house: House, grid: NavGrid, masks: list[np.ndarray], cfg: GeneratorConfig) -> list[int]:
    """Indices of rooms breaking rule 2 or holding a goal object breaking rule 3."""
    comp = grid.component_mask(house.start[0], house.start[1])
    bad = []
    for i, m in enumerate(masks):
        nav = int(np.count_nonzero(grid.navigable & m))
        reach = int(np.count_nonzero(comp & m))
        if reach == 0 or reach < cfg.min_room_reachable_fraction * nav:
            bad.append(i)
    index = {r.id: i for i, r in enumerate(house.rooms)}
    for o in house.objects:
        if o.is_goal and index[o.room_id] not in bad:
            if not np.any(grid.within_of_object(o, cfg.goal_reach) & comp):
                bad.append(index[o.room_id])
    return sorted(bad)


def check_connectivity(house: House, config: GeneratorConfig | None = None) -> None:
    """Raise HouseError unless the house passes the connectivity rule (module docstring)."""
    cfg = config or GeneratorConfig()
    grid = build_navgrid(house, resolution=cfg.grid_resolution, robot_radius=cfg.robot_radius,
                         robot_height=cfg.robot_height)
    if not grid.is_navigable(house.start[0], house.start[1]):
        raise HouseError(f"house {house.id}: start {house.start[:2]} is not navigable")
    bad = _bad_rooms(house, grid, _room_masks(house, grid), cfg)
    if bad:
        raise HouseError(f"house {house.id}: rooms not (fully) reachable from the start or holding an "
                         f"unreachable goal object: {', '.join(house.rooms[i].id for i in bad)}")


def _furnish(layout: Layout, i: int, rng: np.random.Generator, cfg: GeneratorConfig) -> list[Item] | None:
    room = layout.rooms[i]
    for _ in range(cfg.furnish_attempts):
        items = furnish_room(room.type, room.rect, layout.door_intervals(i), cfg, rng)
        if items is not None:
            return items
    return None


def generate_house(seed: int, config: GeneratorConfig | None = None) -> House:
    """A furnished house from a seed (>= 0); deterministic for a given seed and config.

    Raises ValueError for a bad seed or config and HouseError when no house passing the
    connectivity rule was found in `max_attempts` layouts."""
    cfg = config or GeneratorConfig()
    cfg.validate()
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    base = np.random.default_rng(seed)
    n = cfg.n_rooms if cfg.n_rooms is not None else int(base.integers(cfg.min_rooms, cfg.max_rooms + 1))
    house_id = f"gen-{seed:05d}"
    for attempt in range(cfg.max_attempts):
        rng = np.random.default_rng([seed, attempt])
        layout = plan_layout(n, rng, cfg)
        if layout is None:
            continue
        furniture = [_furnish(layout, i, rng, cfg) for i in range(len(layout.rooms))]
        if any(f is None for f in furniture):
            log.debug("seed %d attempt %d: a room's essential furniture does not fit", seed, attempt)
            continue
        source = {"generator": {"seed": seed, "attempt": attempt, "n_rooms": n, "config": config_to_dict(cfg)}}
        for _round in range(cfg.furnish_attempts):
            house = _assemble(house_id, layout, furniture, cfg, (0.0, 0.0, 0.0), source)  # type: ignore[arg-type]
            grid = build_navgrid(house, resolution=cfg.grid_resolution, robot_radius=cfg.robot_radius,
                                 robot_height=cfg.robot_height)
            masks = _room_masks(house, grid)
            start = _choose_start(house, grid, masks, rng, cfg)
            if start is None:
                break
            house = _assemble(house_id, layout, furniture, cfg, start, source)  # type: ignore[arg-type]
            bad = _bad_rooms(house, grid, masks, cfg)
            if not bad:
                return house
            log.debug("seed %d attempt %d: refurnishing rooms %s", seed, attempt, bad)
            for i in bad:
                furniture[i] = _furnish(layout, i, rng, cfg)
            if any(f is None for f in furniture):
                break
    raise HouseError(f"generator: no connected house for seed {seed} ({n} rooms) in {cfg.max_attempts} attempts")
