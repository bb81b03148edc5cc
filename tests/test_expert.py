import dataclasses
import json

import numpy as np
import pytest

from critique.battle import N_FEATURES, simulate
from critique.critics import (
    EXPERT_THETA_PATH,
    EXPERT_TOLERANCE,
    ExpertOracle,
    decision_states,
    expert_theta,
)
from critique.data import CritiqueSet
from critique.expert import (
    DEFAULT_SEARCH,
    SearchSettings,
    critique_set_sizes,
    greedy,
    learner_set_sizes,
    premise_check,
    save_expert,
    search,
    set_sizes,
    tolerance_sweep,
    uniform_within,
)
from critique.profiles import PARTICIPANTS, TABLE1_USERS


@pytest.fixture(scope="module")
def recording():
    return simulate(np.zeros(27), "map1", 1, np.random.default_rng(3))


def test_greedy_takes_the_best_legal_logit_ties_to_the_lowest_slot():
    X = np.zeros((1, 5, 10, 27))
    X[0, 0, [3, 6, 8], 0] = [1.0, 2.0, 2.0]  # 6 and 8 tie at the top
    X[0, 1, 9, 0] = 5.0
    mask = np.ones((1, 5, 10), dtype=bool)
    mask[0, 1, 9] = False  # the best of unit 1 is illegal
    X[0, 1, 2, 0] = 1.0
    theta = np.zeros(27)
    theta[0] = 1.0
    actions, logp = greedy(theta)(None, X, mask, np.zeros((1, 5)))
    assert actions[0, 0] == 6 and actions[0, 1] == 2
    np.testing.assert_array_equal(logp, 0.0)
    per_battle, _ = greedy(np.stack([theta, -theta]))(None, np.repeat(X, 2, 0),
                                                        np.repeat(mask, 2, 0), np.zeros((2, 5)))
    assert per_battle[0, 0] == 6 and per_battle[1, 0] == 0  # -theta: the lowest logit, slot 0
    with pytest.raises(ValueError, match="theta"):
        greedy(np.zeros(5))


class _FixedOracle:
    def __init__(self, good):
        self.good = good

    def good_actions(self, states, units, rng=None):
        return np.tile(self.good, (states.batch // 5 + 1, 1))[: states.batch]


def test_uniform_within_draws_every_action_of_the_set_and_nothing_else(recording):
    state = recording.state(0, 0)
    good = np.zeros((5, 10), dtype=bool)
    good[:, [5, 7, 9]] = True
    good[2] = False  # an empty O(s): falls back to the legal actions
    from critique.battle import features
    X, mask = features(state)
    policy = uniform_within(_FixedOracle(good))
    seen = {u: set() for u in range(5)}
    for v in np.linspace(0, 0.999, 30):
        a, logp = policy(state, X, mask, np.full((1, 5), v))
        for u in range(5):
            seen[u].add(int(a[0, u]))
        assert np.allclose(np.exp(-logp[0]), [3, 3, mask[0, 2].sum(), 3, 3])
    assert seen[0] == {5, 7, 9} and seen[2] == set(np.flatnonzero(mask[0, 2]).tolist())


class _Delegate:
    """An oracle that is not an ExpertOracle: ``uniform_within`` takes the generic path."""

    def __init__(self, oracle):
        self.oracle = oracle

    def good_actions(self, states, units, rng=None):
        return self.oracle.good_actions(states, units, rng)


def test_the_expert_shortcut_draws_what_the_oracle_says(recording):
    from critique.battle import features
    oracle = ExpertOracle(0.3)
    for t in range(0, int(recording.lengths[0]), 7):
        state = recording.state(0, t)
        X, mask = features(state)
        for v in (0.0, 0.3, 0.6, 0.99):
            u = np.full((1, 5), v)
            fast = uniform_within(oracle)(state, X, mask, u)
            slow = uniform_within(_Delegate(oracle))(state, X, mask, u)
            np.testing.assert_array_equal(fast[0], slow[0])
            np.testing.assert_allclose(fast[1], slow[1])


def test_expert_oracle_is_the_legal_actions_within_tolerance_of_the_best(recording):
    states, units, rows = decision_states(recording)
    mask = recording.trajectories.mask[rows]
    wide, exact = ExpertOracle(0.5), ExpertOracle(0.0)
    z = wide.logits(states, units)
    assert np.array_equal(np.isfinite(z), mask)
    expected = np.isfinite(z) & (z >= z.max(1, keepdims=True) - 0.5)
    np.testing.assert_array_equal(wide.good_actions(states, units), expected)
    small = exact.good_actions(states, units)
    assert small.any(1).all() and not (small & ~wide.good_actions(states, units)).any()
    np.testing.assert_array_equal(small[np.arange(len(rows)), z.argmax(1)], True)
    # the same sets from the recorded features of the decisions (a CritiqueSet's, say)
    X = recording.trajectories.features[rows]
    np.testing.assert_array_equal(wide.good_in(X, mask), expected)
    sizes = set_sizes(wide, X, mask)
    assert sizes.sum() == len(rows) and (sizes == np.bincount(expected.sum(1), minlength=11)).all()


def test_the_sizes_of_o_s_on_a_learners_battles_and_on_critiqued_states():
    oracle = ExpertOracle(EXPERT_TOLERANCE)
    sizes = learner_set_sizes(oracle, "map1", battles=3, seed=4)
    played = simulate(np.zeros(27), "map1", 3, None, rngs=[np.random.default_rng(c) for c in
                                                           np.random.SeedSequence(4).spawn(3)])
    T = played.trajectories
    assert sizes.sum() == T.mask.any(1).sum() and sizes[0] == 0  # every decision, once
    assert (learner_set_sizes(ExpertOracle(1e6), "map1", 3, 4)[2:].sum()) > sizes[2:].sum()
    # four states with O(s) = {0, 1}: labelled good {0} (a tie labelled in part), {0, 1},
    # {2} (a wrong good label), and a bad label only
    X = np.zeros((4, 10, 27))
    X[:, :2, 0] = 1.0  # actions 0 and 1 tie at the top under theta_0 > 0
    theta = np.zeros(27)
    theta[0] = 1.0
    mask = np.zeros((4, 10), bool)
    mask[:, :4] = True
    plus, minus = np.zeros_like(mask), np.zeros_like(mask)
    plus[0, 0] = plus[1, 0] = plus[1, 1] = plus[2, 2] = True
    minus[3, 3] = True
    row = critique_set_sizes(ExpertOracle(0.0, tuple(theta)), CritiqueSet(X, mask, plus, minus))
    assert (row["states"], row["good_labelled"]) == (4, 3)
    assert row["partial"] == row["outside"] == 1 / 3
    assert row["share_ties"] == 1.0 and row["size_2"] == 1.0


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "0.1"])
def test_expert_oracle_rejects_a_bad_tolerance(bad):
    with pytest.raises(ValueError, match=r"ExpertOracle\.tolerance"):
        ExpertOracle(bad)


