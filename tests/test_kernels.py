"""The compiled feature passes agree with numpy and are deterministic."""

import numpy as np
import pytest

from critique.kernels import row_dots, score_sum, shifted_logits, weighted_row_sum
from critique.objectives import trajectory_utility
from tests.helpers import random_trajectories


@pytest.mark.parametrize("shape", [(0, 4, 3), (1, 1, 1), (7, 10, 27), (50, 6, 5)])
def test_row_dots_equal_numpy(shape):
    rng = np.random.default_rng(1)
    X, theta = rng.normal(size=shape), rng.normal(size=shape[-1])
    np.testing.assert_allclose(row_dots(X, theta), X @ theta, rtol=1e-13, atol=1e-13)
    assert row_dots(X, theta).shape == shape[:-1]


def test_row_dots_accept_views_and_ints():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(6, 8, 5))[:, ::2]  # not contiguous
    np.testing.assert_allclose(row_dots(X, np.arange(5)), X @ np.arange(5), rtol=1e-13)


def test_weighted_row_sum_equal_numpy_and_skip_zeros():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(40, 10, 27))
    G = rng.normal(size=(40, 10)) * (rng.random((40, 10)) < 0.5)
    np.testing.assert_allclose(weighted_row_sum(G, X), G.ravel() @ X.reshape(-1, 27),
                               rtol=1e-12, atol=1e-12)
    X[G == 0] = np.nan  # rows with a zero coefficient are never read
    assert np.isfinite(weighted_row_sum(G, X)).all()


def test_weighted_row_sum_names_a_shape_mismatch():
    with pytest.raises(ValueError, match="G has shape"):
        weighted_row_sum(np.ones((3, 4)), np.ones((3, 5, 2)))


def test_kernels_check_theta_offsets_and_actions():
    X, mask = np.ones((4, 3, 5)), np.ones((4, 3), bool)
    with pytest.raises(ValueError, match=r"theta has shape \(2,\); expected \(5,\)"):
        row_dots(X, np.ones(2), mask)
    with pytest.raises(ValueError, match="theta has shape"):
        shifted_logits(X, np.ones(6), mask)
    e, total = np.ones((4, 3)), np.full(4, 3.0)
    with pytest.raises(ValueError, match="offsets must rise from 0 to N = 4"):
        score_sum(X, e, total, np.zeros(4, np.int64), np.array([0, 100]), np.ones(1))
    with pytest.raises(ValueError, match=r"actions must be in \[0, 3\)"):
        score_sum(X, e, total, np.array([0, 1, 2, 3]), np.array([0, 4]), np.ones(1))


def test_utility_is_bit_identical_across_calls():
    rng = np.random.default_rng(4)
    T = random_trajectories(rng, J=30, A=10, d=27, max_len=40)
    theta = rng.normal(size=27)
    first = trajectory_utility(theta, T)
    for _ in range(3):
        again = trajectory_utility(theta.copy(), T)
        assert again[0] == first[0] and np.array_equal(again[1], first[1])


def test_utility_matches_a_plain_numpy_formula():
    rng = np.random.default_rng(5)
    T = random_trajectories(rng, J=25, A=10, d=27, max_len=30)
    theta = rng.normal(size=27) * 0.5
    z = np.where(T.mask, T.features @ theta, -np.inf)
    logpi = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
    rows = np.arange(T.n_decisions)
    lw = np.bincount(T.trajectory_index, logpi[rows, T.actions] - T.behaviour_logp)
    w = np.exp(lw - lw.max())
    w /= w.sum()
    U = w @ T.returns
    score = T.features[rows, T.actions] - np.einsum("na,nad->nd", np.exp(logpi), T.features)
    per_traj = np.zeros((len(T), 27))
    np.add.at(per_traj, T.trajectory_index, score)
    value, grad = trajectory_utility(theta, T)
    np.testing.assert_allclose(value, U, rtol=1e-12)
    np.testing.assert_allclose(grad, (w * (T.returns - U)) @ per_traj, rtol=1e-9, atol=1e-12)


def test_row_dots_put_minus_inf_on_masked_rows_without_reading_them():
    rng = np.random.default_rng(6)
    X = rng.normal(size=(20, 10, 27))
    mask = rng.random((20, 10)) < 0.7
    X[~mask] = np.nan
    z = row_dots(X, rng.normal(size=27), mask)
    assert np.isneginf(z[~mask]).all() and np.isfinite(z[mask]).all()
    with pytest.raises(ValueError, match="mask has shape"):
        row_dots(X, np.ones(27), mask[:, :5])


def test_shifted_logits_equal_numpy_and_skip_masked_features():
    rng = np.random.default_rng(7)
    X, theta = rng.normal(size=(30, 10, 27)), rng.normal(size=27)
    mask = rng.random((30, 10)) < 0.7
    mask[:, 3] = True
    z = np.where(mask, X @ theta, -np.inf)
    X[~mask] = np.nan  # masked features are never read
    shifted = shifted_logits(X, theta, mask)
    np.testing.assert_allclose(shifted[mask], (z - z.max(axis=1, keepdims=True))[mask],
                               rtol=1e-12, atol=1e-12)
    assert np.isneginf(shifted[~mask]).all() and (shifted.max(axis=1) == 0).all()
    filled = shifted_logits(X, theta, mask, fill=0.0)  # the utility's choice
    np.testing.assert_array_equal(filled[mask], shifted[mask])
    assert (filled[~mask] == 0).all()
    with pytest.raises(ValueError, match="mask has shape"):
        shifted_logits(X, theta, mask[:, :5])
    with pytest.raises(ValueError, match=r"X must be \(N, A, d\)"):
        shifted_logits(X[0], theta, mask[0])


def test_score_sum_equals_per_trajectory_scores_and_skips_zero_coefficients():
    rng = np.random.default_rng(8)
    T = random_trajectories(rng, J=12, A=10, d=27, max_len=15)
    theta = rng.normal(size=27)
    z = np.where(T.mask, T.features @ theta, -np.inf)
    e = np.exp(z - z.max(axis=1, keepdims=True))
    total = e.sum(axis=1)
    pi = e / total[:, None]
    rows = np.arange(T.n_decisions)
    score = T.features[rows, T.actions] - np.einsum("na,nad->nd", pi, T.features)
    per_traj = np.zeros((len(T), 27))
    np.add.at(per_traj, T.trajectory_index, score)
    c = rng.normal(size=len(T)) * (np.arange(len(T)) % 3 != 0)
    X = T.features.copy()
    X[np.isin(T.trajectory_index, np.flatnonzero(c == 0))] = np.nan  # never read
    got = score_sum(X, e, total, T.actions, T.offsets, c)
    np.testing.assert_allclose(got, c @ per_traj, rtol=1e-10, atol=1e-10)
    with pytest.raises(ValueError, match="c has shape"):
        score_sum(X, e, total, T.actions, T.offsets, c[:-1])
