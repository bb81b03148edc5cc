"""Optimisers for the objectives.

* ``fit`` maximises ``J_lambda`` (``critique.objectives.combined_objective``) with
  scipy's L-BFGS-B and the analytic gradient, from a warm start; ``utility`` picks
  the estimator of ``U`` (``critique.importance``; the paper's by default).
* ``fit_ccp`` minimises the critique loss ``L`` alone by the convex-concave
  procedure. Per state, ``L_i = logsumexp_a(z_ia) - logsumexp_a(z_ia + log q_ia)``
  with ``z = f . theta``: a convex function minus a convex function. Each step
  replaces the subtracted part by its tangent at the current ``theta`` and solves
  the remaining convex problem with cvxpy. The loss never increases from step to
  step. It shares no code with ``fit`` beyond the loss itself, so it is an
  independent check of it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np
import scipy.optimize

from critique.checks import instance, nonnegative, positive_int
from critique.data import CritiqueSet, TrajectorySet
from critique.importance import check_utility
from critique.objectives import combined_objective, expected_all_loss, naive_loss
from critique.softmax import log_softmax, masked_logits
from critique.threads import one_blas_thread
from critique.usermodel import PAPER_USER_MODEL, UserModel

__all__ = ["CRITIQUE_LOSSES", "FitResult", "fit", "fit_ccp", "fit_critiques"]


@dataclass(frozen=True)
class FitResult:
    """The outcome of an optimisation.

    Attributes:
        theta: ``(d,)`` the parameters found.
        value: the objective at ``theta`` (``J_lambda`` for ``fit``, ``L`` for ``fit_ccp``).
        iterations: optimiser iterations (L-BFGS-B iterations, or CCP steps).
        evaluations: objective evaluations (value and gradient, or convex solves).
        converged: whether the stopping rule was met before the iteration limit.
        message: the optimiser's own account of why it stopped.
    """

    theta: np.ndarray
    value: float
    iterations: int
    evaluations: int
    converged: bool
    message: str


def _n_features(theta0: np.ndarray | None, *sets: CritiqueSet | TrajectorySet | None) -> int:
    for s in sets:
        if s is not None:
            return s.features.shape[2]
    if theta0 is None:
        raise ValueError("give theta0 or at least one data set, so that d is known")
    return len(theta0)


def _start(theta0: np.ndarray | None, d: int) -> np.ndarray:
    """A float copy of the starting point ``theta0`` ``(d,)``; zeros (the uniform policy)
    when it is ``None``."""
    x0 = np.zeros(d) if theta0 is None else np.array(theta0, dtype=np.float64)
    if x0.shape != (d,):
        raise ValueError(f"theta0 must have shape ({d},); got {x0.shape}")
    return x0


def fit(
    lam: float,
    trajectories: TrajectorySet | None,
    critiques: CritiqueSet | None,
    user_model: UserModel = PAPER_USER_MODEL,
    *,
    theta0: np.ndarray | None = None,
    l2: float = 0.0,
    max_iter: int = 200,
    ftol: float = 1e-10,
    gtol: float = 1e-6,
    utility: str = "paper",
) -> FitResult:
    """``argmax_theta J_lambda(theta, C, T)`` by L-BFGS-B (line 8 of Algorithm 1).

    Args:
        lam: ``lambda`` in ``[0, 1]``.
        trajectories: practice data ``T`` (or ``None``).
        critiques: critique data ``C`` (or ``None``).
        user_model: the user model of the critique loss.
        theta0: the warm start (default zeros: the uniform policy).
        l2: regularisation weight (see ``critique.objectives``).
        max_iter: iteration limit of L-BFGS-B.
        ftol: stop when the relative decrease of ``-J`` falls below this.
        gtol: stop when the largest gradient component falls below this.
        utility: the estimator of ``U``, one of ``critique.importance.UTILITIES``
            (``"paper"``, the default, ``"truncated"``, ``"pois"`` or ``"pdis"``, which
            needs ``trajectories.has_steps``).

    Returns:
        A ``FitResult`` with ``value = J_lambda(theta)``.

    Raises:
        TypeError: if ``trajectories`` is not a ``TrajectorySet`` or ``None``,
            ``critiques`` not a ``CritiqueSet`` or ``None``, ``max_iter`` not an
            integer or ``ftol``/``gtol`` not a number; as
            :func:`critique.objectives.combined_objective` for the others.
        ValueError: if ``max_iter < 1`` or ``ftol``/``gtol`` is negative or not finite,
            or ``utility`` is not one of ``critique.importance.UTILITIES``.
    """
    _check_stopping(max_iter, ftol, gtol)
    check_utility(utility)
    instance("trajectories", trajectories, TrajectorySet, optional=True)
    instance("critiques", critiques, CritiqueSet, optional=True)
    d = _n_features(theta0, trajectories, critiques)
    x0 = _start(theta0, d)

    def negative(theta: np.ndarray) -> tuple[float, np.ndarray]:
        value, grad = combined_objective(theta, lam, trajectories, critiques, user_model, l2=l2,
                                         utility=utility)
        return -value, -grad

    res = _lbfgs(negative, x0, max_iter, ftol, gtol)
    return replace(res, value=-res.value)


CRITIQUE_LOSSES = ("expected_all", "naive", "naive_negatives")
_SOLVER_ACCURACY = 1e-8  # relative: a CCP step that raises the loss by less is solver noise


def fit_critiques(
    critiques: CritiqueSet,
    loss: str = "expected_all",
    user_model: UserModel = PAPER_USER_MODEL,
    *,
    theta0: np.ndarray | None = None,
    l2: float = 0.0,
    max_iter: int = 200,
    ftol: float = 1e-10,
    gtol: float = 1e-6,
) -> FitResult:
    """Minimise one critique loss by L-BFGS-B (pure supervised learning from ``C``).

    Args:
        critiques: the critique data.
        loss: ``"expected_all"`` (Theorem 1 under ``user_model``), ``"naive"`` (``c+``
            taken as ``O(s)``) or ``"naive_negatives"`` (plus ``-log(1 - pi(c-))``).
        user_model: the user model of ``"expected_all"``.
        theta0, l2, max_iter, ftol, gtol: as in :func:`fit`.

    Returns:
        A ``FitResult`` with ``value`` the loss (including the L2 term).

    Raises:
        TypeError, ValueError: as :func:`fit`, and for an unknown ``loss``.
    """
    instance("critiques", critiques, CritiqueSet)
    _check_stopping(max_iter, ftol, gtol)
    if loss not in CRITIQUE_LOSSES:
        raise ValueError(f"loss must be one of {CRITIQUE_LOSSES}; got {loss!r}")
    d = critiques.features.shape[2]
    x0 = _start(theta0, d)
    if loss == "expected_all":
        def f(theta):
            return expected_all_loss(theta, critiques, user_model, l2=l2)
    else:
        def f(theta):
            return naive_loss(theta, critiques, negatives=loss == "naive_negatives", l2=l2)
    return _lbfgs(f, x0, max_iter, ftol, gtol)


def _check_stopping(max_iter: int, ftol: float, gtol: float) -> None:
    """``max_iter`` an integer >= 1, ``ftol`` and ``gtol`` finite numbers >= 0."""
    positive_int("max_iter", max_iter)
    nonnegative("ftol", ftol)
    nonnegative("gtol", gtol)


def _lbfgs(f, x0: np.ndarray, max_iter: int, ftol: float, gtol: float) -> FitResult:
    """Minimise ``f(theta) -> (value, grad)`` with scipy's L-BFGS-B."""
    with one_blas_thread():  # BLAS on 27 numbers: waking a thread pool costs more
        res = scipy.optimize.minimize(f, x0, jac=True, method="L-BFGS-B",
                                      options={"maxiter": max_iter, "ftol": ftol, "gtol": gtol})
    return FitResult(theta=res.x, value=float(res.fun), iterations=int(res.nit),
                     evaluations=int(res.nfev), converged=bool(res.success),
                     message=str(res.message))


