"""Today's numpy engine, kept as the reference of the compiled one (``critique.battle.engine``).

The batched, event-skipping engine as it was written in whole-array numpy, one
pass of the loop handling the next event cycle of every battle at once (the
rules are in ``critique/battle/engine.py``'s docstring). The tests play the same
battles with both and compare every array of the state after every step; they
must agree bit for bit. ``start`` is the engine's own.
"""

from __future__ import annotations

import numpy as np

from critique.battle import ai
from critique.battle.state import (
    BLOCKED_WAIT,
    DECISION_CYCLES,
    HIT_CYCLE,
    IDLE,
    KILL_BONUS,
    MOVE,
    MOVE_CYCLES,
    NEVER,
    OFFSETS,
    RESCAN_CYCLES,
    SIDE,
    STREAM,
    SWING,
    SWING_CYCLES,
    UNITS,
    WAIT,
    BattleState,
    StepOutcome,
)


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
    s = state
    actions = np.asarray(actions)
    if actions.shape != (s.batch, SIDE) or not np.issubdtype(actions.dtype, np.integer):
        raise ValueError(f"actions must be ({s.batch}, {SIDE}) integers; got {actions.shape} "
                         f"{actions.dtype}")
    a = np.clip(actions, 0, UNITS - 1)
    valid = (actions == a) & np.take_along_axis(legal_targets(s), a[..., None], 2)[..., 0]
    s.target[:, :SIDE] = np.where(valid, a, s.target[:, :SIDE])
    wake = valid & (s.mode[:, :SIDE] == IDLE)
    s.ready[:, :SIDE] = np.where(wake, s.cycle[:, None], s.ready[:, :SIDE])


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
    s = state
    running = ~s.done
    order(s, actions)
    hp0, alive0 = s.hp.copy(), s.alive.copy()
    advance(s, DECISION_CYCLES)
    lost = hp0 - s.hp
    killed = alive0 & ~s.alive
    reward = (lost[:, SIDE:].sum(1) - lost[:, :SIDE].sum(1)
              + kill_bonus * (killed[:, SIDE:].sum(1) - killed[:, :SIDE].sum(1)))
    terminated = running & s.done
    truncated = running & ~s.done & (s.cycle >= s.cycle_limit)
    if truncated.any():
        s.done |= truncated
        s.ready[truncated] = NEVER
        s.hit_at[truncated] = NEVER
    return StepOutcome(reward.astype(np.float64), terminated, truncated)


def advance(state: BattleState, cycles: int) -> None:
    """Run ``cycles`` game cycles without new orders, in place (ended battles stay put).

    Each pass handles, in every battle at once, that battle's own next event cycle
    (a unit ready or a hit due); battles are independent, so they need not be in
    the same cycle, and nothing changes in a battle between its event cycles.
    """
    s = state
    for name in ("hp", "alive", "target", "mode", "ready", "hit_at", "swing_target", "pos",
                 "grid"):
        setattr(s, name, np.ascontiguousarray(getattr(s, name)))  # the flat views below
    v = _Flat(s)
    end = s.cycle + np.where(s.done, 0, cycles)
    while True:
        now = np.minimum(s.ready, s.hit_at).min(1)  # (B,) next event cycle of each battle
        now = np.where(now < end, now, -1)  # -1: no more events in this call
        if (now < 0).all():
            break
        due = np.flatnonzero(s.hit_at == now[:, None])
        if len(due):
            _land_hits(s, v, due, now)
        acting = np.flatnonzero(s.ready == now[:, None])
        if len(acting):
            _act(s, v, acting, now)
    s.cycle[:] = end


