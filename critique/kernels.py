"""Compiled loops (numba) for the two passes over the features that every objective makes.

An objective evaluation reads the ``(N, A, d)`` features twice: once for the
logits ``z = X . theta`` and once for the gradient ``sum_{n,a} G_na X_na`` (see
``critique.objectives``). For the tall, narrow matrices of this project
(``N * A`` rows of ``d = 27``) these loops are faster than numpy's BLAS
matrix-vector product (1.6-1.8 against 2.5 ms for 43 MB of features, ``make
bench``), and neither reads the features of masked actions.

* ``row_dots``: the logits, ``-inf`` on masked actions (``critique.policy``); it lives
  in the leaf module ``critique.softmax``, which the simulator shares.
* ``shifted_logits``: the logits shifted by their maximum per state, for a
  softmax (the trajectory utility), with a chosen value on masked actions.
* ``weighted_row_sum``: ``sum_i G_i X_i``, skipping rows with ``G_i == 0`` (the
  critique losses).
* ``score_sum``: ``sum_j c_j grad log p_theta(T_j)`` for trajectories, built from
  the softmax's exponentials; it skips whole trajectories with ``c_j == 0``
  (those whose importance weight has collapsed), so that its cost falls with the
  effective sample size.

The exponentials are numpy's (vectorised; a compiled loop would call ``exp``
one value at a time, three times slower). Numpy's vectorised ``exp`` is itself
three times slower on blocks that hold ``-inf`` or values that underflow, so
the utility exponentiates finite values only.

Floating point: the dot products of ``row_dots`` and ``shifted_logits`` let the
compiler reorder each 27-term sum (``fastmath`` reassociation, so that it can use
SIMD); the sums of ``weighted_row_sum`` and ``score_sum`` add the rows in order.
All are deterministic: the same inputs give bit-identical outputs on every run
and in every process of a machine. They agree with numpy's products to rounding
(``tests/test_kernels.py``). Compiled code is cached on disk beside the module
(numba's ``cache=True``), so only the first process on a machine pays the
compilation (about a second per function).
"""

from __future__ import annotations

import numba
import numpy as np

from critique.softmax import row_dots  # the logits pass, shared with the simulator

__all__ = ["row_dots", "score_sum", "shifted_logits", "weighted_row_sum"]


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


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _shifted_logits(X, theta, mask, fill):  # pragma: no cover - compiled
    N, A, d = X.shape
    z = np.empty((N, A))
    for n in range(N):
        t = -np.inf
        for a in range(A):
            if not mask[n, a]:
                z[n, a] = fill
                continue
            acc = 0.0
            for k in range(d):
                acc += X[n, a, k] * theta[k]
            z[n, a] = acc
            t = max(t, acc)
        for a in range(A):
            if mask[n, a]:
                z[n, a] -= t
    return z


@numba.njit(cache=True, nogil=True)
def _score_sum(X, e, total, actions, offsets, c):  # pragma: no cover - compiled
    _, A, d = X.shape
    acc = np.zeros(d)
    for j in range(offsets.size - 1):
        cj = c[j]
        if cj == 0.0:
            continue
        for n in range(offsets[j], offsets[j + 1]):
            w = -cj / total[n]
            for a in range(A):
                g = e[n, a] * w
                if a == actions[n]:
                    g += cj
                if g != 0.0:
                    for k in range(d):
                        acc[k] += g * X[n, a, k]
    return acc


def _check_theta(X: np.ndarray, theta: np.ndarray) -> None:
    if np.shape(theta) != X.shape[-1:]:
        raise ValueError(f"theta has shape {np.shape(theta)}; expected {X.shape[-1:]} to match X")


def _rows(X: np.ndarray) -> np.ndarray:
    X = np.ascontiguousarray(X, dtype=np.float64)
    return X.reshape(-1, X.shape[-1])


