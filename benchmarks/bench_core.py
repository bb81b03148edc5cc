"""Benchmark of the learning core: objective evaluation, one fit, a lambda sweep.

Workload (fixed seed): 100 trajectories x 200 decisions (N = 20,000, A = 10,
d = 27, about 20% of actions masked) and 115 critique states. Returns depend
on the actions taken, so the fits have something to find; the decisions come in
steps of 5, each step's reward being its decisions' part of the return, for the
per-decision estimator.

``value_and_grad_s`` is measured at ``theta = 0``, the behaviour policy, where
every importance weight is equal; ``value_and_grad_at_cold_fit_optimum_s`` where
the weights have collapsed (effective sample size about 1), as in most of a fit's
evaluations. Both read the features once (``critique.kernels.trajectory_scores``),
so they should cost the same.

``one_feature_read_s`` is the memory floor of one pass: a compiled sum of every
feature value, which reads the 43 MB and does nothing else. ``cold_fit_read_floor_s``
is the cold fit's evaluations times that: what the fit would cost if each
evaluation did no more than read the features once.

``estimators`` repeats the cold fit and the sweep with every practice utility of
``critique.importance.UTILITIES`` (alternating, medians), with the effective sample
size at the cold fit's optimum.

``blas_threads`` is an A/B of the BLAS thread limit (``critique.threads``): in a
fresh process where OpenBLAS keeps its default thread count (the benchmark's
own pin to one thread removed), the cold fit with the package's one-thread limit
(``cold_fit_one_blas_thread_s``) and with the limit switched off
(``cold_fit_default_blas_threads_s``), alternating, medians; and the cost of
entering the limit once (``enter_limit_s``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np

from critique import CritiqueSet, TrajectorySet, UserModel, fit
from critique.importance import UTILITIES
from critique.kernels import row_dots
from critique.objectives import combined_objective, effective_sample_size
from critique.policy import log_probs, sample

LAMBDAS = np.linspace(0.0, 1.0, 11)


def workload(seed: int = 0) -> tuple[TrajectorySet, CritiqueSet]:
    """The benchmark's data sets."""
    rng = np.random.default_rng(seed)
    J, L, A, d, M = 100, 200, 10, 27, 115
    N = J * L
    X = rng.random((N, A, d))
    mask = rng.random((N, A)) > 0.2
    mask[np.arange(N), rng.integers(0, A, N)] = True
    a = sample(np.zeros(d), X, mask, rng=rng)
    logp = log_probs(np.zeros(d), X, mask)[np.arange(N), a]
    good = X[np.arange(N), a] @ rng.normal(size=d)
    noise = rng.normal(size=J)
    returns = good.reshape(J, L).sum(axis=1) + noise
    # steps of 5 decisions, as 5 units decide together; each step's reward is its
    # decisions' share of the return, on its last decision (the noise on the last step)
    step = np.tile(np.arange(L) // 5, J)
    reward = np.zeros((J, L))
    reward[:, 4::5] = good.reshape(J, L // 5, 5).sum(axis=2)
    reward[:, -1] += noise
    T = TrajectorySet(X, mask, a, logp, np.arange(0, N + 1, L), returns, step, reward.ravel())
    Xc = rng.random((M, A, d))
    mc = rng.random((M, A)) > 0.2
    mc[:, 0] = True
    plus = np.zeros((M, A), bool)
    plus[np.arange(M), np.argmax(mc, axis=1)] = True
    minus = mc & ~plus & (rng.random((M, A)) < 0.15)
    return T, CritiqueSet(Xc, mc, plus, minus)


@numba.njit(cache=True, fastmath=True)
def _read(x):  # pragma: no cover - compiled
    acc = 0.0
    for i in range(x.size):
        acc += x[i]
    return acc


def _median_time(f, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def sweep(T: TrajectorySet, C: CritiqueSet, model: UserModel, theta0: np.ndarray,
          utility: str = "paper") -> int:
    """Fit the 11 lambdas from 0 to 1, each warm-started from the previous; total iterations."""
    theta, iterations = theta0, 0
    for lam in LAMBDAS:
        res = fit(float(lam), T, C, model, theta0=theta, l2=1e-2, utility=utility)
        theta, iterations = res.theta, iterations + res.iterations
    return iterations


def estimators(T: TrajectorySet, C: CritiqueSet, model: UserModel, repeats: int) -> dict:
    """The cold fit and the sweep with every practice utility (``critique.importance``),
    alternating between the estimators round by round; medians, and the effective sample
    size of the cold fit's optimum under its own estimator."""
    theta = np.zeros(T.features.shape[2])
    times: dict[str, dict[str, list[float]]] = {u: {"cold": [], "sweep": []} for u in UTILITIES}
    last: dict[str, tuple] = {}  # every round gives the same fit: keep the last one's counts
    for _ in range(repeats):
        for u in UTILITIES:
            t0 = time.perf_counter()
            cold = fit(0.5, T, C, model, l2=1e-2, utility=u)
            times[u]["cold"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            iterations = sweep(T, C, model, theta, u)
            times[u]["sweep"].append(time.perf_counter() - t0)
            last[u] = (cold, iterations)
    out = {}
    for u, (cold, iterations) in last.items():
        out[u] = {"cold_fit_s": float(np.median(times[u]["cold"])),
                  "cold_fit_iterations": cold.iterations,
                  "cold_fit_evaluations": cold.evaluations,
                  "cold_fit_ess": effective_sample_size(cold.theta, T, utility=u),
                  "sweep_11_lambdas_s": float(np.median(times[u]["sweep"])),
                  "sweep_iterations": iterations}
    return out


_AB = """
import contextlib, json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
import critique.optimize
from critique import UserModel, fit
from critique.threads import blas_threads, one_blas_thread
from bench_core import workload
T, C = workload()
fit(0.5, T, C, UserModel(), l2=1e-2)  # compile
times = {"cold_fit_one_blas_thread_s": [], "cold_fit_default_blas_threads_s": []}
for _ in range(int(sys.argv[2])):
    for name, limit in (("cold_fit_one_blas_thread_s", one_blas_thread),
                        ("cold_fit_default_blas_threads_s", contextlib.nullcontext)):
        critique.optimize.one_blas_thread = limit
        t0 = time.perf_counter()
        fit(0.5, T, C, UserModel(), l2=1e-2)
        times[name].append(time.perf_counter() - t0)
t0 = time.perf_counter()
for _ in range(1000):
    with one_blas_thread():
        pass
out = {k: float(np.median(v)) for k, v in times.items()}
out["enter_limit_s"] = (time.perf_counter() - t0) / 1000
out["default_blas_threads"] = blas_threads()
print(json.dumps(out))
"""


def blas_threads_ab(repeats: int = 5) -> dict:
    """Cold fits with and without the one-BLAS-thread limit, OpenBLAS at its default threads."""
    here = Path(__file__).resolve().parent
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = str(here.parent)
    res = subprocess.run([sys.executable, "-c", _AB, str(here), str(repeats)], env=env,
                         check=True, capture_output=True, text=True)
    return json.loads(res.stdout)


def run(repeats: int = 7) -> dict:
    """Measure; returns a dict of medians in seconds plus context."""
    T, C = workload()
    model = UserModel()
    theta = np.zeros(T.features.shape[2])
    vg = _median_time(lambda: combined_objective(theta, 0.5, T, C, model), repeats * 3)
    cold = fit(0.5, T, C, model, l2=1e-2)
    vg_opt = _median_time(lambda: combined_objective(cold.theta, 0.5, T, C, model), repeats * 3)
    t_cold = _median_time(lambda: fit(0.5, T, C, model, l2=1e-2), repeats)
    t_sweep = _median_time(lambda: sweep(T, C, model, theta), repeats)
    X = T.features
    t_pass = _median_time(lambda: row_dots(X, theta, T.mask), repeats * 3)
    t_blas = _median_time(lambda: X.reshape(-1, X.shape[2]) @ theta, repeats * 3)
    flat = X.reshape(-1)
    _read(flat)  # compile
    t_read = _median_time(lambda: _read(flat), repeats * 3)
    return {
        "workload": {"trajectories": len(T), "decisions": T.n_decisions, "actions": 10,
                     "features": 27, "critique_states": len(C),
                     "feature_bytes": int(X.nbytes)},
        "value_and_grad_s": vg,
        "value_and_grad_at_cold_fit_optimum_s": vg_opt,
        "one_feature_pass_s": t_pass,
        "one_feature_pass_blas_s": t_blas,
        "one_feature_read_s": t_read,
        "value_and_grad_in_feature_passes": vg / t_pass,
        "cold_fit_s": t_cold,
        "cold_fit_iterations": cold.iterations,
        "cold_fit_evaluations": cold.evaluations,
        "cold_fit_read_floor_s": cold.evaluations * t_read,
        "sweep_11_lambdas_s": t_sweep,
        "sweep_iterations": sweep(T, C, model, theta),
        "blas_threads": blas_threads_ab(),
        "estimators": estimators(T, C, model, max(3, repeats // 2)),
        "targets": {"value_and_grad_s": 0.010, "cold_fit_s": 0.3, "sweep_11_lambdas_s": 1.5},
    }
