import numpy as np
import pytest

from critique import CritiqueSet, TrajectorySet, UserModel
from critique.objectives import (
    combined_objective,
    effective_sample_size,
    expected_all_loss,
    importance_weights,
    naive_loss,
    trajectory_utility,
)
from critique.policy import log_probs, probs, sample
from tests.helpers import check_gradient, random_critiques, random_trajectories

MODELS = [UserModel(), UserModel(0.1, 0.2, 0.3), UserModel(0.0, 0.3, 0.9)]


@pytest.mark.parametrize("empty", [None, "plus", "minus"])
@pytest.mark.parametrize("model", MODELS, ids=str)
def test_expected_all_gradient(rng, model, empty):
    C = random_critiques(rng, empty_plus=empty == "plus", empty_minus=empty == "minus")
    theta = rng.normal(size=5)
    check_gradient(lambda t: expected_all_loss(t, C, model), theta)
    check_gradient(lambda t: expected_all_loss(t, C, model, l2=0.3), theta)


@pytest.mark.parametrize("negatives", [False, True])
@pytest.mark.parametrize("empty", [None, "plus", "minus"])
def test_naive_gradient(rng, negatives, empty):
    C = random_critiques(rng, empty_plus=empty == "plus", empty_minus=empty == "minus")
    check_gradient(lambda t: naive_loss(t, C, negatives), rng.normal(size=5))


def test_utility_and_combined_gradients(rng):
    T = random_trajectories(rng, behaviour=rng.normal(size=5) * 0.5)
    C = random_critiques(rng)
    theta = rng.normal(size=5) * 0.5
    check_gradient(lambda t: trajectory_utility(t, T), theta)
    check_gradient(lambda t: trajectory_utility(t, T, l2=0.2), theta)
    for lam in (0.0, 0.3, 1.0):
        check_gradient(lambda t, lam=lam: combined_objective(t, lam, T, C, MODELS[1], l2=0.1),
                       theta)


def test_paper_model_loss_is_log_one_plus_minus(rng):
    C = random_critiques(rng, M=30)
    theta = rng.normal(size=5)
    p = probs(theta, C.features, C.mask)
    paper = -np.log(1 + (p * C.plus).sum(1) - (p * C.minus).sum(1)).sum()
    value, _ = expected_all_loss(theta, C, UserModel(0.0, 0.0, 0.5))
    # L = -sum log(0.5 (1 + pi(c+) - pi(c-))) = paper + M log 2
    np.testing.assert_allclose(value, paper + len(C) * np.log(2), rtol=1e-12)


def test_naive_loss_values(rng):
    C = random_critiques(rng, M=30)
    theta = rng.normal(size=5)
    p = probs(theta, C.features, C.mask)
    pp, pm = (p * C.plus).sum(1), (p * C.minus).sum(1)
    has_p, has_m = C.plus.any(1), C.minus.any(1)
    assert has_p.any() and has_m.any() and not has_p.all()
    np.testing.assert_allclose(naive_loss(theta, C)[0], -np.log(pp[has_p]).sum())
    np.testing.assert_allclose(naive_loss(theta, C, negatives=True)[0],
                               -np.log(pp[has_p]).sum() - np.log(1 - pm[has_m]).sum())


def _toy(theta_b, rng, J):
    """One decision per trajectory, 3 actions with features eye(3) and reward = action."""
    X = np.tile(np.eye(3), (J, 1, 1))
    mask = np.ones((J, 3), bool)
    a = sample(theta_b, X, mask, rng=rng)
    logp = log_probs(theta_b, X, mask)[np.arange(J), a]
    return TrajectorySet(X, mask, a, logp, np.arange(J + 1), a.astype(float))


def test_importance_sampled_utility_is_unbiased_on_a_toy_problem(rng):
    theta_b, theta = np.zeros(3), np.array([0.5, -1.0, 1.2])
    truth = probs(theta, np.eye(3)[None], np.ones((1, 3), bool))[0] @ np.arange(3)
    J, runs = 50, 2000
    estimates = np.array([trajectory_utility(theta, _toy(theta_b, rng, J))[0]
                          for _ in range(runs)])
    # Self-normalised IS has O(1/J) bias; with J = 50 it is far below the tolerance,
    # which is 4 standard errors of the mean of the runs.
    tol = 4 * estimates.std(ddof=1) / np.sqrt(runs)
    assert abs(estimates.mean() - truth) < tol, (estimates.mean(), truth, tol)


def test_on_policy_utility_is_the_plain_average(rng):
    theta = rng.normal(size=5)
    T = random_trajectories(rng, J=20, behaviour=theta)
    value, _ = trajectory_utility(theta, T)
    np.testing.assert_allclose(value, T.returns.mean(), rtol=1e-12)
    np.testing.assert_allclose(effective_sample_size(theta, T), 20.0, rtol=1e-12)


