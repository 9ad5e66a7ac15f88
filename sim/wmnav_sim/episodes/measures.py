"""Ground-truth ObjectNav measures (for episode generation and evaluation, never the agent).

Goal set: for a category, the *goal region* is every navigable cell of the house's start
component whose centre is within `goal_radius` (1.0 m) of the footprint of an instance of
that category (`NavGrid.within_of_object`) and has it in sight: the straight segment to the
nearest point of the footprint crosses no wall or other blocking object
(`viewpoints.in_sight`), so a cell behind a wall does not count as near the object. This is
the full set the subsampled view points of the episodes file are drawn from.

- distance_to_goal(x, y): geodesic (16-neighbour grid, see `navgrid`) from (x, y) to the
  nearest goal-region cell; 0 inside the region. The position is looked up in its grid
  cell. If that cell has no finite distance (off the navigable grid, e.g. a robot slightly
  penetrating a wall or a piece of furniture, or in a crumb of free space not connected to
  the start), the nearest cell with a finite distance within `snap_distance` (0.3 m) is
  used instead (its distance, nothing added). Beyond that the Euclidean distance to the
  nearest goal-region cell centre is returned (a lower bound; a robot on the floor should
  never get there).
- success(stopped, x, y), Habitat's rule: stop called and distance_to_goal <=
  success_distance. The goal region already extends 1.0 m from the object, so the default
  success_distance of 0.1 m (Habitat's value) means "stopped within about 1.0 m of a goal
  object's footprint" (plus at most 0.1 m of grid path).
- lenient_success(x, y), WMNav's rule: the same range test at the end of the episode,
  whether or not stop was called.
- path_length, spl, soft_spl: see `wmnav_plan.metrics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from wmnav_plan.interfaces import CameraSpec, RobotSpec
from wmnav_plan.metrics import soft_spl, spl
from wmnav_sim.house.model import GOAL_CATEGORIES, House, HouseError, HouseObject
from wmnav_sim.house.navgrid import NavGrid, build_navgrid

from .model import EpisodeError
from .viewpoints import in_sight, sight_obstacles, structure_mask, wall_segments


@dataclass(frozen=True)
class MeasureConfig:
    success_distance: float = 0.1
    """Habitat success distance beyond the goal region, metres."""
    goal_radius: float = 1.0
    """Goal region: navigable cells within this distance of an instance footprint (and with
    it in sight), metres."""
    snap_distance: float = 0.3
    """Largest distance to look for a reachable cell for an off-grid position, metres."""
    start_snap: float = 0.25
    """If the house start is not navigable, use the nearest navigable cell this near, metres."""
    resolution: float = 0.05
    """Nav-grid cell size, metres."""
    robot_radius: float = RobotSpec().radius
    """Robot footprint radius for the nav grid, metres."""
    robot_height: float = RobotSpec().height
    """Objects whose bottom is below this block the robot, metres."""
    eye_height: float = CameraSpec().height_m
    """Camera height for the in-sight test of the goal region, metres."""


def measure_config_for(meta: dict, success_distance: float = 0.1) -> MeasureConfig:
    """The MeasureConfig matching a dataset's generator settings (`Dataset.meta`, the
    file's wmnav.meta): its goal radius and grid/robot sizes, defaults where absent."""
    cfg = meta.get("config", {}) if isinstance(meta, dict) else {}
    base = MeasureConfig(success_distance=success_distance)
    keys = ("goal_radius", "resolution", "robot_radius", "robot_height", "eye_height")
    return replace(base, **{k: float(cfg[k]) for k in keys if isinstance(cfg.get(k), (int, float))})


def start_component(grid: NavGrid, house: House, snap: float = 0.25) -> np.ndarray:
    """bool (H, W): navigable cells connected to the house start. Raises HouseError if no
    navigable cell lies within `snap` metres of the start."""
    x, y = house.start[0], house.start[1]
    if not grid.is_navigable(x, y):
        p = grid.nearest_navigable(x, y, snap)
        if p is None:
            raise HouseError(f"house {house.id}: start ({x:.2f}, {y:.2f}) is not navigable "
                             f"(no navigable cell within {snap} m)")
        x, y = p
    return grid.component_mask(x, y)


def path_length(positions: np.ndarray | list) -> float:
    """Sum of the straight step lengths between consecutive (x, y[, ...]) positions, metres
    (only x and y are used)."""
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] < 2:
        raise ValueError(f"positions must be an (N, 2+) array, got shape {p.shape}")
    if len(p) < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))))


