import numpy as np
import pytest

from critique import UserModel
from critique.policy import probs
from tests.helpers import random_critiques

MODELS = [UserModel(), UserModel(0.1, 0.2, 0.3), UserModel(0.0, 0.0, 0.0), UserModel(1, 1, 1),
          UserModel(0.3, 0.05, 0.9)]


@pytest.mark.parametrize("model", MODELS, ids=str)
def test_theorem1_equals_enumeration(rng, model):
    C = random_critiques(rng, M=20, A=8, d=4)
    p = probs(rng.normal(size=4) * 2, C.features, C.mask)
    closed = model.expected_all_likelihood(p, C.plus, C.minus)
    exact = model.expected_all_likelihood_exact(p, C.plus, C.minus)
    np.testing.assert_allclose(closed, exact, rtol=1e-12, atol=1e-15)
    # Theorem 1 as printed in the paper
    pp, pm = (p * C.plus).sum(1), (p * C.minus).sum(1)
    e, f, d = model.eps_plus, model.eps_minus, model.delta
    np.testing.assert_allclose(closed, d + (1 - e - d) * pp + (f - d) * pm, rtol=1e-12,
                               atol=1e-15)


def test_membership_values():
    plus = np.array([[True, False, False]])
    minus = np.array([[False, True, False]])
    q = UserModel(0.1, 0.2, 0.3).membership(plus, minus)
    np.testing.assert_allclose(q, [[0.9, 0.2, 0.3]])


def test_sample_sets_frequencies_match_membership(rng):
    model = UserModel(0.15, 0.25, 0.4)
    C = random_critiques(rng, M=5, A=6)
    n = 20000
    plus, minus = np.repeat(C.plus, n, 0), np.repeat(C.minus, n, 0)
    draws = model.sample_sets(plus, minus, rng=rng).reshape(5, n, 6)
    freq = draws.mean(axis=1)
    q = model.membership(C.plus, C.minus)
    assert np.all(np.abs(freq - q) <= 4 * np.sqrt(q * (1 - q) / n) + 1e-12), (freq, q)


@pytest.mark.parametrize("field", ["eps_plus", "eps_minus", "delta"])
@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan"), "0.5", None])
def test_parameters_outside_unit_interval_are_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        UserModel(**{field: value})


def test_numpy_scalars_are_numbers():
    assert UserModel(np.int64(0), np.float32(0.25), np.float64(0.5)) == UserModel(0.0, 0.25, 0.5)
    with pytest.raises(ValueError, match="eps_plus must be a number"):
        UserModel(np.bool_(True))


def test_frozen():
    with pytest.raises(AttributeError):
        UserModel().delta = 0.1  # type: ignore[misc]


def test_label_errors():
    plus = np.array([[True, False]])
    with pytest.raises(ValueError, match="state 0, action 0 is in both"):
        UserModel().membership(plus, plus)
    with pytest.raises(ValueError, match="boolean"):
        UserModel().membership(plus.astype(int), plus)
    with pytest.raises(ValueError, match="A <= 12"):
        z = np.zeros((1, 13), bool)
        UserModel().expected_all_likelihood_exact(np.full((1, 13), 1 / 13), z, z)


def test_probability_rows_must_sum_to_one():
    plus = np.array([[True, False, False], [False, True, False]])
    minus = np.zeros_like(plus)
    good = np.array([[0.5, 0.5, 0.0], [0.2, 0.3, 0.5]])
    for f in (UserModel().expected_all_likelihood, UserModel().expected_all_likelihood_exact):
        np.testing.assert_allclose(f(good, plus, minus), [0.75, 0.65])
        with pytest.raises(ValueError, match=r"probs row 1 sums to 2\.5; each row must sum to 1"):
            f(np.array([[0.5, 0.5, 0.0], [1.0, 1.0, 0.5]]), plus, minus)
        with pytest.raises(ValueError, match="probs row 0 sums to 0"):
            f(np.zeros((2, 3)), plus, minus)
    # float32 rows of a softmax are within the tolerance
    logits = np.arange(30.0).reshape(2, 15) / 7
    p32 = (np.exp(logits) / np.exp(logits).sum(1, keepdims=True)).astype(np.float32)
    z = np.zeros((2, 15), bool)
    np.testing.assert_allclose(UserModel().expected_all_likelihood(p32, z, z), [0.5, 0.5],
                               rtol=1e-6)
