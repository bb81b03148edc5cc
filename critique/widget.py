"""Critique it yourself: Algorithm 1 with a person as the critic, in JupyterLab (ipywidgets).

>>> w = new_session("sessions/me", TeachSettings(system="combined", map="map1"), seed=0)
>>> w            # display it: scrub the battle, pick a unit, mark targets, click Learn
>>> w = resume("sessions/me")   # later: the same session, the same battle on screen

The widget shows the battle the critique stage recorded
(``TeachingSession.record_battle``), frame by frame (slider, step back/forward,
play), on a clickable map (``critique.widget_view``: the drawing, the map grid,
the history plot). Beside the map: the decisions of the frame (the living
friendly units), the picked unit's targets with a *good* and a *bad* button each
(the rules of a mark are ``HumanCritic.mark``'s), the labels given to this battle
with undo. A click on an enemy on the map marks it good or bad for the picked
decision (*map click*: ``good`` or ``bad``), through the same ``mark`` as the
per-target buttons; a click on one of your own units picks its decision (so a
click meant to pick a unit never labels friendly fire: a friendly target is
marked with the buttons beside it), and in *map click* ``pick`` every click
picks. A click on a unit that cannot be marked or picked (the picked unit
itself, a dead unit, an enemy in ``pick``) says why. *Learn* runs the rest of
one loop of Algorithm 1, ``TeachingSession.run_stage(recording)`` (the same code
as the experiments), in a background thread, then shows the validated value,
the chosen lambda, the history and the next battle; the controls wait while it
runs. If Learn fails, the widget stops (every later click repeats the error) and
the folder keeps the session as it was before that Learn, for ``resume``.

After every change the session is saved to its folder (``critique.sessions``),
with the undo log of the labels on screen: ``resume`` restores them and their undo
(a save that fails is said in red, and the change stays on screen unsaved). Labels
become part of ``C`` at Learn, and cannot be undone after it; a folder's
``critiques`` hold those, its ``labels`` the ones on screen. One widget writes to a
folder at a time: a second one on the same folder is refused at its first save.
``teach_scripted`` gives a ``SimulatedUser``'s labels through the same buttons,
so a notebook runs headless.
"""

from __future__ import annotations

import contextlib
import dataclasses
import html
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import ipywidgets as widgets
import numpy as np

from critique.battle import SimulationResult
from critique.battle.state import SIDE
from critique.human import HumanCritic, Label, decision_labels
from critique.sessions import SessionFolder, SessionRecord, battle_sha256
from critique.teach import TeachingSession, TeachSettings
from critique.widget_view import CROP as CROP  # importable from here, as before the split
from critique.widget_view import (
    LEGEND,
    MAP_PX,
    MapGrid,
    draw_history,
    label_table,
    stage_result,
    status_line,
    target_line,
)

__all__ = ["CritiqueWidget", "new_session", "resume", "teach_scripted"]


