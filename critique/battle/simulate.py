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

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from critique.battle import engine
from critique.battle.features import FEATURE_NAMES, N_FEATURES, features
from critique.battle.maps import BattleMap, get_map, random_map
from critique.battle.policies import (
    LogLinear,
    Policy,
    builtin,
    focus_fire,
    focus_fire_naive,
    log_linear,
)
from critique.battle.state import CYCLE_LIMIT, DECISION_CYCLES, KILL_BONUS, SIDE, BattleState
from critique.checks import integer, positive_int
from critique.data import TrajectorySet
from critique.jit import lazy_njit

__all__ = ["SimulationResult", "check_settings", "episode_rngs", "evaluate_policies",
           "reference_scores", "run", "score", "simulate"]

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
            the living friendly units, in time order then slot order, with each
            decision's step and each step's reward (``decision_step`` and
            ``decision_reward``).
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
        if not 0 <= episode < len(self.lengths):
            raise ValueError(f"episode={episode} is out of range ({len(self.lengths)} battles)")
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
        raise ValueError("an explicit rng=np.random.Generator is required (or rngs=, one "
                         f"generator per battle); got {type(rng).__name__}")
    positive_int("episodes", episodes)
    root = np.random.SeedSequence(int(rng.integers(0, 2**63)))
    return [np.random.default_rng(s) for s in root.spawn(episodes)]


