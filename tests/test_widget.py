"""The critique widget without a browser: its buttons driven programmatically."""

import shutil

import numpy as np
import pytest

from critique.critics import SimulatedUser
from critique.human import Label
from critique.sessions import load_session
from critique.teach import TeachSettings
from critique.widget import new_session, resume, teach_scripted

SMALL = TeachSettings(practice_episodes=2, n_eval=2, lambdas=(0.0, 0.5, 1.0), fit_max_iter=20)


@pytest.fixture
def widget(tmp_path):
    return new_session(tmp_path / "s", SMALL, seed=0)


def _pick(w, step, unit):
    w.slider.value = step
    w.decision.value = unit


def test_a_new_session_is_saved_with_its_battle_on_screen(widget, tmp_path):
    record = load_session(tmp_path / "s")
    assert record.labels == [] and record.history == []
    assert widget.slider.max == widget.critic.steps - 1
    assert [v for _, v in widget.decision.options] == widget.critic.decisions(0)
    with pytest.raises(ValueError, match="already holds a session"):
        new_session(tmp_path / "s", SMALL)
    with pytest.raises(ValueError, match="'rl' has no critique stage"):
        new_session(tmp_path / "t", TeachSettings(system="rl"))


def test_buttons_mark_unmark_move_and_every_change_is_saved(widget, tmp_path):
    _pick(widget, 2, 1)
    widget.good_buttons[7].click()
    assert load_session(tmp_path / "s").labels == [Label(2, 1, 7, True)]
    assert widget.good_buttons[7].button_style == "success"
    widget.bad_buttons[7].click()  # moves the label
    assert load_session(tmp_path / "s").labels == [Label(2, 1, 7, False)]
    assert widget.good_buttons[7].button_style == "" and "moved" in widget.message.value
    widget.bad_buttons[7].click()  # the same mark again removes it
    assert load_session(tmp_path / "s").labels == []
    assert "0 label(s)" in widget.table.value


def test_an_illegal_target_says_why_and_is_not_marked(widget, tmp_path):
    _pick(widget, 0, 3)
    widget.good_buttons[3].click()
    assert "unit 3 cannot attack itself" in widget.message.value
    assert widget.critic.labels == [] and load_session(tmp_path / "s").labels == []


def test_undo_button(widget, tmp_path):
    _pick(widget, 0, 0)
    widget.good_buttons[6].click()
    widget.bad_buttons[8].click()
    widget.undo_button.click()
    assert load_session(tmp_path / "s").labels == [Label(0, 0, 6, True)]
    assert "<td>6</td><td>good</td>" in widget.table.value
    widget.undo_button.click()
    widget.undo_button.click()
    assert "nothing to undo" in widget.message.value


def test_scrubbing_lists_the_decisions_of_the_frame(widget):
    widget.forward_button.click()
    widget.forward_button.click()
    widget.back_button.click()
    assert widget.slider.value == 1
    assert [v for _, v in widget.decision.options] == widget.critic.decisions(1)
    widget.slider.value = widget.slider.max
    assert [v for _, v in widget.decision.options] == widget.critic.decisions(widget.slider.max)


def test_learn_runs_one_loop_and_shows_the_next_battle(widget, tmp_path):
    _pick(widget, 1, 2)
    widget.good_buttons[8].click()
    widget.bad_buttons[5].click()
    features = widget.critic.recording.trajectories.features[widget.critic.row(1, 2)]
    first = widget.critic.recording
    widget.learn_button.click()
    widget.wait()
    assert widget.critic.recording is not first and widget.critic.labels == []
    record = load_session(tmp_path / "s")
    assert len(record.history) == 1 and record.history[0]["labels"] == 2
    assert record.label_log == [(1, 1, 2, 5, False), (1, 1, 2, 8, True)]
    np.testing.assert_array_equal(record.critiques.features[0], features)
    assert record.critiques.plus[0, 8] and record.critiques.minus[0, 5]
    assert len(record.trajectories) == SMALL.practice_episodes
    assert "validated value" in widget.result.value and widget.history_plot.value
    assert len(widget.timings) == 1 and not widget.learn_button.disabled
    assert not any(c.disabled for c in widget._controls()), "every control works again"


