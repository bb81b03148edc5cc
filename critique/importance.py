"""Importance-sampling estimators of the practice utility ``U(theta, T)``.

Every estimator is a self-normalised weighted average of the returns,
``U = sum_j vbar_j R_j`` with ``vbar_j >= 0`` summing to 1, built from the paper's
self-normalised trajectory weights ``wbar_j = w_j / sum_k w_k``,
``w_j = p_theta(T_j) / p_theta_j(T_j)`` (``critique.objectives.importance_weights``
with ``utility="paper"``). The names, for ``TeachSettings(utility=...)``,
``critique.optimize.fit(utility=...)`` and the functions of ``critique.objectives``:

* ``"paper"`` (the default): ``vbar = wbar``, the likelihood-weighting estimate of
  Section 3 of the paper (Peshkin and Shelton 2002, "Learning from scarce
  experience", ICML). With trajectories of 200 decisions the weights are products of
  200 ratios and one trajectory takes nearly all the weight (an effective sample
  size near 1).
* ``"truncated"``: truncated importance sampling (Ionides 2008, "Truncated
  importance sampling", J. Comput. Graph. Statist. 17(2), 295-311): the raw weights
  are truncated at ``tau = mean_k(w_k) sqrt(J)`` before they are normalised,
  ``v_j = min(w_j, tau)``, ``vbar_j = v_j / sum_k v_k``. The truncation level is a
  multiple of the mean weight, so the estimate does not depend on the scale of the
  weights; in terms of the normalised weights, ``v_j ∝ min(wbar_j, J^-1/2)``, which
  is how it is computed (in log space, so a weight of ``exp(-2000)`` is fine).
* ``"pois"``: the paper's estimate minus a penalty on the variance of the weights,
  the self-normalised surrogate of POIS (Metelli, Papini, Faccio and Restelli 2018,
  "Policy optimization via importance sampling", NeurIPS):
  ``U = sum_j wbar_j R_j - POIS_LAMBDA ||R||_inf sqrt(d2 / J)``, where ``d2`` is the
  exponentiated 2-Renyi divergence between the target and the behaviour
  distributions of trajectories. Its estimate here is ``d2 / J = 1 / ESS =
  sum_j wbar_j^2`` (Kong's effective sample size, which POIS relates to ``d2`` by
  ``ESS = J / d2``), so the penalty is ``POIS_LAMBDA ||R||_inf / sqrt(ESS)``: from
  ``POIS_LAMBDA ||R||_inf / sqrt(J)`` on the behaviour policy to
  ``POIS_LAMBDA ||R||_inf`` when one trajectory takes all the weight. It is a
  lower confidence bound on the utility rather than an estimate of it (POIS's
  ``lambda = sqrt((1 - delta) / delta)``; ``POIS_LAMBDA = 1`` is ``delta = 1/2``);
  ``||R||_inf = max_j |R_j|`` does not depend on ``theta``. Its weights, and their
  effective sample size, are the paper's.

The gradient differentiates through the truncation level. ``tau`` depends on
``theta`` through the mean weight; written with the normalised weights the level is
the constant ``J^-1/2``, and the returned value is the function
``U(theta) = sum_j min(wbar_j, J^-1/2) R_j / sum_k min(wbar_k, J^-1/2)``, whose
gradient (wherever no ``wbar_j`` equals ``J^-1/2`` exactly, a set of measure 0)
is, with ``a_j = vbar_j (R_j - U)`` on the untruncated trajectories and 0 on the
truncated ones, ``S_j = grad log p_theta(T_j)`` and ``Sbar = sum_k wbar_k S_k``:
``grad U = sum_j a_j (S_j - Sbar) = sum_j (a_j - wbar_j sum_k a_k) S_j``. Holding the
raw level ``tau`` fixed instead would give a different vector, which is not the
gradient of the value returned (``tests/test_importance.py`` checks both against
finite differences at a point where the truncation is active).

The gradient of ``"pois"``'s penalty follows from
``d sum_k wbar_k^2 = 2 sum_j (wbar_j^2 - wbar_j sum_k wbar_k^2) S_j``.

At least one trajectory is never truncated (the ``wbar_j`` sum to 1, so not all of
them exceed ``J^-1/2``), and with no truncation active the estimate is the paper's.

Not here: weighted per-decision importance sampling (Precup, Sutton and Singh 2000,
"Eligibility traces for off-policy policy evaluation", ICML) weights the reward of
step ``t`` by the ratios of the decisions up to ``t`` only. It needs the reward of
every step and the step of every decision, which a ``TrajectorySet`` does not store
(it keeps one return per trajectory). ``critique.objectives.step_effective_sample_size``
measures its weights at a given ``theta``: at the policies the paper's estimator fits,
they collapse within the first steps of a battle, before most of the reward comes
(``docs/learning.md`` gives the numbers, and what they do not settle).
"""

