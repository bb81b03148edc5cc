"""Oracles of the simulated users: the set ``O(s)`` of equally good actions.

An *oracle* gives, for every recorded decision (a battle state and a friendly
unit), the set ``O(s)`` of targets a competent user considers equally good, as
an ``(N, 10)`` bool array inside the action mask:

* ``FocusFireOracle``: a domain rule with ties (the weakest enemies within one
  hit of the weakest, among those next to the unit if any, and not much farther
  than the nearest of them), so ``O(s)`` often holds several actions; they are not
  equally good (uniform within them scores about +12 to +18 on ``map1`` where focus
  fire scores +55), so no profile uses it. It is ``SimulatedUser``'s default
  (cheap: no policy to load), for tests, demos and the synthetic studies.
* ``ExpertOracle``: the users' oracle. The legal targets whose logit under the
  searched expert (``critique.expert``, one log-linear ``theta`` for both maps) is
  within ``tolerance`` of the best; a policy picking uniformly inside it scores
  within a few points of the expert (``critique.expert.premise_check``).
* ``RolloutOracle``: Monte-Carlo estimates of ``Q(s, a)``: from a copy of the
  state the unit attacks ``a``, everybody then follows a reference policy
  (focus fire) to the end of the battle, with fresh damage draws;
  ``O(s) = {a : Q(s, a) >= max_b Q(s, b) - tolerance}``.

Any object with the method of :class:`Oracle` can serve as one
(``critique.critics.SimulatedUser`` turns ``O(s)`` into labels).
"""

from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from critique.battle import engine, score
from critique.battle.ai import isqrt
from critique.battle.features import N_FEATURES, features
from critique.battle.policies import focus_fire_actions
from critique.battle.state import SIDE, BattleState

__all__ = ["EXPERT_THETA_PATH", "EXPERT_TOLERANCE", "ExpertOracle", "FocusFireOracle", "Oracle",
           "RolloutOracle", "expert_theta"]


@runtime_checkable
class Oracle(Protocol):
    """What ``SimulatedUser`` needs of an oracle."""

    def good_actions(self, states: BattleState, units: np.ndarray,
                     rng: np.random.Generator | None = None) -> np.ndarray:
        """``(n, 10)`` bool ``O(s)`` for unit ``units[i]`` in battle ``i`` of ``states``
        (inside the action mask; ``rng`` for oracles that sample, e.g. rollouts)."""
        ...


EXPERT_THETA_PATH = Path(__file__).with_name("expert_theta.json")
"""The expert's parameters, written by ``python -m critique.expert``."""

EXPERT_TOLERANCE = 0.02
"""The users' tolerance (logits of the unit-norm expert), chosen from the tolerance sweep
of notebook 01 alone (``critique.expert.tolerance_sweep``, 200 battles per map), before
any Table 1 or Table 2 outcome was produced with it: the largest swept tolerance whose
uniform-within-``O(s)`` policy stays within 10 points of the greedy expert on both maps
(0.03 loses 47 points on ``map1``). At it ``O(s)`` rarely holds ties on the expert's own
states (0.06% of the decisions on ``map1``, 1.9% on ``map2``): the premise and frequent
ties pull against each other in this simulator. On the learner's states, which the users
critique, ties are more common (the uniform random policy's battles: 9.9% and 2.4%;
``critique.expert.learner_set_sizes``)."""


def expert_theta(path: str | Path = EXPERT_THETA_PATH) -> tuple[float, ...]:
    """The expert's ``theta`` (27 floats) saved by :func:`critique.expert.save_expert`.

    Raises:
        ValueError: naming the path if the file lacks a ``theta`` of 27 finite numbers.
    """
    try:
        theta = json.loads(Path(path).read_text(encoding="utf-8"))["theta"]
    except (OSError, KeyError, TypeError, ValueError) as exc:  # JSON and UTF-8 errors too
        raise ValueError(f"{path}: no expert theta ({exc})") from None
    if not isinstance(theta, list) or len(theta) != N_FEATURES:
        size = f"{len(theta)} values" if isinstance(theta, list) else type(theta).__name__
        raise ValueError(f"{path}: theta must be a list of {N_FEATURES} numbers; got {size}")
    for i, v in enumerate(theta):
        if type(v) not in (int, float) or not math.isfinite(v):
            raise ValueError(f"{path}: theta[{i}] must be a finite number; got {v!r}")
    return tuple(float(v) for v in theta)


def _check_field(oracle: object, name: str, low: int = 0, integer: bool = False) -> None:
    """``ValueError`` naming ``Class.name`` unless the field is a finite number (an integer
    if ``integer``; not a bool) ``>= low``."""
    value = getattr(oracle, name)
    kinds = numbers.Integral if integer else numbers.Real
    if (isinstance(value, bool) or not isinstance(value, kinds) or not math.isfinite(value)
            or value < low):
        what = "an integer" if integer else "a finite number"
        raise ValueError(f"{type(oracle).__name__}.{name} must be {what} >= {low}; got "
                         f"{value!r}")