class CritiqueWidget(widgets.VBox):
    """The interactive critique session (module docstring); build with ``new_session``/``resume``.

    Attributes:
        session: the ``TeachingSession`` (its critic is ``critic``).
        critic: the ``HumanCritic`` holding the battle on screen and its labels.
        folder: the ``SessionFolder`` saved after every change.
        timings: per Learn, ``turnaround_s`` (click to new policy shown) and its parts
            ``learn_s`` (``TeachingSession.run_stage``), ``next_battle_s``
            (``record_battle``), ``draw_s`` (the new battle's frame and the history),
            ``record_s`` (the label log and the rest), then ``save_s`` after it.
    """

    def __init__(self, session: TeachingSession, folder: SessionFolder,
                 rng_state: dict[str, Any], label_log: list | None = None) -> None:
        if not isinstance(session.critic, HumanCritic) or session.critic.recording is None:
            raise ValueError("session: its critic must be a HumanCritic with a battle on screen")
        self.session, self.critic, self.folder = session, session.critic, folder
        self.rng_state, self.label_log = rng_state, list(label_log or [])
        self.timings: list[dict[str, float]] = []
        self.busy = False
        self.error: Exception | None = None  # what the last Learn raised
        self.save_error: Exception | None = None  # what the last failed save raised
        self._thread: threading.Thread | None = None
        self._updating, self._held = False, False
        self.status, self.message = widgets.HTML(), widgets.HTML()
        self.map = MapGrid(self.click_map)
        self.frame, self.map_buttons = self.map.frame, self.map.buttons
        self.caption = widgets.HTML()
        self.click_mode = widgets.ToggleButtons(
            description="map click", options=[("good", "good"), ("bad", "bad"),
                                              ("pick unit", "pick")],
            tooltips=["a click on an enemy marks it good; on your unit, picks it",
                      "a click on an enemy marks it bad; on your unit, picks it",
                      "a click on a friendly unit picks its decision"],
            value="good", style={"button_width": "76px"})
        self.slider = widgets.IntSlider(description="step", min=0, continuous_update=False)
        self.play = widgets.Play(interval=400, min=0)
        widgets.jslink((self.play, "value"), (self.slider, "value"))
        self.back_button = widgets.Button(description="◀", tooltip="step back",
                                          layout={"width": "40px"})
        self.forward_button = widgets.Button(description="▶", tooltip="step forward",
                                             layout={"width": "40px"})
        self.decision = widgets.ToggleButtons(description="decision", options=[],
                                              style={"button_width": "64px"})
        self.good_buttons = [widgets.Button(description="good", layout={"width": "60px"})
                             for _ in range(2 * SIDE)]
        self.bad_buttons = [widgets.Button(description="bad", layout={"width": "60px"})
                            for _ in range(2 * SIDE)]
        self.target_names = [widgets.HTML(layout={"width": "250px"}) for _ in range(2 * SIDE)]
        self.table = widgets.HTML()
        self.undo_button = widgets.Button(description="undo", icon="undo")
        self.learn_button = widgets.Button(description="Learn", button_style="primary",
                                           icon="graduation-cap")
        self.progress = widgets.IntProgress(min=0, max=3, description="learning",
                                            layout={"visibility": "hidden"})
        self.result = widgets.HTML()
        self.history_plot = widgets.Image(format="png", layout={"width": "380px"})
        for name in ("slider", "back_button", "forward_button", "decision", "undo_button",
                     "learn_button", "result", "message", "table", "click_mode"):
            getattr(self, name).add_class(f"critique-{name.replace('_', '-')}")
        for k in range(2 * SIDE):
            self.good_buttons[k].add_class(f"critique-good-{k}")
            self.bad_buttons[k].add_class(f"critique-bad-{k}")
            self.good_buttons[k].on_click(lambda _b, k=k: self.mark(k, True))
            self.bad_buttons[k].on_click(lambda _b, k=k: self.mark(k, False))
        self.back_button.on_click(lambda _b: self._nudge(-1))
        self.forward_button.on_click(lambda _b: self._nudge(1))
        self.undo_button.on_click(lambda _b: self.undo())
        self.learn_button.on_click(lambda _b: self.learn())
        self.slider.observe(lambda _c: self._on_step(), "value")
        self.decision.observe(lambda _c: self._refresh(), "value")
        targets = widgets.VBox([widgets.HBox([self.target_names[k], self.good_buttons[k],
                                              self.bad_buttons[k]]) for k in range(2 * SIDE)])
        scrubber = widgets.HBox([self.play, self.back_button, self.slider, self.forward_button])
        right = widgets.VBox([self.decision, self.click_mode, targets, self.message,
                              widgets.HBox([self.undo_button, self.learn_button, self.progress]),
                              self.table])
        learned = widgets.HBox([self.result, self.history_plot])
        self.legend = widgets.HTML(LEGEND, layout={"width": f"{MAP_PX}px"})
        left = widgets.VBox([self.caption, self.map, self.legend], layout={
            "min_width": f"{MAP_PX + 8}px", "flex": "0 0 auto"})
        super().__init__([self.status, scrubber, widgets.HBox([left, right]), learned])
        self.add_class("critique-widget")
        self._new_battle()
        self._show_history()

    # --- what the buttons do -------------------------------------------------------------
    def mark(self, target: int, good: bool) -> None:
        """Mark ``target`` good or bad for the picked decision (the good/bad buttons)."""
        if self._blocked():
            return None
        step, unit = self.slider.value, self.decision.value
        if unit is None:
            return self._say(f"no friendly unit decides at step {step}", error=True)
        try:
            outcome = self.critic.mark(step, unit, target, good)
        except ValueError as exc:
            return self._say(str(exc), error=True)
        self._say(f"step {step}, unit {unit} → {target}: {'good' if good else 'bad'} {outcome}")
        self._refresh()
        self._save_or_say()

    def click_map(self, unit: int) -> None:
        """A click on ``unit`` on the map: mark an enemy good or bad, or pick a friendly
        unit (module docstring; ``click_mode``)."""
        step = self.slider.value
        if self.click_mode.value != "pick" and unit >= SIDE:
            return self.mark(unit, self.click_mode.value == "good")
        if self.click_mode.value != "pick" and unit == self.decision.value:
            return self._say(f"unit {unit} cannot attack itself: it is the picked unit (a "
                             "friendly target is marked with the buttons beside it)",
                             error=True)
        if unit in self.critic.decisions(step):
            self.decision.value = unit
            return self._say(f"picked unit {unit} at step {step}")
        why = (f"unit {unit} is an enemy" if unit >= SIDE else
               f"unit {unit} is dead at step {step}")
        return self._say(f"{why}: it makes no decision to critique", error=True)

    def undo(self) -> None:
        """Undo the last mark (the undo button), and show the decision it changed."""
        if self._blocked():
            return None
        undone = self.critic.undo()
        if undone is None:
            return self._say("nothing to undo", error=True)
        self.slider.value = undone.step  # the frame and the decisions of that step
        if undone.unit in self.critic.decisions(undone.step):
            self.decision.value = undone.unit
        name = {True: "good", False: "bad", None: "no mark"}
        self._say(f"undone: step {undone.step}, unit {undone.unit} → {undone.target} back to "
                  f"{name[undone.now]} (was {name[undone.was]})")
        self._refresh()
        self._save_or_say()

    def learn(self) -> None:
        """Run the rest of one loop of Algorithm 1 in a background thread (the Learn button)."""
        if self._blocked():
            return None
        self.busy = True
        self.play.playing = False  # a running Play ignores disabled
        for control in self._controls():
            control.disabled = True
        self.progress.value, self.progress.layout.visibility = 0, "visible"
        self.progress.description = "learning"
        self._say("learning: practice battles, fits, validation battles …")
        self._thread = threading.Thread(target=self._learn, args=(time.perf_counter(),),
                                        daemon=True)
        self._thread.start()

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """Draw the frame once, at the end, for the changes made inside the block
        (several programmatic clicks); the handlers run as usual."""
        self._held = True
        try:
            yield
        finally:
            self._held = False
            self._refresh()

    def wait(self, timeout: float | None = None) -> None:
        """Block until a running Learn has finished; re-raise its error."""
        if self._thread is not None:
            self._thread.join(timeout)
        if self.error is not None:
            raise RuntimeError(f"Learn failed: {self.error}") from self.error

    def _learn(self, start: float) -> None:
        try:
            stage = len(self.session.history) + 1
            labels = self.critic.labels
            t0 = time.perf_counter()
            row = self.session.run_stage(self.critic.recording)
            t1 = time.perf_counter()
            self.progress.value, self.progress.description = 1, "next battle"
            self.label_log += [(stage, lb.step, lb.unit, lb.target, lb.good) for lb in labels]
            self.rng_state = dict(self.session.rng.bit_generator.state)
            recording = self.session.record_battle()
            t2 = time.perf_counter()
            self.critic.show(recording)
            t3 = time.perf_counter()
            self._new_battle()
            self._show_history(row)
            shown = time.perf_counter()
            self.progress.value, self.progress.description = 2, "saving"
            self.save()
            self.timings.append({"turnaround_s": shown - start, "learn_s": t1 - t0,
                                 "next_battle_s": t2 - t1, "draw_s": shown - t3,
                                 "record_s": (t0 - start) + (t3 - t2),
                                 "save_s": time.perf_counter() - shown})
            self.progress.value = 3
            self._say(f"stage {stage} learned in {shown - start:.1f} s: a new battle to critique")
        except Exception as exc:  # shown, and re-raised by wait()
            self.error = exc
            self._blocked()
        finally:
            self.busy = False
            self.progress.layout.visibility = "hidden"
            scrubbing = self._scrubbing()
            for control in self._controls():  # after a failure, only scrubbing goes on
                control.disabled = self.error is not None and control not in scrubbing

    def _controls(self) -> list[widgets.DOMWidget]:
        """What a click could change during Learn: marks, undo, Learn and the scrubbing."""
        return [self.learn_button, self.undo_button, *self.good_buttons, *self.bad_buttons,
                self.click_mode, *self._scrubbing()]

    def _scrubbing(self) -> list[widgets.DOMWidget]:
        return [self.slider, self.play, self.back_button, self.forward_button, self.decision,
                *self.map_buttons]

    def _blocked(self) -> bool:
        """Say why a click cannot act now (Learn running, or failed); whether it cannot."""
        if self.error is not None:
            self._say(f"Learn failed ({self.error}); this widget has stopped. The folder "
                      "holds the session as it was before that Learn: continue with ",
                      error=True, code=f"resume({str(self.folder.path)!r})")
        elif self.busy:
            self._say("learning: wait for the next battle", error=True)
        return self.error is not None or self.busy

    # --- state and saving ----------------------------------------------------------------
    def record(self) -> SessionRecord:
        """The session as a ``SessionRecord`` (what ``save`` writes)."""
        s = self.session
        return SessionRecord(s.settings, s.theta, s.best_value, s.best_theta, s.history,
                             s.candidates, s.critiques, s.trajectories, self.rng_state,
                             self.critic.labels, self.label_log, self.critic.undo_log,
                             self._battle)

    def save(self) -> Path:
        """Save the session to its folder (a new version; ``critique.sessions``)."""
        return self.folder.save(self.record())

    def _save_or_say(self) -> None:
        """``save``, and say in red when it fails (the change stays on screen, unsaved;
        ``save_error`` holds the error until a save succeeds)."""
        try:
            self.save()
        except (OSError, ValueError) as exc:
            self.save_error = exc
            self._say(f"not saved ({exc}); the change is on screen only", error=True)
        else:
            self.save_error = None

    def _recording(self) -> SimulationResult:
        recording = self.critic.recording
        assert recording is not None, "__init__ and Learn keep a battle on screen"
        return recording

    # --- drawing -------------------------------------------------------------------------
    def _say(self, text: str, error: bool = False, code: str = "") -> None:
        """Show ``text`` (escaped: it may quote an error) and then ``code`` as code."""
        colour = "#b00020" if error else "#1b5e20"
        shown = html.escape(text, quote=False) + (f"<code>{html.escape(code, quote=False)}</code>"
                                                  if code else "")
        self.message.value = f"<span style='color:{colour}'>{shown}</span>"

    def _nudge(self, delta: int) -> None:
        self.slider.value = int(np.clip(self.slider.value + delta, 0, self.slider.max))

    def _new_battle(self) -> None:
        self._battle = battle_sha256(self._recording())  # saved with it, checked by resume
        steps = self.critic.steps
        self._updating = True
        self.slider.value = 0
        self.slider.max = self.play.max = steps - 1
        self._updating = False
        self._on_step()

    def _on_step(self) -> None:
        if self._updating:
            return
        step, unit = self.slider.value, self.decision.value
        units = self.critic.decisions(step)
        self._updating = True
        self.decision.options = [(f"unit {u}", u) for u in units]
        self.decision.value = unit if unit in units else (units[0] if units else None)
        self._updating = False
        self._refresh()

    def _refresh(self) -> None:
        if self._updating:
            return
        step, unit = self.slider.value, self.decision.value
        state = self._recording().state(0, step)
        marks = self.critic.marks(step, unit) if unit is not None else {}
        legal = self.critic.legal(step, unit) if unit is not None else np.zeros(2 * SIDE, bool)
        chosen = self.critic.agent_action(step, unit) if unit is not None else None
        for k in range(2 * SIDE):
            self.target_names[k].value = target_line(state, k, bool(legal[k]), chosen)
            self.good_buttons[k].button_style = "success" if marks.get(k) is True else ""
            self.bad_buttons[k].button_style = "danger" if marks.get(k) is False else ""
        if not self._held:
            title = self.map.show(self._recording(), step, unit, marks, chosen, legal)
            self.caption.value = f"<b>step {step} of {self.critic.steps - 1}</b>: {title}"
        self.table.value = label_table(self.critic.labels, self.critic.n_labels)
        self.status.value = status_line(self.session, self.folder.path)

    def _show_history(self, row: dict[str, Any] | None = None) -> None:
        frame = self.session.frame()
        if row is not None:
            self.result.value = stage_result(row)
        if frame.empty:
            self.result.value = "no stage learned yet: give labels, then click Learn"
            return
        self.history_plot.value = draw_history(frame)


