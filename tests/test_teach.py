import numpy as np
import pytest

from critique import fit
from critique.critics import SimulatedUser
from critique.teach import HISTORY_COLUMNS, TeachingSession, TeachSettings

TINY = dict(practice_episodes=3, n_eval=3, fit_max_iter=15, lambdas=(0.0, 0.5, 1.0))


USER = SimulatedUser(look_rate=0.2)


def _session(system, seed=0):
    return TeachingSession(TeachSettings(system=system, **TINY),
                           None if system == "rl" else USER, rng=np.random.default_rng(seed))


def test_chosen_lambda_is_the_argmax_of_the_measured_values():
    s = _session("combined")
    for _ in range(3):
        row = s.run_stage()
        cands = s.candidates_frame().query(f"stage == {row['stage']}")
        assert list(cands["lambda"]) == list(TINY["lambdas"])
        values = list(cands["value"])
        assert row["lambda"] == TINY["lambdas"][int(np.argmax(values))]
        assert row["value"] == max(values)
        assert list(cands["chosen"]) == [lam == row["lambda"] for lam in TINY["lambdas"]]
        assert row["fit_iterations"] == cands["fit_iterations"].sum()
    frame = s.frame()
    assert list(frame.columns) == list(HISTORY_COLUMNS)
    assert list(s.candidates_frame().columns) == ["stage", "lambda", "value",
                                                  "fit_iterations", "chosen"]
    assert list(s.candidates_frame()["stage"]) == [1, 1, 1, 2, 2, 2, 3, 3, 3]
    assert list(frame["episodes"]) == [3, 6, 9]
    assert (np.diff(frame["labels"]) >= 0).all()
    assert list(frame["best_value"]) == list(np.maximum.accumulate(frame["value"]))


def test_the_history_of_a_new_session_has_its_columns_and_no_rows():
    frame = _session("combined").frame()
    assert len(frame) == 0 and list(frame.columns) == list(HISTORY_COLUMNS)
    assert list(_session("rl").candidates_frame().columns) == ["stage", "lambda", "value",
                                                               "fit_iterations", "chosen"]


def test_the_chosen_theta_is_the_fit_at_the_chosen_lambda():
    s = _session("combined", seed=4)
    s.critique_stage()
    s.practice_stage()
    start = s.theta.copy()
    row = s.select()
    assert row["lambda"] in s.settings.grid
    for lam in s.settings.grid:  # the fits are chained from the current theta
        expect = fit(lam, s.trajectories, s.critiques, s.settings.user_model, theta0=start,
                     l2=s.settings.l2, max_iter=s.settings.fit_max_iter,
                     ftol=s.settings.fit_ftol)
        start = expect.theta
        if lam == row["lambda"]:
            np.testing.assert_array_equal(s.theta, expect.theta)


def test_pure_systems_are_special_cases():
    rl = _session("rl")
    rl.run(2)
    assert rl.settings.grid == (1.0,) and len(rl.critiques) == 0
    assert len(rl.trajectories) == 6 and set(rl.frame()["lambda"]) == {1.0}
    sup = _session("supervised")
    sup.run(2)
    assert sup.settings.grid == (0.0,) and len(sup.trajectories) == 0
    assert len(sup.critiques) > 0 and set(sup.frame()["lambda"]) == {0.0}


def test_same_seed_same_session():
    a, b = _session("combined", seed=9), _session("combined", seed=9)
    fa, fb = a.run(2), b.run(2)
    cols = [c for c in fa.columns if c != "wall_time_s"]
    assert fa[cols].equals(fb[cols])
    np.testing.assert_array_equal(a.theta, b.theta)


