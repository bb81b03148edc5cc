"""The paper's premise on both maps over 200 seeded battles: focus fire wins, random loses."""

from __future__ import annotations

import numpy as np
import pytest

import critique.battle as cb
from critique.stats import summarize


@pytest.mark.parametrize("map_name", ["map1", "map2"])
def test_focus_fire_wins_and_random_loses(map_name):
    seed = {"map1": 2010, "map2": 2011}[map_name]
    focus = cb.run(cb.focus_fire, map_name, 200, np.random.default_rng(seed))
    random = cb.run(cb.log_linear(np.zeros(27)), map_name, 200, np.random.default_rng(seed))
    f_mean, f_lo, _ = summarize(focus.scores)
    r_mean, _, r_hi = summarize(random.scores)
    assert f_lo > 0, f"{map_name}: focus fire mean score {f_mean:.1f} (95% CI low {f_lo:.1f})"
    assert r_hi < 0, f"{map_name}: random mean score {r_mean:.1f} (95% CI high {r_hi:.1f})"
    assert focus.timeouts.mean() < 0.01 and random.timeouts.mean() < 0.01, "timeouts are rare"


def test_scores_follow_the_definition():
    r = cb.run(cb.focus_fire, "map2", 20, np.random.default_rng(3), record=True)
    for j in range(20):
        last = r.states.take(int(r.state_offsets[j + 1]) - 1)
        cb.step(last, cb.policies.focus_fire_actions(last))
        hp = last.hp[0]
        want = hp[:5].sum() if r.wins[j] else -hp[5:].sum()
        assert r.scores[j] == want
        assert r.wins[j] == (hp[5:].sum() == 0 and hp[:5].sum() > 0)
    np.testing.assert_allclose(r.returns, [r.step_rewards[r.state_offsets[j]:
                                                         r.state_offsets[j + 1]].sum()
                                           for j in range(20)])


def test_reference_scores_play_each_policy_on_the_same_battles():
    results = cb.reference_scores("map1", 6, np.random.default_rng(5))
    assert list(results) == ["random", "random_enemies", "builtin", "focus_fire",
                             "focus_fire_naive"]
    battles_seed = int(np.random.default_rng(5).integers(0, 2**63))
    alone = cb.run(cb.focus_fire, "map1", 6, np.random.default_rng(battles_seed))
    np.testing.assert_array_equal(results["focus_fire"].scores, alone.scores)
    enemy = cb.FEATURE_NAMES.index("target_is_enemy")
    theta = np.zeros(cb.N_FEATURES)
    theta[enemy] = 50.0
    enemies = cb.run(cb.log_linear(theta), "map1", 6, np.random.default_rng(battles_seed),
                     record=True)
    np.testing.assert_array_equal(results["random_enemies"].scores, enemies.scores)
    T = enemies.trajectories
    assert (T.features[np.arange(T.n_decisions), T.actions, enemy] == 1).all(), "a friend was hit"
