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
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            out.append((obs, reward))
            if terminated or truncated:
                break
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


DUEL = {"name": "duel", "width": 2, "height": 2, "friends": [[0, 0]], "enemies": [[1, 0]]}


def test_step_after_the_battle_ended_raises_until_reset():
    env = cb.BattleEnv(map=DUEL)
    with pytest.raises(gym.error.ResetNeeded, match="call reset"):
        env.step(np.full(5, 5))
    env.reset(seed=0)
    terminated = truncated = False
    steps = 0
    while not (terminated or truncated or steps == 200):  # one footman each: ~14 decisions
        _, _, terminated, truncated, _ = env.step(np.full(5, 5))
        steps += 1
    assert terminated and not truncated
    with pytest.raises(gym.error.ResetNeeded, match=r"the battle ended \(terminated\) at cycle"):
        env.step(np.full(5, 5))
    env.reset(seed=0)
    assert not env.step(np.full(5, 5))[2]
    env = cb.BattleEnv(map="map1", cycle_limit=20)
    env.reset(seed=0)
    assert env.step(np.full(5, 5))[3]  # truncated after one decision
    with pytest.raises(gym.error.ResetNeeded, match=r"the battle ended \(truncated\) at cycle 20"):
        env.step(np.full(5, 5))


@pytest.mark.parametrize("kwargs, error, message", [
    ({"kill_bonus": "50"}, TypeError, "kill_bonus must be a real number; got str"),
    ({"kill_bonus": True}, TypeError, "kill_bonus must be a real number; got bool"),
    ({"kill_bonus": float("nan")}, ValueError, "kill_bonus must be a finite number >= 0; got nan"),
    ({"kill_bonus": -1.0}, ValueError, "kill_bonus must be a finite number >= 0; got -1.0"),
    ({"cycle_limit": 30}, ValueError, "cycle_limit must be a positive multiple of 20; got 30"),
    ({"cycle_limit": 0}, ValueError, "cycle_limit must be a positive multiple of 20; got 0"),
    ({"cycle_limit": 6000.0}, TypeError, "cycle_limit must be an integer; got float"),
])
def test_bad_settings_are_rejected_when_the_env_is_built(kwargs, error, message):
    with pytest.raises(error, match=message):
        cb.BattleEnv(**kwargs)


@pytest.mark.parametrize("action, error, message", [
    (np.array([5.9, 5, 5, 5, 5]), TypeError, "action must hold integers; got dtype float64"),
    (np.array([np.nan, 5, 5, 5, 5]), TypeError, "action must hold integers; got dtype float64"),
    ([5.0, 5, 5, 5, 5], TypeError, "action must hold integers; got dtype float64"),
    (np.ones(5, bool), TypeError, "action must hold integers; got dtype bool"),
    ("55555", TypeError, "action must hold integers; got dtype <U5"),
    (np.array([5, 5, 5, 5, 10]), ValueError, r"action\[4\] = 10 is not a slot in -1\.\.9"),
    (np.array([5, 5, -2, 5, 5]), ValueError, r"action\[2\] = -2 is not a slot in -1\.\.9"),
    (np.array([5, 5, 5, 5]), ValueError, r"action must have shape \(5,\); got \(4,\)"),
    (np.full((1, 5), 5), ValueError, r"action must have shape \(5,\); got \(1, 5\)"),
])
def test_bad_actions_are_rejected(action, error, message):
    env = cb.BattleEnv(map="map1")
    env.reset(seed=0)
    with pytest.raises(error, match=message):
        env.step(action)
    assert env.state.cycle[0] == 0  # nothing happened


def test_integer_actions_of_any_dtype_and_no_order():
    def run(actions):
        env = cb.BattleEnv(map="map1")
        env.reset(seed=0)
        return [env.step(a)[0] for a in actions]

    def same(a, b):
        return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))

    orders = [np.full(5, 5), np.array([9, 6, 9, 7, 9])]
    base = run(orders)
    for dtype in (np.int8, np.uint8, np.int32, np.uint64):
        assert same(run([a.astype(dtype) for a in orders]), base), dtype
    assert same(run([a.tolist() for a in orders]), base)
    # -1 is no order: the unit keeps its target, as it does after an illegal order (itself)
    assert same(run([orders[0], [-1, 6, 2, 7, 4]]), run([orders[0], [0, 6, 2, 7, 4]]))
    assert not same(run([orders[0], [-1, 6, 2, 7, 4]]), run([orders[0], [9, 6, 2, 7, 4]]))
    env = cb.BattleEnv(map="map1")
    env.reset(seed=0)
    env.action_space.seed(0)
    env.step(env.action_space.sample())  # MultiDiscrete samples: an int64 array


def test_observation_and_score_are_the_states_own():
    """The list-based observation and score equal the array formulas of the module docstring
    and of ``critique.battle.score`` at every step of random battles."""
    from critique.battle import score
    from critique.battle.state import MAX_HP, SWING

    for seed in range(4):
        env = cb.BattleEnv("random")
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        while True:
            s = env.state
            expected = np.stack([np.maximum(s.pos[0, :, 0], 0) / (s.width - 1),
                                 np.maximum(s.pos[0, :, 1], 0) / (s.height - 1),
                                 s.hp[0] / MAX_HP, s.alive[0], s.alive[0] & (s.mode[0] == SWING),
                                 np.where(s.alive[0], s.target[0] + 1, 0) / 10], axis=1)
            np.testing.assert_array_equal(obs, expected.astype(np.float32))
            scores, wins = score(s)
            assert info["score"] == scores[0] and info["win"] == wins[0]
            obs, _, terminated, truncated, info = env.step(rng.integers(-1, 10, 5))
            if terminated or truncated:
                break
