"""Friendly-side policies for :func:`critique.battle.run`: log-linear, built-in, focus fire.

A policy is a callable ``policy(state, X, mask, uniforms) -> (actions, logp)``:

* ``state``: the :class:`~critique.battle.state.BattleState` of ``B`` battles,
* ``X`` ``(B, 5, 10, 27)`` features and ``mask`` ``(B, 5, 10)`` legal targets,
* ``uniforms`` ``(B, 5)`` floats in [0, 1), one per friendly slot, drawn from each
  battle's own stream (so a battle's actions never depend on the other battles),

and returns ``actions`` ``(B, 5)`` int64 (ignored where the mask row is empty) and
``logp`` ``(B, 5)`` float64, the log-probability of each action under the policy
(0 for the deterministic reference policies).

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

from collections.abc import Callable

import numpy as np

from critique.battle import ai
from critique.battle.state import SIDE, BattleState
from critique.softmax import inverse_cdf, log_probs, log_softmax, row_dots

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

    def policy(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray]:
        B, S = X.shape[:2]
        actions = np.zeros((B, S), dtype=np.int64)
        logp = np.zeros((B, S))
        rows = np.any(mask, axis=-1)
        if rows.any():
            if scaled.ndim == 1:
                lp = _log_probs(scaled, X, mask, rows)
            else:
                if len(scaled) != B:
                    raise ValueError(f"theta has {len(scaled)} rows for a batch of {B} battles")
                z = np.einsum("nad,nd->na", X[rows], scaled[np.nonzero(rows)[0]])
                lp = log_softmax(np.where(mask[rows], z, -np.inf))
            a = inverse_cdf(np.exp(lp), mask[rows], uniforms[rows])
            actions[rows] = a
            logp[rows] = lp[np.arange(len(a)), a]
        return actions, logp

    return policy


def _log_probs(theta: np.ndarray, X: np.ndarray, mask: np.ndarray, rows: np.ndarray,
               ) -> np.ndarray:
    """``log_probs(theta, X[rows], mask[rows])`` without copying the rows' features.

    The logits are the same compiled dot products (:func:`critique.softmax.row_dots`
    computes each row alone, skipping masked ones), so the result is bit for bit
    that of :func:`critique.softmax.log_probs`; anything it would reject (a
    non-finite ``theta`` or legal logit) goes to it, for its error message.
    """
    z = row_dots(X, theta, mask)[rows]
    m = mask[rows]
    if not np.isfinite(z[m]).all() or not np.isfinite(theta).all():
        return log_probs(theta, X[rows], m)
    return log_softmax(z)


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
