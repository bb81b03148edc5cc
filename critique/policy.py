"""The log-linear (Gibbs) policy of the paper, ``pi_theta(a|s) ∝ exp(f(s, a) . theta)``.

All functions work on batches of decisions in the project's array convention:

* ``theta`` ``(d,)`` float parameters,
* ``X`` ``(N, A, d)`` features ``f(s_n, a)`` of every action of every decision,
* ``mask`` ``(N, A)`` bool, ``True`` where the action is legal.

Masked actions get logit ``-inf`` and probability exactly 0. A decision with no
legal action is an error. Everything is computed in log space (log-softmax with
the row maximum subtracted), so logits of magnitude 1e3 neither overflow nor
underflow to NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from critique.kernels import row_dots

__all__ = [
    "LogLinearPolicy",
    "expected_features",
    "grad_log_prob",
    "inverse_cdf",
    "log_probs",
    "logits",
    "probs",
    "sample",
]


def _check(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, ...]:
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


def _checked_logits(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``masked_logits`` of validated inputs, which also checks that every legal logit is
    finite: a feature that is NaN or infinite on a legal action is an error naming the
    state, action and feature (masked features are not read, so they may be anything)."""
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
    return _checked_logits(*_check(theta, X, mask))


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


def probs(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Probabilities ``pi_theta(a|s)``, ``(N, A)``, rows sum to 1, exactly 0 where masked."""
    return np.exp(log_probs(theta, X, mask))


def sample(
    theta: np.ndarray,
    X: np.ndarray,
    mask: np.ndarray,
    *,
    rng: np.random.Generator,
    temperature: float = 1.0,
) -> np.ndarray:
    """Draw one action per decision from ``pi_{theta / temperature}``.

    Uses one uniform draw per decision (inverse CDF), so the stream consumed
    from ``rng`` depends only on ``N``.

    Args:
        theta: ``(d,)`` parameters.
        X: ``(N, A, d)`` features.
        mask: ``(N, A)`` bool legal actions.
        rng: the random generator (required, keyword).
        temperature: positive; the logits are divided by it.

    Returns:
        ``(N,)`` int64 actions, always legal.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError("sample needs an explicit rng=np.random.Generator")
    temperature = _temperature(temperature)
    theta, X, mask = _check(theta, X, mask)
    p = np.exp(log_softmax(_checked_logits(theta / temperature, X, mask)))
    return inverse_cdf(p, mask, rng.random(len(p)))


def _temperature(temperature: float) -> float:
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


def expected_features(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``E_{a ~ pi_theta(.|s)}[f(s, a)]`` for every decision, shape ``(N, d)``."""
    return _expected_features(*_check(theta, X, mask))


def grad_log_prob(
    theta: np.ndarray, X: np.ndarray, mask: np.ndarray, actions: np.ndarray
) -> np.ndarray:
    """Gradient of ``log pi_theta(a_n|s_n)``: ``f(s_n, a_n) - E_pi[f(s_n, .)]``, ``(N, d)``.

    Raises:
        ValueError: if an action is out of range or masked.
    """
    theta, X, mask = _check(theta, X, mask)
    actions = np.asarray(actions)
    if actions.shape != (X.shape[0],) or not np.issubdtype(actions.dtype, np.integer):
        raise ValueError(f"actions must be ({X.shape[0]},) integers; got shape "
                         f"{actions.shape}, dtype {actions.dtype}")
    rows = np.arange(len(actions))
    bad = (actions < 0) | (actions >= X.shape[1])
    if bad.any():
        n = int(np.argmax(bad))
        raise ValueError(f"state {n}: action {int(actions[n])} is out of range")
    illegal = ~mask[rows, actions]
    if illegal.any():
        n = int(np.argmax(illegal))
        raise ValueError(f"state {n}: action {int(actions[n])} is masked (illegal)")
    return X[rows, actions] - _expected_features(theta, X, mask)


def _expected_features(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``E_pi[f(s, .)]`` of validated inputs; masked features are set to 0 first (they
    may hold anything)."""
    p = np.exp(log_softmax(_checked_logits(theta, X, mask)))
    return np.einsum("na,nad->nd", p, np.where(mask[..., None], X, 0.0))


@dataclass(frozen=True)
class LogLinearPolicy:
    """A fixed parameter vector with the policy functions bound to it.

    Attributes:
        theta: ``(d,)`` parameters.
        temperature: sampling temperature (the logits are divided by it).
    """

    theta: np.ndarray
    temperature: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "temperature", _temperature(self.temperature))

    def log_probs(self, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``(N, A)`` log-probabilities at this policy's temperature."""
        return log_probs(np.asarray(self.theta) / self.temperature, X, mask)

    def probs(self, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``(N, A)`` probabilities at this policy's temperature."""
        return np.exp(self.log_probs(X, mask))

    def sample(self, X: np.ndarray, mask: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
        """``(N,)`` sampled actions at this policy's temperature."""
        return sample(self.theta, X, mask, rng=rng, temperature=self.temperature)