def test_settings_and_session_errors():
    with pytest.raises(ValueError, match="system must be one of"):
        TeachSettings(system="magic")
    with pytest.raises(ValueError, match="lambdas"):
        TeachSettings(lambdas=(0.5, 2.0))
    with pytest.raises(ValueError, match="lambdas must be distinct"):
        TeachSettings(lambdas=(0.5, 0.5))
    with pytest.raises(ValueError, match="lambdas must be distinct"):
        TeachSettings(lambdas=(0.3, 0.30000000000000004))
    assert TeachSettings(lambdas=(0.21, 0.24)).lambdas == (0.21, 0.24)
    with pytest.raises(ValueError, match="needs a critic"):
        TeachingSession(TeachSettings(), None, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="explicit rng"):
        TeachingSession(TeachSettings(system="rl"), None, rng=0)
    with pytest.raises(ValueError, match=r"TeachSettings\.map: unknown map 'map3'"):
        TeachSettings(map="map3")
    assert TeachSettings(map="random").map == "random"
    with pytest.raises(ValueError, match=r"explore_divisor must be 1 <= low <= high"):
        TeachSettings(explore_divisor=(0.5, 1.0))


@pytest.mark.parametrize(("field", "value", "error", "message"), [
    ("l2", -1.0, ValueError, r"TeachSettings\.l2 must be a finite number >= 0"),
    ("l2", float("nan"), ValueError, r"TeachSettings\.l2 must be a finite number >= 0"),
    ("l2", "x", TypeError, r"TeachSettings\.l2 must be a real number; got str"),
    ("fit_ftol", -1.0, ValueError, r"TeachSettings\.fit_ftol must be a finite number"),
    ("user_model", None, TypeError, r"TeachSettings\.user_model must be a UserModel"),
    ("user_model", (0, 0, 0.5), TypeError, r"TeachSettings\.user_model must be a UserModel"),
    ("explore_divisor", (1, float("inf")), ValueError,
     r"TeachSettings\.explore_divisor must be a finite number"),
    ("explore_divisor", (1, 2, 3), ValueError, r"explore_divisor must be a tuple \(low, high\)"),
    ("explore_prob", True, TypeError, r"TeachSettings\.explore_prob must be a real number"),
    ("explore_prob", "0.2", TypeError, r"TeachSettings\.explore_prob must be a real number"),
    ("lambdas", (True, 0.5), TypeError, r"TeachSettings\.lambdas must be a real number"),
    ("lambdas", [0.0, 1.0], ValueError, r"lambdas must be a non-empty tuple"),
    ("lambdas", "01", ValueError, r"lambdas must be a non-empty tuple"),
])
def test_settings_name_a_bad_field_before_anything_runs(field, value, error, message):
    with pytest.raises(error, match=message):
        TeachSettings(**{field: value})


@pytest.mark.parametrize(("kwargs", "error", "message"), [
    ({"theta": np.zeros(5)}, ValueError, r"TeachingSession\.theta must be 27 finite numbers"),
    ({"theta": np.full(27, np.nan)}, ValueError, r"TeachingSession\.theta must be 27 finite"),
    ({"best_theta": np.zeros(3)}, ValueError, r"TeachingSession\.best_theta must be 27"),
    ({"best_value": "x"}, TypeError, r"TeachingSession\.best_value must be a real number"),
    ({"best_value": float("nan")}, ValueError, r"TeachingSession\.best_value must be a number"),
    ({"critiques": [1]}, TypeError, r"TeachingSession\.critiques must be a CritiqueSet"),
    ({"trajectories": None}, TypeError, r"TeachingSession\.trajectories must be a "
                                        r"TrajectorySet"),
])
def test_a_session_checks_what_it_is_given(kwargs, error, message):
    with pytest.raises(error, match=message):
        TeachingSession(TeachSettings(system="rl"), None, rng=np.random.default_rng(0),
                        **kwargs)


def test_a_session_of_critiques_of_another_shape_or_settings_that_are_not_is_refused():
    from tests.helpers import random_critiques

    C = random_critiques(np.random.default_rng(0), M=2, A=4, d=27)
    with pytest.raises(ValueError, match=r"TeachingSession\.critiques: \(A, d\) = \(4, 27\)"):
        TeachingSession(TeachSettings(system="supervised"), None,
                        rng=np.random.default_rng(0), critiques=C)
    with pytest.raises(TypeError, match=r"TeachingSession\.settings must be a TeachSettings"):
        TeachingSession({"system": "rl"}, None, rng=np.random.default_rng(0))


