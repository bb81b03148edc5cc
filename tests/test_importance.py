"""The utility estimators of ``critique.importance``: values, exact gradients, names."""

import numpy as np
import pytest

from critique import UserModel
from critique.importance import POIS_LAMBDA, UTILITIES, check_utility
from critique.kernels import trajectory_scores, weighted_row_sum
from critique.objectives import (
    combined_objective,
    effective_sample_size,
    importance_weights,
    step_effective_sample_size,
    trajectory_utility,
)
from critique.policy import log_probs
from tests.helpers import check_gradient, random_critiques, random_trajectories

CHOICES = r"utility must be one of \('paper', 'truncated', 'pois', 'pdis'\)"


def _raw_log_weights(theta, T):
    """``log w_j = log p_theta(T_j) - log p_theta_j(T_j)``, straight from the policy."""
    lp = log_probs(theta, T.features, T.mask)[np.arange(T.n_decisions), T.actions]
    return np.add.reduceat(lp - T.behaviour_logp, T.offsets[:-1])


def _off_policy(rng, J=20):
    """Trajectories and a ``theta`` far enough from their behaviour that some of the
    ``J`` normalised weights exceed ``J^-1/2`` (the truncation is active), none of
    them near it (no kink within a finite-difference step)."""
    for _ in range(100):
        T = random_trajectories(rng, J=J, behaviour=rng.normal(size=5) * 0.5)
        theta = rng.normal(size=5)
        wbar = np.exp(importance_weights(theta, T))
        gap = np.abs(np.log(wbar) + 0.5 * np.log(J)).min()
        if 1 <= (wbar > J ** -0.5).sum() < J and gap > 1e-3:
            return T, theta
    raise AssertionError("no instance with active truncation")


def test_truncated_weights_are_ionides_raw_weights_truncated_at_mean_sqrt_j(rng):
    T, theta = _off_policy(rng)
    w = np.exp(_raw_log_weights(theta, T))
    J = len(T)
    v = np.minimum(w, w.mean() * np.sqrt(J))
    assert (v < w).any()  # the truncation is active
    np.testing.assert_allclose(np.exp(importance_weights(theta, T, utility="truncated")),
                               v / v.sum(), rtol=1e-10)
    value, _ = trajectory_utility(theta, T, utility="truncated")
    np.testing.assert_allclose(value, v @ T.returns / v.sum(), rtol=1e-10)
    np.testing.assert_allclose(effective_sample_size(theta, T, utility="truncated"),
                               v.sum() ** 2 / (v @ v), rtol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_truncated_gradient_is_exact_where_the_truncation_is_active(seed):
    T, theta = _off_policy(np.random.default_rng(seed))
    check_gradient(lambda t: trajectory_utility(t, T, utility="truncated"), theta)
    check_gradient(lambda t: trajectory_utility(t, T, l2=0.2, utility="truncated"), theta)
    C = random_critiques(np.random.default_rng(seed))
    for lam in (0.3, 1.0):
        check_gradient(lambda t, lam=lam: combined_objective(
            t, lam, T, C, UserModel(0.1, 0.2, 0.3), l2=0.1, utility="truncated"), theta)


def test_the_gradient_differentiates_through_the_truncation_level(rng):
    # Holding the raw level tau = mean(w) sqrt(J) fixed gives another vector, which
    # central differences of the value reject.
    T, theta = _off_policy(rng)
    _, grad = trajectory_utility(theta, T, utility="truncated")
    logw = _raw_log_weights(theta, T)
    w = np.exp(logw - logw.max())
    tau = w.mean() * np.sqrt(len(T))
    v = np.minimum(w, tau)
    U = v @ T.returns / v.sum()
    _, score = trajectory_scores(T.features, theta, T.mask, T.actions, T.offsets)
    held = weighted_row_sum(np.where(w < tau, w * (T.returns - U), 0.0) / v.sum(), score)
    h = 1e-6
    numeric = np.array([(trajectory_utility(theta + h * e, T, utility="truncated")[0]
                         - trajectory_utility(theta - h * e, T, utility="truncated")[0]) / (2 * h)
                        for e in np.eye(5)])
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6)
    assert np.abs(held - numeric).max() > 1e-2 * np.abs(numeric).max()


