"""``simulate``/``run`` give, bit for bit, what the per-step numpy bookkeeping gave.

The reference is ``simulate_reference.py`` (today's ``_play`` and log-linear policy);
every array of the result, its dtype and shape, must be the same bytes, whatever
the batch size, the map, the policy and the temperature.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import simulate_reference as ref

import critique.battle as cb
from critique.battle import engine
from critique.battle.policies import LogLinear
from critique.battle.state import BattleState
from critique.data import TrajectorySet


def some_theta(seed: int) -> np.ndarray:
    """A random policy that mostly attacks enemies (so battles are not friendly-fire massacres)."""
    theta = np.random.default_rng(seed).normal(size=27)
    theta[0] = 3.0  # target_is_enemy
    return theta


def assert_same_array(a: np.ndarray, b: np.ndarray, where: str) -> None:
    assert (a.dtype, a.shape) == (b.dtype, b.shape), where
    assert np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes(), where


def assert_same_result(new: cb.SimulationResult, old: cb.SimulationResult) -> None:
    for field in dataclasses.fields(new):
        a, b = getattr(new, field.name), getattr(old, field.name)
        if a is None or b is None:
            assert a is None and b is None, field.name
        elif isinstance(a, TrajectorySet):
            for name in a._fields:
                assert_same_array(getattr(a, name), getattr(b, name), f"trajectories.{name}")
        elif isinstance(a, BattleState):
            for name in a._arrays():
                assert_same_array(getattr(a, name), getattr(b, name), f"states.{name}")
            assert (a.width, a.height, a.cycle_limit) == (b.width, b.height, b.cycle_limit)
        else:
            assert_same_array(a, b, field.name)


@pytest.mark.parametrize("record", [True, False])
@pytest.mark.parametrize(("batch", "episodes"), [(1, 3), (3, 7), (64, 70)])
@pytest.mark.parametrize("map_name", ["map1", "map2", "random"])
def test_simulate_equals_the_reference(map_name, batch, episodes, record):
    theta = some_theta(batch)
    for temperature in (1.0, 0.4):
        new = cb.simulate(theta, map_name, episodes, np.random.default_rng(episodes),
                          temperature=temperature, record=record, batch_size=batch)
        old = ref.simulate(theta, map_name, episodes, np.random.default_rng(episodes),
                           temperature=temperature, record=record, batch_size=batch)
        assert_same_result(new, old)


@pytest.mark.parametrize("theta", [np.zeros(27), 3 * some_theta(9)])
def test_simulate_equals_the_reference_at_zero_and_at_large_theta(theta):
    new = cb.simulate(theta, "map1", 20, np.random.default_rng(2), batch_size=8)
    old = ref.simulate(theta, "map1", 20, np.random.default_rng(2), batch_size=8)
    assert_same_result(new, old)


def test_a_theta_and_a_temperature_per_battle_equal_the_reference():
    thetas = np.stack([some_theta(s) for s in range(9)])
    temperatures = np.linspace(0.3, 3.0, 9)
    for record in (True, False):
        new = cb.simulate(thetas, "map2", 9, np.random.default_rng(4), temperature=temperatures,
                          record=record)
        old = ref.simulate(thetas, "map2", 9, np.random.default_rng(4), temperature=temperatures,
                           record=record)
        assert_same_result(new, old)


def test_evaluate_policies_equals_the_reference():
    thetas = np.stack([some_theta(s) for s in range(3)])
    for map_name in ("map1", "random"):
        np.testing.assert_array_equal(cb.evaluate_policies(thetas, map_name, 6, 17),
                                      ref.evaluate_policies(thetas, map_name, 6, 17))


def test_a_policy_per_battle_that_is_not_finite_is_an_error_not_a_score():
    thetas = np.stack([some_theta(0), np.full(27, np.nan)])
    with pytest.raises(ValueError, match="not finite at battle 6, component 0"):
        cb.evaluate_policies(thetas, "map1", 6, 17)  # battle 6: the second policy's first
    with pytest.raises(ValueError, match=r"battle 0, unit 0, action 1: the logit theta \. f "
                                         r"is not finite \(inf\)"):
        cb.evaluate_policies(np.full((1, 27), 1e308), "map1", 1, 0)
    with pytest.raises(ValueError, match=r"theta has shape \(2, 26\); expected \(2, 27\)"):
        cb.simulate(np.zeros((2, 26)), "map1", 2, np.random.default_rng(0), record=False)
    for seed in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed must be an integer >= 0"):
            cb.evaluate_policies(some_theta(0), "map1", 1, seed)


@pytest.mark.parametrize(("kwargs", "error", "message"), [
    ({"kill_bonus": float("nan")}, ValueError, "kill_bonus must be a finite number >= 0"),
    ({"kill_bonus": -50.0}, ValueError, "kill_bonus must be a finite number >= 0"),
    ({"kill_bonus": "x"}, TypeError, "kill_bonus must be a real number; got str"),
    ({"cycle_limit": 40.0}, TypeError, "cycle_limit must be an integer; got float"),
    ({"cycle_limit": 30}, ValueError, "cycle_limit must be a positive multiple of 20"),
])
def test_run_and_simulate_check_the_battle_settings_like_the_env(kwargs, error, message):
    with pytest.raises(error, match=message):
        cb.simulate(np.zeros(27), "map1", 1, np.random.default_rng(0), record=False, **kwargs)
    with pytest.raises(error, match=message):
        cb.run(cb.focus_fire, "map1", 1, np.random.default_rng(0), **kwargs)


def test_the_engine_refuses_a_negative_or_fractional_advance_and_cycle_limit():
    state = cb.start(cb.MAP1, [np.random.default_rng(0)])
    for cycles in (-5, 2.5, True):
        with pytest.raises(ValueError, match="cycles must be an integer >= 0"):
            engine.advance(state, cycles)
    with pytest.raises(ValueError, match="cycle_limit must be a positive multiple of 20"):
        cb.start(cb.MAP1, [np.random.default_rng(0)], cycle_limit=40.0)


def _uniform_friend_policy(state, X, mask, uniforms):
    """A Python policy with int32 actions and float32 logp (cast like any policy's)."""
    legal = mask.sum(-1)
    k = np.minimum((uniforms * legal).astype(np.int32), np.maximum(legal - 1, 0))
    actions = np.argmax(np.cumsum(mask, -1) > k[..., None], -1).astype(np.int32)
    return actions, np.where(legal > 0, -np.log(np.maximum(legal, 1)), 0).astype(np.float32)


@pytest.mark.parametrize("policy", [cb.focus_fire, cb.builtin, cb.focus_fire_naive,
                                    _uniform_friend_policy, ref.log_linear(some_theta(5))])
def test_run_of_other_policies_equals_the_reference(policy):
    for map_name, batch in (("map1", 4), ("random", 3)):
        for record in (True, False):
            new = cb.run(policy, map_name, 7, np.random.default_rng(8), record=record,
                         batch_size=batch)
            old = ref.run(policy, map_name, 7, np.random.default_rng(8), record=record,
                          batch_size=batch)
            assert_same_result(new, old)


def test_run_leaves_the_battles_generators_where_the_reference_left_them():
    gens_new = [np.random.default_rng(s) for s in range(5)]
    gens_old = [np.random.default_rng(s) for s in range(5)]
    cb.run(cb.log_linear(some_theta(0)), "random", 5, None, rngs=gens_new, record=True)
    ref.run(ref.log_linear(some_theta(0)), "random", 5, None, rngs=gens_old, record=True)
    for a, b in zip(gens_new, gens_old, strict=True):
        assert a.bit_generator.state == b.bit_generator.state


def test_the_fused_log_linear_step_equals_the_policy_on_the_features():
    s = engine.start(cb.MAP2, [np.random.default_rng(x) for x in range(37)])  # not a chunk multiple
    u = np.random.default_rng(3)
    policy = cb.log_linear(some_theta(2), 0.5)
    assert isinstance(policy, LogLinear)
    for _ in range(60):
        uniforms = u.random((s.batch, 5))
        actions, logp, decisions = policy.act(s, uniforms)
        X, mask = cb.features(s)
        want_actions, want_logp = policy(s, X, mask, uniforms)
        assert_same_array(actions, want_actions, "actions")
        assert_same_array(logp, want_logp, "logp")
        np.testing.assert_array_equal(decisions, mask.any(-1).sum(-1))
        engine.step(s, actions)
        if s.done.all():
            break
    assert s.done.any()


def test_the_fused_step_leaves_per_battle_wrong_sized_and_non_finite_thetas_to_the_policy():
    s = engine.start(cb.MAP1, [np.random.default_rng(0)] * 2)
    assert cb.log_linear(np.zeros((2, 27))).act(s, np.zeros((2, 5))) is None
    assert cb.log_linear(np.full(27, np.inf)).act(s, np.zeros((2, 5))) is None
    huge = np.zeros(27)
    huge[[0, 2]] = 1e308
    assert cb.log_linear(huge).act(s, np.zeros((2, 5))) is None
    assert cb.log_linear(np.zeros(26)).act(s, np.zeros((2, 5))) is None
    with pytest.raises(ValueError, match=r"theta has shape \(26,\); expected \(27,\)"):
        cb.simulate(np.zeros(26), "map1", 2, np.random.default_rng(0))
    assert cb.log_linear(some_theta(0)).act(s, np.zeros((2, 5))) is not None


def test_a_policy_that_changes_the_state_it_is_given_is_an_error_when_recording():
    def meddling(state, X, mask, uniforms):
        state.hp[:, 5] = np.maximum(state.hp[:, 5] - 1, 1)  # the replay cannot know this
        return cb.focus_fire(state, X, mask, uniforms)

    cb.run(meddling, "map1", 2, np.random.default_rng(0), record=False)
    with pytest.raises(RuntimeError, match="did not replay as they were played"):
        cb.run(meddling, "map1", 2, np.random.default_rng(0), record=True)


def test_bad_counts_and_episodes_name_the_argument():
    with pytest.raises(TypeError, match="episodes must be an integer; got float"):
        cb.simulate(np.zeros(27), "map1", 2.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="battles must be an integer >= 1; got -4"):
        cb.evaluate_policies(np.zeros((2, 27)), "map1", -4, 0)
    r = cb.simulate(np.zeros(27), "map1", 2, np.random.default_rng(0))
    for episode in (2, -1):
        with pytest.raises(ValueError, match=f"episode={episode} is out of range \\(2 battles\\)"):
            r.state(episode, 0)
    with pytest.raises(ValueError, match=r"a \.json path, a dict or a BattleMap"):
        cb.simulate(np.zeros(27), "map3", 1, np.random.default_rng(0))


@pytest.mark.parametrize("map_name", ["map1", "random"])
def test_recorded_trajectories_carry_each_decisions_step_and_each_steps_reward(map_name):
    r = cb.simulate(some_theta(3), map_name, 9, np.random.default_rng(4), batch_size=4)
    old = ref.simulate(some_theta(3), map_name, 9, np.random.default_rng(4), batch_size=4)
    T = r.trajectories
    assert T.has_steps
    np.testing.assert_array_equal(T.decision_step, old.decision_step)
    r = old  # the reference's steps and rewards, kept apart from the TrajectorySet
    for j in range(len(T)):
        steps = T.decision_step[T.offsets[j]:T.offsets[j + 1]]
        rewards = T.decision_reward[T.offsets[j]:T.offsets[j + 1]]
        assert steps[-1] == r.lengths[j] - 1  # every step of the battle has a decision
        for t, want in enumerate(r.step_rewards[r.state_offsets[j]:r.state_offsets[j + 1]]):
            at = np.flatnonzero(steps == t)
            assert rewards[at[-1]] == want and not rewards[at[:-1]].any(), (j, t)
