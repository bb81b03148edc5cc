"""Our simulator beside its peer, JaxMARL's SMAX 5-vs-5, in the same run, one core each.

Each round measures, one after the other: ours at batch 1 and batch 1,024
(``bench_battle.battle_steps_per_second``, features included) and one
``BattleEnv.step``; then SMAX's scan at batch 1 and 1,024 and one Python-driven step
(``peer_smax.py``, each in a fresh process of ``.venv-peer``, pinned to one CPU).
``ROUNDS`` rounds alternate the two (ABAB), so that a slow phase of the machine falls on
both; every figure is the median over the rounds, and each ratio is the median of the
rounds' ratios (ours over SMAX's, paired by round).

Without ``.venv-peer`` (``make bench`` builds it; a plain ``python benchmarks/run.py``
may not have it), or if the peer fails, the suite records ``peer: "not run"`` and the
reason, and the report falls back to the SMAX figures measured on this machine when the
compiled engine was planned.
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


class PeerFailed(RuntimeError):
    """The peer's process failed; the message is the end of its stderr."""


def _peer(*args: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    done = subprocess.run([str(PEER_PYTHON), str(PEER_SCRIPT), *args], env=env,
                          capture_output=True, text=True)
    if done.returncode:
        tail = " | ".join(done.stderr.strip().splitlines()[-3:])
        raise PeerFailed(f"peer_smax.py {' '.join(args)} exited {done.returncode}: {tail}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def run() -> dict:
    """Medians over ``ROUNDS`` of ours and SMAX's figures, and their ratios."""
    if not PEER_STAMP.exists():
        return {"peer": "not run", "reason": ".venv-peer is not installed (make bench "
                                              "installs it from benchmarks/peer-requirements.lock)"}
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    rows: dict[str, list[float]] = {}
    jax = ""
    try:
        for _ in range(ROUNDS):
            scan1, scan1024, step = _peer("scan", "1"), _peer("scan", "1024"), _peer("step")
            jax = scan1["jax"]
            for name, value in (
                    ("ours_steps_per_s_batch_1", battle_steps_per_second(1, 20)),
                    ("ours_steps_per_s_batch_1024", battle_steps_per_second(1024, 3)),
                    ("ours_env_step_ms", 1e3 * env_step_seconds()),
                    ("smax_steps_per_s_batch_1", scan1["steps_per_s"]),
                    ("smax_steps_per_s_batch_1024", scan1024["steps_per_s"]),
                    ("smax_env_step_ms", step["step_ms"]),
                    ("smax_cpu_per_wall", max(r["cpu_per_wall"] for r in (scan1, scan1024, step)))):
                rows.setdefault(name, []).append(float(value))
    except PeerFailed as exc:
        return {"peer": "not run", "reason": str(exc)}
    finally:
        numba.set_num_threads(threads)
    out: dict = {"peer": "jaxmarl SMAX 5m (HeuristicEnemySMAX)", "jax": jax, "rounds": ROUNDS}
    out.update({k: float(np.median(v)) for k, v in rows.items()})
    out["rounds_detail"] = rows
    ratios = {f"ratio_batch_{b}": np.divide(rows[f"ours_steps_per_s_batch_{b}"],
                                            rows[f"smax_steps_per_s_batch_{b}"]) for b in (1, 1024)}
    ratios["ratio_env_step"] = np.divide(rows["smax_env_step_ms"], rows["ours_env_step_ms"])
    out.update({k: float(np.median(v)) for k, v in ratios.items()})
    return out


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    print(json.dumps(run(), indent=2))
