"""Battle maps as data: the size of an open grass map and where each side's units start.

A map holds up to 5 friendly and up to 5 enemy units. Friendly unit ``i`` is
engine slot ``i`` (0-4); enemy unit ``i`` is slot ``5 + i`` (5-9). A side with
fewer than 5 units leaves its last slots empty (those units start dead).

``map1`` and ``map2`` are the two fixed 36 x 36 maps of the paper's setting; they
differ only in the starting positions (friends in columns 0-4, enemies in columns
31-35). They were chosen once, by hand, before any policy was run, and were not
tuned afterwards:

* ``map1``: both sides stand in a vertical line in the middle rows, facing each
  other (friends at x = 2, enemies at x = 33, rows 15-19).
* ``map2``: each side stands in a small staggered block, the friends near the
  top-left corner (columns 1-3, rows 4-6) and the enemies near the bottom-right
  corner (columns 32-34, rows 29-31), so the sides meet on a diagonal.

Custom maps come from a dict or a JSON file with the same fields::

    {"name": "duel", "width": 12, "height": 3,
     "friends": [[0, 1]], "enemies": [[11, 1]]}

Positions are ``[x, y]`` with ``0 <= x < width`` (column) and ``0 <= y < height``
(row); every unit needs its own tile. Width and height are integers from 2 to
``MAX_SIDE`` (1,024 tiles), and a JSON file may give each field once.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from critique.battle.state import SIDE

__all__ = ["MAP1", "MAP2", "MAX_SIDE", "BattleMap", "get_map", "load_map", "random_map"]

MAX_SIDE = 1024
"""The largest width or height of a map, in tiles (the engine's distances are
integers, and a map of a million tiles is already far beyond a battle of 10 units)."""


@dataclass(frozen=True)
class BattleMap:
    """Size and starting placement of one battle.

    Attributes:
        name: label used in reports.
        width: number of columns (x runs over ``0..width-1``).
        height: number of rows (y runs over ``0..height-1``).
        friends: ``[x, y]`` start tiles of the friendly units (1 to 5).
        enemies: ``[x, y]`` start tiles of the enemy units (1 to 5).
    """

    name: str
    width: int
    height: int
    friends: tuple[tuple[int, int], ...]
    enemies: tuple[tuple[int, int], ...]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ValueError(f"map name must be a string; got {self.name!r}")
        for field in ("width", "height"):
            value = getattr(self, field)
            if (not isinstance(value, int | np.integer) or isinstance(value, bool)
                    or not 2 <= value <= MAX_SIDE):
                raise ValueError(f"map {self.name!r}: {field} must be an integer in [2, "
                                 f"{MAX_SIDE}]; got {value!r}")
            object.__setattr__(self, field, int(value))  # a numpy int8 would overflow
        seen: dict[tuple[int, int], str] = {}
        for side in ("friends", "enemies"):
            units = getattr(self, side)
            if not 1 <= len(units) <= SIDE:
                raise ValueError(
                    f"map {self.name!r}: {side} must list 1 to {SIDE} units; got {len(units)}")
            cleaned = []
            for i, p in enumerate(units):
                who = f"map {self.name!r}: {side}[{i}]"
                if (len(p) != 2 or not all(isinstance(c, int | np.integer) for c in p)
                        or any(isinstance(c, bool) for c in p)):
                    raise ValueError(f"{who} must be an [x, y] pair of integers; got {p!r}")
                x, y = int(p[0]), int(p[1])
                if not (0 <= x < self.width and 0 <= y < self.height):
                    raise ValueError(f"{who} = [{x}, {y}] is off the "
                                     f"{self.width} x {self.height} map")
                if (x, y) in seen:
                    raise ValueError(f"{who} = [{x}, {y}] shares its tile with {seen[(x, y)]}")
                seen[(x, y)] = f"{side}[{i}]"
                cleaned.append((x, y))
            object.__setattr__(self, side, tuple(cleaned))

    def placement(self) -> tuple[np.ndarray, np.ndarray]:
        """Engine slots of this map.

        Returns:
            ``pos`` ``(10, 2)`` int64 start tiles ``[x, y]`` (``[-1, -1]`` in empty
            slots) and ``present`` ``(10,)`` bool, False in empty slots.
        """
        pos = np.full((2 * SIDE, 2), -1, dtype=np.int64)
        present = np.zeros(2 * SIDE, dtype=bool)
        for offset, units in ((0, self.friends), (SIDE, self.enemies)):
            for i, p in enumerate(units):
                pos[offset + i] = p
                present[offset + i] = True
        return pos, present

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict that :func:`load_map` reads back."""
        return {"name": self.name, "width": self.width, "height": self.height,
                "friends": [list(p) for p in self.friends],
                "enemies": [list(p) for p in self.enemies]}


