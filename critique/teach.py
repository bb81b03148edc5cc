"""Algorithm 1 of the paper: critique stage, practice stage, lambda validation.

A ``TeachingSession`` holds the state of one session (the current ``theta``, the
critique data ``C``, the practice data ``T`` and the history) and is driven one
stage at a time, so that a person can sit between the stages:

>>> session = TeachingSession(TeachSettings(system="combined"), critic, rng=rng)
>>> session.critique_stage()     # line 3: C := C u GETCRITIQUEDATA(theta)
>>> session.practice_stage()     # line 5: T := T u GETPRACTICETRAJECTORIES(theta)
>>> session.select()             # lines 6-12: fit J_lambda for every lambda, keep the best

``session.run_stage()`` does the three in order (skipping the stages a system
does not have) and ``session.run(n)`` repeats it. The three systems of Section 5:

* ``"rl"``: no critique stage, lambda = 1;
* ``"supervised"``: no practice stage, lambda = 0;
* ``"combined"``: both stages, lambda chosen from ``settings.lambdas``.

Exploration (footnote 1 of the paper): each practice trajectory comes from the
current policy with probability ``1 - explore_prob`` (0.8); otherwise from
``theta / c`` with ``c ~ Uniform(explore_divisor)`` = ``Uniform(1, 5)`` by default,
a policy up to five times hotter.

Fitting (line 8): the lambdas are fitted in order, each fit warm-started where the
previous one ended (the first from the current ``theta``), so that neighbouring
lambdas, whose optima are close, cost few iterations.

Validation (line 9): every candidate ``theta_i`` is scored by the mean battle score
of ``n_eval`` battles. All candidates of a stage play the same ``n_eval`` battle
seeds (common random numbers), so the choice of lambda compares policies, not luck.

A session counts the battles it plays where they are simulated: ``critique_battles``
(the recorded battles a critic watches), ``practice_battles`` (the trajectories of
``T``) and ``validation_battles`` (``n_eval`` per candidate and stage). Every choice
the paper leaves open is listed, with the paper's words, in ``docs/protocol.md``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pandas as pd

from critique.battle import N_FEATURES, SimulationResult, evaluate_policies, get_map, simulate
from critique.battle.state import SIDE
from critique.checks import finite, instance, kind, nonnegative, positive_int, real
from critique.data import CritiqueSet, TrajectorySet
from critique.fielddoc import documented
from critique.importance import check_utility
from critique.objectives import expected_all_loss
from critique.optimize import fit
from critique.usermodel import PAPER_USER_MODEL, UserModel

__all__ = ["HISTORY_COLUMNS", "LAMBDA_GRID", "SELECTIONS", "SYSTEMS", "Critic", "TeachSettings",
           "TeachingSession", "system_grid"]

LAMBDA_GRID: tuple[float, ...] = tuple(round(float(x), 10) for x in np.linspace(0.0, 1.0, 11))
SYSTEMS = ("combined", "supervised", "rl")
SELECTIONS = ("best", "stable")
N_ACTIONS = 10
BATTLE_COUNTERS = ("critique_battles", "practice_battles", "validation_battles")
# the columns of TeachingSession.frame(), one row per stage
HISTORY_COLUMNS = ("stage", "critique_states", "labels", "episodes", "lambda", "value",
                   "best_value", "critique_loss_before", "critique_loss_after", "fits",
                   "fit_iterations", *BATTLE_COUNTERS, "wall_time_s")


def system_grid(system: str, lambdas: tuple[float, ...] = LAMBDA_GRID) -> tuple[float, ...]:
    """The lambdas a system validates: ``(1.0,)`` for ``"rl"``, ``(0.0,)`` for
    ``"supervised"``, ``lambdas`` for ``"combined"`` (Section 5's three systems).

    Raises:
        ValueError: if ``system`` is not one of ``SYSTEMS``.
    """
    if system not in SYSTEMS:
        raise ValueError(f"system must be one of {SYSTEMS}; got {system!r}")
    return {"rl": (1.0,), "supervised": (0.0,)}.get(system, tuple(lambdas))


@runtime_checkable
class Critic(Protocol):
    """Anything that turns a recorded battle into critique labels (a simulated or real user)."""

    def critique(self, recording: SimulationResult, *, rng: np.random.Generator,
                 labels_so_far: int = 0) -> CritiqueSet:
        """Labels for the decisions of ``recording`` (one battle, recorded).

        ``labels_so_far`` is how many labels this session already holds (a user
        with a label budget stops at it; others may ignore it).
        """
        ...


@documented
@dataclass(frozen=True)
class TeachSettings:
    """Settings of one teaching session (Algorithm 1)."""

    system: str = "combined"
    """``"combined"``, ``"supervised"`` (no practice, lambda = 0) or ``"rl"`` (no critique,
    lambda = 1)."""
    map: str = "map1"
    """The battle map (``"map1"``, ``"map2"``, ``"random"`` or a map of ``critique.battle``)."""
    practice_episodes: int = 10
    """Trajectories per practice stage (the paper: 10)."""
    explore_prob: float = 0.2
    """Probability that a practice trajectory is played by the hotter policy ``theta / c``."""
    explore_divisor: tuple[float, float] = (1.0, 5.0)
    """``c ~ Uniform(low, high)`` for an exploring trajectory."""
    lambdas: tuple[float, ...] = LAMBDA_GRID
    """The lambdas validated by the combined system (the paper: 11 equally spaced in [0, 1])."""
    n_eval: int = 20
    """Battles that estimate the value ``U_i`` of each candidate (line 9)."""
    user_model: UserModel = PAPER_USER_MODEL
    """The user model of the critique loss (the paper: noise-free, ``delta = 0.5``)."""
    l2: float = 1e-3
    """L2 regularisation of every fit (keeps ``theta`` finite when the data can be fitted
    perfectly)."""
    fit_max_iter: int = 100
    """Iteration limit of each L-BFGS-B fit."""
    fit_ftol: float = 1e-7
    """Relative decrease of ``-J`` at which a fit stops. 1e-7 changes ``J`` by about 1e-3
    against 1e-10 and needs half the evaluations (measured on 60 battles of User 2)."""
    utility: str = "paper"
    """The estimator of the practice utility ``U`` (``critique.importance.UTILITIES``):
    ``"paper"`` (self-normalised importance sampling, as in the paper), ``"truncated"``
    (truncated importance sampling, Ionides 2008), ``"pois"`` (the penalised bound of
    POIS, Metelli et al. 2018) or ``"pdis"`` (weighted per-decision importance
    sampling, Precup et al. 2000)."""
    selection: str = "best"
    """How line 11 picks the new policy among the validated candidates: ``"best"`` (the
    paper) takes the best validated; ``"stable"`` first keeps the candidates whose critique
    loss (``TeachingSession.critique_loss``) is at most ``stable_tolerance`` above the
    current policy's, then takes the best validated of them, and keeps the current policy
    when none qualifies (that stage's history row has ``lambda`` and ``value`` nan, and no
    candidate is ``chosen``). Without critiques every candidate qualifies."""
    stable_tolerance: float = 0.01
    """``"stable"``: how far (mean expected-ALL loss per critiqued state, nats) a candidate's
    critique loss may rise above the current policy's. 0.01 is a few percent of a typical
    per-state loss (about ``log 2`` or below for the paper's ``delta = 0.5``; above it where
    the policy favours the actions marked bad over those marked good)."""

    def __post_init__(self) -> None:
        if self.system not in SYSTEMS:
            raise ValueError(f"system must be one of {SYSTEMS}; got {self.system!r}")
        if not (isinstance(self.map, str) and self.map == "random"):
            try:
                get_map(self.map)
            except (ValueError, OSError) as e:  # OSError: a .json path that cannot be read
                raise ValueError(f"TeachSettings.map: {e}") from e
            except TypeError as e:
                raise TypeError(f"TeachSettings.map: {e}") from e
        check_utility(self.utility, "utility")
        finite("TeachSettings.explore_prob", self.explore_prob, 0.0, 1.0)
        if not (isinstance(self.explore_divisor, tuple) and len(self.explore_divisor) == 2):
            raise ValueError(f"TeachSettings.explore_divisor must be a tuple (low, high); got "
                             f"{self.explore_divisor!r}")
        low, high = (finite("TeachSettings.explore_divisor", c) for c in self.explore_divisor)
        if not 1 <= low <= high:  # footnote 1: the constant increases the temperature
            raise ValueError(f"explore_divisor must be 1 <= low <= high (a hotter policy); got "
                             f"{self.explore_divisor}")
        if not (isinstance(self.lambdas, tuple) and self.lambdas):
            raise ValueError(f"lambdas must be a non-empty tuple in [0, 1]; got {self.lambdas!r}")
        for lam in self.lambdas:
            finite("TeachSettings.lambdas", lam, 0.0, 1.0)
        if len({round(float(lam), 10) for lam in self.lambdas}) != len(self.lambdas):
            raise ValueError(f"lambdas must be distinct; got {self.lambdas}")
        for name in ("practice_episodes", "n_eval", "fit_max_iter"):
            positive_int(f"TeachSettings.{name}", getattr(self, name))
        nonnegative("TeachSettings.l2", self.l2)
        finite("TeachSettings.fit_ftol", self.fit_ftol, 0.0)
        instance("TeachSettings.user_model", self.user_model, UserModel)
        if self.selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}; got {self.selection!r}")
        if not (isinstance(self.stable_tolerance, (int, float))
                and not isinstance(self.stable_tolerance, bool)
                and 0.0 <= self.stable_tolerance < float("inf")):
            raise ValueError(f"stable_tolerance must be a finite number >= 0; got "
                             f"{self.stable_tolerance!r}")

    @property
    def grid(self) -> tuple[float, ...]:
        """The lambdas this system validates: ``(1.0,)`` for RL, ``(0.0,)`` for supervised."""
        return system_grid(self.system, self.lambdas)


@dataclass
class TeachingSession:
    """The state of one session of Algorithm 1, driven one stage at a time.

    Attributes:
        settings: the session's settings.
        critic: who critiques; ``None`` for the ``"rl"`` system, or to learn from fixed
            ``critiques`` given at the start (no critique stage).
        rng: the session's random generator (every stage draws from it).
        theta: ``(27,)`` the current policy's parameters.
        critiques: all critique data so far, ``C``.
        trajectories: all practice data so far, ``T``.
        history: one dict per ``select`` (see ``frame``).
        candidates: one dict per ``select`` and validated lambda (see ``candidates_frame``).
        best_value: the best validated value so far, and ``best_theta`` its parameters.
        critique_battles, practice_battles, validation_battles: the battles played so
            far, counted where they are simulated (recorded for a critic, practice
            trajectories, validation of candidates and of ``baseline``).
        practice_recordings: ``None`` (the default), or a list to which every practice
            stage appends its batch's whole recording (the ``SimulationResult``, with
            each step's reward and each decision's step), for diagnostics such as
            ``critique.objectives.step_effective_sample_size``.
    """

    settings: TeachSettings
    critic: Critic | None
    rng: np.random.Generator
    theta: np.ndarray = field(default_factory=lambda: np.zeros(N_FEATURES))
    critiques: CritiqueSet = field(
        default_factory=lambda: CritiqueSet.empty(N_ACTIONS, N_FEATURES))
    trajectories: TrajectorySet = field(
        default_factory=lambda: TrajectorySet.empty(N_ACTIONS, N_FEATURES))
    history: list[dict[str, Any]] = field(default_factory=list)
    candidates: list[dict[str, Any]] = field(default_factory=list)
    best_value: float = -np.inf
    best_theta: np.ndarray | None = None
    critique_battles: int = 0
    practice_battles: int = 0
    validation_battles: int = 0
    practice_recordings: list[SimulationResult] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.rng, np.random.Generator):
            raise ValueError("TeachingSession needs an explicit rng=np.random.Generator")
        instance("TeachingSession.settings", self.settings, TeachSettings)
        instance("TeachingSession.critiques", self.critiques, CritiqueSet)
        instance("TeachingSession.trajectories", self.trajectories, TrajectorySet)
        shape = (2 * SIDE, N_FEATURES)  # the battle's (A, d)
        for name in ("critiques", "trajectories"):
            if getattr(self, name).features.shape[1:] != shape:
                raise ValueError(f"TeachingSession.{name}: (A, d) = "
                                 f"{getattr(self, name).features.shape[1:]}; the battle's "
                                 f"is {shape}")
        for name in ("theta", "best_theta"):
            value = getattr(self, name)
            if value is None and name == "best_theta":
                continue
            vector = np.asarray(value)
            if (vector.shape != (N_FEATURES,) or not np.issubdtype(vector.dtype, np.number)
                    or np.issubdtype(vector.dtype, np.bool_)
                    or not np.isfinite(vector).all()):
                raise ValueError(f"TeachingSession.{name} must be {N_FEATURES} finite numbers; "
                                 f"got shape {vector.shape}, dtype {vector.dtype}")
        real("TeachingSession.best_value", self.best_value)
        if np.isnan(self.best_value) or self.best_value == np.inf:
            raise ValueError(f"TeachingSession.best_value must be a number or -inf; got "
                             f"{self.best_value!r}")
        if self.critic is None and self.settings.system != "rl" and not len(self.critiques):
            raise ValueError(f"the {self.settings.system!r} system needs a critic or critiques")
        if self.critic is not None and (isinstance(self.critic, type)
                                        or not isinstance(self.critic, Critic)):
            hint = " (for a Profile, pass its .user)" if hasattr(self.critic, "user") else ""
            raise TypeError(f"critic must have a critique(recording, *, rng, labels_so_far) "
                            f"method; got {kind(self.critic)}{hint}")
        self.theta = np.array(self.theta, dtype=np.float64)
        if self.history and not any(self.battles().values()):  # a session resumed from its
            last = self.history[-1]  # history (critique.sessions) goes on counting from it
            for name in BATTLE_COUNTERS:
                setattr(self, name, int(last.get(name, 0)))
        self._stage_start = time.perf_counter()

    def record_battle(self) -> SimulationResult:
        """One recorded battle of the current policy: what the critique stage shows the critic."""
        self.critique_battles += 1
        return simulate(self.theta, self.settings.map, 1, self.rng, record=True)

    def critique_stage(self, recording: SimulationResult | None = None) -> CritiqueSet:
        """Line 3: the critic watches ``recording`` (a new ``record_battle()`` when None, so a
        person can be shown the battle first); its labels join ``C``."""
        if self.critic is None:
            raise ValueError("this session has no critic")
        recording = self.record_battle() if recording is None else recording
        new = self.critic.critique(recording, rng=self.rng,
                                   labels_so_far=self.critiques.n_labels)
        self.critiques = CritiqueSet.concat([self.critiques, new])
        return new

    def practice_stage(self) -> TrajectorySet:
        """Line 5: ``practice_episodes`` battles, some by the hotter policy; they join ``T``."""
        s = self.settings
        explore = self.rng.random(s.practice_episodes) < s.explore_prob
        temperature = np.ones(s.practice_episodes)
        temperature[explore] = self.rng.uniform(*s.explore_divisor, size=int(explore.sum()))
        thetas = np.repeat(self.theta[None], s.practice_episodes, axis=0)
        played = simulate(thetas, s.map, s.practice_episodes, self.rng, temperature=temperature)
        batch = played.trajectories
        assert batch is not None, "simulate records by default"
        if self.practice_recordings is not None:
            self.practice_recordings.append(played)
        self.practice_battles += s.practice_episodes
        self.trajectories = TrajectorySet.concat([self.trajectories, batch])
        return batch

    def evaluate(self, thetas: np.ndarray, seed: int) -> np.ndarray:
        """Mean scores ``(K,)`` of the policies ``thetas`` ``(K, 27)``, each over the same
        ``n_eval`` battles drawn from ``seed`` (simulated as one batch)."""
        thetas = np.atleast_2d(thetas)
        self.validation_battles += len(thetas) * self.settings.n_eval
        return evaluate_policies(thetas, self.settings.map, self.settings.n_eval, seed)

    def baseline(self) -> float:
        """Score the current ``theta`` on ``n_eval`` battles and keep it as the best so far.

        The ``|T| = 0`` point of a pure-RL learning curve (the initial policy).
        """
        value = float(self.evaluate(self.theta[None], int(self.rng.integers(2**63)))[0])
        if value > self.best_value:
            self.best_value, self.best_theta = value, self.theta.copy()
        return value

    def battles(self) -> dict[str, int]:
        """The battles played so far: ``critique_battles``, ``practice_battles`` and
        ``validation_battles``."""
        return {name: int(getattr(self, name)) for name in BATTLE_COUNTERS}

    def select(self, system: str | None = None) -> dict[str, Any]:
        """Lines 6-12: ``theta_i = argmax J_lambda_i`` for each lambda, scored, the best
        kept (among those that keep the critiques, for ``settings.selection = "stable"``).

        Args:
            system: fit the lambdas of this system (``system_grid``) instead of the
                session's own: ``"supervised"`` is the pure supervised fit (lambda = 0,
                one candidate), the ``|T| = 0`` point of Table 1.

        Returns:
            The history row of this stage (also appended to ``history``); the value of
            every candidate is appended to ``candidates``.
        """
        s = self.settings
        grid = s.grid if system is None else system_grid(system, s.lambdas)
        seed = int(self.rng.integers(2**63))  # the same battles for every candidate
        thetas, iterations = [], []
        start = self.theta
        for lam in grid:  # continuation: each fit starts where the previous lambda's ended
            res = fit(lam, self.trajectories, self.critiques, s.user_model, theta0=start,
                      l2=s.l2, max_iter=s.fit_max_iter, ftol=s.fit_ftol, utility=s.utility)
            start = res.theta
            thetas.append(res.theta)
            iterations.append(res.iterations)
        values = self.evaluate(np.array(thetas), seed).tolist()
        before = self.critique_loss(self.theta)
        best: int | None = int(np.argmax(values))  # line 11, settings.selection
        if s.selection == "stable" and not np.isnan(before):
            keep = [i for i, t in enumerate(thetas)
                    if self.critique_loss(t) <= before + s.stable_tolerance]
            best = max(keep, key=lambda i: values[i]) if keep else None
        if best is None:  # "stable" and no candidate qualifies: keep the current policy
            after = before
        else:
            after = self.critique_loss(thetas[best])
            self.theta = thetas[best]
            if values[best] > self.best_value:
                self.best_value, self.best_theta = values[best], thetas[best]
        now = time.perf_counter()
        stage = len(self.history) + 1
        row = {"stage": stage, "critique_states": len(self.critiques),
               "labels": self.critiques.n_labels, "episodes": len(self.trajectories),
               "lambda": np.nan if best is None else grid[best],
               "value": np.nan if best is None else values[best], "best_value": self.best_value,
               "critique_loss_before": before, "critique_loss_after": after,
               "fits": len(grid), "fit_iterations": sum(iterations),
               **self.battles(), "wall_time_s": now - self._stage_start}
        self.candidates.extend(
            {"stage": stage, "lambda": lam, "value": value, "fit_iterations": its,
             "chosen": i == best}
            for i, (lam, value, its) in enumerate(zip(grid, values, iterations, strict=True)))
        self._stage_start = now
        self.history.append(row)
        return row

    def critique_loss(self, theta: np.ndarray) -> float:
        """Mean expected-ALL loss per critiqued state of ``theta`` on all critiques so far
        (``nan`` without critiques): how much a policy disagrees with the user."""
        if not len(self.critiques):
            return float("nan")
        return expected_all_loss(theta, self.critiques, self.settings.user_model)[0] / len(
            self.critiques)

    def run_stage(self, recording: SimulationResult | None = None) -> dict[str, Any]:
        """One loop of Algorithm 1 for this system; returns the history row.

        Without a critic the critique stage is skipped (the critiques are fixed);
        ``recording`` is passed to ``critique_stage``.
        """
        if self.settings.system != "rl" and self.critic is not None:
            self.critique_stage(recording)
        if self.settings.system != "supervised":
            self.practice_stage()
        return self.select()

    def run(self, stages: int) -> pd.DataFrame:
        """``stages`` loops of Algorithm 1; returns ``frame()``.

        Raises:
            TypeError: if ``stages`` is not an integer.
            ValueError: if ``stages`` is below 1.
        """
        positive_int("stages", stages)
        for _ in range(stages):
            self.run_stage()
        return self.frame()

    def frame(self) -> pd.DataFrame:
        """The history as a DataFrame: one row per stage with the critique states and
        labels so far, ``|T|`` (episodes), the chosen lambda, its value, the best value
        so far, the critique loss per state of the policy before and after the stage
        (``critique_loss_before`` / ``_after``, on all critiques given up to the end of
        the stage), the number of fits and their iterations, the battles played up to the
        end of the stage (``critique_battles``, ``practice_battles``,
        ``validation_battles``), and the wall time (:data:`HISTORY_COLUMNS`; before the
        first stage, no rows but these columns). The value of every candidate is in
        ``candidates_frame``."""
        return pd.DataFrame(self.history) if self.history else pd.DataFrame(
            columns=list(HISTORY_COLUMNS))

    def candidates_frame(self) -> pd.DataFrame:
        """The validated candidates in long form: one row per stage and lambda, with the
        columns ``stage``, ``lambda``, ``value`` (``U_i``, the mean score of the
        ``n_eval`` validation battles), ``fit_iterations`` (of that lambda's fit) and
        ``chosen`` (the candidate the stage kept)."""
        return pd.DataFrame(self.candidates,
                            columns=["stage", "lambda", "value", "fit_iterations", "chosen"])
