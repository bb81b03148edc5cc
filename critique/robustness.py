"""How much Tables 1 and 2 move with the draw: the findings over fresh collections and draws.

Table 1 (Section 6.1) rests on one critique collection per user, and Table 2
(Section 6.2) on one draw of each participant's sessions; a single cell, or even a
finding, can move with the draw. This module repeats both experiments on fresh
draws and reports how often each result holds.

Table 1 (:func:`table1_robustness`). Collection ``c`` gives every user of
``critique.profiles.TABLE1_USERS`` a fresh critique collection (``collect_task``)
and practises ``runs`` runs from each of its four cuts (``practice_task``), which
makes one Table 1: its 16 user rows plus the pure-RL rows. Pure RL uses no
critiques, so one set of ``rl_runs`` pure-RL runs per map is shared by every
collection's table; finding 1 (pure RL) therefore holds in every collection or in
none, and the pure-RL cells' intervals are over those runs. The five findings of
``critique.findings.table1_findings`` are checked on each collection's table
and reported as the share of collections in which each holds, with a 95% Wilson
score interval (``critique.stats.proportion_ci``); each cell as the mean over the
collections (a collection's cell being the mean of its runs) with a bootstrap 95%
CI over the collections (``critique.stats.group_means``). With ``runs = 1`` a
collection's cell is one run, noisier than the paper's mean of 5, so a finding
that compares cells holds less often than it would with more runs.

Table 2 (:func:`table2_robustness`). Draw ``d`` runs every participant of
``critique.profiles.PARTICIPANTS`` with both systems (``participant_task``) and
counts who reaches ``level`` (+50), per map and system and over both maps. Over
the draws: the mean fraction with a bootstrap CI, the difference combined minus
supervised paired by draw, and the share of draws in which supervised does
better (the paper's direction: 9/10 against 6/10) with a Wilson interval.

Seed keys (``critique.runner.SEED_STREAMS``): Table 1 robustness uses the first key
element ``p = stream("table1_robustness")`` (``(p, 0, user, c)`` collections, ``(p, 1,
map, r)`` pure RL, ``(p, 2, user, c, cut, r)`` practice), Table 2 robustness ``q =
stream("table2_robustness")`` (``(q, d, participant, system)``), so no task shares a
stream with Table 1, Table 2 or the studies.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field, replace

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from critique.checks import finite
from critique.experiments import (
    BATTLES,
    PERCENTS,
    ExperimentSettings,
    collect_task,
    cut_tasks,
    oracle_sizes,
    participant_task,
    practice_task,
    work_table,
)
from critique.fielddoc import documented
from critique.findings import paper_layout, table1_findings
from critique.profiles import PARTICIPANTS, TABLE1_USERS
from critique.runner import Task, run_tasks, stream
from critique.stats import group_means, paired_differences, proportion_ci

__all__ = ["MAX_REPEATS", "TABLE1_KEY", "TABLE2_KEY", "RobustnessSettings", "check_counts",
           "level_comparison", "plot_finding_shares", "plot_level_fractions",
           "table1_robustness", "table2_robustness"]

TABLE1_KEY = stream("table1_robustness")
"""First element of every Table 1 robustness task's seed key."""
TABLE2_KEY = stream("table2_robustness")
"""First element of every Table 2 robustness task's seed key."""
MAX_REPEATS = 1000
"""The most collections, draws or runs a study may ask for."""
SYSTEMS = ("supervised", "combined")
MAPS = ("map1", "map2", "both maps")


def check_counts(settings: object, fields: tuple[tuple[str, int], ...]) -> None:
    """Check that each ``(name, low)`` of ``fields`` is an integer field of ``settings`` in
    ``[low, MAX_REPEATS]``.

    Raises:
        ValueError: naming the class, the field and the range.
    """
    for name, low in fields:
        value = getattr(settings, name)
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) \
                or not low <= int(value) <= MAX_REPEATS:
            raise ValueError(f"{type(settings).__name__}.{name} must be an integer in "
                             f"[{low}, {MAX_REPEATS}]; got {value!r}")


