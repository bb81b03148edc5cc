"""The 27 features ``f(s, a)`` of the log-linear policy, for every friendly unit and target.

For friendly unit ``u`` (slot 0-4) and target ``k`` (slot 0-9), with ``dist`` the
tile distance ``isqrt(dx^2 + dy^2)``, "friends" and "enemies" the *living* units of
each side, and ``D = isqrt((width-1)^2 + (height-1)^2)`` the map diagonal:

== ========================== ==================================================== =======
#  name                       definition                                           range
== ========================== ==================================================== =======
0  target_is_enemy            k is an enemy                                        {0, 1}
1  target_is_friend           k is a friend (friendly fire)                        {0, 1}
2  target_hp                  hp(k) / 60                                           [0, 1]
3  own_hp_vs_enemy            hp(u) / 60 if k is an enemy, else 0                  [0, 1]
4  distance                   dist(u, k) / D                                       [0, 1]
5  in_range                   dist(u, k) <= 1 (k is on one of u's 8 neighbours)    {0, 1}
6  dist_2_4                   2 <= dist(u, k) <= 4                                 {0, 1}
7  dist_5_8                   5 <= dist(u, k) <= 8                                 {0, 1}
8  dist_over_8                dist(u, k) > 8                                       {0, 1}
9  is_current_target          k is u's current target                              {0, 1}
10 target_attacks_me          u is k's current target                              {0, 1}
11 target_swinging            k is in the middle of a swing                        {0, 1}
12 target_idle                k has no living target and is idle                   {0, 1}
13 weakest_enemy              k is an enemy with the lowest HP of all enemies      {0, 1}
14 nearest_enemy              k is an enemy at the smallest distance from u        {0, 1}
15 hits_to_kill               ceil(hp(k) / 5.5) / 11 (mean-damage hits needed)     [0, 1]
16 may_die_next_hit           hp(k) <= 7 (the largest hit kills it)                {0, 1}
17 friends_attacking_target   friends other than u whose target is k, / 4          [0, 1]
18 enemies_attacking_target   enemies whose target is k, / 5                       [0, 1]
19 friends_near_target        friends other than u and k with dist to k <= 2, / 4  [0, 1]
20 enemies_near_target        enemies other than k with dist to k <= 2, / 5        [0, 1]
21 team_focus                 k is the target of the most friends (at least one)   {0, 1}
22 i_am_nearest_friend        no other friend (not k) is closer to k than u        {0, 1}
23 target_weaker_than_me      hp(k) < hp(u)                                        {0, 1}
24 weakest_enemy_within_4     k is the lowest-HP enemy among those within 4 of u   {0, 1}
25 target_engaged_with_friend k is an enemy whose target is a friend               {0, 1}
26 weak_target_in_range       in_range x (1 - hp(k) / 60)                          [0, 1]
== ========================== ==================================================== =======

Features that do not depend on the target (u's own HP, say) would cancel in the
softmax, so u's own state enters only through interactions (rows 3, 22, 23).
The action mask is ``(B, 5, 10)``: u and k alive, k != u, battle not over. A dead
friendly unit has no decision (its mask row is all False). Features of masked
entries are 0.
"""

from __future__ import annotations

import numpy as np

from critique.battle import ai
from critique.battle.engine import IDLE, MAX_HP, SIDE, SWING, UNITS, BattleState, legal_targets

__all__ = ["FEATURE_NAMES", "N_FEATURES", "features"]

