"""Compiled loops (numba) over the features, for the objectives.

* ``row_dots``: the logits, ``-inf`` on masked actions (``critique.policy``); it lives
  in the leaf module ``critique.softmax``, which the simulator shares.
* ``weighted_row_sum``: ``sum_i G_i X_i``, skipping rows with ``G_i == 0`` (the
  critique losses' gradient, and the utility's ``sum_j c_j S_j``).
* ``trajectory_scores``: for each practice trajectory ``T_j``, ``log p_theta(T_j)``
  and its score ``S_j = grad log p_theta(T_j)``, in one pass over the features
  (the trajectory utility).

``trajectory_scores`` reads each decision's features once: its logits, their
maximum, the exponentials, their total, the log-probability of the action taken
and ``S_j += f(s_n, a_n) - sum_a pi(a|s_n) f(s_n, a)`` are all formed while the
decision's ten feature rows are in the cache. The utility's gradient
``sum_j c_j S_j`` then needs no second pass whatever the coefficients ``c_j``
(before, a second pass read the features again for every trajectory whose
coefficient was not negligible: 60% of them in Table 1's fits, although the
effective sample size was about 1). The pass is bound by reading the features
(Table 1's largest sets hold 100 trajectories, 18,000 decisions and 40 MB of
features); ``make bench`` measures it against a plain read.

Threads: the trajectories are shared among numba's threads (``numba.prange``); each
trajectory's sums are formed by one thread, in decision order, and nothing is
summed across threads, so the results are bit-identical for any number of threads
(``numba.set_num_threads``; the process pool's workers run with one).

Floating point: the 27-term dot products may be reordered by the compiler
(``fastmath`` reassociation, so that it can use SIMD), the same way in every call;
the other sums add in order. All are deterministic: the same inputs give
bit-identical outputs on every run and in every process of a machine. They agree
with numpy's formulas to rounding (``tests/test_kernels.py``), and with the
two-pass implementation they replaced (``tests/objectives_reference.py``). Compiled
code is cached on disk beside the module (numba's ``cache=True``), so only the first
process on a machine pays the compilation (a few seconds).
"""

from __future__ import annotations

import numba
import numpy as np

from critique.jit import stamp_cache
from critique.softmax import row_dots  # the logits pass, shared with the simulator

__all__ = ["row_dots", "trajectory_scores", "weighted_row_sum"]

_FAST = {"reassoc", "contract"}  # no "nnan"/"ninf": an overflowing logit must stay visible


@numba.njit(cache=True, nogil=True)
def _weighted_row_sum(G, X):  # pragma: no cover - compiled
    R, d = X.shape
    acc = np.zeros(d)
    for r in range(R):
        c = G[r]
        if c != 0.0:
            for k in range(d):
                acc[k] += c * X[r, k]
    return acc


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _one_trajectory(X, theta, mask, actions, lo, hi, z, m, s):  # pragma: no cover - compiled
    """``log p_theta`` of decisions ``lo:hi``; their score summed into ``s`` (d,).

    ``z`` (A,) and ``m`` (d,) are scratch space: the logits, and
    ``sum_a exp(z_a - max z) f(s, a)``."""
    A, d = X.shape[1], X.shape[2]
    logp = 0.0
    for k in range(d):
        s[k] = 0.0
    for n in range(lo, hi):
        top = -np.inf
        for a in range(A):
            if mask[n, a]:
                acc = 0.0
                for k in range(d):
                    acc += X[n, a, k] * theta[k]
                z[a] = acc
                top = max(top, acc)
        for k in range(d):
            m[k] = 0.0
        total = 0.0
        for a in range(A):
            if mask[n, a]:
                e = np.exp(z[a] - top)
                total += e
                for k in range(d):
                    m[k] += e * X[n, a, k]
        b = actions[n]
        logp += (z[b] - top) - np.log(total)
        for k in range(d):
            s[k] += X[n, b, k] - m[k] / total
    return logp


