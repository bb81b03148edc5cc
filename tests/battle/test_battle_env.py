"""The Gymnasium env: checker without warnings, spaces, seeding, rendering, illegal orders."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import critique.battle as cb


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_env_passes_check_env_without_warnings(render_mode):
    env = cb.BattleEnv(render_mode=render_mode)
    made = gym.make("critique/Battle5v5-v0", map="map2", render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
        check_env(env.unwrapped)
        check_env(made.unwrapped)


def test_spaces_info_and_episode():
    env = cb.BattleEnv(map="random")
    obs, info = env.reset(seed=3)
    assert env.action_space == gym.spaces.MultiDiscrete([10] * 5)
    assert obs.shape == (10, 6) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info["features"].shape == (5, 10, 27) and info["action_mask"].shape == (5, 10)
    total, rng = 0.0, np.random.default_rng(0)
    for _ in range(400):
        mask = info["action_mask"]
        action = np.array([rng.choice(np.nonzero(row)[0]) if row.any() else 0 for row in mask])
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            break
    assert terminated and info["score"] == cb.score(env.state)[0][0]


def test_same_seed_same_episode():
    def episode(seed):
        env = cb.BattleEnv(map="map1")
        env.reset(seed=seed)
        env.action_space.seed(seed)
        out = []
        for _ in range(60):
            obs, reward, *_ = env.step(env.action_space.sample())
            out.append((obs, reward))
        return out
    a, b, c = episode(1), episode(1), episode(2)
    assert all(np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x[0], y[0]) for x, y in zip(a, c, strict=True))


def test_orders_for_dead_units_and_illegal_targets_are_ignored():
    env = cb.BattleEnv(map="map1")
    env.reset(seed=0)
    env.step(np.array([5, 5, 5, 5, 5]))
    before = env.state.target.copy()
    env.step(np.array([0, 1, 2, 3, 4]))  # everyone ordered to attack itself: ignored
    assert (env.state.target[0, :5] == before[0, :5]).all()


def test_render_rgb_array():
    env = cb.BattleEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (384, 384, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5
    assert cb.BattleEnv().render() is None
    with pytest.raises(ValueError, match="render_mode"):
        cb.BattleEnv(render_mode="human")
