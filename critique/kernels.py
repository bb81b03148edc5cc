"""Compiled loops (numba) for the two passes over the features that every objective makes.

An objective evaluation reads the ``(N, A, d)`` features twice: once for the
logits ``z = X . theta`` and once for the gradient ``sum_{n,a} G_na X_na`` (see
``critique.objectives``). For the tall, narrow matrices of this project
(``N * A`` rows of ``d = 27``) these loops are faster than numpy's BLAS
matrix-vector product (1.8 against 2.6 ms for 43 MB of features, ``make bench``),
and the gradient pass skips the rows whose
coefficient is exactly 0 (masked actions, and trajectories whose importance
weight has collapsed); the logit pass does not read masked actions either (their
logit is ``-inf``). Everything between the passes is numpy.

Floating point: ``row_dots`` lets the compiler reorder each 27-term dot product
(``fastmath`` reassociation, so that it can use SIMD); ``weighted_row_sum`` adds
the rows in order. Both are deterministic: the same inputs give bit-identical
outputs on every run and in every process of a machine. They agree with numpy's
products to rounding (``tests/test_kernels.py``). Compiled code is cached on disk
beside the module (numba's ``cache=True``), so only the first process on a
machine pays the compilation (about a second per function).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["row_dots", "weighted_row_sum"]


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _row_dots(X, theta, mask):  # pragma: no cover - compiled
    R, d = X.shape
    z = np.empty(R)
    for r in range(R):
        if not mask[r]:
            z[r] = -np.inf
            continue
        acc = 0.0
        for k in range(d):
            acc += X[r, k] * theta[k]
        z[r] = acc
    return z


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


def _rows(X: np.ndarray) -> np.ndarray:
    X = np.ascontiguousarray(X, dtype=np.float64)
    return X.reshape(-1, X.shape[-1])


def row_dots(X: np.ndarray, theta: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """``X @ theta`` over the last axis, ``-inf`` where ``mask`` is False: ``(..., d) -> (...)``.

    Args:
        X: features of any leading shape, last axis ``d``.
        theta: ``(d,)`` parameters.
        mask: bool of ``X``'s leading shape (default all True); the rows it masks
            are not read.
    """
    if mask is None:
        mask = np.ones(X.shape[:-1], dtype=bool)
    elif mask.shape != X.shape[:-1]:
        raise ValueError(f"mask has shape {mask.shape}; expected {X.shape[:-1]} to match X")
    z = _row_dots(_rows(X), np.ascontiguousarray(theta, dtype=np.float64),
                  np.ascontiguousarray(mask, dtype=bool).ravel())
    return z.reshape(X.shape[:-1])


def weighted_row_sum(G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``sum_i G_i X_i``: ``G (...)`` and ``X (..., d)`` give ``(d,)``.

    Rows with ``G_i == 0`` are skipped (they add exactly nothing).
    """
    if G.shape != X.shape[:-1]:
        raise ValueError(f"G has shape {G.shape}; expected {X.shape[:-1]} to match X")
    return _weighted_row_sum(np.ascontiguousarray(G, dtype=np.float64).ravel(), _rows(X))
