"""Reacting users (``critique.reacting``): the contradiction signals, the frustration, the
frustrated labelling, strength 0 as the wrapped user bit for bit, and Table 2's option."""

import dataclasses

import numpy as np
import pytest

from critique.battle import simulate
from critique.critics import ExpertOracle, SimulatedUser, decision_states, expert_theta
from critique.reacting import DEFAULTS, ReactingUser, reacting
from critique.teach import TeachingSession, TeachSettings

USER = SimulatedUser(ExpertOracle(), look_rate=0.2, eps_plus_true=0.1, eps_minus_true=0.0)


@pytest.fixture(scope="module")
def battles():
    """Recorded battles: three of the near-greedy expert, three of the uniform policy."""
    expert = 1000.0 * np.asarray(expert_theta())
    return {"good": [simulate(expert, "map1", 1, np.random.default_rng(i), record=True)
                     for i in range(3)],
            "bad": [simulate(np.zeros(27), "map1", 1, np.random.default_rng(10 + i), record=True)
                    for i in range(3)]}


def _wrong_share(rec):
    states, units, rows = decision_states(rec)
    good = USER.oracle.good_actions(states, units) & rec.trajectories.mask[rows]
    return float((~good[np.arange(len(rows)), rec.trajectories.actions[rows]]).mean())


def test_strength_zero_gives_the_wrapped_users_labels_bit_for_bit(battles):
    order = [battles["good"][0], battles["bad"][0], battles["good"][1], battles["bad"][1]]
    r = reacting(USER, strength=0.0)
    for i, rec in enumerate(order):
        a_rng, b_rng = np.random.default_rng(i), np.random.default_rng(i)
        assert r.critique(rec, rng=a_rng, labels_so_far=i) == USER.critique(
            rec, rng=b_rng, labels_so_far=i)
        assert a_rng.random() == b_rng.random()  # the same random numbers were drawn
    assert r.frame()["contradicted"].sum() >= 1 and r.frustration == 0.0


def test_strength_zero_runs_the_same_session_as_the_wrapped_user():
    settings = TeachSettings(practice_episodes=2, n_eval=2, fit_max_iter=5, lambdas=(0.0, 1.0))
    frames = []
    for critic in (USER, reacting(USER, strength=0.0)):
        s = TeachingSession(settings, critic, rng=np.random.default_rng(3))
        frames.append(s.run(3).drop(columns="wall_time_s"))
    assert frames[0].equals(frames[1])


def test_a_visibly_worse_battle_contradicts_and_a_better_one_lets_it_recover(battles):
    good, bad = battles["good"], battles["bad"]
    assert _wrong_share(bad[0]) - _wrong_share(good[0]) > DEFAULTS["threshold"]
    r = reacting(USER, strength=0.4, recovery=0.1)
    rng = np.random.default_rng(0)
    for rec in (good[0], bad[0], good[1], bad[1], bad[2]):
        r.critique(rec, rng=rng)
    f = r.frame()
    assert list(f["contradicted"][:4]) == [False, True, False, True]
    assert f["frustration"].iloc[:4].tolist() == pytest.approx([0.0, 0.4, 0.3, 0.7])
    np.testing.assert_allclose(f["share_rise"].iloc[1:4],
                               [_wrong_share(b) - _wrong_share(a) for a, b in
                                ((good[0], bad[0]), (bad[0], good[1]), (good[1], bad[1]))])
    assert np.isnan(f["share_rise"].iloc[0])


def test_a_battle_that_repeats_the_marked_mistakes_contradicts(battles):
    rec = battles["bad"][0]
    r = reacting(USER, strength=0.3, threshold=1.0)  # only the repeats can contradict
    first = r.critique(rec, rng=np.random.default_rng(0))
    r.critique(rec, rng=np.random.default_rng(1))  # the very same battle again
    row = r.log[1]
    bad = int(first.minus.sum())
    assert bad > 0 and row["remembered"] == row["repeated"] == bad  # eps- = 0: all on mistakes
    assert row["contradicted"] and r.frustration == pytest.approx(0.3)
    # a policy that makes no mistakes repeats none of them
    r2 = reacting(USER, strength=0.3, threshold=1.0, repeat_window=1000)
    r2.critique(rec, rng=np.random.default_rng(0))
    r2.critique(battles["good"][0], rng=np.random.default_rng(1))
    assert r2.log[1]["remembered"] == bad and r2.log[1]["repeated"] < bad / 2
    assert not r2.log[1]["contradicted"] and r2.frustration == 0.0


