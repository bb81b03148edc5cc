"""The two data sets of the paper: critiques ``C`` and practice trajectories ``T``.

Both are frozen dataclasses of read-only numpy arrays, validated when built.

``CritiqueSet`` (``M`` critiqued states, ``A`` actions, ``d`` features):

=========== ============ =====================================================
field       shape, dtype meaning
=========== ============ =====================================================
features    (M, A, d) f8 ``f(s_i, a)`` for every action of every state
mask        (M, A) bool  legal actions
plus        (M, A) bool  ``c+_i``: actions labelled good
minus       (M, A) bool  ``c-_i``: actions labelled bad
=========== ============ =====================================================

``TrajectorySet`` (``N`` decisions in ``J`` trajectories, ragged):

============== ============ ==================================================
field          shape, dtype meaning
============== ============ ==================================================
features       (N, A, d) f8 features of every decision, trajectories back to back
mask           (N, A) bool  legal actions
actions        (N,) i8      the action taken
behaviour_logp (N,) f8      ``log pi_theta_j(a|s)`` under the policy that acted
offsets        (J+1,) i8    trajectory ``j`` is decisions ``offsets[j]:offsets[j+1]``
returns        (J,) f8      total reward ``R_j`` of each trajectory
============== ============ ==================================================

Two optional fields, given together or not at all (``None``), say when each reward
came, for the per-decision estimator (``critique.importance``, ``"pdis"``):

=============== ============ =================================================
field           shape, dtype meaning
=============== ============ =================================================
decision_step   (N,) i8      the step ``t`` of each decision within its trajectory:
                             0 at the first decision, rising by 0 or 1 (every
                             step of a battle has a decision)
decision_reward (N,) f8      the reward of the step, on the step's last decision,
                             0 on its other decisions; a trajectory's rewards sum
                             to its return
=============== ============ =================================================

``simulate`` records both; a set built without them is valid for every estimator
but ``"pdis"``. ``concat`` keeps them when every set has them, and drops them
otherwise (``has_steps`` says which).

``save``/``load`` write and read one ``.npz`` file per set, atomically and
with a schema version (the format: ``critique.datafile``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, Self

import numpy as np

from critique.checks import integer
from critique.datafile import SCHEMA_VERSION, read_arrays, write_arrays

__all__ = ["SCHEMA_VERSION", "CritiqueSet", "StepSegments", "TrajectorySet"]


def _bool_field(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype != np.bool_:
        if arr.size and not (np.issubdtype(arr.dtype, np.integer) and np.isin(arr, (0, 1)).all()):
            raise ValueError(f"field {name!r} must be boolean (or 0/1); got dtype {arr.dtype}")
        arr = arr.astype(np.bool_)
    return arr


def _float_field(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"field {name!r} must be numeric; got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def _read_only(arr: np.ndarray) -> bool:
    """Whether nobody can write ``arr``'s memory through it or any array it views."""
    base: object = arr
    while isinstance(base, np.ndarray):
        if base.flags.writeable:
            return False
        base = base.base
    return base is None or isinstance(base, bytes)


def _freeze(obj: Any, **arrays: np.ndarray) -> None:
    for name, arr in arrays.items():
        arr = np.ascontiguousarray(arr)
        if not _read_only(arr):  # never freeze (or share) memory the caller can still write
            arr = arr.copy()
            arr.setflags(write=False)
        object.__setattr__(obj, name, arr)


def _check_features(kind: str, row: str, X: np.ndarray, mask: np.ndarray) -> None:
    if X.ndim != 3:
        raise ValueError(f"{kind}: field 'features' must have shape "
                         f"({'N' if row == 'decision' else 'M'}, A, d); "
                         f"got {X.shape}")
    for axis, what in ((2, "d = 0 features"), (1, "A = 0 actions")):
        if X.shape[axis] == 0:
            raise ValueError(f"{kind}: field 'features' has {what} (shape {X.shape}); "
                             "need at least 1")
    if mask.shape != X.shape[:2]:
        raise ValueError(f"{kind}: field 'mask' has shape {mask.shape}; expected {X.shape[:2]}")
    bad = ~np.isfinite(X)
    if bad.any():
        i, a, k = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(f"{kind}: field 'features' is not finite at {row} {i}, action {a}, "
                         f"feature {k} (value {X[i, a, k]})")
    empty = ~mask.any(axis=1)
    if empty.any():
        raise ValueError(f"{kind}: {row} {int(np.argmax(empty))} has no legal action")


