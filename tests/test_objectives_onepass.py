"""The one-pass trajectory utility against the two-pass one it replaced, and across threads."""

import numba
import numpy as np
import pytest

from critique.objectives import effective_sample_size, importance_weights, trajectory_utility
from tests.helpers import random_trajectories
from tests.objectives_reference import reference_log_weights, reference_utility


@pytest.mark.parametrize("scale", [0.1, 1.0, 5.0])  # 5.0: the weights collapse (ESS ~ 1)
def test_utility_agrees_with_the_two_pass_reference(scale):
    rng = np.random.default_rng(11)
    T = random_trajectories(rng, J=40, A=10, d=27, max_len=60,
                            behaviour=rng.normal(size=27) * 0.3)
    for _ in range(3):
        theta = rng.normal(size=27) * scale
        value, grad = trajectory_utility(theta, T, l2=0.01)
        ref_value, ref_grad = reference_utility(theta, T, l2=0.01)
        np.testing.assert_allclose(value, ref_value, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(grad, ref_grad, rtol=1e-9, atol=1e-11 * np.abs(ref_grad).max())
        np.testing.assert_allclose(importance_weights(theta, T),
                                   reference_log_weights(theta, T)[0], rtol=1e-12, atol=1e-9)
    assert scale < 5.0 or effective_sample_size(theta, T) < 1.5


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba runs with one thread")
def test_utility_is_bit_identical_for_any_number_of_threads():
    rng = np.random.default_rng(12)
    T = random_trajectories(rng, J=37, A=10, d=27, max_len=50)
    thetas = rng.normal(size=(3, 27))
    before = numba.get_num_threads()
    try:
        results = []
        for n in (1, 2, 1):
            numba.set_num_threads(n)
            results.append([trajectory_utility(t, T) for t in thetas])
    finally:
        numba.set_num_threads(before)
    for other in results[1:]:
        for (v0, g0), (v1, g1) in zip(results[0], other, strict=True):
            assert v0 == v1 and np.array_equal(g0, g1)
