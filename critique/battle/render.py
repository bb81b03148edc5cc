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
    from matplotlib.patches import Rectangle

    from critique.battle.simulate import SimulationResult

__all__ = ["draw_frame", "rgb_frame"]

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
) -> Axes:
    """Draw one state of a battle.

    Args:
        recorded: a recorded :class:`~critique.battle.simulate.SimulationResult`
            (frame = battle ``episode`` before decision step ``t``) or a
            :class:`BattleState` batch (frame = battle ``t`` of the batch).
        t: decision step (or batch index for a ``BattleState``).
        ax: where to draw; a new figure's axes when None.
        episode: battle of a ``SimulationResult``.
        crop: if given, show only the box around the living units, widened by
            this many tiles (the whole map by default).

    Returns:
        The axes drawn on.
    """
    s = _select(recorded, t, episode)
    if ax is None:
        from matplotlib.figure import Figure

        ax = Figure(figsize=(6, 6)).add_subplot()
    W, H = s.width, s.height
    x0, x1, y0, y1 = 0, W - 1, 0, H - 1
    live = s.pos[0][s.alive[0]]
    if crop is not None and len(live):
        (x0, y0), (x1, y1) = live.min(0) - crop, live.max(0) + crop
    ax.set_xticks(np.arange(x0 - 0.5, x1 + 1), minor=True)  # tile borders
    ax.set_yticks(np.arange(y0 - 0.5, y1 + 1), minor=True)
    ax.set_xlim(x0 - 0.5, x1 + 0.5)  # after the ticks, which widen the limits
    ax.set_ylim(y1 + 0.5, y0 - 0.5)  # rows grow downwards
    ax.set_aspect("equal")
    ax.grid(which="minor", color="0.9", linewidth=0.5)
    ax.tick_params(which="minor", length=0)
    ax.set_facecolor("#f4f8ec")
    pos, hp, alive, target = s.pos[0], s.hp[0], s.alive[0], s.target[0]
    for u in range(2 * SIDE):
        x, y = pos[u]
        side = int(u >= SIDE)
        if not alive[u]:
            if x >= 0:  # empty slots of a small map have no tile
                ax.plot(x, y, marker="x", color="0.6", markersize=6)
            continue
        ax.plot(x, y, marker="os"[side], color=COLOURS[side], markersize=9)
        ax.text(x, y, str(u), color="white", ha="center", va="center", fontsize=6)
        frac = hp[u] / MAX_HP
        ax.add_patch(_bar(x - 0.45, y - 0.75, 0.9, "0.3"))
        ax.add_patch(_bar(x - 0.45, y - 0.75, 0.9 * frac, "tab:green" if frac > 0.3 else "orange"))
        k = target[u]
        if k >= 0 and alive[k]:
            swinging = s.mode[0, u] == SWING
            ax.annotate("", xy=tuple(pos[k]), xytext=(x, y),
                        arrowprops={"arrowstyle": "->", "color": COLOURS[side], "lw": 1.2,
                                    "linestyle": "-" if swinging else "--", "shrinkA": 4,
                                    "shrinkB": 4})
    friends_hp, enemies_hp = int(hp[:SIDE].sum()), int(hp[SIDE:].sum())
    ax.set_title(f"cycle {int(s.cycle[0])}   friends {friends_hp} HP   enemies {enemies_hp} HP",
                 fontsize=9)
    return ax


def _bar(x: float, y: float, width: float, colour: str) -> Rectangle:
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), max(width, 0.0), 0.15, color=colour, linewidth=0)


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
