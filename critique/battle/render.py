"""Replay frames with matplotlib: the map, the units by side, HP bars, who attacks whom.

``draw_frame`` draws onto an ``Axes`` (for notebooks and the interactive critique,
which scroll through the decisions of a recorded battle); ``rgb_frame`` renders
the same picture to an ``(H, W, 3)`` uint8 image without pyplot (for the
Gymnasium env's ``rgb_array`` mode).

Drawing conventions: x grows to the right, y (the row) grows downwards; friends
are blue circles, enemies red squares, each labelled with its slot and topped by
an HP bar; an arrow goes from every living unit to its living target (solid when
it is swinging, dashed otherwise); dead units are grey crosses.

matplotlib is imported by the functions that draw, not with the module, so that
the simulator (and the Gymnasium env) imports without it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from critique.battle.state import MAX_HP, SIDE, SWING, BattleState

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from critique.battle.simulate import SimulationResult

__all__ = ["draw_frame", "rgb_frame", "view_box"]

COLOURS = ("tab:blue", "tab:red")


def _select(recorded: SimulationResult | BattleState, t: int, episode: int) -> BattleState:
    if isinstance(recorded, BattleState):
        if not 0 <= t < recorded.batch:
            raise ValueError(f"t={t} is out of range for a batch of {recorded.batch} states")
        return recorded.take(t)
    return recorded.state(episode, t)


def draw_frame(
    recorded: SimulationResult | BattleState,
    t: int = 0,
    ax: Axes | None = None,
    *,
    episode: int = 0,
    crop: int | None = None,
    square: bool = False,
    ticks: bool = True,
) -> Axes:
    """Draw one state of a battle.

    The tile borders are one ``LineCollection``, the units one marker collection per
    side, the HP bars two ``PolyCollection`` s: a frame costs a few artists, not one
    per tile border (minor-tick grid lines cost ~0.3 s a frame).

    Args:
        recorded: a recorded :class:`~critique.battle.simulate.SimulationResult`
            (frame = battle ``episode`` before decision step ``t``) or a
            :class:`BattleState` batch (frame = battle ``t`` of the batch).
        t: decision step (or batch index for a ``BattleState``).
        ax: where to draw; a new figure's axes when None.
        episode: battle of a ``SimulationResult``.
        crop: if given, show only the box around the living units, widened by
            this many tiles (the whole map by default).
        square: widen the shorter side of the box (centred) so that it is square
            (a view whose tiles map onto a square image, as the widget's clickable map).
        ticks: label the axes with tile numbers (no ticks when False).

    Returns:
        The axes drawn on; its limits are the box's tile borders.
    """
    from matplotlib.collections import LineCollection, PolyCollection

    s = _select(recorded, t, episode)
    if ax is None:
        from matplotlib.figure import Figure

        ax = Figure(figsize=(6, 6)).add_subplot()
    x0, y0, x1, y1 = view_box(s, crop, square=square)
    ax.set_xlim(x0 - 0.5, x1 + 0.5)
    ax.set_ylim(y1 + 0.5, y0 - 0.5)  # rows grow downwards
    ax.set_aspect("equal")
    if not ticks:
        ax.set_xticks([])
        ax.set_yticks([])
    ax.set_facecolor("#f4f8ec")
    xs, ys = np.arange(x0 - 0.5, x1 + 1), np.arange(y0 - 0.5, y1 + 1)
    borders = [((x, y0 - 0.5), (x, y1 + 0.5)) for x in xs]
    borders += [((x0 - 0.5, y), (x1 + 0.5, y)) for y in ys]
    ax.add_collection(LineCollection(borders, colors="0.9", linewidths=0.5, zorder=0.5),
                      autolim=False)
    pos, hp, alive, target = s.pos[0], s.hp[0], s.alive[0], s.target[0]
    dead = ~alive & (pos[:, 0] >= 0)  # empty slots of a small map have no tile
    if dead.any():
        ax.scatter(pos[dead, 0], pos[dead, 1], marker="x", color="0.6", s=36, zorder=2)
    for side in (0, 1):
        units = np.flatnonzero(alive[side * SIDE:(side + 1) * SIDE]) + side * SIDE
        if len(units):
            ax.scatter(pos[units, 0], pos[units, 1], marker="os"[side], color=COLOURS[side],
                       s=81, zorder=2)
    back, front, colours = [], [], []
    for u in np.flatnonzero(alive):
        x, y = pos[u]
        ax.text(x, y, str(u), color="white", ha="center", va="center", fontsize=6, zorder=3)
        frac = hp[u] / MAX_HP
        back.append(_bar(x - 0.45, y - 0.75, 0.9))
        front.append(_bar(x - 0.45, y - 0.75, 0.9 * frac))
        colours.append("tab:green" if frac > 0.3 else "orange")
        k = target[u]
        if k >= 0 and alive[k]:
            side = int(u >= SIDE)
            swinging = s.mode[0, u] == SWING
            ax.annotate("", xy=tuple(pos[k]), xytext=(x, y),
                        arrowprops={"arrowstyle": "->", "color": COLOURS[side], "lw": 1.2,
                                    "linestyle": "-" if swinging else "--", "shrinkA": 4,
                                    "shrinkB": 4})
    if back:
        ax.add_collection(PolyCollection(back, facecolors="0.3", linewidths=0, zorder=2),
                          autolim=False)
        ax.add_collection(PolyCollection(front, facecolors=colours, linewidths=0, zorder=2.1),
                          autolim=False)
    friends_hp, enemies_hp = int(hp[:SIDE].sum()), int(hp[SIDE:].sum())
    ax.set_title(f"cycle {int(s.cycle[0])}   friends {friends_hp} HP   enemies {enemies_hp} HP",
                 fontsize=9)
    return ax


def view_box(state: BattleState, crop: int | None = None, *,
             square: bool = False) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)``: the tiles ``draw_frame`` shows of battle 0 of ``state``.

    Args:
        state: the battle (its first).
        crop: the box around the living units widened by ``crop`` tiles (the whole
            map when None, or when no unit lives).
        square: widen the shorter side, centred, so that the box is square.
    """
    x0, y0, x1, y1 = 0, 0, state.width - 1, state.height - 1
    live = state.pos[0][state.alive[0]]
    if crop is not None and len(live):
        (x0, y0), (x1, y1) = live.min(0) - crop, live.max(0) + crop
    if square:
        grow = (x1 - x0) - (y1 - y0)  # > 0: widen the rows; < 0: the columns
        if grow > 0:
            y0, y1 = y0 - grow // 2, y1 + grow - grow // 2
        else:
            x0, x1 = x0 - (-grow) // 2, x1 + (-grow) - (-grow) // 2
    return int(x0), int(y0), int(x1), int(y1)


def _bar(x: float, y: float, width: float) -> list[tuple[float, float]]:
    width = max(width, 0.0)
    return [(x, y), (x + width, y), (x + width, y + 0.15), (x, y + 0.15)]


def rgb_frame(state: BattleState, index: int = 0, *, size: int = 384) -> np.ndarray:
    """Render battle ``index`` of ``state`` to a ``(size, size, 3)`` uint8 image."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size / 96, size / 96), dpi=96)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.9))
    draw_frame(state, index, ax)
    ax.set_xticks([])
    ax.set_yticks([])
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