def test_a_frustrated_user_labels_with_the_frustrated_parameters(battles):
    r = reacting(USER, strength=1.0)
    u = r.labeller(1.0)
    assert r.labeller(0.0) is USER
    assert u.look_rate == pytest.approx(0.1) and u.p_good == pytest.approx(0.25)
    assert u.eps_plus_true == pytest.approx(0.2) and u.eps_minus_true == pytest.approx(0.1)
    assert (u.p_bad, u.p_single, u.mistake_bias, u.oracle) == (
        USER.p_bad, USER.p_single, USER.mistake_bias, USER.oracle)
    noisy = dataclasses.replace(USER, eps_plus_true=0.45, eps_minus_true=0.7)
    capped = reacting(noisy, error_rise=1.0).labeller(1.0)
    assert capped.eps_plus_true == 0.5 and capped.eps_minus_true == 0.7  # never below its own
    # the stage after a contradiction is labelled by labeller(frustration), same draws
    r.critique(battles["good"][0], rng=np.random.default_rng(0))
    got = r.critique(battles["bad"][0], rng=np.random.default_rng(1))
    assert r.frustration == 1.0
    assert got == r.labeller().critique(battles["bad"][0], rng=np.random.default_rng(1))
    row = r.log[1]
    assert row["look_rate"] == pytest.approx(0.1) and row["labels"] == got.n_labels
    assert row["good_labels"] + row["bad_labels"] == got.n_labels and row["states"] == len(got)


def test_frustration_means_fewer_looks_and_labels_and_more_errors(battles):
    calm, angry = reacting(USER, strength=0.0), reacting(USER, strength=1.0, recovery=0.0)
    angry.frustration = 1.0  # and it stays there
    totals = {}
    for name, r in (("calm", calm), ("angry", angry)):
        rng = np.random.default_rng(5)
        for _ in range(15):
            r.critique(battles["bad"][0], rng=rng)
        f = r.frame()
        assert (f["frustration"] == (1.0 if name == "angry" else 0.0)).all()
        totals[name] = f[["expected_looks", "labels", "good_labels", "errors"]].sum()
    assert totals["angry"]["expected_looks"] == pytest.approx(totals["calm"]["expected_looks"] / 2)
    assert totals["angry"]["labels"] < 0.75 * totals["calm"]["labels"]
    assert totals["angry"]["good_labels"] < 0.5 * totals["calm"]["good_labels"]
    err = {k: v["errors"] / v["labels"] for k, v in totals.items()}
    assert err["angry"] > err["calm"] + 0.03, err


def test_the_error_count_is_labels_on_the_wrong_side_of_the_oracle(battles):
    rec = battles["bad"][1]
    noisy = dataclasses.replace(USER, look_rate=1.0, eps_plus_true=0.3, eps_minus_true=0.3)
    r = reacting(noisy)
    C = r.critique(rec, rng=np.random.default_rng(2))
    states, units, rows = decision_states(rec)
    good = noisy.oracle.good_actions(states, units) & rec.trajectories.mask[rows]
    X = rec.trajectories.features[rows]
    idx = [int(np.flatnonzero((X == x).all(axis=(1, 2)))[0]) for x in C.features]
    ok = good[idx]
    assert r.log[0]["errors"] == int((C.plus & ~ok).sum() + (C.minus & ok).sum()) > 0


@pytest.mark.parametrize("name", [n for n in DEFAULTS if n != "repeat_window"])
@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan")])
def test_a_parameter_out_of_range_is_named_with_its_range(name, value):
    with pytest.raises(ValueError, match=rf"ReactingUser\.{name} must be in \[0, 1\]"):
        reacting(USER, **{name: value})


def test_other_bad_inputs_are_errors(battles):
    for value in (-1, 1.5):
        with pytest.raises(ValueError, match=r"repeat_window must be an integer >= 0"):
            reacting(USER, repeat_window=value)
    with pytest.raises(TypeError, match=r"ReactingUser\.strength must be a number"):
        reacting(USER, strength="strong")
    with pytest.raises(TypeError, match=r"ReactingUser\.user must be a SimulatedUser"):
        ReactingUser("P03")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['anger'\]"):
        reacting(USER, anger=1.0)
    with pytest.raises(ValueError, match="explicit rng"):
        reacting(USER).critique(battles["bad"][0], rng=None)


def test_participant_task_with_reacting_users():
    from critique.experiments import ExperimentSettings, participant_task

    settings = ExperimentSettings(practice_episodes=2, lambdas=(0.0, 1.0), n_eval=2, n_test=3,
                                  fit_max_iter=5, supervised_minutes=4.0, combined_minutes=12.0)
    plain = participant_task("P03", "combined", settings, rng=np.random.default_rng(2))
    zero = participant_task("P03", "combined", settings, 0.0, rng=np.random.default_rng(2))
    assert "reactions" not in plain
    assert {k: zero[k] for k in plain} == plain  # strength 0: the same session
    assert zero["strength"] == 0.0 and zero["frustration"] == 0.0
    assert len(zero["reactions"]) == zero["critique_battles"]
    assert zero["contradicted"] == sum(r["contradicted"] for r in zero["reactions"])
    leaves = dataclasses.replace(settings, captive=False, supervised_minutes=10.0)  # 8 stages
    strong = participant_task("P03", "combined", leaves, 0.6, rng=np.random.default_rng(2))
    assert 0 < strong["contradicted"] < len(strong["reactions"])
    f = 0.0
    for r in strong["reactions"]:  # the frustration follows its rule, stage by stage
        f = min(1.0, f + 0.6) if r["contradicted"] else max(0.0, f - DEFAULTS["recovery"])
        assert r["frustration"] == pytest.approx(f)
    assert strong["frustration"] == pytest.approx(f) and strong["strength"] == 0.6