def new_session(path: str | Path, settings: TeachSettings | None = None, *,
                seed: int = 0) -> CritiqueWidget:
    """Start a session in the new folder ``path`` and save it (the first battle on screen).

    Raises:
        ValueError: if ``path`` already holds a session (``resume`` it) or what is left
            of one (``SessionFolder.check_writable``), the system has no critique stage
            (``"rl"``), or ``settings.map`` is not a map's name; nothing is written.
    """
    settings = settings or TeachSettings()
    if settings.system == "rl":
        raise ValueError("settings.system: 'rl' has no critique stage to show a person")
    folder = SessionFolder(path)
    if folder.exists():
        raise ValueError(f"{path}: already holds a session; resume(path) continues it")
    folder.check_writable(settings)
    critic = HumanCritic()
    session = TeachingSession(settings, critic, rng=np.random.default_rng(seed))
    rng_state = dict(session.rng.bit_generator.state)
    critic.show(session.record_battle())
    widget = CritiqueWidget(session, folder, rng_state)
    widget.save()
    return widget


def resume(path: str | Path, settings: TeachSettings | None = None, *,
           drop_labels: bool = False) -> CritiqueWidget:
    """Continue the session saved in ``path``: the same battle on screen, with its labels.

    The battle is recorded again from the saved random state and checked against the
    saved SHA-256 (``critique.sessions``): after a change of the simulator, features or
    policy code it is another battle, and its labels would mean other decisions.

    Args:
        path: the session folder.
        settings: if given, the settings the caller expects; the session keeps its saved
            ones, so a difference is an error rather than a silent choice.
        drop_labels: continue without the labels of the battle on screen (``C`` keeps
            every label of the stages learned), when that battle is no longer the same.

    Raises:
        ValueError: naming the file, if the folder is damaged; naming the fields, if
            ``settings`` differs from the saved settings; if the battle recorded again
            is not the saved one and it has labels, unless ``drop_labels`` (nothing is
            written).
    """
    folder = SessionFolder(path)
    record = folder.load()
    if settings is not None and settings != record.settings:
        saved, given = dataclasses.asdict(record.settings), dataclasses.asdict(settings)
        diff = "; ".join(f"{k}: saved {saved[k]!r}, given {given[k]!r}" for k in saved
                         if saved[k] != given[k])
        raise ValueError(f"{folder.path}: the session was saved with other settings ({diff}); "
                         "resume(path) continues it with its own, new_session(another "
                         "folder, settings) starts a new one")
    critic = HumanCritic()
    session = TeachingSession(record.settings, critic, rng=record.rng(),
                              theta=record.theta, critiques=record.critiques,
                              trajectories=record.trajectories, history=record.history,
                              candidates=record.candidates,
                              best_value=record.best_value, best_theta=record.best_theta)
    recording = session.record_battle()
    labels, undo_log = ([], []) if drop_labels else (record.labels, record.undo_log)
    if ((labels or undo_log) and record.battle is not None
            and battle_sha256(recording) != record.battle):  # an undo log replays marks too
        raise ValueError(f"{folder.path}: the battle on screen, recorded again, is not the "
                         "one its labels were given to (the simulator, the features or the "
                         "policy code changed since it was saved?); resume(path, "
                         f"drop_labels=True) continues without its {len(labels)} label(s) "
                         "and their undo")
    try:
        critic.show(recording, labels, undo_log)
    except ValueError as exc:
        raise ValueError(f"{folder.path}: the saved labels do not fit the battle ({exc}); "
                         "resume(path, drop_labels=True) continues without them") from exc
    return CritiqueWidget(session, folder, record.rng_state, record.label_log)


def teach_scripted(widget: CritiqueWidget, user: Any, rng: np.random.Generator,
                   stages: int = 1) -> list[list[Label]]:
    """``stages`` loops in which ``user`` (a ``SimulatedUser``) clicks its labels, then Learn.

    The labels go through the widget's own controls (slider, decision, good/bad
    buttons, Learn), exactly as a person's clicks do; ``rng`` is the user's own.

    Returns:
        The labels given in each stage.
    """
    given = []
    for _ in range(stages):
        recording = widget._recording()
        critiques = user.critique(recording, rng=rng,
                                  labels_so_far=widget.session.critiques.n_labels)
        labels = decision_labels(critiques, recording)
        with widget.held():
            for label in labels:
                widget.slider.value = label.step
                widget.decision.value = label.unit
                buttons = widget.good_buttons if label.good else widget.bad_buttons
                buttons[label.target].click()
        if widget.save_error is not None:
            raise RuntimeError(f"teach_scripted: a label was not saved ({widget.save_error})"
                               ) from widget.save_error
        widget.learn_button.click()
        widget.wait()
        given.append(labels)
    return given
