"""Table 1 with each option of the practice stages (notebook 07, section 4).

:func:`table1_options` runs Table 1 (``critique.experiments.table1``) once with the
paper's system and once with every option that changes its practice stages (the
stable selection, every other practice utility), from the same collected critiques
and seed keys, so that each option's cell is paired with the paper's. It is the
fourth study of ``critique.conjectures`` (which re-exports it) and takes that
module's ``ConjectureSettings``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import pandas as pd

from critique.experiments import PERCENTS, collect_task, cut_tasks, practice_task
from critique.findings import paper_layout, table1_findings
from critique.profiles import TABLE1_USERS
from critique.runner import Task, run_tasks, stream
from critique.stats import group_means, paired_differences

if TYPE_CHECKING:
    from critique.conjectures import ConjectureSettings

__all__ = ["table1_options"]


def table1_options(settings: ConjectureSettings, seed: int = 0, executor=None, cache_dir=None,
                   progress: bool = True) -> dict[str, pd.DataFrame]:
    """Table 1 (``critique.experiments.table1``) with each option of the practice stages.

    The options, by name: ``"paper"`` (the paper's system), ``"selection=stable"``, and
    ``"utility=<name>"`` (the paper's selection) for every other utility of
    ``settings.utilities``. Each user of ``settings.table1_users`` collects its
    critiques once, with the paper's system, and every option practises from the
    same cuts with the same seed keys as ``table1`` (its streams ``table1 collect``,
    ``table1 rl`` and ``table1 practice``, on purpose): so the ``"paper"`` rows are
    Table 1's runs when the settings are its, and each option's run is paired with
    the paper's run of the same cell and index. The options change only the practice
    stages, so every option's ``|T| = 0`` point (pure supervised) is the paper's and
    its difference is 0.

    Args:
        settings: the study's settings (``experiment``: Table 1's).
        seed: the study's seed (Table 1's, for the paper's runs).
        executor, cache_dir, progress: as in :func:`critique.runner.run_tasks`.

    Returns:
        ``{"table", "findings", "comparison", "cells", "runs", "collection"}``: per
        option, the table in the paper's layout (index ``option, map, user, percent``)
        and ``table1_findings`` on it (judged on ``table1_users`` only); per option
        other than ``"paper"``, map (and ``both maps``) and ``|T|``, the mean over the
        users' cells of the option's cell minus the paper's (``paired_differences``),
        with a bootstrap CI over those cells (``ci_low``, ``ci_high``, ``ci_method``;
        ``n`` cells), and the cells in which the option is higher (``better``) and
        lower (``worse``); the cells with bootstrap CIs over the runs; every run's rows
        (``practice_task``'s with ``option``, ``map``, ``user``, ``percent``, ``run``);
        the labels of each cut. The four cuts of a user are prefixes of one
        collection, so the comparison's interval is conditional on the collections:
        it says how the options differ on these critiques, not over users.
    """
    exp, names = settings.experiment, list(TABLE1_USERS)
    maps = sorted({p.map for p in TABLE1_USERS.values()})
    users = list(settings.table1_users)
    collect = [Task(collect_task, (u, exp), (stream("table1 collect"), names.index(u)), seed)
               for u in users]
    collected = run_tasks(collect, executor, cache_dir, "table1 options collect", progress)
    options = [("paper", exp), ("selection=stable", replace(exp, selection="stable"))] + [
        (f"utility={u}", replace(exp, utility=u)) for u in settings.utilities if u != "paper"]
    tasks, labels, meta = [], [], []
    for name, e in options:
        for m in sorted({TABLE1_USERS[u].map for u in users}):
            rl = [Task(practice_task, (m, None, e.stages, e),
                       (stream("table1 rl"), maps.index(m), r), seed) for r in range(e.runs)]
            tasks += rl
            meta += [(name, "RL", 0, r) for r in range(e.runs)]
        for u, c in zip(users, collected, strict=True):
            cut, cuts = cut_tasks(u, c["critiques"], e, (stream("table1 practice"),
                                                         names.index(u)), seed)
            tasks += cut
            meta += [(name, u, PERCENTS[t.key[2]], t.key[3]) for t in cut]
            labels += cuts if name == "paper" else []
    done = run_tasks(tasks, executor, cache_dir, "table1 options practice", progress)
    runs = pd.concat([pd.DataFrame({"option": o, "map": t.args[0], "user": u, "percent": pct,
                                    "run": r}, index=f.index).join(f)
                      for t, f, (o, u, pct, r) in zip(tasks, done, meta, strict=True)],
                     ignore_index=True)
    keys = ["map", "user", "percent", "episodes"]
    cells = group_means(runs, ["option", *keys], "value", seed)
    order = [o for o, _ in options]
    table = pd.concat({o: paper_layout(cells[cells["option"] == o], "mean") for o in order},
                      names=["option"])
    findings = pd.concat([table1_findings(table.xs(o)).assign(option=o) for o in order],
                         ignore_index=True)[["option", "finding", "holds", "evidence"]]
    crit = cells[cells["user"] != "RL"]
    diffs = paired_differences(crit, keys, "option", "mean", "paper")
    diffs = pd.concat([diffs, diffs.assign(map="both maps")], ignore_index=True)
    comparison = group_means(diffs, ["option", "map", "episodes"], "mean", seed).merge(
        diffs.assign(better=diffs["mean"] > 0, worse=diffs["mean"] < 0).groupby(
            ["option", "map", "episodes"], as_index=False)[["better", "worse"]].sum(),
        on=["option", "map", "episodes"])
    return {"table": table, "findings": findings, "comparison": comparison, "cells": cells,
            "runs": runs, "collection": pd.DataFrame(labels)}
