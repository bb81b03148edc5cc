"""Group means with bootstrap intervals, and atomic tables with provenance."""

import numpy as np
import pandas as pd
import pytest

from critique.results import bootstrap_ci, group_means, write_table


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


def test_write_table_is_atomic_and_writes_provenance(tmp_path):
    path = tmp_path / "t.csv"
    write_table(pd.DataFrame({"x": [1, 2]}), path, {"seed": 0}, index=False)
    assert path.read_text().splitlines() == ["x", "1", "2"]
    assert (tmp_path / "t.provenance.json").exists()
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind
