"""The study helpers behind notebooks 02, 03 and 06."""

import numpy as np
import pandas as pd
import pytest

from critique import UserModel
from critique.critics import FocusFireOracle, SimulatedUser
from critique.findings import CONTRADICTION_TOLERANCE
from critique.runner import repeated_study
from critique.studies import (
    any_label_problem,
    lambda_stability_summary,
    loss_task,
    stability_study,
    user_model_task,
)
from critique.teach import TeachSettings
from tests.helpers import stability_history


def test_any_label_problem_has_known_good_sets():
    X, mask, good = any_label_problem(np.random.default_rng(0), 300, max_good=4)
    assert X.shape == (300, 10, 8) and mask.shape == good.shape == (300, 10)
    assert not (good & ~mask).any(), "good actions are legal"
    k = good.sum(1)
    assert (k >= 1).all() and (k <= 4).all() and (mask.sum(1) >= k + 1).all()
    assert (k > 1).mean() > 0.5, "several equally good actions are common"


def _users():
    base = dict(oracle=FocusFireOracle(), look_rate=0.2, budget=None)
    return {0.0: SimulatedUser(**base), 0.3: SimulatedUser(**base, eps_plus_true=0.3,
                                                          eps_minus_true=0.3)}


def test_repeated_user_model_study_is_seeded_and_cached(tmp_path):
    models = {"paper": UserModel(), "noisy": UserModel(0.3, 0.3, 0.5)}
    args = ("map1", 1, models, 2)
    first = repeated_study(user_model_task, _users(), args, 2, seed=3, cache_dir=tmp_path)
    assert len(first) == 2 * 2 * 2
    assert {"user", "repeat", "model", "score", "labels"} <= set(first.columns)
    assert sorted(first.user.unique()) == [0.0, 0.3] and sorted(first.repeat.unique()) == [0, 1]
    assert len(list(tmp_path.glob("user_model_task-*.npz"))) == 4
    again = repeated_study(user_model_task, _users(), args, 2, seed=3, cache_dir=tmp_path)
    pd.testing.assert_frame_equal(first, again)
    fresh = repeated_study(user_model_task, _users(), args, 2, seed=3)
    pd.testing.assert_frame_equal(first, fresh)
    other = repeated_study(user_model_task, _users(), args, 2, seed=4)
    assert not first["score"].equals(other["score"])


def test_repeated_loss_study_has_every_loss_per_repeat():
    frame = repeated_study(loss_task, {"u": _users()[0.3]}, ("map2", 1, 2), 2, seed=0)
    assert set(frame.method) == {"expected_all", "naive", "naive_negatives",
                                 "expected_all_matched"}
    assert frame.groupby("repeat").size().tolist() == [4, 4]
    with pytest.raises(ValueError, match="repeats"):
        repeated_study(loss_task, {"u": _users()[0.3]}, ("map2", 1, 2), 0)


def test_stability_study_keeps_the_candidates_in_long_form():
    settings = TeachSettings(lambdas=(0.0, 0.25, 1.0), n_eval=2, practice_episodes=2,
                             fit_max_iter=5)
    study = stability_study({"u": _users()[0.0]}, 2, settings, seeds=1, seed=0)
    cands, history = study["candidates"], study["history"]
    assert list(cands.columns) == ["stage", "lambda", "value", "fit_iterations", "chosen",
                                   "user", "run"]
    assert list(cands["lambda"]) == [0.0, 0.25, 1.0] * 2
    assert list(cands["stage"]) == [1, 1, 1, 2, 2, 2]
    assert cands.groupby("stage")["chosen"].sum().tolist() == [1, 1]
    chosen = cands[cands["chosen"]].set_index("stage")
    assert history.set_index("stage")["lambda"].equals(chosen["lambda"])
    assert history.set_index("stage")["value"].equals(chosen["value"])
    # the table's layout: one U[lambda] column per lambda beside the stage's row
    assert [c for c in history.columns if c.startswith("U[")] == ["U[0.0]", "U[0.25]", "U[1.0]"]
    for lam, column in zip((0.0, 0.25, 1.0), ("U[0.0]", "U[0.25]", "U[1.0]"), strict=True):
        assert history[column].tolist() == cands[cands["lambda"] == lam]["value"].tolist()
    assert list(history.columns[-3:]) == ["user", "run", "contradicting"]
    # the flag of critique.findings.contradicting, empty where a stage is not compared
    compared = history["critique_loss_before"].notna()
    assert history["contradicting"][~compared].isna().all()
    assert (history["contradicting"][compared]
            == (history["critique_loss_after"] > history["critique_loss_before"]
                + CONTRADICTION_TOLERANCE)[compared]).all()
    # no clock in the table: the same seed gives the same table, column for column
    again = stability_study({"u": _users()[0.0]}, 2, settings, seeds=1, seed=0)["history"]
    assert "wall_time_s" not in history.columns
    pd.testing.assert_frame_equal(history, again, check_exact=True)


def test_the_lambda_stability_summary_reads_the_history():
    s = lambda_stability_summary(stability_history(), high=0.55, noisy=1.0)
    assert s["chosen"].loc["A"].tolist() == [0.2, 0.8]
    assert s["values"].iloc[0].tolist() == [2.5, -6.5]
    assert s["spread"].iloc[0].tolist() == [9.0, 6.0, 12.0]  # median, lowest, highest
    c = s["contradicting"]
    assert c.loc["all", ["stages", "contradicting"]].tolist() == [3, 1]  # A's stage 2
    assert c.loc["all", "lambda if contradicting"] == 0.8
    assert c.loc["all", "share if lambda > 0.55"] == 0.5  # A's 0.8 rose, B's 0.6 did not
    assert c.loc["all", "share if lambda <= 0.55"] == 0.0


def test_the_reference_table_summarises_every_policy_on_every_map():
    import critique.battle as cb
    from critique.stats import summarize
    from critique.studies import reference_table

    table = reference_table(("map1", "map2"), 4, seed=5)
    assert list(table.columns) == ["map", "policy", "mean", "ci_low", "ci_high", "wins",
                                   "timeouts", "steps", "return"]
    assert table.groupby("map").size().to_dict() == {"map1": 5, "map2": 5}
    again = cb.reference_scores("map2", 4, np.random.default_rng([5, 1]))["focus_fire"]
    row = table[(table["map"] == "map2") & (table["policy"] == "focus_fire")].iloc[0]
    assert (row["mean"], row["ci_low"], row["ci_high"]) == summarize(again.scores)
    assert row["wins"] == again.wins.mean()
