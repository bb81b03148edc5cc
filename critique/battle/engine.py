"""Batched cycle-level engine of a 5-vs-5 footman battle (B battles at once, compiled).

Slots 0-4 are the friendly units (the agent's), 5-9 the enemies (the built-in AI).
One :func:`step` is one agent decision: the orders are applied, then 20 game
cycles run. Rules per unit (facts from Wargus/Stratagus, see ``docs/battle.md``):

* A unit is *ready* (acts) at the cycle stored in ``ready``. When ready it first
  resolves its target: if it has none or the target is dead it picks one by the
  built-in rule (:mod:`critique.battle.ai`, reaction range 4 for friends, 6 for
  enemies); with none in range it idles and rescans 15 cycles later.
* Target within range 1 (``isqrt(dx^2+dy^2) <= 1``, the 8 neighbours): a swing
  starts. Its hit lands 10 cycles later (if the target still lives, whatever the
  distance); the unit is ready again 25 cycles after the start. Swings are never
  interrupted.
* Otherwise it steps to a neighbouring tile (8-connected), entering it at once and
  ready again 16 cycles later. The step goes toward a *goal tile*: the free tile
  adjacent to the target nearest to the unit (squared distance; ties in the fixed
  ``OFFSETS`` order), or the target's tile if none is free. Of the free neighbours
  that strictly reduce the squared distance to the goal it takes the one that
  reduces it most (ties in ``OFFSETS`` order). With none, or when it loses a
  conflict, it is blocked and waits 10 cycles.
* Damage per landed hit is ``max(6 - 2, 1) + 3 - r % 4`` (uniform on 4..7), with
  ``r`` from the battle's own pre-drawn stream, consumed in slot order.
* Death at HP <= 0: the tile is freed, the pending hit and all actions are gone.
  The battle ends in the cycle where a side has no unit left.

Order of events within a cycle: (1) all hits due land, simultaneously (damage
drawn in slot order; deaths after all hits, so two units can kill each other); an
idle unit hit by the other side targets its attacker (lowest slot if several) and
acts in this cycle; (2) all ready units act, simultaneously: they see the
occupancy after the deaths of step 1; a tile vacated in this cycle is still taken;
when several units pick the same free tile the lowest slot gets it, the others are
blocked.

Cycles in which no unit is ready and no hit is due change nothing, so each battle
jumps from one of its event cycles to the next (battles are independent and need
not be at the same cycle). The loop is compiled (numba,
:mod:`critique.battle._kernels`) and plays one battle after the other. From a
batch of ``PARALLEL_BATCH`` (1,024) battles on, when numba has more than one
thread (``numba.set_num_threads``, ``NUMBA_NUM_THREADS``), the battles are spread
over them; a battle's result does not depend on which thread plays it. The first
call in a new environment compiles the loop (several seconds); numba caches it on
disk beside the module, so later processes only load it. The compiled module (and
numba) is imported by the first :func:`order`, :func:`step` or :func:`advance`, not
with this module. ``tests/battle`` checks
the engine bit for bit against the whole-array numpy engine it replaces
(``tests/battle/engine_reference.py``) and against an independent cycle-by-cycle
reference implementation.

Orders at the start of a step: a legal order (living target, not itself) replaces
the unit's target; an idle unit acts on it in that cycle, a busy one (mid-swing,
mid-step, blocked) when it is next ready. Illegal orders (``-1``, dead target,
itself, out of range) are ignored: the unit keeps its current behaviour.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from types import ModuleType

import numpy as np

from critique.battle.maps import BattleMap
from critique.battle.state import (
    CYCLE_LIMIT,
    DECISION_CYCLES,
    KILL_BONUS,
    MAX_HP,
    NEVER,
    SIDE,
    UNITS,
    BattleState,
    StepOutcome,
    damage_streams,
)
from critique.checks import integer

__all__ = ["BattleState", "StepOutcome", "advance", "legal_targets", "order", "start", "step"]


def start(
    maps: BattleMap | Sequence[BattleMap],
    rngs: Sequence[np.random.Generator],
    *,
    cycle_limit: int = CYCLE_LIMIT,
) -> BattleState:
    """New battles at cycle 0: every unit idle, full HP, ready to scan at once.

    Args:
        maps: one map for all battles or one per battle (same width and height).
        rngs: one generator per battle; each battle's randomness comes only from
            its own generator, so results do not depend on the batch.
        cycle_limit: truncation cycle (a multiple of 20).

    Returns:
        The ``BattleState`` of ``len(rngs)`` battles.
    """
    B = len(rngs)
    maps = [maps] * B if isinstance(maps, BattleMap) else list(maps)
    if len(maps) != B:
        raise ValueError(f"maps: need one map or one per battle ({B}); got {len(maps)}")
    if B == 0:
        raise ValueError("rngs: need at least one battle")
    W, H = maps[0].width, maps[0].height
    if any((m.width, m.height) != (W, H) for m in maps):
        raise ValueError("maps: all maps of a batch must have the same width and height")
    if (isinstance(cycle_limit, bool) or not isinstance(cycle_limit, numbers.Integral)
            or cycle_limit <= 0 or cycle_limit % DECISION_CYCLES):
        raise ValueError(f"cycle_limit must be a positive multiple of 20; got {cycle_limit}")
    placed = [m.placement() for m in maps]
    pos = np.stack([p for p, _ in placed])
    alive = np.stack([a for _, a in placed])
    grid = np.full((B, H + 2, W + 2), -1, dtype=np.int8)  # a blocked border around the map
    grid[:, 1:-1, 1:-1] = 0
    b, u = np.nonzero(alive)
    grid[b, pos[b, u, 1] + 1, pos[b, u, 0] + 1] = u + 1
    flat_grid = grid.reshape(B, -1)
    full = np.full((B, UNITS), NEVER)
    return BattleState(
        pos=pos, hp=np.where(alive, MAX_HP, 0).astype(np.int64), alive=alive,
        target=np.full((B, UNITS), -1, dtype=np.int64), mode=np.zeros((B, UNITS), np.int8),
        ready=np.where(alive, 0, NEVER), hit_at=full.copy(),
        swing_target=np.full((B, UNITS), -1, dtype=np.int64), cycle=np.zeros(B, np.int64),
        done=np.zeros(B, dtype=bool), grid=flat_grid, damage=damage_streams(rngs),
        hits=np.zeros(B, dtype=np.int64), width=W, height=H, cycle_limit=cycle_limit)


def legal_targets(state: BattleState) -> np.ndarray:
    """``(B, 5, 10)`` bool: friendly unit u may attack slot k (both alive, k != u, not done)."""
    m = state.alive[:, :SIDE, None] & state.alive[:, None, :] & ~state.done[:, None, None]
    m[:, np.arange(SIDE), np.arange(SIDE)] = False
    return m


def order(state: BattleState, actions: np.ndarray) -> None:
    """Give every living friendly unit its ordered target, in place (module docstring).

    Args:
        state: the battles.
        actions: ``(B, 5)`` int target slot per friendly unit; illegal orders
            (``-1``, out of range, itself, a dead target, an ended battle) are ignored.
    """
    s = _contiguous(state)
    _compiled().order_all(s.alive, s.target, s.mode, s.ready, s.cycle, s.done,
                       _checked(s, actions))


def step(state: BattleState, actions: np.ndarray, *, kill_bonus: float = KILL_BONUS,
         ) -> StepOutcome:
    """One decision: :func:`order`, then :func:`advance` 20 cycles, in place.

    Args:
        state: the battles; ended battles are left unchanged (reward 0).
        actions: ``(B, 5)`` int target slot per friendly unit (illegal ones ignored).
        kill_bonus: reward per enemy killed (and penalty per friend lost).

    Returns:
        The :class:`StepOutcome` of this step.
    """
    s = _contiguous(state)
    B = s.batch
    reward, terminated, truncated = np.empty(B), np.empty(B, bool), np.empty(B, bool)
    kernels = _compiled()
    kernel = kernels.step_all_parallel if _parallel(kernels, B) else kernels.step_all
    kernel(s.pos, s.hp, s.alive, s.target, s.mode, s.ready, s.hit_at, s.swing_target, s.cycle,
           s.done, s.grid, s.damage, s.hits, s.width + 2, _checked(s, actions), DECISION_CYCLES,
           s.cycle_limit, float(kill_bonus), reward, terminated, truncated, _counts(B))
    return StepOutcome(reward, terminated, truncated)


def advance(state: BattleState, cycles: int) -> None:
    """Run ``cycles`` game cycles without new orders, in place (ended battles stay put).

    Each battle handles its own event cycles (a unit ready or a hit due) one after
    the other; battles are independent, so they need not be in the same cycle,
    and nothing changes in a battle between its event cycles.

    Raises:
        ValueError: if ``cycles`` is not an integer ``>= 0``.
    """
    integer("cycles", cycles)
    s = _contiguous(state)
    B = s.batch
    _compiled().step_all(s.pos, s.hp, s.alive, s.target, s.mode, s.ready, s.hit_at, s.swing_target,
                      s.cycle, s.done, s.grid, s.damage, s.hits, s.width + 2,
                      np.full((B, SIDE), -1), int(cycles), NEVER, 0.0, np.empty(B),
                      np.empty(B, bool), np.empty(B, bool), _counts(B))


PARALLEL_BATCH = 1024  # from this batch on, battles are spread over numba's threads


def _parallel(kernels: ModuleType, batch: int) -> bool:
    return batch >= PARALLEL_BATCH and kernels.numba.get_num_threads() > 1


_kernels: ModuleType | None = None


def _compiled() -> ModuleType:
    """``critique.battle._kernels``, imported (with numba) by the first order or step."""
    global _kernels
    if _kernels is None:
        from critique.battle import _kernels as kernels

        _kernels = kernels
    return _kernels


def _counts(batch: int) -> np.ndarray:
    return np.zeros((batch, 3), dtype=np.int64)


def _checked(s: BattleState, actions: np.ndarray) -> np.ndarray:
    actions = np.asarray(actions)
    if actions.shape != (s.batch, SIDE) or actions.dtype.kind not in "iu":  # integers
        raise ValueError(f"actions must be ({s.batch}, {SIDE}) integers; got {actions.shape} "
                         f"{actions.dtype}")
    return np.ascontiguousarray(actions, dtype=np.int64)


_FIELDS = ("pos", "hp", "alive", "target", "mode", "ready", "hit_at", "swing_target", "cycle",
           "done", "grid", "damage", "hits")


def _contiguous(s: BattleState) -> BattleState:
    """``s`` with every array C-contiguous, so the compiled loops can write into it."""
    for name in _FIELDS:
        a = getattr(s, name)
        if not a.flags.c_contiguous:
            setattr(s, name, np.ascontiguousarray(a))
    return s
