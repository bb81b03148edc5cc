"""Group means with bootstrap intervals, paired differences and the normal interval."""

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from critique.stats import (
    bootstrap_ci,
    bootstrap_interval,
    group_means,
    paired_differences,
    proportion_ci,
    summarize,
)


def test_group_means_by_hand_and_independent_of_the_order_of_the_groups():
    frame = pd.DataFrame({"g": ["a", "a", "a", "b", "b"], "v": [1.0, 2.0, 3.0, 10.0, 20.0]})
    out = group_means(frame, ["g"], "v", seed=1)
    assert out["mean"].tolist() == [2.0, 15.0] and out["n"].tolist() == [3, 2]
    assert (out.ci_low <= out["mean"]).all() and (out["mean"] <= out.ci_high).all()
    assert out["ci_method"].tolist() == ["BCa", "percentile"]  # b has two values
    rng = np.random.default_rng(0)
    wide = pd.DataFrame({"g": np.repeat(["a", "b", "c"], 8), "v": rng.normal(size=24)})
    out = group_means(wide, ["g"], "v", seed=1)
    interleaved = wide.iloc[np.argsort(np.tile(np.arange(8), 3), kind="stable")]
    assert interleaved["g"].tolist()[:3] == ["a", "b", "c"]
    pd.testing.assert_frame_equal(out, group_means(interleaved, ["g"], "v", seed=1))
    # within a group the order of the values is the order of the resampled positions
    within = wide.iloc[[*range(7, -1, -1), *range(8, 24)]]
    moved = group_means(within, ["g"], "v", seed=1).set_index("g")
    assert moved.loc["a", "ci_low"] != out.set_index("g").loc["a", "ci_low"]
    assert moved.loc["a", "mean"] == pytest.approx(out.set_index("g").loc["a", "mean"])
    pd.testing.assert_frame_equal(moved.loc[["b", "c"]], out.set_index("g").loc[["b", "c"]])
    with pytest.raises(ValueError, match="no column"):
        group_means(frame, ["g"], "score")


def test_bootstrap_ci_covers_the_mean_and_needs_two_values():
    rng = np.random.default_rng(0)
    low, high = bootstrap_ci(rng.normal(5, 1, 200), rng=rng)
    assert low < 5 < high and high - low < 0.5
    assert np.isnan(bootstrap_ci(np.ones(1), rng=rng)).all()
    assert bootstrap_interval(np.ones(1), rng=rng).method == "none"


def test_bootstrap_interval_is_scipys_bca_and_deterministic():
    x = np.array([1.0, 2.0, 3.0, 10.0, 4.0, 0.5])
    got = bootstrap_interval(x, rng=np.random.default_rng(3), n_boot=999)
    ref = scipy.stats.bootstrap((x,), np.mean, n_resamples=999, method="BCa",
                                rng=np.random.default_rng(3)).confidence_interval
    assert got == (ref.low, ref.high, "BCa")
    assert got == bootstrap_interval(x, rng=np.random.default_rng(3), n_boot=999)
    pct = scipy.stats.bootstrap((x,), np.mean, n_resamples=999, method="percentile",
                                rng=np.random.default_rng(3)).confidence_interval
    assert (got.low, got.high) != (pct.low, pct.high)  # skewed data: BCa moves the interval


def test_bootstrap_falls_back_to_percentile_where_bca_is_undefined():
    rng = np.random.default_rng(0)
    assert bootstrap_interval(np.full(5, 2.5), rng=rng) == (2.5, 2.5, "percentile")
    low, high, method = bootstrap_interval(np.array([1.0, 3.0]), rng=rng)
    assert method == "percentile" and (low, high) == (1.0, 3.0)
    assert bootstrap_interval(np.array([1.0, 3.0, 2.0]), rng=rng).method == "BCa"


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"values": np.array([1.0, np.nan])}, "element 1 is not finite"),
    ({"values": np.ones((2, 2))}, "one-dimensional"),
    ({"n_boot": 0}, "n_boot"), ({"level": 1.0}, "level")])
def test_bootstrap_interval_rejects_bad_input(kwargs, match):
    args = {"values": np.arange(4.0), **kwargs}
    with pytest.raises(ValueError, match=match):
        bootstrap_interval(args.pop("values"), rng=np.random.default_rng(0), **args)