def test_the_paper_estimator_is_unchanged_bit_for_bit(rng):
    # The formula of the paper's estimator as it was computed before the estimators
    # were added: U = wbar . R, grad = sum_j wbar_j (R_j - U) S_j.
    T, theta = _off_policy(rng)
    log_wbar = importance_weights(theta, T)
    _, score = trajectory_scores(T.features, theta, T.mask, T.actions, T.offsets)
    wbar = np.exp(log_wbar)
    U = float(wbar @ T.returns)
    grad = -0.1 * theta + weighted_row_sum(wbar * (T.returns - U), score)
    for value, g in (trajectory_utility(theta, T, l2=0.1),
                     trajectory_utility(theta, T, l2=0.1, utility="paper")):
        assert value == float(-0.05 * theta @ theta + U)
        np.testing.assert_array_equal(g, grad)
    assert effective_sample_size(theta, T) == 1.0 / (wbar @ wbar)
    raw = _raw_log_weights(theta, T)  # the weights themselves, straight from the policy
    independent = np.exp(raw - raw.max()) / np.exp(raw - raw.max()).sum()
    np.testing.assert_allclose(wbar, independent, rtol=1e-10, atol=1e-300)
    assert effective_sample_size(theta, T) == pytest.approx(1.0 / (independent @ independent),
                                                            rel=1e-10)


def test_truncation_never_lowers_the_effective_sample_size(rng):
    for _ in range(20):
        T = random_trajectories(rng, J=30, behaviour=rng.normal(size=5))
        theta = rng.normal(size=5) * 2
        paper = effective_sample_size(theta, T)
        truncated = effective_sample_size(theta, T, utility="truncated")
        assert paper <= truncated * (1 + 1e-12) and truncated <= len(T) * (1 + 1e-12)


def test_without_active_truncation_the_estimators_agree(rng):
    theta = rng.normal(size=5)
    T = random_trajectories(rng, J=20, behaviour=theta)  # on policy: every wbar_j = 1/J
    value, grad = trajectory_utility(theta, T, utility="truncated")
    np.testing.assert_allclose(value, T.returns.mean(), rtol=1e-12)
    np.testing.assert_allclose(grad, trajectory_utility(theta, T)[1], rtol=1e-9, atol=1e-12)
    one = T.prefix(1)  # J = 1: the level is 1, nothing is truncated
    assert trajectory_utility(theta, one, utility="truncated")[0] == one.returns[0]
    assert trajectory_utility(theta, T.prefix(0), utility="truncated")[0] == 0.0
    assert effective_sample_size(theta, T.prefix(0), utility="truncated") == 0.0


def test_an_unknown_utility_lists_the_choices(rng):
    T, theta = random_trajectories(rng), np.zeros(5)
    assert UTILITIES == ("paper", "truncated", "pois", "pdis")
    calls = [lambda u: trajectory_utility(theta, T, utility=u),
             lambda u: importance_weights(theta, T, utility=u),
             lambda u: effective_sample_size(theta, T, utility=u),
             lambda u: combined_objective(theta, 0.5, T, None, utility=u),
             lambda u: combined_objective(theta, 0.0, None, None, utility=u),
             check_utility]
    for call in calls:
        with pytest.raises(ValueError, match=CHOICES + r"; "
                                             r"got 'PDIS'"):
            call("PDIS")
        with pytest.raises(TypeError, match=r"utility must be a str.*got NoneType"):
            call(None)


