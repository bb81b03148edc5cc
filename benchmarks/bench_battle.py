"""Simulator throughput: battle-steps per second and the time of one ``BattleEnv.step``.

One battle-step is one 20-cycle decision of one battle, features included: per
step the batch computes ``features`` (into a reused buffer) and ``step`` runs the
engine on orders drawn in advance (uniform over the 10 slots; illegal ones are
ignored, as in the engine). Whole battles are played from the start of ``map1``
to the end (fixed seeds); only steps of battles still running are counted. Each
figure is the median over repeats. ``simulate_steps_per_s_batch_256`` adds the
policy (sampling from the uniform log-linear policy) and the bookkeeping of
``simulate``.

What the work needs: ``work_per_step`` counts, per battle-step of the same
battles, the event cycles the engine handled (of the step's 20 game cycles, it
visits only those where a unit is ready or a hit is due), the unit actions and
the hits. ``compile_s`` is the first step and features call in a fresh process
with an empty numba cache (compilation), ``cached_load_s`` the same in a second
process that loads them from that cache; ``import_before_*`` is the import of
``critique.battle`` before each. ``import_s`` and ``first_battle_s`` are medians over
``FRESH`` more processes on that cache: the import of numpy and ``critique.battle``
(numba and Gymnasium are not imported by it), and that import plus the first
``simulate`` of one battle (which imports numba and loads the compiled loops). Run as
a script to print the table::

    .venv/bin/python benchmarks/bench_battle.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

import critique.battle as cb
from critique.battle import _kernels, engine

BATCHES = (1, 64, 1024)
FRESH = 5  # fresh processes for import_s and first_battle_s


def battle_steps_per_second(batch: int, repeats: int, seed: int = 0,
                            with_features: bool = True) -> float:
    """Median battle-steps/s of full ``map1`` battles at a batch size."""
    rates = []
    for r in range(repeats):
        gens = [np.random.default_rng([seed, r, b]) for b in range(batch)]
        state = engine.start(cb.MAP1, gens)
        orders = np.random.default_rng([seed, r]).integers(0, 10, (state.cycle_limit // 20,
                                                                   batch, 5))
        buffer = np.empty((batch, 5, 10, cb.N_FEATURES))
        steps = t = 0
        t0 = time.perf_counter()
        while not state.done.all():
            steps += int((~state.done).sum())
            if with_features:
                cb.features(state, out=buffer)
            engine.step(state, orders[t])
            t += 1
        rates.append(steps / (time.perf_counter() - t0))
    return float(np.median(rates))


def simulate_steps_per_second(episodes: int = 256, seed: int = 0, repeats: int = 5) -> float:
    """Median battle-steps/s of ``simulate`` (random log-linear policy, ``record=False``)
    over ``repeats`` calls, after one small call that loads the policy's compiled kernels
    (``first_battle_s`` measures that cost)."""
    theta = np.zeros(cb.N_FEATURES)
    cb.simulate(theta, "map1", 4, np.random.default_rng([seed, repeats]), record=False)
    rates = []
    for r in range(repeats):
        t0 = time.perf_counter()
        res = cb.simulate(theta, "map1", episodes, np.random.default_rng([seed, r]),
                          record=False, batch_size=episodes)
        rates.append(res.lengths.sum() / (time.perf_counter() - t0))
    return float(np.median(rates))


def env_step_seconds(steps: int = 2000, seed: int = 0) -> float:
    """Median wall time of one ``BattleEnv.step`` (random legal-or-not orders)."""
    env = cb.BattleEnv("map1")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    times = []
    for _ in range(steps):
        action = env.action_space.sample()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        times.append(time.perf_counter() - t0)
        if terminated or truncated:
            env.reset()
    return float(np.median(times))


def work_per_step(batch: int = 256, seed: int = 0) -> dict[str, float]:
    """Mean event cycles, unit actions and hits per battle-step of full ``map1`` battles."""
    gens = [np.random.default_rng([seed, 0, b]) for b in range(batch)]
    s = engine.start(cb.MAP1, gens)
    orders = np.random.default_rng([seed, 0]).integers(0, 10, (s.cycle_limit // 20, batch, 5))
    counts = np.zeros((batch, 3), dtype=np.int64)
    steps = t = 0
    while not s.done.all():
        steps += int((~s.done).sum())
        out = np.empty(batch), np.empty(batch, bool), np.empty(batch, bool)
        _kernels.step_all(s.pos, s.hp, s.alive, s.target, s.mode, s.ready, s.hit_at,
                          s.swing_target, s.cycle, s.done, s.grid, s.damage, s.hits,
                          s.width + 2, orders[t], 20, s.cycle_limit, 50.0, *out, counts)
        t += 1
    events, hits, actions = counts.sum(0) / steps
    return {"event_cycles": float(events), "unit_actions": float(actions), "hits": float(hits)}


_FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
import critique.battle as cb
t1 = time.perf_counter()
s = cb.start(cb.MAP1, [np.random.default_rng(0)])
cb.features(s)
cb.step(s, np.zeros((1, 5), dtype=np.int64))
print(t1 - t0, time.perf_counter() - t1)
"""