from __future__ import annotations

import numpy as np

__all__ = ["POIS_LAMBDA", "UTILITIES", "check_utility", "estimator_log_weights", "estimator_terms"]

UTILITIES: tuple[str, ...] = ("paper", "truncated", "pois")
"""The utility estimators, by name; ``"paper"`` is the default everywhere."""

POIS_LAMBDA = 1.0
"""The weight of ``"pois"``'s penalty ``||R||_inf / sqrt(ESS)`` (``delta = 1/2``)."""


def check_utility(utility: object, name: str = "utility") -> str:
    """``utility`` if it names an estimator of ``UTILITIES``.

    Raises:
        TypeError: if ``utility`` is not a string, naming ``name``.
        ValueError: if it is not one of ``UTILITIES``, listing them.
    """
    if not isinstance(utility, str):
        raise TypeError(f"{name} must be a str, one of {UTILITIES}; got {type(utility).__name__}")
    if utility not in UTILITIES:
        raise ValueError(f"{name} must be one of {UTILITIES}; got {utility!r}")
    return utility


def _log_truncated(log_wbar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``log vbar`` of truncated IS and which trajectories are truncated, from ``log wbar``."""
    level = -0.5 * np.log(len(log_wbar))  # log(J^-1/2): tau = mean(w) sqrt(J), normalised
    truncated = log_wbar > level
    log_v = np.minimum(log_wbar, level)
    top = log_v.max()
    return log_v - (top + np.log(np.exp(log_v - top).sum())), truncated


def estimator_log_weights(log_wbar: np.ndarray, utility: str) -> np.ndarray:
    """The estimator's normalised log-weights ``log vbar (J,)`` from the paper's ``log wbar``.

    Args:
        log_wbar: ``(J,)`` the paper's self-normalised log-weights (``J >= 1``).
        utility: one of ``UTILITIES``.

    Raises:
        TypeError, ValueError: as :func:`check_utility`.
    """
    if check_utility(utility) == "truncated":
        return _log_truncated(log_wbar)[0]
    return log_wbar  # "paper" and "pois" weight by wbar


def estimator_terms(
    log_wbar: np.ndarray, returns: np.ndarray, utility: str
) -> tuple[float, np.ndarray]:
    """``U`` and the coefficients ``c (J,)`` of its gradient ``grad U = sum_j c_j S_j``.

    Args:
        log_wbar: ``(J,)`` the paper's self-normalised log-weights (``J >= 1``).
        returns: ``(J,)`` the returns ``R_j``.
        utility: one of ``UTILITIES``.

    Returns:
        ``(U, c)``, ``S_j`` being the score ``grad log p_theta(T_j)`` of trajectory ``j``.

    Raises:
        TypeError, ValueError: as :func:`check_utility`.
    """
    wbar = np.exp(log_wbar)
    if check_utility(utility) == "paper":
        U = float(wbar @ returns)
        return U, wbar * (returns - U)
    if utility == "pois":
        U = float(wbar @ returns)
        q = float(wbar @ wbar)  # 1 / ESS
        scale = POIS_LAMBDA * float(np.abs(returns).max())
        c = wbar * (returns - U) - scale * (wbar * wbar - q * wbar) / np.sqrt(q)
        return U - scale * np.sqrt(q), c
    log_vbar, truncated = _log_truncated(log_wbar)
    vbar = np.exp(log_vbar)
    U = float(vbar @ returns)
    a = np.where(truncated, 0.0, vbar * (returns - U))
    return U, a - wbar * a.sum()