FEATURE_NAMES: tuple[str, ...] = (
    "target_is_enemy", "target_is_friend", "target_hp", "own_hp_vs_enemy", "distance",
    "in_range", "dist_2_4", "dist_5_8", "dist_over_8", "is_current_target",
    "target_attacks_me", "target_swinging", "target_idle", "weakest_enemy", "nearest_enemy",
    "hits_to_kill", "may_die_next_hit", "friends_attacking_target", "enemies_attacking_target",
    "friends_near_target", "enemies_near_target", "team_focus", "i_am_nearest_friend",
    "target_weaker_than_me", "weakest_enemy_within_4", "target_engaged_with_friend",
    "weak_target_in_range",
)
N_FEATURES = len(FEATURE_NAMES)
_BIG = 1 << 30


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
    alive, hp, pos = state.alive, state.hp, state.pos
    mask = legal_targets(state)
    x, y = pos[..., 0], pos[..., 1]
    dx, dy = x[:, :, None] - x[:, None, :], y[:, :, None] - y[:, None, :]
    dist = ai.isqrt(dx * dx + dy * dy)  # (B, 10, 10): dist[b, i, k] between slots i and k
    du = dist[:, :SIDE]  # (B, 5, 10) from friendly u to k
    is_enemy = np.zeros(UNITS, dtype=bool)
    is_enemy[SIDE:] = True
    hpk = hp[:, None, :]  # (B, 1, 10)
    hpu = hp[:, :SIDE, None]  # (B, 5, 1)
    hpf = hpk / MAX_HP
    tgt = state.target
    live_t = (tgt >= 0) & np.take_along_axis(alive, np.maximum(tgt, 0), 1) & alive  # (B, 10)
    aims = live_t[:, :, None] & (tgt[:, :, None] == np.arange(UNITS))  # (B, i, k): i targets k
    f_att = aims[:, :SIDE].sum(1)  # (B, 10) friends targeting k
    near2 = (dist <= 2) & alive[:, :, None] & alive[:, None, :]
    near2[:, np.arange(UNITS), np.arange(UNITS)] = False
    f_near = near2[:, :SIDE].sum(1)  # (B, 10) friends (not k) within 2 of k
    e_near = near2[:, SIDE:].sum(1)
    ehp = np.where(alive[:, SIDE:], hp[:, SIDE:], _BIG)
    weakest = np.zeros((B, UNITS), dtype=bool)
    weakest[:, SIDE:] = alive[:, SIDE:] & (ehp == ehp.min(1, keepdims=True))
    de = np.where(alive[:, None, SIDE:], du[:, :, SIDE:], _BIG)  # (B, 5, 5)
    nearest = np.zeros((B, SIDE, UNITS), dtype=bool)
    nearest[:, :, SIDE:] = de == de.min(2, keepdims=True)
    in4 = np.where(de <= 4, ehp[:, None, :], _BIG)
    weak4 = np.zeros((B, SIDE, UNITS), dtype=bool)
    weak4[:, :, SIDE:] = (de <= 4) & (in4 == in4.min(2, keepdims=True))
    dfk = np.where(alive[:, :SIDE, None], dist[:, :SIDE], _BIG)  # (B, 5 friends, 10)
    dfk[:, np.arange(SIDE), np.arange(SIDE)] = _BIG  # k itself does not count
    nearest_friend = du <= dfk.min(1)[:, None, :]
    mine = aims[:, :SIDE]  # (B, 5, 10): u targets k
    in_range = du <= 1
    diag = max(int(ai.isqrt(np.array((state.width - 1) ** 2 + (state.height - 1) ** 2))), 1)
    cols = (
        is_enemy, ~is_enemy, hpf, is_enemy * (hpu / MAX_HP), np.minimum(du / diag, 1.0),
        in_range, (du >= 2) & (du <= 4), (du >= 5) & (du <= 8), du > 8, mine,
        aims[:, :, :SIDE].transpose(0, 2, 1), (state.mode == SWING)[:, None, :],
        ((state.mode == IDLE) & ~live_t)[:, None, :], weakest[:, None, :], nearest,
        np.ceil(hpk / 5.5) / 11, hpk <= 7, (f_att[:, None, :] - mine) / 4,
        aims[:, SIDE:].sum(1)[:, None, :] / 5, (f_near[:, None, :] - near2[:, :SIDE]) / 4,
        e_near[:, None, :] / 5, ((f_att == f_att.max(1, keepdims=True)) & (f_att > 0))[:, None, :],
        nearest_friend, hpk < hpu, weak4, (is_enemy & live_t & (tgt < SIDE))[:, None, :],
        in_range * (1 - hpf),
    )
    planes = np.empty((B, N_FEATURES, SIDE, UNITS))  # feature-major within each battle
    for i, col in enumerate(cols):
        planes[:, i] = col
    planes *= mask[:, None]
    if out is None:
        out = np.empty((B, SIDE, UNITS, N_FEATURES))
    elif out.shape != (B, SIDE, UNITS, N_FEATURES) or out.dtype != np.float64:
        raise ValueError(f"out must be a ({B}, 5, 10, 27) float64 array; got {out.shape} "
                         f"{out.dtype}")
    out[...] = planes.transpose(0, 2, 3, 1)
    X = out
    return X, mask
