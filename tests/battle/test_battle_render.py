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
