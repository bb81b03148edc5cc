"""A trial, not part of the package: what float32 features would buy the cold fit.

The features of ``make bench``'s workload (``bench_core.workload``) are rounded to
float32 and handed to the compiled pass of the utility
(``critique.kernels.trajectory_scores``), which then reads 4 bytes per value and
still computes in float64 (each product is promoted; the accumulators are float64).
The objective is then exactly that of the rounded features, with a consistent
gradient. The trial swaps the pass inside ``critique.objectives`` for the length of
one measurement and restores it after; the package itself only takes float64.

Measured alternately, float64 then float32, ``ROUNDS`` times (median of 7 fits
each): one utility pass (``logit_pass_s``), a plain read of the features (a
compiled sum), and the cold fit at lambda = 0.5 with its iterations, evaluations
and ``J_lambda``. Writes ``benchmarks/float32_trial.json``; about 20 seconds, one core.

    .venv/bin/python benchmarks/float32_trial.py
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import contextlib  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_core import _median_time, _read, workload  # noqa: E402
from run import _atomic_write  # noqa: E402

import critique.objectives as objectives  # noqa: E402
from critique import UserModel, fit  # noqa: E402
from critique.kernels import _trajectory_scores  # noqa: E402

ROUNDS = 2


@contextlib.contextmanager
def _float32_passes(X32: np.ndarray):
    """Within the block, the utility's pass reads ``X32`` instead of the set's features."""
    saved = objectives.trajectory_scores
    objectives.trajectory_scores = lambda X, theta, mask, actions, offsets: _trajectory_scores(
        X32, theta, mask, actions, offsets)
    try:
        yield
    finally:
        objectives.trajectory_scores = saved


def _measure(X: np.ndarray, T, C, model) -> dict:
    theta = np.full(X.shape[2], 0.1)
    passes = (X, theta, T.mask, T.actions, T.offsets)
    _trajectory_scores(*passes)  # compile for this dtype
    _read(X.reshape(-1))
    res = fit(0.5, T, C, model, l2=1e-2)
    return {
        "logit_pass_s": _median_time(lambda: _trajectory_scores(*passes), 21),
        "read_s": _median_time(lambda: _read(X.reshape(-1)), 21),
        "cold_fit_s": _median_time(lambda: fit(0.5, T, C, model, l2=1e-2), 7),
        "iterations": res.iterations,
        "evaluations": res.evaluations,
        "value": res.value,
        "theta": res.theta.tolist(),
    }


def main() -> None:
    T, C = workload()
    model = UserModel()
    X32 = T.features.astype(np.float32)
    rounds = []
    for r in range(ROUNDS):
        print(f"round {r + 1}/{ROUNDS} ...", flush=True)
        f64 = _measure(T.features, T, C, model)
        with _float32_passes(X32):
            f32 = _measure(X32, T, C, model)
        rounds.append({"float64": f64, "float32": f32})
    last = rounds[-1]
    summary = {
        "theta_max_abs_difference": float(np.abs(np.subtract(
            last["float64"]["theta"], last["float32"]["theta"])).max()),
        "value_difference": last["float64"]["value"] - last["float32"]["value"],
    }
    _atomic_write(HERE / "float32_trial.json",
                  json.dumps({"rounds": rounds, "summary": summary}, indent=2) + "\n")
    for r, rnd in enumerate(rounds):
        for kind, m in rnd.items():
            print(f"round {r + 1} {kind}: logit pass {m['logit_pass_s'] * 1e3:.2f} ms, read "
                  f"{m['read_s'] * 1e3:.2f} ms, cold fit {m['cold_fit_s']:.3f} s "
                  f"({m['iterations']} iterations, {m['evaluations']} evaluations, "
                  f"J {m['value']:.6f})")
    print(summary)
    print(f"written {HERE / 'float32_trial.json'}")


if __name__ == "__main__":
    main()
