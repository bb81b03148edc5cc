"""The compiled feature passes agree with numpy and are deterministic."""

import numpy as np
import pytest

from critique.kernels import row_dots, trajectory_scores, weighted_row_sum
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
    acts, offsets = np.zeros(4, np.int64), np.array([0, 4])
    with pytest.raises(ValueError, match=r"theta has shape \(2,\); expected \(5,\)"):
        row_dots(X, np.ones(2), mask)
    with pytest.raises(ValueError, match="theta has shape"):
        trajectory_scores(X, np.ones(6), mask, acts, offsets)
    with pytest.raises(ValueError, match="offsets must rise from 0 to N = 4"):
        trajectory_scores(X, np.ones(5), mask, acts, np.array([0, 100]))
    with pytest.raises(ValueError, match="offsets must rise"):
        trajectory_scores(X, np.ones(5), mask, acts, np.array([0, 3, 2, 4]))
    with pytest.raises(ValueError, match=r"actions must be in \[0, 3\)"):
        trajectory_scores(X, np.ones(5), mask, np.array([0, 1, 2, 3]), offsets)
    with pytest.raises(ValueError, match=r"mask .* and actions .* must match X"):
        trajectory_scores(X, np.ones(5), mask[:, :2], acts, offsets)
    with pytest.raises(ValueError, match=r"X must be \(N, A, d\)"):
        trajectory_scores(X[0], np.ones(5), mask, acts, offsets)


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


def _numpy_scores(T, theta):
    """``log p(T_j)`` and ``grad log p(T_j)`` per trajectory, by whole-array numpy."""
    z = np.where(T.mask, T.features @ theta, -np.inf)
    logpi = z - np.log(np.exp(z - z.max(axis=1, keepdims=True)).sum(axis=1, keepdims=True)) \
        - z.max(axis=1, keepdims=True)
    rows = np.arange(T.n_decisions)
    score = T.features[rows, T.actions] - np.einsum("na,nad->nd", np.exp(logpi),
                                                    np.where(T.mask[..., None], T.features, 0))
    per_traj = np.zeros((len(T), T.features.shape[2]))
    np.add.at(per_traj, T.trajectory_index, score)
    return np.bincount(T.trajectory_index, logpi[rows, T.actions], minlength=len(T)), per_traj


def test_trajectory_scores_equal_numpy_and_skip_masked_features():
    rng = np.random.default_rng(8)
    T = random_trajectories(rng, J=12, A=10, d=27, max_len=15)
    theta = rng.normal(size=27)
    logp, score = _numpy_scores(T, theta)
    X = T.features.copy()
    X[~T.mask] = np.nan  # masked features are never read
    got_logp, got_score = trajectory_scores(X, theta, T.mask, T.actions, T.offsets)
    np.testing.assert_allclose(got_logp, logp, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got_score, score, rtol=1e-10, atol=1e-10)


def test_trajectory_scores_of_one_trajectory_do_not_depend_on_the_others():
    """Each trajectory's sums are its own (so no thread count can change them)."""
    rng = np.random.default_rng(9)
    T = random_trajectories(rng, J=9, A=10, d=27, max_len=20)
    theta = rng.normal(size=27)
    logp, score = trajectory_scores(T.features, theta, T.mask, T.actions, T.offsets)
    for j in (0, 4, 8):
        one = T.subset([j])
        lp, s = trajectory_scores(one.features, theta, one.mask, one.actions, one.offsets)
        assert lp[0] == logp[j] and np.array_equal(s[0], score[j])


def test_trajectory_scores_of_an_overflowing_logit_are_nan_and_minus_inf_is_zero():
    X = np.array([[[1.0], [2.0]], [[1.0], [-1.0]]])  # two decisions of one trajectory
    mask, offsets = np.ones((2, 2), bool), np.array([0, 2])
    lp, _ = trajectory_scores(X, np.array([1e308]), mask, np.zeros(2, np.int64), offsets)
    assert np.isnan(lp[0])  # 2e308 overflows
    lp, s = trajectory_scores(X, np.array([-1e308]), mask, np.array([0, 1]), offsets)
    assert lp[0] == 0.0 and s[0, 0] == 0.0  # the other logit is -inf: pi = 1 on each taken
