"""The gymnasium wrapper: gymnasium's own check_env, registration, and an episode's bookkeeping."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from wmnav_plan.experiment.gym_env import ENV_ID, ObjectNavEnv, register


@pytest.fixture(scope="module")
def env():
    e = ObjectNavEnv(width=48, height=36, max_steps=3)
    yield e
    e.close()


def test_check_env_passes(env):
    check_env(env, skip_render_check=True)


def test_registered_only_when_asked():
    register()
    register()  # idempotent
    assert ENV_ID in gymnasium.registry
    e = gymnasium.make(ENV_ID, width=32, height=24, max_steps=2)
    try:
        obs, info = e.reset(seed=1)
        assert e.observation_space.contains(obs)
        assert info["episode"]["scene_id"].startswith("procthor:")
    finally:
        e.close()


def test_an_episode_moves_rewards_and_ends(env):
    obs, info = env.reset(options={"episode": 0})
    d0 = info["distance_to_goal"]
    assert obs["rgb"].shape == (6, 36, 48, 3) and obs["depth"].dtype == np.float32
    assert env.categories[obs["goal"]] == info["episode"]["category"]
    total = 0.0
    obs, reward, terminated, truncated, info = env.step({"stop": 0, "move": np.array([1.0, 0.0], np.float32)})
    total += reward
    assert not terminated and math.isfinite(reward)
    assert reward == pytest.approx(d0 - info["distance_to_goal"], abs=1e-9)  # geodesic progress
    obs, reward, terminated, truncated, info = env.step({"stop": 1, "move": np.zeros(2, np.float32)})
    assert terminated and not truncated
    assert set(info) >= {"success", "spl", "soft_spl", "collisions"}
    assert reward == (env.success_reward if info["success"] else 0.0)
    # max_steps truncates
    env.reset(options={"episode": 1})
    for _ in range(3):
        _, _, terminated, truncated, _ = env.step({"stop": 0, "move": np.array([0.0, 0.5], np.float32)})
    assert truncated and not terminated


def test_bad_use_is_a_clear_error(env):
    with pytest.raises(ValueError, match="out of range"):
        env.reset(options={"episode": 10_000})
    with pytest.raises(ValueError):
        ObjectNavEnv(width=32, height=24, max_steps=0)
