"""``BattleEnv``: one battle as a Gymnasium environment (``critique/Battle5v5-v0``).

* Action: ``MultiDiscrete([10] * 5)``, the target slot of each friendly unit
  (slots 0-4 friends, 5-9 enemies). Orders for dead units, and illegal orders
  (a dead target, the unit itself), are ignored: the unit keeps its current
  behaviour. ``info["action_mask"]`` says which orders are legal.
* Observation: ``Box(0, 1, (10, 6), float32)``, one row per slot: ``x / (width - 1)``,
  ``y / (height - 1)``, ``hp / 60``, alive, swinging, ``(target + 1) / 10``
  (0 = no target). Dead units keep their last tile, hp 0 and target 0; empty
  slots of a small custom map have tile ``(0, 0)``.
* Reward: the per-decision reward of :func:`critique.battle.step`.
* ``terminated`` when a side is wiped out, ``truncated`` at the cycle limit.
* ``info``: ``features`` ``(5, 10, 27)`` float64, ``action_mask`` ``(5, 10)``
  bool, ``cycle``, and ``score`` / ``win`` of the battle as it stands.
* Seeding: ``reset(seed=...)``; the placement of ``map="random"`` and the damage
  stream come from ``self.np_random``.
* ``render_mode="rgb_array"``: ``render()`` returns a ``(384, 384, 3)`` uint8 frame.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from critique.battle import engine
from critique.battle.features import features
from critique.battle.maps import get_map, random_map
from critique.battle.render import rgb_frame
from critique.battle.simulate import MapSpec, score
from critique.battle.state import CYCLE_LIMIT, KILL_BONUS, MAX_HP, SIDE, SWING, UNITS

__all__ = ["ENV_ID", "BattleEnv"]

ENV_ID = "critique/Battle5v5-v0"


class BattleEnv(gym.Env):
    """Control the 5 friendly footmen of one battle against the built-in AI.

    Args:
        map: ``"map1"``, ``"map2"``, ``"random"`` (new placement each reset), a
            :class:`~critique.battle.maps.BattleMap`, a dict or a JSON path.
        render_mode: None or ``"rgb_array"``.
        cycle_limit: truncation cycle.
        kill_bonus: reward per enemy killed / penalty per friend lost.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, map: MapSpec = "map1", render_mode: str | None = None,
                 cycle_limit: int = CYCLE_LIMIT, kill_bonus: float = KILL_BONUS) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array'; got {render_mode!r}")
        self._random = isinstance(map, str) and map == "random"
        self._map = None if self._random else get_map(map)
        self.render_mode = render_mode
        self.cycle_limit = cycle_limit
        self.kill_bonus = kill_bonus
        self.action_space = gym.spaces.MultiDiscrete([UNITS] * SIDE)
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(UNITS, 6), dtype=np.float32)
        self.state: engine.BattleState | None = None
        if ENV_ID in gym.registry:  # a directly built env describes itself like a made one
            self.spec = dataclasses.replace(gym.spec(ENV_ID), kwargs={
                "map": map, "cycle_limit": cycle_limit, "kill_bonus": kill_bonus})

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        battle_map = random_map(self.np_random) if self._random else self._map
        self.state = engine.start(battle_map, [self.np_random], cycle_limit=self.cycle_limit)
        return self._observe(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.int64).reshape(1, SIDE)
        out = engine.step(self.state, action, kill_bonus=self.kill_bonus)
        return (self._observe(), float(out.reward[0]), bool(out.terminated[0]),
                bool(out.truncated[0]), self._info())

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self.state is None:
            return None
        return rgb_frame(self.state)

    def _observe(self) -> np.ndarray:
        s = self.state
        obs = np.empty((UNITS, 6), dtype=np.float32)
        obs[:, 0] = np.maximum(s.pos[0, :, 0], 0) / (s.width - 1)
        obs[:, 1] = np.maximum(s.pos[0, :, 1], 0) / (s.height - 1)
        obs[:, 2] = s.hp[0] / MAX_HP
        obs[:, 3] = s.alive[0]
        obs[:, 4] = s.alive[0] & (s.mode[0] == SWING)
        obs[:, 5] = np.where(s.alive[0], s.target[0] + 1, 0) / UNITS
        return obs

    def _info(self) -> dict[str, Any]:
        X, mask = features(self.state)
        scores, wins = score(self.state)
        return {"features": X[0], "action_mask": mask[0], "cycle": int(self.state.cycle[0]),
                "score": float(scores[0]), "win": bool(wins[0])}
