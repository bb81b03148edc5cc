"""``BattleEnv``: one battle as a Gymnasium environment (``critique/Battle5v5-v0``).

* Action: ``MultiDiscrete([10] * 5)``, the target slot of each friendly unit
  (slots 0-4 friends, 5-9 enemies), as an array of shape ``(5,)`` of any numpy
  integer dtype (a ``MultiDiscrete`` sample is int64) or a list of ints. ``-1`` is
  no order (what ``critique.battle.policies`` gives a dead unit). Orders for dead
  units, and illegal orders (a dead target, the unit itself), are ignored: the
  unit keeps its current behaviour. ``info["action_mask"]`` says which orders are
  legal. Floats (5.9 is not silently truncated) and bools are a ``TypeError``,
  other shapes a ``ValueError``, and a slot outside ``-1..9`` a ``ValueError``
  naming the unit.
* Observation: ``Box(0, 1, (10, 6), float32)``, one row per slot: ``x / (width - 1)``,
  ``y / (height - 1)``, ``hp / 60``, alive, swinging, ``(target + 1) / 10``
  (0 = no target). Dead units keep their last tile, hp 0 and target 0; empty
  slots of a small custom map have tile ``(0, 0)``.
* Reward: the per-decision reward of :func:`critique.battle.step`.
* ``terminated`` when a side is wiped out, ``truncated`` at the cycle limit.
  ``step`` before ``reset``, or after the battle has ended, raises
  ``gymnasium.error.ResetNeeded`` (the error of Gymnasium's ``OrderEnforcing``
  wrapper): a loop that misses the end gets an error, not zero rewards forever.
* ``info``: ``features`` ``(5, 10, 27)`` float64, ``action_mask`` ``(5, 10)``
  bool, ``cycle``, and ``score`` / ``win`` of the battle as it stands.
* Seeding: ``reset(seed=...)``; the placement of ``map="random"`` and the damage
  stream come from ``self.np_random``.
* ``render_mode="rgb_array"``: ``render()`` returns a ``(384, 384, 3)`` uint8 frame.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from critique.battle import ENV_ID, engine
from critique.battle.features import features
from critique.battle.maps import get_map, random_map
from critique.battle.render import rgb_frame
from critique.battle.simulate import MapSpec, check_settings
from critique.battle.state import (
    CYCLE_LIMIT,
    KILL_BONUS,
    MAX_HP,
    SIDE,
    SWING,
    UNITS,
)

__all__ = ["ENV_ID", "BattleEnv"]


class BattleEnv(gym.Env):
    """Control the 5 friendly footmen of one battle against the built-in AI.

    Args:
        map: ``"map1"``, ``"map2"``, ``"random"`` (new placement each reset), a
            :class:`~critique.battle.maps.BattleMap`, a dict or a JSON path.
        render_mode: None or ``"rgb_array"``.
        cycle_limit: truncation cycle, a positive multiple of 20.
        kill_bonus: reward per enemy killed / penalty per friend lost, a finite
            number >= 0.

    Raises:
        TypeError: if ``cycle_limit`` is not an integer or ``kill_bonus`` not a number.
        ValueError: for a bad ``render_mode``, map, ``cycle_limit`` or ``kill_bonus``.
    """

    # gymnasium.Env declares `metadata` without ClassVar, and a ClassVar may not override it
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4}  # noqa: RUF012

    def __init__(self, map: MapSpec = "map1", render_mode: str | None = None,
                 cycle_limit: int = CYCLE_LIMIT, kill_bonus: float = KILL_BONUS) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array'; got {render_mode!r}")
        check_settings(cycle_limit, kill_bonus)
        random = isinstance(map, str) and map == "random"
        self._map = None if random else get_map(map)  # None: a new random map each reset
        self.render_mode = render_mode
        self.cycle_limit = cycle_limit
        self.kill_bonus = kill_bonus
        self.action_space = gym.spaces.MultiDiscrete([UNITS] * SIDE)
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(UNITS, 6), dtype=np.float32)
        self.state: engine.BattleState | None = None
        self._ended = ""  # "terminated" or "truncated" once the battle has ended
        if ENV_ID in gym.registry:  # a directly built env describes itself like a made one
            self.spec = dataclasses.replace(gym.spec(ENV_ID), kwargs={
                "map": map, "cycle_limit": cycle_limit, "kill_bonus": kill_bonus})

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new battle; returns its first observation and ``info``.

        Args:
            seed: reseeds ``self.np_random`` (Gymnasium's convention), which draws the
                battle's damage stream and, for ``map="random"``, its placement;
                ``None`` keeps the current stream (an unseeded one at the first
                reset).
            options: accepted for Gymnasium's API and ignored.
        """
        super().reset(seed=seed)
        battle_map = random_map(self.np_random) if self._map is None else self._map
        self.state = engine.start(battle_map, [self.np_random], cycle_limit=self.cycle_limit)
        self._ended = ""
        return self._observe(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One decision (20 game cycles) with the orders ``action`` (module docstring).

        Raises:
            gymnasium.error.ResetNeeded: before ``reset`` or after the battle ended.
            TypeError: if ``action`` does not hold integers.
            ValueError: if it does not have shape ``(5,)`` or a slot is outside ``-1..9``.
        """
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._ended:
            raise gym.error.ResetNeeded(f"the battle ended ({self._ended}) at cycle "
                                        f"{int(self.state.cycle[0])}; call reset() before step()")
        out = engine.step(self.state, _orders(action), kill_bonus=self.kill_bonus)
        terminated, truncated = bool(out.terminated[0]), bool(out.truncated[0])
        self._ended = "terminated" if terminated else "truncated" if truncated else ""
        return self._observe(), float(out.reward[0]), terminated, truncated, self._info()

    def render(self) -> np.ndarray | None:
        """The battle as a ``(384, 384, 3)`` uint8 frame with ``render_mode="rgb_array"``;
        ``None`` for any other mode or before ``reset``."""
        if self.render_mode != "rgb_array" or self.state is None:
            return None
        return rgb_frame(self.state)

    def _observe(self) -> np.ndarray:
        # ten rows of six numbers: plain Python on lists costs less than numpy calls here
        s = self.state
        assert s is not None, "called only after reset()"
        wx, wy = s.width - 1, s.height - 1
        rows = [(max(x, 0) / wx, max(y, 0) / wy, hp / MAX_HP, float(alive),
                 float(alive and mode == SWING), (target + 1) / UNITS if alive else 0.0)
                for (x, y), hp, alive, mode, target in zip(
                    s.pos[0].tolist(), s.hp[0].tolist(), s.alive[0].tolist(),
                    s.mode[0].tolist(), s.target[0].tolist(), strict=True)]
        return np.array(rows, dtype=np.float32)

    def _info(self) -> dict[str, Any]:
        s = self.state
        assert s is not None, "called only after reset()"
        X, mask = features(s)
        return {"features": X[0], "action_mask": mask[0], "cycle": int(s.cycle[0]),
                **_score(s.hp[0].tolist(), s.alive[0].tolist())}


def _score(hp: list[int], alive: list[bool]) -> dict[str, Any]:
    """``score`` and ``win`` of one battle (as :func:`critique.battle.score`), on lists."""
    win = any(alive[:SIDE]) and not any(alive[SIDE:])
    friends = sum(h for h, a in zip(hp[:SIDE], alive[:SIDE], strict=True) if a)
    enemies = sum(h for h, a in zip(hp[SIDE:], alive[SIDE:], strict=True) if a)
    return {"score": float(friends if win else -enemies), "win": bool(win)}


def _orders(action: Any) -> np.ndarray:
    """``action`` as the engine's ``(1, 5)`` int64 orders, checked (module docstring)."""
    a = np.asarray(action)
    if not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"action must hold integers; got dtype {a.dtype}")
    if a.shape != (SIDE,):
        raise ValueError(f"action must have shape ({SIDE},); got {a.shape}")
    out = (a < -1) | (a >= UNITS)
    if out.any():
        i = int(np.argmax(out))
        raise ValueError(f"action[{i}] = {a[i]} is not a slot in -1..{UNITS - 1} "
                         f"(the order of friendly unit {i})")
    return a.astype(np.int64).reshape(1, SIDE)
