"""The 27 features ``f(s, a)`` of the log-linear policy, for every friendly unit and target.

For friendly unit ``u`` (slot 0-4) and target ``k`` (slot 0-9), with ``dist`` the
tile distance ``isqrt(dx^2 + dy^2)``, "friends" and "enemies" the *living* units of
each side, and ``D = isqrt((width-1)^2 + (height-1)^2)`` the map diagonal.
Features 0-11 describe the target alone, 12-26 the pair (u, k):

== ========================== ==================================================== =======
#  name                       definition                                           range
== ========================== ==================================================== =======
0  target_is_enemy            k is an enemy                                        {0, 1}
1  target_is_friend           k is a friend (friendly fire)                        {0, 1}
2  target_hp                  hp(k) / 60                                           [0, 1]
3  hits_to_kill               ceil(hp(k) / 5.5) / 11 (mean-damage hits needed)     [0, 1]
4  may_die_next_hit           hp(k) <= 7 (the largest hit kills it)                {0, 1}
5  target_swinging            k is in the middle of a swing                        {0, 1}
6  target_idle                k is idle without a living target                    {0, 1}
7  weakest_enemy              k is an enemy with the lowest HP of all enemies      {0, 1}
8  enemies_attacking_target   enemies whose target is k, / 5                       [0, 1]
9  enemies_near_target        enemies other than k with dist to k <= 2, / 5        [0, 1]
10 team_focus                 k is the target of the most friends (at least one)   {0, 1}
11 target_engaged_with_friend k is an enemy whose target is a friend               {0, 1}
12 own_hp_vs_enemy            hp(u) / 60 if k is an enemy, else 0                  [0, 1]
13 distance                   dist(u, k) / D                                       [0, 1]
14 in_range                   dist(u, k) <= 1 (k is on one of u's 8 neighbours)    {0, 1}
15 dist_2_4                   2 <= dist(u, k) <= 4                                 {0, 1}
16 dist_5_8                   5 <= dist(u, k) <= 8                                 {0, 1}
17 dist_over_8                dist(u, k) > 8                                       {0, 1}
18 is_current_target          k is u's current target                              {0, 1}
19 target_attacks_me          u is k's current target                              {0, 1}
20 nearest_enemy              k is an enemy at the smallest distance from u        {0, 1}
21 friends_attacking_target   friends other than u whose target is k, / 4          [0, 1]
22 friends_near_target        friends other than u and k with dist to k <= 2, / 4  [0, 1]
23 i_am_nearest_friend        no other friend (not k) is closer to k than u        {0, 1}
24 target_weaker_than_me      hp(k) < hp(u)                                        {0, 1}
25 weakest_enemy_within_4     k is the lowest-HP enemy among those within 4 of u   {0, 1}
26 weak_target_in_range       in_range x (1 - hp(k) / 60)                          [0, 1]
== ========================== ==================================================== =======

"The number of friendly units attacking the targeted unit" and "the health of the
target unit", the paper's two examples, are rows 21 and 2. Features that do not
depend on the target (u's own HP, say) would cancel in the softmax, so u's own
state enters only through interactions (rows 12, 23, 24). The action mask is
``(B, 5, 10)``: u and k alive, k != u, battle not over. A dead friendly unit has
no decision (its mask row is all False). Features of masked entries are 0.

The features are computed battle by battle in one compiled loop (numba), not with
whole-array numpy, whose hundred small array operations per call cost more than
the arithmetic at every batch size; ``tests/battle/features_reference.py``
keeps the numpy formulation and the tests check that both agree bit for bit. The
loop is compiled (or loaded from numba's cache) on the first call, not on import
(``critique.jit``).
"""

from __future__ import annotations

import math

import numpy as np

from critique.battle.state import IDLE, MAX_HP, SIDE, SWING, UNITS, BattleState
from critique.jit import lazy_njit

__all__ = ["FEATURE_NAMES", "N_FEATURES", "features"]

FEATURE_NAMES: tuple[str, ...] = (
    "target_is_enemy", "target_is_friend", "target_hp", "hits_to_kill", "may_die_next_hit",
    "target_swinging", "target_idle", "weakest_enemy", "enemies_attacking_target",
    "enemies_near_target", "team_focus", "target_engaged_with_friend",
    "own_hp_vs_enemy", "distance", "in_range", "dist_2_4", "dist_5_8", "dist_over_8",
    "is_current_target", "target_attacks_me", "nearest_enemy", "friends_attacking_target",
    "friends_near_target", "i_am_nearest_friend", "target_weaker_than_me",
    "weakest_enemy_within_4", "weak_target_in_range",
)
N_FEATURES = len(FEATURE_NAMES)
_BIG = 30_000  # above any distance or HP
# isqrt(n) of the squared distances of maps up to 46 x 46 (int(sqrt(n)) beyond, the same
# integer below 2**52); a table lookup costs less than a square root and two conversions
_ISQRT = np.array([math.isqrt(n) for n in range(4096)], dtype=np.int64)


