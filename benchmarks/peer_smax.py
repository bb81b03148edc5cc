"""The peer: JaxMARL's SMAX, 5 marines against 5, timed as ``bench_battle`` times ours.

Run by ``bench_peer.py`` with the Python of ``.venv-peer`` (``make bench`` builds it from
``benchmarks/peer-requirements.lock``; JAX is not a dependency of ``critique``), one
measurement per call, printing one JSON object::

    .venv-peer/bin/python benchmarks/peer_smax.py scan 1024

What is timed. One env-step is one decision of one SMAX battle: every agent's action,
the environment's world steps and every agent's observation (``HeuristicEnemySMAX``,
scenario ``5m``: 5 marines controlled by uniform random actions, as in JaxMARL's own
``smax/speed.py``, against 5 driven by SMAX's heuristic; defaults otherwise). Modes:

* ``scan B``: ``B`` battles ``vmap``-ed and ``STEPS`` env-steps in one compiled
  ``jax.lax.scan`` (how JaxMARL measures itself; battles reset when they end); the
  figure is ``B x STEPS`` over the wall time of the compiled call, median of
  ``REPEATS``, compilation excluded.
* ``step``: one battle stepped from Python, one compiled ``env.step`` per call and the
  result fetched to the host (how a Gymnasium user steps one battle); the figure is
  the median wall time of one step.

The process is pinned to one CPU (``os.sched_setaffinity``, before JAX is imported,
with XLA's Eigen thread pool off), as ``make bench`` runs ours on one core; each figure
comes with ``cpu_per_wall``, the process's CPU time over the wall time of what was timed
(at most about 1 on one CPU).
"""

from __future__ import annotations

import os

os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
os.environ["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false"
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jaxmarl import make  # noqa: E402
from jaxmarl.environments.smax import Scenario  # noqa: E402

STEPS = 128
REPEATS = 5


def _env():
    # "5m" as JaxMARL's smax/speed.py defines it: 5 marines a side, fixed positions
    five = Scenario(jnp.zeros((10,), dtype=jnp.uint8), num_allies=5, num_enemies=5,
                    smacv2_position_generation=False, smacv2_unit_type_generation=False)
    return make("HeuristicEnemySMAX", scenario=five)


def _actions(env, key, batch):
    n = env.action_space(env.agents[0]).n
    a = jax.random.randint(key, (len(env.agents), batch), 0, n)
    return {agent: a[i] for i, agent in enumerate(env.agents)}


def scan_steps_per_second(batch: int) -> tuple[float, float]:
    """Env-steps/s of ``batch`` battles in one compiled scan of ``STEPS`` steps, and the
    CPU time over the wall time of the timed calls."""
    env = _env()

    def rollout(key):
        key, k = jax.random.split(key)
        _, state = jax.vmap(env.reset)(jax.random.split(k, batch))

        def body(carry, _):
            state, key = carry
            key, ka, ks = jax.random.split(key, 3)
            _, state, reward, _, _ = jax.vmap(env.step)(
                jax.random.split(ks, batch), state, _actions(env, ka, batch))
            return (state, key), reward[env.agents[0]].sum()

        return jax.lax.scan(body, (state, key), None, STEPS)[1].sum()

    run = jax.jit(rollout).lower(jax.random.PRNGKey(0)).compile()
    rates, wall, cpu = [], 0.0, time.process_time()
    for r in range(REPEATS):
        key = jax.random.PRNGKey(r + 1)
        t0 = time.perf_counter()
        jax.block_until_ready(run(key))
        rates.append(batch * STEPS / (time.perf_counter() - t0))
        wall += time.perf_counter() - t0
    return float(np.median(rates)), (time.process_time() - cpu) / wall


def step_seconds(steps: int = 2000) -> tuple[float, float]:
    """Median wall time of one compiled ``env.step`` of one battle, called from Python, and
    the CPU time over the wall time of the steps timed."""
    env = _env()
    step = jax.jit(env.step)
    reset = jax.jit(env.reset)
    key = jax.random.PRNGKey(0)
    _, state = reset(key)
    n = env.action_space(env.agents[0]).n
    rng = np.random.default_rng(0)
    times, cpu = [], 0.0
    for t in range(steps + 50):  # the first 50 compile and warm up
        key, k = jax.random.split(key)
        actions = {agent: jnp.int32(rng.integers(n)) for agent in env.agents}
        t0, c0 = time.perf_counter(), time.process_time()
        obs, state, _, done, _ = step(k, state, actions)
        jax.block_until_ready(obs)
        over = bool(done["__all__"])
        if t >= 50:
            cpu += time.process_time() - c0
            times.append(time.perf_counter() - t0)
        if over:
            _, state = reset(k)
    return float(np.median(times)), cpu / sum(times)


def main(argv: list[str]) -> None:
    mode = argv[0]
    if mode == "scan":
        rate, load = scan_steps_per_second(int(argv[1]))
        out = {"steps_per_s": rate, "cpu_per_wall": load}
    elif mode == "step":
        seconds, load = step_seconds()
        out = {"step_ms": 1e3 * seconds, "cpu_per_wall": load}
    else:
        raise SystemExit(f"peer_smax.py: unknown mode {mode!r} (scan B | step)")
    out.update(jax=jax.__version__, device=str(jax.devices()[0]),
               cpus=len(os.sched_getaffinity(0)))
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1:])