@numba.njit(cache=True, nogil=True, parallel=True)
def _trajectory_scores(X, theta, mask, actions, offsets):  # pragma: no cover - compiled
    A, d = X.shape[1], X.shape[2]
    J = offsets.size - 1
    logp = np.empty(J)
    score = np.empty((J, d))
    for j in numba.prange(J):  # one thread per trajectory: no sum crosses threads
        z, m = np.empty(A), np.empty(d)
        logp[j] = _one_trajectory(X, theta, mask, actions, offsets[j], offsets[j + 1],
                                  z, m, score[j])
    return logp, score


for _kernel in (_weighted_row_sum, _one_trajectory, _trajectory_scores):
    stamp_cache(_kernel)  # numba's cache checks only this file (critique.jit)


def _check_theta(X: np.ndarray, theta: np.ndarray) -> None:
    if np.shape(theta) != X.shape[-1:]:
        raise ValueError(f"theta has shape {np.shape(theta)}; expected {X.shape[-1:]} to match X")


def _rows(X: np.ndarray) -> np.ndarray:
    X = np.ascontiguousarray(X, dtype=np.float64)
    return X.reshape(-1, X.shape[-1])


def trajectory_scores(
    X: np.ndarray, theta: np.ndarray, mask: np.ndarray, actions: np.ndarray,
    offsets: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``log p_theta(T_j)`` and ``grad log p_theta(T_j)`` of each trajectory, one pass.

    With ``pi(a|s_n)`` the softmax of the logits ``theta . f(s_n, a)`` over the legal
    actions, trajectory ``j`` (decisions ``offsets[j]:offsets[j+1]``) has
    ``log p = sum_n log pi(a_n|s_n)`` and score
    ``S_j = sum_n (f(s_n, a_n) - sum_a pi(a|s_n) f(s_n, a))``. Masked features are
    not read. A logit that overflows makes that trajectory's ``log p`` NaN (the
    caller names it); a logit of ``-inf`` is a probability of 0.

    Args:
        X: ``(N, A, d)`` features.
        theta: ``(d,)`` parameters.
        mask: ``(N, A)`` legal actions, at least one per decision (not checked here:
            ``TrajectorySet`` checks it).
        actions: ``(N,)`` the action taken at each decision (legal).
        offsets: ``(J + 1,)`` rising from 0 to ``N``.

    Returns:
        ``logp (J,)`` and ``S (J, d)``.
    """
    if X.ndim != 3:
        raise ValueError(f"X must be (N, A, d); got shape {X.shape}")
    _check_theta(X, theta)
    N, A = X.shape[:2]
    actions, offsets = np.asarray(actions), np.asarray(offsets)
    if mask.shape != (N, A) or actions.shape != (N,):
        raise ValueError(f"mask {mask.shape} and actions {actions.shape} must match X {X.shape}")
    if offsets.ndim != 1 or offsets.size < 1 or offsets[0] != 0 or offsets[-1] != N or (
            np.diff(offsets) < 0).any():
        raise ValueError(f"offsets must rise from 0 to N = {N}; got {offsets}")
    if N and not (0 <= actions.min() and actions.max() < A):
        raise ValueError(f"actions must be in [0, {A}); got {actions.min()}..{actions.max()}")
    return _trajectory_scores(
        np.ascontiguousarray(X, dtype=np.float64), np.ascontiguousarray(theta, dtype=np.float64),
        np.ascontiguousarray(mask, dtype=bool), np.ascontiguousarray(actions, dtype=np.int64),
        np.ascontiguousarray(offsets, dtype=np.int64))


def weighted_row_sum(G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``sum_i G_i X_i``: ``G (...)`` and ``X (..., d)`` give ``(d,)``.

    Rows with ``G_i == 0`` are skipped (they add exactly nothing); the others are
    added in order.
    """
    if G.shape != X.shape[:-1]:
        raise ValueError(f"G has shape {G.shape}; expected {X.shape[:-1]} to match X")
    return _weighted_row_sum(np.ascontiguousarray(G, dtype=np.float64).ravel(), _rows(X))
