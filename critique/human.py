"""A person as a critic: the labels given to the battle on screen, behind the ``Critic`` seam.

``HumanCritic`` holds one recorded battle (the one the critique stage recorded,
``TeachingSession.record_battle``) and the labels a person gives it: per decision
(a friendly unit at a decision step) and target, *good*, *bad* or nothing. Its
``critique(recording, *, rng, labels_so_far=0)`` returns them as a
``CritiqueSet``, exactly as a ``SimulatedUser`` does, so ``TeachingSession``
drives people and simulated users alike.

The rules of a mark (``HumanCritic.mark``): marking a target with the mark it
already has removes the mark; marking good a target marked bad moves the label
(never both); an illegal target (the unit itself, a dead unit) cannot be marked
and the error says why; nor can the last legal target of a decision not yet marked
bad (every target bad says nothing about which is better, and the paper's user
model gives it an infinite loss; the rule holds whatever the session's user model).
A session folder saved before this rule may hold such a state in its undo log: undo
then stops short of it. Every change can be undone (``undo``), last first; the
changes still undoable are ``undo_log``, the marks that replay them, so a session
folder saves them and ``show(recording, labels, undo_log)`` restores the undo too.

``decision_labels`` turns a ``CritiqueSet`` of a recorded battle back into
``Label`` s (step, unit, target, good), so a scripted critic (a
``SimulatedUser``) can give its labels by clicking, like a person.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from critique.battle import SimulationResult
from critique.battle.state import SIDE
from critique.critics import recorded_battle
from critique.data import CritiqueSet, TrajectorySet

__all__ = ["HumanCritic", "Label", "Undone", "decision_labels"]


@dataclass(frozen=True, order=True)
class Label:
    """One label: at decision ``step``, friendly ``unit`` attacking ``target`` is good or bad."""

    step: int
    unit: int
    target: int
    good: bool


class Undone(NamedTuple):
    """A change that ``HumanCritic.undo`` reverted: the mark of ``target`` for ``unit`` at
    ``step`` went from ``was`` back to ``now`` (``True`` good, ``False`` bad, ``None``
    no mark)."""

    step: int
    unit: int
    target: int
    was: bool | None
    now: bool | None


class HumanCritic:
    """The labels a person gives to one recorded battle; a ``Critic`` of ``critique.teach``.

    Attributes:
        recording: the battle on screen (``None`` before ``show``).
    """

    def __init__(self) -> None:
        self.recording: SimulationResult | None = None
        self._rows: dict[tuple[int, int], int] = {}
        self._marks: dict[tuple[int, int, int], bool] = {}
        self._changes: list[tuple[tuple[int, int, int], bool, bool | None]] = []

    def show(self, recording: SimulationResult, labels: Iterable[Label] = (),
             undo_log: Iterable[Label] | None = None) -> None:
        """Put ``recording`` on screen with ``labels`` (e.g. of a resumed session).

        Args:
            recording: the battle to show.
            labels: its labels so far.
            undo_log: the ``undo_log`` saved with ``labels``: the marks are replayed
                from no label, so that ``undo`` goes back through them; ``None``: the
                labels cannot be undone.

        Raises:
            ValueError: on a label of an illegal target, or an ``undo_log`` whose
                replay does not give ``labels``.
        """
        T, decision_step, decision_unit = recorded_battle(recording)
        self.recording = recording
        self._rows = {(int(decision_step[r]), int(decision_unit[r])): r
                      for r in range(T.n_decisions)}
        self._marks, self._changes = {}, []
        labels = list(labels)
        for label in labels:
            self._legal(label.step, label.unit, label.target, label.good)
        if undo_log is not None:
            bad: set[tuple[int, int]] = set()  # decisions with every target bad (old logs)
            keep = 0  # undo must not go back to a state with such a decision
            for i, mark in enumerate(undo_log):
                self._mark(mark.step, mark.unit, mark.target, mark.good)
                decision = (mark.step, mark.unit)
                (bad.add if self._every_target_bad(*decision) else bad.discard)(decision)
                if bad:
                    keep = i + 2  # the state after mark i is one: drop its way back to it
            if self.labels != sorted(labels):
                self._marks, self._changes = {}, []
                raise ValueError("undo_log: replaying it does not give the labels")
            self._changes = self._changes[keep:]
        self._marks = {(lb.step, lb.unit, lb.target): bool(lb.good) for lb in labels}
        for step, unit in {(lb.step, lb.unit) for lb in labels}:
            if self._every_target_bad(step, unit):
                self._marks, self._changes = {}, []
                raise ValueError(f"labels: every legal target of unit {unit} at step {step} "
                                 f"is marked bad")

    @property
    def steps(self) -> int:
        """Decision steps of the battle on screen."""
        return int(self._shown().lengths[0])

    def decisions(self, step: int) -> list[int]:
        """The friendly units deciding at ``step`` (the living ones), in slot order."""
        self._step(step)
        return [u for u in range(SIDE) if (step, u) in self._rows]

    def row(self, step: int, unit: int) -> int:
        """The decision's row in ``recording.trajectories``.

        Raises:
            ValueError: if ``unit`` does not decide at ``step``.
        """
        self._step(step)
        if not (_integer(unit) and 0 <= unit < SIDE):
            raise ValueError(f"unit must be a friendly slot 0..{SIDE - 1}; got {unit!r}")
        if (step, int(unit)) not in self._rows:
            raise ValueError(f"unit {unit} does not decide at step {step}: it is dead")
        return self._rows[(step, int(unit))]

    def legal(self, step: int, unit: int) -> np.ndarray:
        """``(10,)`` bool: the targets ``unit`` may attack at ``step``."""
        return self._decisions().mask[self.row(step, unit)].copy()

    def agent_action(self, step: int, unit: int) -> int:
        """The target the policy chose for ``unit`` at ``step``."""
        return int(self._decisions().actions[self.row(step, unit)])

    def why_illegal(self, step: int, unit: int, target: int) -> str | None:
        """Why ``target`` cannot be marked for ``unit`` at ``step`` (``None`` if it can)."""
        if not (_integer(target) and 0 <= target < 2 * SIDE):
            return f"target must be a unit 0..{2 * SIDE - 1}; got {target!r}"
        if self.legal(step, unit)[target]:
            return None
        if target == unit:
            return f"unit {unit} cannot attack itself"
        return f"unit {target} is dead at step {step}: it cannot be attacked"

    def mark(self, step: int, unit: int, target: int, good: bool) -> str:
        """Mark ``target`` good (``good=True``) or bad for ``unit`` at ``step``.

        Returns:
            What happened: ``"added"``, ``"removed"`` (the same mark again) or
            ``"moved"`` (the other mark replaced).

        Raises:
            ValueError: on an illegal target (the message says why), a unit that does
                not decide at ``step``, a step out of range, a ``good`` that is not a
                bool, or a bad mark on the last legal target not marked bad (module
                docstring).
        """
        self._legal(step, unit, target, good)
        if (not good and self._marks.get((int(step), int(unit), int(target))) is not False
                and self._every_target_bad(step, unit, but=int(target))):
            raise ValueError(f"cannot mark target {target} of unit {unit} at step {step} bad: "
                             f"every other legal target is marked bad, and a decision with "
                             f"every target bad says nothing about which is better; mark one "
                             f"good or leave one unmarked")
        return self._mark(step, unit, target, good)

    def _every_target_bad(self, step: int, unit: int, but: int = -1) -> bool:
        """Every legal target of the decision (``but`` one) is marked bad."""
        return all(self._marks.get((int(step), int(unit), int(k))) is False
                   for k in np.flatnonzero(self.legal(step, unit)) if k != but)

    def _mark(self, step: int, unit: int, target: int, good: bool) -> str:
        self._legal(step, unit, target, good)
        key = (int(step), int(unit), int(target))
        before = self._marks.get(key)
        if before is bool(good):
            del self._marks[key]
            outcome = "removed"
        else:
            self._marks[key] = bool(good)
            outcome = "added" if before is None else "moved"
        self._changes.append((key, bool(good), before))
        return outcome

    def undo(self) -> Undone | None:
        """Undo the last change: what it changed back, or ``None`` when there is nothing
        to undo."""
        if not self._changes:
            return None
        key, _good, before = self._changes.pop()
        undone = Undone(*key, was=self._marks.get(key), now=before)
        if before is None:
            self._marks.pop(key, None)
        else:
            self._marks[key] = before
        return undone

    @property
    def undo_log(self) -> list[Label]:
        """The marks (``mark`` calls) that ``undo`` can still revert, oldest first; replayed
        from no label they give ``labels``."""
        return [Label(*key, good=good) for key, good, _before in self._changes]

    def marks(self, step: int, unit: int) -> dict[int, bool]:
        """``{target: good}`` of one decision."""
        return {k[2]: v for k, v in self._marks.items() if k[:2] == (step, unit)}

    @property
    def labels(self) -> list[Label]:
        """The labels on the battle on screen, in scroll order (step, unit, target)."""
        return sorted(Label(*k, good=v) for k, v in self._marks.items())

    @property
    def n_labels(self) -> int:
        """How many labels the battle on screen holds."""
        return len(self._marks)

    def critique(self, recording: SimulationResult, *, rng: np.random.Generator,
                 labels_so_far: int = 0) -> CritiqueSet:
        """The person's labels of ``recording`` (the ``Critic`` protocol).

        The labelled decisions come in scroll order. ``rng`` and ``labels_so_far`` are
        not used (a person draws no random numbers and keeps no budget).

        Raises:
            ValueError: if ``recording`` is not the battle on screen.
        """
        if recording is not self.recording:
            raise ValueError("recording: not the battle shown to the person (HumanCritic.show)")
        T = self._decisions()
        rows = sorted({self._rows[k[:2]] for k in self._marks})
        plus = np.zeros((len(rows), T.mask.shape[1]), dtype=np.bool_)
        minus = np.zeros_like(plus)
        index = {r: i for i, r in enumerate(rows)}
        for (step, unit, target), good in self._marks.items():
            (plus if good else minus)[index[self._rows[(step, unit)]], target] = True
        return CritiqueSet(T.features[rows], T.mask[rows], plus, minus)

    def _shown(self) -> SimulationResult:
        if self.recording is None:
            raise ValueError("no battle on screen yet (HumanCritic.show)")
        return self.recording

    def _decisions(self) -> TrajectorySet:
        T = self._shown().trajectories
        assert T is not None, "show() admits recorded battles only"
        return T

    def _step(self, step: int) -> None:
        if not (_integer(step) and 0 <= step < self.steps):
            raise ValueError(f"step must be in 0..{self.steps - 1}; got {step!r}")

    def _legal(self, step: int, unit: int, target: int, good: bool = True) -> None:
        if not isinstance(good, bool | np.bool_):
            raise ValueError(f"a mark of target {target} of unit {unit} at step {step} must be "
                             f"good=True or good=False; got {good!r}")
        why = self.why_illegal(step, unit, target)
        if why is not None:
            raise ValueError(f"cannot mark target {target} of unit {unit} at step {step}: {why}")


def _integer(value: object) -> bool:
    """Whether ``value`` is an integer (a numpy one included) and not a bool."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def decision_labels(critiques: CritiqueSet, recording: SimulationResult) -> list[Label]:
    """The labels of ``critiques``, a critique of ``recording`` in scroll order, as ``Label`` s.

    Each critiqued state is matched to the first decision of the battle, at or after
    the previous match, with the same features and mask (how a ``SimulatedUser``'s
    critique is replayed by clicks).

    Raises:
        ValueError: if a critiqued state is not a decision of ``recording``.
    """
    T, decision_step, decision_unit = recorded_battle(recording)
    labels, start = [], 0
    for i in range(len(critiques)):
        for r in range(start, T.n_decisions):
            if (np.array_equal(T.mask[r], critiques.mask[i])
                    and np.array_equal(T.features[r], critiques.features[i])):
                break
        else:
            raise ValueError(f"critiques: state {i} is not a decision of the recording "
                             "(in scroll order)")
        step, unit = int(decision_step[r]), int(decision_unit[r])
        labels += [Label(step, unit, int(a), True) for a in np.flatnonzero(critiques.plus[i])]
        labels += [Label(step, unit, int(a), False) for a in np.flatnonzero(critiques.minus[i])]
        start = r + 1
    return labels