def test_a_critic_that_is_not_one_is_a_type_error():
    from critique.critics import SimulatedUser
    from critique.profiles import get_profile

    rng = np.random.default_rng(0)
    with pytest.raises(TypeError, match=r"got Profile \(for a Profile, pass its .user\)"):
        TeachingSession(TeachSettings(), get_profile("User 3"), rng=rng)
    with pytest.raises(TypeError, match="got the class SimulatedUser"):
        TeachingSession(TeachSettings(), SimulatedUser, rng=rng)
    with pytest.raises(TypeError, match="critic must have a critique"):
        TeachingSession(TeachSettings(), "User 3", rng=rng)
    session = TeachingSession(TeachSettings(system="rl"), None, rng=rng)
    with pytest.raises(ValueError, match="stages must be an integer >= 1; got 0"):
        session.run(0)
    with pytest.raises(TypeError, match="stages must be an integer; got float"):
        session.run(2.0)


def test_evaluate_policies_plays_every_policy_on_the_same_battles():
    from critique.battle import evaluate_policies

    theta = np.zeros(27)
    values = evaluate_policies(np.stack([theta, theta, theta + 1.0]), "map1", 3, seed=5)
    assert values.shape == (3,) and values[0] == values[1]
    np.testing.assert_array_equal(evaluate_policies(theta, "map1", 3, seed=5), values[:1])


def _count_battles(monkeypatch):
    """Wrap the simulator calls of ``critique.teach`` and count the battles they play."""
    import critique.teach as teach

    played = {"recorded": 0, "practice": 0, "evaluated": 0}
    simulate, evaluate = teach.simulate, teach.evaluate_policies

    def counting_simulate(thetas, map, n, rng, **kw):
        played["recorded" if kw.get("record") else "practice"] += n
        return simulate(thetas, map, n, rng, **kw)

    def counting_evaluate(thetas, map, n, seed):
        played["evaluated"] += len(np.atleast_2d(thetas)) * n
        return evaluate(thetas, map, n, seed)

    monkeypatch.setattr(teach, "simulate", counting_simulate)
    monkeypatch.setattr(teach, "evaluate_policies", counting_evaluate)
    return played


@pytest.mark.parametrize("system", ["combined", "supervised", "rl"])
def test_the_battle_counters_count_what_was_simulated(monkeypatch, system):
    played = _count_battles(monkeypatch)
    s = _session(system, seed=2)
    if system == "rl":
        s.baseline()
    frame = s.run(2)
    assert s.battles() == {"critique_battles": played["recorded"],
                           "practice_battles": played["practice"],
                           "validation_battles": played["evaluated"]}
    grid = len(s.settings.grid)
    assert s.critique_battles == (0 if system == "rl" else 2)
    assert s.practice_battles == (0 if system == "supervised" else 2 * TINY["practice_episodes"])
    assert s.validation_battles == (2 * grid + (system == "rl")) * TINY["n_eval"]
    last = frame.iloc[-1]  # the history carries the counters so far
    assert [last[k] for k in s.battles()] == list(s.battles().values())


def test_select_as_the_supervised_system_is_the_supervised_fit(rng):
    combined = _session("combined", seed=5)
    combined.critique_stage()
    critiques = combined.critiques
    row = combined.select(system="supervised")
    assert row["lambda"] == 0.0 and row["fits"] == 1
    assert list(combined.candidates_frame()["lambda"]) == [0.0]
    # the same fit as the supervised system's first stage on the same critiques
    supervised = TeachingSession(TeachSettings(system="supervised", **TINY), None,
                                 rng=np.random.default_rng(5), critiques=critiques)
    supervised.select()
    np.testing.assert_array_equal(combined.theta, supervised.theta)
    expect = fit(0.0, supervised.trajectories, critiques, supervised.settings.user_model,
                 theta0=np.zeros(27), l2=supervised.settings.l2,
                 max_iter=supervised.settings.fit_max_iter, ftol=supervised.settings.fit_ftol)
    np.testing.assert_array_equal(combined.theta, expect.theta)
    with pytest.raises(ValueError, match="system must be one of"):
        combined.select(system="magic")


