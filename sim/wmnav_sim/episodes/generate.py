"""Sampling ObjectNav episodes in houses, with Habitat's filters.

Per house (its own generator, seeded from (config.seed, crc32(scene_id)), so a house's
episodes do not depend on the other houses in the list):
1. Nav grid and the navigable component of the house start (`measures.start_component`).
2. Goal categories: `config.categories` (default all `GOAL_CATEGORIES`) that the house has;
   per category a `GoalIndex` (goal region = navigable cells of the start component within
   1.0 m of an instance). A category is usable when some start-component cell has a
   geodesic in [min_geodesic, max_geodesic] to it.
3. `per_house` episode slots, categories assigned round-robin in a freshly shuffled order
   each round (counts differ by at most one).
4. Per slot: a start cell drawn uniformly from the start-component cells in the geodesic
   range (equivalent to Habitat's rejection sampling of the range), yaw uniform in
   [-pi, pi); if geodesic / euclidean < near_straight_ratio it is kept only with
   probability near_straight_keep_prob, else redrawn (at most max_tries draws). A start whose
   robot footprint (robot_radius + start_clearance) touches a physics obstacle
   (`wmnav_sim.world.footprints`: the wall boxes and object proxies the simulator builds) is
   redrawn too: the grid's cell-centre test can be half a cell optimistic at wall ends.
Euclidean distance = straight line to the nearest goal-region cell centre. Houses with no
usable category are skipped and listed in `Dataset.skipped` (other warnings in
`Dataset.notes`); both are also logged at DEBUG level.
"""

from __future__ import annotations

import logging
import math
import zlib
from dataclasses import asdict, dataclass

import numpy as np

from wmnav_plan.interfaces import CameraSpec, RobotSpec

from wmnav_sim.house.model import GOAL_CATEGORIES, House, HouseError

from wmnav_sim.world.footprints import PhysicsFootprints

from .measures import HouseGoals, MeasureConfig
from .model import Dataset, Episode, EpisodeError, Goal, goals_key
from .viewpoints import sample_view_points

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EpisodeConfig:
    per_house: int = 10
    """Episodes to sample per house."""
    min_geodesic: float = 1.0
    """Shortest allowed start-to-goal geodesic, metres."""
    max_geodesic: float = 30.0
    """Longest allowed start-to-goal geodesic, metres."""
    near_straight_ratio: float = 1.1
    """Episodes with geodesic / euclidean below this are "near-straight"."""
    near_straight_keep_prob: float = 0.1
    """Probability of keeping a near-straight episode (Habitat rejects most of them)."""
    max_tries: int = 100
    """Start draws per episode slot before giving up on it."""
    categories: tuple[str, ...] | None = None
    """Goal categories to use (those the house has); None = all GOAL_CATEGORIES."""
    seed: int = 0
    """Seed of all sampling."""
    resolution: float = 0.05
    """Nav-grid cell size, metres."""
    robot_radius: float = RobotSpec().radius
    """Robot radius for the nav grid, metres."""
    robot_height: float = RobotSpec().height
    """Robot height (objects with a lower bottom block it), metres."""
    start_clearance: float = 0.01
    """Least gap between the robot's footprint at a start and any physics obstacle, metres."""
    goal_radius: float = 1.0
    """View points / goal region: within this distance of an instance footprint, metres."""
    eye_height: float = CameraSpec().height_m
    """Camera height for the in-sight test of view points and the goal region, metres."""
    view_point_spacing: float = 0.25
    """Lattice spacing for subsampling view points, metres."""
    max_view_points: int = 50
    """Most view points kept per instance."""

    def __post_init__(self) -> None:
        if self.categories is not None:
            object.__setattr__(self, "categories", tuple(self.categories))
            unknown = [c for c in self.categories if c not in GOAL_CATEGORIES]
            if unknown:
                raise EpisodeError(f"unknown goal categor{'y' if len(unknown) == 1 else 'ies'} "
                                   f"{', '.join(map(repr, unknown))} (known: {', '.join(GOAL_CATEGORIES)})")
            if not self.categories:
                raise EpisodeError("empty category list")
        if self.per_house < 1 or self.max_tries < 1 or self.max_view_points < 1:
            raise EpisodeError("per_house, max_tries and max_view_points must be >= 1")
        if not (0.0 <= self.min_geodesic < self.max_geodesic):
            raise EpisodeError(f"bad geodesic range [{self.min_geodesic}, {self.max_geodesic}]")
        if not (0.0 <= self.near_straight_keep_prob <= 1.0):
            raise EpisodeError("near_straight_keep_prob must be in [0, 1]")
        if self.start_clearance < 0.0:
            raise EpisodeError(f"start_clearance must be >= 0, got {self.start_clearance}")
        if min(self.resolution, self.robot_radius, self.robot_height, self.eye_height, self.goal_radius,
               self.view_point_spacing) <= 0.0:
            raise EpisodeError("resolution, robot size, goal radius and view-point spacing must be > 0")

    def measure_config(self) -> MeasureConfig:
        """The grid and goal-region settings the measures must use for these episodes."""
        return MeasureConfig(goal_radius=self.goal_radius, resolution=self.resolution,
                             robot_radius=self.robot_radius, robot_height=self.robot_height,
                             eye_height=self.eye_height)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["categories"] = None if self.categories is None else list(self.categories)
        return d


