"""The objectives of the paper, each returning ``(value, grad)`` for a parameter vector.

* ``expected_all_loss``: ``L(theta, C) = -sum_i log E[pi_theta(O(s_i)|s_i)]`` under a
  ``UserModel`` (Theorem 1), computed as
  ``-sum_i [logsumexp_a(z_ia + log q_ia) - logsumexp_a(z_ia)]``.
* ``naive_loss``: the baseline that takes ``c+`` as ``O(s)``: ``-sum_i log pi(c+_i)``
  over states with a good label; with ``negatives=True`` it adds
  ``-sum_i log(1 - pi(c-_i))`` over states with a bad label.
* ``trajectory_utility``: ``U(theta, T) = sum_j wbar_j R_j``, the self-normalised
  importance-sampling estimate with ``w_j = p_theta(T_j) / p_theta_j(T_j)``; the
  weights are normalised in log space, so a trajectory of 10,000 decisions is fine.
  ``importance_weights`` gives ``log wbar`` and ``effective_sample_size``
  ``1 / sum_j wbar_j^2``. With ``utility="truncated"`` these three use truncated
  importance sampling (Ionides 2008) instead, and with ``utility="pois"`` the
  utility is POIS's penalised bound (Metelli et al. 2018), and with
  ``utility="pdis"`` weighted per-decision importance sampling (Precup et al. 2000):
  the estimators and their gradients are described in ``critique.importance``.
  ``step_effective_sample_size`` gives the effective sample size step by step of the
  weights of ``"pdis"``, with the share of the reward at each step.
* ``combined_objective``: ``J_lambda = lambda U - (1 - lambda) L`` (Equation 1).

Regularisation: every function takes ``l2 >= 0`` (default 0, off). A loss gets
``+ l2/2 ||theta||^2``; a utility or ``J`` gets ``- l2/2 ||theta||^2``, so that it
always pulls towards ``theta = 0`` (the uniform policy).

The gradients use ``d log pi(a|s) / d theta = f(s, a) - E_pi[f(s, .)]``. A loss's
gradient is ``sum_na G_na X_na`` for coefficients ``G`` on the logits, a second
read of the features (``critique.kernels.weighted_row_sum``). The utility's is
``sum_j c_j S_j`` with ``c_j = wbar_j (R_j - U)`` and ``S_j = grad log p_theta(T_j)``:
the scores ``S_j`` are formed in the same compiled pass as the log-probabilities
(``critique.kernels.trajectory_scores``), so one evaluation reads the features once.

Overflow: a logit ``theta . f`` beyond the float range (``|theta . f| > 1.8e308``)
that would make a result NaN is an error naming the state (or trajectory and
decision) and the action. A logit of ``-inf`` whose result stays finite is a
probability of 0, as it would be to rounding.

Arguments of the wrong type (a ``CritiqueSet`` where a ``TrajectorySet`` goes,
``lam`` or ``l2`` that is not a number, a ``UserModel`` passed as ``negatives``)
are a ``TypeError`` naming the argument.
"""

from __future__ import annotations

from typing import Any, NoReturn

import numpy as np

from critique.checks import instance, nonnegative, real
from critique.data import CritiqueSet, TrajectorySet
from critique.importance import (
    check_trajectory_utility,
    check_utility,
    estimator_log_weights,
    estimator_terms,
    per_decision_terms,
)
from critique.kernels import trajectory_scores, weighted_row_sum
from critique.softmax import log_softmax, masked_logits, row_dots
from critique.usermodel import PAPER_USER_MODEL, UserModel

__all__ = [
    "combined_objective",
    "effective_sample_size",
    "expected_all_loss",
    "importance_weights",
    "naive_loss",
    "step_effective_sample_size",
    "trajectory_utility",
]


