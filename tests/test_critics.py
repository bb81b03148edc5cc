import inspect
import typing

import numpy as np
import pytest

from critique.battle import simulate
from critique.critics import (
    ExpertOracle,
    FocusFireOracle,
    LabelProbabilities,
    RolloutOracle,
    SimulatedUser,
    decision_states,
)
from critique.data import CritiqueSet
from critique.human import HumanCritic
from critique.reacting import ReactingUser, reacting
from critique.teach import Critic


@pytest.fixture(scope="module")
def recordings():
    rng = np.random.default_rng(5)
    return [simulate(np.zeros(27), "map1", 1, rng) for _ in range(6)]


def test_oracle_sets_are_legal_enemies_and_often_ties(recordings):
    rec = recordings[0]
    states, units, rows = decision_states(rec)
    good = FocusFireOracle().good_actions(states, units)
    mask = rec.trajectories.mask[rows]
    assert good.any(1).all() and not (good & ~mask).any()
    assert not good[:, :5].any()  # never a friend
    assert (good.sum(1) > 1).mean() > 0.3  # several equally good actions is common


def test_rollout_oracle_prefers_what_rollouts_say(recordings):
    rec = recordings[1]
    states, units, rows = decision_states(rec)
    idx = np.arange(0, len(rows), max(1, len(rows) // 6))[:6]
    oracle = RolloutOracle(rollouts=4, tolerance=5.0)
    q = oracle.q_values(states.take(idx), units[idx], np.random.default_rng(0))
    good = oracle.good_actions(states.take(idx), units[idx], rng=np.random.default_rng(0))
    mask = rec.trajectories.mask[rows[idx]]
    assert np.array_equal(np.isfinite(q), mask)
    np.testing.assert_array_equal(good, q >= q.max(1, keepdims=True) - 5.0)
    with pytest.raises(ValueError, match="explicit rng"):
        oracle.good_actions(states.take(idx), units[idx])


def _rates(user, recordings, draws):
    """Good labels outside O and bad labels inside O, over many critiques."""
    wrong_plus = n_plus = wrong_minus = n_minus = 0
    rng = np.random.default_rng(11)
    for rec in recordings:
        states, units, rows = decision_states(rec)
        good = user.oracle.good_actions(states, units)
        X = rec.trajectories.features[rows]
        for _ in range(draws):
            C = user.critique(rec, rng=rng)
            # map each critiqued state back to its decision by its features
            where = [int(np.flatnonzero((X == x).all((1, 2)))[0]) for x in C.features]
            g = good[where]
            n_plus += C.plus.sum()
            wrong_plus += (C.plus & ~g).sum()
            n_minus += C.minus.sum()
            wrong_minus += (C.minus & g).sum()
    return wrong_plus, n_plus, wrong_minus, n_minus


def test_empirical_error_rates_match_the_true_rates(recordings):
    user = SimulatedUser(look_rate=0.5, p_good=0.8, p_bad=0.9, eps_plus_true=0.2,
                         eps_minus_true=0.3)
    wp, n_p, wm, n_m = _rates(user, recordings[:3], draws=8)
    for wrong, n, rate in ((wp, n_p, 0.2), (wm, n_m, 0.3)):
        assert n > 300
        # 99.9% normal-approximation binomial interval around the true rate
        half = 3.29 * np.sqrt(rate * (1 - rate) / n)
        assert abs(wrong / n - rate) <= half, (wrong, n, rate)


def test_noise_free_user_never_errs(recordings):
    wp, n_p, wm, n_m = _rates(SimulatedUser(look_rate=0.5), recordings[:2], draws=3)
    assert n_p > 0 and n_m > 0 and wp == 0 and wm == 0


def test_probabilities_match_frequencies(recordings):
    rec = recordings[2]
    user = SimulatedUser(look_rate=0.3, mistake_bias=2.0, p_single=0.5, eps_plus_true=0.25,
                         eps_minus_true=0.2)
    P = user.label_probabilities(rec)
    X = rec.trajectories.features[P.rows]
    draws = 600
    plus, minus = np.zeros(P.plus.shape), np.zeros(P.minus.shape)
    rng = np.random.default_rng(3)
    for _ in range(draws):
        C = user.critique(rec, rng=rng)
        where = [int(np.flatnonzero((X == x).all((1, 2)))[0]) for x in C.features]
        plus[where] += C.plus
        minus[where] += C.minus
    for freq, p in ((plus / draws, P.plus), (minus / draws, P.minus)):
        se = np.sqrt(p * (1 - p) / draws)
        assert np.all(np.abs(freq - p) <= 4.5 * se + 1e-9), np.abs(freq - p).max()
        assert p.sum() > 10


def test_budget_is_exact_and_counts_earlier_labels(recordings):
    user = SimulatedUser(look_rate=0.6, budget=17)
    C = user.critique(recordings[3], rng=np.random.default_rng(0))
    assert C.n_labels == 17
    C = user.critique(recordings[3], rng=np.random.default_rng(0), labels_so_far=12)
    assert C.n_labels == 5
    assert len(user.critique(recordings[3], rng=np.random.default_rng(0), labels_so_far=17)) == 0


def test_bad_knobs_and_missing_rng(recordings):
    with pytest.raises(ValueError, match="look_rate"):
        SimulatedUser(look_rate=1.5)
    for budget in (-1, 2.5, True, float("nan")):
        with pytest.raises(ValueError, match=r"SimulatedUser\.budget must be an integer >= 0"):
            SimulatedUser(budget=budget)
    assert SimulatedUser(budget=np.int64(3)).budget == 3
    for bias in (float("nan"), float("inf"), -1.0):
        with pytest.raises(ValueError, match=r"SimulatedUser\.mistake_bias must be a finite"):
            SimulatedUser(mistake_bias=bias)
    with pytest.raises(ValueError, match=r"SimulatedUser\.p_bad must be a finite number"):
        SimulatedUser(p_bad=float("nan"))
    for rate in (True, "0.1"):
        with pytest.raises(TypeError, match=r"SimulatedUser\.look_rate must be a real number"):
            SimulatedUser(look_rate=rate)
    with pytest.raises(TypeError, match=r"SimulatedUser\.oracle must have a good_actions"):
        SimulatedUser(oracle="expert")
    with pytest.raises(ValueError, match="explicit rng"):
        SimulatedUser().critique(recordings[0], rng=None)
    with pytest.raises(TypeError, match="got the class ExpertOracle"):
        SimulatedUser(oracle=ExpertOracle)


def test_a_recording_of_several_battles_is_refused():
    three = simulate(np.zeros(27), "map1", 3, np.random.default_rng(0), record=True)
    for critic in (SimulatedUser(), ReactingUser(SimulatedUser())):
        with pytest.raises(ValueError, match="recording holds 3 battles; a critic watches one"):
            critic.critique(three, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="recording holds 3 battles"):
        SimulatedUser().label_probabilities(three)


def _package_critics():
    """Every class of the package with a ``critique`` method (the critics)."""
    import importlib
    import pkgutil

    import critique

    found = set()
    for info in pkgutil.walk_packages(critique.__path__, "critique."):
        if info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        for obj in vars(module).values():
            if (inspect.isclass(obj) and obj.__module__ == info.name
                    and not getattr(obj, "_is_protocol", False)  # teach.Critic itself
                    and inspect.isfunction(getattr(obj, "critique", None))):
                found.add(obj)
    return found


def _human_critic(recording):
    """A person who has marked the first five decisions of ``recording``: target 5 good on
    decisions 0-2, target 6 bad on decisions 3-4 (or, where illegal, any legal enemy)."""
    critic = HumanCritic()
    critic.show(recording)
    marked = 0
    for step in range(critic.steps):
        for unit in critic.decisions(step):
            legal = np.flatnonzero(critic.legal(step, unit)[5:]) + 5
            if marked < 5 and len(legal):
                critic.mark(step, unit, int(legal[0]), good=marked < 3)
                marked += 1
    return critic


# for every critic of the package: how to make one ready to critique a recording, and the
# labels it gives to the first recording with 0 and with 25 labels already in the session
CRITICS = {SimulatedUser: (lambda rec: SimulatedUser(look_rate=1.0, budget=30), None, 5),
           HumanCritic: (_human_critic, 5, 5),
           ReactingUser: (lambda rec: reacting(SimulatedUser(look_rate=1.0, budget=30)), None, 5)}


def test_every_critic_satisfies_the_critic_protocol(recordings):
    assert _package_critics() == set(CRITICS), "add the new critic to CRITICS"
    for cls, (make, first, later) in CRITICS.items():
        sig = inspect.signature(cls.critique)
        params = list(sig.parameters.values())
        assert [p.name for p in params] == ["self", "recording", "rng", "labels_so_far"], cls
        assert params[1].kind in (params[1].POSITIONAL_ONLY, params[1].POSITIONAL_OR_KEYWORD)
        assert params[2].kind == params[2].KEYWORD_ONLY and params[2].default is params[2].empty
        assert params[3].kind == params[3].KEYWORD_ONLY and params[3].default == 0
        assert typing.get_type_hints(cls.critique)["return"] is CritiqueSet, cls
        critic = make(recordings[0])
        assert isinstance(critic, Critic), cls
        counts = []
        for labels_so_far in (0, 25):
            C = critic.critique(recordings[0], rng=np.random.default_rng(0),
                                labels_so_far=labels_so_far)
            assert isinstance(C, CritiqueSet) and len(C) > 0, cls
            counts.append(C.n_labels)
        if first is not None:
            assert counts[0] == first, (cls, counts)
        assert counts[1] == later, (cls, counts)  # a budget counts the session's earlier labels


def test_label_probabilities_are_the_probabilities_of_the_known_sets(recordings):
    rec = recordings[4]
    user = SimulatedUser(look_rate=0.4, eps_plus_true=0.1)
    P = user.label_probabilities(rec)
    assert isinstance(P, LabelProbabilities)
    rows = decision_states(rec)[2]
    np.testing.assert_array_equal(P.rows, rows)
    T = rec.trajectories
    states, units, _ = decision_states(rec)  # O(s) is the oracle's, inside the legal actions
    np.testing.assert_array_equal(P.good, user.oracle.good_actions(states, units) & T.mask[rows])
    assert P.good.any(axis=1).all() and not P.good.all()
    Q = user.probabilities(T.mask[rows], T.actions[rows], P.good)
    np.testing.assert_array_equal(Q.rows, np.arange(len(rows)))
    np.testing.assert_array_equal(Q.plus, P.plus)
    np.testing.assert_array_equal(Q.minus, P.minus)
    C = user.label(T.features[rows], T.mask[rows], T.actions[rows], P.good,
                   rng=np.random.default_rng(0))
    assert isinstance(C, CritiqueSet)
    with pytest.raises(ValueError, match="explicit rng"):
        user.label(T.features[rows], T.mask[rows], T.actions[rows], P.good, rng=None)



_INTEGERS_FROM_0 = ([-1, 2.5, float("nan"), "3", True], [0, 3])
_INTEGERS_FROM_1 = ([0, -1, 2.5, float("nan"), "3", True], [1, 4])
_NUMBERS_FROM_0 = ([-1, -0.5, float("nan"), float("inf"), "3", True], [0, 2.5])


@pytest.mark.parametrize("make, field, values", [
    (lambda v: FocusFireOracle(hp_tolerance=v), "FocusFireOracle.hp_tolerance",
     _INTEGERS_FROM_0),
    (lambda v: FocusFireOracle(distance_tolerance=v), "FocusFireOracle.distance_tolerance",
     _INTEGERS_FROM_0),
    (lambda v: RolloutOracle(rollouts=v), "RolloutOracle.rollouts", _INTEGERS_FROM_1),
    (lambda v: RolloutOracle(tolerance=v), "RolloutOracle.tolerance", _NUMBERS_FROM_0)])
def test_the_oracles_reject_a_bad_field_naming_it(make, field, values):
    bad, good = values
    for v in bad:
        with pytest.raises(ValueError, match=rf"{field} must be"):
            make(v)
    for v in good:
        make(v)
