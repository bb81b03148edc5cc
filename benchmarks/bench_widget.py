"""Turnaround of the critique widget's Learn: from the click to the new policy shown.

A session of 10 Learn clicks on ``map1`` (the combined system, 10 practice battles per
stage), each after 10 labels that a scripted user (``SimulatedUser``) clicks through the
widget's buttons: 100 labels and 100 practice episodes in all. Everything runs through the
widget's own code path (``teach_scripted``: buttons, ``learn``, the background thread).

The parts are timed by wrapping the session's own methods on the instance: the critique
stage (``critique_stage``: the person's labels into ``C``), practice battles
(``practice_stage``), validation battles (``evaluate``, inside ``select``), fits (``select``
minus its validation); the widget times its own parts around ``run_stage``
(``CritiqueWidget.timings``): the next battle (``record_battle``), drawing (the new battle's
frame and the history plot), recording (the label log, showing the battle to the critic),
and the save that follows the new policy shown (reported apart: the buttons come back
after it).
"""

from __future__ import annotations

import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

STAGES, LABELS_PER_STAGE = 10, 10


def _timed(parts: dict[str, list[float]], name: str, fn):
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            parts[name].append(time.perf_counter() - start)
    return wrapper


def run() -> dict:
    """Measure one session of ``STAGES`` Learn clicks; medians over the clicks."""
    from critique.critics import SimulatedUser
    from critique.teach import TeachSettings
    from critique.widget import new_session, teach_scripted

    parts: dict[str, list[float]] = defaultdict(list)
    with tempfile.TemporaryDirectory() as folder:
        widget = new_session(Path(folder) / "session", TeachSettings(map="map1"), seed=0)
        s = widget.session
        for name, method in (("critique_stage_s", "critique_stage"),
                             ("practice_battles_s", "practice_stage"),
                             ("validation_battles_s", "evaluate"), ("select_s", "select")):
            setattr(s, method, _timed(parts, name, getattr(s, method)))
        rng = np.random.default_rng(1)
        for stage in range(1, STAGES + 1):
            user = SimulatedUser(look_rate=0.3, budget=LABELS_PER_STAGE * stage)
            teach_scripted(widget, user, rng, stages=1)
        timings = {k: [t[k] for t in widget.timings] for k in widget.timings[0]}
        fits = np.subtract(parts["select_s"], parts["validation_battles_s"])
        learn = np.asarray(timings["learn_s"])
        rest = (learn - parts["select_s"] - np.asarray(parts["practice_battles_s"])
                - parts["critique_stage_s"])
        median = {k: float(np.median(v)) for k, v in timings.items()}
        result = {
            "stages": STAGES, "labels": int(s.critiques.n_labels),
            "practice_episodes": len(s.trajectories),
            "learn_turnaround_median_s": median["turnaround_s"],
            "learn_turnaround_max_s": float(np.max(timings["turnaround_s"])),
            "critique_stage_median_s": float(np.median(parts["critique_stage_s"])),
            "practice_battles_median_s": float(np.median(parts["practice_battles_s"])),
            "fits_median_s": float(np.median(fits)),
            "validation_battles_median_s": float(np.median(parts["validation_battles_s"])),
            "run_stage_rest_median_s": float(np.median(rest)),
            "next_battle_median_s": median["next_battle_s"],
            "drawing_median_s": median["draw_s"],
            "recording_median_s": median["record_s"],
            "save_median_s": median["save_s"],
            "targets": {"learn_turnaround_median_s": 2.0},
        }
    return result


if __name__ == "__main__":
    for name, value in run().items():
        print(name, value)