def test_expert_oracle_rejects_a_bad_theta(tmp_path):
    with pytest.raises(ValueError, match=r"ExpertOracle\.theta"):
        ExpertOracle(0.1, (1.0, 2.0))
    with pytest.raises(ValueError, match=r"ExpertOracle\.theta"):
        ExpertOracle(0.1, (float("nan"),) * 27)
    path = tmp_path / "theta.json"
    path.write_text(json.dumps({"theta": [1.0, 2.0]}))
    with pytest.raises(ValueError, match=r"theta\.json"):
        expert_theta(path)
    with pytest.raises(ValueError, match=r"nothing\.json"):
        expert_theta(tmp_path / "nothing.json")
    for theta, message in (([float("nan")] * 27, r"theta\[0\] must be a finite number; got nan"),
                           (["a"] * 27, r"theta\[0\] must be a finite number; got 'a'"),
                           ([None] * 27, r"theta\[0\] must be a finite number; got None"),
                           ([[1]] * 27, r"theta\[0\] must be a finite number; got \[1\]"),
                           (5, "theta must be a list of 27 numbers; got int"),
                           ("a" * 27, "theta must be a list of 27 numbers; got str")):
        path.write_text(json.dumps({"theta": theta}))
        with pytest.raises(ValueError, match=rf"theta\.json: {message}"):
            expert_theta(path)
    path.write_bytes(b'{"theta": "\xff"}')
    with pytest.raises(ValueError, match=r"theta\.json: no expert theta"):
        expert_theta(path)


def test_the_saved_expert_carries_the_search_that_gives_it():
    record = json.loads(EXPERT_THETA_PATH.read_text())
    assert record["search"] == {k: list(v) if isinstance(v, tuple) else v
                                for k, v in dataclasses.asdict(DEFAULT_SEARCH).items()}
    theta = np.array(expert_theta())
    assert theta.shape == (27,) and np.isclose(np.linalg.norm(theta), 1.0)


