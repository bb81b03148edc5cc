"""Writing result tables with their provenance, and bootstrap confidence intervals.

Every table is a CSV written atomically, with ``<name>.provenance.json`` beside
it: the settings, the seed, the package versions and the git commit.
"""

from __future__ import annotations

import json
import platform
import subprocess
from dataclasses import asdict, is_dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import critique
from critique.atomic import write_text

__all__ = ["bootstrap_ci", "group_means", "paired_differences", "provenance", "write_table"]

_PACKAGES = ("numpy", "scipy", "pandas", "cvxpy", "gymnasium", "matplotlib", "dask", "numba")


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


_REPOSITORY = Path(__file__).resolve().parent.parent


def _git_commit(root: Path = _REPOSITORY) -> str | None:
    """The commit of the repository at ``root``, with ``-dirty`` if its source has changed;
    ``None`` outside a git repository."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=root, timeout=10, check=True)
        # dirty: a tracked file changed outside the generated outputs (notebooks run in
        # place, figures, tables), or a file in the package that git does not track
        dirty = any(subprocess.run(["git", "status", "--porcelain", *args],
                                   capture_output=True, text=True, timeout=10,
                                   cwd=root).stdout.strip()
                    for args in (["--untracked-files=no", "--", ".", ":!notebooks", ":!figures",
                                  ":!data"], ["--untracked-files=normal", "--", "critique"]))
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def versions() -> dict[str, str | None]:
    """The versions of critique, Python and the libraries a result depends on."""
    found: dict[str, str | None] = {"critique": critique.__version__,
                                    "python": platform.python_version()}
    for name in _PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def provenance(settings: Any, seed: int, **extra: Any) -> dict[str, Any]:
    """The provenance record of a result: settings, seed, versions, git commit."""
    return {"settings": asdict(settings) if is_dataclass(settings) else settings,
            "seed": seed, "versions": versions(), "git_commit": _git_commit(), **extra}


def write_table(frame: pd.DataFrame, path: str | Path, prov: dict[str, Any],
                index: bool = True) -> Path:
    """Write ``frame`` as CSV at ``path`` and its provenance beside it, both atomically.

    Floats are written with 6 significant digits, so the same numbers give
    byte-identical files.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, frame.to_csv(index=index, float_format="%.6g", lineterminator="\n"))
    write_text(path.with_suffix(".provenance.json"),
                 json.dumps(prov, indent=2, default=str) + "\n")
    return path
