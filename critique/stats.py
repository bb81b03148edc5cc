"""Statistics of the results: confidence intervals, group means and paired differences.

A leaf module (numpy and pandas only): ``bootstrap_ci`` and ``group_means`` for the
tables and studies, ``paired_differences`` for methods scored on the same data,
and ``summarize``, the normal-approximation interval of a set of battle scores.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

__all__ = ["bootstrap_ci", "group_means", "paired_differences", "summarize"]


def bootstrap_ci(values: np.ndarray, *, rng: np.random.Generator, n_boot: int = 2000,
                 level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean of ``values`` ``(n,)``.

    With few values the percentile bootstrap is too narrow: on normal data a
    nominal 95% interval covered the mean in 84% of 2,000 trials with ``n = 5``
    and in 90% with ``n = 10`` (``n_boot = 1000``). Read the intervals of the
    tables (5 runs per cell, 10 collections per study) with that in mind.

    Returns ``(nan, nan)`` for fewer than two values.
    """
    if int(n_boot) < 1 or not 0 < level < 1:
        raise ValueError(f"need n_boot >= 1 and 0 < level < 1; got {n_boot} and {level}")
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 2:
        return float("nan"), float("nan")
    means = values[rng.integers(0, len(values), (n_boot, len(values)))].mean(axis=1)
    alpha = (1 - level) / 2
    low, high = np.quantile(means, [alpha, 1 - alpha])
    return float(low), float(high)


def group_means(frame: pd.DataFrame, by: list[str], value: str = "value", seed: int = 0
                ) -> pd.DataFrame:
    """Mean, bootstrap 95% CI and count of ``frame[value]`` per group of ``by``.

    Groups are visited in sorted order and group ``i`` draws its resamples from
    ``default_rng([seed, 7, i])``, so the result does not depend on row order.

    Returns:
        One row per group: the ``by`` columns, ``mean``, ``ci_low``, ``ci_high``, ``n``.
    """
    missing = [c for c in [*by, value] if c not in frame.columns]
    if missing:
        raise ValueError(f"group_means: no column(s) {missing} in the frame")
    rows = []
    for i, (keys, group) in enumerate(frame.groupby(by, sort=True)):
        low, high = bootstrap_ci(group[value].to_numpy(), rng=np.random.default_rng([seed, 7, i]))
        rows.append({**dict(zip(by, keys, strict=True)), "mean": group[value].mean(),
                     "ci_low": low, "ci_high": high, "n": len(group)})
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


def summarize(scores: np.ndarray) -> tuple[float, float, float]:
    """Mean and normal-approximation 95% confidence interval ``(mean, low, high)``."""
    scores = np.asarray(scores, dtype=np.float64)
    mean = float(scores.mean())
    half = 1.96 * float(scores.std(ddof=1)) / np.sqrt(len(scores)) if len(scores) > 1 else np.nan
    return mean, mean - half, mean + half
