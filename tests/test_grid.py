"""The one grid frame and polyline helper (wmnav_plan.grid), and the maps that use it."""

import math

import numpy as np
import pytest

from wmnav_plan.grid import GridFrame, densify, polyline_length
from wmnav_plan.interfaces import RobotSpec
from wmnav_plan.perception.occupancy import OccupancyConfig, OccupancyMap
from wmnav_plan.planning.gridmap import GridMap
from wmnav_plan.world_model.cvm import CuriosityValueMap
from wmnav_sim.house.navgrid import build_navgrid
from wmnav_sim.world.demo_house import demo_house


def test_cell_and_world_round_trip():
    f = GridFrame((-1.25, 2.5), 0.05)
    assert f.to_cell(-1.25, 2.5) == (0, 0)
    assert f.to_cell(-1.2500001, 2.5) == (0, -1)
    assert f.to_world(0, 0) == pytest.approx((-1.225, 2.525))
    for i, j in [(0, 0), (3, 7), (-4, 11), (120, -3)]:
        assert f.to_cell(*f.to_world(i, j)) == (i, j)
    ii, jj = np.array([0, 3, -4]), np.array([0, 7, 11])
    xs, ys = f.centres(ii, jj)
    ci, cj = f.cells(xs, ys)
    assert ci.dtype == np.int64 and (ci == ii).all() and (cj == jj).all()


def test_every_map_places_its_cells_with_the_frame():
    occ = OccupancyMap.from_layout(np.zeros((10, 20), np.int8), (1.0, -2.0))
    cvm = CuriosityValueMap(centre=(0.3, 0.7))
    grid = GridMap(np.zeros((10, 20), bool), 0.05, (1.0, -2.0))
    nav = build_navgrid(demo_house())
    for m in (occ, cvm, grid, nav):
        assert isinstance(m.frame, GridFrame)
        assert m.frame.origin == m.origin and m.frame.resolution == m.resolution
        assert m.to_cell(*m.to_world(4, 5)) == (4, 5)
    with pytest.raises(RuntimeError, match="integrate a view first"):
        OccupancyMap().to_cell(0.0, 0.0)


def test_densify_keeps_the_vertices_and_bounds_the_gaps():
    rng = np.random.default_rng(1)
    for _ in range(50):
        path = rng.uniform(-3, 3, (int(rng.integers(2, 6)), 2))
        spacing = float(rng.uniform(0.05, 0.7))
        d = densify(path, spacing)
        gaps = np.hypot(*np.diff(d, axis=0).T)
        assert gaps.max() <= spacing + 1e-12
        assert polyline_length(d) == pytest.approx(polyline_length(path))
        # every vertex is kept (to rounding: a + 1.0 (b - a))
        for v in path:
            assert (np.abs(d - v).max(axis=1) < 1e-12).any()
    assert densify(np.array([[1.0, 2.0]]), 0.1).shape == (1, 2)
    assert polyline_length(np.zeros((1, 2))) == 0.0
    assert polyline_length([(0.0, 0.0), (3.0, 4.0)]) == pytest.approx(5.0)


def test_robot_spec_is_the_source_of_the_sizes():
    r = RobotSpec()
    assert OccupancyConfig().robot_radius == r.radius
    assert OccupancyConfig().obstacle_max_height == pytest.approx(r.height + 0.1)
    assert math.isclose(build_navgrid(demo_house()).robot_radius, r.radius)
