"""Wall time of the Table 1 experiment (quick always; full when BENCH_FULL=1), of the
500-episode pure-RL reference, with fits per second, and of one user's critique
collection (Table 1's User 3, 115 labels) with the time of each phase of its stages.

``python -m critique table1`` runs in a subprocess on 2 local workers with a fresh
cache, as a user would run it on this 2-core machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd


def _table1(quick: bool) -> dict:
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "critique", "table1", "--workers", "2", "--out", out]
        cmd += ["--quick"] if quick else []
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        seconds = time.perf_counter() - start
        work = pd.read_csv(Path(out) / f"table1{'_quick' if quick else ''}_work.csv")
    fits = int(work["fits"].sum())
    return {"wall_s": seconds, "tasks": int(work["tasks"].sum()), "fits": fits,
            "fits_per_s": fits / seconds}


def _rl_500() -> dict:
    from critique.experiments import ExperimentSettings, practice_task

    settings = ExperimentSettings()
    start = time.perf_counter()
    frame = practice_task("map1", None, settings.rl_long_stages, settings,
                          rng=np.random.default_rng(0))
    seconds = time.perf_counter() - start
    return {"wall_s": seconds, "episodes": int(frame["episodes"].iloc[-1]),
            "fits": int(frame["fits"].sum()), "fits_per_s": frame["fits"].sum() / seconds}


def _collection(user: str = "User 3") -> dict:
    """``collect_task`` of ``user`` (a Table 1 collection, seeded with 0 rather than
    Table 1's seed stream) on one core, with the time spent in the stages' phases: the
    critique stage (a recorded battle and the simulated user's labels), the practice
    battles, and ``select`` (the fits of every lambda, the critique losses of the
    chosen policy and the validation battles, ``evaluate``, also given alone)."""
    import numba

    from critique.experiments import ExperimentSettings, collect_task
    from critique.teach import TeachingSession

    spent = dict.fromkeys(("critique_stage", "practice_stage", "select", "evaluate"), 0.0)
    originals = {name: getattr(TeachingSession, name) for name in spent}

    def timed(name):
        def wrapper(self, *args, **kwargs):
            t0 = time.perf_counter()
            try:
                return originals[name](self, *args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - t0
        return wrapper

    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        for name in spent:
            setattr(TeachingSession, name, timed(name))
        start = time.perf_counter()
        out = collect_task(user, ExperimentSettings(), rng=np.random.default_rng(0))
        seconds = time.perf_counter() - start
    finally:
        for name, f in originals.items():
            setattr(TeachingSession, name, f)
        numba.set_num_threads(threads)
    h = out["history"]
    return {"user": user, "wall_s": seconds, "labels": int(out["critiques"].n_labels),
            "stages": len(h), "fits": int(h["fits"].sum()),
            "fits_per_s": float(h["fits"].sum() / seconds),
            **{f"{name}_s": value for name, value in spent.items()}}


def run() -> dict:
    """Measure; the full Table 1 only when the environment sets BENCH_FULL=1."""
    results = {"table1_quick": _table1(quick=True), "rl_500_episodes_one_core": _rl_500(),
               "collection_one_core": _collection()}
    if os.environ.get("BENCH_FULL") == "1":
        results["table1_full"] = _table1(quick=False)
    results["targets"] = {"table1_full_s": 900, "table1_quick_s": 60, "collection_s": 60}
    return results


if __name__ == "__main__":
    for name, value in run().items():
        print(name, value)