def test_a_session_resumed_from_its_history_goes_on_counting():
    s = _session("combined", seed=3)
    s.run(1)
    resumed = TeachingSession(s.settings, USER, rng=np.random.default_rng(4), theta=s.theta,
                              critiques=s.critiques, trajectories=s.trajectories,
                              history=list(s.history))
    assert resumed.battles() == s.battles() and resumed.practice_battles == 3
    resumed.run_stage()
    assert resumed.history[-1]["practice_battles"] == 6


def _stable_case(selection, **settings):
    """A combined session after one critique and practice stage whose validation is rigged
    so that the best validated candidate, lambda = 1 (pure practice), contradicts the
    critiques more than the current policy does."""
    settings = {**TINY, **settings}
    s = TeachingSession(TeachSettings(system="combined", selection=selection, **settings),
                        SimulatedUser(look_rate=0.5), rng=np.random.default_rng(1))
    s.critique_stage()
    s.practice_stage()
    s.select(system="supervised")  # the current policy fits the critiques
    s.evaluate = lambda thetas, seed: np.linspace(0.0, 10.0, len(thetas))  # lambda = 1 wins
    return s


def test_best_takes_the_best_validated_even_when_it_contradicts_the_critiques():
    s = _stable_case("best")
    row = s.select()
    assert row["lambda"] == 1.0 and row["critique_loss_after"] > row["critique_loss_before"]


def test_stable_keeps_the_best_validated_of_the_candidates_that_keep_the_critiques():
    s = _stable_case("stable", stable_tolerance=0.0)
    start = s.theta.copy()
    row = s.select()
    cands = s.candidates_frame().query("stage == 2")
    assert row["lambda"] < 1.0 and row["critique_loss_after"] <= row["critique_loss_before"]
    assert s.critique_loss(s.theta) == row["critique_loss_after"]
    assert list(cands["chosen"]) == [lam == row["lambda"] for lam in TINY["lambdas"]]
    # the chosen one is the best validated among those within the tolerance
    thetas = []
    for lam in s.settings.grid:
        start = fit(lam, s.trajectories, s.critiques, s.settings.user_model, theta0=start,
                    l2=s.settings.l2, max_iter=s.settings.fit_max_iter,
                    ftol=s.settings.fit_ftol).theta
        thetas.append(start)
    ok = [lam for lam, t in zip(s.settings.grid, thetas, strict=True)
          if s.critique_loss(t) <= row["critique_loss_before"]]
    assert row["lambda"] == max(ok)


def test_stable_with_a_wide_tolerance_is_best():
    row = _stable_case("stable", stable_tolerance=1e9).select()  # the tolerance admits lambda = 1
    assert row["lambda"] == 1.0 and row["critique_loss_after"] > row["critique_loss_before"]
    frames = []
    for selection in ("best", "stable"):
        s = TeachingSession(TeachSettings(system="combined", selection=selection,
                                          stable_tolerance=1e9, **TINY), USER,
                            rng=np.random.default_rng(2))
        frames.append(s.run(2).drop(columns="wall_time_s"))
    assert frames[0].equals(frames[1])


def test_stable_keeps_the_current_policy_when_no_candidate_qualifies():
    s = _stable_case("stable", stable_tolerance=0.0)
    best_value, theta = s.best_value, s.theta.copy()
    loss = s.critique_loss
    s.critique_loss = lambda t: loss(t) if np.array_equal(t, theta) else np.inf
    row = s.select()
    np.testing.assert_array_equal(s.theta, theta)
    assert np.isnan(row["lambda"]) and np.isnan(row["value"])
    assert row["critique_loss_after"] == row["critique_loss_before"]
    assert s.best_value == best_value == row["best_value"]
    assert not s.candidates_frame().query("stage == 2")["chosen"].any()
    assert np.isfinite(best_value)


def test_selection_errors():
    with pytest.raises(ValueError, match=r"selection must be one of \('best', 'stable'\); "
                                         r"got 'safest'"):
        TeachSettings(selection="safest")
    for bad in (-0.1, float("nan"), float("inf"), "0.1", True):
        with pytest.raises(ValueError, match="stable_tolerance must be a finite number >= 0"):
            TeachSettings(stable_tolerance=bad)
    assert TeachSettings().selection == "best"