def house_rng(seed: int, scene_id: str) -> np.random.Generator:
    """The sampling generator of one house."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(scene_id.encode("utf-8"))])


def generate_episodes(houses: list[tuple[str, House]], config: EpisodeConfig | None = None) -> Dataset:
    """Episodes for (scene_id, house) pairs; see the module docstring. Raises EpisodeError
    for duplicate scene ids. Skipped houses are in `Dataset.skipped` (and logged)."""
    config = config or EpisodeConfig()
    ids = [sid for sid, _ in houses]
    dup = sorted({s for s in ids if ids.count(s) > 1})
    if dup:
        raise EpisodeError(f"duplicate scene ids: {', '.join(dup)}")
    ds = Dataset(episodes=[], goals={}, meta={"config": config.to_dict()})
    for scene_id, house in houses:
        try:
            _house_episodes(ds, scene_id, house, config)
        except HouseError as e:
            ds.skipped[scene_id] = str(e)
        if scene_id in ds.skipped:
            log.debug("skipping %s: %s", scene_id, ds.skipped[scene_id])
    for note in ds.notes:
        log.debug("%s", note)
    return ds


def _house_episodes(ds: Dataset, scene_id: str, house: House, config: EpisodeConfig) -> None:
    rng = house_rng(config.seed, scene_id)
    wanted = config.categories or GOAL_CATEGORIES
    present = [c for c in wanted if c in house.goal_categories()]
    if not present:
        ds.skipped[scene_id] = f"house {house.id} has no goal object of {', '.join(wanted)}"
        return
    hg = HouseGoals(house, config.measure_config())
    _ = hg.component  # raises HouseError when the start is not navigable
    usable: dict[str, np.ndarray] = {}
    for cat in present:
        idx = hg.index(cat)
        for oid in idx.unreachable:
            ds.notes.append(f"{scene_id}: {cat} {oid} is not reachable from the start")
        f = idx.field
        cells = np.flatnonzero(hg.component & (f >= config.min_geodesic) & (f <= config.max_geodesic))
        if len(cells):
            usable[cat] = cells
        elif idx.reachable:
            ds.notes.append(f"{scene_id}: no start within [{config.min_geodesic}, {config.max_geodesic}] m of a {cat}")
    if not usable:
        ds.skipped[scene_id] = (f"house {house.id}: no goal category reachable from the start within "
                                f"[{config.min_geodesic}, {config.max_geodesic}] m (has {', '.join(present)})")
        return
    cats = list(usable)
    for cat in cats:
        idx = hg.index(cat)
        goals = []
        for obj in idx.instances:
            if obj.id not in idx.regions:
                continue
            vps = sample_view_points(hg.grid, obj, idx.regions[obj.id], idx.obstacles[obj.id],
                                     config.view_point_spacing, config.max_view_points)
            if not vps:
                ds.notes.append(f"{scene_id}: {cat} {obj.id} has no view point with a line of sight")
            goals.append(Goal(object_id=obj.id, object_category=cat, object_name=obj.source_type or obj.id,
                              position=tuple(float(v) for v in obj.center), view_points=vps))
        ds.goals[goals_key(scene_id, cat)] = tuple(goals)
    slots: list[str] = []
    while len(slots) < config.per_house:
        slots.extend(cats[k] for k in rng.permutation(len(cats)))
    w = hg.grid.shape[1]
    physics = PhysicsFootprints(house, config.robot_height)
    reach = config.robot_radius + config.start_clearance
    rejected = 0
    for k, cat in enumerate(slots[:config.per_house]):
        idx = hg.index(cat)
        cells = usable[cat]
        for _ in range(config.max_tries):
            c = int(cells[rng.integers(len(cells))])
            i, j = divmod(c, w)
            geo = float(idx.field[i, j])
            euc = float(idx.euclid_field[i, j])
            if geo / max(euc, 1e-9) < config.near_straight_ratio and rng.random() >= config.near_straight_keep_prob:
                continue
            x, y = hg.grid.to_world(i, j)
            if physics.overlapping(x, y, reach):
                rejected += 1
                continue
            yaw = float(rng.uniform(-math.pi, math.pi))
            ds.episodes.append(Episode(
                episode_id=str(len(ds.episodes)), scene_id=scene_id, start=(x, y, yaw), object_category=cat,
                geodesic_distance=geo, euclidean_distance=euc,
                closest_goal_object_id=idx.closest_goal(x, y) or ""))
            break
        else:
            ds.notes.append(f"{scene_id}: slot {k} ({cat}): no start passed the near-straight and physics "
                            f"filters in {config.max_tries} tries")
    if rejected:
        log.debug("%s: %d start draws touched a physics obstacle and were redrawn", scene_id, rejected)