@documented
@dataclass(frozen=True)
class RobustnessSettings:
    """Settings of the robustness studies of Tables 1 and 2."""

    collections: int = 10
    """Table 1: fresh critique collections per user (each makes one Table 1)."""
    runs: int = 1
    """Table 1: practice runs per cut of each collection (Table 1 itself: 5)."""
    rl_runs: int = 5
    """Table 1: pure-RL runs per map, shared by every collection's table."""
    draws: int = 10
    """Table 2: fresh draws of every participant's two sessions."""
    level: float = 50.0
    """Table 2: the performance level compared."""
    experiment: ExperimentSettings = field(default_factory=ExperimentSettings)
    """The settings of each task (stages, battles, fits, session minutes)."""

    def __post_init__(self) -> None:
        check_counts(self, (("collections", 2), ("draws", 2), ("runs", 1), ("rl_runs", 1)))
        if not isinstance(self.experiment, ExperimentSettings):
            raise TypeError(f"RobustnessSettings.experiment must be an ExperimentSettings; "
                            f"got {type(self.experiment).__name__}")
        finite("RobustnessSettings.level", self.level)

    @classmethod
    def quick(cls) -> RobustnessSettings:
        """Smoke settings: 2 collections, 2 draws, 1 pure-RL run, and
        ``ExperimentSettings.quick()`` with 4 practice stages (|T| up to 40) instead of 10."""
        return cls(collections=2, draws=2, rl_runs=1,
                   experiment=replace(ExperimentSettings.quick(), stages=4))


def table1_robustness(settings: RobustnessSettings, seed: int = 0, executor=None,
                      cache_dir=None, progress: bool = True) -> dict[str, pd.DataFrame]:
    """Table 1's five findings and cells over ``settings.collections`` fresh collections.

    Args:
        settings: the study's settings.
        seed: the study's seed.
        executor, cache_dir, progress: as in :func:`critique.runner.run_tasks`.

    Returns:
        ``{"findings", "per_collection", "cells", "runs", "collection", "work",
        "oracle_sizes"}``: per finding
        the collections in which it holds (``holds``), their ``share`` and its Wilson
        95% interval (``ci_low``, ``ci_high``, ``ci_method``); the findings of each
        collection (``table1_findings``' rows with a ``collection`` column); the cells
        (``map, user, percent, episodes``) as the mean over collections with a
        bootstrap CI (pure RL: over its shared runs); every run's rows (its values,
        lambdas, fits and the battles it had played up to each ``|T|``, as in Table 1's
        ``runs``); the labels of each cut of each collection; the tasks, fits and
        battles of each phase (``critique.experiments.work_table``: ``collect``, ``rl``,
        ``practice``); the sizes of ``O(s)`` on each collection's critiqued states
        (``critique.experiments.oracle_sizes``, with a ``collection`` column).
    """
    s, exp = settings, settings.experiment
    users = list(TABLE1_USERS)
    maps = sorted({TABLE1_USERS[u].map for u in users})
    collect = [Task(collect_task, (u, exp), (TABLE1_KEY, 0, i, c), seed)
               for i, u in enumerate(users) for c in range(s.collections)]
    rl = [Task(practice_task, (m, None, exp.stages, exp), (TABLE1_KEY, 1, mi, r), seed)
          for mi, m in enumerate(maps) for r in range(s.rl_runs)]
    collected = run_tasks(collect, executor, cache_dir, "table1 robustness collect", progress)
    practice, labels = [], []
    for t, c in zip(collect, collected, strict=True):
        i, col = t.key[2], t.key[3]
        tasks, cuts = cut_tasks(users[i], c["critiques"], exp, (TABLE1_KEY, 2, i, col), seed,
                                s.runs)
        practice += tasks
        labels += [{"collection": col, **cut} for cut in cuts]
    done = run_tasks(rl + practice, executor, cache_dir, "table1 robustness practice", progress)
    frames = []
    for t, frame in zip(rl + practice, done, strict=True):
        if t.key[1] == 1:
            frames.append(frame.assign(map=t.args[0], user="RL", percent=0, collection=-1,
                                       run=t.key[-1]))
        else:
            frames.append(frame.assign(map=t.args[0], user=users[t.key[2]],
                                       percent=PERCENTS[t.key[4]], collection=t.key[3],
                                       run=t.key[-1]))
    runs = pd.concat(frames, ignore_index=True)[
        ["map", "user", "percent", "collection", "run", "episodes", "lambda", "fits",
         *BATTLES[1:], "value"]]
    keys = ["map", "user", "percent", "episodes"]
    rl_cells = runs[runs.user == "RL"].groupby(keys, as_index=False)["value"].mean()
    per_collection = (runs[runs.user != "RL"]
                      .groupby([*keys, "collection"], as_index=False)["value"].mean())
    checks = []
    for col, cells in per_collection.groupby("collection", sort=True):
        table = paper_layout(pd.concat([rl_cells, cells.drop(columns="collection")]), "value")
        checks.append(table1_findings(table).assign(collection=col))
    per = pd.concat(checks, ignore_index=True)[["collection", "finding", "holds", "evidence"]]
    findings = []
    for finding, g in per.groupby("finding", sort=False):
        ci = proportion_ci(int(g["holds"].sum()), len(g))
        findings.append({"finding": finding, "holds": int(g["holds"].sum()),
                         "collections": len(g), "share": float(g["holds"].mean()),
                         "ci_low": ci.low, "ci_high": ci.high, "ci_method": ci.method})
    cells = pd.concat([group_means(runs[runs.user == "RL"], keys, "value", seed),
                       group_means(per_collection, keys, "value", seed)], ignore_index=True)
    return {"findings": pd.DataFrame(findings), "per_collection": per, "cells": cells,
            "runs": runs, "collection": pd.DataFrame(labels),
            "work": work_table(collected, done[: len(rl)], done[len(rl):]),
            "oracle_sizes": oracle_sizes([users[t.key[2]] for t in collect], collected).assign(
                collection=[t.key[3] for t in collect])}


