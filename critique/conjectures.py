"""The paper's own explanations as experiments: reacting users, stable practice, estimators.

Section 6.2 of the paper explains why its supervised system beat the combined one in
the user study: some practice stages returned policies that "appeared to ignore the
user's previous critiques", users found this frustrating, and "it likely impacted
the quality of their critiques". Separately, the practice utility barely helps
pure RL, whose self-normalised importance weights collapse onto one trajectory.
This module turns both explanations into four studies (notebook 07):

1. :func:`reaction_study`: Table 2 (``critique.tasks.participant_task``) with
   users who react to the policy (``critique.reacting``), for every reaction
   strength of ``ConjectureSettings.strengths`` and ``draws`` fresh draws of every
   participant's sessions, with the supervised system, the combined one and, at the
   strengths ``stable_strengths``, the combined one with the stable selection
   (``TeachSettings(selection="stable")``), and, at every strength, the combined one
   practising with each utility of ``reaction_utilities`` (``TeachSettings(utility=
   ...)``, system ``"combined, <utility>"``). The level comparison of each strength is
   ``critique.robustness.level_comparison``'s, with the supervised system as baseline;
   the stable selection and each utility are compared with the supervised and combined
   systems apart, so that adding a utility moves no other row.
2. :func:`stability_share`: notebook 06's combined sessions of Table 1's ``map1``
   users (``critique.studies.stability_study``, same seed stream), once with each
   selection rule: the share of stages whose policy contradicts the critiques more
   than the policy it replaced, and the effective sample size of every estimator
   over each session.
3. :func:`estimator_study`: pure RL on both maps with every practice utility of
   ``ConjectureSettings.utilities`` (``critique.importance``): the value at every
   ``|T|`` and the effective sample size of each stage's weights, ``rl_runs`` runs
   of 100 episodes, the first ``rl_long_runs`` of them (by default all) continued to
   500.
   :func:`step_weights_study`: whether weighting per decision would help: in
   ``rl_runs`` pure-RL runs of 100 episodes per map, after every stage, the effective
   sample size of the per-decision weights of all the practice so far, step by step,
   and the share of the reward in each step
   (``critique.objectives.step_effective_sample_size``).
4. :func:`table1_options` (``critique.options``, re-exported here): Table 1
   (``critique.experiments.table1``) once with each option of the practice stages
   (the paper's system, the stable selection, every other utility), from the same
   collected critiques: the cells, the paper's five
   findings, and every option's cells minus the paper's.

Common random numbers. A task's seed key does not name the strength, the selection
or the estimator it runs with: draw ``d`` of participant ``i`` with the supervised
system has the key ``(c, d, i, 0)`` and with the combined one, either selection and
any utility, ``(c, d, i, 1)``, at every strength,
``c = stream("conjectures reactions")``; run
``r`` of pure RL on map ``m`` the key ``(e, m, r)`` with every estimator, ``e =
stream("conjectures estimators")`` (the step-weights study has a stream of its own,
``"conjectures step weights"``). A
comparison across strengths, selections or estimators is then paired: the sessions
of one participant, draw and system start from the same battle and the same
labelling draws, and at strength 0 a reacting user labels exactly as the captive
one. The 100-episode value of a run continued to 500
episodes is the 100-episode run itself. The Table 1 study runs with Table 1's own
seed keys (streams ``table1 collect``, ``table1 rl`` and ``table1 practice``), and
the stability study with notebook 06's (``lambda_stability``), on purpose: their
paper-system rows are those notebooks' runs.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd

from critique.fielddoc import documented
from critique.findings import contradicting
from critique.importance import UTILITIES, check_utility
from critique.options import table1_options
from critique.profiles import PARTICIPANTS, TABLE1_USERS
from critique.robustness import check_counts, level_comparison
from critique.runner import Task, run_tasks, stream
from critique.stats import group_means, proportion_ci
from critique.studies import stability_study
from critique.tasks import (  # re-exported: the public API
    ExperimentSettings,
    participant_task,
    practice_task,
    step_weights_task,
)
from critique.teach import SELECTIONS

__all__ = [
    "ESTIMATORS_KEY",
    "REACTIONS_KEY",
    "STEP_ESS_FLOOR",
    "STEP_WEIGHTS_KEY",
    "SYSTEMS",
    "ConjectureSettings",
    "estimator_study",
    "level_agreement",
    "ordered_systems",
    "pooled_captive",
    "reaction_study",
    "stability_share",
    "step_weights_study",
    "step_weights_task",
    "table1_options",
]

REACTIONS_KEY = stream("conjectures reactions")
"""First element of every reaction-study task's seed key."""
ESTIMATORS_KEY = stream("conjectures estimators")
"""First element of every estimator-study task's seed key."""
STEP_WEIGHTS_KEY = stream("conjectures step weights")
"""First element of every step-weights task's seed key."""
STEP_ESS_FLOOR = 5.0
"""Step-weights study: the weights of a step count as collapsed below this effective
sample size (the value of the first exploration in ``docs/learning.md``, fixed before
the study's first run)."""
SYSTEMS = ("supervised", "combined", "combined, stable",
           *(f"combined, {u}" for u in UTILITIES if u != "paper"))