def shifted_logits(X: np.ndarray, theta: np.ndarray, mask: np.ndarray,
                   fill: float = -np.inf) -> np.ndarray:
    """The logits of each state shifted by their maximum: ``z - max_a z``.

    Args:
        X: ``(N, A, d)`` features.
        theta: ``(d,)`` parameters.
        mask: ``(N, A)`` legal actions, at least one per state (not checked here:
            the data sets check it); masked features are not read.
        fill: the value written for masked actions. The utility passes 0 and zeroes
            their exponentials afterwards: numpy's vectorised ``exp`` falls back to a
            slow path for every block of values that contains ``-inf`` (0.65 against
            0.2 ms for 200,000 values with 20% masked, ``make bench``'s workload).

    Returns:
        ``(N, A)`` shifted logits (``fill`` on masked actions, 0 at each maximum).
    """
    if X.ndim != 3:
        raise ValueError(f"X must be (N, A, d); got shape {X.shape}")
    _check_theta(X, theta)
    if mask.shape != X.shape[:-1]:
        raise ValueError(f"mask has shape {mask.shape}; expected {X.shape[:-1]} to match X")
    return _shifted_logits(np.ascontiguousarray(X, dtype=np.float64),
                           np.ascontiguousarray(theta, dtype=np.float64),
                           np.ascontiguousarray(mask, dtype=bool), float(fill))


def score_sum(
    X: np.ndarray, e: np.ndarray, total: np.ndarray, actions: np.ndarray,
    offsets: np.ndarray, c: np.ndarray,
) -> np.ndarray:
    """``sum_j c_j grad log p_theta(T_j)`` for trajectories of decisions: ``(d,)``.

    With ``pi(a|s_n) = e_na / total_n``, decision ``n`` of trajectory ``j`` adds
    ``c_j (f(s_n, a_n) - sum_a pi(a|s_n) f(s_n, a))``. Trajectories with
    ``c_j == 0`` and actions with ``e_na == 0`` (masked) are not read.

    Args:
        X: ``(N, A, d)`` features.
        e: ``(N, A)`` unnormalised probabilities, 0 on masked actions.
        total: ``(N,)`` their row sums.
        actions: ``(N,)`` the action taken at each decision.
        offsets: ``(J + 1,)`` trajectory ``j`` is decisions ``offsets[j]:offsets[j+1]``.
        c: ``(J,)`` the coefficient of each trajectory.
    """
    N, actions, offsets = X.shape[0], np.asarray(actions), np.asarray(offsets)
    if e.shape != X.shape[:-1] or total.shape != (N,) or actions.shape != (N,):
        raise ValueError(f"e {e.shape}, total {total.shape} and actions {actions.shape} "
                         f"must match X {X.shape}")
    if offsets.ndim != 1 or offsets.size < 1 or offsets[0] != 0 or offsets[-1] != N or (
            np.diff(offsets) < 0).any():
        raise ValueError(f"offsets must rise from 0 to N = {N}; got {offsets}")
    if c.shape != (offsets.size - 1,):
        raise ValueError(f"c has shape {c.shape}; expected ({offsets.size - 1},) from offsets")
    if N and not (0 <= actions.min() and actions.max() < X.shape[1]):
        raise ValueError(f"actions must be in [0, {X.shape[1]}); got "
                         f"{actions.min()}..{actions.max()}")
    return _score_sum(np.ascontiguousarray(X, dtype=np.float64), np.ascontiguousarray(e),
                      np.ascontiguousarray(total), np.ascontiguousarray(actions, dtype=np.int64),
                      np.ascontiguousarray(offsets, dtype=np.int64), np.ascontiguousarray(c))


def weighted_row_sum(G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``sum_i G_i X_i``: ``G (...)`` and ``X (..., d)`` give ``(d,)``.

    Rows with ``G_i == 0`` are skipped (they add exactly nothing).
    """
    if G.shape != X.shape[:-1]:
        raise ValueError(f"G has shape {G.shape}; expected {X.shape[:-1]} to match X")
    return _weighted_row_sum(np.ascontiguousarray(G, dtype=np.float64).ravel(), _rows(X))