def features(state: BattleState, out: np.ndarray | None = None,
             ) -> tuple[np.ndarray, np.ndarray]:
    """Features and action mask of every friendly unit's decision.

    Args:
        state: a batch of ``B`` battles.
        out: optional C-contiguous ``(B, 5, 10, 27)`` float64 array to fill and
            return (reusing one buffer saves the first-touch cost of 11 kB per battle).

    Returns:
        ``X`` ``(B, 5, 10, 27)`` float64 (columns in ``FEATURE_NAMES`` order) and
        ``mask`` ``(B, 5, 10)`` bool legal targets.
    """
    B = state.batch
    if out is None:
        out = np.empty((B, SIDE, UNITS, N_FEATURES))
    elif (out.shape != (B, SIDE, UNITS, N_FEATURES) or out.dtype != np.float64
          or not out.flags.c_contiguous):
        raise ValueError(f"out must be a C-contiguous ({B}, 5, 10, 27) float64 array; got "
                         f"{out.shape} {out.dtype}")
    mask = np.empty((B, SIDE, UNITS), dtype=bool)
    diag = max(math.isqrt((state.width - 1) ** 2 + (state.height - 1) ** 2), 1)
    _fill(state.pos, state.hp, state.alive, state.target, state.mode, state.done,
          float(diag), out, mask)
    return out, mask


