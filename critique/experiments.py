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

import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from critique.battle import evaluate_policies
from critique.clock import PRACTICE_SECONDS, UPDATE_SECONDS, SessionClock
from critique.data import CritiqueSet
from critique.expert import critique_set_sizes
from critique.fielddoc import documented
from critique.findings import paper_layout, table1_findings
from critique.importance import check_utility
from critique.objectives import effective_sample_size
from critique.oracles import ExpertOracle
from critique.profiles import PARTICIPANTS, TABLE1_USERS, get_profile
from critique.reacting import ReactingUser, reacting
from critique.runner import Task, run_tasks, stream
from critique.stats import group_means
from critique.teach import LAMBDA_GRID, SELECTIONS, TeachingSession, TeachSettings

__all__ = ["BATTLES", "LEVELS", "PERCENTS", "PRACTICE_SECONDS", "UPDATE_SECONDS",
           "ExperimentSettings", "SessionClock", "critique_segments", "cut_tasks", "oracle_sizes",
           "paper_layout", "table1", "table1_findings", "table2", "work_table"]

PERCENTS = (25, 50, 75, 100)
LEVELS = (-50, 0, 50, 80, 100)
BATTLES = ("critique_battles", "practice_battles", "validation_battles", "test_battles")
"""The battle counters every table reports."""