def test_supervised_learn_has_no_practice(tmp_path):
    w = new_session(tmp_path / "s", TeachSettings(system="supervised", n_eval=2), seed=1)
    _pick(w, 0, 0)
    w.good_buttons[7].click()
    w.learn_button.click()
    w.wait()
    record = load_session(tmp_path / "s")
    assert record.history[0]["lambda"] == 0.0 and len(record.trajectories) == 0


def test_resume_continues_exactly(widget, tmp_path):
    _pick(widget, 0, 1)
    widget.good_buttons[9].click()
    shutil.copytree(tmp_path / "s", tmp_path / "copy")
    again = resume(tmp_path / "copy")
    assert again.critic.labels == [Label(0, 1, 9, True)]
    np.testing.assert_array_equal(again.critic.recording.trajectories.features,
                                  widget.critic.recording.trajectories.features)
    for w in (widget, again):
        w.learn_button.click()
        w.wait()
    np.testing.assert_array_equal(again.session.theta, widget.session.theta)
    assert again.session.history[0]["value"] == widget.session.history[0]["value"]


def test_resume_of_a_damaged_folder_names_the_file_and_writes_nothing(widget, tmp_path):
    version = tmp_path / "s" / (tmp_path / "s" / "CURRENT").read_text().strip()
    (version / "session.json").write_text("{}")
    before = {p: p.read_bytes() for p in (tmp_path / "s").rglob("*") if p.is_file()}
    with pytest.raises(ValueError, match=r"session\.json: damaged"):
        resume(tmp_path / "s")
    assert {p: p.read_bytes() for p in (tmp_path / "s").rglob("*") if p.is_file()} == before


def test_a_failed_learn_is_shown_and_leaves_the_saved_session(widget, tmp_path, monkeypatch):
    _pick(widget, 0, 0)
    widget.good_buttons[7].click()

    def broken():
        raise ValueError("no fit")

    monkeypatch.setattr(widget.session, "select", broken)
    widget.learn_button.click()
    with pytest.raises(RuntimeError, match="Learn failed: no fit"):
        widget.wait()
    assert "Learn failed" in widget.message.value and widget.learn_button.disabled
    widget.good_buttons[6].click()
    record = load_session(tmp_path / "s")
    assert record.history == [] and record.labels == [Label(0, 0, 7, True)]


def test_a_scripted_user_labels_through_the_buttons(widget, tmp_path):
    user = SimulatedUser(look_rate=0.1)
    expected = user.critique(widget.critic.recording, rng=np.random.default_rng(7))
    given = teach_scripted(widget, user, np.random.default_rng(7), stages=1)
    assert len(given[0]) == expected.n_labels
    assert load_session(tmp_path / "s").critiques == expected