def check_settings(cycle_limit: Any, kill_bonus: Any) -> None:
    """Raise unless ``cycle_limit`` is a positive multiple of the decision cycles and
    ``kill_bonus`` a finite number ``>= 0`` (``TypeError`` for the wrong type, naming it)."""
    if isinstance(cycle_limit, bool) or not isinstance(cycle_limit, numbers.Integral):
        raise TypeError(f"cycle_limit must be an integer; got {type(cycle_limit).__name__}")
    if int(cycle_limit) <= 0 or int(cycle_limit) % DECISION_CYCLES:
        raise ValueError(f"cycle_limit must be a positive multiple of {DECISION_CYCLES}; "
                         f"got {cycle_limit}")
    if isinstance(kill_bonus, bool) or not isinstance(kill_bonus, numbers.Real):
        raise TypeError(f"kill_bonus must be a real number; got {type(kill_bonus).__name__}")
    if not (math.isfinite(float(kill_bonus)) and float(kill_bonus) >= 0):
        raise ValueError(f"kill_bonus must be a finite number >= 0; got {kill_bonus}")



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
        rng: source of the battles' seeds; ``None`` only when ``rngs`` is given.
        record: keep trajectories and states (memory: about 2.2 kB per decision
            plus 2.3 kB per battle step on a 36 x 36 map). Each batch is played, then
            replayed from its start with the same orders to write the recording once,
            in its final order (the policy must not change what it is given).
        batch_size: battles simulated together (does not change results).
        cycle_limit: truncation cycle.
        kill_bonus: reward per enemy killed / penalty per friend lost.
        rngs: explicit per-battle generators (``len(rngs) == episodes``).

    Returns:
        A :class:`SimulationResult`.

    Raises:
        ValueError, TypeError: naming the argument, for a bad ``episodes``,
            ``batch_size``, ``cycle_limit`` or ``kill_bonus`` (``check_settings``).
        RuntimeError: with ``record``, if a batch does not replay as it was played
            (a policy that changed the state, features or mask it was given).
    """
    positive_int("episodes", episodes)
    positive_int("batch_size", batch_size)
    check_settings(cycle_limit, kill_bonus)
    gens = episode_rngs(rng, episodes) if rngs is None else list(rngs)
    if len(gens) != episodes:
        raise ValueError(f"rngs: need {episodes} generators; got {len(gens)}")
    fixed = None if isinstance(map, str) and map == "random" else get_map(map)
    plays = []
    for lo in range(0, episodes, batch_size):
        chunk = gens[lo:lo + batch_size]
        maps = [fixed] * len(chunk) if fixed else [random_map(g) for g in chunk]
        plays.append(_play(policy, maps, chunk, record, cycle_limit, kill_bonus))
    cat: dict[str, Any] = {k: np.concatenate([p[k] for p in plays])
                           for k in ("scores", "wins", "timeouts", "returns", "lengths")}
    if not record:
        return SimulationResult(**cat)
    return SimulationResult(**cat, **_recording(plays, cat["lengths"], cat["returns"],
                                                kill_bonus))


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
        rng: source of the battles' seeds; ``None`` only when ``rngs`` is given.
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
    positive_int("battles", battles)
    integer("seed", seed)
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
    """Play one batch to the end; with ``record``, keep what :func:`_replay` needs.

    That is the start state, every step's orders and log-probabilities and each
    battle's number of decisions, so that the recording can be written once, in
    its final order, into arrays allocated for the whole run.
    """
    state = engine.start(maps, gens, cycle_limit=cycle_limit)
    max_steps = cycle_limit // DECISION_CYCLES
    B = state.batch
    uniforms = np.empty((B, max_steps, SIDE))
    for j, g in enumerate(gens):
        g.random(out=uniforms[j])
    returns = np.zeros(B)
    lengths = np.zeros(B, dtype=np.int64)
    part: dict[str, Any] = {}
    if record:
        part["start"] = state.copy()
        orders = part["orders"] = np.empty((max_steps, B, SIDE), dtype=np.int64)
        logps = part["logp"] = np.empty((max_steps, B, SIDE))
        decisions = part["decisions"] = np.zeros(B, dtype=np.int64)
    buffer = np.empty((B, SIDE, 2 * SIDE, N_FEATURES))
    t = 0
    fused = policy if isinstance(policy, LogLinear) else None
    while not state.done.all():
        acted = fused.act(state, uniforms[:, t]) if fused else None
        if acted is None:
            X, mask = features(state, out=buffer)
            actions, logp = policy(state, X, mask, uniforms[:, t])
        else:
            actions, logp, counts = acted
        running = ~state.done
        if record:
            orders[t] = actions
            logps[t] = logp
            decisions += counts if acted is not None else np.count_nonzero(mask.any(axis=2), axis=1)
        out = engine.step(state, actions, kill_bonus=kill_bonus)
        returns += out.reward
        lengths += running
        t += 1
    scores, wins = score(state)
    timeouts = ~wins & state.alive[:, :SIDE].any(1) & state.alive[:, SIDE:].any(1)
    part.update({"scores": scores, "wins": wins, "timeouts": timeouts, "returns": returns,
                 "lengths": lengths, "end": state, "steps": t})
    return part


def _recording(plays: list[dict[str, Any]], lengths: np.ndarray, returns: np.ndarray,
               kill_bonus: float) -> dict[str, Any]:
    """The recorded fields of a :class:`SimulationResult`, in (battle, step, slot) order.

    The arrays are allocated once for the whole run and each batch is replayed
    into them (:func:`_replay`): the same start state and orders give the same
    battles, whose features and states are copied straight to their final rows.
    """
    s0 = plays[0]["start"]
    names = s0._arrays()
    if any((p["start"].width, p["start"].height) != (s0.width, s0.height) for p in plays):
        raise ValueError("states: all batches must have the same map size")
    decisions = np.concatenate([p["decisions"] for p in plays])
    offsets = np.concatenate([[0], np.cumsum(decisions)]).astype(np.int64)
    state_offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    N, S = int(offsets[-1]), int(state_offsets[-1])
    X = np.empty((N, 2 * SIDE, N_FEATURES))
    rec = {"mask": np.empty((N, 2 * SIDE), dtype=bool), "actions": np.empty(N, dtype=np.int64),
           "logp": np.empty(N), "step": np.empty(N, dtype=np.int64),
           "unit": np.empty(N, dtype=np.int64)}
    states = {n: np.empty((S, *getattr(s0, n).shape[1:]), dtype=getattr(s0, n).dtype)
              for n in names}
    rewards = np.empty(S)
    lo = 0
    for p in plays:
        hi = lo + len(p["lengths"])
        _replay(p, kill_bonus, offsets[lo:hi + 1], state_offsets[lo:hi + 1], X, rec, states,
                rewards)
        lo = hi
    for arr in (X, rec["mask"]):
        arr.flags.writeable = False  # TrajectorySet keeps read-only arrays without a copy
    # each step's reward on its last decision (every step has one): global step of a decision
    step_id = np.repeat(state_offsets[:-1], decisions) + rec["step"]
    last = np.flatnonzero(np.diff(step_id, append=S))
    decision_reward = np.zeros(N)
    decision_reward[last] = rewards[step_id[last]]
    trajectories = TrajectorySet(X, rec["mask"], rec["actions"], rec["logp"], offsets, returns,
                                 rec["step"], decision_reward)
    return {"trajectories": trajectories, "decision_step": rec["step"],
            "decision_unit": rec["unit"],
            "states": BattleState(**states, width=s0.width, height=s0.height,
                                  cycle_limit=s0.cycle_limit),
            "state_offsets": state_offsets, "step_rewards": rewards}


def _replay(play: dict[str, Any], kill_bonus: float, offsets: np.ndarray,
            state_offsets: np.ndarray, X: np.ndarray, rec: dict[str, np.ndarray],
            states: dict[str, np.ndarray], rewards: np.ndarray) -> None:
    """Play a batch again from its start with its recorded orders, writing its recording.

    Battle ``b``'s decisions go to rows ``offsets[b]:offsets[b+1]`` of the decision
    arrays, its states and step rewards to ``state_offsets[b]:state_offsets[b+1]``.

    Raises:
        RuntimeError: if the replay is not the battle that was played (a policy that
            changed the state it was given).
    """
    state = play["start"]
    B = state.batch
    cursor = offsets[:-1].copy()
    buffer = np.empty((B, SIDE, 2 * SIDE, N_FEATURES))
    outs = (X.reshape(len(X), -1), rec["mask"], rec["actions"], rec["logp"], rec["step"],
            rec["unit"], tuple(_bytes(states[n]) for n in states))
    ok = True
    for t in range(play["steps"]):
        feats, mask = features(state, out=buffer)
        live = np.flatnonzero(~state.done)
        ok &= _record(t, feats.reshape(B * SIDE, -1), mask, play["orders"][t], play["logp"][t],
                      state.done, tuple(_bytes(getattr(state, n)) for n in states),
                      state_offsets, cursor, offsets[1:], *outs)
        out = engine.step(state, play["orders"][t], kill_bonus=kill_bonus)
        rewards[state_offsets[live] + t] = out.reward[live]
    end = play["end"]
    if not (ok and np.array_equal(cursor, offsets[1:])
            and all(np.array_equal(getattr(state, n), getattr(end, n)) for n in states)):
        raise RuntimeError("the battles did not replay as they were played: a policy must "
                           "not change the state, features or mask it is given")


def _bytes(a: np.ndarray) -> np.ndarray:
    """``(len(a), bytes per row)`` uint8 view of a C-contiguous array."""
    return a.reshape(len(a), -1).view(np.uint8)


@lazy_njit(cache=True, nogil=True)
def _record(t, X, mask, actions, logp, done, fields, state_offsets, cursor, ends, out_X,
            out_mask, out_actions, out_logp, out_step, out_unit, out_fields):  # pragma: no cover
    """Copy step ``t`` of every running battle to its rows; False if a battle overflows them.

    ``X`` is ``(B * 5, 10 * 27)`` (a battle's slots one after the other), ``out_X`` is
    ``(N, 10 * 27)``; ``fields`` and ``out_fields`` are the state's arrays as bytes.
    """
    S = mask.shape[1]
    ok = True
    for b in range(len(done)):
        if done[b]:
            continue
        s = state_offsets[b] + t
        if s >= state_offsets[b + 1]:
            ok = False
            continue
        for f in range(len(fields)):
            src, dst = fields[f], out_fields[f]
            for j in range(src.shape[1]):
                dst[s, j] = src[b, j]
        n = cursor[b]
        for u in range(mask.shape[1]):
            legal = False
            for k in range(mask.shape[2]):
                legal = legal or mask[b, u, k]
            if not legal:
                continue
            if n >= ends[b]:
                ok = False
                break
            out_X[n, :] = X[b * S + u, :]
            out_mask[n, :] = mask[b, u, :]
            out_actions[n] = actions[b, u]
            out_logp[n] = logp[b, u]
            out_step[n] = t
            out_unit[n] = u
            n += 1
        cursor[b] = n
    return ok