@documented
@dataclass(frozen=True)
class ExperimentSettings:
    """Settings of the Table 1 and Table 2 experiments."""

    runs: int = 5
    """Table 1: runs averaged per cell (the paper: 5)."""
    stages: int = 10
    """Table 1: practice stages after the critique data is fixed (10 x 10 = 100 episodes)."""
    practice_episodes: int = 10
    """Episodes per practice stage (the paper: 10)."""
    rl_long_stages: int = 50
    """Table 1: stages of the long pure-RL reference (50 x 10 = 500 episodes)."""
    collect_max_stages: int = 60
    """Table 1: most stages a user may take to give its label total."""
    lambdas: tuple[float, ...] = LAMBDA_GRID
    """The lambdas validated by the combined system."""
    n_eval: int = 20
    """Validation battles per candidate policy (line 9 of Algorithm 1)."""
    n_test: int = 100
    """Fresh battles that measure the best policy of a cell."""
    fit_max_iter: int = 100
    """Iteration limit of each fit."""
    l2: float = 1e-3
    """L2 regularisation of each fit."""
    supervised_minutes: float = 30.0
    """Table 2: the supervised session's length."""
    combined_minutes: float = 60.0
    """Table 2: the combined session's length (for a captive user)."""
    captive: bool = True
    """Table 2: the user waits through practice stages (as in the paper's study)."""
    selection: str = "best"
    """``TeachSettings.selection`` of every session (the paper: ``"best"``)."""
    utility: str = "paper"
    """``TeachSettings.utility`` of every session (the paper: ``"paper"``)."""

    def __post_init__(self) -> None:
        for name in ("runs", "stages", "practice_episodes", "rl_long_stages",
                     "collect_max_stages", "n_eval", "n_test", "fit_max_iter"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                raise ValueError(f"ExperimentSettings.{name} must be an integer >= 1; "
                                 f"got {value!r}")
        for name in ("supervised_minutes", "combined_minutes"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ExperimentSettings.{name} must be > 0; "
                                 f"got {getattr(self, name)!r}")
        if not self.l2 >= 0:
            raise ValueError(f"ExperimentSettings.l2 must be >= 0; got {self.l2!r}")
        if self.selection not in SELECTIONS:
            raise ValueError(f"ExperimentSettings.selection must be one of {SELECTIONS}; got "
                             f"{self.selection!r}")
        check_utility(self.utility, "ExperimentSettings.utility")

    @classmethod
    def quick(cls) -> ExperimentSettings:
        """Small settings for smoke runs: 1 run, 3 lambdas (0, 0.5, 1), 4 validation and
        20 test battles, fits of at most 10 iterations, no long RL run beyond 100
        episodes, and Table 2 sessions of a third of the time. The tables keep
        their layout."""
        return cls(runs=1, rl_long_stages=10, lambdas=(0.0, 0.5, 1.0), n_eval=4, n_test=20,
                   fit_max_iter=10, supervised_minutes=10.0, combined_minutes=20.0)

    def teach(self, system: str, map: str) -> TeachSettings:
        """The Algorithm 1 settings of one session."""
        return TeachSettings(system=system, map=map, practice_episodes=self.practice_episodes,
                             lambdas=self.lambdas, n_eval=self.n_eval, l2=self.l2,
                             fit_max_iter=self.fit_max_iter, selection=self.selection,
                             utility=self.utility)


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


class _BestTracker:
    """Measures the best-so-far policy of a session on ``n_test`` fixed fresh battles
    (the current policy while nothing has been validated); counts ``test_battles``."""

    def __init__(self, session: TeachingSession, n_test: int, rng: np.random.Generator):
        self.session, self.seed, self.n_test = session, int(rng.integers(2**63)), n_test
        self.theta: np.ndarray | None = None
        self.value = float("nan")
        self.test_battles = 0

    def update(self) -> float:
        best = self.session.best_theta
        best = self.session.theta if best is None else best
        if self.theta is None or not np.array_equal(best, self.theta):
            self.theta = best.copy()
            self.test_battles += self.n_test
            self.value = float(evaluate_policies(best, self.session.settings.map, self.n_test,
                                                 self.seed)[0])
        return self.value

    def battles(self) -> dict[str, int]:
        """Every battle played so far: the session's and the test battles."""
        return {**self.session.battles(), "test_battles": self.test_battles}


# ---- tasks (module level, so that worker processes can run them) ----------------------

def collect_task(user: str, settings: ExperimentSettings, *, rng: np.random.Generator
                 ) -> dict[str, Any]:
    """Table 1: a user teaches the combined system until it has given its labels."""
    p = get_profile(user)
    budget = p.user.budget
    if budget is None:
        raise ValueError(f"user {user!r}: has no label budget (collect_task needs a Table 1 "
                         "user)")
    session = TeachingSession(settings.teach("combined", p.map), p.user, rng=rng)
    while session.critiques.n_labels < budget and len(session.history) < \
            settings.collect_max_stages:
        session.run_stage()
    return {"critiques": session.critiques, "history": session.frame()}


def practice_task(map: str, critiques: CritiqueSet | None, stages: int,
                  settings: ExperimentSettings, *, rng: np.random.Generator) -> pd.DataFrame:
    """Table 1: practice from fixed critiques (``None``: pure RL); one row per ``|T|``:
    ``episodes``, ``value`` (of the best policy so far), ``lambda``, ``fits``, the battle
    counters and ``ess``, Kong's effective sample size of the practice trajectories'
    weights under the stage's policy (``effective_sample_size`` with the session's
    ``utility``; nan at ``|T| = 0``)."""
    system = "rl" if critiques is None else "combined"
    teach = settings.teach(system, map)
    session = (TeachingSession(teach, None, rng=rng) if critiques is None
               else TeachingSession(teach, None, rng=rng, critiques=critiques))
    tracker = _BestTracker(session, settings.n_test, rng)
    if critiques is None:  # |T| = 0: the initial (uniform random) policy
        session.baseline()
        first = {"lambda": np.nan, "fits": 0}
    else:  # |T| = 0: pure supervised, Table 2's supervised fit (lambda = 0, one candidate)
        first = session.select(system="supervised")
    rows = [{"episodes": 0, "value": tracker.update(), "lambda": first["lambda"],
             "fits": first["fits"], **tracker.battles(), "ess": np.nan}]
    for _ in range(stages):
        row = session.run_stage()
        rows.append({"episodes": row["episodes"], "value": tracker.update(),
                     "lambda": row["lambda"], "fits": row["fits"], **tracker.battles(),
                     "ess": effective_sample_size(session.theta, session.trajectories,
                                                  utility=teach.utility)})
    return pd.DataFrame(rows)


def participant_task(user: str, system: str, settings: ExperimentSettings,
                     strength: float | None = None, *, rng: np.random.Generator
                     ) -> dict[str, Any]:
    """Table 2: one participant teaches one system on a modelled clock (``SessionClock``).

    A critique stage starts only if its battle can be watched by the limit; if its
    labels would end past the limit it is cut off there and its labels are not
    fitted. After it, the supervised update (``UPDATE_SECONDS``) or the practice
    stage (``PRACTICE_SECONDS`` for a captive user, nothing for one who leaves)
    starts only if it ends by the limit; if not, the session ends and the labels
    just given are not fitted.

    With ``strength`` the participant reacts to what it sees
    (``critique.reacting.reacting(profile.user, strength=strength)``, the other reaction
    parameters at their defaults); ``None`` (the default) is the paper's captive user
    who does not react.

    Returns:
        ``user``, ``system``, ``map``, ``labels`` (the labels fitted),
        ``labels_unfitted`` (given but never fitted), ``stages`` (fitted stages),
        ``episodes`` (practice episodes), ``minutes`` (used, at most
        ``minutes_limit``), the battle counters ``BATTLES`` and ``best_value``; with
        ``strength`` also ``strength``, ``contradicted`` (critique stages that
        contradicted the user's critiques), ``frustration`` (at the end) and
        ``reactions`` (``ReactingUser.log``, one dict per critique stage).

    Raises:
        ValueError: if the profile's ``seconds_per_watch`` is not > 0.
    """
    p = get_profile(user)
    if not p.seconds_per_watch > 0:
        raise ValueError(f"user {user!r}: seconds_per_watch must be > 0; got "
                         f"{p.seconds_per_watch!r}")
    map = p.map if system == "supervised" else p.other_map
    captive = settings.captive or system == "supervised"
    minutes = settings.supervised_minutes if system == "supervised" or not captive \
        else settings.combined_minutes
    update = UPDATE_SECONDS if system == "supervised" else PRACTICE_SECONDS if captive else 0.0
    critic = p.user if strength is None else reacting(p.user, strength=strength)
    session = TeachingSession(settings.teach(system, map), critic, rng=rng)
    tracker = _BestTracker(session, settings.n_test, rng)
    clock, fitted = SessionClock(60.0 * minutes), 0
    while clock.fits(p.seconds_per_watch):
        new = session.critique_stage()
        critique_seconds = p.seconds_per_watch + new.n_labels * p.seconds_per_label
        if not clock.fits(critique_seconds):
            clock.stop()  # cut off at the limit: these labels are not fitted
            break
        clock.spend(critique_seconds)
        if not clock.fits(update):
            break  # the practice stage / update would end past the limit: it does not start
        if system == "combined":
            session.practice_stage()
        clock.spend(update)
        session.select()
        fitted = session.critiques.n_labels
    best_value = tracker.update()
    row = {"user": user, "system": system, "map": map, "labels": fitted,
           "labels_unfitted": session.critiques.n_labels - fitted,
           "stages": len(session.history), "episodes": len(session.trajectories),
           "minutes": clock.used / 60.0, "minutes_limit": float(minutes),
           **tracker.battles(), "best_value": best_value}
    if isinstance(critic, ReactingUser):
        row.update(strength=float(critic.strength),
                   contradicted=int(sum(r["contradicted"] for r in critic.log)),
                   frustration=critic.frustration, reactions=list(critic.log))
    return row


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