"""The systems of the reaction study: the third only at ``stable_strengths``, each
``"combined, <utility>"`` only with its utility in ``reaction_utilities``."""


def ordered_systems(present: Iterable[str], source: str) -> list[str]:
    """The reaction study's systems among ``present``, in the order of ``SYSTEMS`` (the
    order of its tables' rows and its figures' lines).

    Raises:
        ValueError: naming ``source`` and every system of ``present`` not in ``SYSTEMS``.
    """
    present = set(present)
    unknown = sorted(present - set(SYSTEMS))
    if unknown:
        raise ValueError(f"{source}: {unknown} not among the reaction study's systems {SYSTEMS}")
    return [system for system in SYSTEMS if system in present]


def _system(system: str, exp: ExperimentSettings) -> str:
    """The reaction study's name (one of ``SYSTEMS``) of ``participant_task``'s
    ``system`` run with ``exp``."""
    if exp.selection == "stable":
        return SYSTEMS[2]
    return system if exp.utility == "paper" else f"{system}, {exp.utility}"


def _check_strengths(name: str, values: Any, allow_empty: bool) -> None:
    if not isinstance(values, tuple) or (not values and not allow_empty):
        raise ValueError(f"ConjectureSettings.{name} must be a{'' if allow_empty else ' non-empty'}"
                         f" tuple of numbers in [0, 1]; got {values!r}")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not 0.0 <= float(v) <= 1.0:
            raise ValueError(f"ConjectureSettings.{name}: every strength must be a number in "
                             f"[0, 1]; got {v!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"ConjectureSettings.{name} must be distinct; got {values!r}")


@documented
@dataclass(frozen=True)
class ConjectureSettings:
    """Settings of the four studies of this module."""

    strengths: tuple[float, ...] = (0.0, 0.25, 1.0)
    """Reaction study: the reaction strengths (``critique.reacting``; 0: captive users,
    0.25: the default fixed before any run, 1: one contradicting stage frustrates fully)."""
    stable_strengths: tuple[float, ...] = (1.0,)
    """Reaction study: the strengths (a subset of ``strengths``) at which the combined
    system also runs with the stable selection."""
    reaction_utilities: tuple[str, ...] = ()
    """Reaction study: practice utilities other than the paper's (of
    ``critique.importance.UTILITIES``) with which the combined system also runs, at
    every strength (system ``"combined, <utility>"``)."""
    draws: int = 10
    """Reaction study: fresh draws of every participant's sessions per strength."""
    level: float = 50.0
    """Reaction study: the performance level compared (Table 2's +50)."""
    stability_runs: int = 3
    """Stability study: sessions per user and selection rule (notebook 06: 3)."""
    stability_stages: int = 10
    """Stability study: stages per session (notebook 06: 10)."""
    rl_runs: int = 5
    """Estimator study: pure-RL runs per map and estimator (100 episodes each)."""
    rl_long_runs: int = 5
    """Estimator study: how many of those runs continue to ``rl_long_stages`` stages."""
    rl_long_stages: int = 50
    """Estimator study: stages of a continued run (50 x 10 = 500 episodes)."""
    utilities: tuple[str, ...] = UTILITIES
    """Estimator study and Table 1 study: the practice utilities compared
    (``critique.importance.UTILITIES``)."""
    table1_users: tuple[str, ...] = tuple(TABLE1_USERS)
    """Table 1 study: the users (of ``critique.profiles.TABLE1_USERS``) whose cells run."""
    experiment: ExperimentSettings = field(default_factory=ExperimentSettings)
    """The settings of each session (stages, battles, fits, session minutes)."""

    def __post_init__(self) -> None:
        if not isinstance(self.experiment, ExperimentSettings):
            raise TypeError(f"ConjectureSettings.experiment must be an ExperimentSettings; "
                            f"got {type(self.experiment).__name__}")
        _check_strengths("strengths", self.strengths, allow_empty=False)
        _check_strengths("stable_strengths", self.stable_strengths, allow_empty=True)
        if not set(self.stable_strengths) <= set(self.strengths):
            raise ValueError(f"ConjectureSettings.stable_strengths {self.stable_strengths} must "
                             f"be among strengths {self.strengths}")
        check_counts(self, (("draws", 2), ("stability_runs", 1), ("stability_stages", 1),
                            ("rl_runs", 1), ("rl_long_runs", 0), ("rl_long_stages", 1)))
        if self.rl_long_runs > self.rl_runs:
            raise ValueError(f"ConjectureSettings.rl_long_runs ({self.rl_long_runs}) must be "
                             f"at most rl_runs ({self.rl_runs})")
        if self.rl_long_runs and self.rl_long_stages < self.experiment.stages:
            raise ValueError(f"ConjectureSettings.rl_long_stages ({self.rl_long_stages}) must "
                             f"be at least experiment.stages ({self.experiment.stages})")
        if self.experiment.selection != "best" or self.experiment.utility != "paper":
            raise ValueError("ConjectureSettings.experiment must be the paper's system "
                             "(selection='best', utility='paper'): the studies set the "
                             f"options themselves; got selection={self.experiment.selection!r}"
                             f", utility={self.experiment.utility!r}")
        if not isinstance(self.utilities, tuple) or not self.utilities \
                or len(set(self.utilities)) != len(self.utilities):
            raise ValueError(f"ConjectureSettings.utilities must be a non-empty tuple of "
                             f"distinct names of {UTILITIES}; got {self.utilities!r}")
        for u in self.utilities:
            check_utility(u, "ConjectureSettings.utilities")
        others = tuple(u for u in UTILITIES if u != "paper")
        if not isinstance(self.reaction_utilities, tuple) \
                or any(u not in others for u in self.reaction_utilities) \
                or len(set(self.reaction_utilities)) != len(self.reaction_utilities):
            raise ValueError(f"ConjectureSettings.reaction_utilities must be a tuple of "
                             f"distinct names of {others} (the paper's utility is the "
                             f"'combined' system itself); got {self.reaction_utilities!r}")
        if not isinstance(self.table1_users, tuple) or not self.table1_users or any(
                u not in TABLE1_USERS for u in self.table1_users) \
                or len(set(self.table1_users)) != len(self.table1_users):
            raise ValueError(f"ConjectureSettings.table1_users must be a non-empty tuple of "
                             f"distinct names of {tuple(TABLE1_USERS)}; got {self.table1_users!r}")
        if isinstance(self.level, bool) or not isinstance(self.level, numbers.Real) \
                or not np.isfinite(self.level):
            raise ValueError(f"ConjectureSettings.level must be finite; got {self.level!r}")

    @classmethod
    def quick(cls) -> ConjectureSettings:
        """Smoke settings: strength 1 only (with the stable selection and the utility
        ``"pdis"`` too), 2 draws of sessions of 5 and 10 minutes, 1 stability session of
        3 stages, 1 pure-RL run of 4 stages continued to 6, Table 1's cells of User 4
        only, and otherwise ``ExperimentSettings.quick()``."""
        return cls(strengths=(1.0,), stable_strengths=(1.0,), reaction_utilities=("pdis",),
                   draws=2, stability_runs=1, stability_stages=3, rl_runs=1, rl_long_runs=1,
                   rl_long_stages=6, table1_users=("User 4",),
                   experiment=replace(ExperimentSettings.quick(), stages=4,
                                      supervised_minutes=5.0, combined_minutes=10.0))


def reaction_study(settings: ConjectureSettings, seed: int = 0, executor=None, cache_dir=None,
                   progress: bool = True) -> dict[str, pd.DataFrame]:
    """Table 2 with reacting users over the grid of reaction strengths.

    Args:
        settings: the study's settings.
        seed: the study's seed.
        executor, cache_dir, progress: as in :func:`critique.runner.run_tasks`.

    Returns:
        ``{"levels", "comparison", "per_draw", "versus_combined", "agreement",
        "sessions", "reactions", "effect"}``: the three frames of
        ``critique.robustness.level_comparison`` split by ``strength`` (every system
        against the supervised one; the stable selection's rows and each utility's
        from a comparison of that system with the supervised and combined ones alone,
        added in order of strength, draw, map and system); the ``comparison`` of each
        utility's system with the paper's combined one (each from a comparison of the
        two alone; no rows without ``reaction_utilities``); :func:`level_agreement` of
        every system with the paper's combined one at the level; every session's
        row
        (``participant_task``'s with ``strength``, ``draw`` and ``system`` naming one
        of ``SYSTEMS``); every critique stage's reaction (``ReactingUser.log``, with
        the session's ``strength``, ``draw``, ``user`` and ``system``); and what the
        reactions did, per strength and system: the means over the sessions of the
        fitted labels, the critique stages, the contradicting stages, the final
        frustration and the best value, the share of the given labels that were
        errors (``error_share``, over all the stages' labels), and a bootstrap 95% CI
        of the mean fitted labels over the sessions (``labels_ci_low``/``_high``; each
        utility's system bootstrapped apart).
    """
    s, names = settings, list(PARTICIPANTS)
    stable = replace(s.experiment, selection="stable")
    practising = [replace(s.experiment, utility=u) for u in s.reaction_utilities]
    tasks = []
    for strength in s.strengths:
        systems = [("supervised", s.experiment), ("combined", s.experiment)]
        systems += [("combined", stable)] if strength in s.stable_strengths else []
        systems += [("combined", exp) for exp in practising]
        for d in range(s.draws):
            for i, u in enumerate(names):
                for system, exp in systems:
                    tasks.append(Task(participant_task, (u, system, exp, float(strength)),
                                      (REACTIONS_KEY, d, i, int(system == "combined")), seed))
    done = run_tasks(tasks, executor, cache_dir, "reaction study", progress)
    rows, reactions = [], []
    for t, row in zip(tasks, done, strict=True):
        row = dict(row)
        log = row.pop("reactions")
        row.update(draw=t.key[1], system=_system(row["system"], t.args[2]))
        rows.append(row)
        reactions += [{"strength": row["strength"], "draw": row["draw"], "user": row["user"],
                       "system": row["system"], **r} for r in log]
    sessions = pd.DataFrame(rows)
    # a bootstrap seed follows its group's sorted position (critique.stats.group_means),
    # so the supervised and combined rows come from a comparison of those two alone and
    # each other system's from a comparison of it with them: no row moves when a
    # utility is added
    utility_systems = tuple(f"combined, {u}" for u in s.reaction_utilities)
    out = level_comparison(sessions, s.level, seed, by=("strength",), systems=SYSTEMS[:2])
    added = [(sessions[sessions["strength"].isin(s.stable_strengths)], SYSTEMS[2])] \
        if s.stable_strengths else []
    added += [(sessions, system) for system in utility_systems]
    for subset, extra in added:
        more = level_comparison(subset, s.level, seed, by=("strength",),
                                systems=(*SYSTEMS[:2], extra))
        for name in out:
            out[name] = pd.concat([out[name], more[name][more[name]["system"] == extra]],
                                  ignore_index=True)
    for name in out if added else ():
        out[name] = out[name].sort_values(
            [c for c in ("strength", "draw", "map", "system") if c in out[name]],
            kind="stable", ignore_index=True)
    versus = [level_comparison(sessions, s.level, seed, by=("strength",), baseline="combined",
                               systems=("combined", system))["comparison"]
              for system in utility_systems]  # each utility apart, as above
    log = pd.DataFrame(reactions)
    return {**out, "versus_combined": pd.concat(versus, ignore_index=True).sort_values(
                ["strength", "map", "system"], kind="stable", ignore_index=True)
            if versus else pd.DataFrame(columns=out["comparison"].columns),
            "agreement": level_agreement(sessions, s.level), "sessions": sessions,
            "reactions": log, "effect": _effect(sessions, log, utility_systems)}


def pooled_captive(reactions: pd.DataFrame, robustness: pd.DataFrame, level: float,
                   seed: int = 0) -> dict[str, pd.DataFrame]:
    """Table 2's captive users of two studies of one protocol, together and apart.

    :func:`reaction_study`'s strength-0 sessions (users who do not react) follow the
    protocol of ``critique.robustness.table2_robustness`` on another seed stream, so
    their draws and the robustness study's are draws of one experiment. This pools
    them: the level comparison of ``critique.robustness.level_comparison`` over all
    the draws (the robustness study's numbered after the reaction study's), and, per
    system on both maps, each study's participants reaching ``level`` with Fisher's
    exact test of the two studies against each other (two-sided).

    Args:
        reactions: ``reaction_study``'s ``"sessions"`` (``strength`` 0 is used; the
            supervised and combined systems).
        robustness: ``table2_robustness``'s ``"participants"``.
        level: the performance level (the studies' ``level``).
        seed: seeds the bootstrap intervals.

    Returns:
        ``{"levels", "comparison", "per_draw", "studies"}``: the first three as in
        ``level_comparison`` (with a ``study`` column in ``per_draw``), and per
        system the reached and participants of each study, their fractions and
        Fisher's ``p``.

    Raises:
        ValueError: if either frame has no captive sessions of both systems.
    """
    from scipy.stats import fisher_exact

    captive = reactions[(reactions["strength"] == 0)
                        & reactions["system"].isin(SYSTEMS[:2])].assign(study="reactions")
    offset = int(captive["draw"].max()) + 1 if len(captive) else 0
    other = robustness.assign(study="robustness", draw=robustness["draw"] + offset)
    for name, frame in (("reactions", captive), ("robustness", other)):
        missing = set(SYSTEMS[:2]) - set(frame["system"])
        if missing:
            raise ValueError(f"pooled_captive: {name} has no captive session of "
                             f"{sorted(missing)}")
    keep = ["study", "draw", "user", "map", "system", "best_value"]
    pooled = pd.concat([captive[keep], other[keep]], ignore_index=True)
    out = level_comparison(pooled, level, seed, systems=SYSTEMS[:2])
    out["per_draw"] = out["per_draw"].assign(
        study=np.where(out["per_draw"]["draw"] < offset, "reactions", "robustness"))
    both = out["per_draw"][out["per_draw"]["map"] == "both maps"]
    counts = both.groupby(["system", "study"])[["reached", "participants"]].sum()
    rows = []
    for system in SYSTEMS[:2]:
        row: dict[str, Any] = {"system": system}
        for study in ("reactions", "robustness"):
            reached, n = (int(x) for x in counts.loc[(system, study)])
            row.update({f"{study}_reached": reached, f"{study}_participants": n,
                        f"{study}_fraction": reached / n})
        row["fisher_p"] = float(fisher_exact(
            [[row[f"{study}_reached"], row[f"{study}_participants"] - row[f"{study}_reached"]]
             for study in ("reactions", "robustness")]).pvalue)
        rows.append(row)
    out["studies"] = pd.DataFrame(rows).assign(level=level)
    return out


def level_agreement(sessions: pd.DataFrame, level: float, baseline: str = "combined",
                    by: tuple[str, ...] = ("strength",)) -> pd.DataFrame:
    """How often one participant's two sessions of one draw agree at ``level``.

    A difference between two systems at a level comes only from the sessions where one
    reaches it and the other does not; this counts them, for every system against
    ``baseline``, pairing each participant's session of that system with its session
    of the baseline in the same draw (and ``by`` group). The supervised system teaches
    on the participant's map and the combined ones on the other, so a pair with the
    supervised system spans both maps.

    Args:
        sessions: ``reaction_study(...)["sessions"]`` (``user``, ``draw``, ``system``,
            ``best_value`` and the ``by`` columns).
        level: the performance level.
        baseline: the system the others are paired with.
        by: the columns that split the study.

    Returns:
        Per ``by`` group and system other than ``baseline`` (sorted as ``SYSTEMS``): the
        paired ``sessions``, those where ``both`` reach the level, ``neither`` does,
        only the system (``only_system``) or only the baseline (``only_baseline``),
        and ``agree_share``, the share of pairs where both or neither do. A session
        without a partner (the stable selection's strengths are a subset) is left
        out; with no pair at all the frame has these columns and no rows.

    Raises:
        ValueError: if a column is missing, ``baseline`` has no session, a system is
            not one of ``SYSTEMS``, or a participant has two sessions of one system in
            one draw and group.
    """
    keys = [*by, "draw", "user"]
    missing = [c for c in [*keys, "system", "best_value"] if c not in sessions.columns]
    if missing:
        raise ValueError(f"level_agreement: no column(s) {missing} in the sessions")
    if not (sessions["system"] == baseline).any():
        raise ValueError(f"level_agreement: no session of the baseline {baseline!r}")
    if sessions.duplicated([*keys, "system"]).any():
        raise ValueError(f"level_agreement: a participant has two sessions of one system in "
                         f"one draw of {list(by)}")
    wide = sessions.assign(reached=sessions["best_value"] >= level).pivot(
        index=keys, columns="system", values="reached")
    rows = []
    for system in ordered_systems(wide.columns, "level_agreement"):
        if system == baseline:
            continue
        pairs = wide[[baseline, system]].dropna().astype(bool)
        groups = pairs.groupby(level=list(by) if len(by) > 1 else by[0], sort=True) \
            if by else [((), pairs)]
        for group, g in groups:
            group = group if isinstance(group, tuple) else (group,)
            a, b = g[system], g[baseline]
            both, neither = int((a & b).sum()), int((~a & ~b).sum())
            rows.append({**dict(zip(by, group, strict=True)), "system": system,
                         "sessions": len(g), "both": both, "neither": neither,
                         "only_system": int((a & ~b).sum()),
                         "only_baseline": int((~a & b).sum()),
                         "agree_share": (both + neither) / len(g)})
    out = pd.DataFrame(rows, columns=[*by, "system", "sessions", "both", "neither",
                                      "only_system", "only_baseline", "agree_share"])
    return out.sort_values([*by], kind="stable", ignore_index=True) if by else out


def _effect(sessions: pd.DataFrame, log: pd.DataFrame, apart: tuple[str, ...]
            ) -> pd.DataFrame:
    """``reaction_study``'s ``"effect"`` frame (see its Returns); the label intervals of
    the systems ``apart`` are bootstrapped each on its own."""
    by = ["strength", "system"]
    effect = sessions.groupby(by, sort=False).agg(
        labels=("labels", "mean"), critique_stages=("critique_battles", "mean"),
        contradicted=("contradicted", "mean"), frustration=("frustration", "mean"),
        best_value=("best_value", "mean"))
    errors = log.groupby(by, sort=False)[["errors", "labels"]].sum()
    effect["error_share"] = errors["errors"] / errors["labels"]
    parts = [sessions[~sessions["system"].isin(apart)],
             *(sessions[sessions["system"] == system] for system in apart)]
    ci = pd.concat([group_means(part, by, "labels") for part in parts if len(part)]
                   ).set_index(by)[["ci_low", "ci_high"]]
    effect = effect.join(ci.rename(columns={"ci_low": "labels_ci_low",
                                            "ci_high": "labels_ci_high"}))
    return effect.reset_index()


def stability_share(settings: ConjectureSettings, seed: int = 0, executor=None, cache_dir=None,
                    progress: bool = True) -> dict[str, pd.DataFrame]:
    """Notebook 06's combined sessions with each selection rule, and how often they
    contradict the critiques.

    Every session of Table 1's ``map1`` users runs once with each rule of
    ``critique.teach.SELECTIONS`` from the same seed (so the ``"best"`` sessions are
    notebook 06's when the settings are its), with the effective sample size of every
    estimator of ``critique.importance.UTILITIES`` recorded after each stage (``"pois"``
    weights the trajectories as ``"paper"`` does and only penalises the estimate, so
    its column equals ``"paper"``'s).

    A stage counts as contradicting by notebook 06's rule
    (``critique.findings.contradicting``), a rise of the critique loss by more than
    ``critique.findings.CONTRADICTION_TOLERANCE``; the stable selection accepts rises
    up to its ``stable_tolerance``, so its stages can count too (the history holds
    both losses and the ``contradicting`` flag).

    Returns:
        ``{"history", "shares"}``: every stage (``stability_study``'s history with a
        ``selection`` column); per selection and user the stages whose policy has a
        higher critique loss than the one it replaced (``contradicting``, by more than
        the tolerance; a stage is compared when the session had critiques before its
        selection, in the combined system every stage), the stages compared, their share
        with a Wilson 95% interval, the mean critique loss after a stage; and over all the
        stages, those in which no candidate qualified and the current policy was kept
        (``kept_current``: the stable selection's lambda is ``nan``), the mean validated
        value of the policies chosen (``value``) and the mean over the sessions of the
        best value after the last stage (``final_best_value``).
    """
    exp = settings.experiment
    users = {name: p.user for name, p in TABLE1_USERS.items() if p.map == "map1"}
    histories = []
    for selection in SELECTIONS:
        teach = replace(exp.teach("combined", "map1"), selection=selection)
        study = stability_study(users, settings.stability_stages, teach, settings.stability_runs,
                                seed, executor, cache_dir, progress, utilities=UTILITIES)
        histories.append(study["history"].assign(selection=selection))
    history = pd.concat(histories, ignore_index=True)
    return {"history": history, "shares": _shares(history)}


def _shares(history: pd.DataFrame) -> pd.DataFrame:
    """``stability_share``'s ``"shares"`` frame from its history (see its Returns)."""
    rows = []
    for (selection, user), every in history.groupby(["selection", "user"], sort=False):
        g = every.dropna(subset=["critique_loss_before"])
        worse = int(contradicting(g).sum())
        ci = proportion_ci(worse, len(g))
        final = every.sort_values("stage", kind="stable").groupby("run")["best_value"].last()
        rows.append({"selection": selection, "user": user, "contradicting": worse,
                     "stages": len(g), "share": worse / len(g), "ci_low": ci.low,
                     "ci_high": ci.high, "ci_method": ci.method,
                     "critique_loss_after": float(g["critique_loss_after"].mean()),
                     "kept_current": int(every["lambda"].isna().sum()),
                     "value": float(every["value"].mean()),
                     "final_best_value": float(final.mean())})
    return pd.DataFrame(rows)


def estimator_study(settings: ConjectureSettings, seed: int = 0, executor=None, cache_dir=None,
                    progress: bool = True) -> dict[str, pd.DataFrame]:
    """Pure RL on both maps with every practice utility of ``settings.utilities``.

    Returns:
        ``{"runs", "cells"}``: every run's rows (``practice_task``'s: ``episodes``,
        ``value``, ``ess`` ...; with ``utility``, ``map`` and ``run``); per utility, map
        and ``|T|`` the mean value over the runs that reached it, with a bootstrap CI,
        and the median effective sample size (``ess_median``).
    """
    s, exp = settings, settings.experiment
    maps = sorted({p.map for p in TABLE1_USERS.values()})
    tasks = []
    for u in s.utilities:
        e = replace(exp, utility=u)
        for mi, m in enumerate(maps):
            for r in range(s.rl_runs):
                stages = s.rl_long_stages if r < s.rl_long_runs else exp.stages
                tasks.append(Task(practice_task, (m, None, stages, e), (ESTIMATORS_KEY, mi, r),
                                  seed))
    done = run_tasks(tasks, executor, cache_dir, "estimator study", progress)
    runs = pd.concat([f.assign(utility=t.args[3].utility, map=t.args[0], run=t.key[2])
                      for t, f in zip(tasks, done, strict=True)], ignore_index=True)
    keys = ["utility", "map", "episodes"]
    cells = group_means(runs, keys, "value", seed).merge(
        runs.groupby(keys, as_index=False)["ess"].median().rename(columns={"ess": "ess_median"}),
        on=keys)
    return {"runs": runs, "cells": cells}


def step_weights_study(settings: ConjectureSettings, seed: int = 0, executor=None,
                       cache_dir=None, progress: bool = True) -> dict[str, pd.DataFrame]:
    """Would weighting each step's reward by the decisions up to it keep the weights
    spread? ``rl_runs`` pure-RL runs of ``experiment.stages`` stages per map
    (:func:`step_weights_task`, the paper's utility).

    Returns:
        ``{"steps", "runs", "summary"}``: every run's rows (with ``map`` and ``run``);
        per run and stage, ``reward_weighted_ess`` (``sum_t ess_t reward_share_t``),
        ``collapse_step`` (the first step whose ESS is below :data:`STEP_ESS_FLOOR`;
        the horizon if none), ``reward_before_collapse`` (the share of the reward in the
        steps before it), ``trajectory_ess`` (the ESS at the last step: the whole
        trajectories' weights) and ``practice`` (the battles so far); and per map and
        stage the median, minimum and maximum of those over the runs.
    """
    s, exp = settings, settings.experiment
    maps = sorted({p.map for p in TABLE1_USERS.values()})
    tasks = [Task(step_weights_task, (m, exp.stages, exp), (STEP_WEIGHTS_KEY, mi, r), seed)
             for mi, m in enumerate(maps) for r in range(s.rl_runs)]
    done = run_tasks(tasks, executor, cache_dir, "step-weights study", progress)
    steps = pd.concat([f.assign(map=t.args[0], run=t.key[2])
                       for t, f in zip(tasks, done, strict=True)], ignore_index=True)
    rows = []
    for (map, run, stage), g in steps.groupby(["map", "run", "stage"], sort=True):
        ess, share = g["ess"].to_numpy(), g["reward_share"].to_numpy()
        below = np.flatnonzero(ess < STEP_ESS_FLOOR)
        collapse = int(below[0]) if below.size else len(ess)
        rows.append({"map": map, "run": run, "stage": stage,
                     "practice": int(g["episodes"].iloc[0]),
                     "reward_weighted_ess": float(ess @ share), "collapse_step": collapse,
                     "reward_before_collapse": float(share[:collapse].sum()),
                     "trajectory_ess": float(ess[-1])})
    runs = pd.DataFrame(rows)
    measures = ["reward_weighted_ess", "collapse_step", "reward_before_collapse",
                "trajectory_ess"]
    summary = runs.groupby(["map", "stage", "practice"])[measures].agg(
        ["median", "min", "max"])
    summary.columns = [f"{m}_{a}" for m, a in summary.columns]
    return {"steps": steps, "runs": runs, "summary": summary.reset_index()}
