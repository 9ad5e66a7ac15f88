"""Episode starts are valid in the physics world, not only on the ground-truth grid.

The grid tests cell centres, which can be half a cell optimistic at a wall's end: on the
shared houses an accepted start put the robot 0.17 m from a wall corner (radius 0.18) and every
agent's episode ended in `setup_error`. The generator now checks each start against the
physics footprints (`wmnav_sim.world.footprints`); these tests check them against pybullet.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from wmnav_plan.interfaces import CameraSpec, RobotSpec
from wmnav_sim.env import SimConfig, SimEnv
from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
from wmnav_sim.house.io import load_house
from wmnav_sim.house.model import HouseError
from wmnav_sim.house.shipped import PREFIX, shipped_names
from wmnav_sim.world.footprints import PhysicsFootprints

ROBOT = RobotSpec()
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "procthor" / "houses"
HOUSES = [pytest.param(PREFIX + n, id=n) for n in shipped_names()] + [
    pytest.param(str(f), id=f"shared-{f.stem}", marks=pytest.mark.slow) for f in sorted(SHARED.glob("h*.json"))]


@pytest.fixture(scope="module")
def env():
    with SimEnv(SimConfig(camera=CameraSpec(width=32, height=24))) as e:
        yield e


@pytest.mark.parametrize("ref", HOUSES)
def test_every_generated_start_is_free_in_the_physics(ref, env):
    try:
        house = load_house(ref)
    except HouseError:  # rejected by the importer (no reachable goal): no episodes to check
        assert "shared" in ref or not ref.startswith(PREFIX)
        return
    ds = generate_episodes([(ref, house)], EpisodeConfig(per_house=12, seed=3))
    assert ds.episodes or ref in ds.skipped
    physics = PhysicsFootprints(house, ROBOT.height)
    for e in ds.episodes:
        assert physics.clearance(e.start[0], e.start[1]) > ROBOT.radius, (e.episode_id, e.start)
        env.reset(house, start=e.start)  # raises HouseError when the robot overlaps a body


def test_footprints_contain_every_physics_contact(env):
    """Robot placements pybullet finds in collision are all flagged by the footprints (they
    are conservative), and free placements far from every footprint are free in pybullet."""
    house = load_house("procthor:h0024")
    physics = PhysicsFootprints(house, ROBOT.height)
    rng = np.random.default_rng(0)
    xmin, ymin, xmax, ymax = house.bounds()
    flagged_only = hit = checked = 0
    # points near wall ends and object corners, where grid and physics disagree
    anchors = [pt for w in house.walls for pt in (w.p0, w.p1)] + [c for o in house.objects for c in o.footprint()]
    for ax, ay in anchors:
        for _ in range(3):
            r, t = rng.uniform(0.1, 0.3), rng.uniform(-math.pi, math.pi)
            x, y = ax + r * math.cos(t), ay + r * math.sin(t)
            if not (xmin < x < xmax and ymin < y < ymax):
                continue
            try:
                env.reset(house, start=(x, y, 0.0))
                collides = False
            except HouseError as e:
                if "outside every room" in str(e):
                    continue
                collides = True
            checked += 1
            flagged = bool(physics.overlapping(x, y, ROBOT.radius))
            assert flagged or not collides, (x, y)
            hit += collides
            flagged_only += flagged and not collides
    assert checked > 100 and hit > 20
    assert flagged_only < 0.5 * checked  # conservative, not everything


def test_generator_redraws_a_start_touching_a_wall_end(monkeypatch):
    """A start the grid accepts but whose disc touches a physics wall box is redrawn."""
    house = load_house("procthor:h0024")
    base = generate_episodes([("h", house)], EpisodeConfig(per_house=6, seed=1))
    bad = base.episodes[0].start
    real = PhysicsFootprints.overlapping

    def fake(self, x, y, radius):  # pretend the first drawn start touches a wall
        return ["wall|fake"] if (x, y) == bad[:2] else real(self, x, y, radius)

    monkeypatch.setattr(PhysicsFootprints, "overlapping", fake)
    again = generate_episodes([("h", house)], EpisodeConfig(per_house=6, seed=1))
    assert len(again.episodes) == 6 and bad[:2] not in [e.start[:2] for e in again.episodes]
