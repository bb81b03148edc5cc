import numpy as np
import pytest

from critique import UserModel, fit, fit_ccp
from critique.objectives import combined_objective, expected_all_loss
from critique.optimize import fit_critiques
from tests.helpers import consistent_critiques, random_critiques, random_trajectories

L2 = 0.05


def _stationary(res, C, model) -> bool:
    """L-BFGS-B's own convergence flag, or a gradient at rounding level. At ``ftol=1e-14``
    its line search can end "ABNORMAL" at the optimum, when rounding noise exceeds the
    decrease it looks for: seed 0 of the last test does so on an AMD EPYC with OpenBLAS's
    Haswell kernels, with the largest gradient component at 2.1e-8 and a loss below
    CCP's, while other machines report convergence."""
    if res.converged:
        return True
    return float(np.abs(expected_all_loss(res.theta, C, model, l2=L2)[1]).max()) <= 1e-6


def _agree(fit_loss: float, ccp_loss: float) -> None:
    assert abs(fit_loss - ccp_loss) <= 1e-4 * abs(ccp_loss), (fit_loss, ccp_loss)
    # "fit never worse", up to the accuracy of the conic solver inside CCP
    assert fit_loss <= ccp_loss + 1e-9 * abs(ccp_loss), (fit_loss, ccp_loss)


@pytest.mark.parametrize("seed", range(3))
def test_fit_and_ccp_agree_on_convex_instances(seed):
    """One good label per state and q = 0 elsewhere: multinomial logistic regression."""
    rng = np.random.default_rng(seed)
    C = random_critiques(rng, M=25, A=6, d=4, empty_minus=True)
    plus = np.zeros_like(C.plus)
    plus[np.arange(len(C)), np.argmax(C.mask, axis=1)] = True
    C = type(C)(C.features, C.mask, plus, C.minus)
    model = UserModel(0.0, 0.0, 0.0)
    a = fit(0.0, None, C, model, l2=L2, ftol=1e-14, gtol=1e-9)
    b = fit_ccp(C, model, l2=L2, tol=1e-12, max_iter=2000)
    assert _stationary(a, C, model) and b.converged
    np.testing.assert_allclose(-a.value, expected_all_loss(a.theta, C, model, l2=L2)[0])
    _agree(-a.value, b.value)


@pytest.mark.parametrize("seed", range(8))
def test_fit_and_ccp_agree_on_consistent_random_critiques(seed):
    """Random critique sets labelled by a hidden linear scorer (up to 2 good and 2 bad
    actions per state): from theta = 0 both methods nearly always reach the same loss
    (benchmarks/optimizer_agreement.py: 199 of 200 such sets, seeds 0-99 with both
    models; in the other, seed 75, CCP found a lower local minimum). On unstructured
    labels see the next test."""
    rng = np.random.default_rng(100 + seed)
    C = consistent_critiques(rng)
    model = [UserModel(), UserModel(0.1, 0.2, 0.3)][seed % 2]
    a = fit(0.0, None, C, model, l2=L2, ftol=1e-14, gtol=1e-9)
    b = fit_ccp(C, model, l2=L2, tol=1e-12, max_iter=2000)
    assert _stationary(a, C, model) and b.converged
    _agree(-a.value, b.value)


@pytest.mark.parametrize("seed", range(4))
def test_fit_and_ccp_share_their_optima(seed):
    """The loss is not convex in general: from theta = 0 the two methods can end in
    different local minima (benchmarks/optimizer_agreement.py: 5 of 77 sets with random
    labels; CCP lower in 4, fit in 1). Each must still confirm the other's point:
    warm-started there, it stays at the same loss."""
    rng = np.random.default_rng(seed)
    C = random_critiques(rng, M=25, A=6, d=4)
    model = [UserModel(), UserModel(0.1, 0.2, 0.3)][seed % 2]
    a = fit(0.0, None, C, model, l2=L2, ftol=1e-14, gtol=1e-9)
    b = fit_ccp(C, model, l2=L2, tol=1e-12, max_iter=2000)
    assert _stationary(a, C, model) and b.converged
    from_b = fit(0.0, None, C, model, l2=L2, theta0=b.theta, ftol=1e-14, gtol=1e-9)
    _agree(-from_b.value, b.value)
    from_a = fit_ccp(C, model, l2=L2, theta0=a.theta, tol=1e-12, max_iter=2000)
    _agree(-a.value, from_a.value)


def test_fit_improves_from_a_warm_start(rng):
    T = random_trajectories(rng, J=10)
    C = random_critiques(rng)
    theta0 = rng.normal(size=5)
    res = fit(0.5, T, C, theta0=theta0, l2=0.1)
    assert res.value >= combined_objective(theta0, 0.5, T, C, l2=0.1)[0]
    np.testing.assert_allclose(res.value, combined_objective(res.theta, 0.5, T, C, l2=0.1)[0])
    warm = fit(0.5, T, C, theta0=res.theta, l2=0.1)
    assert warm.iterations <= 2


def test_fit_errors():
    with pytest.raises(ValueError, match="theta0"):
        fit(0.5, None, None)
    with pytest.raises(ValueError, match="theta0 must have shape"):
        fit(0.5, None, random_critiques(np.random.default_rng(0)), theta0=np.zeros(3))
    C = random_critiques(np.random.default_rng(0))
    with pytest.raises(TypeError, match="critiques must be a CritiqueSet or None; got list"):
        fit(0.0, None, [C])
    with pytest.raises(TypeError, match="trajectories must be a TrajectorySet or None; got "
                                        "CritiqueSet"):
        fit(1.0, C, None)


@pytest.mark.parametrize("kwargs, error, message", [
    ({"max_iter": -1}, ValueError, "max_iter must be an integer >= 1; got -1"),
    ({"max_iter": 0}, ValueError, "max_iter must be an integer >= 1; got 0"),
    ({"max_iter": 2.5}, TypeError, "max_iter must be an integer; got float"),
    ({"max_iter": True}, TypeError, "max_iter must be an integer; got bool"),
    ({"ftol": -1}, ValueError, "ftol must be a finite number >= 0; got -1"),
    ({"ftol": float("nan")}, ValueError, "ftol must be a finite number >= 0; got nan"),
    ({"ftol": "1e-9"}, TypeError, "ftol must be a real number; got str"),
    ({"gtol": -1e-3}, ValueError, "gtol must be a finite number >= 0; got -0.001"),
    ({"gtol": float("inf")}, ValueError, "gtol must be a finite number >= 0; got inf"),
])
def test_fit_rejects_bad_stopping_rules(kwargs, error, message):
    C = random_critiques(np.random.default_rng(0))
    for call in (lambda: fit(0.5, None, C, **kwargs), lambda: fit_critiques(C, **kwargs)):
        with pytest.raises(error, match=message):
            call()


@pytest.mark.parametrize("kwargs, error, message", [
    ({"max_iter": -1}, ValueError, "max_iter must be an integer >= 1; got -1"),
    ({"max_iter": 1.0}, TypeError, "max_iter must be an integer; got float"),
    ({"tol": -1}, ValueError, "tol must be a finite number >= 0; got -1"),
])
def test_fit_ccp_rejects_bad_stopping_rules(kwargs, error, message):
    C = random_critiques(np.random.default_rng(0))
    with pytest.raises(error, match=message):
        fit_ccp(C, l2=0.1, **kwargs)
