"""Friendly-side policies for :func:`critique.battle.run`: log-linear, built-in, focus fire.

A policy is a callable ``policy(state, X, mask, uniforms) -> (actions, logp)``:

* ``state``: the :class:`~critique.battle.state.BattleState` of ``B`` battles,
* ``X`` ``(B, 5, 10, 27)`` features and ``mask`` ``(B, 5, 10)`` legal targets,
* ``uniforms`` ``(B, 5)`` floats in [0, 1), one per friendly slot, drawn from each
  battle's own stream (so a battle's actions never depend on the other battles),

and returns ``actions`` ``(B, 5)`` int64 (ignored where the mask row is empty) and
``logp`` ``(B, 5)`` float64, the log-probability of each action under the policy
(0 for the deterministic reference policies).
It must not modify its arguments: :func:`critique.battle.run` replays a recorded
batch from its start with the recorded actions to write its recording.

The reference policies of the paper's premise:

* ``log_linear(np.zeros(27))``: uniform random over legal targets,
* ``builtin``: the game's default behaviour driving the friendly side
  (:func:`critique.battle.ai.builtin_actions`),
* ``focus_fire``: a hand-written expert that concentrates the team's attacks.
  Before contact (no enemy within distance 6 of any friend) every friend heads
  for the enemy nearest to it by squared distance, so the team arrives in
  formation. After contact every friend attacks the *team target*, the living
  enemy with the lowest HP (ties: smallest summed tile distance to the living
  friends, then lowest slot), except that a friend with an enemy on a
  neighbouring tile attacks the weakest such enemy (reachable now) instead of
  walking away from it.
* ``focus_fire_naive``: the literal rule, every friend attacks the team target
  at all times (from the first decision on). It crowds the friends around one
  enemy and loses on ``map1`` (see ``docs/battle.md``); kept as an ablation.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from critique.battle import ai
from critique.battle.features import N_FEATURES
from critique.battle.state import SIDE, BattleState
from critique.jit import lazy_njit
from critique.softmax import log_probs, log_softmax, row_dots

__all__ = ["Policy", "builtin", "focus_fire", "focus_fire_actions", "focus_fire_naive",
           "log_linear"]

_NONE = np.iinfo(np.int64).max

Policy = Callable[[BattleState, np.ndarray, np.ndarray, np.ndarray],
                  tuple[np.ndarray, np.ndarray]]


def log_linear(theta: np.ndarray, temperature: float | np.ndarray = 1.0) -> Policy:
    """The paper's shared log-linear policy ``pi(k | s, u) ∝ exp(f(s, u, k) . theta / T)``.

    Every living friendly unit draws its target by inverse CDF on its uniform,
    the same rule as :func:`critique.policy.sample`, from the log-softmax of the
    masked logits at ``theta / temperature``.

    Args:
        theta: ``(27,)`` parameters shared by every battle, or ``(B, 27)``: one row
            per battle of the batch the policy is called on (``B`` must then be
            that batch).
        temperature: positive; the logits are divided by it (a scalar, or ``(B,)``
            with a 2-d ``theta``).

    Returns:
        A :data:`Policy`.
    """
    theta = np.asarray(theta, dtype=np.float64)
    temperature = np.asarray(temperature, dtype=np.float64)
    if not (np.isfinite(temperature).all() and (temperature > 0).all()):
        raise ValueError(f"temperature must be positive and finite; got {temperature}")
    if theta.ndim == 2:
        scaled = theta / temperature.reshape(-1, 1) if temperature.ndim else theta / temperature
    elif temperature.ndim == 0:
        scaled = theta / temperature
    else:
        raise ValueError("a temperature per battle needs a theta per battle (B, 27)")
    return LogLinear(scaled)


class LogLinear:
    """The :data:`Policy` made by :func:`log_linear`, at ``theta / temperature`` = ``scaled``.

    Called with the features, it samples from them. :meth:`act` computes the
    features itself, a chunk of battles at a time, and gives the same actions
    bit for bit (:func:`critique.battle.run` uses it).
    """

    CHUNK = 16  # battles whose features are in the scratch at once

    def __init__(self, scaled: np.ndarray) -> None:
        self.scaled = scaled
        self._finite = bool(np.isfinite(scaled).all())

    def __call__(self, state: BattleState, X: np.ndarray, mask: np.ndarray,
                 uniforms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        B, S, A = mask.shape
        scaled = self.scaled
        legal = np.ascontiguousarray(mask, dtype=bool).reshape(B * S, A)
        rows = _legal_rows(legal)  # flat (battle, slot) indices of the decisions, in order
        if not len(rows):
            return np.zeros((B, S), dtype=np.int64), np.zeros((B, S))
        if scaled.ndim == 1:
            lp = _log_probs(scaled, X, mask, rows)
        else:
            if len(scaled) != B:
                raise ValueError(f"theta has {len(scaled)} rows for a batch of {B} battles")
            if scaled.shape[1] != X.shape[-1]:
                raise ValueError(f"theta has shape {scaled.shape}; expected ({B}, "
                                 f"{X.shape[-1]}) to match X")
            if not self._finite:
                bad = np.argwhere(~np.isfinite(scaled))[0]
                raise ValueError(f"theta (over temperature) is not finite at battle {bad[0]}, "
                                 f"component {bad[1]}")
            z = np.einsum("nad,nd->na", X.reshape(B * S, A, -1)[rows], scaled[rows // S])
            overflow = legal[rows] & ~np.isfinite(z)
            if overflow.any():  # NaN features, or a logit beyond float64
                n, a = np.argwhere(overflow)[0]
                raise ValueError(f"battle {rows[n] // S}, unit {rows[n] % S}, action {a}: the "
                                 f"logit theta . f is not finite ({z[n, a]})")
            lp = log_softmax(np.where(legal[rows], z, -np.inf))
        return self._sample(lp, legal[rows], uniforms, rows, B, S)

    def act(self, state: BattleState, uniforms: np.ndarray,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(actions, logp, decisions)`` of the policy on ``state``, features included.

        ``actions`` and ``logp`` are those of calling the policy with
        ``critique.battle.features(state)``; ``decisions`` ``(B,)`` counts each battle's
        friendly units with a legal target. None for a per-battle ``theta`` (2-d), and
        when ``theta`` has the wrong size or it or a legal logit is not finite (the call
        then raises its error).
        """
        if self.scaled.shape != (N_FEATURES,) or not self._finite:
            return None
        from critique.battle import _kernels  # numba and the compiled loops, on first use

        B, S, A = state.batch, SIDE, 2 * SIDE
        C = min(self.CHUNK, B)
        shifted, legal = np.empty((B * S, A)), np.empty((B * S, A), dtype=bool)
        rows, decisions = np.empty(B * S, dtype=np.int64), np.empty(B, dtype=np.int64)
        diag = max(math.isqrt((state.width - 1) ** 2 + (state.height - 1) ** 2), 1)
        n, finite = _kernels.log_linear_logits(
            state.pos, state.hp, state.alive, state.target, state.mode, state.done,
            float(diag), self.scaled, np.empty((C, S, A, N_FEATURES)),
            np.empty((C, S, A), dtype=bool), shifted, legal, rows, decisions)
        if not finite:
            return None
        shifted = shifted[:n]
        lp = shifted - np.log(np.exp(shifted).sum(axis=1, keepdims=True))  # log_softmax
        return (*self._sample(lp, legal[:n], uniforms, rows[:n], B, S), decisions)

    @staticmethod
    def _sample(lp: np.ndarray, legal: np.ndarray, uniforms: np.ndarray, rows: np.ndarray,
                B: int, S: int) -> tuple[np.ndarray, np.ndarray]:
        actions, logp = np.zeros((B, S), dtype=np.int64), np.zeros((B, S))
        _sample(np.exp(lp), lp, legal, np.asarray(uniforms, dtype=np.float64), rows, S,
                actions.reshape(-1), logp.reshape(-1))
        return actions, logp


