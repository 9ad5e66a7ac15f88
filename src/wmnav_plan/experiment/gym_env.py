"""The simulated ObjectNav task as a `gymnasium.Env`.

    import gymnasium
    from wmnav_plan.experiment.gym_env import register
    register()                                  # once; no import registers anything
    env = gymnasium.make("WMNavObjectNav-v0", width=160, height=120)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step({"stop": 0, "move": [1.0, 0.5]})

Observation (a Dict): "rgb" uint8 (6, H, W, 3) and "depth" float32 (6, H, W) metres in
[0.5, 5.0], the panorama's six views at PANORAMA_HEADINGS_DEG from the robot's heading (what
every agent of the package sees), and "goal", the index of the goal category in
GOAL_CATEGORIES.

Action (a Dict): "stop" 1 ends the episode (Habitat's success: stopped within the success
distance of the goal region); otherwise "move" = (r metres, theta radians), a polar move in
the robot frame executed by the package's stack (EKF pose, occupancy map, OMPL -> CasADi ->
MPC, recovery), so a step is one decision, not one control tick; r < 0.1 m turns in place.

Reward: the decrease of the ground-truth geodesic distance to the goal region (metres) each
step, plus `success_reward` on a successful stop. `terminated` on stop; `truncated` after
`max_steps` decisions. `info`: distance_to_goal, success (on stop), collisions, episode
(episode_id, scene_id, category), and at the end spl and soft_spl.

Episodes come from an episodes file (`episodes=path`) or are sampled from the ProcTHOR houses
shipped with wmnav_sim (default). `reset(seed=s)` draws an episode with the env's generator;
`reset(options={"episode": k})` takes episode k.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from wmnav_plan.control.drive import PolarAction
from wmnav_plan.experiment.heap import release_freed_heap
from wmnav_plan.interfaces import CameraSpec, Pose2D
from wmnav_plan.vocabulary import GOAL_CATEGORIES, PANORAMA_HEADINGS_DEG

ENV_ID = "WMNavObjectNav-v0"
"""The id `register()` registers."""


def register() -> None:
    """Register ENV_ID with gymnasium (idempotent); call it before gymnasium.make."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=f"{__name__}:ObjectNavEnv")