@dataclass(frozen=True)
class FocusFireOracle:
    """``O(s)`` by the focus-fire rule, with ties.

    Candidates are the living enemies on a tile next to the unit if there are
    any, else all living enemies. ``O(s)`` = the candidates whose HP is within
    ``hp_tolerance`` of the weakest candidate's, and among those the ones at most
    ``distance_tolerance`` tiles farther from the unit than the nearest of them.

    Attributes:
        hp_tolerance: HP within which targets count as equally weak (7: one hit); an
            integer >= 0.
        distance_tolerance: extra tiles within which targets count as equally near; an
            integer >= 0.
    """

    hp_tolerance: int = 7
    distance_tolerance: int = 3

    def __post_init__(self) -> None:
        _check_field(self, "hp_tolerance", integer=True)
        _check_field(self, "distance_tolerance", integer=True)

    def good_actions(self, states: BattleState, units: np.ndarray,
                     rng: np.random.Generator | None = None) -> np.ndarray:
        """``(n, 10)`` bool ``O(s)`` for unit ``units[i]`` in battle ``i`` of ``states``."""
        n = states.batch
        i = np.arange(n)
        alive = states.alive[:, SIDE:]
        d = states.pos[:, SIDE:, :] - states.pos[i, units][:, None, :]
        dist = isqrt((d * d).sum(-1))
        hp = states.hp[:, SIDE:]
        adjacent = alive & (dist <= 1)
        cand = np.where(adjacent.any(1, keepdims=True), adjacent, alive)
        weakest = np.where(cand, hp, np.iinfo(np.int64).max).min(1, keepdims=True)
        ok = cand & (hp <= weakest + self.hp_tolerance)
        nearest = np.where(ok, dist, np.iinfo(np.int64).max).min(1, keepdims=True)
        good = np.zeros((n, 2 * SIDE), dtype=bool)
        good[:, SIDE:] = ok & (dist <= nearest + self.distance_tolerance)
        return good


@dataclass(frozen=True)
class ExpertOracle:
    """``O(s)`` from the expert's logits: the legal actions whose logit
    ``f(s, u, k) . theta`` is within ``tolerance`` of the best legal one.

    The expert (``critique.expert``) is one log-linear ``theta`` for both maps, so the
    oracle needs no map. ``tolerance = 0`` keeps only the expert's exact ties.

    Attributes:
        tolerance: logits (of the unit-norm ``theta``) within which actions count as
            equally good; finite and >= 0.
        theta: ``(27,)`` expert parameters (default: the saved expert).
    """

    tolerance: float = EXPERT_TOLERANCE
    theta: tuple[float, ...] = field(default_factory=expert_theta)

    def __post_init__(self) -> None:
        _check_field(self, "tolerance")
        theta = np.asarray(self.theta, dtype=np.float64)
        if theta.shape != (N_FEATURES,) or not np.isfinite(theta).all():
            raise ValueError(f"ExpertOracle.theta must be {N_FEATURES} finite numbers; got "
                             f"shape {theta.shape}")
        object.__setattr__(self, "theta", tuple(float(v) for v in theta))

    def logits(self, states: BattleState, units: np.ndarray) -> np.ndarray:
        """``(n, 10)`` expert logits of unit ``units[i]`` in battle ``i``; ``-inf`` where
        illegal."""
        X, mask = features(states)
        i = np.arange(states.batch)
        return self._logits(X[i, units], mask[i, units])

    def _logits(self, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return np.where(mask, X @ np.asarray(self.theta), -np.inf)

    def good_actions(self, states: BattleState, units: np.ndarray,
                     rng: np.random.Generator | None = None) -> np.ndarray:
        """``(n, 10)`` bool ``O(s)``: the legal actions within ``tolerance`` of the best
        (empty where the unit has no legal action)."""
        return self._within(self.logits(states, np.asarray(units)))

    def good_in(self, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``O(s)`` of decisions given by their features: ``X (..., 10, 27)`` and the legal
        actions ``mask (..., 10)`` give ``(..., 10)`` bool (the decisions of a
        ``CritiqueSet`` or a ``TrajectorySet``, say; the same sets as
        :meth:`good_actions` on the states they come from)."""
        return self._within(self._logits(X, mask))

    def _within(self, z: np.ndarray) -> np.ndarray:
        best = z.max(-1, keepdims=True)
        return np.isfinite(z) & (z >= best - self.tolerance)


@dataclass(frozen=True)
class RolloutOracle:
    """``O(s)`` from Monte-Carlo estimates of ``Q(s, a)`` under the focus-fire policy.

    Attributes:
        rollouts: battles simulated per action (fresh damage draws each); >= 1.
        tolerance: score points within which actions count as equally good; finite
            and >= 0.
    """

    rollouts: int = 8
    tolerance: float = 10.0

    def __post_init__(self) -> None:
        _check_field(self, "rollouts", low=1, integer=True)
        _check_field(self, "tolerance")

    def q_values(self, states: BattleState, units: np.ndarray, rng: np.random.Generator
                 ) -> np.ndarray:
        """``(n, 10)`` estimated ``Q(s, a)`` (mean final score), ``-inf`` on illegal actions."""
        n, A, R = states.batch, 2 * SIDE, self.rollouts
        legal = engine.legal_targets(states)[np.arange(n), units]  # (n, 10)
        idx = np.repeat(np.arange(n), A * R)
        sim = states.take(idx).reseed(list(rng.spawn(n * A * R)))
        first = focus_fire_actions(sim)
        first[np.arange(len(idx)), np.repeat(units, A * R)] = np.tile(np.repeat(np.arange(A), R), n)
        engine.step(sim, first)
        while not sim.done.all():
            engine.step(sim, focus_fire_actions(sim))
        q = score(sim)[0].reshape(n, A, R).mean(2)
        return np.where(legal, q, -np.inf)

    def good_actions(self, states: BattleState, units: np.ndarray,
                     rng: np.random.Generator | None = None) -> np.ndarray:
        """``(n, 10)`` bool ``O(s)``: the legal actions within ``tolerance`` of the best."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError("RolloutOracle needs an explicit rng=np.random.Generator")
        q = self.q_values(states, units, rng)
        return q >= q.max(1, keepdims=True) - self.tolerance
