"""The state of a batch of battles: constants of the rules and the ``BattleState`` arrays.

Facts from Wargus/Stratagus (see ``docs/battle.md``): 60 HP footmen, armor 2,
basic damage 6, piercing 3; 16 cycles per tile, a 10-cycle wait when blocked, a
swing every 25 cycles with the hit on cycle 10, idle rescans every 15 cycles, a
decision every 20 cycles.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["CYCLE_LIMIT", "KILL_BONUS", "SIDE", "BattleState", "StepOutcome", "damage_streams",
           "hit_damage"]

SIDE, UNITS = 5, 10
MAX_HP = 60
DECISION_CYCLES = 20
MOVE_CYCLES, BLOCKED_WAIT, SWING_CYCLES, HIT_CYCLE, RESCAN_CYCLES = 16, 10, 25, 10, 15
BASIC_DAMAGE, ARMOR, PIERCING = 6, 2, 3
CYCLE_LIMIT = 6000  # 200 s of game time = 300 decisions
KILL_BONUS = 50.0
STREAM = 256  # damage draws per battle; a battle lands at most 10 * 24 = 240 hits
IDLE, MOVE, SWING, WAIT = 0, 1, 2, 3
NEVER = np.int64(2**60)
OFFSETS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]])


def hit_damage(r: np.ndarray) -> np.ndarray:
    """Stratagus's melee damage for random integers ``r``: uniform on 4..7 for footmen."""
    d = max(BASIC_DAMAGE - ARMOR, 1) + PIERCING
    return d - r % ((d + 2) // 2)


@dataclass
class BattleState:
    """The state of ``B`` battles; every field has the batch as its first axis.

    Attributes:
        pos: ``(B, 10, 2)`` int64 tile ``[x, y]`` of each slot.
        hp: ``(B, 10)`` int64 hit points (0 once dead).
        alive: ``(B, 10)`` bool.
        target: ``(B, 10)`` int64 current target slot, -1 for none.
        mode: ``(B, 10)`` int8: 0 idle, 1 stepping, 2 swinging, 3 blocked.
        ready: ``(B, 10)`` int64 cycle at which the unit next acts (``NEVER`` if dead).
        hit_at: ``(B, 10)`` int64 cycle at which its pending hit lands, or ``NEVER``.
        swing_target: ``(B, 10)`` int64 slot the pending hit will strike.
        cycle: ``(B,)`` int64 game cycle of the battle's clock.
        done: ``(B,)`` bool, the battle has ended.
        grid: ``(B, (height + 2) * (width + 2))`` int8 occupancy of the map with a
            border of blocked cells: slot + 1, 0 for a free tile, -1 off the map;
            tile ``(x, y)`` is cell :meth:`cell` ``(x, y)``.
        damage: ``(B, 256)`` int8 the battle's damage stream.
        hits: ``(B,)`` int64 how many draws of the stream have been used.
        width: map width. height: map height. cycle_limit: truncation cycle.
    """

    pos: np.ndarray
    hp: np.ndarray
    alive: np.ndarray
    target: np.ndarray
    mode: np.ndarray
    ready: np.ndarray
    hit_at: np.ndarray
    swing_target: np.ndarray
    cycle: np.ndarray
    done: np.ndarray
    grid: np.ndarray
    damage: np.ndarray
    hits: np.ndarray
    width: int
    height: int
    cycle_limit: int = CYCLE_LIMIT

    def cell(self, x: int, y: int) -> int:
        """Index into ``grid[b]`` of tile ``(x, y)``."""
        return (y + 1) * (self.width + 2) + x + 1

    @property
    def batch(self) -> int:
        """Number of battles ``B``."""
        return self.hp.shape[0]

    def _arrays(self) -> list[str]:
        return [f.name for f in fields(self) if f.name not in ("width", "height", "cycle_limit")]

    def take(self, index: np.ndarray | Sequence[int] | int) -> BattleState:
        """A deep copy of the battles ``index`` (repeats allowed), as a new batch."""
        index = np.atleast_1d(np.asarray(index, dtype=np.int64))
        arrays = {name: getattr(self, name)[index].copy() for name in self._arrays()}
        return BattleState(**arrays, width=self.width, height=self.height,
                           cycle_limit=self.cycle_limit)

    def copy(self) -> BattleState:
        """A deep copy of the whole batch."""
        return self.take(np.arange(self.batch))

    def reseed(self, rngs: Sequence[np.random.Generator]) -> BattleState:
        """Give every battle a fresh damage stream (for rollouts from a saved state).

        Args:
            rngs: one generator per battle.

        Returns:
            ``self``, with ``damage`` redrawn and ``hits`` reset to 0.
        """
        if len(rngs) != self.batch:
            raise ValueError(f"rngs: need one generator per battle ({self.batch}); got {len(rngs)}")
        self.damage = damage_streams(rngs)
        self.hits = np.zeros(self.batch, dtype=np.int64)
        return self

    @staticmethod
    def concat(states: Sequence[BattleState]) -> BattleState:
        """Stack batches on the same map size into one."""
        s0 = states[0]
        if any((s.width, s.height) != (s0.width, s0.height) for s in states):
            raise ValueError("states: all batches must have the same map size")
        arrays = {n: np.concatenate([getattr(s, n) for s in states]) for n in s0._arrays()}
        return BattleState(**arrays, width=s0.width, height=s0.height, cycle_limit=s0.cycle_limit)


@dataclass(frozen=True)
class StepOutcome:
    """What one decision step did, per battle (all ``(B,)``).

    Attributes:
        reward: damage dealt to enemies - damage taken by friends (HP lost,
            friendly fire included) + ``kill_bonus`` x (enemies killed - friends lost).
        terminated: a side was wiped out in this step.
        truncated: the cycle limit was reached with both sides standing.
    """

    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray


def damage_streams(rngs: Sequence[np.random.Generator]) -> np.ndarray:
    """``(len(rngs), 256)`` int8 damage values, one stream per generator."""
    return np.stack([hit_damage(g.integers(0, 2**15, STREAM)) for g in rngs]).astype(np.int8)
