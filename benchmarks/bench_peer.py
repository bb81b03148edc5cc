"""Our simulator beside its peer, JaxMARL's SMAX 5-vs-5, in the same run, one core each.

Each round measures, one after the other: ours at batch 1 and batch 1,024
(``bench_battle.battle_steps_per_second``, features included) and one
``BattleEnv.step``; then SMAX's scan at batch 1 and 1,024 and one Python-driven step
(``peer_smax.py``, each in a fresh process of ``.venv-peer``). ``ROUNDS`` rounds
alternate the two (ABAB), so that a slow phase of the machine falls on both; every
figure is the median over the rounds, and the ratios are ours over SMAX's.

Without ``.venv-peer`` (``make bench`` builds it; a plain ``python benchmarks/run.py``
may not have it) the suite records ``peer: "not run"`` and the reason, and the report
falls back to the SMAX figures that issue 13 measured on this machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
from bench_battle import battle_steps_per_second, env_step_seconds

ROOT = Path(__file__).resolve().parent.parent
PEER_PYTHON = ROOT / ".venv-peer" / "bin" / "python"
PEER_STAMP = ROOT / ".venv-peer" / ".installed"  # written by make once the install succeeded
PEER_SCRIPT = Path(__file__).resolve().parent / "peer_smax.py"
ROUNDS = 3


def _peer(*args: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    out = subprocess.run([str(PEER_PYTHON), str(PEER_SCRIPT), *args], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def run() -> dict:
    """Medians over ``ROUNDS`` of ours and SMAX's figures, and their ratios."""
    if not PEER_STAMP.exists():
        return {"peer": "not run", "reason": ".venv-peer is not installed (make bench "
                                              "installs it from benchmarks/peer-requirements.lock)"}
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    rows: dict[str, list[float]] = {}
    try:
        for _ in range(ROUNDS):
            for name, value in (
                    ("ours_steps_per_s_batch_1", battle_steps_per_second(1, 20)),
                    ("ours_steps_per_s_batch_1024", battle_steps_per_second(1024, 3)),
                    ("ours_env_step_ms", 1e3 * env_step_seconds()),
                    ("smax_steps_per_s_batch_1", _peer("scan", "1")["steps_per_s"]),
                    ("smax_steps_per_s_batch_1024", _peer("scan", "1024")["steps_per_s"]),
                    ("smax_env_step_ms", _peer("step")["step_ms"])):
                rows.setdefault(name, []).append(float(value))
    finally:
        numba.set_num_threads(threads)
    out: dict = {"peer": "jaxmarl SMAX 5m (HeuristicEnemySMAX)", "jax": _jax_version(),
                 "rounds": ROUNDS}
    out.update({k: float(np.median(v)) for k, v in rows.items()})
    out["rounds_detail"] = rows
    for b in (1, 1024):
        out[f"ratio_batch_{b}"] = out[f"ours_steps_per_s_batch_{b}"] / out[
            f"smax_steps_per_s_batch_{b}"]
    out["ratio_env_step"] = out["smax_env_step_ms"] / out["ours_env_step_ms"]
    return out


def _jax_version() -> str:
    return subprocess.run([str(PEER_PYTHON), "-c", "import jax; print(jax.__version__)"],
                          check=True, capture_output=True, text=True).stdout.strip()


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    print(json.dumps(run(), indent=2))