def _log_probs(theta: np.ndarray, X: np.ndarray, mask: np.ndarray, rows: np.ndarray,
               ) -> np.ndarray:
    """``log_probs(theta, X[rows], mask[rows])`` without copying the rows' features.

    ``rows`` is a boolean ``(B, 5)`` selection or the flat indices of the selected
    ``(battle, slot)`` rows, in order. The logits are the same compiled dot products
    (:func:`critique.softmax.row_dots` computes each row alone, skipping masked
    ones), so the result is bit for bit that of :func:`critique.softmax.log_probs`;
    anything it would reject (a non-finite ``theta`` or legal logit) goes to it, for
    its error message.
    """
    legal = np.ascontiguousarray(mask, dtype=bool).reshape(-1, mask.shape[-1])
    if rows.dtype == np.bool_:
        rows = np.flatnonzero(rows)
    z = row_dots(X, theta, mask).reshape(legal.shape)
    zr, finite = _gather(z, legal, rows)
    if not finite or not np.isfinite(theta).all():
        return log_probs(theta, X.reshape(*legal.shape, -1)[rows], legal[rows])
    return log_softmax(zr)


@lazy_njit(cache=True, nogil=True)
def _legal_rows(legal):  # pragma: no cover - compiled
    """Indices of the rows of ``legal`` ``(R, A)`` with a legal action, in order."""
    R, A = legal.shape
    rows = np.empty(R, dtype=np.int64)
    n = 0
    for r in range(R):
        for k in range(A):
            if legal[r, k]:
                rows[n] = r
                n += 1
                break
    return rows[:n]


