"""The numpy formulation of the 27 features (the package's before it was compiled).

Kept as an independent check of ``critique.battle.features``: the same definitions
written as whole-array operations. ``tests/battle/test_battle_features.py`` asserts
that both give identical arrays, bit for bit.
"""

from __future__ import annotations

import numpy as np

from critique.battle import ai
from critique.battle.engine import legal_targets
from critique.battle.state import IDLE, MAX_HP, SIDE, SWING, UNITS, BattleState

N_FEATURES = 27
N_TARGET = 12  # features 0-11 depend on the target only
_BIG = 30_000  # above any distance or HP, fits int16
_IS_ENEMY = np.arange(UNITS) >= SIDE
_SELF = np.arange(SIDE)


def reference_features(state: BattleState) -> tuple[np.ndarray, np.ndarray]:
    """``X (B, 5, 10, 27)`` and ``mask (B, 5, 10)``, as ``critique.battle.features``."""
    B = state.batch
    out = np.empty((B, SIDE, UNITS, N_FEATURES))
    alive, hp = state.alive, state.hp
    mask = legal_targets(state)
    small = np.int16 if max(state.width, state.height) <= 128 else np.int32  # no overflow
    x, y = state.pos[..., 0].astype(small), state.pos[..., 1].astype(small)
    dx, dy = x[:, :, None] - x[:, None, :], y[:, :, None] - y[:, None, :]
    dist = ai.isqrt(dx * dx + dy * dy)  # (B, 10, 10): dist[b, i, k] between slots i and k
    du = dist[:, :SIDE]  # (B, 5, 10) from friendly u to k
    tgt = state.target
    live_t = (tgt >= 0) & np.take_along_axis(alive, np.maximum(tgt, 0), 1) & alive  # (B, 10)
    aims = live_t[:, :, None] & (tgt[:, :, None] == np.arange(UNITS))  # (B, i, k): i targets k
    f_att = aims[:, :SIDE].sum(1)  # (B, 10) friends targeting k
    near2 = (dist <= 2) & alive[:, :, None] & alive[:, None, :]
    near2[:, np.arange(UNITS), np.arange(UNITS)] = False
    ehp = np.where(alive[:, SIDE:], hp[:, SIDE:], _BIG)
    hpf = hp / MAX_HP

    # Target block (B, 10, 12), broadcast over u.
    weakest = np.zeros((B, UNITS), dtype=bool)
    weakest[:, SIDE:] = alive[:, SIDE:] & (ehp == ehp.min(1, keepdims=True))
    target_cols = (
        np.broadcast_to(_IS_ENEMY, (B, UNITS)), np.broadcast_to(~_IS_ENEMY, (B, UNITS)), hpf,
        np.ceil(hp / 5.5) / 11, hp <= 7, state.mode == SWING, (state.mode == IDLE) & ~live_t,
        weakest, aims[:, SIDE:].sum(1) / 5, near2[:, SIDE:].sum(1) / 5,
        (f_att == f_att.max(1, keepdims=True)) & (f_att > 0), _IS_ENEMY & live_t & (tgt < SIDE),
    )
    Z = np.stack(target_cols, axis=-1, dtype=np.float64)
    Z *= (alive & ~state.done[:, None])[..., None]
    out[..., :N_TARGET] = Z[:, None]
    out[:, _SELF, _SELF, :N_TARGET] = 0.0
    no_decision = ~mask.any(-1) & ~state.done[:, None]  # dead units of running battles
    if no_decision.any():
        out[no_decision, :, :N_TARGET] = 0.0

    # Pair block (B, 15, 5, 10), filled plane by plane, then transposed into place.
    de = np.where(alive[:, None, SIDE:], du[:, :, SIDE:], _BIG)  # (B, 5, 5)
    nearest = np.zeros((B, SIDE, UNITS), dtype=bool)
    nearest[:, :, SIDE:] = de == de.min(2, keepdims=True)
    in4 = np.where(de <= 4, ehp[:, None, :], _BIG)
    weak4 = np.zeros((B, SIDE, UNITS), dtype=bool)
    weak4[:, :, SIDE:] = (de <= 4) & (in4 == in4.min(2, keepdims=True))
    dfk = np.where(alive[:, :SIDE, None], du, _BIG)  # (B, 5 friends, 10)
    dfk[:, _SELF, _SELF] = _BIG  # k itself does not count
    mine = aims[:, :SIDE]  # (B, 5, 10): u targets k
    diag = max(int(ai.isqrt(np.array((state.width - 1) ** 2 + (state.height - 1) ** 2))), 1)
    P = np.empty((B, N_FEATURES - N_TARGET, SIDE, UNITS))  # pair planes, filled in place
    np.multiply(_IS_ENEMY, hpf[:, :SIDE, None], out=P[:, 0])
    np.minimum(du / diag, 1.0, out=P[:, 1])
    np.less_equal(du, 1, out=P[:, 2])
    np.logical_and(du >= 2, du <= 4, out=P[:, 3])
    np.logical_and(du >= 5, du <= 8, out=P[:, 4])
    np.greater(du, 8, out=P[:, 5])
    P[:, 6] = mine
    P[:, 7] = aims[:, :, :SIDE].transpose(0, 2, 1)
    P[:, 8] = nearest
    np.subtract(f_att[:, None, :], mine, out=P[:, 9])
    P[:, 9] /= 4
    np.subtract(near2[:, :SIDE].sum(1)[:, None, :], near2[:, :SIDE], out=P[:, 10])
    P[:, 10] /= 4
    np.less_equal(du, dfk.min(1)[:, None, :], out=P[:, 11])
    np.less(hp[:, None, :], hp[:, :SIDE, None], out=P[:, 12])
    P[:, 13] = weak4
    np.multiply(P[:, 2], 1 - hpf[:, None, :], out=P[:, 14])
    P *= mask[:, None]
    out[..., N_TARGET:] = P.transpose(0, 2, 3, 1)
    return out, mask
