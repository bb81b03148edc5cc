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

XLA runs on one thread (its flags are set before JAX is imported), as ``make bench``
runs ours on one core.
"""

from __future__ import annotations

import os

os.environ["XLA_FLAGS"] = ("--xla_cpu_multi_thread_eigen=false "
                           "intra_op_parallelism_threads=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jaxmarl import make
from jaxmarl.environments.smax import Scenario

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


def scan_steps_per_second(batch: int) -> float:
    """Env-steps/s of ``batch`` battles in one compiled scan of ``STEPS`` steps."""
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
    rates = []
    for r in range(REPEATS):
        key = jax.random.PRNGKey(r + 1)
        t0 = time.perf_counter()
        jax.block_until_ready(run(key))
        rates.append(batch * STEPS / (time.perf_counter() - t0))
    return float(np.median(rates))


def step_seconds(steps: int = 2000) -> float:
    """Median wall time of one compiled ``env.step`` of one battle, called from Python."""
    env = _env()
    step = jax.jit(env.step)
    reset = jax.jit(env.reset)
    key = jax.random.PRNGKey(0)
    _, state = reset(key)
    n = env.action_space(env.agents[0]).n
    rng = np.random.default_rng(0)
    times = []
    for t in range(steps + 50):  # the first 50 compile and warm up
        key, k = jax.random.split(key)
        actions = {agent: jnp.int32(rng.integers(n)) for agent in env.agents}
        t0 = time.perf_counter()
        obs, state, _, done, _ = step(k, state, actions)
        jax.block_until_ready(obs)
        over = bool(done["__all__"])
        if t >= 50:
            times.append(time.perf_counter() - t0)
        if over:
            _, state = reset(k)
    return float(np.median(times))


def main(argv: list[str]) -> None:
    mode = argv[0]
    if mode == "scan":
        out = {"steps_per_s": scan_steps_per_second(int(argv[1]))}
    elif mode == "step":
        out = {"step_ms": 1e3 * step_seconds()}
    else:
        raise SystemExit(f"peer_smax.py: unknown mode {mode!r} (scan B | step)")
    out.update(jax=jax.__version__, device=str(jax.devices()[0]))
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1:])