def table2_robustness(settings: RobustnessSettings, seed: int = 0, executor=None,
                      cache_dir=None, progress: bool = True) -> dict[str, pd.DataFrame]:
    """Table 2's comparison at ``settings.level`` over ``settings.draws`` fresh draws.

    Args:
        settings: the study's settings (``experiment.captive`` as in Table 2).
        seed: the study's seed.
        executor, cache_dir, progress: as in :func:`critique.runner.run_tasks`.

    Returns:
        ``{"levels", "comparison", "per_draw", "participants"}``: per map (``map1``,
        ``map2``, ``both maps``) and system the mean fraction of participants reaching
        the level over the draws, with a bootstrap CI; per map the difference
        combined minus supervised (paired by draw, bootstrap CI), the draws in which
        supervised does better, worse or the same, and the share in which it does
        better with a Wilson 95% interval; each draw's fractions; every session's row
        (``participant_task``'s, with a ``draw`` column).
    """
    s = settings
    names = list(PARTICIPANTS)
    tasks = [Task(participant_task, (u, system, s.experiment), (TABLE2_KEY, d, i, j), seed)
             for d in range(s.draws) for i, u in enumerate(names)
             for j, system in enumerate(SYSTEMS)]
    done = run_tasks(tasks, executor, cache_dir, "table2 robustness", progress)
    sessions = pd.DataFrame([{**row, "draw": t.key[1]} for t, row in zip(tasks, done, strict=True)])
    out = level_comparison(sessions, s.level, seed)
    comparison = out["comparison"].drop(columns="system").rename(columns={
        "minus_baseline": "combined_minus_supervised", "baseline_better": "supervised_better",
        "system_better": "combined_better", "share_baseline_better": "share_supervised_better"})
    return {"levels": out["levels"], "comparison": comparison, "per_draw": out["per_draw"],
            "participants": sessions}


