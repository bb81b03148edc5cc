"""Statistics of the results: confidence intervals, group means and paired differences.

A leaf module (numpy, scipy and pandas only): ``bootstrap_interval`` (and
``bootstrap_ci``, its two bounds) and ``group_means`` for the tables and studies,
``proportion_ci`` for shares of successes (how often a finding holds),
``paired_differences`` for methods scored on the same data, and ``summarize``,
the normal-approximation interval of a set of battle scores.

The bootstrap intervals are ``scipy.stats.bootstrap``'s BCa (bias-corrected and
accelerated) intervals of the mean wherever BCa is defined. It is not defined, and
the interval falls back to the percentile bootstrap, named in the result's
``method`` (``group_means``' ``ci_method`` column), in exactly these cases:

* ``n == 2``: the jackknife has two values, the acceleration is 0 and the bias
  correction is only resampling noise, so BCa is the percentile interval;
* all values equal: the jackknife variance is 0 and the acceleration 0/0, so BCa
  is undefined; the percentile interval is the single value ``[v, v]``;
* any other case where scipy's BCa bounds come out NaN (a degenerate jackknife,
  e.g. values equal up to rounding).

With fewer than two values there is no interval: ``(nan, nan)`` and method ``"none"``.

Coverage on normal data (``tests/test_stats.py`` measures it by simulation): BCa
is no wider than the percentile bootstrap on symmetric data, and like it too
narrow with few values, because neither widens for the uncertainty of the
standard deviation as Student's t does. In 2,000 samples per size (9,999
resamples), a nominal 95% interval covered the mean in 84.5% (BCa), 84.6%
(percentile) and 95.7% (t) of the samples of 5 values, and 90.2%, 90.2% and
95.6% of the samples of 10. Read the intervals of 5 runs or 10 collections
with that in mind.

The shares (a finding's collections, :func:`proportion_ci`) use Wilson's score
interval, whose coverage the tests compute exactly from the binomial law: with 10
trials it covers p in 95.5% on average over p = 0.01 ... 0.99, and 90.4% at worst
(at p = 0.01).
"""

from __future__ import annotations

import math
import warnings
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import scipy.stats

__all__ = ["Interval", "bootstrap_ci", "bootstrap_interval", "group_means",
           "paired_differences", "paired_means", "proportion_ci", "summarize"]

N_BOOT = 9999
"""Bootstrap resamples per interval (scipy's default)."""


class Interval(NamedTuple):
    """A confidence interval and the method that produced it."""

    low: float
    high: float
    method: str
    """``"BCa"``, ``"percentile"`` (the fallbacks in the module docstring), ``"none"``
    (fewer than two values) or, for proportions, ``"wilson"``."""


def _check_level(n_boot: int, level: float) -> None:
    if isinstance(n_boot, bool) or not isinstance(n_boot, int | np.integer) or n_boot < 1:
        raise ValueError(f"n_boot must be an integer >= 1; got {n_boot!r}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1); got {level!r}")