class StepSegments(NamedTuple):
    """The steps of a ``TrajectorySet``'s trajectories (``TrajectorySet.step_segments``):
    segment ``g`` is decisions ``offsets[g]:offsets[g+1]``, step ``step[g]`` of
    trajectory ``trajectory[g]``."""

    offsets: np.ndarray
    """``(G+1,)`` where each segment's decisions begin, then ``N``."""
    trajectory: np.ndarray
    """``(G,)`` the trajectory of each segment."""
    step: np.ndarray
    """``(G,)`` its step within the trajectory."""
    behaviour_logp: np.ndarray
    """``(G,)`` the behaviour log-probability of its decisions."""
    reward: np.ndarray
    """``(G,)`` the step's reward."""


class _Saveable:
    """Atomic ``save``/``load`` shared by both data sets."""

    _fields: ClassVar[tuple[str, ...]]
    _optional: ClassVar[tuple[str, ...]] = ()  # fields that may be None (all or none)

    def _arrays(self) -> dict[str, np.ndarray]:
        """The set's arrays by name, optional ones only when present."""
        return {name: getattr(self, name) for name in (*self._fields, *self._optional)
                if getattr(self, name) is not None}

    def save(self, path: str | os.PathLike) -> Path:
        """Write this set to ``path`` (``.npz``) atomically; returns the path."""
        return write_arrays(path, type(self).__name__, self._arrays())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Self:
        """Read a set written by ``save``.

        Raises:
            FileNotFoundError: if ``path`` does not exist.
            ValueError: if ``path`` is not a regular file (a FIFO, a folder), or
                the file is truncated or corrupted, holds another kind of set,
                another schema version, or invalid arrays; the message names the path.
        """
        arrays = read_arrays(path, cls.__name__)
        missing = set(cls._fields) - set(arrays)
        if missing:
            raise ValueError(f"{path}: missing field(s) {sorted(missing)}")
        unknown = set(arrays) - {*cls._fields, *cls._optional}
        if unknown:
            raise ValueError(f"{path}: unknown field(s) {sorted(unknown)} (a {cls.__name__} "
                             f"holds {sorted({*cls._fields, *cls._optional})})")
        try:
            return cls(**{name: arrays[name] for name in (*cls._fields, *cls._optional)
                          if name in arrays})
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc

    @classmethod
    def _trusted(cls, **arrays: np.ndarray) -> Self:
        """Build from arrays derived from valid sets (concatenations, prefixes), unchecked."""
        obj = object.__new__(cls)
        for name in cls._optional:
            object.__setattr__(obj, name, None)
        for name in (*cls._fields, *(n for n in cls._optional if arrays.get(n) is not None)):
            arr = np.ascontiguousarray(arrays[name])
            if arr.flags.writeable:
                arr.setflags(write=False)  # fresh arrays from concatenate or a read-only view
            object.__setattr__(obj, name, arr)
        return obj

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        mine, theirs = self._arrays(), other._arrays()
        return mine.keys() == theirs.keys() and all(
            np.array_equal(mine[n], theirs[n]) for n in mine)

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class CritiqueSet(_Saveable):
    """Critique data ``C = {(s_i, c+_i, c-_i)}`` (see the module docstring for shapes).

    Raises:
        ValueError: on mismatched shapes, no features or actions (``d = 0`` or
            ``A = 0``), non-finite features, a state with no legal action, a
            label on a masked action, or an action in both ``plus`` and
            ``minus``; the message names the state and action.
    """

    features: np.ndarray
    mask: np.ndarray
    plus: np.ndarray
    minus: np.ndarray

    _fields: ClassVar[tuple[str, ...]] = ("features", "mask", "plus", "minus")

    def __post_init__(self) -> None:
        X = _float_field("features", self.features)
        mask, plus, minus = (_bool_field(n, getattr(self, n)) for n in ("mask", "plus", "minus"))
        _check_features("CritiqueSet", "state", X, mask)
        for name, arr in (("plus", plus), ("minus", minus)):
            if arr.shape != mask.shape:
                raise ValueError(f"CritiqueSet: field {name!r} has shape {arr.shape}; "
                                 f"expected {mask.shape}")
            bad = arr & ~mask
            if bad.any():
                i, a = (int(v) for v in np.argwhere(bad)[0])
                raise ValueError(f"CritiqueSet: state {i}, action {a}: labelled in {name!r} "
                                 "but the action is masked (illegal)")
        both = plus & minus
        if both.any():
            i, a = (int(v) for v in np.argwhere(both)[0])
            raise ValueError(f"CritiqueSet: state {i}, action {a} is in both 'plus' and 'minus'")
        _freeze(self, features=X, mask=mask, plus=plus, minus=minus)

    @classmethod
    def empty(cls, n_actions: int, n_features: int) -> CritiqueSet:
        """A set with no states, ``A = n_actions`` and ``d = n_features``."""
        z = np.zeros((0, n_actions), dtype=bool)
        return cls(np.zeros((0, n_actions, n_features)), z, z, z)

    def __len__(self) -> int:
        return self.features.shape[0]

    def __repr__(self) -> str:
        _, A, d = self.features.shape
        return (f"CritiqueSet({len(self)} states, {int(self.plus.sum())} good and "
                f"{int(self.minus.sum())} bad labels, A={A}, d={d})")

    @property
    def n_labels(self) -> int:
        """Total number of good and bad labels."""
        return int(self.plus.sum() + self.minus.sum())

    def subset(self, idx: Any) -> CritiqueSet:
        """The states selected by ``idx`` (indices, a slice or a boolean mask), in that order."""
        return CritiqueSet(*(getattr(self, n)[idx] for n in self._fields))

    def prefix(self, k: int) -> CritiqueSet:
        """The first ``k`` states (``0 <= k <= len``)."""
        return self.subset(slice(0, integer("k", k, 0, len(self))))

    @staticmethod
    def concat(sets: list[CritiqueSet]) -> CritiqueSet:
        """States of all ``sets`` back to back (at least one set, equal ``A`` and ``d``)."""
        if not sets:
            raise ValueError("concat needs at least one CritiqueSet")
        _same_shape(sets, CritiqueSet)
        return CritiqueSet._trusted(**{n: np.concatenate([getattr(s, n) for s in sets])
                                       for n in CritiqueSet._fields})