@lazy_njit(cache=True, nogil=True)
def _fill(pos, hp, alive, target, mode, done, diag, out, mask):  # pragma: no cover - compiled
    B = hp.shape[0]
    # rows b * 50 + u * 10 + k; out may hold more battles than the B filled (a scratch chunk)
    X = out.reshape((out.shape[0] * SIDE * UNITS, N_FEATURES))
    M = mask.reshape(mask.shape[0] * SIDE * UNITS)
    x = np.empty(UNITS, dtype=np.int64)  # this battle's units, copied once
    y = np.empty(UNITS, dtype=np.int64)
    h = np.empty(UNITS, dtype=np.int64)
    tg = np.empty(UNITS, dtype=np.int64)
    al = np.empty(UNITS, dtype=np.bool_)
    live_t = np.empty(UNITS, dtype=np.bool_)  # alive with a living target
    dist = np.empty((UNITS, UNITS), dtype=np.int64)  # of pairs with a friend
    f_att = np.empty(UNITS, dtype=np.int64)  # friends whose live target is k
    e_att = np.empty(UNITS, dtype=np.int64)  # enemies whose live target is k
    f_near = np.empty(UNITS, dtype=np.int64)  # living friends i != k within 2 of living k
    e_near = np.empty(UNITS, dtype=np.int64)  # living enemies i != k within 2 of living k
    nearest_f = np.empty(UNITS, dtype=np.int64)  # of a living friend i != k to living k
    Z = np.empty((UNITS, 12))  # features 0-11 of each living target
    de = np.empty(SIDE, dtype=np.int64)
    for b in range(B):
        row0 = b * (SIDE * UNITS)
        if done[b]:  # an ended battle: no legal target, every feature 0
            for r in range(row0, row0 + SIDE * UNITS):
                M[r] = False
                for f in range(N_FEATURES):
                    X[r, f] = 0.0
            continue
        for i in range(UNITS):
            x[i] = pos[b, i, 0]
            y[i] = pos[b, i, 1]
            h[i] = hp[b, i]
            tg[i] = target[b, i]
            al[i] = alive[b, i]
            f_att[i] = 0
            e_att[i] = 0
            f_near[i] = 0
            e_near[i] = 0
            nearest_f[i] = _BIG
        for i in range(UNITS):  # who attacks whom
            t = tg[i]
            live_t[i] = t >= 0 and al[i] and al[t]
            if live_t[i]:
                if i < SIDE:
                    f_att[t] += 1
                else:
                    e_att[t] += 1
        for i in range(SIDE):  # each pair with a friend once: distance, neighbours, nearest
            ai = al[i]
            for k in range(i + 1, UNITS):
                dx = x[i] - x[k]
                dy = y[i] - y[k]
                n2 = dx * dx + dy * dy
                d = _ISQRT[n2] if n2 < _ISQRT.size else int(math.sqrt(n2))
                dist[i, k] = d
                dist[k, i] = d
                if ai and al[k]:
                    if d <= 2:
                        f_near[k] += 1
                        if k < SIDE:
                            f_near[i] += 1
                        else:
                            e_near[i] += 1
                    if d < nearest_f[k]:
                        nearest_f[k] = d
                    if k < SIDE and d < nearest_f[i]:
                        nearest_f[i] = d
        for i in range(SIDE, UNITS):  # pairs of enemies: only neighbours count, no distance
            for k in range(i + 1, UNITS):
                dx = x[i] - x[k]
                dy = y[i] - y[k]
                if al[i] and al[k] and dx * dx + dy * dy <= 8:  # isqrt(n) <= 2 iff n <= 8
                    e_near[k] += 1
                    e_near[i] += 1
        weakest_hp = _BIG
        max_f_att = 0
        for k in range(UNITS):
            if k >= SIDE and al[k] and h[k] < weakest_hp:
                weakest_hp = h[k]
            if f_att[k] > max_f_att:
                max_f_att = f_att[k]
        for k in range(UNITS):  # features 0-11: the target alone
            if not al[k]:
                continue
            enemy = k >= SIDE
            hk = h[k]
            Z[k, 0] = 1.0 if enemy else 0.0
            Z[k, 1] = 0.0 if enemy else 1.0
            Z[k, 2] = hk / MAX_HP
            Z[k, 3] = math.ceil(hk / 5.5) / 11
            Z[k, 4] = 1.0 if hk <= 7 else 0.0
            Z[k, 5] = 1.0 if mode[b, k] == SWING else 0.0
            Z[k, 6] = 1.0 if mode[b, k] == IDLE and not live_t[k] else 0.0
            Z[k, 7] = 1.0 if enemy and hk == weakest_hp else 0.0
            Z[k, 8] = e_att[k] / 5
            Z[k, 9] = e_near[k] / 5
            Z[k, 10] = 1.0 if f_att[k] == max_f_att and f_att[k] > 0 else 0.0
            Z[k, 11] = 1.0 if enemy and live_t[k] and tg[k] < SIDE else 0.0
        for u in range(SIDE):  # features 12-26: the pair (u, k)
            r = row0 + u * UNITS
            if not al[u]:
                for k in range(UNITS):
                    M[r + k] = False
                    for f in range(N_FEATURES):
                        X[r + k, f] = 0.0
                continue
            own = h[u] / MAX_HP
            nearest_e = _BIG
            weakest4 = _BIG
            for e in range(SIDE):
                de[e] = dist[u, SIDE + e] if al[SIDE + e] else _BIG
                if de[e] < nearest_e:
                    nearest_e = de[e]
                if de[e] <= 4 and h[SIDE + e] < weakest4:
                    weakest4 = h[SIDE + e]
            mine_t = tg[u] if live_t[u] else -1
            for k in range(UNITS):
                row = r + k
                if not al[k] or k == u:
                    M[row] = False
                    for f in range(N_FEATURES):
                        X[row, f] = 0.0
                    continue
                M[row] = True
                for f in range(12):
                    X[row, f] = Z[k, f]
                enemy = k >= SIDE
                d = dist[u, k]
                mine = mine_t == k
                X[row, 12] = own if enemy else 0.0
                X[row, 13] = min(d / diag, 1.0)
                inr = 1.0 if d <= 1 else 0.0
                X[row, 14] = inr
                X[row, 15] = 1.0 if 2 <= d <= 4 else 0.0
                X[row, 16] = 1.0 if 5 <= d <= 8 else 0.0
                X[row, 17] = 1.0 if d > 8 else 0.0
                X[row, 18] = 1.0 if mine else 0.0
                X[row, 19] = 1.0 if live_t[k] and tg[k] == u else 0.0
                X[row, 20] = 1.0 if enemy and de[k - SIDE] == nearest_e else 0.0
                X[row, 21] = (f_att[k] - (1 if mine else 0)) / 4
                X[row, 22] = (f_near[k] - (1 if d <= 2 else 0)) / 4
                X[row, 23] = 1.0 if d <= nearest_f[k] else 0.0
                X[row, 24] = 1.0 if h[k] < h[u] else 0.0
                X[row, 25] = (1.0 if enemy and de[k - SIDE] <= 4 and h[k] == weakest4 else 0.0)
                X[row, 26] = inr * (1 - Z[k, 2])  # Z[k, 2] = hp(k) / 60
