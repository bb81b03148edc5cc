"""What the critique widget shows: the frame, the clickable map, the history, the text.

The map is clickable without a browser extension: ``MapGrid`` is a CSS grid
(``ipywidgets.GridBox``) with one cell per tile of the square view
(``render.view_box``), the frame image spanning every cell and one transparent
button per unit on the unit's tile. The frame is drawn by
``critique.battle.render.draw_frame`` (units, HP bars, every unit's target as an
arrow); on top of it the picked unit has a gold ring, the agent's choice a black
arrow, good marks a green ring, bad marks a red one.

This module holds no session state: ``critique.widget.CritiqueWidget`` decides what
is shown and what a click does, and calls these to show it.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import ipywidgets as widgets
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from critique.battle.render import draw_frame, view_box
from critique.battle.state import MAX_HP, SIDE, BattleState

if TYPE_CHECKING:
    import pandas as pd

    from critique.battle import SimulationResult
    from critique.human import Label
    from critique.teach import TeachingSession

__all__ = ["CROP", "LEGEND", "MAP_PX", "MapGrid", "draw_history", "label_table",
           "stage_result", "status_line", "target_line"]

LEGEND = ("<div style='line-height: 1.3; font-size: 85%'>blue circles: your footmen · red "
          "squares: the enemy · grey cross: dead · arrows: who attacks whom (solid: "
          "swinging) · gold ring: the picked unit · black arrow: the agent's choice · "
          "green / red ring: marked good / bad</div>")
"""The map's key, shown under it (the conventions of ``critique.battle.render`` and of
this module's rings and arrow)."""

MAP_PX = 416  # the map's side in pixels
CROP = 2  # tiles shown around the living units


def _png(fig: Figure) -> bytes:
    buffer = io.BytesIO()
    FigureCanvasAgg(fig).print_png(buffer, pil_kwargs={"compress_level": 1})  # fast zlib
    return buffer.getvalue()


class MapGrid(widgets.GridBox):
    """The map of the battle on screen, one transparent button per unit on its tile.

    Attributes:
        frame: the ``Image`` of the frame, spanning every cell of the grid.
        buttons: unit ``k``'s button, ``buttons[k]``; a click calls ``on_click(k)``.
    """

    def __init__(self, on_click: Callable[[int], None]) -> None:
        self.frame = widgets.Image(format="png", layout={"width": "100%", "height": "100%",
                                                         "grid_area": "1 / 1 / -1 / -1"})
        self.buttons = [widgets.Button(
            layout={"width": "100%", "height": "100%", "margin": "0", "padding": "0",
                    "display": "none"}, style={"button_color": "transparent"})
            for _ in range(2 * SIDE)]
        super().__init__([self.frame, *self.buttons], layout={
            "width": f"{MAP_PX}px", "height": f"{MAP_PX}px", "min_width": f"{MAP_PX}px",
            "flex": "0 0 auto", "overflow": "hidden"})  # never squeezed: the cells are tiles
        self.add_class("critique-map")
        self.frame.add_class("critique-frame")
        for k, button in enumerate(self.buttons):
            button.add_class(f"critique-map-unit-{k}")
            button.on_click(lambda _b, k=k: on_click(k))

    def show(self, recording: SimulationResult, step: int, unit: int | None,
             marks: dict[int, bool], chosen: int | None, legal: np.ndarray) -> str:
        """Draw decision step ``step`` of battle 0 and put the buttons on their tiles.

        Args:
            recording: the battle on screen.
            step: the decision step shown.
            unit: the picked friendly unit (a gold ring), or None.
            marks: target -> good (a green ring) or bad (a red one).
            chosen: the agent's target for ``unit`` (a black arrow), or None.
            legal: per unit, whether it is a legal target (else its tooltip says so).

        Returns:
            The frame's title (the cycle and each side's HP), for a caption.
        """
        fig = Figure(figsize=(MAP_PX / 80, MAP_PX / 80), dpi=80)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        draw_frame(recording, step, ax, crop=CROP, square=True, ticks=False)
        state = recording.state(0, step)
        pos = state.pos[0]
        if unit is not None:
            ax.plot(*pos[unit], marker="o", markersize=17, fillstyle="none", color="gold", mew=2.5)
            if chosen is not None:
                ax.annotate("", xy=tuple(pos[chosen]), xytext=tuple(pos[unit]),
                            arrowprops={"arrowstyle": "-|>", "color": "black", "lw": 2.2,
                                        "shrinkA": 6, "shrinkB": 6})
        for k, good in marks.items():
            ax.plot(*pos[k], marker="o", markersize=14, fillstyle="none", mew=2.5,
                    color="tab:green" if good else "crimson")
        title = ax.get_title()
        ax.set_title("")
        self.frame.value = _png(fig)
        self._place(state, legal)
        return title

    def _place(self, state: BattleState, legal: np.ndarray) -> None:
        """Put each unit's button on its tile of the grid (hidden when the unit has no
        tile in the view, or a living unit stands on its dead body)."""
        x0, y0, x1, _y1 = view_box(state, CROP, square=True)
        n = x1 - x0 + 1
        self.layout.grid_template_columns = self.layout.grid_template_rows = (
            f"repeat({n}, 1fr)")
        pos, alive = state.pos[0], state.alive[0]
        taken = {tuple(pos[k]) for k in range(2 * SIDE) if alive[k]}
        for k, button in enumerate(self.buttons):
            col, row = int(pos[k, 0]) - x0, int(pos[k, 1]) - y0
            shown = (0 <= col < n and 0 <= row < n and pos[k, 0] >= 0
                     and (alive[k] or tuple(pos[k]) not in taken))
            button.layout.display = None if shown else "none"
            if shown:
                button.layout.grid_area = f"{row + 1} / {col + 1} / {row + 2} / {col + 2}"
            side = "friend" if k < SIDE else "enemy"
            button.tooltip = (f"unit {k} ({side}" + (", dead)" if not alive[k] else ")")
                              + ("" if legal[k] else ": illegal target"))


