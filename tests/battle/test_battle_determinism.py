"""Event skipping equals the cycle-by-cycle rules; seeds fix trajectories; batching is invisible."""

from __future__ import annotations

import numpy as np
import pytest
from battle_reference import ReferenceBattle

import critique.battle as cb
from critique.battle import engine
from critique.battle.state import NEVER


def reference_of(s, b):
    return ReferenceBattle(s.width, s.height, s.pos[b].tolist(), s.alive[b].tolist(),
                           s.damage[b].tolist())


def assert_same(s, b, ref, where):
    for name, got, want in (("pos", s.pos[b][s.alive[b]].tolist(),
                             [p for p, a in zip(ref.pos, ref.alive, strict=True) if a]),
                            ("hp", s.hp[b].tolist(), ref.hp),
                            ("alive", s.alive[b].tolist(), ref.alive),
                            ("target", s.target[b].tolist(), ref.target),
                            ("mode", s.mode[b].tolist(), ref.mode)):
        assert got == want, f"{where}: {name} differs: engine {got} reference {want}"
    if not ref.over:
        ready = [int(r - s.cycle[b]) if r < NEVER else None for r in s.ready[b]]
        assert ready == ref.ready_in, f"{where}: ready differs: {ready} vs {ref.ready_in}"
    assert bool(s.done[b]) == ref.over, f"{where}: done differs"


@pytest.mark.parametrize("map_name", ["map1", "map2", "random"])
def test_event_skipping_engine_equals_cycle_by_cycle_reference(map_name):
    rng = np.random.default_rng(7)
    gens = [np.random.default_rng(s) for s in range(4)]
    maps = ([cb.random_map(np.random.default_rng(s)) for s in range(4)] if map_name == "random"
            else cb.get_map(map_name))
    s = engine.start(maps, gens)
    refs = [reference_of(s, b) for b in range(s.batch)]
    policies = [cb.focus_fire, cb.builtin, cb.log_linear(np.zeros(27))]
    for t in range(400):
        X, mask = cb.features(s)
        actions, _ = policies[t % 3](s, X, mask, rng.random((s.batch, 5)))
        actions[rng.random(actions.shape) < 0.1] = -1  # some illegal orders
        engine.step(s, actions)
        for b, ref in enumerate(refs):
            ref.order(actions[b])
            for _ in range(20):
                ref.run_cycle()
            assert_same(s, b, ref, f"battle {b} step {t}")
        if s.done.all():
            break
    assert s.done.all(), "battles should end within 400 steps"


def some_theta(seed):
    """A random policy that mostly attacks enemies (so battles are not friendly-fire massacres)."""
    theta = np.random.default_rng(seed).normal(size=27)
    theta[0] = 3.0  # target_is_enemy
    return theta


def test_same_seed_same_trajectory_different_seed_different():
    theta = some_theta(0)
    a = cb.simulate(theta, "map1", 3, np.random.default_rng(11))
    b = cb.simulate(theta, "map1", 3, np.random.default_rng(11))
    c = cb.simulate(theta, "map1", 3, np.random.default_rng(12))
    for name in ("features", "mask", "actions", "behaviour_logp", "offsets", "returns"):
        np.testing.assert_array_equal(getattr(a.trajectories, name),
                                      getattr(b.trajectories, name), err_msg=name)
    np.testing.assert_array_equal(a.states.pos, b.states.pos)
    assert not np.array_equal(a.returns, c.returns)


@pytest.mark.parametrize("map_name", ["map2", "random"])
def test_batched_and_one_at_a_time_agree(map_name):
    theta = some_theta(1)
    together = cb.simulate(theta, map_name, 6, np.random.default_rng(5), batch_size=6)
    alone = cb.simulate(theta, map_name, 6, np.random.default_rng(5), batch_size=1)
    split = cb.simulate(theta, map_name, 6, np.random.default_rng(5), batch_size=4)
    for other in (alone, split):
        np.testing.assert_array_equal(together.scores, other.scores)
        np.testing.assert_array_equal(together.trajectories.actions, other.trajectories.actions)
        np.testing.assert_array_equal(together.trajectories.features,
                                      other.trajectories.features)
        np.testing.assert_array_equal(together.states.hp, other.states.hp)


def test_engine_battle_alone_equals_battle_in_batch():
    seeds = [3, 1, 4, 1, 5]
    batch = engine.start(cb.MAP1, [np.random.default_rng(x) for x in seeds])
    singles = [engine.start(cb.MAP1, [np.random.default_rng(x)]) for x in seeds]
    for _ in range(80):
        actions = cb.policies.focus_fire_actions(batch)
        engine.step(batch, actions)
        for b, single in enumerate(singles):
            engine.step(single, actions[b:b + 1])
            np.testing.assert_array_equal(single.hp[0], batch.hp[b])
            np.testing.assert_array_equal(single.pos[0], batch.pos[b])


def test_clone_for_rollouts_copies_state_and_reseeds():
    r = cb.run(cb.focus_fire, "map1", 2, np.random.default_rng(0), record=True)
    t = int(r.lengths[1]) // 2
    snap = r.state(1, t)
    clones = snap.take([0] * 3).reseed([np.random.default_rng(x) for x in (1, 2, 2)])
    assert clones.batch == 3 and (clones.pos == snap.pos[0]).all()
    assert not np.shares_memory(clones.hp, r.states.hp)
    for _ in range(200):
        engine.step(clones, cb.policies.focus_fire_actions(clones))
    assert clones.done.all()
    np.testing.assert_array_equal(clones.hp[1], clones.hp[2])  # same stream, same outcome
    # replaying the recorded trajectory from the snapshot with its own stream is exact
    replay = r.states.take(int(r.state_offsets[1]))
    for _ in range(int(r.lengths[1])):
        engine.step(replay, cb.policies.focus_fire_actions(replay))
    assert replay.done[0] and cb.score(replay)[0][0] == r.scores[1]
