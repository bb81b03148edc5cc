"""Replay frames: units, HP bars and attack arrows drawn for a recorded decision."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.text import Annotation

import critique.battle as cb


def test_draw_frame_of_a_recorded_battle():
    r = cb.run(cb.focus_fire, "map1", 1, np.random.default_rng(0), record=True)
    t = int(r.lengths[0]) - 5
    ax = Figure().add_subplot()
    assert cb.draw_frame(r, t, ax) is ax
    s = r.state(0, t)
    arrows = [a for a in ax.get_children() if isinstance(a, Annotation)]
    live = s.alive[0] & (s.target[0] >= 0)
    live &= s.alive[0, np.maximum(s.target[0], 0)]
    assert len(arrows) == live.sum() > 0, "one arrow per living unit with a living target"
    assert f"cycle {int(s.cycle[0])}" in ax.get_title()
    assert cb.draw_frame(r.states, 0).get_title().startswith("cycle 0")
    cropped = cb.draw_frame(r, t, crop=2)
    live = s.pos[0][s.alive[0]]
    assert cropped.get_xlim() == (live[:, 0].min() - 2.5, live[:, 0].max() + 2.5)
    with pytest.raises(ValueError, match="out of range"):
        cb.draw_frame(r, int(r.lengths[0]))


def test_a_square_view_box_is_centred_on_the_cropped_box():
    r = cb.run(cb.focus_fire, "map1", 1, np.random.default_rng(0), record=True)
    s = r.state(0, 0)
    live = s.pos[0][s.alive[0]]
    (lx0, ly0), (lx1, ly1) = live.min(0) - 2, live.max(0) + 2
    x0, y0, x1, y1 = cb.render.view_box(s, 2, square=True)
    assert x1 - x0 == y1 - y0 == max(lx1 - lx0, ly1 - ly0)
    assert x0 <= lx0 and y0 <= ly0 and x1 >= lx1 and y1 >= ly1
    assert abs((x0 + x1) - (lx0 + lx1)) <= 1 and abs((y0 + y1) - (ly0 + ly1)) <= 1
    assert cb.render.view_box(s) == (0, 0, s.width - 1, s.height - 1)
    ax = cb.draw_frame(r, 0, crop=2, square=True, ticks=False)
    assert ax.get_xlim() == (x0 - 0.5, x1 + 0.5) and ax.get_ylim() == (y1 + 0.5, y0 - 0.5)
    assert len(ax.get_xticks()) == len(ax.get_yticks()) == 0