def target_line(state: BattleState, k: int, legal: bool, chosen: int | None) -> str:
    """Unit ``k`` as a target of the picked decision: side, HP, the agent's choice, greyed
    out with ``illegal`` when it cannot be marked."""
    side = "friend" if k < SIDE else "enemy"
    hp = int(state.hp[0, k]) if state.alive[0, k] else 0
    text = f"unit {k} ({side}, {hp}/{MAX_HP} HP)"
    text += " ← chosen" if k == chosen else ""
    return text if legal else f"<span style='color:#999'>{text}: illegal</span>"


def label_table(labels: Sequence[Label], n_labels: int) -> str:
    """The labels given to the battle on screen as an HTML table, under their count."""
    rows = "".join(f"<tr><td>{lb.step}</td><td>{lb.unit}</td><td>{lb.target}</td>"
                   f"<td>{'good' if lb.good else 'bad'}</td></tr>" for lb in labels)
    return (f"<b>{n_labels} label(s) on this battle</b>"
            "<table><tr><th>step</th><th>unit</th><th>target</th><th>label</th>"
            f"</tr>{rows}</table>")


def status_line(session: TeachingSession, path: Path) -> str:
    """The session at a glance: system, map, stage, the sizes of C and T, the best value
    and the folder it is saved in."""
    s = session
    best = f"{s.best_value:.1f}" if np.isfinite(s.best_value) else "none yet"
    return (f"<b>{s.settings.system} on {s.settings.map}</b>: stage "
            f"{len(s.history) + 1}; C holds {len(s.critiques)} states, "
            f"{s.critiques.n_labels} labels; T holds {len(s.trajectories)} "
            f"practice battles; best value {best}; saved in "
            f"<code>{path}</code>")


def stage_result(row: dict[str, Any]) -> str:
    """A learned stage's history row as a line: its validated value, lambda, the best (or
    that no candidate was kept, when ``selection="stable"`` kept the policy)."""
    if not np.isfinite(row["lambda"]):
        return (f"<b>stage {row['stage']}</b>: no candidate kept the critiques "
                "(selection \"stable\"): the policy is unchanged; "
                f"best so far {row['best_value']:.1f}")
    return (f"<b>stage {row['stage']}</b>: validated value "
            f"<b class='critique-value'>{row['value']:.1f}</b>, chosen "
            f"lambda = {row['lambda']:.1f}, best so far "
            f"{row['best_value']:.1f}")


def draw_history(frame: pd.DataFrame) -> bytes:
    """The history plot as a PNG: each stage's validated value and the best so far.

    Args:
        frame: ``TeachingSession.frame()``, one row per learned stage (not empty).
    """
    fig = Figure(figsize=(4.6, 3.0), dpi=80)
    ax = fig.add_axes((0.16, 0.16, 0.8, 0.74))  # fixed: tight_layout costs a draw
    ax.plot(frame["stage"], frame["value"], "o-", label="validated value")
    ax.plot(frame["stage"], frame["best_value"], "k--", label="best so far")
    ax.set(xlabel="stage", ylabel="battle score")
    ax.set_xlim(0.5, len(frame) + 0.5)
    ax.xaxis.set_major_locator(MaxNLocator(nbins=5, integer=True,
                                           min_n_ticks=1))
    ax.yaxis.set_major_locator(MaxNLocator(nbins=5))
    fig.text(0.56, 0.93, "history", ha="center", fontsize=10)  # an axes title costs a
    ax.legend(fontsize=7, loc="lower right")  # tight bbox of the axes at every draw
    return _png(fig)