class _Flat:
    """Flat views of the per-unit arrays, indexed by ``i = battle * 10 + slot``."""

    def __init__(self, s: BattleState) -> None:
        self.hp, self.alive, self.target = s.hp.reshape(-1), s.alive.reshape(-1), \
            s.target.reshape(-1)
        self.mode, self.ready, self.hit_at = s.mode.reshape(-1), s.ready.reshape(-1), \
            s.hit_at.reshape(-1)
        self.swing_target, self.pos = s.swing_target.reshape(-1), s.pos.reshape(-1, 2)
        self.grid = s.grid.reshape(-1)
        self.tiles = s.grid.shape[1]
        self.row = s.width + 2
        self.step = OFFSETS[:, 1] * self.row + OFFSETS[:, 0]  # flat offsets of the 8 neighbours

    def cell(self, b: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Flat index into ``grid`` of tiles ``p`` ``(n, 2)`` of battles ``b``."""
        return b * self.tiles + (p[:, 1] + 1) * self.row + p[:, 0] + 1


def _land_hits(s: BattleState, v: _Flat, i: np.ndarray, now: np.ndarray) -> None:
    b = i // UNITS
    ik = b * UNITS + v.swing_target[i]
    v.hit_at[i] = NEVER
    ok = v.alive[ik]
    i, b, ik = i[ok], b[ok], ik[ok]
    if not len(i):
        return
    rank = np.arange(len(i)) - np.searchsorted(b, b)  # i is sorted: rank of the hit in its battle
    dmg = s.damage[b, (s.hits[b] + rank) % STREAM].astype(np.int64)
    s.hits += np.bincount(b, minlength=s.batch)
    np.subtract.at(v.hp, ik, dmg)
    hp = v.hp[ik]
    # Retaliation: an idle victim of the other side takes its lowest-slot attacker.
    idle = (v.mode[ik] == IDLE) & (hp > 0)
    if idle.any():
        ri, rb, rk = i[idle], b[idle], ik[idle]
        kt = v.target[rk]
        rv = (((ri - rb * UNITS < SIDE) != (rk - rb * UNITS < SIDE))
              & ((kt < 0) | ~v.alive[rb * UNITS + np.maximum(kt, 0)]))
        if rv.any():
            victims, first = np.unique(rk[rv], return_index=True)
            v.target[victims] = ri[rv][first] % UNITS
            v.ready[victims] = now[victims // UNITS]
    dead = hp <= 0  # the victims were alive before this cycle's hits
    if not dead.any():
        return
    d = np.unique(ik[dead])
    db = d // UNITS
    v.hp[d] = 0
    v.alive[d] = False
    v.grid[v.cell(db, v.pos[d])] = 0
    v.ready[d] = NEVER
    v.hit_at[d] = NEVER
    v.mode[d] = IDLE
    v.target[d] = -1
    db = np.unique(db)
    over = db[~s.alive[db, :SIDE].any(1) | ~s.alive[db, SIDE:].any(1)]
    if len(over):
        s.done[over] = True
        s.ready[over] = NEVER
        s.hit_at[over] = NEVER


def _act(s: BattleState, v: _Flat, i: np.ndarray, now: np.ndarray) -> None:
    b = i // UNITS
    k = v.target[i]
    lost = (k < 0) | ~v.alive[b * UNITS + np.maximum(k, 0)]
    if lost.any():
        bl, ul = b[lost], i[lost] - b[lost] * UNITS
        k[lost] = ai.nearest_opponent(s.pos, s.hp, s.alive, bl, ul,
                                      np.where(ul < SIDE, ai.REACT_FRIEND, ai.REACT_ENEMY))
        v.target[i[lost]] = k[lost]
    t = now[b]
    idle = k < 0
    if idle.any():
        v.mode[i[idle]] = IDLE
        v.ready[i[idle]] = t[idle] + RESCAN_CYCLES
        keep = ~idle
        i, b, k, t = i[keep], b[keep], k[keep], t[keep]
    p, q = v.pos[i], v.pos[b * UNITS + k]
    delta = q - p
    near = (delta * delta).sum(1) < 4
    if near.any():
        si, tn = i[near], t[near]
        v.mode[si] = SWING
        v.hit_at[si] = tn + HIT_CYCLE
        v.swing_target[si] = k[near]
        v.ready[si] = tn + SWING_CYCLES
    far = ~near
    if far.any():
        _move(v, i[far], b[far], p[far], delta[far], t[far])


def _move(v: _Flat, i: np.ndarray, b: np.ndarray, p: np.ndarray, delta: np.ndarray,
          t: np.ndarray) -> None:
    """Step units ``i`` at tiles ``p`` toward targets at ``p + delta`` (module docstring)."""
    n = np.arange(len(i))
    here = v.cell(b, p)
    dx, dy = delta[:, 0:1], delta[:, 1:2]
    # goal: the free tile next to the target nearest to the unit (else the target's tile)
    there = here + delta[:, 1] * v.row + delta[:, 0]  # the target's cell
    free = v.grid[there[:, None] + v.step] == 0
    gx, gy = dx + OFFSETS[:, 0], dy + OFFSETS[:, 1]  # (n, 8) goal candidates relative to p
    gd = np.where(free, gx * gx + gy * gy, NEVER)
    g = gd.argmin(1)
    has = free[n, g]
    gx, gy = np.where(has, gx[n, g], dx[:, 0]), np.where(has, gy[n, g], dy[:, 0])
    # step: the free neighbour that most reduces the squared distance to the goal
    free = v.grid[here[:, None] + v.step] == 0
    ex, ey = gx[:, None] - OFFSETS[:, 0], gy[:, None] - OFFSETS[:, 1]
    nd = np.where(free, ex * ex + ey * ey, NEVER)
    best = nd.argmin(1)
    go = nd[n, best] < (gx * gx + gy * gy)
    dest = here + v.step[best]
    _, first = np.unique(np.where(go, dest, -1 - n), return_index=True)  # lowest slot wins
    win = np.zeros(len(i), dtype=bool)
    win[first] = go[first]
    wi = i[win]
    v.grid[here[win]] = 0
    v.grid[dest[win]] = (wi % UNITS + 1).astype(np.int8)
    v.pos[wi] += OFFSETS[best[win]]
    v.mode[wi] = MOVE
    v.ready[wi] = t[win] + MOVE_CYCLES
    lose = i[~win]
    v.mode[lose] = WAIT
    v.ready[lose] = t[~win] + BLOCKED_WAIT