def test_search_is_seeded_and_writes_what_it_finds(tmp_path):
    small = SearchSettings(maps=("map2",), population=6, elite=2, iterations=2, battles=3)
    a, history = search(small)
    b, _ = search(small)
    c, _ = search(dataclasses.replace(small, seed=1))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c) and np.isclose(np.linalg.norm(a), 1.0)
    assert list(history["iteration"]) == [0, 1]
    warm, _ = search(small, start=3.0 * np.asarray(expert_theta()))
    assert not np.allclose(warm, a)
    robust, _ = search(dataclasses.replace(small, tolerance=0.5))
    assert not np.allclose(robust, a)
    path = save_expert(a, small, tmp_path / "expert.json")
    np.testing.assert_array_equal(expert_theta(path), a)
    with pytest.raises(ValueError, match=r"SearchSettings\.elite"):
        SearchSettings(population=4, elite=5)
    with pytest.raises(ValueError, match=r"SearchSettings\.tolerance"):
        SearchSettings(tolerance=-1.0)
    with pytest.raises(TypeError, match=r"SearchSettings\.population must be an integer"):
        SearchSettings(population=2.5)
    with pytest.raises(TypeError, match=r"SearchSettings\.iterations must be an integer"):
        SearchSettings(iterations=True)
    with pytest.raises(ValueError, match=r"SearchSettings\.seed must be an integer >= 0"):
        SearchSettings(seed=-1)
    with pytest.raises(ValueError, match=r"SearchSettings\.maps must be a non-empty tuple"):
        SearchSettings(maps="map1")
    with pytest.raises(ValueError, match="unknown map 'map3'"):
        SearchSettings(maps=("map3",))
    with pytest.raises(ValueError, match=r"SearchSettings\.init_std must be a finite number"):
        SearchSettings(init_std=float("inf"))


def test_the_command_line_explains_itself_without_searching(capsys):
    from critique.expert import main

    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    assert stop.value.code == 0
    assert "--out PATH" in capsys.readouterr().out


def test_the_command_line_checks_its_out_path_before_searching(tmp_path, monkeypatch, capsys):
    import critique.expert as expert

    found = np.arange(N_FEATURES, dtype=float)
    monkeypatch.setattr(expert, "search", lambda settings, log: (found, None))
    for bad, why in ((tmp_path, "is a folder"),
                     (tmp_path / "no" / "e.json", f"its folder {tmp_path / 'no'} does not exist")):
        with pytest.raises(SystemExit) as stop:
            expert.main(["--out", str(bad)])
        assert stop.value.code == 2 and f"--out {bad}: {why}" in capsys.readouterr().err
    expert.main(["--out", str(tmp_path / "e.json")])
    np.testing.assert_array_equal(expert_theta(tmp_path / "e.json"), found)


@pytest.mark.slow
def test_the_full_search_reproduces_the_saved_expert():
    theta, _ = search(DEFAULT_SEARCH)
    np.testing.assert_allclose(theta, expert_theta(), rtol=0, atol=1e-12)


def test_premise_holds_for_the_users_oracle_and_fails_for_a_loose_one():
    """Small scale (30 battles): uniform within O(s) stays within 10 points of the greedy
    expert (and O(s) has ties on map2); with every legal action in O(s) it collapses."""
    ok = premise_check(ExpertOracle(EXPERT_TOLERANCE), "map1", battles=30, seed=123)
    assert ok.uniform[0] >= ok.greedy[0] - 10.0, ok
    assert ok.sizes[0] == 0 and ok.sizes.sum() > 30 * 20
    row = ok.row()
    assert np.isclose(sum(row[f"size_{k}"] for k in range(1, 6)) + row["size_6_plus"], 1.0)
    ties = premise_check(ExpertOracle(EXPERT_TOLERANCE), "map2", battles=30, seed=123)
    assert ties.uniform[0] >= ties.greedy[0] - 10.0 and ties.share_ties > 0, ties
    loose = premise_check(ExpertOracle(1e6), "map1", battles=30, seed=123)
    assert loose.greedy == ok.greedy  # the same battles
    assert loose.uniform[0] < loose.greedy[0] - 10.0
    with pytest.raises(ValueError, match="battles"):
        premise_check(ExpertOracle(0.1), "map1", battles=1)


def test_tolerance_sweep_has_a_row_per_map_and_tolerance():
    frame = tolerance_sweep([0.0, 1e6], maps=("map1", "map2"), battles=4, seed=5)
    assert list(frame["map"]) == ["map1", "map1", "map2", "map2"]
    assert (frame.groupby("map")["greedy"].nunique() == 1).all()
    wide = frame[frame["tolerance"] == 1e6]
    assert (wide["share_ties"] > 0.9).all() and (wide["uniform"] < wide["greedy"]).all()


def test_every_profile_uses_the_expert_oracle():
    for profile in [*TABLE1_USERS.values(), *PARTICIPANTS.values()]:
        assert profile.user.oracle == ExpertOracle(EXPERT_TOLERANCE), profile.name
