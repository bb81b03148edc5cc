"""The user model of Section 4: a distribution ``Q(O(s) | c+, c-)`` over sets of good actions.

Each action is in ``O(s)`` independently (Equation 2) with probability

* ``q = 1 - eps_plus`` if it was labelled good (``a in c+``),
* ``q = eps_minus`` if it was labelled bad (``a in c-``),
* ``q = delta`` if it was not labelled.

Theorem 1: the expected any-label likelihood ``E[pi(O(s))]`` of a state is
``sum_a q_a pi(a) = delta + (1 - eps_plus - delta) pi(c+) + (eps_minus - delta) pi(c-)``.
The paper's experiments use the noise-free, unbiased model
``UserModel(0, 0, 0.5)``.

Shapes: ``plus``, ``minus`` ``(M, A)`` bool; ``probs`` ``(M, A)`` float rows of
a policy (masked actions at probability 0), each summing to 1 to within ``1e-6``
(float32 rounding passes; a row of weights that is not a distribution does not).
"""

from __future__ import annotations

import itertools
import numbers
from dataclasses import dataclass

import numpy as np

__all__ = ["PAPER_USER_MODEL", "UserModel"]


def _labels(plus: np.ndarray, minus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    plus, minus = np.asarray(plus), np.asarray(minus)
    if plus.dtype != np.bool_ or minus.dtype != np.bool_:
        raise ValueError(f"plus and minus must be boolean; got {plus.dtype} and {minus.dtype}")
    if plus.ndim != 2 or plus.shape != minus.shape:
        raise ValueError(f"plus and minus must both be (M, A); got {plus.shape} and {minus.shape}")
    both = plus & minus
    if both.any():
        i, a = (int(v) for v in np.argwhere(both)[0])
        raise ValueError(f"state {i}, action {a} is in both plus and minus")
    return plus, minus


_SUM_TOLERANCE = 1e-6  # float32 rows of a softmax over 10 actions are off by ~1e-7


def _probs(probs: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    probs = np.asarray(probs, dtype=np.float64)
    if probs.shape != shape:
        raise ValueError(f"probs must have shape {shape} to match the labels; got {probs.shape}")
    if not np.isfinite(probs).all() or (probs < 0).any():
        raise ValueError("probs must be finite and non-negative")
    sums = probs.sum(axis=1)
    off = np.abs(sums - 1.0) > _SUM_TOLERANCE
    if off.any():
        i = int(np.argmax(off))
        raise ValueError(f"probs row {i} sums to {sums[i]:.6g}; each row must sum to 1 "
                         f"(to within {_SUM_TOLERANCE:g}): the action probabilities of a policy")
    return probs


@dataclass(frozen=True)
class UserModel:
    """Noise rates and bias of the user model (all in ``[0, 1]``).

    Attributes:
        eps_plus: probability that an action labelled good is not in ``O(s)``.
        eps_minus: probability that an action labelled bad is in ``O(s)``.
        delta: probability that an unlabelled action is in ``O(s)``.
    """

    eps_plus: float = 0.0
    eps_minus: float = 0.0
    delta: float = 0.5

    def __post_init__(self) -> None:
        for name in ("eps_plus", "eps_minus", "delta"):
            value = getattr(self, name)
            if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
                raise ValueError(f"UserModel.{name} must be a number in [0, 1]; got {value!r}")
            if not (0.0 <= float(value) <= 1.0):
                raise ValueError(f"UserModel.{name} must be in [0, 1]; got {value!r}")
            object.__setattr__(self, name, float(value))

    def membership(self, plus: np.ndarray, minus: np.ndarray) -> np.ndarray:
        """``q(a in O(s) | c+, c-)`` for every state and action, ``(M, A)`` float."""
        plus, minus = _labels(plus, minus)
        return np.where(plus, 1.0 - self.eps_plus, np.where(minus, self.eps_minus, self.delta))

    def log_membership(self, plus: np.ndarray, minus: np.ndarray) -> np.ndarray:
        """``log q``, ``(M, A)``, ``-inf`` where ``q = 0``."""
        with np.errstate(divide="ignore"):
            return np.log(self.membership(plus, minus))

    def expected_all_likelihood(
        self, probs: np.ndarray, plus: np.ndarray, minus: np.ndarray
    ) -> np.ndarray:
        """``E[pi(O(s))]`` per state by Theorem 1, ``(M,)``.

        Args:
            probs: ``(M, A)`` action probabilities of the policy (rows sum to 1).
            plus: ``(M, A)`` bool good labels.
            minus: ``(M, A)`` bool bad labels.

        Raises:
            ValueError: on mismatched shapes, or a row of ``probs`` that is negative,
                not finite or does not sum to 1, naming the row.
        """
        q = self.membership(plus, minus)
        return (_probs(probs, q.shape) * q).sum(axis=1)

    def expected_all_likelihood_exact(
        self, probs: np.ndarray, plus: np.ndarray, minus: np.ndarray
    ) -> np.ndarray:
        """``E[pi(O(s))]`` per state by enumerating all ``2^A`` sets ``O`` (``A <= 12``).

        This is the definition, ``sum_O Q(O | c+, c-) pi(O)``, used to check Theorem 1.
        """
        q = self.membership(plus, minus)
        probs = _probs(probs, q.shape)
        A = q.shape[1]
        if A > 12:
            raise ValueError(f"enumeration needs A <= 12 actions; got A = {A}")
        sets = np.array(list(itertools.product((False, True), repeat=A)), dtype=bool)  # (2^A, A)
        # Q(O) = prod_a q_a^[a in O] (1 - q_a)^[a not in O], for every state and set.
        Q = np.where(sets[None], q[:, None, :], 1.0 - q[:, None, :]).prod(axis=2)  # (M, 2^A)
        mass = probs @ sets.T.astype(np.float64)  # (M, 2^A): pi(O)
        return (Q * mass).sum(axis=1)

    def sample_sets(
        self, plus: np.ndarray, minus: np.ndarray, *, rng: np.random.Generator
    ) -> np.ndarray:
        """Draw ``O(s)`` from ``Q(. | c+, c-)`` for every state, ``(M, A)`` bool."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError("sample_sets needs an explicit rng=np.random.Generator")
        q = self.membership(plus, minus)
        return rng.random(q.shape) < q


PAPER_USER_MODEL = UserModel(eps_plus=0.0, eps_minus=0.0, delta=0.5)
"""The model of the paper's experiments: noise-free and unbiased."""
