"""Building the simulated episode of an ExperimentConfig: the house, the goal, the env. `run`
and `eval` build their env here, the same way: the simulator section (its build seed sets the
house's colours) with the config's camera and robot; each episode's seed only reseeds the
noise at reset."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from wmnav_plan.errors import UserError

from .config import ExperimentConfig
from .sim_episode import EpisodeSpec


log = logging.getLogger(__name__)


class SetupError(UserError):
    """The episode cannot be set up (e.g. no reachable goal); the message says why."""


def episode_seed(episode_id: str) -> int:
    """The seed of a dataset's episode: a function of its episode_id only (never of the worker)."""
    import zlib

    return zlib.crc32(str(episode_id).encode("utf-8")) & 0x7FFFFFFF or 1


def make_house(cfg: ExperimentConfig):
    from wmnav_sim.house.generator import GeneratorConfig, generate_house
    from wmnav_sim.house.io import load_house

    e = cfg.episodes
    if e.house:
        return load_house(e.house)
    return generate_house(e.house_seed, GeneratorConfig(n_rooms=e.rooms or None))


def spec_of(ep, house) -> EpisodeSpec:
    """The EpisodeSpec of a dataset episode (wmnav_sim.episodes.Episode) in its house."""
    return EpisodeSpec(house, tuple(ep.start), ep.object_category, ep.episode_id, ep.scene_id, ep.geodesic_distance)


def make_episode(cfg: ExperimentConfig) -> tuple[EpisodeSpec, int]:
    """The one episode of the config and its seed: the dataset's episode `episode_id` (its
    seed derived from the id, as under eval), else the house's start with a reachable goal
    category (episodes.goal, or drawn with episodes.seed) and that seed."""
    e = cfg.episodes
    if e.dataset:
        pairs, _ = load_episodes(cfg)
        pick = [(ep, h) for ep, h in pairs if not e.episode_id or ep.episode_id == e.episode_id]
        if not pick:
            raise SetupError(f"{e.dataset}: no episode {e.episode_id!r} among the selected ones")
        ep, house = pick[0]
        return spec_of(ep, house), episode_seed(ep.episode_id)
    from wmnav_sim.episodes.measures import HouseGoals

    house = make_house(cfg)
    goals = HouseGoals(house)
    if e.goal:
        if e.goal not in house.goal_categories():
            raise SetupError(f"house {house.id} has no {e.goal} (it has: {', '.join(house.goal_categories())})")
        category = e.goal
        if not goals.index(category).reachable:
            raise SetupError(f"house {house.id}: no {category} is reachable from the start")
    else:
        reachable = [c for c in house.goal_categories() if goals.index(c).reachable]
        if not reachable:
            raise SetupError(f"house {house.id}: no goal category is reachable from the start")
        category = reachable[int(np.random.default_rng(e.seed).integers(len(reachable)))]
    d0 = goals.index(category).distance_to_goal(house.start[0], house.start[1])
    scene = e.house or f"gen:{e.house_seed}"
    spec = EpisodeSpec(house, tuple(house.start), category, episode_id="0", scene_id=scene, geodesic_distance=d0)
    return spec, e.seed


def load_episodes(cfg: ExperimentConfig) -> tuple[list[tuple[Any, Any]], dict[str, Any]]:
    """The dataset's selected episodes (categories, limit) with their houses, and facts about
    the dataset; raises SetupError for a missing or malformed file, no episodes, an unknown
    scene or an unreadable house."""
    from wmnav_sim.episodes.habitat_format import load_dataset
    from wmnav_sim.episodes.measures import MeasureConfig, measure_config_for
    from wmnav_sim.episodes.model import EpisodeError
    from wmnav_sim.episodes.scenes import resolve_scene
    from wmnav_sim.house.model import HouseError

    e = cfg.episodes
    if not e.dataset:
        raise SetupError("no episodes file (episodes.dataset) given")
    ds = load_dataset(e.dataset)
    eps = [x for x in ds.episodes if not e.categories or x.object_category in e.categories]
    if e.limit:
        eps = eps[:e.limit]
    if not eps:
        raise SetupError(f"{e.dataset}: no episodes" + (f" of {', '.join(e.categories)}" if e.categories else ""))
    if measure_config_for(ds.meta) != MeasureConfig():
        log.warning("%s was generated with other grid/goal settings than the measures use (%s); "
                    "geodesics may not match", e.dataset, ds.meta.get("config"))
    houses: dict[str, Any] = {}
    for ep in eps:
        if ep.scene_id not in houses:
            try:
                houses[ep.scene_id] = resolve_scene(ep.scene_id, e.dataset)
            except (HouseError, EpisodeError, OSError) as err:
                raise SetupError(f"scene {ep.scene_id!r} (episode {ep.episode_id}): {err}") from None
    info = {"path": e.dataset, "episodes_in_file": len(ds.episodes), "selected": len(eps),
            "scenes": len(houses), "meta": ds.meta}
    return [(ep, houses[ep.scene_id]) for ep in eps], info


def make_env(cfg: ExperimentConfig):
    """A simulated robot of the config (close it after use; it is a context manager)."""
    from wmnav_sim.env import SimEnv

    return SimEnv(cfg.simulator)