@lazy_njit(cache=True, nogil=True)
def _gather(z, legal, rows):  # pragma: no cover - compiled
    """``z[rows]`` and whether every legal logit of those rows is finite."""
    A = z.shape[1]
    out = np.empty((len(rows), A))
    finite = True
    for i in range(len(rows)):
        for k in range(A):
            v = z[rows[i], k]
            out[i, k] = v
            if legal[rows[i], k] and not math.isfinite(v):
                finite = False
    return out, finite


@lazy_njit(cache=True, nogil=True)
def _sample(p, lp, legal, uniforms, rows, S, actions, logp):  # pragma: no cover - compiled
    """:func:`critique.softmax.inverse_cdf` of each row, written to its (battle, slot).

    Row ``i`` (probabilities ``p[i]``, log-probabilities ``lp[i]``, mask ``legal[i]``)
    is decision ``rows[i]`` (battle ``rows[i] // S``, slot ``rows[i] % S``):
    the cumulative sums are accumulated left to right as ``np.cumsum`` does, so the
    comparisons with ``u * cdf[-1]`` are the same; ``logp`` gets ``lp[i, action]``.
    """
    A = p.shape[1]
    cdf = np.empty(A)
    for i in range(len(rows)):
        r = rows[i]
        c = p[i, 0]
        cdf[0] = c
        for k in range(1, A):
            c += p[i, k]
            cdf[k] = c
        threshold = uniforms[r // S, r % S] * cdf[A - 1]
        a = 0
        for k in range(A):
            if cdf[k] <= threshold:
                a += 1
        last = A - 1  # the last legal action (A - 1 if none, as np.argmax of all False)
        for k in range(A - 1, -1, -1):
            if legal[i, k]:
                last = k
                break
        a = min(a, last)
        actions[r] = a
        logp[r] = lp[i, a]


def builtin(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
            ) -> tuple[np.ndarray, np.ndarray]:
    """The built-in behaviour for the friendly side (deterministic, ``logp = 0``)."""
    return ai.builtin_actions(state), np.zeros(mask.shape[:2])


def focus_fire_actions(state: BattleState, *, naive: bool = False) -> np.ndarray:
    """``(B, 5)`` targets of the focus-fire expert (module docstring); ``-1`` if no enemy lives.

    Args:
        state: the battles.
        naive: the literal rule (team target only) instead of the expert.
    """
    alive_f, alive_e = state.alive[:, :SIDE], state.alive[:, SIDE:]
    d = state.pos[:, :SIDE, None, :] - state.pos[:, None, SIDE:, :]  # (B, 5 friends, 5 enemies)
    d2 = (d * d).sum(-1)
    dist = ai.isqrt(d2)
    live = alive_f[:, :, None] & alive_e[:, None, :]
    slot = np.arange(SIDE)
    total = (dist * alive_f[:, :, None]).sum(1)  # (B, 5 enemies)
    team = np.where(alive_e, (state.hp[:, SIDE:] * 4096 + total) * 16 + slot, _NONE).argmin(1)
    if naive:
        return np.where(alive_f & np.any(alive_e, axis=1)[:, None], SIDE + team[:, None], -1)
    ahead = np.where(live, d2 * 16 + slot, _NONE).argmin(2)  # (B, 5) nearest by squared distance
    contact = ((dist <= ai.REACT_ENEMY) & live).any((1, 2))
    choice = np.where(contact[:, None], team[:, None], ahead)
    adjacent = np.where((dist <= 1) & live, state.hp[:, None, SIDE:] * 16 + slot, _NONE)
    choice = np.where((adjacent < _NONE).any(2), adjacent.argmin(2), choice)
    return np.where(alive_f & np.any(alive_e, axis=1)[:, None], SIDE + choice, -1)


def focus_fire(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray]:
    """The focus-fire expert as a :data:`Policy` (deterministic, ``logp = 0``)."""
    return focus_fire_actions(state), np.zeros(mask.shape[:2])


def focus_fire_naive(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The literal focus-fire rule as a :data:`Policy` (deterministic, ``logp = 0``)."""
    return focus_fire_actions(state, naive=True), np.zeros(mask.shape[:2])
