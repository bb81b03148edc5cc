"""Simulated end-users: a labelling behaviour on top of an oracle's ``O(s)``.

The oracles (``FocusFireOracle``, ``ExpertOracle``, ``RolloutOracle``: the set
``O(s)`` of equally good actions) are in :mod:`critique.oracles`; they are imported
here too, where the users are built from them.

``SimulatedUser`` turns ``O(s)`` into labels the way the paper says people do
(Section 4 and 6.2): it scrolls through the recorded battle, looks at some
decisions, marks the agent's action bad when it is outside ``O(s)``, often
marks just one good action even when ``O(s)`` has several, and errs. Its
labelling model, per decision with agent action ``a``, ``O = O(s)`` and
``out`` = the legal actions outside ``O``:

1. it looks at the decision with probability ``look_rate``, times
   ``mistake_bias`` when ``a`` is outside ``O`` (capped at 1);
2. if it looks and ``a`` is outside ``O``, with probability ``p_bad`` it gives one
   bad label: on ``a``, or, with probability ``eps_minus_true``, on an action of
   ``O`` chosen uniformly (an error: a bad label inside ``O(s)``);
3. if it looks, with probability ``p_good`` it gives good labels: with
   probability ``p_single`` one action of ``O`` chosen uniformly, otherwise all
   of ``O`` (never the action it just labelled bad). Each good label is, with
   probability ``eps_plus_true``, put instead on an action of ``out`` (an
   error), drawn uniformly without replacement from the ones not yet labelled;
   when none is left the label is dropped;
4. it stops when the session's labels reach ``budget``.

So every bad label is wrong with probability ``eps_minus_true`` and every good
label with probability ``eps_plus_true`` (exactly, while ``out`` has room).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from critique.battle import SimulationResult
from critique.battle.state import BattleState
from critique.checks import finite, integer, kind, nonnegative
from critique.data import CritiqueSet, TrajectorySet
from critique.oracles import (  # the users' oracles, re-exported: users are built from them
    EXPERT_THETA_PATH,
    EXPERT_TOLERANCE,
    ExpertOracle,
    FocusFireOracle,
    Oracle,
    RolloutOracle,
    expert_theta,
)

__all__ = ["EXPERT_THETA_PATH", "EXPERT_TOLERANCE", "ExpertOracle", "FocusFireOracle",
           "LabelProbabilities", "Oracle", "RolloutOracle", "SimulatedUser", "decision_states",
           "expert_theta", "recorded_battle"]


def recorded_battle(recording: SimulationResult
                    ) -> tuple[TrajectorySet, np.ndarray, np.ndarray]:
    """``(trajectories, decision_step, decision_unit)`` of one recorded battle, what a
    critic watches.

    Raises:
        TypeError: if ``recording`` is not a ``SimulationResult``.
        ValueError: if it was not recorded, or holds more than one battle.
    """
    if not isinstance(recording, SimulationResult):
        raise TypeError(f"recording must be a SimulationResult; got {type(recording).__name__}")
    T, step, unit = recording.trajectories, recording.decision_step, recording.decision_unit
    if T is None or step is None or unit is None or recording.states is None:
        raise ValueError("recording: the battle was not recorded (simulate with record=True)")
    if len(T) != 1:
        raise ValueError(f"recording holds {len(T)} battles; a critic watches one "
                         f"(simulate(..., episodes=1, record=True))")
    return T, step, unit


def decision_states(recording: SimulationResult, episode: int = 0
                    ) -> tuple[BattleState, np.ndarray, np.ndarray]:
    """The states behind the recorded decisions of one battle.

    Returns:
        ``(states, units, rows)``: a ``BattleState`` with one battle per decision,
        the friendly slot ``(n,)`` deciding, and the decisions' rows ``(n,)`` in
        ``recording.trajectories``.
    """
    T, states, offsets = recording.trajectories, recording.states, recording.state_offsets
    step, unit = recording.decision_step, recording.decision_unit
    if T is None or states is None or offsets is None or step is None or unit is None:
        raise ValueError("the recording has no trajectories (simulate with record=True)")
    lo, hi = T.offsets[episode: episode + 2]
    rows = np.arange(lo, hi)
    return states.take(offsets[episode] + step[rows]), unit[rows], rows


@dataclass(frozen=True)
class LabelProbabilities:
    """Per decision and action, the probability of a good and of a bad label.

    Attributes:
        rows: ``(n,)`` the decisions' rows in the recording's trajectories.
        good: ``(n, 10)`` the oracle's ``O(s)``.
        plus: ``(n, 10)`` probability that the action is labelled good.
        minus: ``(n, 10)`` probability that the action is labelled bad.
    """

    rows: np.ndarray
    good: np.ndarray
    plus: np.ndarray
    minus: np.ndarray


@dataclass(frozen=True)
class SimulatedUser:
    """A simulated end-user: an oracle plus the labelling model of the module docstring.

    Attributes:
        oracle: gives ``O(s)``: an :class:`Oracle` (``ExpertOracle``, the profiles' one;
            ``FocusFireOracle``, the default; ``RolloutOracle``; or your own).
        look_rate: probability of looking at a decision the agent got right.
        mistake_bias: factor on ``look_rate`` for decisions the agent got wrong.
        p_bad: probability of marking a wrong agent action bad, having looked.
        p_good: probability of giving good labels, having looked.
        p_single: probability that those are a single action rather than all of ``O(s)``.
        eps_plus_true: probability that a good label is on an action outside ``O(s)``.
        eps_minus_true: probability that a bad label is on an action inside ``O(s)``.
        budget: most labels in a session (``None``: no limit).
    """

    oracle: Oracle = FocusFireOracle()  # noqa: RUF009 - a frozen dataclass, immutable
    look_rate: float = 0.1
    mistake_bias: float = 3.0
    p_bad: float = 0.8
    p_good: float = 0.5
    p_single: float = 0.7
    eps_plus_true: float = 0.0
    eps_minus_true: float = 0.0
    budget: int | None = None

    def __post_init__(self) -> None:
        if isinstance(self.oracle, type) or not isinstance(self.oracle, Oracle):
            raise TypeError(f"SimulatedUser.oracle must have a good_actions(states, units, "
                            f"rng) method (critique.critics.Oracle); got {kind(self.oracle)}")
        for name in ("look_rate", "p_bad", "p_good", "p_single", "eps_plus_true",
                     "eps_minus_true"):
            finite(f"SimulatedUser.{name}", getattr(self, name), 0.0, 1.0)
        nonnegative("SimulatedUser.mistake_bias", self.mistake_bias)
        if self.budget is not None:
            integer("SimulatedUser.budget", self.budget)

    def critique(self, recording: SimulationResult, *, rng: np.random.Generator,
                 labels_so_far: int = 0) -> CritiqueSet:
        """Critique one recorded battle: the oracle's ``O(s)``, then :meth:`label`.

        Args:
            recording: ``simulate(..., episodes=1, record=True)``.
            rng: the random generator.
            labels_so_far: labels the session already holds (counted against ``budget``).

        Returns:
            A ``CritiqueSet`` of the labelled decisions, in scroll order.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError("SimulatedUser.critique needs an explicit rng=np.random.Generator")
        features, mask, actions, good, _ = self._decisions(recording, rng)
        return self.label(features, mask, actions, good, rng=rng, labels_so_far=labels_so_far)

    def label_probabilities(self, recording: SimulationResult, *,
                            rng: np.random.Generator | None = None) -> LabelProbabilities:
        """The probabilities of the labels :meth:`critique` would draw (the budget is not
        applied), with ``rows`` the decisions' rows in the recording's trajectories.

        Args:
            recording: ``simulate(..., episodes=1, record=True)``.
            rng: the random generator of the oracle (a ``RolloutOracle`` needs one).
        """
        _, mask, actions, good, rows = self._decisions(recording, rng)
        out = self.probabilities(mask, actions, good)
        return LabelProbabilities(rows, good, out.plus, out.minus)

    def _decisions(self, recording: SimulationResult, rng: np.random.Generator | None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(features, mask, actions, good, rows)`` of the recorded decisions, with the
        oracle's ``O(s)`` inside the mask."""
        recorded_battle(recording)
        states, units, rows = decision_states(recording)
        T = recording.trajectories
        assert T is not None, "decision_states checked it"
        mask = T.mask[rows]
        good = self.oracle.good_actions(states, units, rng) & mask
        return T.features[rows], mask, T.actions[rows], good, rows

    def label(self, features: np.ndarray, mask: np.ndarray, actions: np.ndarray,
              good: np.ndarray, *, rng: np.random.Generator, labels_so_far: int = 0
              ) -> CritiqueSet:
        """Label decisions whose ``O(s)`` is known (the labelling model of the module docstring).

        Args:
            features: ``(n, A, d)`` the decisions' features, in scroll order.
            mask: ``(n, A)`` legal actions.
            actions: ``(n,)`` the agent's actions.
            good: ``(n, A)`` bool ``O(s)`` (inside ``mask``).
            rng: the random generator.
            labels_so_far: labels already given in this session.

        Returns:
            A ``CritiqueSet`` of the labelled decisions.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError("SimulatedUser.label needs an explicit rng=np.random.Generator")
        n = len(actions)
        wrong, look = self._looks(actions, good)
        left = math.inf if self.budget is None else max(self.budget - labels_so_far, 0)
        plus, minus = np.zeros_like(mask), np.zeros_like(mask)
        for i in range(n):
            if left <= 0:
                break
            if rng.random() >= look[i]:
                continue
            p, m = self._label(mask[i], actions[i], good[i], wrong[i], rng)
            for labels, target in ((m, minus), (p, plus)):  # bad label first
                take = labels[: max(int(min(left, len(labels))), 0)]
                target[i, take] = True
                left -= len(take)
        keep = (plus | minus).any(1)
        return CritiqueSet(features[keep], mask[keep], plus[keep], minus[keep])

    def _label(self, mask, a, good, wrong, rng) -> tuple[list[int], list[int]]:
        """Draw the (good, bad) labels of one looked-at decision."""
        bad: list[int] = []
        if wrong and rng.random() < self.p_bad:
            inside = np.flatnonzero(good)
            wrong_label = rng.random() < self.eps_minus_true and len(inside) > 0
            bad = [int(rng.choice(inside))] if wrong_label else [int(a)]
        plus: list[int] = []
        if rng.random() < self.p_good:
            cand = np.flatnonzero(good & ~np.isin(np.arange(len(mask)), bad))
            if len(cand):
                intended = ([int(rng.choice(cand))] if rng.random() < self.p_single
                            else [int(k) for k in cand])
                out = [int(k) for k in np.flatnonzero(mask & ~good) if k not in bad]
                for k in intended:
                    if rng.random() < self.eps_plus_true:
                        if out:
                            plus.append(out.pop(int(rng.integers(len(out)))))
                    else:
                        plus.append(k)
        return plus, bad

    def _looks(self, actions: np.ndarray, good: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per decision: is the agent's action outside ``O(s)``, and the probability of
        looking at it (step 1 of the labelling model)."""
        wrong = ~good[np.arange(len(actions)), actions]
        return wrong, np.minimum(1.0, self.look_rate * np.where(wrong, self.mistake_bias, 1.0))

    def probabilities(self, mask: np.ndarray, actions: np.ndarray, good: np.ndarray
                      ) -> LabelProbabilities:
        """The exact label probabilities of :meth:`label` for decisions whose ``O(s)`` is
        known (the budget is not applied).

        Args:
            mask: ``(n, A)`` legal actions.
            actions: ``(n,)`` the agent's actions.
            good: ``(n, A)`` bool ``O(s)`` (inside ``mask``).

        Returns:
            ``LabelProbabilities`` with ``rows = arange(n)``.
        """
        wrong, look = self._looks(actions, good)
        n, A = mask.shape
        plus, minus = np.zeros((n, A)), np.zeros((n, A))
        ep, em = self.eps_plus_true, self.eps_minus_true
        for i in range(n):
            inside = np.flatnonzero(good[i])
            # outcomes of step 2: (probability, action labelled bad or None)
            if wrong[i]:
                p_err = em if len(inside) else 0.0
                bad = [(1 - self.p_bad, None), (self.p_bad * (1 - p_err), int(actions[i]))]
                bad += [(self.p_bad * p_err / len(inside), int(k)) for k in inside]
            else:
                bad = [(1.0, None)]
            for p_b, b in bad:
                if b is not None:
                    minus[i, b] += look[i] * p_b
                cand = [int(k) for k in inside if k != b]
                out = [int(k) for k in np.flatnonzero(mask[i] & ~good[i]) if k != b]
                if not cand:
                    continue
                w = look[i] * p_b * self.p_good
                # one good label: correct on a uniform candidate, or moved to a uniform out
                plus[i, cand] += w * self.p_single * (1 - ep) / len(cand)
                if out:
                    plus[i, out] += w * self.p_single * ep / len(out)
                # all candidates: each kept w.p. 1 - ep; W ~ Bin(|cand|, ep) moved, capped by |out|
                plus[i, cand] += w * (1 - self.p_single) * (1 - ep)
                if out:
                    moved = sum(math.comb(len(cand), k) * ep**k * (1 - ep) ** (len(cand) - k)
                                * min(k, len(out)) for k in range(len(cand) + 1))
                    plus[i, out] += w * (1 - self.p_single) * moved / len(out)
        return LabelProbabilities(np.arange(n), good, plus, minus)