MAP1 = BattleMap(
    name="map1", width=36, height=36,
    friends=((2, 15), (2, 16), (2, 17), (2, 18), (2, 19)),
    enemies=((33, 15), (33, 16), (33, 17), (33, 18), (33, 19)),
)

MAP2 = BattleMap(
    name="map2", width=36, height=36,
    friends=((1, 4), (3, 4), (2, 5), (1, 6), (3, 6)),
    enemies=((32, 29), (34, 29), (33, 30), (32, 31), (34, 31)),
)

_NAMED = {"map1": MAP1, "map2": MAP2}


def random_map(
    rng: np.random.Generator,
    *,
    width: int = 36,
    height: int = 36,
    columns: int = 5,
    name: str = "random",
) -> BattleMap:
    """Five friends in the leftmost and five enemies in the rightmost ``columns`` columns.

    Args:
        rng: the random generator (required); the tiles are drawn without
            replacement, uniformly within each side's band of columns.
        width: map width (at least ``2 * columns``).
        height: map height (at least 1 tile per unit in a band).
        columns: width of each side's starting band.
        name: label of the map.

    Returns:
        A new :class:`BattleMap`.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError("random_map needs an explicit rng=np.random.Generator")
    if columns < 1 or 2 * columns > width or columns * height < SIDE:
        raise ValueError(f"columns={columns} does not fit two bands of {SIDE} units "
                         f"on a {width} x {height} map")
    sides = []
    for x0 in (0, width - columns):
        tiles = rng.choice(columns * height, size=SIDE, replace=False)
        sides.append(tuple((x0 + int(t) % columns, int(t) // columns) for t in tiles))
    return BattleMap(name=name, width=width, height=height, friends=sides[0], enemies=sides[1])


def load_map(source: Mapping[str, Any] | str | Path) -> BattleMap:
    """Build a custom map from a dict or a JSON file (format in the module docstring).

    Raises:
        FileNotFoundError: if the file does not exist.
        ValueError: naming the missing, unknown or bad field, or the bad unit; for
            a file, also its path, and a file that is not UTF-8 JSON is an error
            naming the path.
    """
    if not isinstance(source, str | Path):
        return _build_map(source)
    try:
        with open(source, encoding="utf-8") as fh:
            spec = json.load(fh, object_pairs_hook=_unique_fields)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"map file {source}: not valid JSON ({exc})") from exc
    except IsADirectoryError as exc:
        raise ValueError(f"map file {source}: is a folder, not a JSON file") from exc
    except ValueError as exc:  # a field given twice
        raise ValueError(f"map file {source}: {exc}") from exc
    try:
        return _build_map(spec)
    except ValueError as exc:
        raise ValueError(f"map file {source}: {exc}") from exc


def _unique_fields(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object as a dict; ``ValueError`` if it gives a field twice."""
    fields: dict[str, Any] = {}
    for key, value in pairs:
        if key in fields:
            raise ValueError(f"field {key!r} is given twice")
        fields[key] = value
    return fields


def _build_map(source: Any) -> BattleMap:
    if not isinstance(source, Mapping):
        raise ValueError(f"a map must be a JSON object / dict; got {type(source).__name__}")
    required = {"width", "height", "friends", "enemies"}
    missing = required - set(source)
    if missing:
        raise ValueError(f"map is missing field(s) {sorted(missing)}")
    unknown = set(source) - required - {"name"}
    if unknown:
        raise ValueError(f"map has unknown field(s) {sorted(unknown)}")
    sides = {}
    for side in ("friends", "enemies"):
        units = source[side]
        if not isinstance(units, Sequence) or isinstance(units, str):
            raise ValueError(f"map field {side!r} must be a list of [x, y] pairs")
        sides[side] = tuple(tuple(p) if isinstance(p, Sequence) else (p,) for p in units)
    return BattleMap(name=source.get("name", "custom"), width=source["width"],
                     height=source["height"], **sides)


def get_map(spec: str | BattleMap | Mapping[str, Any] | Path) -> BattleMap:
    """``"map1"``, ``"map2"``, a :class:`BattleMap`, a dict, or a path to a JSON map."""
    if isinstance(spec, BattleMap):
        return spec
    if isinstance(spec, str) and spec in _NAMED:
        return _NAMED[spec]
    if isinstance(spec, str) and not spec.endswith(".json"):
        raise ValueError(f"unknown map {spec!r}; expected one of {sorted(_NAMED)}, a .json "
                         f"path, a dict or a BattleMap (or 'random' where battles are played)")
    return load_map(spec)
