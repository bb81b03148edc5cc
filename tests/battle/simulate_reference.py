"""Today's ``simulate``/``run`` bookkeeping and log-linear policy, kept as the reference.

``critique.battle.simulate`` records a battle into preallocated arrays and samples
the log-linear policy in compiled loops; this is the per-step numpy version it
replaces (lists of per-step copies, one ``BattleState.take`` snapshot per step,
concatenation and a stable argsort into (battle, step, slot) order). The tests
play the same battles with both and require every returned array to agree bit
for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from critique.battle import engine
from critique.battle.features import N_FEATURES, features
from critique.battle.maps import BattleMap, get_map, random_map
from critique.battle.policies import Policy
from critique.battle.simulate import MapSpec, SimulationResult, episode_rngs, score
from critique.battle.state import CYCLE_LIMIT, DECISION_CYCLES, KILL_BONUS, SIDE, BattleState
from critique.data import TrajectorySet
from critique.softmax import inverse_cdf, log_probs, log_softmax, row_dots


def log_linear(theta: np.ndarray, temperature: float | np.ndarray = 1.0) -> Policy:
    """``critique.battle.policies.log_linear`` as it was (whole-array numpy)."""
    theta = np.asarray(theta, dtype=np.float64)
    temperature = np.asarray(temperature, dtype=np.float64)
    if not (np.isfinite(temperature).all() and (temperature > 0).all()):
        raise ValueError(f"temperature must be positive and finite; got {temperature}")
    if theta.ndim == 2:
        scaled = theta / temperature.reshape(-1, 1) if temperature.ndim else theta / temperature
    elif temperature.ndim == 0:
        scaled = theta / temperature
    else:
        raise ValueError("a temperature per battle needs a theta per battle (B, 27)")

    def policy(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray]:
        B, S = X.shape[:2]
        actions = np.zeros((B, S), dtype=np.int64)
        logp = np.zeros((B, S))
        rows = np.any(mask, axis=-1)
        if rows.any():
            if scaled.ndim == 1:
                lp = _log_probs(scaled, X, mask, rows)
            else:
                if len(scaled) != B:
                    raise ValueError(f"theta has {len(scaled)} rows for a batch of {B} battles")
                z = np.einsum("nad,nd->na", X[rows], scaled[np.nonzero(rows)[0]])
                lp = log_softmax(np.where(mask[rows], z, -np.inf))
            a = inverse_cdf(np.exp(lp), mask[rows], uniforms[rows])
            actions[rows] = a
            logp[rows] = lp[np.arange(len(a)), a]
        return actions, logp

    return policy


def _log_probs(theta: np.ndarray, X: np.ndarray, mask: np.ndarray, rows: np.ndarray,
               ) -> np.ndarray:
    z = row_dots(X, theta, mask)[rows]
    m = mask[rows]
    if not np.isfinite(z[m]).all() or not np.isfinite(theta).all():
        return log_probs(theta, X[rows], m)
    return log_softmax(z)


def run(
    policy: Policy,
    map: MapSpec,
    episodes: int,
    rng: np.random.Generator | None,
    *,
    record: bool = False,
    batch_size: int = 256,
    cycle_limit: int = CYCLE_LIMIT,
    kill_bonus: float = KILL_BONUS,
    rngs: list[np.random.Generator] | None = None,
) -> SimulationResult:
    """``critique.battle.run`` as it was."""
    gens = episode_rngs(rng, episodes) if rngs is None else list(rngs)
    if len(gens) != episodes:
        raise ValueError(f"rngs: need {episodes} generators; got {len(gens)}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1; got {batch_size}")
    fixed = None if isinstance(map, str) and map == "random" else get_map(map)
    parts = []
    for lo in range(0, episodes, batch_size):
        chunk = gens[lo:lo + batch_size]
        maps = [fixed] * len(chunk) if fixed else [random_map(g) for g in chunk]
        parts.append(_play(policy, maps, chunk, record, cycle_limit, kill_bonus))
    return _merge(parts, record)


def simulate(
    theta: np.ndarray,
    map: MapSpec,
    episodes: int,
    rng: np.random.Generator | None,
    temperature: float | np.ndarray = 1.0,
    record: bool = True,
    **kwargs: Any,
) -> SimulationResult:
    """``critique.battle.simulate`` as it was."""
    theta = np.asarray(theta, dtype=np.float64)
    if theta.ndim == 2:
        if len(theta) != episodes:
            raise ValueError(f"theta has {len(theta)} rows for {episodes} episodes")
        kwargs["batch_size"] = max(episodes, 1)
    return run(log_linear(theta, temperature), map, episodes, rng, record=record, **kwargs)


def evaluate_policies(thetas: np.ndarray, map: MapSpec, battles: int, seed: int) -> np.ndarray:
    """``critique.battle.evaluate_policies`` as it was."""
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    children = np.random.SeedSequence(seed).spawn(battles)
    rngs = [np.random.default_rng(c) for _ in range(len(thetas)) for c in children]
    result = simulate(np.repeat(thetas, battles, axis=0), map, len(rngs), None, record=False,
                      rngs=rngs)
    return result.scores.reshape(len(thetas), battles).mean(axis=1)


def _play(policy: Policy, maps: list[BattleMap], gens: list[np.random.Generator],
          record: bool, cycle_limit: int, kill_bonus: float) -> dict[str, Any]:
    state = engine.start(maps, gens, cycle_limit=cycle_limit)
    max_steps = cycle_limit // DECISION_CYCLES
    uniforms = np.stack([g.random((max_steps, SIDE)) for g in gens])
    B = state.batch
    returns = np.zeros(B)
    lengths = np.zeros(B, dtype=np.int64)
    log: dict[str, list[np.ndarray]] = {k: [] for k in
                                        ("X", "mask", "a", "logp", "ep", "t", "u", "r",
                                                  "snap_ep")}
    snaps: list[BattleState] = []
    buffer = np.empty((B, SIDE, 2 * SIDE, N_FEATURES))
    t = 0
    while not state.done.all():
        X, mask = features(state, out=buffer)
        actions, logp = policy(state, X, mask, uniforms[:, t])
        running = ~state.done
        if record:
            rows = mask.any(-1)
            eb, eu = np.nonzero(rows)
            for key, val in (("X", X[rows]), ("mask", mask[rows]), ("a", actions[rows]),
                             ("logp", logp[rows]), ("ep", eb), ("t", np.full(len(eb), t)),
                             ("u", eu)):
                log[key].append(val)
            log["snap_ep"].append(np.nonzero(running)[0])
            snaps.append(state.take(log["snap_ep"][-1]))
        out = engine.step(state, actions, kill_bonus=kill_bonus)
        returns += out.reward
        lengths += running
        if record:
            log["r"].append(out.reward[running])
        t += 1
    scores, wins = score(state)
    timeouts = ~wins & state.alive[:, :SIDE].any(1) & state.alive[:, SIDE:].any(1)
    part: dict[str, Any] = {"scores": scores, "wins": wins, "timeouts": timeouts,
                            "returns": returns, "lengths": lengths}
    if record:
        ep = np.concatenate(log["ep"])
        order = np.argsort(ep, kind="stable")  # (battle, step, slot) order
        part.update({k: np.concatenate(log[k])[order] for k in ("X", "mask", "a", "logp", "t",
                                                                  "u")})
        part["ep"] = ep[order]
        snap_ep = np.concatenate(log["snap_ep"])
        sorder = np.argsort(snap_ep, kind="stable")  # appended step by step: (battle, step)
        part["states"] = BattleState.concat(snaps).take(sorder)
        part["r"] = np.concatenate(log["r"])[sorder]
    return part


def _merge(parts: list[dict[str, Any]], record: bool) -> SimulationResult:
    cat: dict[str, Any] = {k: np.concatenate([p[k] for p in parts])
           for k in ("scores", "wins", "timeouts", "returns", "lengths")}
    if not record:
        return SimulationResult(**cat)
    counts = np.concatenate([np.bincount(p["ep"], minlength=len(p["scores"])) for p in parts])
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    traj = TrajectorySet(
        np.concatenate([p["X"] for p in parts]), np.concatenate([p["mask"] for p in parts]),
        np.concatenate([p["a"] for p in parts]), np.concatenate([p["logp"] for p in parts]),
        offsets, cat["returns"])
    return SimulationResult(
        **cat, trajectories=traj, decision_step=np.concatenate([p["t"] for p in parts]),
        decision_unit=np.concatenate([p["u"] for p in parts]),
        states=BattleState.concat([p["states"] for p in parts]),
        state_offsets=np.concatenate([[0], np.cumsum(cat["lengths"])]).astype(np.int64),
        step_rewards=np.concatenate([p["r"] for p in parts]))
