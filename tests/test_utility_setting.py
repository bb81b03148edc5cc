"""``utility=``: routed through ``fit`` and ``TeachingSession.select``, checked, saved."""

import dataclasses
import json

import numpy as np
import pytest

from critique import fit
from critique.importance import UTILITIES
from critique.objectives import combined_objective
from critique.sessions import SessionRecord, load_session, save_session
from critique.teach import TeachingSession, TeachSettings
from tests.helpers import edit_saved_state, random_trajectories

TINY = dict(practice_episodes=4, n_eval=2, fit_max_iter=15)

CHOICES = r"utility must be one of \('paper', 'truncated', 'pois', 'pdis'\)"


def test_fit_maximises_the_chosen_estimator(rng):
    T = random_trajectories(rng, J=20, behaviour=rng.normal(size=5) * 0.5)
    paper = fit(1.0, T, None, l2=0.01)
    truncated = fit(1.0, T, None, l2=0.01, utility="truncated")
    assert not np.array_equal(paper.theta, truncated.theta)
    for res, utility in ((paper, "paper"), (truncated, "truncated")):
        value = combined_objective(res.theta, 1.0, T, None, l2=0.01, utility=utility)[0]
        assert res.value == pytest.approx(value, rel=1e-12)
        # it improved its own objective from the start (the truncated one has kinks, so
        # its optimum need not be a stationary point)
        assert value > combined_objective(np.zeros(5), 1.0, T, None, utility=utility)[0]
    np.testing.assert_array_equal(fit(1.0, T, None, l2=0.01, utility="paper").theta, paper.theta)
    with pytest.raises(ValueError, match=CHOICES):
        fit(1.0, T, None, utility="per_decision")
    stepped = random_trajectories(rng, J=20, behaviour=rng.normal(size=5) * 0.5, steps=True)
    pdis = fit(1.0, stepped, None, l2=0.01, utility="pdis")
    value = combined_objective(pdis.theta, 1.0, stepped, None, l2=0.01, utility="pdis")[0]
    assert pdis.value == pytest.approx(value, rel=1e-12)
    assert value > combined_objective(np.zeros(5), 1.0, stepped, None, utility="pdis")[0]
    assert not np.array_equal(pdis.theta, fit(1.0, stepped, None, l2=0.01).theta)
    with pytest.raises(ValueError, match="no decision_step and decision_reward: utility 'pdis'"):
        fit(1.0, T, None, utility="pdis")  # a set without its steps


def test_teach_settings_check_the_utility_name():
    assert TeachSettings().utility == "paper"
    assert TeachSettings(utility="truncated").utility == "truncated"
    with pytest.raises(ValueError, match=CHOICES + r"; "
                                         r"got 'Truncated'"):
        TeachSettings(utility="Truncated")
    with pytest.raises(TypeError, match="utility must be a str"):
        TeachSettings(utility=1)  # type: ignore[arg-type]


@pytest.mark.parametrize("utility", UTILITIES)
def test_select_fits_with_the_sessions_utility(utility):
    session = TeachingSession(TeachSettings(system="rl", utility=utility, **TINY), None,
                              rng=np.random.default_rng(3))
    session.practice_stage()
    s, start = session.settings, session.theta.copy()
    expect = {u: fit(1.0, session.trajectories, None, s.user_model, theta0=start, l2=s.l2,
                     max_iter=s.fit_max_iter, ftol=s.fit_ftol, utility=u).theta
              for u in UTILITIES}
    assert len({e.tobytes() for e in expect.values()}) == len(UTILITIES)
    session.select()
    np.testing.assert_array_equal(session.theta, expect[utility])



@pytest.mark.parametrize("utility", ["paper", "truncated", "pdis"])
def test_sessions_save_the_utility_and_load_folders_saved_before_it(tmp_path, utility):
    session = TeachingSession(TeachSettings(system="rl", utility=utility, **TINY), None,
                              rng=np.random.default_rng(0))
    session.practice_stage()
    record = SessionRecord(
        settings=session.settings, theta=session.theta, best_value=-np.inf, best_theta=None,
        history=[], candidates=[], critiques=session.critiques,
        trajectories=session.trajectories, rng_state=session.rng.bit_generator.state)
    version = save_session(tmp_path / "s", record)
    assert json.loads((version / "session.json").read_text())["settings"]["utility"] == utility
    back = load_session(tmp_path / "s")
    assert back.settings == record.settings
    assert back.trajectories == session.trajectories and back.trajectories.has_steps
    # a folder written before the field existed has no "utility": it is the paper's
    edit_saved_state(version, lambda state: state["settings"].pop("utility"))
    old = load_session(tmp_path / "s").settings
    assert old == dataclasses.replace(record.settings, utility="paper")
    edit_saved_state(version, lambda state: state["settings"].update(utility="PDIS"))
    with pytest.raises(ValueError, match="utility must be one of"):
        load_session(tmp_path / "s")