def test_long_trajectory_and_large_logits_stay_finite(rng):
    T = random_trajectories(rng, J=2, max_len=1, behaviour=np.zeros(5))
    N = 10000
    X = rng.normal(size=(N, 6, 5))
    mask = np.ones((N, 6), bool)
    a = rng.integers(0, 6, N)
    long = TrajectorySet(X, mask, a, np.full(N, -np.log(6)), [0, N // 2, N], [1.0, -1.0])
    for theta in (rng.normal(size=5), rng.normal(size=5) * 300):
        for t in (long, T):
            value, grad = trajectory_utility(theta, t)
            ess = effective_sample_size(theta, t)
            assert np.isfinite(value) and np.isfinite(grad).all() and 1 <= ess <= len(t)
    C = random_critiques(rng, M=50)
    theta = rng.normal(size=5)
    theta *= 1e3 / np.abs(np.einsum("mad,d->ma", C.features, theta)).max()
    for value, grad in (expected_all_loss(theta, C, UserModel(0.1, 0.1, 0.5)),
                        naive_loss(theta, C, negatives=False),
                        combined_objective(theta, 0.5, T, C, UserModel(0.1, 0.1, 0.5))):
        assert np.isfinite(value) and np.isfinite(grad).all()


def test_zero_likelihood_state_is_rejected():
    X = np.zeros((2, 3, 2))
    mask = np.array([[True, True, False], [True, True, True]])
    plus = np.array([[True, False, False], [False, False, False]])
    C = CritiqueSet(X, mask, plus, np.zeros((2, 3), bool))
    # delta = 0: state 1 has no label, so every legal action has q = 0
    with pytest.raises(ValueError, match="state 1: expected ALL likelihood is 0"):
        expected_all_loss(np.zeros(2), C, UserModel(0.0, 0.0, 0.0))
    minus = np.array([[False, False, False], [True, True, True]])
    C = CritiqueSet(X, mask, np.zeros((2, 3), bool), minus)
    with pytest.raises(ValueError, match="state 1: every legal action is in c-"):
        naive_loss(np.zeros(2), C, negatives=True)


def test_bad_arguments(rng):
    C = random_critiques(rng)
    with pytest.raises(ValueError, match="theta must have shape"):
        expected_all_loss(np.zeros(4), C)
    with pytest.raises(ValueError, match="lam must be in"):
        combined_objective(np.zeros(5), 1.5, None, C)
    with pytest.raises(ValueError, match="l2"):
        naive_loss(np.zeros(5), C, l2=-1.0)
    # theta is checked even when no term is computed
    with pytest.raises(ValueError, match="theta must have shape"):
        combined_objective(np.zeros(4), 1.0, None, C)
    with pytest.raises(ValueError, match="theta must be finite"):
        combined_objective(np.full(5, np.nan), 0.5, None, None)


def test_empty_sets_and_zero_weights(rng):
    C, T = random_critiques(rng), random_trajectories(rng)
    theta = rng.normal(size=5)
    assert expected_all_loss(theta, C.prefix(0))[0] == 0.0
    assert trajectory_utility(theta, T.prefix(0))[0] == 0.0
    assert effective_sample_size(theta, T.prefix(0)) == 0.0
    np.testing.assert_allclose(combined_objective(theta, 1.0, T, C)[0],
                               trajectory_utility(theta, T)[0])
    np.testing.assert_allclose(combined_objective(theta, 0.0, T, C)[0],
                               -expected_all_loss(theta, C)[0])


def test_utility_returns_value_and_gradient_whatever_its_arguments(rng):
    theta = rng.normal(size=5) * 0.5
    T = random_trajectories(rng, J=20, behaviour=rng.normal(size=5) * 0.5)
    value, _ = trajectory_utility(theta, T)
    wbar = np.exp(importance_weights(theta, T))
    np.testing.assert_allclose(value, wbar @ T.returns, rtol=1e-12)
    assert effective_sample_size(theta, T) == 1.0 / (wbar @ wbar)
    assert isinstance(effective_sample_size(theta, T), float)
    with pytest.raises(TypeError, match="return_ess"):
        trajectory_utility(theta, T, return_ess=True)


def _one_decision_each(X):
    """Trajectories of one decision each, action 0 taken; features ``X (J, 2, 1)``."""
    J = len(X)
    return TrajectorySet(X, np.ones((J, 2), bool), np.zeros(J, int), np.full(J, np.log(0.5)),
                         np.arange(J + 1), np.arange(J, dtype=float))


def test_overflowing_logits_are_named_not_returned_as_nan():
    theta = np.array([1e110])
    # decision 1's logit of action 0 is 1e110 * 1e200 = inf
    T = _one_decision_each(np.array([[[1.0], [0.0]], [[1e200], [0.0]]]))
    message = r"trajectory 1, decision 1, action 0: the logit theta \. f overflows \(inf\)"
    for f in (trajectory_utility, effective_sample_size, importance_weights,
              lambda t, T: combined_objective(t, 0.5, T, None)):
        with pytest.raises(ValueError, match=message):
            f(theta, T)
    # finite logits 1e308 and -1e308: the taken action's log-probability is -inf in
    # every trajectory, so no weight is defined
    T = _one_decision_each(np.array([[[-1e154], [1e154]]]))
    with pytest.raises(ValueError, match=r"trajectory 0, decision 0: log pi_theta\(a\|s\) "
                                         r"overflows \(-inf\) in every trajectory"):
        trajectory_utility(np.array([1e154]), T)
    # in one trajectory of two it is a weight of 0, as it should be
    T = _one_decision_each(np.array([[[-1e154], [1e154]], [[0.0], [0.0]]]))
    value, grad = trajectory_utility(np.array([1e154]), T)
    assert value == T.returns[1] and np.isfinite(grad).all()


def test_infinite_logit_is_named_in_the_critique_losses():
    theta = np.array([1e110])
    z = np.zeros((2, 2), bool)
    for big in (1e200, -1e200):
        X = np.array([[[1.0], [0.0]], [[big], [0.0]]])
        C = CritiqueSet(X, np.ones((2, 2), bool), np.array([[True, False]] * 2), z)
        value = np.sign(big) * np.inf
        message = rf"state 1, action 0: the logit theta \. f overflows \({value}\)"
        losses = [lambda t, C: naive_loss(t, C), lambda t, C: naive_loss(t, C, negatives=True)]
        if big > 0:  # a logit of -inf is a probability of 0, which the expected ALL loss allows
            losses += [lambda t, C: expected_all_loss(t, C, UserModel(0.0, 0.0, 0.0)),
                       expected_all_loss, lambda t, C: combined_objective(t, 0.5, None, C)]
        for f in losses:
            with pytest.raises(ValueError, match=message):
                f(theta, C)


def test_wrong_types_and_misplaced_arguments_name_the_argument(rng):
    C, T, th = random_critiques(rng), random_trajectories(rng), np.zeros(5)
    J, U, ess = combined_objective, trajectory_utility, effective_sample_size
    traj = "trajectories must be a TrajectorySet; got"
    cases = [
        (lambda: J(th, T, C, 0.5), "lam must be a real number; got TrajectorySet"),
        (lambda: J(th, "0.5", T, C), "lam must be a real number; got str"),
        (lambda: J(th, True, T, C), "lam must be a real number; got bool"),
        (lambda: J(th, 0.5, C, T), "trajectories must be a TrajectorySet or None; got CritiqueSet"),
        (lambda: J(th, 0.5, T, T), "critiques must be a CritiqueSet or None; got TrajectorySet"),
        (lambda: J(th, 0.5, T, C, 0.1), "user_model must be a UserModel; got float"),
        (lambda: J(T, 0.5, T, C), "theta must be an array of real numbers; got TrajectorySet"),
        (lambda: expected_all_loss(["1"] * 27, C), "theta must be an array of real numbers; "
                                                   "got dtype <U1"),
        (lambda: expected_all_loss(np.ones(27, bool), C), "theta must be an array of real "
                                                          "numbers; got dtype bool"),
        (lambda: J(th, 0.5, T, C, l2="0.1"), "l2 must be a real number; got str"),
        (lambda: expected_all_loss(th, T), "critiques must be a CritiqueSet; got TrajectorySet"),
        (lambda: expected_all_loss(th, C, 0.5), "user_model must be a UserModel; got float"),
        (lambda: naive_loss(th, C, UserModel()), "negatives must be a bool; got UserModel"),
        (lambda: naive_loss(th, T), "critiques must be a CritiqueSet; got TrajectorySet"),
        (lambda: U(th, C), f"{traj} CritiqueSet"),
        (lambda: ess(th, C), f"{traj} CritiqueSet"),
        (lambda: importance_weights(th, None), f"{traj} NoneType"),
    ]
    for call, message in cases:
        with pytest.raises(TypeError, match=message):
            call()
    # numpy scalars are numbers
    np.testing.assert_allclose(J(th, np.float64(0.5), T, C, l2=np.float32(0.1))[0],
                               J(th, 0.5, T, C, l2=0.1)[0])