def bootstrap_interval(values: np.ndarray, *, rng: np.random.Generator, n_boot: int = N_BOOT,
                       level: float = 0.95) -> Interval:
    """Bootstrap confidence interval of the mean of ``values`` ``(n,)``: BCa, or the
    percentile bootstrap where BCa is undefined (see the module docstring).

    Args:
        values: the sample, finite numbers.
        rng: the resamples' generator (the same generator state gives the same interval).
        n_boot: bootstrap resamples.
        level: confidence level.

    Returns:
        ``Interval(low, high, method)``; ``(nan, nan, "none")`` for fewer than two values.

    Raises:
        ValueError: if ``n_boot`` < 1, ``level`` is not in (0, 1), ``values`` is not
            one-dimensional or holds a NaN or an infinity.
    """
    _check_level(n_boot, level)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1:
        raise ValueError(f"values must be one-dimensional; got shape {values.shape}")
    if not np.isfinite(values).all():
        raise ValueError(f"values: element {int(np.flatnonzero(~np.isfinite(values))[0])} "
                         "is not finite")
    if len(values) < 2:
        return Interval(float("nan"), float("nan"), "none")

    def run(method: str) -> tuple[float, float]:
        with warnings.catch_warnings():  # BCa's NaN is handled below, openly
            warnings.simplefilter("ignore", scipy.stats.DegenerateDataWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            res = scipy.stats.bootstrap((values,), np.mean, n_resamples=int(n_boot),
                                        vectorized=True, confidence_level=level,
                                        method=method, rng=rng)
        return float(res.confidence_interval.low), float(res.confidence_interval.high)

    if len(values) > 2 and np.ptp(values) > 0:
        low, high = run("BCa")
        if np.isfinite(low) and np.isfinite(high):
            return Interval(low, high, "BCa")
    low, high = run("percentile")
    return Interval(low, high, "percentile")


def bootstrap_ci(values: np.ndarray, *, rng: np.random.Generator, n_boot: int = N_BOOT,
                 level: float = 0.95) -> tuple[float, float]:
    """The bounds ``(low, high)`` of :func:`bootstrap_interval` (BCa where defined)."""
    low, high, _ = bootstrap_interval(values, rng=rng, n_boot=n_boot, level=level)
    return low, high


def proportion_ci(successes: int, trials: int, level: float = 0.95) -> Interval:
    """Wilson score interval of a proportion ``successes / trials``.

    Wilson's interval stays inside [0, 1] and, unlike the normal (Wald) interval,
    does not collapse to a point at 0 or ``trials`` successes, which matters for
    the shares of 10 collections in which a finding holds.

    Raises:
        ValueError: if ``trials`` < 1, ``successes`` is not in ``[0, trials]`` or
            ``level`` is not in (0, 1).
    """
    if isinstance(trials, bool) or not isinstance(trials, int | np.integer) or trials < 1:
        raise ValueError(f"trials must be an integer >= 1; got {trials!r}")
    if isinstance(successes, bool) or not isinstance(successes, int | np.integer) \
            or not 0 <= successes <= trials:
        raise ValueError(f"successes must be an integer in [0, trials={trials}]; "
                         f"got {successes!r}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1); got {level!r}")
    ci = scipy.stats.binomtest(int(successes), int(trials)).proportion_ci(level, "wilson")
    return Interval(float(ci.low), float(ci.high), "wilson")


def group_means(frame: pd.DataFrame, by: list[str], value: str = "value", seed: int = 0
                ) -> pd.DataFrame:
    """Mean, bootstrap 95% CI and count of ``frame[value]`` per group of ``by``.

    Groups are visited in sorted order and group ``i`` draws its resamples from
    ``default_rng([seed, 7, i])``, so the result does not depend on the order of the
    groups' rows among each other. It does depend on the order of the rows within a
    group: the bootstrap resamples positions, so the same values in another order give
    another draw of the interval (not of the mean). Every caller here builds its frame
    in a fixed order, so each table is reproducible.

    Returns:
        One row per group: the ``by`` columns, ``mean``, ``ci_low``, ``ci_high``, ``n``
        and ``ci_method``, the interval's method (``"BCa"``, or ``"percentile"`` /
        ``"none"`` where BCa is undefined; see :func:`bootstrap_interval`).
    """
    missing = [c for c in [*by, value] if c not in frame.columns]
    if missing:
        raise ValueError(f"group_means: no column(s) {missing} in the frame")
    rows = []
    for i, (keys, group) in enumerate(frame.groupby(by, sort=True)):
        ci = bootstrap_interval(group[value].to_numpy(), rng=np.random.default_rng([seed, 7, i]))
        rows.append({**dict(zip(by, keys, strict=True)), "mean": group[value].mean(),
                     "ci_low": ci.low, "ci_high": ci.high, "n": len(group),
                     "ci_method": ci.method})
    return pd.DataFrame(rows)


def paired_differences(frame: pd.DataFrame, pairs: list[str], column: str, value: str,
                       baseline: Any) -> pd.DataFrame:
    """Each level of ``column`` minus ``baseline`` within the rows that share ``pairs``.

    For studies where every method (``column``) is scored on the same data (one row
    per method and pair, e.g. per noise level and repeat). The differences remove
    the variation the methods share, so their intervals are narrower than the
    scores' when the methods' scores are positively correlated across pairs (not
    otherwise); summarise them with :func:`group_means`.

    Returns:
        The ``pairs`` columns, ``column`` (every level but ``baseline``, sorted) and
        ``value``: the level's value minus the baseline's in the same pair.

    Raises:
        ValueError: if a column is missing, ``pairs`` is empty or contains ``column``,
            a value is missing (NaN), ``baseline`` is not a level of ``column``, or a
            pair has a method twice or lacks one.
    """
    missing = [c for c in [*pairs, column, value] if c not in frame.columns]
    if missing:
        raise ValueError(f"paired_differences: no column(s) {missing} in the frame")
    if not pairs or column in pairs:
        raise ValueError(f"paired_differences: pairs must be a non-empty list without "
                         f"{column!r}; got {pairs}")
    if frame[value].isna().any():
        row = frame.index[frame[value].isna().to_numpy()][0]
        raise ValueError(f"paired_differences: {value!r} is missing (NaN) in row {row}")
    if frame.duplicated([*pairs, column]).any():
        raise ValueError(f"paired_differences: some {column} occurs twice in a pair of {pairs}")
    wide = frame.pivot(index=pairs, columns=column, values=value)
    if baseline not in wide.columns:
        raise ValueError(f"paired_differences: baseline {baseline!r} is not a level of {column!r}")
    if wide.isna().any().any():
        raise ValueError(f"paired_differences: some pair of {pairs} lacks a {column}")
    return (wide.sub(wide[baseline], axis=0).drop(columns=baseline)
            .stack().rename(value).reset_index())


def paired_means(frame: pd.DataFrame, pairs: list[str], column: str, value: str,
                 baseline: Any, by: list[str], seed: int = 0) -> pd.DataFrame:
    """:func:`group_means` of :func:`paired_differences`: the mean of each level of
    ``column`` minus ``baseline`` within the rows that share ``pairs``, with its
    bootstrap 95% CI, per group of ``by`` (which names ``column`` to keep the levels
    apart).

    Raises:
        ValueError: as :func:`paired_differences` and :func:`group_means`.
    """
    return group_means(paired_differences(frame, pairs, column, value, baseline), by, value,
                       seed)


def summarize(scores: np.ndarray) -> tuple[float, float, float]:
    """Mean and normal-approximation 95% confidence interval ``(mean, low, high)``.

    For many values (the 100-200 battles of a score); with few values use
    :func:`bootstrap_interval`, or better a t-interval: ``1.96`` ignores the
    uncertainty of the standard deviation."""
    scores = np.asarray(scores, dtype=np.float64)
    mean = float(scores.mean())
    half = (1.96 * float(scores.std(ddof=1)) / math.sqrt(len(scores)) if len(scores) > 1
            else math.nan)
    return mean, mean - half, mean + half