def test_the_map_has_a_button_on_every_units_tile(widget):
    from matplotlib.figure import Figure

    from critique.battle.render import draw_frame
    from critique.widget import CROP, MAP_PX

    for step in (0, widget.critic.steps // 2, widget.critic.steps - 1):
        widget.slider.value = step
        state = widget.critic.recording.state(0, step)
        ax = Figure(figsize=(MAP_PX / 80, MAP_PX / 80), dpi=80).add_axes((0, 0, 1, 1))
        draw_frame(widget.critic.recording, step, ax, crop=CROP, square=True, ticks=False)
        n = int(widget.map.layout.grid_template_columns.split("(")[1].split(",")[0])
        shown = 0
        for k, button in enumerate(widget.map_buttons):
            if button.layout.display == "none":
                assert not state.alive[0, k], "every living unit has its button"
                continue
            row, col = (int(v) for v in button.layout.grid_area.split(" / ")[:2])
            x, y = ax.transData.transform(state.pos[0, k])  # pixels, y upwards
            cell = MAP_PX / n
            assert (col - 1) * cell <= x <= col * cell
            assert (row - 1) * cell <= MAP_PX - y <= row * cell
            shown += 1
        assert shown >= state.alive[0].sum()


def test_map_clicks_mark_pick_and_say_why(widget, tmp_path):
    _pick(widget, 3, 1)
    widget.map_buttons[7].click()  # "mark good" by default
    assert load_session(tmp_path / "s").labels == [Label(3, 1, 7, True)]
    widget.click_mode.value = "bad"
    widget.map_buttons[7].click()  # moves it, as the per-target buttons do
    assert widget.critic.labels == [Label(3, 1, 7, False)] and "moved" in widget.message.value
    widget.map_buttons[1].click()
    assert "unit 1 cannot attack itself" in widget.message.value
    assert widget.critic.labels == [Label(3, 1, 7, False)]
    widget.click_mode.value = "pick"
    widget.map_buttons[2].click()
    assert widget.decision.value == 2
    widget.map_buttons[6].click()
    assert "unit 6 is an enemy" in widget.message.value and widget.decision.value == 2


def test_a_click_on_a_dead_unit_on_the_map_says_why(widget):
    last = widget.critic.steps - 1
    state = widget.critic.recording.state(0, last)
    dead = [k for k in range(10) if not state.alive[0, k]]
    assert dead, "someone has died by the last decision"
    widget.slider.value = last
    widget.map_buttons[dead[0]].click()
    assert f"unit {dead[0]} is dead at step {last}" in widget.message.value
    assert widget.critic.labels == []


def test_resume_restores_the_undo_of_the_labels_on_screen(widget, tmp_path):
    _pick(widget, 0, 0)
    widget.good_buttons[6].click()
    widget.bad_buttons[6].click()
    widget.good_buttons[8].click()
    again = resume(tmp_path / "s")
    assert again.critic.labels == [Label(0, 0, 6, False), Label(0, 0, 8, True)]
    again.undo_button.click()
    again.undo_button.click()
    assert load_session(tmp_path / "s").labels == [Label(0, 0, 6, True)]
    again.learn_button.click()
    again.wait()
    assert load_session(tmp_path / "s").undo_log == []  # the next battle: nothing to undo


def test_every_public_name_is_still_importable_from_critique_widget():
    import critique.widget
    from critique import widget_view

    for name in (*critique.widget.__all__, "CROP", "MAP_PX"):
        assert getattr(critique.widget, name) is not None, name
    assert (critique.widget.CROP, critique.widget.MAP_PX) == (widget_view.CROP,
                                                              widget_view.MAP_PX)


def test_the_grid_is_a_grid_of_the_frame_and_one_button_per_unit():
    from critique.widget_view import MapGrid

    clicked = []
    grid = MapGrid(clicked.append)
    assert grid.children == (grid.frame, *grid.buttons)
    assert "critique-map" in grid._dom_classes
    assert "critique-frame" in grid.frame._dom_classes
    grid.buttons[3].click()
    grid.buttons[8].click()
    assert clicked == [3, 8]
    assert "critique-map-unit-8" in grid.buttons[8]._dom_classes


def test_the_widget_shows_the_maps_frame_and_its_title(widget):
    _pick(widget, 2, 1)
    assert widget.frame is widget.map.frame and widget.map_buttons == widget.map.buttons
    before = bytes(widget.frame.value)
    widget.good_buttons[7].click()  # a green ring on unit 7
    assert bytes(widget.frame.value) != before
    assert widget.caption.value.startswith(f"<b>step 2 of {widget.critic.steps - 1}</b>: cycle")


def test_the_text_of_targets_and_labels():
    from critique.battle import MAP1, start
    from critique.widget_view import label_table, target_line

    state = start(MAP1, [np.random.default_rng(0)])
    assert target_line(state, 6, True, 6) == "unit 6 (enemy, 60/60 HP) ← chosen"
    assert target_line(state, 1, False, 6) == ("<span style='color:#999'>unit 1 (friend, "
                                               "60/60 HP): illegal</span>")
    table = label_table([Label(0, 1, 7, True), Label(3, 2, 5, False)], 2)
    assert table.startswith("<b>2 label(s) on this battle</b>")
    assert "<tr><td>3</td><td>2</td><td>5</td><td>bad</td></tr>" in table


def test_a_map_click_on_a_friendly_unit_picks_it_and_never_labels_friendly_fire(widget,
                                                                                 tmp_path):
    _pick(widget, 0, 0)
    assert 2 in widget.critic.decisions(0) and widget.critic.legal(0, 0)[2]
    widget.map_buttons[2].click()  # "mark good": on a friend, it picks
    assert widget.decision.value == 2 and "picked unit 2" in widget.message.value
    widget.map_buttons[2].click()
    assert "unit 2 cannot attack itself: it is the picked unit" in widget.message.value
    widget.click_mode.value = "bad"
    widget.map_buttons[0].click()
    assert widget.decision.value == 0
    assert widget.critic.labels == [] and load_session(tmp_path / "s").labels == []
    widget.good_buttons[2].click()  # a friendly target: by its button only
    assert widget.critic.labels == [Label(0, 0, 2, True)]
    assert "green / red ring" in widget.legend.value


def test_after_a_failed_learn_every_click_repeats_the_error_and_scrubbing_goes_on(
        widget, tmp_path, monkeypatch):
    monkeypatch.setattr(widget.session, "select", lambda: 1 / 0)
    widget.learn_button.click()
    with pytest.raises(RuntimeError, match="Learn failed"):
        widget.wait()
    for click in (widget.good_buttons[7].click, widget.undo_button.click,
                  widget.learn_button.click, lambda: widget.map_buttons[7].click()):
        widget.message.value = ""
        click()
        assert "Learn failed (division by zero)" in widget.message.value
        assert f"resume({str(tmp_path / 's')!r})" in widget.message.value
    assert widget.good_buttons[7].disabled and widget.learn_button.disabled
    assert not any(c.disabled for c in widget._scrubbing()), "scrubbing goes on"
    assert widget.undo_button.disabled and widget.click_mode.disabled
    widget.forward_button.click()
    assert widget.slider.value == 1


def test_the_controls_wait_while_learn_runs(widget, monkeypatch):
    seen = {}
    widget.play.playing = True  # a running Play would scrub on through the Learn

    def select():
        seen.update({name: getattr(widget, name).disabled for name in (
            "slider", "play", "back_button", "forward_button", "decision", "click_mode",
            "undo_button", "learn_button")})
        seen.update({f"map {k}": b.disabled for k, b in enumerate(widget.map_buttons)})
        seen.update({f"good {k}": b.disabled for k, b in enumerate(widget.good_buttons)})
        seen["play stopped"] = not widget.play.playing
        raise ValueError("stop here")

    monkeypatch.setattr(widget.session, "select", select)
    widget.learn_button.click()
    with pytest.raises(RuntimeError):
        widget.wait()
    assert seen and all(seen.values()), seen


def test_a_save_that_fails_is_said_and_a_second_widget_cannot_overwrite(widget, tmp_path,
                                                                        monkeypatch):
    other = resume(tmp_path / "s")
    _pick(other, 0, 0)
    other.good_buttons[6].click()  # the other widget saves first
    _pick(widget, 0, 0)
    widget.good_buttons[7].click()
    assert "not saved" in widget.message.value and "another writer" in widget.message.value
    assert widget.critic.labels == [Label(0, 0, 7, True)]  # on screen only
    assert load_session(tmp_path / "s").labels == [Label(0, 0, 6, True)]

    def full(record):
        raise OSError("disk full")

    monkeypatch.setattr(other.folder, "save", full)
    other.good_buttons[8].click()
    assert "not saved (disk full)" in other.message.value


def test_undo_says_what_it_undid_and_shows_its_step(widget):
    _pick(widget, 2, 1)
    widget.good_buttons[7].click()
    widget.bad_buttons[7].click()  # moved to bad
    _pick(widget, 5, 0)
    widget.undo_button.click()
    assert (widget.slider.value, widget.decision.value) == (2, 1)
    assert "undone: step 2, unit 1 → 7 back to good (was bad)" in widget.message.value
    widget.undo_button.click()
    assert "undone: step 2, unit 1 → 7 back to no mark (was good)" in widget.message.value


def test_new_session_writes_nothing_where_it_may_not(tmp_path):
    from critique.battle import MAP1

    with pytest.raises(ValueError, match=r"settings\.map"):
        new_session(tmp_path / "object", TeachSettings(map=MAP1))
    assert not (tmp_path / "object").exists()
    w = new_session(tmp_path / "s", SMALL)
    (tmp_path / "s" / "CURRENT").unlink()  # what is left of a session
    before = {p: p.read_bytes() for p in (tmp_path / "s").rglob("*") if p.is_file()}
    with pytest.raises(ValueError, match="but no CURRENT pointer"):
        new_session(tmp_path / "s", SMALL)
    assert {p: p.read_bytes() for p in (tmp_path / "s").rglob("*") if p.is_file()} == before
    assert w.folder.path == tmp_path / "s"


def test_resume_with_other_settings_names_the_fields(widget, tmp_path):
    from dataclasses import replace

    assert resume(tmp_path / "s", SMALL).session.settings == SMALL
    with pytest.raises(ValueError, match=r"saved with other settings \(map: saved 'map1', "
                                         r"given 'map2'; n_eval: saved 2, given 5\)"):
        resume(tmp_path / "s", replace(SMALL, map="map2", n_eval=5))


def test_a_stage_that_kept_no_candidate_says_so():
    from critique.widget_view import stage_result

    line = stage_result({"stage": 3, "lambda": float("nan"), "value": float("nan"),
                         "best_value": 12.34})
    assert "no candidate kept the critiques" in line and "nan" not in line
    assert "best so far 12.3" in line


def test_resume_refuses_labels_on_a_battle_that_is_no_longer_the_saved_one(widget, tmp_path):
    from tests.helpers import edit_saved_state

    _pick(widget, 0, 1)
    widget.good_buttons[9].click()
    version = tmp_path / "s" / (tmp_path / "s" / "CURRENT").read_text().strip()
    assert load_session(tmp_path / "s").battle == widget._battle
    edit_saved_state(version, lambda state: state.__setitem__("battle_sha256", "0" * 64))
    with pytest.raises(ValueError, match=r"is not the one its labels were given to .* "
                                         r"drop_labels=True\) continues without its 1 label"):
        resume(tmp_path / "s")
    again = resume(tmp_path / "s", drop_labels=True)
    assert again.critic.labels == [] and again.session.critiques == widget.session.critiques


def test_resume_refuses_an_undo_log_on_another_battle_even_without_labels(widget, tmp_path):
    from tests.helpers import edit_saved_state

    _pick(widget, 0, 1)
    widget.good_buttons[9].click()
    widget.good_buttons[9].click()  # removed again: no label, but undo would bring it back
    assert widget.critic.labels == [] and widget.critic.undo_log
    version = tmp_path / "s" / (tmp_path / "s" / "CURRENT").read_text().strip()

    def another_battle(state):  # the state a changed simulator would draw another battle from
        state["rng_state"]["state"]["state"] += 1

    edit_saved_state(version, another_battle)
    with pytest.raises(ValueError, match="is not the one its labels were given to"):
        resume(tmp_path / "s")
    again = resume(tmp_path / "s", drop_labels=True)
    assert again.critic.undo_log == [] and not again.critic.undo()


def test_messages_are_escaped_and_a_failed_save_stops_a_scripted_user(widget, monkeypatch):
    widget._say("a <b>bold</b> claim & more")
    assert "&lt;b&gt;bold&lt;/b&gt; claim &amp; more" in widget.message.value

    def full(record):
        raise OSError("disk full")

    monkeypatch.setattr(widget.folder, "save", full)
    with pytest.raises(RuntimeError, match=r"teach_scripted: a label was not saved \(disk full"):
        teach_scripted(widget, SimulatedUser(look_rate=0.5), np.random.default_rng(7))
