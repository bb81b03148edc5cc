"""Importance-sampling estimators of the practice utility ``U(theta, T)``.

Every estimator but ``"pdis"`` is a self-normalised weighted average of the
returns, ``U = sum_j vbar_j R_j`` with ``vbar_j >= 0`` summing to 1, built from the
paper's self-normalised trajectory weights ``wbar_j = w_j / sum_k w_k``,
``w_j = p_theta(T_j) / p_theta_j(T_j)`` (``critique.objectives.importance_weights``
with ``utility="paper"``); ``"pdis"`` weights each step's reward instead. The names,
for ``TeachSettings(utility=...)``, ``critique.optimize.fit(utility=...)`` and the
functions of ``critique.objectives``:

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

* ``"pdis"``: weighted per-decision importance sampling (Precup, Sutton and Singh
  2000, "Eligibility traces for off-policy policy evaluation", ICML): the reward
  ``r_jt`` of step ``t`` of trajectory ``j`` is weighted by the ratios of the
  decisions of steps ``0..t`` only, ``w_jt = prod_{t' <= t} pi_theta / pi_j``,
  normalised over the trajectories at each step, ``wbar_jt = w_jt / sum_k w_kt``
  (a trajectory that has ended keeps its last weight and adds no reward):
  ``U = sum_t sum_j wbar_jt r_jt``. A decision then weighs only on the rewards
  after it, and an early reward is not made noisy by the decisions that follow.
  It needs every step's reward and every decision's step (the ``decision_step``
  and ``decision_reward`` of a ``TrajectorySet``, which ``simulate`` records);
  with one step per trajectory, or every reward on the last step of trajectories of
  equal length, it is the paper's estimate. Its gradient, with ``U_t = sum_k
  wbar_kt r_kt``, ``c_jt = wbar_jt (r_jt - U_t)`` and ``S_jt`` the score of the
  decisions of ``j`` up to step ``t``, is ``sum_t sum_j c_jt S_jt``: each step's
  decisions of ``j`` get the coefficient ``sum_{t' >= t} c_jt'``. Its effective
  sample size is that of each step's weights, averaged with the share of the
  absolute reward in the step as weights (``critique.objectives``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["POIS_LAMBDA", "UTILITIES", "check_trajectory_utility", "check_utility",
           "estimator_log_weights", "estimator_terms",
           "per_decision_terms"]

UTILITIES: tuple[str, ...] = ("paper", "truncated", "pois", "pdis")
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


def check_trajectory_utility(utility: object) -> str:
    """``utility`` if it names an estimator that weights whole trajectories (not ``"pdis"``).

    Raises:
        TypeError, ValueError: as :func:`check_utility`; a ``ValueError`` for ``"pdis"``.
    """
    name = check_utility(utility)
    if name == "pdis":
        raise ValueError("utility 'pdis' has a weight per step and trajectory, not per "
                         "trajectory: see critique.objectives.step_effective_sample_size")
    return name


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
        TypeError, ValueError: as :func:`check_utility`; a ``ValueError`` for
            ``"pdis"``, whose weights are per step (:func:`per_decision_terms`).
    """
    if check_trajectory_utility(utility) == "truncated":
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
        TypeError, ValueError: as :func:`estimator_log_weights`.
    """
    wbar = np.exp(log_wbar)
    if check_trajectory_utility(utility) == "paper":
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


def per_decision_terms(
    log_w: np.ndarray, rewards: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """``"pdis"``'s ``U``, the coefficients of its gradient and its normalised weights.

    Args:
        log_w: ``(J, H)`` ``log w_jt``, the log-ratio of the decisions of steps ``0..t``
            of trajectory ``j`` (constant after it ends), with a finite entry in every
            column.
        rewards: ``(J, H)`` ``r_jt``, 0 after a trajectory ends.

    Returns:
        ``(U, C, wbar)``: ``C (J, H)`` with ``C_jt = sum_{t' >= t} c_jt'``, so that
        ``grad U = sum_j sum_t C_jt s_jt`` for ``s_jt`` the score of the decisions of
        step ``t`` of ``j``; ``wbar (J, H)`` the normalised weights of every step.
    """
    wbar = np.exp(log_w - log_w.max(axis=0))
    wbar /= wbar.sum(axis=0)
    per_step = (wbar * rewards).sum(axis=0)  # U_t
    c = wbar * (rewards - per_step)
    return float(per_step.sum()), np.cumsum(c[:, ::-1], axis=1)[:, ::-1], wbar
