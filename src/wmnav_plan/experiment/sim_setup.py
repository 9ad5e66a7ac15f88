"""Building the simulated episode of a RunConfig: the house, the goal, the env and the stack."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from wmnav_plan.errors import UserError
from wmnav_plan.interfaces import CameraSpec
from wmnav_plan.policy.stack import StackConfig

from .run_config import RunConfig
from .sim_episode import EpisodeSpec


class SetupError(UserError):
    """The episode cannot be set up (e.g. no reachable goal); the message says why."""


def make_house(cfg: RunConfig):
    from wmnav_sim.house.generator import GeneratorConfig, generate_house
    from wmnav_sim.house.io import load_house

    if cfg.house:
        return load_house(cfg.house)
    return generate_house(cfg.house_seed, GeneratorConfig(n_rooms=cfg.rooms or None))


def make_episode(cfg: RunConfig) -> EpisodeSpec:
    """The house, a reachable goal category (cfg.goal, or drawn with cfg.seed) and d0."""
    from wmnav_sim.episodes.measures import HouseGoals
    from wmnav_sim.house.model import GOAL_CATEGORIES

    house = make_house(cfg)
    goals = HouseGoals(house)
    if cfg.goal:
        if cfg.goal not in GOAL_CATEGORIES:
            raise SetupError(f"unknown goal category {cfg.goal!r}; known: {', '.join(GOAL_CATEGORIES)}")
        if cfg.goal not in house.goal_categories():
            raise SetupError(f"house {house.id} has no {cfg.goal} (it has: {', '.join(house.goal_categories())})")
        category = cfg.goal
        if not goals.index(category).reachable:
            raise SetupError(f"house {house.id}: no {category} is reachable from the start")
    else:
        reachable = [c for c in house.goal_categories() if goals.index(c).reachable]
        if not reachable:
            raise SetupError(f"house {house.id}: no goal category is reachable from the start")
        category = reachable[int(np.random.default_rng(cfg.seed).integers(len(reachable)))]
    d0 = goals.index(category).distance_to_goal(house.start[0], house.start[1])
    scene = cfg.house or f"gen:{cfg.house_seed}"
    return EpisodeSpec(house, tuple(house.start), category, episode_id="0", scene_id=scene, geodesic_distance=d0)


def make_env(cfg: RunConfig):
    from wmnav_sim.env import SIM_PRESETS, SimEnv

    return SimEnv(replace(SIM_PRESETS[cfg.sim], camera=CameraSpec(width=cfg.width, height=cfg.height), seed=cfg.seed))


def stack_config(cfg: RunConfig) -> StackConfig:
    return StackConfig(executor=cfg.executor)
