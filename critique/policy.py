"""The log-linear (Gibbs) policy of the paper, ``pi_theta(a|s) ∝ exp(f(s, a) . theta)``.

All functions work on batches of decisions in the project's array convention:

* ``theta`` ``(d,)`` float parameters,
* ``X`` ``(N, A, d)`` features ``f(s_n, a)`` of every action of every decision,
* ``mask`` ``(N, A)`` bool, ``True`` where the action is legal.

Masked actions get logit ``-inf`` and probability exactly 0. A decision with no
legal action is an error. Everything is computed in log space (log-softmax with
the row maximum subtracted), so logits of magnitude 1e3 neither overflow nor
underflow to NaN. The forward pass (``logits``, ``log_probs``) lives in the leaf
module ``critique.softmax``, which the simulator shares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from critique.softmax import (
    check_inputs,
    check_temperature,
    checked_logits,
    inverse_cdf,
    log_probs,
    log_softmax,
    logits,
)

__all__ = [
    "LogLinearPolicy",
    "expected_features",
    "grad_log_prob",
    "log_probs",
    "logits",
    "probs",
    "sample",
]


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
    temperature = check_temperature(temperature)
    theta, X, mask = check_inputs(theta, X, mask)
    p = np.exp(log_softmax(checked_logits(theta / temperature, X, mask)))
    return inverse_cdf(p, mask, rng.random(len(p)))


def expected_features(theta: np.ndarray, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``E_{a ~ pi_theta(.|s)}[f(s, a)]`` for every decision, shape ``(N, d)``."""
    return _expected_features(*check_inputs(theta, X, mask))


def grad_log_prob(
    theta: np.ndarray, X: np.ndarray, mask: np.ndarray, actions: np.ndarray
) -> np.ndarray:
    """Gradient of ``log pi_theta(a_n|s_n)``: ``f(s_n, a_n) - E_pi[f(s_n, .)]``, ``(N, d)``.

    Raises:
        ValueError: if an action is out of range or masked.
    """
    theta, X, mask = check_inputs(theta, X, mask)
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
    p = np.exp(log_softmax(checked_logits(theta, X, mask)))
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
        object.__setattr__(self, "temperature", check_temperature(self.temperature))

    def log_probs(self, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``(N, A)`` log-probabilities at this policy's temperature."""
        return log_probs(np.asarray(self.theta) / self.temperature, X, mask)

    def probs(self, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``(N, A)`` probabilities at this policy's temperature."""
        return np.exp(self.log_probs(X, mask))

    def sample(self, X: np.ndarray, mask: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
        """``(N,)`` sampled actions at this policy's temperature."""
        return sample(self.theta, X, mask, rng=rng, temperature=self.temperature)