def _cell_centres(grid: NavGrid, mask: np.ndarray) -> np.ndarray:
    """(N, 2) world (x, y) of the centres of the True cells of mask, metres."""
    ii, jj = np.nonzero(mask)
    return np.stack([grid.origin[0] + (jj + 0.5) * grid.resolution,
                     grid.origin[1] + (ii + 0.5) * grid.resolution], axis=1)


@dataclass(frozen=True)
class EpisodeMeasures:
    distance_to_goal: float
    """Geodesic to the goal region at the end, metres."""
    success: bool
    """Habitat rule: stopped within the success distance."""
    lenient_success: bool
    """WMNav rule: within the success distance at the end, stopped or not."""
    path_length: float
    """Driven length, metres."""
    spl: float
    """Habitat SPL."""
    soft_spl: float
    """Habitat soft SPL."""
    lenient_spl: float
    """SPL with the lenient success."""


class GoalIndex:
    """Distance field to the goal region of one category in one house; build once.

    Instances whose region has no cell connected to the start are `unreachable` and are
    not goals. `grid`, `component` (`start_component`) and `structure`
    (`viewpoints.structure_mask`) may be passed in to share them between categories."""

    def __init__(self, house: House, category: str, config: MeasureConfig | None = None,
                 grid: NavGrid | None = None, component: np.ndarray | None = None,
                 structure: np.ndarray | None = None) -> None:
        if category not in GOAL_CATEGORIES:
            raise EpisodeError(f"unknown goal category {category!r} (known: {', '.join(GOAL_CATEGORIES)})")
        self.house = house
        self.category = category
        self.config = config or MeasureConfig()
        c = self.config
        self.grid = grid or build_navgrid(house, c.resolution, c.robot_radius, c.robot_height)
        self.component = start_component(self.grid, house, c.start_snap) if component is None else component
        self.instances: tuple[HouseObject, ...] = house.objects_of(category)
        self.structure = structure_mask(house, self.grid) if structure is None else structure
        self.walls = wall_segments(house)
        """The walls' centre lines (`viewpoints.wall_segments`): no sight line crosses one."""
        self.regions: dict[str, np.ndarray] = {}
        """Goal region of each reachable instance."""
        self.obstacles: dict[str, np.ndarray] = {}
        """`sight_obstacles` of each reachable instance."""
        unreachable = []
        for obj in self.instances:
            obstacles = sight_obstacles(self.grid, self.structure, house, obj, c.eye_height)
            region = self.grid.within_of_object(obj, c.goal_radius) & self.component
            region = in_sight(self.grid, obj, region, obstacles, self.walls)
            if region.any():
                self.regions[obj.id] = region
                self.obstacles[obj.id] = obstacles
            else:
                unreachable.append(obj.id)
        self.unreachable: tuple[str, ...] = tuple(unreachable)
        self.instance_fields: dict[str, np.ndarray] = {
            oid: self.grid.distance_field(r) for oid, r in self.regions.items()}
        shape = self.grid.shape
        self.region = np.zeros(shape, dtype=bool)
        self.field = np.full(shape, np.inf)
        for oid, r in self.regions.items():
            self.region |= r
            np.minimum(self.field, self.instance_fields[oid], out=self.field)
        if self.region.any():
            # distance from every cell centre to the nearest goal-region cell centre
            self.euclid_field = cv2.distanceTransform((~self.region).astype(np.uint8), cv2.DIST_L2,
                                                      cv2.DIST_MASK_PRECISE).astype(float) * self.grid.resolution
        else:
            self.euclid_field = np.full(shape, np.inf)
        self._region_xy = _cell_centres(self.grid, self.region)

    @property
    def reachable(self) -> bool:
        """Whether any instance can be reached from the start."""
        return bool(self.regions)

    def _cell(self, x: float, y: float) -> tuple[int, int] | None:
        """The cell to read distances from (see module docstring), or None for the fallback."""
        g = self.grid
        i, j = g.to_cell(x, y)
        if g.in_bounds(i, j) and math.isfinite(self.field[i, j]):
            return i, j
        r = int(math.ceil(self.config.snap_distance / g.resolution))
        i0, i1 = max(i - r, 0), min(i + r + 1, g.shape[0])
        j0, j1 = max(j - r, 0), min(j + r + 1, g.shape[1])
        if i0 >= i1 or j0 >= j1:
            return None
        ii, jj = np.nonzero(np.isfinite(self.field[i0:i1, j0:j1]))
        if len(ii) == 0:
            return None
        ii, jj = ii + i0, jj + j0
        cx = g.origin[0] + (jj + 0.5) * g.resolution
        cy = g.origin[1] + (ii + 0.5) * g.resolution
        d = np.hypot(cx - x, cy - y)
        k = int(np.argmin(d))
        if d[k] > self.config.snap_distance:
            return None
        return int(ii[k]), int(jj[k])

    def distance_to_goal(self, x: float, y: float) -> float:
        """Geodesic from world (x, y) to the goal region, metres (module docstring)."""
        cell = self._cell(x, y)
        if cell is not None:
            return float(self.field[cell])
        return self.euclidean_to_goal(x, y)

    def euclidean_to_goal(self, x: float, y: float) -> float:
        """Straight-line distance from world (x, y) to the nearest goal-region cell centre, m."""
        if len(self._region_xy) == 0:
            return math.inf
        return float(np.min(np.hypot(self._region_xy[:, 0] - x, self._region_xy[:, 1] - y)))

    def closest_goal(self, x: float, y: float) -> str | None:
        """Id of the instance nearest by geodesic (by Euclidean distance in the fallback case);
        None if no instance is reachable."""
        if not self.regions:
            return None
        cell = self._cell(x, y)
        if cell is not None:
            return min(self.instance_fields, key=lambda oid: (self.instance_fields[oid][cell], oid))
        best, best_d = None, math.inf
        for oid, r in self.regions.items():
            xy = _cell_centres(self.grid, r)
            d = float(np.min(np.hypot(xy[:, 0] - x, xy[:, 1] - y)))
            if d < best_d:
                best, best_d = oid, d
        return best

    def success(self, stopped: bool, x: float, y: float) -> bool:
        """Habitat success: stop called and distance_to_goal <= success_distance."""
        return bool(stopped) and self.lenient_success(x, y)

    def lenient_success(self, x: float, y: float) -> bool:
        """WMNav success: within success_distance of the goal region, stopped or not."""
        return self.distance_to_goal(x, y) <= self.config.success_distance

    def measure(self, d0: float, positions: np.ndarray | list, stopped: bool) -> EpisodeMeasures:
        """All end-of-episode measures for a driven path (world (x, y) rows, the last one is
        where the episode ended) and its start-to-goal geodesic d0 (metres, > 0)."""
        p = np.asarray(positions, dtype=float)
        x, y = float(p[-1, 0]), float(p[-1, 1])
        dist = self.distance_to_goal(x, y)
        length = path_length(p)
        ok, lenient = self.success(stopped, x, y), self.lenient_success(x, y)
        return EpisodeMeasures(distance_to_goal=dist, success=ok, lenient_success=lenient, path_length=length,
                               spl=spl(ok, d0, length), soft_spl=soft_spl(dist, d0, length),
                               lenient_spl=spl(lenient, d0, length))


@dataclass
class HouseGoals:
    """GoalIndex per category of one house, sharing one nav grid (built lazily per category)."""

    house: House
    config: MeasureConfig = field(default_factory=MeasureConfig)
    """Grid and goal-region settings."""
    _grid: NavGrid | None = field(default=None, init=False, repr=False)
    _component: np.ndarray | None = field(default=None, init=False, repr=False)
    _structure: np.ndarray | None = field(default=None, init=False, repr=False)
    _index: dict[str, GoalIndex] = field(default_factory=dict, init=False, repr=False)

    @property
    def grid(self) -> NavGrid:
        if self._grid is None:
            c = self.config
            self._grid = build_navgrid(self.house, c.resolution, c.robot_radius, c.robot_height)
        return self._grid

    @property
    def component(self) -> np.ndarray:
        if self._component is None:
            self._component = start_component(self.grid, self.house, self.config.start_snap)
        return self._component

    @property
    def structure(self) -> np.ndarray:
        if self._structure is None:
            self._structure = structure_mask(self.house, self.grid)
        return self._structure

    def index(self, category: str) -> GoalIndex:
        if category not in self._index:
            self._index[category] = GoalIndex(self.house, category, self.config, self.grid, self.component,
                                              self.structure)
        return self._index[category]
