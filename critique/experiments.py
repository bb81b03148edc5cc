"""The paper's experiments with simulated users: Table 1 (Section 6.1) and Table 2 (6.2).

Table 1. Each of the four users (``critique.profiles.TABLE1_USERS``) teaches the
combined system on its map until it has given its label total; its critique data
is cut, in order, at 25, 50, 75 and 100% of its labels (whole states; a state is
kept when the labels up to and including it fit the share). From each cut, a
fresh combined system (``theta = 0``) practises ``stages`` x ``practice_episodes``
= 100 episodes with no new critiques. Its ``|T| = 0`` point is pure supervised: the
fit of Table 2's supervised system (lambda = 0, one candidate,
``TeachingSession.select(system="supervised")``); the practice stages then validate
every lambda. A cell is the value of the best policy found
up to ``|T|`` episodes (best by the validation of Algorithm 1), averaged over
``runs`` runs. The value is measured on ``n_test`` fresh battles, not the
validation battles that chose it, so the maximum over stages is not biased
upwards by validation noise. The top row is pure RL; pure RL is also run for
``rl_long_stages`` x ``practice_episodes`` = 500 episodes.

Table 2. Each participant (``critique.profiles.PARTICIPANTS``) teaches the
supervised system for 30 minutes on its map and the combined system for 60
minutes on the other, on a modelled clock: watching a battle costs the profile's
``seconds_per_watch``, each label ``seconds_per_label``, a supervised update
``UPDATE_SECONDS`` and a practice stage ``PRACTICE_SECONDS`` during which a
*captive* user waits (the paper: 3-7 minutes). No stage starts, and nothing is
fitted, past the session's time (``SessionClock``): a critique stage starts only if
its battle can be watched before the limit; one whose labels would end past the
limit is cut off at the limit and its labels are not fitted; a practice stage (or a
supervised update) that would end past the limit does not start, so the labels of
the critique stage before it are not fitted either. The participant rows count the
fitted labels (``labels``) and the unfitted ones (``labels_unfitted``). A user who
is not captive leaves during practice: practice costs them nothing, and they give
the combined system the same 30 minutes as the supervised one. A cell of the table
is the fraction of participants whose best policy (measured on ``n_test`` fresh
battles) reaches the performance level.

Every task's randomness comes from ``SeedSequence(seed, spawn_key=key)``
(``critique.runner``), so the tables do not depend on the executor; the first key
element is the experiment's prefix in ``critique.runner.SEED_STREAMS``.

Every table reports the battles it played, counted where they are simulated:
``critique_battles`` (recorded for a critic), ``practice_battles``,
``validation_battles`` (``n_eval`` per candidate and stage) and ``test_battles``
(``n_test`` per measurement of a new best policy). The choices the paper leaves
open are listed in ``docs/protocol.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from critique.clock import PRACTICE_SECONDS, UPDATE_SECONDS, SessionClock
from critique.data import CritiqueSet
from critique.expert import critique_set_sizes
from critique.findings import paper_layout, table1_findings
from critique.oracles import ExpertOracle
from critique.profiles import PARTICIPANTS, TABLE1_USERS, get_profile
from critique.runner import Task, run_tasks, stream
from critique.stats import group_means
from critique.tasks import (  # the tasks and their settings (re-exported: the public API)
    BATTLES,
    ExperimentSettings,
    collect_task,
    participant_task,
    practice_task,
)

__all__ = ["BATTLES", "LEVELS", "PERCENTS", "PRACTICE_SECONDS", "UPDATE_SECONDS",
           "ExperimentSettings", "SessionClock", "critique_segments", "cut_tasks", "oracle_sizes",
           "paper_layout", "table1", "table1_findings", "table2", "work_table"]

PERCENTS = (25, 50, 75, 100)
LEVELS = (-50, 0, 50, 80, 100)
def critique_segments(critiques: CritiqueSet, percents=PERCENTS) -> list[CritiqueSet]:
    """The ordered cuts of ``critiques`` at ``percents`` of its labels (whole states)."""
    cum = np.cumsum((critiques.plus | critiques.minus).sum(axis=1))
    total = critiques.n_labels
    return [critiques.prefix(int(np.searchsorted(cum, total * p / 100, side="right")))
            for p in percents]


def cut_tasks(user: str, critiques: CritiqueSet, settings: ExperimentSettings,
              key: tuple[int, ...], seed: int, runs: int | None = None
              ) -> tuple[list[Task], list[dict[str, Any]]]:
    """Table 1's practice runs from each cut (``critique_segments``) of one user's critiques.

    Returns:
        The ``practice_task`` tasks on the user's map, ``runs`` per cut (by default
        ``settings.runs``; run ``r`` of cut ``k`` has the seed key ``(*key, k, r)``),
        and one row per cut: ``user``, ``percent``, ``states`` and ``labels``.
    """
    tasks, cuts = [], []
    for k, seg in enumerate(critique_segments(critiques)):
        cuts.append({"user": user, "percent": PERCENTS[k], "states": len(seg),
                     "labels": seg.n_labels})
        tasks += [Task(practice_task, (TABLE1_USERS[user].map, seg, settings.stages, settings),
                       (*key, k, r), seed) for r in range(settings.runs if runs is None else runs)]
    return tasks, cuts


# ---- the tables --------------------------------------------------------------------

def table1(settings: ExperimentSettings, seed: int = 0, executor=None, cache_dir=None,
           progress: bool = True) -> dict[str, pd.DataFrame]:
    """Table 1 with simulated users.

    Returns:
        ``{"table", "runs", "cells", "rl_long", "collection", "work"}``: the table in
        the paper's layout (rows ``(map, user, percent)``, columns ``|T|``), the long
        per-run results (with the battles each run had played up to each ``|T|``:
        ``practice_battles``, ``validation_battles``, ``test_battles``), the cells with
        bootstrap 95% CIs, the long pure-RL curve, the labels of each cut of the
        collected critiques, the tasks, fits and battles (``BATTLES``) of each
        phase, and the sizes of the users' ``O(s)`` on the critiqued states
        (:func:`oracle_sizes`).
    """
    users = list(TABLE1_USERS)
    maps = sorted({TABLE1_USERS[u].map for u in users})
    collect = [Task(collect_task, (u, settings), (stream("table1 collect"), i), seed)
               for i, u in enumerate(users)]
    rl = [Task(practice_task, (m, None, settings.stages, settings),
               (stream("table1 rl"), mi, r), seed)
          for mi, m in enumerate(maps) for r in range(settings.runs)]
    rl_long = [Task(practice_task, (m, None, settings.rl_long_stages, settings),
                    (stream("table1 rl_long"), mi, r), seed)
               for mi, m in enumerate(maps) for r in range(settings.runs)]
    # the practice runs need the collected critiques; everything else runs beside them
    collected = run_tasks(collect, executor, cache_dir, "table1 collect", progress)
    practice: list[Task] = []
    labels: list[dict[str, Any]] = []
    for i, (u, c) in enumerate(zip(users, collected, strict=True)):
        tasks, cuts = cut_tasks(u, c["critiques"], settings, (stream("table1 practice"), i), seed)
        practice, labels = practice + tasks, labels + cuts
    done = run_tasks(rl_long + rl + practice, executor, cache_dir, "table1 practice", progress)
    long_frames, second = done[: len(rl_long)], done[len(rl_long):]
    long_rows = []
    for t, frame in zip(rl + practice, second, strict=True):
        map, crit = t.args[0], t.args[1]
        user = "RL" if crit is None else users[t.key[1]]
        pct = 0 if crit is None else PERCENTS[t.key[2]]
        long_rows.append(frame.assign(map=map, user=user, percent=pct, run=t.key[-1]))
    runs = pd.concat(long_rows, ignore_index=True)[
        ["map", "user", "percent", "run", "episodes", "lambda", "fits", *BATTLES[1:], "value"]]
    cells = group_means(runs, ["map", "user", "percent", "episodes"], "value", seed)
    table = paper_layout(cells, "mean")
    long = pd.concat([f.assign(map=t.args[0], run=t.key[-1])
                      for t, f in zip(rl_long, long_frames, strict=True)])
    rl_long_cells = group_means(long, ["map", "episodes"], "value", seed)
    work = work_table(collected, second[: len(rl)], second[len(rl):], long_frames)
    return {"table": table, "runs": runs, "cells": cells, "rl_long": rl_long_cells,
            "collection": pd.DataFrame(labels), "work": work,
            "oracle_sizes": oracle_sizes(users, collected)}


def oracle_sizes(users: list[str], collected: list[dict[str, Any]]) -> pd.DataFrame:
    """``|O(s)|`` over the states each collection critiqued, with its user's oracle
    (``critique.expert.critique_set_sizes``): one row per collection, with ``user`` and
    ``map`` (users whose oracle is not an ``ExpertOracle`` are left out)."""
    rows = []
    for u, c in zip(users, collected, strict=True):
        p = get_profile(u)
        if isinstance(p.user.oracle, ExpertOracle):
            rows.append({"user": u, "map": p.map,
                         **critique_set_sizes(p.user.oracle, c["critiques"])})
    return pd.DataFrame(rows)


def work_table(collected: list[dict[str, Any]], rl: list[pd.DataFrame],
               practice: list[pd.DataFrame],
               rl_long: list[pd.DataFrame] | None = None) -> pd.DataFrame:
    """The ``work`` table of a Table 1: one row per phase (``collect``, ``rl``, then
    ``rl_long`` if given, ``practice``) with its tasks, fits and battles (``BATTLES``).

    Args:
        collected: the ``collect_task`` results.
        rl, practice, rl_long: the ``practice_task`` frames of each phase (whose battle
            counters are cumulative, so each frame's last row holds its total).
    """
    ends = [c["history"].iloc[-1] for c in collected]  # the counters are cumulative
    rows = [{"phase": "collect", "tasks": len(collected),
             "fits": int(sum(c["history"]["fits"].sum() for c in collected)),
             **{b: int(sum(e.get(b, 0) for e in ends)) for b in BATTLES}},
            _work("rl", rl)]
    if rl_long is not None:
        rows.append(_work("rl_long", rl_long))
    return pd.DataFrame([*rows, _work("practice", practice)])


def _work(phase: str, frames: list[pd.DataFrame]) -> dict[str, Any]:
    """A row of :func:`work_table` from ``practice_task`` frames."""
    return {"phase": phase, "tasks": len(frames), "fits": int(sum(f["fits"].sum() for f in frames)),
            "critique_battles": 0,
            **{b: int(sum(f[b].iloc[-1] for f in frames)) for b in BATTLES[1:]}}


def table2(settings: ExperimentSettings, seed: int = 0, executor=None, cache_dir=None,
           progress: bool = True) -> dict[str, pd.DataFrame]:
    """Table 2 with simulated participants.

    Returns:
        ``{"table": ..., "participants": ...}``: the fractions ``k/n`` of participants
        reaching each level per map and system (the paper's layout), and one row per
        participant and system (``participant_task``: fitted and unfitted labels,
        minutes used, battles played).
    """
    names = list(PARTICIPANTS)
    tasks = [Task(participant_task, (u, s, settings), (stream("table2"), i, j), seed)
             for i, u in enumerate(names) for j, s in enumerate(("supervised", "combined"))]
    per = pd.DataFrame(run_tasks(tasks, executor, cache_dir, "table2", progress))
    columns = {}
    for map in ("map1", "map2", "both maps"):
        for system in ("supervised", "combined"):
            sel = per[(per["system"] == system) & ((per["map"] == map) | (map == "both maps"))]
            columns[(map, system.capitalize())] = [
                f"{int((sel['best_value'] >= level).sum())}/{len(sel)}" for level in LEVELS]
    table = pd.DataFrame(columns, index=pd.Index(LEVELS, name="performance level"))
    return {"table": table, "participants": per}