def _coverage(n, reps, rng):
    """Shares of ``reps`` normal samples of ``n`` values whose nominal 95% interval covers
    the mean: ``(bootstrap_interval, percentile bootstrap, Student's t)``."""
    hits = np.zeros(3)
    t = scipy.stats.t.ppf(0.975, n - 1)
    for _ in range(reps):
        x = rng.normal(0.0, 1.0, n)
        low, high, _ = bootstrap_interval(x, rng=rng, n_boot=1000)
        pct = scipy.stats.bootstrap((x,), np.mean, n_resamples=1000, method="percentile",
                                    rng=rng).confidence_interval
        half = t * x.std(ddof=1) / np.sqrt(n)
        hits += [low <= 0 <= high, pct.low <= 0 <= pct.high, abs(x.mean()) <= half]
    return hits / reps


@pytest.mark.parametrize("n", [5, 10])
def test_coverage_of_the_intervals_on_normal_data(n):
    """Measured once with 2,000 samples of each size and 9,999 resamples: BCa 84.5%,
    percentile 84.6%, t 95.7% with 5 values; 90.2%, 90.2%, 95.6% with 10. With few
    values a bootstrap interval is too narrow (it ignores the uncertainty of the
    spread). The bounds below only catch a broken interval (too narrow, or never
    missing), with 300 samples (standard error about 2 points)."""
    bca, pct, t = _coverage(n, 300, np.random.default_rng(n))
    print(f"n = {n}: coverage BCa {bca:.3f}, percentile {pct:.3f}, t {t:.3f}")
    assert 0.75 <= bca <= 0.98 and 0.75 <= pct <= 0.98
    assert 0.90 <= t <= 0.99
    assert bca < t  # the bootstrap's known shortfall with few values


def test_proportion_ci_is_wilsons_interval():
    low, high, method = proportion_ci(10, 10)
    assert method == "wilson" and high == pytest.approx(1.0) and 0.65 < low < 0.75
    low, high, _ = proportion_ci(3, 10)  # Wilson (1927): (p + z^2/2n -+ ...) / (1 + z^2/n)
    z, p, n = scipy.stats.norm.ppf(0.975), 0.3, 10
    centre, half = (p + z**2 / (2 * n)), z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    assert (low, high) == pytest.approx(((centre - half) / (1 + z**2 / n),
                                         (centre + half) / (1 + z**2 / n)))
    for args, match in [((11, 10), "successes"), ((0, 0), "trials"), ((1, 2, 0.0), "level")]:
        with pytest.raises(ValueError, match=match):
            proportion_ci(*args)


@pytest.mark.parametrize("n", [10, 40])
def test_coverage_of_the_wilson_interval(n):
    """The shares of findings over 10 collections (or draws) use Wilson's interval; its
    coverage is computed exactly here (the binomial probability of the counts whose
    interval holds p), over p = 0.01 ... 0.99. With 10 trials: mean 95.5%, lowest
    90.4% (at p = 0.01), 92.4% at p = 0.3. The bounds below only catch a broken
    interval."""
    cis = [proportion_ci(k, n) for k in range(n + 1)]
    ps = np.linspace(0.01, 0.99, 99)
    pmf = scipy.stats.binom.pmf(np.arange(n + 1)[:, None], n, ps)  # (k, p)
    holds = np.array([[c.low <= p <= c.high for p in ps] for c in cis])
    coverage = (pmf * holds).sum(0)
    print(f"n = {n}: Wilson coverage mean {coverage.mean():.3f}, lowest {coverage.min():.3f}")
    assert 0.93 <= coverage.mean() <= 0.97
    assert coverage.min() >= 0.85 and coverage.max() < 1.0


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
    assert all(type(v) is float for v in (mean, low, high, *summarize([4.0])))


def test_paired_means_are_the_group_means_of_the_paired_differences():
    from critique.stats import group_means, paired_differences, paired_means

    frame = pd.DataFrame({"repeat": [0, 0, 1, 1, 2, 2], "method": ["a", "b"] * 3,
                          "score": [1.0, 3.0, 2.0, 5.0, 0.0, 1.0]})
    got = paired_means(frame, ["repeat"], "method", "score", "a", ["method"], seed=3)
    want = group_means(paired_differences(frame, ["repeat"], "method", "score", "a"),
                       ["method"], "score", 3)
    pd.testing.assert_frame_equal(got, want)
    assert got["mean"].tolist() == [2.0]
    with pytest.raises(ValueError, match="baseline 'c' is not a level"):
        paired_means(frame, ["repeat"], "method", "score", "c", ["method"])
