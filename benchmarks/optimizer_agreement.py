"""How often `fit` (L-BFGS-B) and `fit_ccp` (the convex-concave procedure) reach the
same critique loss from ``theta = 0``. A measurement, not a timing and not a test.

The critique loss is a difference of convex functions, so the two methods can stop
in different local minima. The critique sets are those of the tests
(``tests/conftest.py``; 25 states, 6 actions, 4 features, ``l2 = 0.05``):

* ``consistent``: labels that agree with a hidden linear scorer (up to 2 good and
  2 bad actions per state), seeds ``0..seeds-1``, each under the paper's model and
  under ``UserModel(0.1, 0.2, 0.3)``;
* ``random_labels``: labels drawn without regard to the features, seeds
  ``0..random_sets-1``, the model alternating with the seed; a set with a state
  whose legal actions are all in ``c-`` has an infinite loss under the paper's
  model and is skipped (its seed is listed).

Two losses agree when they differ by at most 1e-4 relative (the issue's line; the
tests also require ``fit`` to be no worse). Writes
``benchmarks/optimizer_agreement.json``; about 0.7 s per set, 3-4 minutes in all.

    .venv/bin/python benchmarks/optimizer_agreement.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests")]  # run.py, and the tests' conftest.py

from conftest import consistent_critiques, random_critiques  # noqa: E402
from run import _atomic_write  # noqa: E402

from critique import UserModel, fit, fit_ccp  # noqa: E402

L2 = 0.05
RTOL = 1e-4
MODELS = (UserModel(), UserModel(0.1, 0.2, 0.3))


def compare(critiques, model: UserModel) -> dict:
    """Both fits from ``theta = 0``; their losses and how they compare."""
    a = fit(0.0, None, critiques, model, l2=L2, ftol=1e-14, gtol=1e-9)
    b = fit_ccp(critiques, model, l2=L2, tol=1e-12, max_iter=2000)
    fit_loss, ccp_loss = -a.value, b.value
    rel = (fit_loss - ccp_loss) / abs(ccp_loss)
    return {"fit_loss": fit_loss, "ccp_loss": ccp_loss, "relative_difference": rel,
            "agree": abs(rel) <= RTOL, "fit_converged": a.converged, "fit_message": a.message,
            "ccp_converged": b.converged, "ccp_message": b.message}


def _summary(rows: list[dict]) -> dict:
    differ = [r for r in rows if not r["agree"]]
    return {"sets": len(rows), "agree": len(rows) - len(differ),
            "ccp_lower": sum(r["relative_difference"] > 0 for r in differ),
            "fit_worse_by_more_than_1e-9": sum(r["relative_difference"] > 1e-9 for r in rows),
            "fit_lower": sum(r["relative_difference"] < 0 for r in differ),
            "not_converged_sets": [r for r in rows
                                   if not (r["fit_converged"] and r["ccp_converged"])],
            "largest_relative_difference": max((abs(r["relative_difference"]) for r in rows),
                                                default=0.0),
            "differing_sets": differ}


def run(seeds: int = 100, random_sets: int = 80) -> dict:
    """Measure; returns the summary of each kind of critique set."""
    from tqdm import tqdm

    consistent, random_labels, skipped = [], [], []
    for seed in tqdm(range(seeds), desc="consistent labels"):
        C = consistent_critiques(np.random.default_rng(seed))
        for model in MODELS:
            consistent.append({"seed": seed, "model": str(model), **compare(C, model)})
    for seed in tqdm(range(random_sets), desc="random labels"):
        model = MODELS[seed % 2]
        C = random_critiques(np.random.default_rng(seed), M=25, A=6, d=4)
        if (np.where(C.mask, model.membership(C.plus, C.minus), 0).max(axis=1) == 0).any():
            skipped.append(seed)  # a state where every legal action has q = 0: L = +inf
            continue
        random_labels.append({"seed": seed, "model": str(model), **compare(C, model)})
    return {"l2": L2, "rtol": RTOL, "consistent": _summary(consistent),
            "random_labels": {**_summary(random_labels), "skipped_seeds": skipped}}


def main() -> None:
    results = run()
    _atomic_write(HERE / "optimizer_agreement.json", json.dumps(results, indent=2) + "\n")
    for kind in ("consistent", "random_labels"):
        s = results[kind]
        print(f"{kind:14s} agree in {s['agree']} of {s['sets']} (CCP lower in {s['ccp_lower']}, "
              f"fit lower in {s['fit_lower']}; largest difference "
              f"{100 * s['largest_relative_difference']:.2g}%)")
    print(f"written {HERE / 'optimizer_agreement.json'}")


if __name__ == "__main__":
    main()
