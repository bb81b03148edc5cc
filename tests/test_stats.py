"""Group means with bootstrap intervals, paired differences and the normal interval."""

import numpy as np
import pandas as pd
import pytest

from critique.stats import bootstrap_ci, group_means, paired_differences, summarize


def test_group_means_by_hand_and_independent_of_row_order():
    frame = pd.DataFrame({"g": ["a", "a", "a", "b", "b"], "v": [1.0, 2.0, 3.0, 10.0, 20.0]})
    out = group_means(frame, ["g"], "v", seed=1)
    assert out["mean"].tolist() == [2.0, 15.0] and out["n"].tolist() == [3, 2]
    assert (out.ci_low <= out["mean"]).all() and (out["mean"] <= out.ci_high).all()
    shuffled = group_means(frame.sample(frac=1, random_state=0), ["g"], "v", seed=1)
    pd.testing.assert_frame_equal(out, shuffled)
    with pytest.raises(ValueError, match="no column"):
        group_means(frame, ["g"], "score")


def test_bootstrap_ci_covers_the_mean_and_needs_two_values():
    rng = np.random.default_rng(0)
    low, high = bootstrap_ci(rng.normal(5, 1, 200), rng=rng)
    assert low < 5 < high and high - low < 0.5
    assert np.isnan(bootstrap_ci(np.ones(1), rng=rng)).all()


def test_paired_differences_subtract_the_baseline_within_each_pair():
    frame = pd.DataFrame({"noise": [0, 0, 0, 0, 1, 1], "repeat": [0, 0, 1, 1, 0, 0],
                          "method": ["a", "b", "b", "a", "a", "b"],
                          "score": [1.0, 4.0, 7.0, 2.0, 10.0, 9.0], "labels": 3})
    got = paired_differences(frame, ["noise", "repeat"], "method", "score", "a")
    assert got.to_dict("list") == {"noise": [0, 0, 1], "repeat": [0, 1, 0],
                                   "method": ["b", "b", "b"], "score": [3.0, 5.0, -1.0]}
    with pytest.raises(ValueError, match="baseline 'c'"):
        paired_differences(frame, ["noise", "repeat"], "method", "score", "c")
    with pytest.raises(ValueError, match="lacks a method"):
        paired_differences(frame.iloc[:5], ["noise", "repeat"], "method", "score", "a")
    with pytest.raises(ValueError, match="twice"):
        paired_differences(frame, ["noise"], "method", "score", "a")
    with pytest.raises(ValueError, match="no column"):
        paired_differences(frame, ["seed"], "method", "score", "a")
    with pytest.raises(ValueError, match="non-empty list"):
        paired_differences(frame, ["noise", "method"], "method", "score", "a")
    with pytest.raises(ValueError, match=r"'score' is missing \(NaN\) in row 3"):
        paired_differences(frame.assign(score=[1, 4, 7, None, 10, 9]), ["noise", "repeat"],
                           "method", "score", "a")


def test_summarize_is_the_mean_and_normal_interval():
    mean, low, high = summarize([1.0, 2.0, 3.0, 6.0])
    half = 1.96 * np.std([1.0, 2.0, 3.0, 6.0], ddof=1) / 2
    assert mean == 3.0 and (low, high) == (3.0 - half, 3.0 + half)
    assert summarize([4.0])[0] == 4.0 and np.isnan(summarize([4.0])[1:]).all()