class ObjectNavEnv(gymnasium.Env):
    """ObjectNav on the pybullet robot; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, episodes: str | Path | None = None, *, width: int = 160, height: int = 120,
                 max_steps: int = 40, max_move: float = 3.0, executor: str = "optimising",
                 sim: str = "realistic", success_reward: float = 10.0, render_mode: str | None = None) -> None:
        from wmnav_sim.episodes.measures import MeasureConfig

        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if max_steps < 1 or max_move <= 0.0:
            raise ValueError("max_steps must be >= 1 and max_move > 0")
        self.render_mode = render_mode
        self.camera = CameraSpec(width=width, height=height)
        self.max_steps = max_steps
        self.executor = executor
        self.sim = sim
        self.success_reward = success_reward
        self.categories = tuple(GOAL_CATEGORIES)
        n = len(PANORAMA_HEADINGS_DEG)
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (n, height, width, 3), np.uint8),
            "depth": spaces.Box(self.camera.min_depth, self.camera.max_depth, (n, height, width), np.float32),
            "goal": spaces.Discrete(len(self.categories)),
        })
        self.action_space = spaces.Dict({
            "stop": spaces.Discrete(2),
            "move": spaces.Box(np.array([0.0, -math.pi], np.float32), np.array([max_move, math.pi], np.float32)),
        })
        self._episodes, self._houses = _load_episodes(episodes)
        self._measure = MeasureConfig()
        self._sim_env = None
        self._stack = None
        self._index: dict[tuple[str, str], Any] = {}
        self._episode = None
        self._last_obs: dict[str, Any] | None = None

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        from wmnav_plan.policy.stack import StackConfig

        k = (options or {}).get("episode")
        if k is None:
            k = int(self.np_random.integers(len(self._episodes)))
        if not 0 <= int(k) < len(self._episodes):
            raise ValueError(f"episode {k} out of range (0..{len(self._episodes) - 1})")
        if self._stack is not None:  # drop the last episode's stack and hand its freed heap back (experiment/heap.py)
            self._stack = None
            release_freed_heap()
        ep = self._episode = self._episodes[int(k)]
        house = self._houses[ep.scene_id]
        env = self._env()
        first = env.reset(house, ep.start, seed=int(self.np_random.integers(2**31)))
        path = self._path = [tuple(ep.start[:2])]

        def on_tick(_res) -> None:  # holds the path, not self (self -> stack -> driver -> on_tick: a cycle)
            p = env.ground_truth_pose()
            path.append((p.x, p.y))

        self._stack = StackConfig(executor=self.executor).build(env, first, start_guess=Pose2D(*ep.start),
                                                                on_tick=on_tick)
        self._steps = 0
        self._dtg = self._goal_index().distance_to_goal(*ep.start[:2])
        obs = self._observe()
        return obs, self._info()

    def step(self, action: dict[str, Any]):
        if self._stack is None or self._episode is None:
            raise RuntimeError("call reset() before step()")
        stop = int(np.asarray(action["stop"]).item()) == 1
        self._steps += 1
        if stop:
            truth = self._sim_env.ground_truth_pose()
            success = self._goal_index().success(True, truth.x, truth.y)
            info = self._info(end=True, stopped=True)
            obs = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._last_obs.items()}
            return obs, float(self.success_reward * success), True, False, info
        r, theta = (float(v) for v in np.asarray(action["move"], dtype=float).reshape(2))
        if not (math.isfinite(r) and math.isfinite(theta)):
            raise ValueError(f"move must be finite, got {(r, theta)}")
        r = min(max(r, 0.0), float(self.action_space["move"].high[0]))
        self._stack.execute(PolarAction(r, theta))
        obs = self._observe()
        truth = self._sim_env.ground_truth_pose()
        dtg = self._goal_index().distance_to_goal(truth.x, truth.y)
        reward = (self._dtg - dtg) if math.isfinite(dtg) and math.isfinite(self._dtg) else 0.0
        self._dtg = dtg
        truncated = self._steps >= self.max_steps
        return obs, float(reward), False, truncated, self._info(end=truncated)

    def render(self):
        if self.render_mode == "rgb_array" and self._last_obs is not None:
            return np.concatenate(list(self._last_obs["rgb"]), axis=1)
        return None

    def close(self) -> None:
        if self._sim_env is not None:
            self._sim_env.close()
            self._sim_env = None

    # -- internals ------------------------------------------------------------------------------
    def _env(self):
        if self._sim_env is None:
            from dataclasses import replace

            from wmnav_sim.env import SIM_PRESETS, SimEnv

            self._sim_env = SimEnv(replace(SIM_PRESETS[self.sim], camera=self.camera))
        return self._sim_env

    def _goal_index(self):
        from wmnav_sim.episodes.measures import GoalIndex

        ep = self._episode
        key = (ep.scene_id, ep.object_category)
        if key not in self._index:
            self._index[key] = GoalIndex(self._houses[ep.scene_id], ep.object_category, self._measure)
        return self._index[key]

    def _observe(self) -> dict[str, Any]:
        pano = self._stack.observe()
        lo, hi = self.camera.min_depth, self.camera.max_depth
        self._last_obs = {
            "rgb": np.stack([v.rgb for v in pano.views]).astype(np.uint8),
            "depth": np.clip(np.stack([v.depth for v in pano.views]), lo, hi).astype(np.float32),
            "goal": self.categories.index(self._episode.object_category),
        }
        return self._last_obs

    def _info(self, end: bool = False, stopped: bool = False) -> dict[str, Any]:
        ep = self._episode
        info: dict[str, Any] = {
            "distance_to_goal": float(self._dtg), "collisions": int(self._sim_env.contact_count),
            "episode": {"episode_id": ep.episode_id, "scene_id": ep.scene_id, "category": ep.object_category},
        }
        if end:
            m = self._goal_index().measure(max(ep.geodesic_distance, 1e-6), np.array(self._path), stopped)
            info.update(success=bool(m.success), spl=float(m.spl), soft_spl=float(m.soft_spl),
                        distance_to_goal=float(m.distance_to_goal))
        return info


def _load_episodes(episodes: str | Path | None):
    """(episodes, scene_id -> House) from a file, or sampled from the shipped houses."""
    from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
    from wmnav_sim.episodes.habitat_format import load_dataset
    from wmnav_sim.episodes.scenes import resolve_scene
    from wmnav_sim.house.io import load_house
    from wmnav_sim.house.shipped import PREFIX, shipped_names

    if episodes is not None:
        ds = load_dataset(episodes)
        houses = {sid: resolve_scene(sid, episodes) for sid in ds.scene_ids()}
    else:
        pairs = [(PREFIX + n, load_house(PREFIX + n)) for n in shipped_names()]
        ds = generate_episodes(pairs, EpisodeConfig(per_house=5, seed=0))
        houses = dict(pairs)
    if not ds.episodes:
        raise ValueError("no episodes to run")
    return list(ds.episodes), houses
