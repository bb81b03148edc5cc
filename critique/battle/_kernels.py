"""The compiled (numba) loops of the battle engine: one battle at a time, event by event.

The rules are those of :mod:`critique.battle.engine` (its docstring). Each battle
runs alone from its next event cycle (a unit ready or a hit due) to the next, so
the batch is a plain loop over battles; :func:`step_all` runs it serially,
:func:`step_all_parallel` in chunks over numba's threads (``numba.prange``).
Battles share nothing, so every battle's result is the same whichever loop runs
it, in whatever order. Within a cycle the simultaneous events of the rules are
resolved as the rules say: all hits land before any death (damage drawn in slot
order), retaliation reads the state before any of this cycle's retargeting, and
every acting unit decides on the occupancy and positions at the start of the act
phase before any unit moves.

``counts`` ``(B, 3)`` int64 accumulates, per battle, the event cycles handled,
the hits landed and the unit actions taken (for the benchmark's account of the
work a step needs).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from critique.battle.ai import REACT_ENEMY, REACT_FRIEND
from critique.battle.features import _fill as _lazy_fill
from critique.battle.state import (
    BLOCKED_WAIT,
    HIT_CYCLE,
    IDLE,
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
)
from critique.jit import stamp_cache
from critique.softmax import _row_dots as _lazy_row_dots

_OX = np.ascontiguousarray(OFFSETS[:, 0])
_OY = np.ascontiguousarray(OFFSETS[:, 1])
_NONE = np.iinfo(np.int64).max
# rows of a battle's scratch array ``work`` (_WORK, 10): the units of each phase and their
# plans, the HP and life of every unit before a step
_ATTACKER = _ACTING = 0
_VICTIM = _MOVER = 1
_DEST, _STEP, _GO, _HP0, _ALIVE0 = 2, 3, 4, 5, 6
_WORK = 7
_CHUNK = 64  # battles per task of the parallel loop


@numba.njit(cache=True, nogil=True, inline="always")
def _order(lo, hi, alive, target, mode, ready, cycle, done, actions):  # pragma: no cover
    """Legal orders replace the targets of the friends of battles ``lo..hi-1``; idle ones wake."""
    for b in range(lo, hi):
        if done[b]:
            continue
        for u in range(SIDE):
            a = actions[b, u]
            if 0 <= a < UNITS and a != u and alive[b, u] and alive[b, a]:
                target[b, u] = a
                if mode[b, u] == IDLE:
                    ready[b, u] = cycle[b]


@numba.njit(cache=True, nogil=True)
def order_all(alive, target, mode, ready, cycle, done, actions):  # pragma: no cover - compiled
    """:func:`critique.battle.engine.order` of every battle."""
    _order(0, alive.shape[0], alive, target, mode, ready, cycle, done, actions)


@numba.njit(cache=True, nogil=True)
def _steps(lo, hi, pos, hp, alive, target, mode, ready, hit_at, swing_target, cycle, done, grid,
           damage, hits, row, actions, cycles, cycle_limit, kill_bonus, reward, terminated,
           truncated, counts):  # pragma: no cover - compiled
    """Battles ``lo..hi-1``: orders, ``cycles`` cycles, outcome (``critique.battle.engine``).

    One function for a whole range of battles on purpose: a call between compiled
    functions costs the reference counts of every array it passes, more than the
    work of one battle's step.
    """
    _order(lo, hi, alive, target, mode, ready, cycle, done, actions)
    work = np.empty((_WORK, UNITS), dtype=np.int64)
    for b in range(lo, hi):
        running = not done[b]
        for u in range(UNITS):
            work[_HP0, u], work[_ALIVE0, u] = hp[b, u], 1 if alive[b, u] else 0
        end = cycle[b] + (cycles if running else 0)
        while True:
            now = next_hit = NEVER  # the next event cycle: a unit ready or a hit due
            for u in range(UNITS):
                now = min(now, ready[b, u])
                next_hit = min(next_hit, hit_at[b, u])
            now = min(now, next_hit)
            if now >= end:
                break
            counts[b, 0] += 1
            # (1) every hit due lands, the damage drawn in slot order (no scan if none is due)
            n = 0
            for u in range(UNITS if next_hit == now else 0):
                if hit_at[b, u] == now:
                    hit_at[b, u] = NEVER
                    k = swing_target[b, u]
                    if alive[b, k]:
                        work[_ATTACKER, n], work[_VICTIM, n] = u, k
                        n += 1
            if n:
                for j in range(n):
                    hp[b, work[_VICTIM, j]] -= np.int64(damage[b, (hits[b] + j) % STREAM])
                hits[b] += n
                counts[b, 1] += n
                for j in range(n):  # an idle victim of the other side takes its lowest attacker
                    u, k = work[_ATTACKER, j], work[_VICTIM, j]
                    if mode[b, k] == IDLE and hp[b, k] > 0 and (u < SIDE) != (k < SIDE):
                        kt = target[b, k]
                        if kt < 0 or not alive[b, kt]:
                            target[b, k] = u
                            ready[b, k] = now
                died = False
                for j in range(n):  # deaths after all hits
                    k = work[_VICTIM, j]
                    if alive[b, k] and hp[b, k] <= 0:
                        died = True
                        hp[b, k] = 0
                        alive[b, k] = False
                        grid[b, (pos[b, k, 1] + 1) * row + pos[b, k, 0] + 1] = 0
                        ready[b, k] = NEVER
                        hit_at[b, k] = NEVER
                        mode[b, k] = IDLE
                        target[b, k] = -1
                if died:
                    friends = enemies = False
                    for k in range(UNITS):
                        if alive[b, k]:
                            if k < SIDE:
                                friends = True
                            else:
                                enemies = True
                    if not (friends and enemies):
                        done[b] = True
                        for k in range(UNITS):
                            ready[b, k] = NEVER
                            hit_at[b, k] = NEVER
                        break
            # (2) every ready unit acts, on the positions and occupancy of this moment
            n = 0
            for u in range(UNITS):
                if ready[b, u] == now:
                    work[_ACTING, n] = u
                    n += 1
            counts[b, 2] += n
            for j in range(n):  # targets first: the choice reads positions and HP only
                u = work[_ACTING, j]
                k = target[b, u]
                if k >= 0 and alive[b, k]:
                    continue
                # the nearest living opponent within reach, then lowest HP, then lowest slot
                # (critique.battle.ai.nearest_opponent)
                first = SIDE if u < SIDE else 0
                reach = REACT_FRIEND if u < SIDE else REACT_ENEMY
                k, best_key = -1, _NONE
                for o in range(first, first + SIDE):
                    if alive[b, o]:
                        dx = pos[b, o, 0] - pos[b, u, 0]
                        dy = pos[b, o, 1] - pos[b, u, 1]
                        dist = np.int64(math.sqrt(dx * dx + dy * dy))
                        key = (dist * 128 + hp[b, o]) * 16 + o
                        if dist <= reach and key < best_key:
                            k, best_key = o, key
                target[b, u] = k
            m = 0
            for j in range(n):
                u = work[_ACTING, j]
                k = target[b, u]
                if k < 0:
                    mode[b, u] = IDLE
                    ready[b, u] = now + RESCAN_CYCLES
                    continue
                px, py = pos[b, u, 0], pos[b, u, 1]
                dx, dy = pos[b, k, 0] - px, pos[b, k, 1] - py
                if dx * dx + dy * dy < 4:
                    mode[b, u] = SWING
                    hit_at[b, u] = now + HIT_CYCLE
                    swing_target[b, u] = k
                    ready[b, u] = now + SWING_CYCLES
                    continue
                here = (py + 1) * row + px + 1
                there = here + dy * row + dx
                gx, gy, gd = dx, dy, NEVER  # goal: the free tile next to the target nearest to u
                for o in range(8):
                    if grid[b, there + _OY[o] * row + _OX[o]] == 0:
                        cx, cy = dx + _OX[o], dy + _OY[o]
                        if cx * cx + cy * cy < gd:
                            gx, gy, gd = cx, cy, cx * cx + cy * cy
                best, bd = 0, NEVER  # step: the free neighbour nearest to the goal
                for o in range(8):
                    if grid[b, here + _OY[o] * row + _OX[o]] == 0:
                        ex, ey = gx - _OX[o], gy - _OY[o]
                        if ex * ex + ey * ey < bd:
                            best, bd = o, ex * ex + ey * ey
                work[_MOVER, m] = u
                work[_STEP, m] = best
                work[_DEST, m] = here + _OY[best] * row + _OX[best]
                work[_GO, m] = 1 if bd < gx * gx + gy * gy else 0
                m += 1
            for j in range(m):  # the lowest slot gets a contested tile
                u = work[_MOVER, j]
                win = work[_GO, j] != 0
                for i in range(j):
                    if win and work[_GO, i] != 0 and work[_DEST, i] == work[_DEST, j]:
                        win = False
                if win:
                    x, y = pos[b, u, 0], pos[b, u, 1]
                    grid[b, (y + 1) * row + x + 1] = 0
                    grid[b, work[_DEST, j]] = u + 1
                    pos[b, u, 0] = x + _OX[work[_STEP, j]]
                    pos[b, u, 1] = y + _OY[work[_STEP, j]]
                    mode[b, u] = MOVE
                    ready[b, u] = now + MOVE_CYCLES
                else:
                    mode[b, u] = WAIT
                    ready[b, u] = now + BLOCKED_WAIT
        cycle[b] = end
        lost = killed = 0
        for u in range(UNITS):
            sign = 1 if u >= SIDE else -1
            lost += sign * (work[_HP0, u] - hp[b, u])
            if work[_ALIVE0, u] != 0 and not alive[b, u]:
                killed += sign
        reward[b] = np.float64(lost) + kill_bonus * np.float64(killed)
        terminated[b] = running and done[b]
        truncated[b] = running and not done[b] and cycle[b] >= cycle_limit
        if truncated[b]:
            done[b] = True
            for u in range(UNITS):
                ready[b, u] = NEVER
                hit_at[b, u] = NEVER


@numba.njit(cache=True, nogil=True)
def step_all(pos, hp, alive, target, mode, ready, hit_at, swing_target, cycle, done, grid,
             damage, hits, row, actions, cycles, cycle_limit, kill_bonus, reward, terminated,
             truncated, counts):  # pragma: no cover - compiled
    """:func:`critique.battle.engine.step` of every battle, one after the other."""
    _steps(0, hp.shape[0], pos, hp, alive, target, mode, ready, hit_at, swing_target, cycle,
           done, grid, damage, hits, row, actions, cycles, cycle_limit, kill_bonus, reward,
           terminated, truncated, counts)


@numba.njit(cache=True, nogil=True, parallel=True)
def step_all_parallel(pos, hp, alive, target, mode, ready, hit_at, swing_target, cycle, done,
                      grid, damage, hits, row, actions, cycles, cycle_limit, kill_bonus, reward,
                      terminated, truncated, counts):  # pragma: no cover - compiled
    """:func:`step_all` with chunks of 64 battles spread over numba's threads."""
    B = hp.shape[0]
    for c in numba.prange((B + _CHUNK - 1) // _CHUNK):
        _steps(c * _CHUNK, min(B, (c + 1) * _CHUNK), pos, hp, alive, target, mode, ready,
               hit_at, swing_target, cycle, done, grid, damage, hits, row, actions, cycles,
               cycle_limit, kill_bonus, reward, terminated, truncated, counts)


# The log-linear policy's logits, computed with the features battle chunk by battle chunk
# (critique.battle.policies). It calls the features' and the dot products' own compiled
# loops, so its numbers are theirs.
_fill = _lazy_fill.compiled()
_row_dots = _lazy_row_dots.compiled()


@numba.njit(cache=True, nogil=True)
def log_linear_logits(pos, hp, alive, target, mode, done, diag, theta, X, mask, shifted,
                      legal, rows, counts):  # pragma: no cover - compiled
    """The decisions of every battle and their logits minus each row's maximum.

    For each chunk of ``len(X)`` battles, the features go to the scratch ``X``
    ``(C, 5, 10, 27)`` and ``mask`` ``(C, 5, 10)`` (``critique.battle.features``) and
    the logits ``f . theta`` (``-inf`` where illegal) are ``critique.softmax.row_dots``
    of them. Each row with a legal action, in (battle, slot) order, gets ``shifted[n]``
    = logits - their maximum (the first step of ``critique.softmax.log_softmax``),
    ``legal[n]`` its mask and ``rows[n]`` its flat index ``battle * 5 + slot``;
    ``counts[b]`` is battle ``b``'s number of decisions.

    Returns:
        ``(n, finite)``: the number of decisions, and whether every legal logit is finite.
    """
    B, C = hp.shape[0], X.shape[0]
    S, A = mask.shape[1], mask.shape[2]
    X_rows = X.reshape(C * S * A, X.shape[3])
    mask_rows = mask.reshape(C * S * A)
    n = 0
    finite = True
    for lo in range(0, B, C):
        hi = min(lo + C, B)
        for b in range(lo, hi):
            counts[b] = 0
        running = False
        for b in range(lo, hi):
            running = running or not done[b]
        if not running:
            continue
        _fill(pos[lo:hi], hp[lo:hi], alive[lo:hi], target[lo:hi], mode[lo:hi], done[lo:hi],
              diag, X, mask)
        z = _row_dots(X_rows, theta, mask_rows)
        for c in range(hi - lo):
            for u in range(S):
                first = (c * S + u) * A
                any_legal = False
                top = -np.inf
                for k in range(A):
                    if mask[c, u, k]:
                        any_legal = True
                        finite = finite and math.isfinite(z[first + k])
                    top = max(top, z[first + k])
                if not any_legal:
                    continue
                for k in range(A):
                    shifted[n, k] = z[first + k] - top
                    legal[n, k] = mask[c, u, k]
                rows[n] = (lo + c) * S + u
                counts[lo + c] += 1
                n += 1
    return n, finite


# numba's cache checks only this file; the stamp adds the files these loops depend on
# (critique.battle.state's constants, the features' and dot products' loops)
for _kernel in (_order, order_all, _steps, step_all, step_all_parallel, log_linear_logits):
    stamp_cache(_kernel)
