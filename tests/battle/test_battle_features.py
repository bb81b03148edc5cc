"""The 27 features and the action mask, on a hand-made state and on real battles."""

from __future__ import annotations

import numpy as np

import critique.battle as cb
from critique.battle import engine
from critique.battle.features import FEATURE_NAMES, features
from tests.battle.features_reference import reference_features

F = {name: i for i, name in enumerate(FEATURE_NAMES)}


def small_state():
    # friends 0-2 and enemies 5-7 on a 10 x 10 map
    m = cb.load_map({"width": 10, "height": 10, "friends": [[1, 1], [2, 1], [5, 5]],
                     "enemies": [[2, 2], [8, 8], [5, 6]]})
    s = engine.start(m, [np.random.default_rng(0)])
    s.hp[0, [0, 1, 2, 5, 6, 7]] = [60, 30, 45, 12, 60, 3]
    s.target[0, [0, 1, 5, 7]] = [5, 5, 1, 2]
    return s


def test_names_shapes_and_ranges():
    assert len(FEATURE_NAMES) == 27 == len(set(FEATURE_NAMES))
    r = cb.run(cb.focus_fire, "map1", 4, np.random.default_rng(0), record=True)
    X, mask = r.trajectories.features, r.trajectories.mask
    assert X.shape[1:] == (10, 27) and np.isfinite(X).all()
    assert X.min() >= 0 and X.max() <= 1
    assert (X[~mask] == 0).all()
    assert (X[mask].max(0) > 0).all(), "every feature is non-zero somewhere in real battles"


def test_mask_excludes_self_dead_and_dead_deciders():
    s = small_state()
    _, mask = features(s)
    assert mask.shape == (1, 5, 10)
    assert not mask[0, [0, 1, 2], [0, 1, 2]].any(), "self is masked"
    assert not mask[0, :, [3, 4, 8, 9]].any(), "empty slots are masked"
    assert not mask[0, 3:].any(), "absent friendly units have no decision"
    assert mask[0, 0].sum() == 5


def test_hand_checked_values():
    X, _ = features(small_state())
    x = X[0]
    assert x[0, 5, F["target_is_enemy"]] == 1 and x[0, 1, F["target_is_friend"]] == 1
    assert x[0, 5, F["target_hp"]] == 12 / 60
    assert x[1, 5, F["own_hp_vs_enemy"]] == 30 / 60 and x[1, 0, F["own_hp_vs_enemy"]] == 0
    assert x[0, 5, F["in_range"]] == 1 and x[0, 6, F["dist_over_8"]] == 1  # (1,1)-(8,8): 9
    assert x[0, 7, F["dist_5_8"]] == 1 and x[2, 7, F["in_range"]] == 1
    assert x[0, 5, F["is_current_target"]] == 1 and x[0, 6, F["is_current_target"]] == 0
    assert x[1, 5, F["target_attacks_me"]] == 1 and x[0, 5, F["target_attacks_me"]] == 0
    assert x[0, 7, F["weakest_enemy"]] == 1 and x[0, 5, F["weakest_enemy"]] == 0
    assert x[0, 5, F["nearest_enemy"]] == 1 and x[2, 7, F["nearest_enemy"]] == 1
    assert x[0, 5, F["hits_to_kill"]] == np.ceil(12 / 5.5) / 11
    assert x[0, 7, F["may_die_next_hit"]] == 1 and x[0, 5, F["may_die_next_hit"]] == 0
    # the paper's example: friends attacking the target (0 and 1 attack 5)
    assert x[2, 5, F["friends_attacking_target"]] == 2 / 4
    assert x[0, 5, F["friends_attacking_target"]] == 1 / 4, "u itself does not count"
    assert x[0, 1, F["enemies_attacking_target"]] == 1 / 5
    assert x[2, 5, F["friends_near_target"]] == 2 / 4
    assert x[0, 5, F["team_focus"]] == 1 and x[0, 7, F["team_focus"]] == 0
    assert x[2, 7, F["i_am_nearest_friend"]] == 1 and x[0, 7, F["i_am_nearest_friend"]] == 0
    assert x[0, 5, F["target_weaker_than_me"]] == 1 and x[1, 0, F["target_weaker_than_me"]] == 0
    assert x[0, 5, F["weakest_enemy_within_4"]] == 1 and x[2, 7, F["weakest_enemy_within_4"]] == 1
    assert x[0, 5, F["target_engaged_with_friend"]] == 1
    assert x[0, 6, F["target_engaged_with_friend"]] == 0
    assert x[0, 5, F["weak_target_in_range"]] == 1 - 12 / 60


def _recorded_states():
    """States of real battles (several policies, both maps and random maps), incl. ended ones."""
    parts = []
    plays = [(cb.focus_fire, "map1"), (cb.builtin, "map2"),
             (cb.log_linear(np.zeros(27)), "random"), (cb.focus_fire_naive, "map2")]
    for i, (policy, map) in enumerate(plays):
        r = cb.run(policy, map, 6, np.random.default_rng(10 + i), record=True)
        parts.append(r.states)
    states = cb.BattleState.concat(parts)
    ended = states.take(np.arange(0, states.batch, 17))
    ended.done[:] = True
    return cb.BattleState.concat([states, ended])


def test_compiled_features_equal_the_numpy_formulation_bit_for_bit():
    s = _recorded_states()
    X, mask = features(s)
    X_ref, mask_ref = reference_features(s)
    np.testing.assert_array_equal(mask, mask_ref)
    bad = np.argwhere(X != X_ref)
    assert len(bad) == 0, (f"{len(bad)} entries differ, first (b, u, k, feature) = {bad[0]}: "
                           f"{FEATURE_NAMES[bad[0][3]]} {X[tuple(bad[0])]} vs "
                           f"{X_ref[tuple(bad[0])]}")


def test_compiled_features_on_the_hand_made_state_and_with_a_buffer():
    s = small_state()
    out = np.full((1, 5, 10, 27), np.nan)
    X, _ = features(s, out=out)
    assert X is out
    np.testing.assert_array_equal(X, reference_features(s)[0])


def test_compiled_features_on_a_map_beyond_the_square_root_table():
    """Distances past ``_ISQRT`` (maps over 46 x 46) take the square root, with equal results."""
    maps = [cb.random_map(np.random.default_rng(i), width=90, height=40) for i in range(3)]
    states = cb.BattleState.concat([cb.run(cb.focus_fire, m, 2, np.random.default_rng(i),
                                           record=True).states for i, m in enumerate(maps)])
    dx = states.pos[:, :, None, 0] - states.pos[:, None, :, 0]
    dy = states.pos[:, :, None, 1] - states.pos[:, None, :, 1]
    assert (dx ** 2 + dy ** 2).max() >= 4096, "no pair beyond the table: the test tests nothing"
    X, mask = features(states)
    X_ref, mask_ref = reference_features(states)
    np.testing.assert_array_equal(mask, mask_ref)
    np.testing.assert_array_equal(X, X_ref)
