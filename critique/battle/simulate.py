"""Run a friendly policy over many battles at once and record what happened.

Randomness: ``rng`` is used once, to draw the root entropy of a
``np.random.SeedSequence``; battle ``j`` gets the ``j``-th spawned child and its own
``Generator``, which draws, in this order, the random placement (for
``map="random"``), the damage stream, and the policy's uniforms ``(300, 5)``
(one per decision and friendly slot). So results depend only on ``rng`` and ``j``,
not on ``batch_size``, and a battle run alone from the same child seed gives the
same trajectory as in a batch.

Score of a battle (the paper's tables): a win (every enemy dead, a friend alive)
scores the friends' remaining HP; otherwise (a loss, a draw where both sides die
in the same cycle, or a timeout at the cycle limit) it scores minus the enemies'
remaining HP. A timeout is not a win.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from critique.battle import engine
from critique.battle.features import FEATURE_NAMES, N_FEATURES, features
from critique.battle.maps import BattleMap, get_map, random_map
from critique.battle.policies import Policy, builtin, focus_fire, focus_fire_naive, log_linear
from critique.battle.state import CYCLE_LIMIT, DECISION_CYCLES, KILL_BONUS, SIDE, BattleState
from critique.data import TrajectorySet

__all__ = ["SimulationResult", "episode_rngs", "evaluate_policies", "reference_scores", "run",
           "score", "simulate"]

MapSpec = str | BattleMap | Mapping[str, Any] | Path


@dataclass(frozen=True)
class SimulationResult:
    """Outcome of ``E`` battles.

    Attributes:
        scores: ``(E,)`` score of each battle (module docstring).
        wins: ``(E,)`` bool, all enemies dead with a friend standing.
        timeouts: ``(E,)`` bool, stopped at the cycle limit.
        returns: ``(E,)`` total reward of each battle.
        lengths: ``(E,)`` number of decision steps of each battle.
        trajectories: when recorded, one trajectory per battle: the decisions of
            the living friendly units, in time order then slot order.
        decision_step: ``(N,)`` decision step ``t`` of each recorded decision.
        decision_unit: ``(N,)`` friendly slot of each recorded decision.
        states: when recorded, the state before every decision step, battle after
            battle: battle ``j`` step ``t`` is snapshot ``state_offsets[j] + t``.
        state_offsets: ``(E+1,)`` start of each battle's snapshots.
        step_rewards: ``(S,)`` reward of the step taken from each snapshot.
    """

    scores: np.ndarray
    wins: np.ndarray
    timeouts: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    trajectories: TrajectorySet | None = None
    decision_step: np.ndarray | None = None
    decision_unit: np.ndarray | None = None
    states: BattleState | None = None
    state_offsets: np.ndarray | None = None
    step_rewards: np.ndarray | None = None

    def state(self, episode: int, t: int) -> BattleState:
        """A copy (batch of 1) of battle ``episode`` before decision step ``t``."""
        if self.states is None or self.state_offsets is None:
            raise ValueError("states were not recorded (run with record=True)")
        if not 0 <= t < self.lengths[episode]:
            raise ValueError(f"t={t} is out of range for episode {episode} "
                             f"({self.lengths[episode]} steps)")
        return self.states.take(int(self.state_offsets[episode]) + t)


def score(state: BattleState) -> tuple[np.ndarray, np.ndarray]:
    """``(scores, wins)``, both ``(B,)``, of the battles in their current state."""
    f_alive = np.any(state.alive[:, :SIDE], axis=1)
    wins = f_alive & ~np.any(state.alive[:, SIDE:], axis=1)
    hp = np.where(state.alive, state.hp, 0)
    scores = np.where(wins, hp[:, :SIDE].sum(1), -hp[:, SIDE:].sum(1))
    return scores.astype(np.float64), wins


def episode_rngs(rng: np.random.Generator | None, episodes: int
                 ) -> list[np.random.Generator]:
    """The per-battle generators of ``episodes`` battles (module docstring)."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError("an explicit rng=np.random.Generator is required")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1; got {episodes}")
    root = np.random.SeedSequence(int(rng.integers(0, 2**63)))
    return [np.random.default_rng(s) for s in root.spawn(episodes)]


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
    """Play ``episodes`` battles of ``policy`` against the built-in AI.

    Args:
        policy: a :data:`~critique.battle.policies.Policy`.
        map: ``"map1"``, ``"map2"``, ``"random"`` (a fresh placement per battle),
            a :class:`BattleMap`, a dict or a JSON path.
        episodes: number of battles ``E``.
        rng: source of the battles' seeds (used only if ``rngs`` is None).
        record: keep trajectories and states (memory: about 2.2 kB per decision
            plus 2.3 kB per battle step on a 36 x 36 map).
        batch_size: battles simulated together (does not change results).
        cycle_limit: truncation cycle.
        kill_bonus: reward per enemy killed / penalty per friend lost.
        rngs: explicit per-battle generators (``len(rngs) == episodes``).

    Returns:
        A :class:`SimulationResult`.
    """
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
    """Battles of the shared log-linear policy ``theta`` at ``temperature``.

    Args:
        theta: ``(27,)`` for every battle, or ``(episodes, 27)``: battle ``j`` plays
            ``theta[j]`` (all battles then run as one batch), so that several
            policies are scored together, on the same seeds if ``rngs`` repeats them.
        map: as in :func:`run`.
        episodes: number of battles.
        rng: source of the battles' seeds (unused if ``rngs`` is given).
        temperature: a scalar, or ``(episodes,)`` with a 2-d ``theta``.
        record: keep trajectories and states.
        **kwargs: passed to :func:`run`.

    The recorded ``behaviour_logp`` is the log-probability of each action under
    ``theta / temperature``.
    """
    theta = np.asarray(theta, dtype=np.float64)
    if theta.ndim == 2:
        if len(theta) != episodes:
            raise ValueError(f"theta has {len(theta)} rows for {episodes} episodes")
        kwargs["batch_size"] = max(episodes, 1)
    return run(log_linear(theta, temperature), map, episodes, rng, record=record, **kwargs)


