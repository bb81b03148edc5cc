"""The log-linear policy's forward pass: logits, log-softmax and inverse-CDF sampling.

A leaf module shared by the learning code (``critique.policy``,
``critique.objectives``) and the simulator (``critique.battle.policies``), so that
the simulator imports no learning code. It imports numpy; numba is imported on the
first call of ``row_dots`` (``critique.jit``).

The array convention is the policy's:

* ``theta`` ``(d,)`` float parameters,
* ``X`` ``(N, A, d)`` features ``f(s_n, a)`` of every action of every decision,
* ``mask`` ``(N, A)`` bool, ``True`` where the action is legal.

Masked actions get logit ``-inf`` and probability exactly 0. Everything is
computed in log space (log-softmax with the row maximum subtracted), so logits of
magnitude 1e3 neither overflow nor underflow to NaN.

``row_dots`` is a compiled loop (numba): the 27-term dot products may be
reassociated by the compiler (SIMD), deterministically; it does not read the
features of masked actions (see ``critique.kernels`` for the other passes).
"""

from __future__ import annotations

import numpy as np

from critique.jit import lazy_njit

__all__ = ["check_inputs", "check_temperature", "checked_logits", "inverse_cdf",
           "log_probs", "log_softmax", "logits", "masked_logits", "row_dots"]


@lazy_njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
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


def row_dots(X: np.ndarray, theta: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """``X @ theta`` over the last axis, ``-inf`` where ``mask`` is False: ``(..., d) -> (...)``.

    Args:
        X: features of any leading shape, last axis ``d``.
        theta: ``(d,)`` parameters.
        mask: bool of ``X``'s leading shape (default all True); the rows it masks
            are not read.
    """
    if np.shape(theta) != X.shape[-1:]:
        raise ValueError(f"theta has shape {np.shape(theta)}; expected {X.shape[-1:]} to match X")
    if mask is None:
        mask = np.ones(X.shape[:-1], dtype=bool)
    elif mask.shape != X.shape[:-1]:
        raise ValueError(f"mask has shape {mask.shape}; expected {X.shape[:-1]} to match X")
    rows = np.ascontiguousarray(X, dtype=np.float64).reshape(-1, X.shape[-1])
    z = _row_dots(rows, np.ascontiguousarray(theta, dtype=np.float64),
                  np.ascontiguousarray(mask, dtype=bool).ravel())
    return z.reshape(X.shape[:-1])


def check_inputs(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(theta, X, mask)`` as float64, float64 and bool arrays, checked.

    Raises:
        ValueError: on mismatched shapes, a non-boolean mask, a non-finite ``theta``
            or a state with no legal action (each message names it).
    """
    theta = np.asarray(theta, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)
    mask = np.asarray(mask)
    if X.ndim != 3:
        raise ValueError(f"X must have shape (N, A, d); got shape {X.shape}")
    if theta.shape != (X.shape[2],):
        raise ValueError(f"theta must have shape ({X.shape[2]},) to match X; got {theta.shape}")
    if mask.shape != X.shape[:2]:
        raise ValueError(f"mask must have shape {X.shape[:2]} to match X; got {mask.shape}")
    if mask.dtype != np.bool_:
        raise ValueError(f"mask must be boolean; got dtype {mask.dtype}")
    if not np.isfinite(theta).all():
        raise ValueError(f"theta is not finite at component {int(np.argmax(~np.isfinite(theta)))}")
    empty = ~mask.any(axis=1)
    if empty.any():
        raise ValueError(f"state {int(np.argmax(empty))} has no legal action (mask is all False)")
    return theta, X, mask


def checked_logits(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``masked_logits`` of inputs checked by ``check_inputs``, which also checks that
    every legal logit is finite: a feature that is NaN or infinite on a legal action is
    an error naming the state, action and feature (masked features are not read, so
    they may be anything)."""
    z = masked_logits(theta, X, mask)
    bad = mask & ~np.isfinite(z)
    if bad.any():
        n, a = (int(v) for v in np.argwhere(bad)[0])
        k = np.flatnonzero(~np.isfinite(X[n, a]))
        if k.size:
            raise ValueError(f"state {n}, action {a}: feature {int(k[0])} is not finite "
                             f"({X[n, a, k[0]]})")
        raise ValueError(f"state {n}, action {a}: the logit theta . f overflows ({z[n, a]})")
    return z


def masked_logits(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Logits ``X @ theta`` with illegal actions at ``-inf``; no validation.

    Args:
        theta: ``(d,)`` parameters.
        X: ``(N, A, d)`` features.
        mask: ``(N, A)`` bool legal actions.

    Returns:
        ``(N, A)`` logits.
    """
    return row_dots(X, theta, mask)


def log_softmax(z: np.ndarray) -> np.ndarray:
    """Row-wise log-softmax of ``(N, A)`` logits that may hold ``-inf`` (not all ``-inf``)."""
    zmax = z.max(axis=1, keepdims=True)
    shifted = z - zmax
    return shifted - np.log(np.exp(shifted).sum(axis=1, keepdims=True))


def logits(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Validated logits ``f(s, a) . theta``, ``-inf`` on masked actions, shape ``(N, A)``.

    Raises:
        ValueError: on mismatched shapes, a non-finite ``theta``, a state with no
            legal action, or a non-finite feature of a legal action.
    """
    return checked_logits(*check_inputs(theta, X, mask))


def log_probs(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Log-probabilities ``log pi_theta(a|s)``.

    Args:
        theta: ``(d,)`` parameters.
        X: ``(N, A, d)`` features.
        mask: ``(N, A)`` bool legal actions; every row needs at least one.

    Returns:
        ``(N, A)`` log-probabilities, ``-inf`` exactly on masked actions.

    Raises:
        ValueError: as :func:`logits`.
    """
    return log_softmax(logits(theta, X, mask))


def check_temperature(temperature: float) -> float:
    """``temperature`` as a float.

    Raises:
        ValueError: unless it is a positive finite number.
    """
    try:
        t = float(temperature)
    except (TypeError, ValueError):
        raise ValueError(f"temperature must be a positive finite number; got {temperature!r}"
                         ) from None
    if not (np.isfinite(t) and t > 0):
        raise ValueError(f"temperature must be a positive finite number; got {temperature!r}")
    return t


def inverse_cdf(p: np.ndarray, mask: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The action of each row whose cumulative probability first exceeds ``u``.

    Args:
        p: ``(N, A)`` probabilities, 0 on masked actions.
        mask: ``(N, A)`` bool legal actions.
        u: ``(N,)`` uniforms in ``[0, 1)``.

    Returns:
        ``(N,)`` int64 actions, always legal (masked actions add no mass, so they
        are never the first to exceed ``u``).
    """
    cdf = np.cumsum(p, axis=1)
    actions = (cdf <= (u * cdf[:, -1])[:, None]).sum(axis=1)
    # Guard against u landing exactly on the top of the cdf (measure zero).
    last_legal = mask.shape[1] - 1 - np.argmax(mask[:, ::-1], axis=1)
    return np.minimum(actions, last_legal).astype(np.int64)