_FIRST_BATTLE = """
import time
t0 = time.perf_counter()
import numpy as np
import critique.battle as cb
t1 = time.perf_counter()
cb.simulate(np.zeros(cb.N_FEATURES), "map1", episodes=1, rng=np.random.default_rng(0))
print(t1 - t0, time.perf_counter() - t0)
"""


def _fresh(code: str, env: dict[str, str]) -> list[float]:
    return [float(x) for x in subprocess.run([sys.executable, "-c", code], env=env, check=True,
                                             capture_output=True, text=True).stdout.split()]


def first_call_seconds() -> dict[str, float]:
    """The import of ``critique.battle``, then its first step and features: compiling (an
    empty numba cache), then loading from that cache, each in a fresh process; then
    ``import_s`` and ``first_battle_s`` (module docstring)."""
    root = Path(__file__).resolve().parent.parent
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(root)}
        for name in ("compile_s", "cached_load_s"):
            imported, first = _fresh(_FIRST_CALL, env)
            out[name] = first
            out[f"import_before_{name}"] = imported
        _fresh(_FIRST_BATTLE, env)  # compiles what simulate adds (the policy's logits)
        imports, battles = zip(*(_fresh(_FIRST_BATTLE, env) for _ in range(FRESH)), strict=True)
    out["import_s"] = float(np.median(imports))
    out["first_battle_s"] = float(np.median(battles))
    return out


def run() -> dict[str, float]:
    """All simulator figures: ``steps_per_s_batch_{1,64,1024}`` (features included),
    ``engine_only_steps_per_s_batch_1024``, ``simulate_steps_per_s_batch_256``, ``env_step_ms``,
    the work per step (``event_cycles_per_step``, ``unit_actions_per_step``,
    ``hits_per_step``), ``compile_s`` / ``cached_load_s``, ``import_s`` and
    ``first_battle_s``.
    """
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # one core: the engine's parallel loop runs on one thread
    try:
        return _run()
    finally:
        numba.set_num_threads(threads)


def _run() -> dict[str, float]:
    out = {f"steps_per_s_batch_{b}": battle_steps_per_second(b, {1: 20, 64: 5, 1024: 3}[b])
           for b in BATCHES}
    out["engine_only_steps_per_s_batch_1024"] = battle_steps_per_second(1024, 3,
                                                                        with_features=False)
    out["simulate_steps_per_s_batch_256"] = simulate_steps_per_second()
    out["env_step_ms"] = 1e3 * env_step_seconds()
    out.update({f"{k}_per_step": v for k, v in work_per_step().items()})
    out.update(first_call_seconds())
    return out


def main() -> None:
    results = run()
    print(f"{'battle simulator':<34} {'value':>12}")
    for name, value in results.items():
        small = "ms" in name or name.endswith(("_s", "_per_step"))
        print(f"{name:<34} {value:>12,.3f}" if small else f"{name:<34} {value:>12,.0f}")


if __name__ == "__main__":
    main()