def evaluate_policies(thetas: np.ndarray, map: MapSpec, battles: int, seed: int) -> np.ndarray:
    """Mean scores ``(K,)`` of the policies ``thetas`` ``(K, 27)`` on ``map``.

    Every policy plays the same ``battles`` battles (common random numbers: the
    same placements and damage streams), drawn from ``seed``; all ``K x battles``
    battles run as one batch.
    """
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    children = np.random.SeedSequence(seed).spawn(battles)
    rngs = [np.random.default_rng(c) for _ in range(len(thetas)) for c in children]
    result = simulate(np.repeat(thetas, battles, axis=0), map, len(rngs), None, record=False,
                      rngs=rngs)
    return result.scores.reshape(len(thetas), battles).mean(axis=1)


def reference_scores(map: MapSpec, episodes: int, rng: np.random.Generator,
                     ) -> dict[str, SimulationResult]:
    """Play the reference policies on the same ``episodes`` seeded battles.

    Returns:
        ``{"random": ..., "random_enemies": ..., "builtin": ..., "focus_fire": ...,
        "focus_fire_naive": ...}``. ``random`` is the log-linear policy at
        ``theta = 0`` (uniform over the legal targets, friends included);
        ``random_enemies`` is uniform over the living enemies (``theta`` 50 on
        ``target_is_enemy``, 0 elsewhere: each living friend is ``e^-50`` times as
        likely as an enemy). Each policy's battles are drawn from the same stream, so
        adding a policy changes no other's results. Summarise with
        :func:`critique.stats.summarize`.
    """
    gens_seed = int(rng.integers(0, 2**63))
    enemies_only = np.zeros(N_FEATURES)
    enemies_only[FEATURE_NAMES.index("target_is_enemy")] = 50.0
    policies = {"random": log_linear(np.zeros(N_FEATURES)),
                "random_enemies": log_linear(enemies_only), "builtin": builtin,
                "focus_fire": focus_fire, "focus_fire_naive": focus_fire_naive}
    return {name: run(policy, map, episodes, np.random.default_rng(gens_seed))
            for name, policy in policies.items()}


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
