"""Simulator throughput: battle-steps per second and the time of one ``BattleEnv.step``.

One battle-step is one 20-cycle decision of one battle, features included: per
step the batch computes ``features`` (into a reused buffer) and ``step`` runs the
engine on orders drawn in advance (uniform over the 10 slots; illegal ones are
ignored, as in the engine). Whole battles are played from the start of ``map1``
to the end (fixed seeds); only steps of battles still running are counted. Each
figure is the median over repeats. ``simulate_steps_per_s_batch_256`` adds the
policy (sampling from the uniform log-linear policy) and the bookkeeping of
``simulate``. Run as a script to print the table::

    .venv/bin/python benchmarks/bench_battle.py
"""

from __future__ import annotations

import time

import numpy as np

import critique.battle as cb
from critique.battle import engine

BATCHES = (1, 64, 1024)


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


def simulate_steps_per_second(episodes: int = 256, seed: int = 0) -> float:
    """Battle-steps/s of ``simulate`` (random log-linear policy, ``record=False``)."""
    t0 = time.perf_counter()
    r = cb.simulate(np.zeros(cb.N_FEATURES), "map1", episodes, np.random.default_rng(seed),
                    record=False, batch_size=episodes)
    return float(r.lengths.sum() / (time.perf_counter() - t0))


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


def run() -> dict[str, float]:
    """All simulator figures: ``steps_per_s_batch_{1,64,1024}`` (features included),
    ``engine_only_steps_per_s_batch_1024``, ``simulate_steps_per_s_batch_256``, ``env_step_ms``.
    """
    out = {f"steps_per_s_batch_{b}": battle_steps_per_second(b, {1: 20, 64: 5, 1024: 3}[b])
           for b in BATCHES}
    out["engine_only_steps_per_s_batch_1024"] = battle_steps_per_second(1024, 3,
                                                                        with_features=False)
    out["simulate_steps_per_s_batch_256"] = simulate_steps_per_second()
    out["env_step_ms"] = 1e3 * env_step_seconds()
    return out


def main() -> None:
    results = run()
    print(f"{'battle simulator':<34} {'value':>12}")
    for name, value in results.items():
        print(f"{name:<34} {value:>12,.3f}" if "ms" in name else f"{name:<34} {value:>12,.0f}")


if __name__ == "__main__":
    main()
