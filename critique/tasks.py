"""The experiments' units of work: the functions that ``critique.runner`` runs as tasks.

Each is a module-level function of explicit arguments and a keyword ``rng``, so that
a worker process can run it and the task cache can store its result:

* :func:`collect_task`: a Table 1 user teaches the combined system until it has
  given its labels (``critique.experiments.table1``);
* :func:`practice_task`: practice from fixed critiques, or pure RL (Table 1, the
  estimator study of ``critique.conjectures``);
* :func:`participant_task`: a Table 2 participant's session on a modelled clock
  (``critique.experiments.table2``, ``critique.robustness``, the reaction study);
* :func:`stability_task`: one combined-system session with its candidates
  (``critique.studies.stability_study``);
* :func:`step_weights_task`: pure RL with the per-step effective sample sizes
  (``critique.conjectures.step_weights_study``).

The module imports only the simulation and the learning code, none of the code that
summarises results (``critique.stats``, the tables' assembly, the reports and
figures): a task's cache key covers the package modules its function's module can
import (``critique.runner``), so a change to how results are summarised or shown
reuses the cached sessions, and a change to anything a session runs does not.
``ExperimentSettings`` lives here because the tasks take it. The modules that run the
tasks re-export them: ``critique.experiments`` the settings and the first three,
``critique.studies`` :func:`stability_task`, ``critique.conjectures`` the settings,
:func:`participant_task`, :func:`practice_task` and :func:`step_weights_task`.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from critique.battle import evaluate_policies
from critique.checks import finite, nonnegative
from critique.clock import PRACTICE_SECONDS, UPDATE_SECONDS, SessionClock
from critique.critics import SimulatedUser
from critique.data import CritiqueSet
from critique.fielddoc import documented
from critique.importance import check_utility
from critique.objectives import effective_sample_size, step_effective_sample_size
from critique.profiles import get_profile
from critique.reacting import ReactingUser, reacting
from critique.teach import LAMBDA_GRID, SELECTIONS, TeachingSession, TeachSettings

__all__ = ["BATTLES", "ExperimentSettings", "collect_task", "participant_task",
           "practice_task", "stability_task", "step_weights_task"]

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
            if not finite(f"ExperimentSettings.{name}", getattr(self, name)) > 0:
                raise ValueError(f"ExperimentSettings.{name} must be > 0; "
                                 f"got {getattr(self, name)!r}")
        nonnegative("ExperimentSettings.l2", self.l2)
        if not isinstance(self.captive, bool):
            raise TypeError(f"ExperimentSettings.captive must be True or False; got "
                            f"{self.captive!r}")
        if not (isinstance(self.lambdas, tuple) and self.lambdas):
            raise ValueError(f"ExperimentSettings.lambdas must be a non-empty tuple in [0, 1]; "
                             f"got {self.lambdas!r}")
        for lam in self.lambdas:
            finite("ExperimentSettings.lambdas", lam, 0.0, 1.0)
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



def stability_task(user: SimulatedUser, stages: int, settings: TeachSettings,
                   utilities: tuple[str, ...] = (), *, rng: np.random.Generator
                   ) -> dict[str, pd.DataFrame]:
    """One combined-system session of ``user``, ``stages`` loops of Algorithm 1.

    Args:
        user: the critic.
        stages: loops of Algorithm 1.
        settings: the session's settings.
        utilities: estimators (``critique.importance.UTILITIES``) whose effective sample
            size of the practice trajectories under each stage's policy is added to the
            history as ``ess[<utility>]`` (none by default).
        rng: the session's random generator.

    Returns:
        ``{"history": TeachingSession.frame() (plus the ESS columns) without its
        ``wall_time_s`` (a clock: the study's tables are the same on every run),
        "candidates": TeachingSession.candidates_frame()}``.
    """
    for u in utilities:
        check_utility(u, "utilities")
    session = TeachingSession(settings, user, rng=rng)
    ess: dict[str, list[float]] = {u: [] for u in utilities}
    for _ in range(stages):
        session.run_stage()
        for u in utilities:
            ess[u].append(effective_sample_size(session.theta, session.trajectories, utility=u))
    history = session.frame().drop(columns="wall_time_s")
    for u in utilities:
        history[f"ess[{u}]"] = ess[u]
    return {"history": history, "candidates": session.candidates_frame()}


def step_weights_task(map: str, stages: int, settings: ExperimentSettings, *,
                      rng: np.random.Generator) -> pd.DataFrame:
    """Pure RL on ``map`` for ``stages`` stages; after each stage,
    ``step_effective_sample_size`` of all the practice so far at the stage's ``theta``:
    one row per stage and step (``stage``, ``episodes``, ``step``, ``running``, ``ess``,
    ``reward_share``)."""
    session = TeachingSession(settings.teach("rl", map), None, rng=rng)
    frames = []
    for _ in range(stages):
        row = session.run_stage()  # T holds each decision's step and each step's reward
        per_step = step_effective_sample_size(session.theta, session.trajectories)
        frames.append(pd.DataFrame(per_step).assign(stage=row["stage"],
                                                    episodes=row["episodes"]))
    return pd.concat(frames, ignore_index=True)[
        ["stage", "episodes", "step", "running", "ess", "reward_share"]]
