"""The built-in (Wargus/Stratagus-like) targeting rules, vectorised over units of many battles.

The rules, shared by the engine and the reference policies:

* **Target choice**: the nearest living unit of the other side by integer tile
  distance ``isqrt(dx^2 + dy^2)``, ties broken by lowest HP, then by lowest slot.
* **Reaction range**: an idle enemy (computer) unit acquires a target within
  distance 6; an idle friendly unit (also one whose ordered target died before the
  next decision) within distance 4. Idle units rescan every 15 cycles (the engine
  schedules the rescans) and retaliate at once when hit by the other side.
* **Persistence**: a unit keeps its target until the target dies.

``builtin_actions`` lets the same rules drive the friendly side as a policy (the
"default game behaviour" baseline): every friendly unit keeps its living enemy
target, otherwise takes the nearest enemy at any range (the player's initial
group order to attack, after which the units pick their own targets).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from critique.battle.state import SIDE

if TYPE_CHECKING:
    from critique.battle.state import BattleState

__all__ = ["REACT_ENEMY", "REACT_FRIEND", "builtin_actions", "isqrt", "nearest_opponent"]

REACT_ENEMY = 6  # reaction range of the computer's units
REACT_FRIEND = 4  # reaction range of the agent's units when they pick their own target
_NONE = np.iinfo(np.int64).max


def isqrt(d2: np.ndarray) -> np.ndarray:
    """Integer square root ``floor(sqrt(d2))`` of non-negative integers (exact below 2**52).

    The result has the integer dtype of ``d2``.
    """
    d2 = np.asarray(d2)
    return np.sqrt(d2).astype(d2.dtype)


def nearest_opponent(
    pos: np.ndarray,
    hp: np.ndarray,
    alive: np.ndarray,
    b: np.ndarray,
    u: np.ndarray,
    reach: np.ndarray | int | None,
) -> np.ndarray:
    """The target the built-in rules pick for units ``(b[i], u[i])``.

    Args:
        pos: ``(B, 10, 2)`` int tiles ``[x, y]``.
        hp: ``(B, 10)`` int hit points.
        alive: ``(B, 10)`` bool.
        b: ``(n,)`` battle index of each chooser.
        u: ``(n,)`` slot of each chooser (0-4 friend, 5-9 enemy).
        reach: ``(n,)`` or scalar maximum tile distance, or None for any distance.

    Returns:
        ``(n,)`` int64 slot of the chosen target, ``-1`` where no opponent qualifies.
    """
    units = alive.shape[1]
    first = np.where(u < SIDE, SIDE, 0)  # slot of the first opponent
    slots = first[:, None] + np.arange(SIDE)  # (n, 5)
    flat = b[:, None] * units + slots
    xy = pos.reshape(-1, 2)
    d = xy[flat] - xy[b * units + u][:, None, :]
    dist = isqrt((d * d).sum(-1))
    key = (dist * 128 + hp.reshape(-1)[flat]) * 16 + slots
    ok = alive.reshape(-1)[flat]
    if reach is not None:
        ok &= dist <= np.asarray(reach).reshape(-1, 1)
    key = np.where(ok, key, _NONE)
    best = key.argmin(axis=1)
    return np.where(ok.any(axis=1), slots[np.arange(len(b)), best], -1)


def builtin_actions(state: BattleState) -> np.ndarray:
    """The built-in behaviour as a friendly policy.

    Args:
        state: a batch of ``B`` battles.

    Returns:
        ``(B, 5)`` int64 target per friendly slot: the current target if it is a
        living enemy, else the nearest living enemy (ties by lowest HP, then slot);
        ``-1`` for dead units or when no enemy is left.
    """
    B = state.hp.shape[0]
    target = state.target[:, :SIDE]
    keep = (target >= SIDE) & np.take_along_axis(state.alive, np.maximum(target, 0), axis=1)
    b, u = np.nonzero(~keep & state.alive[:, :SIDE])
    actions = np.where(keep & state.alive[:, :SIDE], target, -1)
    if len(b):
        actions[b, u] = nearest_opponent(state.pos, state.hp, state.alive, b, u, None)
    return actions.reshape(B, SIDE).astype(np.int64)
