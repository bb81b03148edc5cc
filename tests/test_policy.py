import numpy as np
import pytest

from critique import LogLinearPolicy
from critique.policy import expected_features, grad_log_prob, log_probs, probs, sample


def _instance(rng, N=50, A=10, d=7):
    X = rng.normal(size=(N, A, d))
    mask = rng.random((N, A)) > 0.3
    mask[:, 3] = True
    return rng.normal(size=d), X, mask


def test_probs_are_a_masked_softmax(rng):
    theta, X, mask = _instance(rng)
    p = probs(theta, X, mask)
    assert np.all(p[~mask] == 0.0)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    z = np.einsum("nad,d->na", X, theta)
    e = np.where(mask, np.exp(z), 0.0)
    np.testing.assert_allclose(p, e / e.sum(axis=1, keepdims=True))


def test_large_logits_stay_finite(rng):
    theta, X, mask = _instance(rng)
    theta = theta / np.abs(np.einsum("nad,d->na", X, theta)).max() * 1e3
    lp = log_probs(theta, X, mask)
    assert np.isfinite(lp[mask]).all() and np.all(lp[~mask] == -np.inf)
    assert np.isfinite(grad_log_prob(theta, X, mask, np.full(len(X), 3))).all()


def test_sample_frequencies_match_probs_and_never_pick_masked(rng):
    theta, X, mask = _instance(rng, N=1, A=6, d=3)
    Xr, mr = np.repeat(X, 40000, axis=0), np.repeat(mask, 40000, axis=0)
    a = sample(theta, Xr, mr, rng=rng)
    p = probs(theta, X, mask)[0]
    freq = np.bincount(a, minlength=6) / len(a)
    assert np.all(freq[~mask[0]] == 0)
    # each frequency within 4 binomial standard errors of its probability
    assert np.all(np.abs(freq - p) <= 4 * np.sqrt(p * (1 - p) / len(a)) + 1e-12), (freq, p)


def test_temperature_flattens_the_policy(rng):
    theta, X, mask = _instance(rng, N=1)
    pol_hot = LogLinearPolicy(theta, temperature=1e6)
    p = pol_hot.probs(X, mask)[0]
    np.testing.assert_allclose(p[mask[0]], 1 / mask[0].sum(), rtol=1e-4)


def test_grad_log_prob_matches_finite_differences(rng):
    theta, X, mask = _instance(rng, N=4)
    a = np.array([3, 3, 3, 3])
    g = grad_log_prob(theta, X, mask, a)
    h = 1e-6
    for k in range(len(theta)):
        e = np.eye(len(theta))[k] * h
        num = (log_probs(theta + e, X, mask)[:, 3] - log_probs(theta - e, X, mask)[:, 3]) / (2 * h)
        np.testing.assert_allclose(g[:, k], num, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(
        g, X[:, 3] - expected_features(theta, X, mask), rtol=1e-12)


def test_errors_name_the_problem(rng):
    theta, X, mask = _instance(rng, N=3)
    mask[1] = False
    with pytest.raises(ValueError, match="state 1 has no legal action"):
        log_probs(theta, X, mask)
    mask[1, 0] = True
    with pytest.raises(ValueError, match="theta must have shape"):
        probs(theta[:-1], X, mask)
    with pytest.raises(ValueError, match="explicit rng"):
        sample(theta, X, mask, rng=None)
    mask[2, 5] = False
    with pytest.raises(ValueError, match="state 2: action 5 is masked"):
        grad_log_prob(theta, X, mask, np.array([3, 0, 5]))
    with pytest.raises(ValueError, match="theta is not finite at component 1"):
        log_probs(np.where(np.arange(len(theta)) == 1, np.nan, theta), X, mask)
    X[0, 2, 1] = np.inf
    with pytest.raises(ValueError, match=r"state 0, action 2: feature 1 is not finite"):
        sample(theta, X, mask, rng=rng)
    with pytest.raises(ValueError, match="temperature must be a positive"):
        sample(theta, X, mask, rng=rng, temperature="hot")
    with pytest.raises(ValueError, match="temperature must be a positive"):
        LogLinearPolicy(theta, temperature=0.0)


def test_masked_features_are_never_read(rng):
    theta, X, mask = _instance(rng, N=4)
    clean = X.copy()
    X[~mask] = np.nan
    np.testing.assert_array_equal(log_probs(theta, X, mask), log_probs(theta, clean, mask))
    np.testing.assert_array_equal(expected_features(theta, X, mask),
                                  expected_features(theta, clean, mask))
