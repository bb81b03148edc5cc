"""The two-pass trajectory utility (the package's before its one-pass kernel).

Kept as an independent check of ``critique.objectives.trajectory_utility``: the
logits shifted by their maximum in one compiled pass, numpy's exponentials, and a
second compiled pass over the features for ``sum_j c_j grad log p(T_j)`` formed
from ``c_j (1[a = a_n] - pi(a|s_n))``, skipping trajectories whose coefficient is
below ``1e-17 / J`` of the largest. ``tests/test_objectives_onepass.py`` asserts that
both agree to rounding.
"""

from __future__ import annotations

import numba
import numpy as np

from critique.data import TrajectorySet

_NEGLIGIBLE = 1e-17


@numba.njit(nogil=True, fastmath={"reassoc", "contract"})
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


@numba.njit(nogil=True)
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


def reference_log_weights(theta: np.ndarray, T: TrajectorySet):
    """``log wbar (J,)``, ``e (N, A)`` and ``total (N,)`` with ``pi = e / total``."""
    e = _shifted_logits(T.features, theta, T.mask, 0.0)
    taken = e[np.arange(T.n_decisions), T.actions]
    np.exp(e, out=e)
    e *= T.mask
    total = e @ np.ones(e.shape[1])
    logp = np.bincount(T.trajectory_index, taken - np.log(total), minlength=len(T))
    lw = logp - T.behaviour_logp_total
    lw_top = lw.max()
    return lw - (lw_top + np.log(np.exp(lw - lw_top).sum())), e, total


def reference_utility(theta: np.ndarray, T: TrajectorySet, l2: float = 0.0):
    """``(U, grad U)`` as ``critique.objectives.trajectory_utility`` computed them."""
    theta = np.asarray(theta, dtype=np.float64)
    value, grad = -0.5 * l2 * theta @ theta, -l2 * theta
    log_wbar, e, total = reference_log_weights(theta, T)
    wbar = np.exp(log_wbar)
    U = float(wbar @ T.returns)
    c = wbar * (T.returns - U)
    c[np.abs(c) < _NEGLIGIBLE / len(c) * np.abs(c).max()] = 0.0
    grad = grad + _score_sum(T.features, e, total, T.actions, T.offsets, c)
    return float(value + U), grad