def _theta(theta: np.ndarray, d: int) -> np.ndarray:
    try:
        given = np.asarray(theta)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"theta must be an array of real numbers; got {type(theta).__name__}"
                        ) from exc
    if given.dtype.kind not in "iuf":  # not bools, strings or objects turned into numbers
        what = type(theta).__name__ if given.dtype.kind == "O" else f"dtype {given.dtype}"
        raise TypeError(f"theta must be an array of real numbers; got {what}")
    theta = given.astype(np.float64, copy=False)
    if theta.shape != (d,):
        raise ValueError(f"theta must have shape ({d},) to match the features; got {theta.shape}")
    if not np.isfinite(theta).all():
        raise ValueError("theta must be finite")
    return theta


def _check_logits(z: np.ndarray, mask: np.ndarray, where: str) -> None:
    """Raise naming the first legal action of the row ``z`` whose logit is not finite."""
    bad = mask & ~np.isfinite(z)
    if bad.any():
        a = int(np.argmax(bad))
        raise ValueError(f"{where}, action {a}: the logit theta . f overflows ({z[a]})")


def _log_weighted_mass(
    z: np.ndarray, mask: np.ndarray, logw: np.ndarray, what: str,
    states: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``log sum_a pi(a) w_a`` per row and its derivative with respect to the logits.

    Args:
        z: ``(M, A)`` logits, ``-inf`` on masked actions.
        mask: ``(M, A)`` legal actions (to tell an overflowing logit from a masked one).
        logw: ``(M, A)`` log-weights, ``-inf`` allowed.
        what: the message for a row with zero weighted mass.
        states: the state number of each row, for that message (default ``0..M-1``).

    Returns:
        ``logmass (M,)`` and ``G (M, A) = pi_w - pi`` where ``pi_w ∝ pi * w``.

    Raises:
        ValueError: for a row whose mass is 0 or NaN, naming its state and either
            the action whose logit overflows or ``what``.
    """
    with np.errstate(invalid="ignore"):  # an infinite logit: named below
        lp = log_softmax(z)
    t = lp + logw
    tmax = t.max(axis=1)
    dead = ~np.isfinite(tmax)
    if dead.any():
        i = int(np.argmax(dead))
        where = f"state {i if states is None else int(states[i])}"
        _check_logits(z[i], mask[i], where)
        raise ValueError(f"{where}: {what}")
    e = np.exp(t - tmax[:, None])
    s = e.sum(axis=1)
    logmass = tmax + np.log(s)
    return logmass, e / s[:, None] - np.exp(lp)


def expected_all_loss(
    theta: np.ndarray,
    critiques: CritiqueSet,
    user_model: UserModel = PAPER_USER_MODEL,
    *,
    l2: float = 0.0,
) -> tuple[float, np.ndarray]:
    """Negative log expected any-label likelihood (Equation 3, Theorem 1).

    Args:
        theta: ``(d,)`` parameters.
        critiques: the critique data ``C``.
        user_model: ``(eps+, eps-, delta)``; default the paper's ``(0, 0, 0.5)``.
        l2: weight of ``l2/2 ||theta||^2`` added to the loss.

    Returns:
        ``(L, dL/dtheta)``; ``L = 0`` for an empty set.

    Raises:
        TypeError: if ``critiques`` is not a ``CritiqueSet`` or ``user_model`` not a
            ``UserModel``.
        ValueError: if a state's expected ALL likelihood is 0 (every legal action
            has ``q = 0``) or NaN (a logit overflows), naming the state.
    """
    instance("critiques", critiques, CritiqueSet)
    instance("user_model", user_model, UserModel)
    theta, l2 = _theta(theta, critiques.features.shape[2]), nonnegative("l2", l2)
    value, grad = 0.5 * l2 * theta @ theta, l2 * theta
    if len(critiques) == 0:
        return float(value), grad
    z = masked_logits(theta, critiques.features, critiques.mask)
    logq = user_model.log_membership(critiques.plus, critiques.minus)
    logmass, G = _log_weighted_mass(
        z, critiques.mask, logq,
        f"expected ALL likelihood is 0 under {user_model}: every legal action has q = 0")
    return float(value - logmass.sum()), grad - weighted_row_sum(G, critiques.features)


def naive_loss(
    theta: np.ndarray, critiques: CritiqueSet, negatives: bool = False, *, l2: float = 0.0
) -> tuple[float, np.ndarray]:
    """The naive baseline that treats ``c+`` as ``O(s)``.

    ``-sum_{i: c+_i != {}} log pi(c+_i)``, plus, if ``negatives``,
    ``-sum_{i: c-_i != {}} log(1 - pi(c-_i))``. States without the label type
    contribute nothing.

    Args:
        theta: ``(d,)`` parameters.
        critiques: the critique data ``C``.
        negatives: add the term of the states' bad labels ``c-``.
        l2: weight of ``l2/2 ||theta||^2`` added to the loss.

    Returns:
        ``(loss, dloss/dtheta)``; only the ``l2`` term for an empty set.

    Raises:
        TypeError: if ``critiques`` is not a ``CritiqueSet`` or ``negatives`` not a bool.
        ValueError: with ``negatives=True``, if every legal action of a state is in
            ``c-``; if a logit overflows; naming the state.
    """
    instance("critiques", critiques, CritiqueSet)
    if not isinstance(negatives, bool | np.bool_):
        raise TypeError(f"negatives must be a bool; got {type(negatives).__name__}")
    theta, l2 = _theta(theta, critiques.features.shape[2]), nonnegative("l2", l2)
    value, grad = 0.5 * l2 * theta @ theta, l2 * theta
    if len(critiques) == 0:
        return float(value), grad
    z = masked_logits(theta, critiques.features, critiques.mask)
    G = np.zeros_like(z)
    # (actions whose mass is taken, states that have the term, message if the mass is 0)
    terms = [(critiques.plus, critiques.plus.any(axis=1), "c+ has zero mass")]
    if negatives:
        terms.append((critiques.mask & ~critiques.minus, critiques.minus.any(axis=1),
                      "every legal action is in c-, so log(1 - pi(c-)) is -inf"))
    for good, rows, what in terms:
        if not rows.any():
            continue
        logw = np.where(good[rows], 0.0, -np.inf)
        logmass, Gr = _log_weighted_mass(z[rows], critiques.mask[rows], logw, what,
                                         np.flatnonzero(rows))
        value -= logmass.sum()
        G[rows] += Gr
    return float(value), grad - weighted_row_sum(G, critiques.features)


def importance_weights(
    theta: np.ndarray, trajectories: TrajectorySet, *, utility: str = "paper"
) -> np.ndarray:
    """Self-normalised log importance weights ``log wbar_j``, ``(J,)``.

    ``w_j = p_theta(T_j) / p_theta_j(T_j)``; the MDP's dynamics cancel, leaving the
    product of policy probabilities over the decisions of ``T_j``.

    Args:
        theta: ``(d,)`` parameters.
        trajectories: practice trajectories with their behaviour log-probabilities.
        utility: the estimator whose weights these are (``critique.importance``):
            ``"paper"`` and ``"pois"`` give ``log wbar``, ``"truncated"`` the
            truncated weights; ``"pdis"``, whose weights are per step, is an error
            (see :func:`step_effective_sample_size`).

    Raises:
        TypeError: if ``utility`` is not a string.
        ValueError: if ``utility`` is not one of ``critique.importance.UTILITIES``
            or is ``"pdis"``; if a logit overflows, or ``log p_theta(T_j)`` is ``-inf`` in every
            trajectory (no weight is defined), naming the trajectory, decision and
            action.
    """
    T = instance("trajectories", trajectories, TrajectorySet)
    check_trajectory_utility(utility)
    theta = _theta(theta, T.features.shape[2])
    if not len(T):
        return np.zeros(0)
    return estimator_log_weights(_utility_parts(theta, T)[0], utility)


def effective_sample_size(
    theta: np.ndarray, trajectories: TrajectorySet, *, utility: str = "paper"
) -> float:
    """``1 / sum_j vbar_j^2`` of the weights of ``utility``: between 1 and ``J``; 0 for
    an empty set.

    For ``"pdis"``, whose weights are per step, the mean over the steps of each
    step's ``1 / sum_j wbar_jt^2`` (:func:`step_effective_sample_size`), weighted by
    the step's share of the absolute reward; with no reward at all, the last step's
    (the whole trajectories' weights, as ``"paper"``).

    Raises:
        TypeError, ValueError: as :func:`importance_weights`; for ``"pdis"``, as
            :func:`step_effective_sample_size`.
    """
    if utility == "pdis":
        T = instance("trajectories", trajectories, TrajectorySet)
        _theta(theta, T.features.shape[2])
        if not len(T):
            return 0.0
        per_step = step_effective_sample_size(theta, T)
        share = per_step["reward_share"]
        return float(per_step["ess"] @ share) if share.any() else float(per_step["ess"][-1])
    wbar = np.exp(importance_weights(theta, trajectories, utility=utility))
    return float(1.0 / (wbar @ wbar)) if len(wbar) else 0.0


def step_effective_sample_size(theta: np.ndarray, recordings: Any) -> dict[str, np.ndarray]:
    """Kong's effective sample size step by step: how long the weights stay spread.

    The per-decision estimator (``utility="pdis"``, weighted per-decision importance
    sampling, Precup, Sutton and Singh 2000) weights the reward of step ``t`` of
    battle ``j`` by ``w_jt = prod`` of ``pi_theta(a|s) / pi_j(a|s)`` over the
    decisions of steps ``0..t`` only, normalised over the battles at each step (a
    battle that has ended keeps its last weight and adds no reward). This gives, for
    each step, the effective sample size ``1 / sum_j wbar_jt^2`` of those weights and
    the share of the total absolute reward ``sum_j |r_jt|`` that falls in it: where
    the reward comes after the weights have collapsed, weighting per decision cannot
    help. At the last step the weights are the whole trajectories', so the ESS is
    :func:`effective_sample_size`'s with ``utility="paper"`` (to rounding).

    Args:
        theta: ``(d,)`` the policy whose weights these are.
        recordings: a ``TrajectorySet`` with ``decision_step`` and ``decision_reward``
            (``has_steps``), or one ``SimulationResult`` of ``simulate(...,
            record=True)`` or a list or tuple of them (say, the practice batches of a
            session), whose trajectories are taken.

    Returns:
        A dict of ``(T_max,)`` arrays: ``step``, ``running`` (battles not yet ended
        before the step), ``ess`` and ``reward_share`` (summing to 1; zeros when
        every reward is 0).

    Raises:
        TypeError: if ``recordings`` is none of those.
        ValueError: if there are no trajectories, if they have no steps (a recording
            played without ``record=True``, a set built without ``decision_step``),
            or as :func:`importance_weights`.
    """
    from critique.battle import SimulationResult

    if isinstance(recordings, TrajectorySet):
        T = recordings
    else:
        results = [recordings] if isinstance(recordings, SimulationResult) else (
            list(recordings) if isinstance(recordings, list | tuple) else None)
        if results is None or not all(isinstance(r, SimulationResult) for r in results):
            raise TypeError(
                "recordings must be a TrajectorySet, a SimulationResult or a list of them; got "
                f"{type(recordings).__name__}" + ("" if results is None else " holding "
                + ", ".join(sorted({type(r).__name__ for r in results}))))
        sets = []
        for i, r in enumerate(results):
            if r.trajectories is None or not r.trajectories.has_steps:
                raise ValueError(f"recordings[{i}] holds no trajectories with their steps: "
                                 "simulate it with record=True")
            sets.append(r.trajectories)
        if not sets:
            raise ValueError("step_effective_sample_size: no recordings")
        T = TrajectorySet.concat(sets)
    if not len(T):
        raise ValueError("step_effective_sample_size: no trajectories")
    theta = _theta(theta, T.features.shape[2])
    log_w, R, _, _ = _step_parts(theta, T)
    wbar = per_decision_terms(log_w, R)[2]
    steps = np.zeros(len(T), np.int64)  # steps of each battle
    np.maximum.at(steps, T.step_segments.trajectory, T.step_segments.step + 1)
    magnitude = np.abs(R).sum(axis=0)
    total = magnitude.sum()
    horizon = log_w.shape[1]
    return {"step": np.arange(horizon), "running": (steps[:, None] > np.arange(horizon)).sum(0),
            "ess": 1.0 / (wbar * wbar).sum(axis=0),
            "reward_share": magnitude / total if total > 0 else np.zeros(horizon)}


def _step_parts(
    theta: np.ndarray, T: TrajectorySet
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``"pdis"``'s ``log w (J, H)`` and rewards ``r (J, H)``, the score of every step's
    decisions ``s (G, d)`` and, per step segment, its cell ``(j, t)`` as a flat index.

    Raises:
        ValueError: if ``T`` has no steps, or as :func:`importance_weights`.
    """
    if not T.has_steps:
        raise ValueError("the trajectories have no decision_step and decision_reward: utility "
                         "'pdis' and the step-by-step weights need each step's reward "
                         "(simulate records both)")
    seg = T.step_segments
    J, horizon = len(T), int(seg.step.max()) + 1 if len(seg.step) else 1
    logp, score = trajectory_scores(T.features, theta, T.mask, T.actions, seg.offsets)
    if np.isnan(logp).any():
        _name_overflow(theta, T)
    cell = seg.trajectory * horizon + seg.step
    log_w = np.zeros(J * horizon)
    R = np.zeros(J * horizon)
    log_w[cell] = logp - seg.behaviour_logp
    R[cell] = seg.reward
    log_w = np.cumsum(log_w.reshape(J, horizon), axis=1)  # an ended battle keeps its weight
    if np.isneginf(log_w[:, -1]).all():  # no weight is defined at the last step
        _name_overflow(theta, T)
    return log_w, R.reshape(J, horizon), score, cell


def _utility_parts(theta: np.ndarray, T: TrajectorySet) -> tuple[np.ndarray, np.ndarray]:
    """``log wbar (J,)`` and the scores ``S (J, d)``, ``S_j = grad log p_theta(T_j)``."""
    logp, score = trajectory_scores(T.features, theta, T.mask, T.actions, T.offsets)
    lw = logp - T.behaviour_logp_total
    lw_top = lw.max()
    if not np.isfinite(lw_top):  # NaN somewhere, or every weight -inf
        _name_overflow(theta, T)
    return lw - (lw_top + np.log(np.exp(lw - lw_top).sum())), score


def _name_overflow(theta: np.ndarray, T: TrajectorySet) -> NoReturn:
    """Raise naming why no importance weight is defined (read only on that error)."""
    z = row_dots(T.features, theta, T.mask)
    bad = T.mask & ~np.isfinite(z)
    if bad.any():
        n = int(np.argmax(bad.any(axis=1)))
        _check_logits(z[n], T.mask[n], f"trajectory {T.trajectory_index[n]}, decision {n}")
    with np.errstate(over="ignore"):  # the overflow this names
        lp = log_softmax(z)[np.arange(T.n_decisions), T.actions]
    n = int(np.argmax(~np.isfinite(lp)))
    raise ValueError(f"trajectory {T.trajectory_index[n]}, decision {n}: log pi_theta(a|s) "
                     f"overflows ({lp[n]}) in every trajectory, so no importance weight "
                     "is defined (the logits of a decision span more than the float range)")


def trajectory_utility(
    theta: np.ndarray, trajectories: TrajectorySet, *, l2: float = 0.0,
    utility: str = "paper",
) -> tuple[float, np.ndarray]:
    """Importance-sampled utility ``U(theta, T)`` and its gradient.

    ``grad U = sum_j wbar_j (R_j - U) grad log p_theta(T_j)`` for the paper's
    estimator. The effective sample size of the same weights is
    :func:`effective_sample_size` (with the same ``utility``).

    Args:
        theta: ``(d,)`` parameters.
        trajectories: practice trajectories with their behaviour log-probabilities.
        l2: weight of ``l2/2 ||theta||^2`` subtracted from ``U``.
        utility: the estimator (``critique.importance.UTILITIES``): ``"paper"``
            (self-normalised importance sampling), ``"truncated"`` (Ionides 2008),
            ``"pois"`` (the bound of Metelli et al. 2018) or ``"pdis"`` (weighted
            per-decision importance sampling, Precup et al. 2000, which needs the
            trajectories' steps: ``TrajectorySet.has_steps``).

    Returns:
        ``(U, dU/dtheta)``; ``U = 0`` for an empty set.

    Raises:
        TypeError, ValueError: as :func:`importance_weights`, but ``"pdis"`` is
            accepted: a ``ValueError`` if it is given trajectories without their steps.
    """
    T = instance("trajectories", trajectories, TrajectorySet)
    check_utility(utility)
    theta, l2 = _theta(theta, T.features.shape[2]), nonnegative("l2", l2)
    value, grad = -0.5 * l2 * theta @ theta, -l2 * theta
    if len(T) == 0:
        return float(value), grad
    if utility == "pdis":
        log_w, R, score, cell = _step_parts(theta, T)
        U, C, _ = per_decision_terms(log_w, R)
        c = C.reshape(-1)[cell]  # each step's decisions: sum_{t' >= t} c_jt'
    else:
        log_wbar, score = _utility_parts(theta, T)
        U, c = estimator_terms(log_wbar, T.returns, utility)
    value = value + U
    grad = grad + weighted_row_sum(c, score)  # sum_j c_j S_j, in order
    return float(value), grad


def combined_objective(
    theta: np.ndarray,
    lam: float,
    trajectories: TrajectorySet | None,
    critiques: CritiqueSet | None,
    user_model: UserModel = PAPER_USER_MODEL,
    *,
    l2: float = 0.0,
    utility: str = "paper",
) -> tuple[float, np.ndarray]:
    """``J_lambda = lambda U(theta, T) - (1 - lambda) L(theta, C) - l2/2 ||theta||^2``.

    A term whose weight is 0, or whose data set is ``None`` or empty, is not computed.

    Args:
        theta: ``(d,)`` parameters.
        lam: ``lambda`` in ``[0, 1]``; 1 is pure RL, 0 pure supervised.
        trajectories: practice data ``T`` (or ``None``).
        critiques: critique data ``C`` (or ``None``).
        user_model: the user model of ``L``.
        l2: regularisation weight.
        utility: the estimator of ``U`` (``critique.importance.UTILITIES``).

    Returns:
        ``(J, dJ/dtheta)``, to be maximised.

    Raises:
        TypeError: naming the argument, if ``lam`` or ``l2`` is not a number,
            ``trajectories`` not a ``TrajectorySet`` (or ``None``), ``critiques`` not a
            ``CritiqueSet`` (or ``None``), ``user_model`` not a ``UserModel`` or
            ``utility`` not a string.
        ValueError: if ``lam`` is outside ``[0, 1]`` or ``utility`` is not one of
            ``critique.importance.UTILITIES``; as the terms' functions.
    """
    lam = real("lam", lam)
    if not (0.0 <= lam <= 1.0):
        raise ValueError(f"lam must be in [0, 1]; got {lam}")
    instance("trajectories", trajectories, TrajectorySet, optional=True)
    instance("critiques", critiques, CritiqueSet, optional=True)
    instance("user_model", user_model, UserModel)
    check_utility(utility)
    d = next((s.features.shape[2] for s in (trajectories, critiques) if s is not None), None)
    theta = _theta(theta, len(np.atleast_1d(theta)) if d is None else d)
    l2 = nonnegative("l2", l2)
    value, grad = -0.5 * l2 * float(theta @ theta), -l2 * theta
    if lam > 0 and trajectories is not None and len(trajectories):
        U, gU = trajectory_utility(theta, trajectories, utility=utility)
        value, grad = value + lam * U, grad + lam * gU
    if lam < 1 and critiques is not None and len(critiques):
        L, gL = expected_all_loss(theta, critiques, user_model)
        value, grad = value - (1 - lam) * L, grad - (1 - lam) * gL
    return float(value), grad