@dataclass(frozen=True, eq=False)
class TrajectorySet(_Saveable):
    """Practice trajectories ``T = {T_j}``, ragged (see the module docstring for shapes).

    Raises:
        ValueError: on mismatched shapes, no features or actions (``d = 0`` or
            ``A = 0``), non-finite values, bad offsets, a decision with no legal
            action, a masked action taken, or a trajectory whose behaviour
            log-probability ``log p_theta_j(T_j)`` (the sum over its decisions)
            overflows; for the steps, one of the two fields without the other, a
            step that does not start at 0 or rises by more than 1, a reward on a
            decision that is not its step's last, or rewards that do not sum to the
            return; the message names the decision, trajectory or field.
    """

    features: np.ndarray
    mask: np.ndarray
    actions: np.ndarray
    behaviour_logp: np.ndarray
    offsets: np.ndarray
    returns: np.ndarray
    decision_step: np.ndarray | None = None
    decision_reward: np.ndarray | None = None

    _fields: ClassVar[tuple[str, ...]] = (
        "features", "mask", "actions", "behaviour_logp", "offsets", "returns")
    _optional: ClassVar[tuple[str, ...]] = ("decision_step", "decision_reward")

    def __post_init__(self) -> None:
        X = _float_field("features", self.features)
        mask = _bool_field("mask", self.mask)
        _check_features("TrajectorySet", "decision", X, mask)
        N = X.shape[0]
        actions, offsets = np.asarray(self.actions), np.asarray(self.offsets)
        for name, arr in (("actions", actions), ("offsets", offsets)):
            if arr.size and not np.issubdtype(arr.dtype, np.integer):
                raise ValueError(f"TrajectorySet: field {name!r} must be integer; "
                                 f"got dtype {arr.dtype}")
        actions, offsets = actions.astype(np.int64), offsets.astype(np.int64)
        logp = _float_field("behaviour_logp", self.behaviour_logp)
        returns = _float_field("returns", self.returns)
        for name, arr, shape in (("actions", actions, (N,)), ("behaviour_logp", logp, (N,))):
            if arr.shape != shape:
                raise ValueError(f"TrajectorySet: field {name!r} has shape {arr.shape}; "
                                 f"expected {shape}")
        if offsets.ndim != 1:
            raise ValueError(f"TrajectorySet: field 'offsets' must be 1-d; got shape "
                             f"{offsets.shape}")
        if offsets.size < 1 or offsets[0] != 0 or offsets[-1] != N:
            raise ValueError(f"TrajectorySet: field 'offsets' must be 1-d, start at 0 and end "
                             f"at N = {N}; got {offsets[:3]}...{offsets[-3:]}")
        if (np.diff(offsets) < 0).any():
            j = int(np.argmax(np.diff(offsets) < 0))
            raise ValueError(f"TrajectorySet: field 'offsets' decreases at trajectory {j}")
        if returns.shape != (offsets.size - 1,):
            raise ValueError(f"TrajectorySet: field 'returns' has shape {returns.shape}; "
                             f"expected ({offsets.size - 1},) from 'offsets'")
        for name, arr in (("behaviour_logp", logp), ("returns", returns)):
            if not np.isfinite(arr).all():
                i = int(np.argmax(~np.isfinite(arr)))
                raise ValueError(f"TrajectorySet: field {name!r} is not finite at row {i}")
        if (logp > 1e-9).any():
            i = int(np.argmax(logp > 1e-9))
            raise ValueError(f"TrajectorySet: decision {i}: behaviour_logp {logp[i]} > 0")
        out = (actions < 0) | (actions >= mask.shape[1])
        if out.any():
            i = int(np.argmax(out))
            raise ValueError(f"TrajectorySet: decision {i}: action {actions[i]} out of range")
        illegal = ~mask[np.arange(N), actions]
        if illegal.any():
            i = int(np.argmax(illegal))
            raise ValueError(f"TrajectorySet: decision {i}: action {actions[i]} is masked")
        _freeze(self, features=X, mask=mask, actions=actions, behaviour_logp=logp,
                offsets=offsets, returns=returns)
        total = self.behaviour_logp_total
        if not np.isfinite(total).all():
            j = int(np.argmax(~np.isfinite(total)))
            raise ValueError(f"TrajectorySet: trajectory {j}: the sum of field 'behaviour_logp' "
                             f"over its decisions overflows ({total[j]})")
        if self.decision_step is None and self.decision_reward is None:
            return
        if self.decision_step is None or self.decision_reward is None:
            given, missing = (("decision_step", "decision_reward") if self.decision_reward is None
                              else ("decision_reward", "decision_step"))
            raise ValueError(f"TrajectorySet: field {given!r} is given without {missing!r}; "
                             "give both or neither")
        step = np.asarray(self.decision_step)
        if step.size and not np.issubdtype(step.dtype, np.integer):
            raise ValueError(f"TrajectorySet: field 'decision_step' must be integer; "
                             f"got dtype {step.dtype}")
        step = step.astype(np.int64)
        reward = _float_field("decision_reward", self.decision_reward)
        for name, arr in (("decision_step", step), ("decision_reward", reward)):
            if arr.shape != (N,):
                raise ValueError(f"TrajectorySet: field {name!r} has shape {arr.shape}; "
                                 f"expected ({N},)")
        if not np.isfinite(reward).all():
            i = int(np.argmax(~np.isfinite(reward)))
            raise ValueError(f"TrajectorySet: field 'decision_reward' is not finite at row {i}")
        first = np.zeros(N, bool)
        first[offsets[:-1][np.diff(offsets) > 0]] = True
        rise = np.diff(step, prepend=0)
        bad = np.flatnonzero((first & (step != 0)) | (~first & (rise != 0) & (rise != 1)))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"TrajectorySet: decision {i}: field 'decision_step' is {step[i]}"
                             + (" at the first decision of its trajectory (must be 0)" if first[i]
                                else f" after {step[i - 1]} (must rise by 0 or 1)"))
        last = np.ones(N, bool)  # the last decision of its step
        last[:-1] = first[1:] | (rise[1:] != 0)
        stray = np.flatnonzero(~last & (reward != 0))
        if stray.size:
            i = int(stray[0])
            raise ValueError(f"TrajectorySet: decision {i}: field 'decision_reward' is "
                             f"{reward[i]} but the decision is not the last of its step "
                             f"({step[i]}); a step's reward goes on its last decision")
        sums = np.bincount(self.trajectory_index, reward, minlength=len(self))
        off = ~np.isclose(sums, returns, rtol=1e-9, atol=1e-9)
        if off.any():
            j = int(np.argmax(off))
            raise ValueError(f"TrajectorySet: trajectory {j}: field 'decision_reward' sums to "
                             f"{sums[j]}, not to its return {returns[j]}")
        _freeze(self, decision_step=step, decision_reward=reward)

    @classmethod
    def empty(cls, n_actions: int, n_features: int, steps: bool = True) -> TrajectorySet:
        """A set with no trajectories (with empty ``decision_step`` and
        ``decision_reward`` if ``steps``, so that a concatenation keeps the steps)."""
        step_fields = (np.zeros(0, np.int64), np.zeros(0)) if steps else ()
        return cls(np.zeros((0, n_actions, n_features)), np.zeros((0, n_actions), bool),
                   np.zeros(0, np.int64), np.zeros(0), np.zeros(1, np.int64), np.zeros(0),
                   *step_fields)

    def __len__(self) -> int:
        return self.returns.shape[0]

    def __repr__(self) -> str:
        _, A, d = self.features.shape
        return (f"TrajectorySet({len(self)} trajectories, {self.n_decisions} decisions, "
                f"A={A}, d={d})")

    @property
    def n_decisions(self) -> int:
        """Total number of decisions ``N``."""
        return self.features.shape[0]

    @property
    def has_steps(self) -> bool:
        """Whether the set holds ``decision_step`` and ``decision_reward``."""
        return self.decision_step is not None

    @property
    def lengths(self) -> np.ndarray:
        """``(J,)`` number of decisions of each trajectory."""
        return np.diff(self.offsets)

    @cached_property
    def trajectory_index(self) -> np.ndarray:
        """``(N,)`` the trajectory each decision belongs to."""
        return np.repeat(np.arange(len(self)), self.lengths)

    @cached_property
    def step_segments(self) -> StepSegments:
        """Every step of every trajectory, in order, as a segment of its decisions.

        Raises:
            ValueError: if the set has no ``decision_step`` (``has_steps`` is False).
        """
        if self.decision_step is None or self.decision_reward is None:
            raise ValueError("this TrajectorySet has no decision_step and decision_reward "
                             "(record its battles with simulate, which stores both)")
        N = self.n_decisions
        starts = np.ones(N, bool)
        starts[1:] = (np.diff(self.decision_step) != 0) | (np.diff(self.trajectory_index) != 0)
        begin = np.flatnonzero(starts)
        sums = (np.add.reduceat(self.behaviour_logp, begin), np.add.reduceat(
            self.decision_reward, begin)) if N else (np.zeros(0), np.zeros(0))
        parts = StepSegments(np.append(begin, N).astype(np.int64), self.trajectory_index[begin],
                             self.decision_step[begin], *sums)
        for arr in parts:
            arr.setflags(write=False)
        return parts

    @cached_property
    def behaviour_logp_total(self) -> np.ndarray:
        """``(J,)`` ``log p_theta_j(T_j)``: the behaviour log-probability of each trajectory."""
        return np.bincount(self.trajectory_index, self.behaviour_logp, minlength=len(self))

    def subset(self, idx: Any) -> TrajectorySet:
        """The trajectories selected by ``idx`` (indices, a slice or a boolean mask)."""
        sel = np.arange(len(self))[idx]
        return TrajectorySet.concat([self._one(j) for j in np.atleast_1d(sel)], like=self)

    def prefix(self, k: int) -> TrajectorySet:
        """The first ``k`` trajectories (``0 <= k <= len``)."""
        k = integer("k", k, 0, len(self))
        return self._decisions(0, int(self.offsets[k]), self.offsets[: k + 1],
                               self.returns[:k])

    def suffix(self, k: int) -> TrajectorySet:
        """The trajectories after the first ``k`` (the set itself for ``k = 0``;
        ``0 <= k <= len``)."""
        k = integer("k", k, 0, len(self))
        if k == 0:
            return self
        lo = int(self.offsets[k])
        return self._decisions(lo, self.n_decisions, self.offsets[k:] - lo, self.returns[k:])

    def _one(self, j: int) -> TrajectorySet:
        lo, hi = int(self.offsets[j]), int(self.offsets[j + 1])
        return self._decisions(lo, hi, np.array([0, hi - lo]), self.returns[j: j + 1])

    def _decisions(self, lo: int, hi: int, offsets: np.ndarray,
                   returns: np.ndarray) -> TrajectorySet:
        """Decisions ``lo:hi`` as whole trajectories with ``offsets`` and ``returns``."""
        steps = {n: getattr(self, n)[lo:hi] for n in self._optional
                 if getattr(self, n) is not None}
        return TrajectorySet(self.features[lo:hi], self.mask[lo:hi], self.actions[lo:hi],
                             self.behaviour_logp[lo:hi], offsets, returns, **steps)

    @staticmethod
    def concat(sets: list[TrajectorySet], like: TrajectorySet | None = None) -> TrajectorySet:
        """Trajectories of all ``sets`` back to back, with ``decision_step`` and
        ``decision_reward`` if every set has them (``None`` otherwise).

        Args:
            sets: the sets, all with equal ``A`` and ``d``.
            like: gives ``A``, ``d`` and whether there are steps when ``sets`` is empty.
        """
        if not sets:
            if like is None:
                raise ValueError("concat needs at least one TrajectorySet (or like=)")
            return TrajectorySet.empty(like.features.shape[1], like.features.shape[2],
                                       like.has_steps)
        _same_shape(sets, TrajectorySet)
        starts = np.cumsum([0] + [s.n_decisions for s in sets[:-1]])
        shifted = [s.offsets[1:] + st for s, st in zip(sets, starts, strict=True)]
        offsets = np.concatenate([np.zeros(1, np.int64), *shifted])
        names = ["features", "mask", "actions", "behaviour_logp", "returns"]
        if all(s.has_steps for s in sets):
            names += TrajectorySet._optional
        cat = {n: np.concatenate([getattr(s, n) for s in sets]) for n in names}
        return TrajectorySet._trusted(offsets=offsets, **cat)



def _same_shape(sets: Sequence[Any], cls: type[CritiqueSet] | type[TrajectorySet]) -> None:
    """Raise unless every item of ``sets`` is a ``cls`` with the first one's ``(A, d)``."""
    shape = None
    for i, s in enumerate(sets):
        if not isinstance(s, cls):
            raise ValueError(f"concat: item {i} is a {type(s).__name__}, not a {cls.__name__}")
        shape = s.features.shape[1:] if shape is None else shape
        if s.features.shape[1:] != shape:
            raise ValueError(f"concat: {cls.__name__} {i} has (A, d) = {s.features.shape[1:]}; "
                             f"the first has {shape}")