def level_comparison(sessions: pd.DataFrame, level: float, seed: int = 0, *,
                     by: tuple[str, ...] = (), systems: tuple[str, ...] = SYSTEMS,
                     baseline: str = "supervised") -> dict[str, pd.DataFrame]:
    """Table 2's comparison at ``level`` over draws: who reaches it, per map and system.

    Args:
        sessions: one row per session with ``draw``, ``map``, ``system`` (one of
            ``systems``), ``best_value`` and the ``by`` columns.
        level: the performance level.
        seed: seeds the bootstrap intervals.
        by: columns that split the study (each value of them is compared on its own).
        systems: the systems compared (sessions of other systems are left out).
        baseline: the system every other one is compared with.

    Returns:
        ``{"per_draw", "levels", "comparison"}``: per ``by``, draw, map (``map1``,
        ``map2``, ``both maps``) and system the participants reaching the level and
        their fraction; per ``by``, map and system the mean fraction over the draws
        with a bootstrap 95% CI; per ``by``, map and system other than ``baseline``
        the difference system minus baseline paired by draw (``minus_baseline``, with
        a bootstrap CI), the draws in which the baseline does better
        (``baseline_better``), worse (``system_better``) or the same (``ties``), and
        the share in which it does better with a Wilson 95% interval.

    Raises:
        ValueError: naming the group, if a system has no session on a map in a group;
            naming ``systems``, if they do not hold ``baseline`` and another system.
    """
    if baseline not in systems or len(set(systems)) < 2:
        raise ValueError(f"level_comparison: systems must hold the baseline {baseline!r} and "
                         f"at least one other system; got {systems!r}")
    keys = [*by]
    rows = []
    for group, g in sessions.groupby([*keys, "draw"], sort=True):
        head = dict(zip([*keys, "draw"], group, strict=True))
        for map in MAPS:
            for system in systems:
                sel = g[(g["system"] == system) & ((g["map"] == map) | (map == "both maps"))]
                if not len(sel):
                    raise ValueError(f"level_comparison: no session of system {system!r} on "
                                     f"{map} in {head}")
                reached = int((sel["best_value"] >= level).sum())
                rows.append({**head, "map": map, "system": system, "reached": reached,
                             "participants": len(sel), "fraction": reached / len(sel)})
    per_draw = pd.DataFrame(rows)
    levels = group_means(per_draw, [*keys, "map", "system"], "fraction", seed).assign(level=level)
    diffs = paired_differences(per_draw, [*keys, "map", "draw"], "system", "fraction", baseline)
    comparison = group_means(diffs, [*keys, "map", "system"], "fraction", seed).rename(
        columns={"mean": "minus_baseline"})
    wide = per_draw.pivot(index=[*keys, "map", "draw"], columns="system", values="fraction")
    counts = []
    for group, g in wide.groupby(level=[*keys, "map"] if keys else "map", sort=True):
        group = group if isinstance(group, tuple) else (group,)
        for system in systems:
            if system == baseline:
                continue
            better = int((g[baseline] > g[system]).sum())
            ci = proportion_ci(better, len(g))
            counts.append({**dict(zip([*keys, "map"], group, strict=True)), "system": system,
                           "baseline_better": better,
                           "system_better": int((g[system] > g[baseline]).sum()),
                           "ties": int((g[system] == g[baseline]).sum()),
                           "share_baseline_better": better / len(g),
                           "share_low": ci.low, "share_high": ci.high,
                           "share_method": ci.method})
    comparison = comparison.merge(pd.DataFrame(counts), on=[*keys, "map", "system"]
                                  ).assign(level=level)
    return {"per_draw": per_draw, "levels": levels, "comparison": comparison}


def plot_finding_shares(findings: pd.DataFrame, ax: plt.Axes | None = None) -> plt.Axes:
    """The share of collections in which each finding holds, with its 95% interval.

    Args:
        findings: ``table1_robustness(...)["findings"]``.
        ax: where to draw.
    """
    ax = ax or plt.subplots(figsize=(7, 3))[1]
    y = np.arange(len(findings))[::-1]
    share = findings["share"].to_numpy()
    err = np.vstack([share - findings["ci_low"].to_numpy(), findings["ci_high"].to_numpy() - share])
    ax.barh(y, share, xerr=err, color="tab:blue", alpha=0.7, capsize=3)
    ax.set_yticks(y, [f"{i + 1}. {f}" for i, f in enumerate(findings["finding"])], fontsize=8)
    n = int(findings["collections"].max()) if len(findings) else 0
    ax.set(xlim=(0, 1.02), xlabel=f"share of {n} collections in which the finding holds "
           "(95% Wilson interval)")
    return ax


def plot_level_fractions(levels: pd.DataFrame, ax: plt.Axes | None = None) -> plt.Axes:
    """Per map, the mean fraction of participants reaching the level with each system
    over the draws, with its 95% interval.

    Args:
        levels: ``table2_robustness(...)["levels"]``.
        ax: where to draw.
    """
    ax = ax or plt.subplots(figsize=(6, 3))[1]
    x = np.arange(len(MAPS))
    for j, system in enumerate(SYSTEMS):
        g = levels[levels["system"] == system].set_index("map").reindex(list(MAPS))
        mean = g["mean"].to_numpy()
        err = np.vstack([mean - g["ci_low"].to_numpy(), g["ci_high"].to_numpy() - mean])
        ax.bar(x + (j - 0.5) * 0.38, mean, width=0.38, yerr=err, capsize=3, label=system,
               color=("tab:orange", "tab:blue")[j], alpha=0.8)
    level = float(levels["level"].iloc[0]) if len(levels) else float("nan")
    ax.set_xticks(x, list(MAPS))
    ax.set(ylim=(0, 1.05), ylabel=f"fraction reaching {level:+.0f}\n(mean over draws, 95% CI)")
    ax.legend(frameon=False, fontsize=8)
    return ax