def fit_ccp(
    critiques: CritiqueSet,
    user_model: UserModel = PAPER_USER_MODEL,
    *,
    theta0: np.ndarray | None = None,
    l2: float = 0.0,
    max_iter: int = 500,
    tol: float = 1e-10,
    solver: str = "CLARABEL",
) -> FitResult:
    """``argmin_theta L(theta, C) + l2/2 ||theta||^2`` by the convex-concave procedure.

    Step ``k`` solves ``min_theta sum_i logsumexp(z_i) - g_k . theta + l2/2 ||theta||^2``
    with ``g_k = sum_i E_{a ~ pi q}[f(s_i, a)]`` at ``theta_k`` (the gradient of the
    subtracted part), until the loss decreases by less than ``tol`` relative. A step
    that raises the loss (the conic solver's inaccuracy) ends the procedure at the
    better point; it counts as converged if the rise is below 1e-8 relative.

    When the critiques can be fitted perfectly the infimum lies at infinity and
    a subproblem is unbounded; give ``l2 > 0`` then.

    Args:
        critiques: critique data ``C`` (non-empty).
        user_model: the user model of the loss.
        theta0: the starting point (default zeros).
        l2: regularisation weight.
        max_iter: limit on CCP steps.
        tol: relative decrease of the loss below which the procedure stops.
        solver: the cvxpy solver for the convex subproblems (exponential cone).

    Returns:
        A ``FitResult`` with ``value = L(theta) + l2/2 ||theta||^2``.

    Raises:
        TypeError: if ``critiques`` is not a ``CritiqueSet``, ``user_model`` not a
            ``UserModel``, ``max_iter`` not an integer or ``tol`` not a number.
        ValueError: if ``critiques`` is empty, ``max_iter < 1`` or ``tol`` is
            negative or not finite.
        RuntimeError: if a convex subproblem is not solved to optimality.
    """
    instance("critiques", critiques, CritiqueSet)
    instance("user_model", user_model, UserModel)
    positive_int("max_iter", max_iter)
    nonnegative("tol", tol)
    import cvxpy as cp  # imported here: cvxpy is slow to import and only this needs it

    if len(critiques) == 0:
        raise ValueError("fit_ccp needs at least one critiqued state")
    X, mask = critiques.features, critiques.mask
    d = X.shape[2]
    theta = _start(theta0, d)
    logq = user_model.log_membership(critiques.plus, critiques.minus)

    var, g = cp.Variable(d), cp.Parameter(d)
    convex = []  # sum_i logsumexp over the legal actions of state i, grouped by count
    n_legal = mask.sum(axis=1)
    for n in np.unique(n_legal):
        rows = np.flatnonzero(n_legal == n)
        F = np.stack([X[i][mask[i]] for i in rows])  # (m, n, d)
        Z = cp.reshape(F.reshape(-1, d) @ var, (len(rows), int(n)), order="C")
        convex.append(cp.sum(cp.log_sum_exp(Z, axis=1)))
    problem = cp.Problem(cp.Minimize(cp.sum(convex) - g @ var + 0.5 * l2 * cp.sum_squares(var)))

    loss = expected_all_loss(theta, critiques, user_model, l2=l2)[0]
    converged, steps, message = False, 0, "iteration limit reached"
    for steps in range(1, max_iter + 1):
        lp = log_softmax(masked_logits(theta, X, mask)) + logq
        piq = np.exp(lp - lp.max(axis=1, keepdims=True))
        piq /= piq.sum(axis=1, keepdims=True)
        g.value = np.einsum("ma,mad->d", piq, X)
        with warnings.catch_warnings():  # an inaccurate step is caught by the descent test below
            warnings.filterwarnings("ignore", "Solution may be inaccurate", UserWarning)
            problem.solve(solver=solver)
        if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            raise RuntimeError(f"CCP step {steps}: convex subproblem is {problem.status} "
                               "(give l2 > 0 if the critiques can be fitted perfectly)")
        new_theta = np.asarray(var.value, dtype=np.float64)
        new_loss = expected_all_loss(new_theta, critiques, user_model, l2=l2)[0]
        if new_loss > loss:  # solver inaccuracy: keep the better point and stop
            rise = new_loss - loss
            converged = rise <= _SOLVER_ACCURACY * max(1.0, abs(loss))
            message = (f"a convex step raised the loss by {rise:.3g}, "
                       + ("within the solver's accuracy" if converged else "far more than "
                          "the solver's accuracy: not converged"))
            break
        theta, decrease, loss = new_theta, loss - new_loss, new_loss
        if decrease <= tol * max(1.0, abs(loss)):
            converged, message = True, "relative decrease below tol"
            break
    return FitResult(theta=theta, value=float(loss), iterations=steps, evaluations=steps,
                     converged=converged, message=message)
