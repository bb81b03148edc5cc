"""The study helpers behind notebooks 02, 03 and 06."""

import numpy as np
import pandas as pd
import pytest

from critique import UserModel
from critique.critics import FocusFireOracle, SimulatedUser
from critique.studies import any_label_problem, loss_task, repeated_study, user_model_task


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