def test_pois_is_the_paper_estimate_minus_the_renyi_penalty(rng):
    T, theta = _off_policy(rng)
    log_wbar = importance_weights(theta, T)
    wbar = np.exp(log_wbar)
    bound = wbar @ T.returns - POIS_LAMBDA * np.abs(T.returns).max() * np.sqrt(wbar @ wbar)
    value, _ = trajectory_utility(theta, T, utility="pois")
    np.testing.assert_allclose(value, bound, rtol=1e-12)
    np.testing.assert_array_equal(importance_weights(theta, T, utility="pois"), log_wbar)
    ess = effective_sample_size(theta, T)
    assert effective_sample_size(theta, T, utility="pois") == ess
    np.testing.assert_allclose(trajectory_utility(theta, T)[0] - value,
                               POIS_LAMBDA * np.abs(T.returns).max() / np.sqrt(ess), rtol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_pois_gradient_is_exact(seed):
    T, theta = _off_policy(np.random.default_rng(seed))
    check_gradient(lambda t: trajectory_utility(t, T, utility="pois"), theta)
    check_gradient(lambda t: trajectory_utility(t, T, l2=0.2, utility="pois"), theta)
    C = random_critiques(np.random.default_rng(seed))
    check_gradient(lambda t: combined_objective(t, 0.6, T, C, UserModel(0.1, 0.2, 0.3),
                                                utility="pois"), theta)


def test_pois_keeps_more_effective_samples_at_its_optimum(rng):
    from critique import fit

    T = random_trajectories(rng, J=30, behaviour=np.zeros(5))
    paper, pois = (fit(1.0, T, None, l2=1e-3, utility=u).theta for u in ("paper", "pois"))
    assert effective_sample_size(pois, T) > effective_sample_size(paper, T) + 1.0


# ---- step_effective_sample_size: the weights of a per-decision estimator ---------------

def _recordings(theta, episodes, rng, temperature=None):
    import critique.battle as cb

    if temperature is None:
        return cb.simulate(theta, "map1", episodes, rng)
    return cb.simulate(np.repeat(theta[None], episodes, axis=0), "map1", episodes, rng,
                       temperature=temperature)


def test_step_ess_is_the_battle_count_on_the_behaviour_policy(rng):
    theta = rng.normal(size=27) * 0.3
    rec = _recordings(theta, 6, rng)
    out = step_effective_sample_size(theta, rec)
    assert np.allclose(out["ess"], 6, rtol=1e-9)  # every ratio is 1 (to rounding): equal weights
    assert out["step"].tolist() == list(range(int(rec.lengths.max())))
    assert out["running"][0] == 6 and out["running"][-1] >= 1
    assert (np.diff(out["running"]) <= 0).all()
    assert np.isclose(out["reward_share"].sum(), 1.0)


def test_step_ess_follows_the_per_decision_weights_by_hand(rng):
    behaviour = np.zeros(27)
    recs = [_recordings(behaviour, 3, rng),
            _recordings(behaviour, 2, rng, temperature=np.full(2, 3.0))]
    theta = rng.normal(size=27) * 0.5
    out = step_effective_sample_size(theta, recs)
    battles = []  # per battle: its steps' log ratios and rewards, by hand, decision by decision
    for r in recs:
        T = r.trajectories
        lp = log_probs(theta, T.features, T.mask)[np.arange(T.n_decisions), T.actions]
        for j in range(len(T)):
            steps = int(r.lengths[j])
            ratios = np.zeros(steps)
            for n in range(T.offsets[j], T.offsets[j + 1]):
                ratios[r.decision_step[n]] += lp[n] - T.behaviour_logp[n]
            rewards = r.step_rewards[r.state_offsets[j]:r.state_offsets[j + 1]]
            battles.append((ratios, rewards))
    H = max(len(ratios) for ratios, _ in battles)
    assert len(out["ess"]) == H
    for t in range(H):
        log_w = np.array([ratios[:t + 1].sum() for ratios, _ in battles])  # ended: its last
        w = np.exp(log_w - log_w.max())
        w /= w.sum()
        assert np.isclose(out["ess"][t], 1 / (w @ w), rtol=1e-9), t
        assert out["running"][t] == sum(len(ratios) > t for ratios, _ in battles), t
        magnitude = sum(abs(rewards[t]) for _, rewards in battles if len(rewards) > t)
        total = sum(np.abs(rewards).sum() for _, rewards in battles)
        assert np.isclose(out["reward_share"][t], magnitude / total, rtol=1e-12, atol=0), t
    # at the last step the weights are the whole trajectories'
    from critique.data import TrajectorySet

    T = TrajectorySet.concat([r.trajectories for r in recs])
    assert np.isclose(out["ess"][-1], effective_sample_size(theta, T), rtol=1e-9)
    same = step_effective_sample_size(theta, T)  # the trajectories themselves: the same
    for name in out:
        np.testing.assert_array_equal(same[name], out[name])


def test_step_ess_needs_recorded_battles(rng):
    import critique.battle as cb

    plain = cb.simulate(np.zeros(27), "map1", 2, rng, record=False)
    with pytest.raises(ValueError, match=r"recordings\[0\] holds no trajectories.*record=True"):
        step_effective_sample_size(np.zeros(27), plain)
    with pytest.raises(ValueError, match="no recordings"):
        step_effective_sample_size(np.zeros(27), [])
    recorded = _recordings(np.zeros(27), 1, rng)
    with pytest.raises(TypeError, match=r"recordings must be a TrajectorySet.*got CritiqueSet"):
        step_effective_sample_size(np.zeros(27), random_critiques(rng))
    with pytest.raises(ValueError, match="no decision_step and decision_reward"):
        step_effective_sample_size(np.zeros(5), random_trajectories(rng))
    with pytest.raises(TypeError, match="holding NoneType, SimulationResult"):
        step_effective_sample_size(np.zeros(27), [plain, None])
    with pytest.raises(ValueError, match="theta"):
        step_effective_sample_size(np.zeros(5), recorded)


# ---- "pdis": weighted per-decision importance sampling ---------------------------------

def _pdis_by_hand(theta, T):
    """``sum_t sum_j wbar_jt r_jt`` and the per-step ESS, decision by decision."""
    lp = log_probs(theta, T.features, T.mask)[np.arange(T.n_decisions), T.actions]
    H = int(T.decision_step.max()) + 1
    log_w, R = np.zeros((len(T), H)), np.zeros((len(T), H))
    for j in range(len(T)):
        for n in range(T.offsets[j], T.offsets[j + 1]):
            log_w[j, T.decision_step[n]:] += lp[n] - T.behaviour_logp[n]  # later steps too
            R[j, T.decision_step[n]] += T.decision_reward[n]
    U, ess = 0.0, []
    for t in range(H):
        w = np.exp(log_w[:, t] - log_w[:, t].max())
        w /= w.sum()
        U += w @ R[:, t]
        ess.append(1 / (w @ w))
    share = np.abs(R).sum(0) / np.abs(R).sum()
    return U, np.array(ess), share


def test_pdis_weights_each_reward_by_the_decisions_before_it(rng):
    T = random_trajectories(rng, J=12, max_len=9, behaviour=rng.normal(size=5) * 0.5, steps=True)
    theta = rng.normal(size=5)
    U, ess, share = _pdis_by_hand(theta, T)
    value, _ = trajectory_utility(theta, T, utility="pdis")
    np.testing.assert_allclose(value, U, rtol=1e-10)
    out = step_effective_sample_size(theta, T)
    np.testing.assert_allclose(out["ess"], ess, rtol=1e-10)
    np.testing.assert_allclose(effective_sample_size(theta, T, utility="pdis"), ess @ share,
                               rtol=1e-10)
    assert abs(value - trajectory_utility(theta, T)[0]) > 1e-3  # not the paper's estimate


@pytest.mark.parametrize("seed", range(4))
def test_pdis_gradient_is_exact(seed):
    rng = np.random.default_rng(seed)
    T = random_trajectories(rng, J=15, max_len=9, behaviour=rng.normal(size=5) * 0.5, steps=True)
    theta = rng.normal(size=5)
    check_gradient(lambda t: trajectory_utility(t, T, utility="pdis"), theta)
    check_gradient(lambda t: trajectory_utility(t, T, l2=0.2, utility="pdis"), theta)
    C = random_critiques(rng)
    check_gradient(lambda t: combined_objective(t, 0.6, T, C, UserModel(0.1, 0.2, 0.3),
                                                utility="pdis"), theta)


def test_pdis_is_the_paper_estimate_when_every_reward_comes_at_the_end(rng):
    # Equal numbers of steps and every reward on the last one: each reward's weight is
    # its whole trajectory's, normalised over all of them, as in the paper's estimate.
    T = random_trajectories(rng, J=10, max_len=6, behaviour=rng.normal(size=5) * 0.5)
    step = np.concatenate([np.minimum(np.arange(n), 1) for n in T.lengths])  # steps 0, 1, 1..
    reward = np.zeros(T.n_decisions)
    reward[T.offsets[1:] - 1] = T.returns  # on the last decision
    T = type(T)(T.features, T.mask, T.actions, T.behaviour_logp, T.offsets, T.returns, step,
                reward)
    multi = T.subset(np.flatnonzero(T.lengths > 1))  # all with two steps
    assert len(multi) >= 5
    theta = rng.normal(size=5)
    for got, want in zip(trajectory_utility(theta, multi, utility="pdis"),
                         trajectory_utility(theta, multi), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(effective_sample_size(theta, multi, utility="pdis"),
                               effective_sample_size(theta, multi), rtol=1e-10)


def test_pdis_on_policy_is_the_mean_return(rng):
    theta = rng.normal(size=5)
    T = random_trajectories(rng, J=20, behaviour=theta, steps=True)
    np.testing.assert_allclose(trajectory_utility(theta, T, utility="pdis")[0], T.returns.mean(),
                               rtol=1e-10)
    np.testing.assert_allclose(effective_sample_size(theta, T, utility="pdis"), 20, rtol=1e-9)
    assert trajectory_utility(theta, T.prefix(0), utility="pdis")[0] == 0.0
    assert effective_sample_size(theta, T.prefix(0), utility="pdis") == 0.0


def test_pdis_needs_the_steps_and_has_no_trajectory_weights(rng):
    T, theta = random_trajectories(rng), np.zeros(5)
    for call in (lambda: trajectory_utility(theta, T, utility="pdis"),
                 lambda: effective_sample_size(theta, T, utility="pdis"),
                 lambda: combined_objective(theta, 0.5, T, None, utility="pdis")):
        with pytest.raises(ValueError, match="no decision_step and decision_reward"):
            call()
    stepped = random_trajectories(rng, steps=True)
    with pytest.raises(ValueError, match="'pdis' has a weight per step"):
        importance_weights(theta, stepped, utility="pdis")
    assert combined_objective(theta, 0.0, T, None, utility="pdis")[0] == 0.0  # U not needed


def test_pdis_with_trajectories_that_are_impossible_or_empty(rng):
    T = random_trajectories(rng, J=10, steps=True)
    theta = rng.normal(size=5)
    # a decision whose action is impossible under theta (a logit of -inf is out of reach,
    # so a huge one elsewhere): that trajectory's later weights are 0, the others remain
    X = np.array(T.features)
    X[T.offsets[3], :, 0] = np.where(np.arange(X.shape[1]) == T.actions[T.offsets[3]], 0, 1e3)
    big = type(T)(X, T.mask, T.actions, T.behaviour_logp, T.offsets, T.returns,
                  T.decision_step, T.decision_reward)
    theta = np.r_[1.0, np.zeros(4)]
    U, ess, _ = _pdis_by_hand(theta, big)
    np.testing.assert_allclose(trajectory_utility(theta, big, utility="pdis")[0], U, rtol=1e-9)
    out = step_effective_sample_size(theta, big)
    np.testing.assert_allclose(out["ess"], ess, rtol=1e-9)
    # no reward at all: the effective sample size is the last step's
    quiet = type(T)(T.features, T.mask, T.actions, T.behaviour_logp, T.offsets,
                    np.zeros(len(T)), T.decision_step, np.zeros(T.n_decisions))
    theta = rng.normal(size=5)
    out = step_effective_sample_size(theta, quiet)
    assert not out["reward_share"].any()
    assert effective_sample_size(theta, quiet, utility="pdis") == out["ess"][-1]
    assert trajectory_utility(theta, quiet, utility="pdis")[0] == 0.0
    with pytest.raises(ValueError, match="theta"):
        effective_sample_size(np.zeros(3), T.prefix(0), utility="pdis")
