"""Session folders: round trip, atomic as a set, hard links, and damage named by file."""

import dataclasses
import hashlib
import json
import os
import shutil

import numpy as np
import pytest

from critique.battle import simulate
from critique.data import TrajectorySet
from critique.human import Label
from critique.sessions import (
    SESSION_SCHEMA,
    SessionFolder,
    SessionRecord,
    battle_sha256,
    load_session,
    save_session,
)
from critique.teach import TeachSettings
from critique.usermodel import UserModel
from tests.helpers import edit_saved_state, random_critiques


@pytest.fixture(scope="module")
def trajectories():
    return simulate(np.zeros(27), "map1", 2, np.random.default_rng(0)).trajectories


def _record(trajectories, seed=0):
    rng = np.random.default_rng(seed)
    settings = TeachSettings(system="supervised", practice_episodes=3, lambdas=(0.0, 0.25),
                             user_model=UserModel(0.1, 0.0, 0.4))
    return SessionRecord(
        settings=settings, theta=rng.normal(size=27), best_value=-np.inf, best_theta=None,
        history=[{"stage": 1, "value": 1.5, "critique_loss_before": float("nan"),
                  "fits": np.int64(2)}],
        candidates=[{"stage": 1, "lambda": 0.0, "value": np.float64(1.5)}],
        critiques=random_critiques(rng, M=4, A=10, d=27), trajectories=trajectories,
        rng_state=rng.bit_generator.state, labels=[Label(3, 1, 7, True), Label(4, 0, 9, False)],
        label_log=[(1, 0, 2, 6, True)],
        undo_log=[Label(3, 1, 7, False), Label(3, 1, 7, True), Label(4, 0, 9, False)])


def _snapshot(folder):
    return {p: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_round_trip(tmp_path, trajectories):
    record = _record(trajectories)
    save_session(tmp_path / "s", record)
    back = load_session(tmp_path / "s")
    assert back.settings == record.settings
    np.testing.assert_array_equal(back.theta, record.theta)
    assert back.best_value == -np.inf and back.best_theta is None
    assert back.critiques == record.critiques and back.trajectories == record.trajectories
    assert back.labels == record.labels and back.label_log == record.label_log
    assert back.undo_log == record.undo_log
    assert back.history[0]["fits"] == 2 and back.candidates == record.candidates
    assert np.isnan(back.history[0]["critique_loss_before"])
    assert back.rng().random() == record.rng().random()


def test_saved_critiques_load_with_critique_set_load(tmp_path, trajectories):
    from critique.data import CritiqueSet

    record = _record(trajectories)
    version = save_session(tmp_path / "s", record)
    assert CritiqueSet.load(version / "critiques.npz") == record.critiques


def test_a_new_version_replaces_the_old_and_links_unchanged_data(tmp_path, trajectories):
    folder = SessionFolder(tmp_path / "s")
    record = _record(trajectories)
    first = folder.save(record)
    inode = os.stat(first / "trajectories-0001.npz").st_ino
    record.labels = [Label(5, 2, 8, True)]
    second = folder.save(record)
    assert not first.exists() and (tmp_path / "s" / "CURRENT").read_text() == second.name + "\n"
    assert os.stat(second / "trajectories-0001.npz").st_ino == inode, "unchanged data is linked"
    assert load_session(tmp_path / "s").labels == [Label(5, 2, 8, True)]


def test_a_save_that_fails_midway_leaves_the_previous_version(tmp_path, trajectories,
                                                              monkeypatch):
    folder = SessionFolder(tmp_path / "s")
    record = _record(trajectories)
    folder.save(record)
    changed = _record(trajectories, seed=1)

    def broken(self, path):
        raise OSError("disk full")

    monkeypatch.setattr(type(changed.critiques), "save", broken)  # new C, so it is written
    with pytest.raises(OSError, match="disk full"):
        folder.save(changed)
    back = load_session(tmp_path / "s")
    np.testing.assert_array_equal(back.theta, record.theta)
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["CURRENT", "v000001"]
    monkeypatch.undo()  # the failed version left no trace: the next one is v000002
    folder.save(changed)
    assert sorted(p.name for p in (tmp_path / "s").iterdir() if p.is_dir()) == ["v000002"]


def _damage_cases(version):
    return {
        "CURRENT": lambda: (version.parent / "CURRENT").write_text("../etc\n"),
        "manifest.json": lambda: (version / "manifest.json").write_text("{"),
        "critiques.npz": lambda: (version / "critiques.npz").write_bytes(
            (version / "critiques.npz").read_bytes()[:-7] + b"garbage"),
        "trajectories-0001.npz": lambda: (version / "trajectories-0001.npz").unlink(),
    }


@pytest.mark.parametrize("name", ["CURRENT", "manifest.json", "critiques.npz",
                                  "trajectories-0001.npz"])
def test_a_damaged_folder_names_the_file_and_is_not_written(tmp_path, trajectories, name):
    version = save_session(tmp_path / "s", _record(trajectories))
    _damage_cases(version)[name]()
    before = _snapshot(tmp_path / "s")
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        load_session(tmp_path / "s")
    assert _snapshot(tmp_path / "s") == before


def test_session_json_with_a_matching_checksum_but_bad_content_is_named(tmp_path, trajectories):
    import hashlib

    version = save_session(tmp_path / "s", _record(trajectories))
    state = json.loads((version / "session.json").read_text())
    del state["rng_state"]
    text = json.dumps(state)
    (version / "session.json").write_text(text)
    manifest = json.loads((version / "manifest.json").read_text())
    manifest["files"]["session.json"] = {"bytes": len(text),
                                         "sha256": hashlib.sha256(text.encode()).hexdigest()}
    (version / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"session\.json: damaged \(missing field.*rng_state"):
        load_session(tmp_path / "s")


def test_no_session_and_an_unnamed_map_are_errors(tmp_path, trajectories):
    with pytest.raises(ValueError, match="no such session folder"):
        load_session(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="CURRENT: missing"):
        load_session(tmp_path / "empty")
    from critique.battle import MAP1

    record = _record(trajectories)
    record.settings = TeachSettings(map=MAP1)
    with pytest.raises(ValueError, match=r"settings\.map"):
        save_session(tmp_path / "s", record)


def as_old_schema(version, schema):
    """Rewrite the saved ``version`` (of one chunk of T, or none) as a folder of schema
    version ``schema`` (1 or 2) wrote it: T in one ``trajectories.npz``."""
    state = json.loads((version / "session.json").read_text())
    state["schema_version"] = schema
    if schema == 1:
        del state["undo_log"]
    manifest = json.loads((version / "manifest.json").read_text())
    chunks = manifest.pop("trajectories")
    if chunks:
        (version / "trajectories-0001.npz").rename(version / "trajectories.npz")
        manifest["files"]["trajectories.npz"] = manifest["files"].pop("trajectories-0001.npz")
    else:
        empty = TrajectorySet.empty(10, 27)
        empty.save(version / "trajectories.npz")
        manifest["files"]["trajectories.npz"] = _entry((version / "trajectories.npz").read_bytes())
    assert chunks in ([], ["trajectories-0001.npz"])
    _rewrite_state(version, state, manifest, schema)
    return state, manifest


def _entry(data):
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _rewrite_state(version, state, manifest, schema):
    text = json.dumps(state).encode()
    (version / "session.json").write_bytes(text)
    manifest["schema_version"] = schema
    manifest["files"]["session.json"] = _entry(text)
    (version / "manifest.json").write_text(json.dumps(manifest))


def test_a_folder_of_schema_version_1_loads_without_an_undo_log(tmp_path, trajectories):
    version = save_session(tmp_path / "s", _record(trajectories))
    state, manifest = as_old_schema(version, 1)
    back = load_session(tmp_path / "s")
    assert back.undo_log is None and back.labels == [Label(3, 1, 7, True), Label(4, 0, 9, False)]
    del state["labels"]
    state["schema_version"] = 2
    _rewrite_state(version, state, manifest, 2)
    with pytest.raises(ValueError, match=r"session.json: damaged \(missing field\(s\) "
                                         r"\['labels', 'undo_log'\]"):
        load_session(tmp_path / "s")


@pytest.fixture(scope="module")
def more():
    return simulate(np.ones(27), "map1", 1, np.random.default_rng(1)).trajectories


def _chunks(version):
    return json.loads((version / "manifest.json").read_text())["trajectories"]


def test_a_save_after_a_stage_writes_only_the_new_trajectories(tmp_path, trajectories, more):
    folder = SessionFolder(tmp_path / "s")
    record = _record(trajectories)
    first = folder.save(record)
    inode = os.stat(first / "trajectories-0001.npz").st_ino
    record.trajectories = TrajectorySet.concat([trajectories, more])  # a new T, as a stage makes
    second = folder.save(record)
    assert _chunks(second) == ["trajectories-0001.npz", "trajectories-0002.npz"]
    assert os.stat(second / "trajectories-0001.npz").st_ino == inode
    assert TrajectorySet.load(second / "trajectories-0002.npz") == more
    assert load_session(tmp_path / "s").trajectories == record.trajectories
    assert load_session(tmp_path / "s").trajectories.has_steps  # every chunk keeps them
    inodes = [os.stat(second / name).st_ino for name in _chunks(second)]
    record.labels = []
    third = folder.save(record)  # a label click: no chunk written
    assert [os.stat(third / name).st_ino for name in _chunks(third)] == inodes
    again = SessionFolder(tmp_path / "s")  # a resumed session links what it read
    record = again.load()
    record.trajectories = TrajectorySet.concat([record.trajectories, trajectories])
    fourth = again.save(record)
    assert [os.stat(fourth / name).st_ino for name in _chunks(fourth)][:2] == inodes
    assert TrajectorySet.load(fourth / "trajectories-0003.npz") == trajectories
    assert load_session(tmp_path / "s").trajectories == record.trajectories


def test_a_t_that_does_not_begin_with_the_saved_one_is_written_again(tmp_path, trajectories,
                                                                     more):
    folder = SessionFolder(tmp_path / "s")
    record = _record(trajectories)
    folder.save(record)
    record.trajectories = TrajectorySet.concat([more, trajectories])
    version = folder.save(record)
    assert _chunks(version) == ["trajectories-0001.npz"]
    assert TrajectorySet.load(version / "trajectories-0001.npz") == record.trajectories
    record.trajectories = trajectories.prefix(1)  # shorter
    version = folder.save(record)
    assert load_session(tmp_path / "s").trajectories == trajectories.prefix(1)


def test_an_empty_t_has_no_chunk(tmp_path, trajectories):
    folder = SessionFolder(tmp_path / "s")
    record = _record(trajectories)
    record.trajectories = TrajectorySet.empty(10, 27)
    version = folder.save(record)
    assert _chunks(version) == [] and not list(version.glob("trajectories*"))
    back = load_session(tmp_path / "s").trajectories
    assert len(back) == 0 and back.features.shape[1:] == (10, 27)
    record.trajectories = trajectories
    assert _chunks(folder.save(record)) == ["trajectories-0001.npz"]


@pytest.mark.parametrize("empty", [False, True])
def test_a_folder_of_schema_version_2_loads_and_saves_as_the_current_one(tmp_path,
                                                                         trajectories, more,
                                                                         empty):
    record = _record(trajectories)
    if empty:
        record.trajectories = TrajectorySet.empty(10, 27)
    version = save_session(tmp_path / "s", record)
    as_old_schema(version, 2)
    folder = SessionFolder(tmp_path / "s")
    back = folder.load()
    assert back.trajectories == record.trajectories and back.undo_log == record.undo_log
    inode = os.stat(version / "trajectories.npz").st_ino
    back.trajectories = TrajectorySet.concat([back.trajectories, more])
    new = folder.save(back)
    assert json.loads((new / "manifest.json").read_text())["schema_version"] == SESSION_SCHEMA
    assert json.loads((new / "session.json").read_text())["schema_version"] == SESSION_SCHEMA
    assert _chunks(new) == ["trajectories-0001.npz"] + ([] if empty else ["trajectories-0002.npz"])
    if not empty:  # the old file is the first chunk, linked
        assert os.stat(new / "trajectories-0001.npz").st_ino == inode
    assert load_session(tmp_path / "s").trajectories == back.trajectories


def test_a_schema_2_session_resumes_in_the_widget_exactly(tmp_path):
    from critique.widget import new_session, resume

    small = TeachSettings(practice_episodes=2, n_eval=2, lambdas=(0.0, 0.5), fit_max_iter=20)
    widget = new_session(tmp_path / "s", small, seed=0)
    widget.slider.value, widget.decision.value = 1, 2
    widget.good_buttons[8].click()
    widget.learn_button.click()
    widget.wait()
    widget.slider.value, widget.decision.value = 0, 0
    widget.good_buttons[6].click()
    shutil.copytree(tmp_path / "s", tmp_path / "old")
    as_old_schema(tmp_path / "old" / (tmp_path / "old" / "CURRENT").read_text().strip(), 2)
    new, old = resume(tmp_path / "s"), resume(tmp_path / "old")
    assert old.critic.labels == new.critic.labels == [Label(0, 0, 6, True)]
    for w in (new, old):
        w.learn_button.click()
        w.wait()
    np.testing.assert_array_equal(old.session.theta, new.session.theta)
    untimed = [[{k: v for k, v in row.items() if k != "wall_time_s"} for row in w.session.history]
               for w in (old, new)]
    assert untimed[0] == untimed[1] and len(untimed[0]) == 2
    assert load_session(tmp_path / "old").trajectories == load_session(tmp_path / "s").trajectories
    assert len(load_session(tmp_path / "old").trajectories) == 2 * small.practice_episodes


def test_a_missing_or_damaged_chunk_is_named(tmp_path, trajectories, more):
    folder = SessionFolder(tmp_path / "s")
    record = _record(trajectories)
    folder.save(record)
    record.trajectories = TrajectorySet.concat([trajectories, more])
    version = folder.save(record)
    chunk = version / "trajectories-0002.npz"
    chunk.write_bytes(chunk.read_bytes()[:-9] + b"corrupted")
    with pytest.raises(ValueError, match=r"trajectories-0002\.npz: damaged \(its size or SHA"):
        load_session(tmp_path / "s")
    chunk.unlink()
    with pytest.raises(ValueError, match=r"trajectories-0002\.npz: missing"):
        load_session(tmp_path / "s")
    manifest = json.loads((version / "manifest.json").read_text())
    manifest["trajectories"].reverse()
    (version / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"manifest\.json: damaged \(lists the chunks of T"):
        load_session(tmp_path / "s")


def test_a_chunk_of_another_shape_than_c_is_named(tmp_path, trajectories):
    record = _record(trajectories)
    version = save_session(tmp_path / "s", record)
    other = random_critiques(np.random.default_rng(0), M=4, A=10, d=5)
    other.save(version / "critiques.npz")  # a C of d = 5 beside the T of d = 27
    manifest = json.loads((version / "manifest.json").read_text())
    manifest["files"]["critiques.npz"] = _entry((version / "critiques.npz").read_bytes())
    (version / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"trajectories-0001\.npz: damaged \(its trajectories "
                                         r"have \(A, d\) = \(10, 27\)"):
        load_session(tmp_path / "s")


def test_a_record_that_could_not_be_loaded_back_is_not_saved(tmp_path, trajectories):
    """A bad record is refused before anything is written, so it never replaces the good
    version (a save of a theta of the wrong shape used to delete the session)."""
    folder = SessionFolder(tmp_path / "s")
    record = _record(trajectories)
    folder.save(record)
    before = _snapshot(tmp_path / "s")
    bad_cases = {
        "theta must be a list of 27 numbers": dict(theta=np.zeros(5)),
        "theta is not finite": dict(theta=np.full(27, np.nan)),
        "best_theta must be a list of 27 numbers": dict(best_theta=np.zeros(2)),
        "best_value must be a number": dict(best_value=float("nan")),
        r"labels\[0\]: unit must be an integer in \[0, 4\]": dict(labels=[Label(1, 7, 2, True)]),
        r"its trajectories have \(A, d\) = \(10, 27\), its critiques \(10, 5\)": dict(
            critiques=random_critiques(np.random.default_rng(0), M=4, A=10, d=5),
            theta=np.zeros(5)),
    }
    for message, change in bad_cases.items():
        with pytest.raises(ValueError, match=r"not saved, the record cannot be loaded back "
                                             rf"\(.*{message}"):
            folder.save(dataclasses.replace(record, **change))
        assert _snapshot(tmp_path / "s") == before, message
    np.testing.assert_array_equal(load_session(tmp_path / "s").theta, record.theta)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("labels", [[3, 1, 7, "false"]], r"labels\[0\]: good must be true or false; got 'false'"),
    ("labels", [[2.7, 1, 7, True]], r"labels\[0\]: step must be an integer"),
    ("labels", [[3, 1, -3, True]], r"labels\[0\]: target must be an integer in \[0, 9\]"),
    ("label_log", [[0, 2, 1, 7, True]], r"label_log\[0\]: stage must be an integer >= 1"),
    ("undo_log", [[3, 1]], r"undo_log\[0\] must be \[step, unit, target, good\]"),
    ("history", "abc", "history must be a list of objects"),
    ("candidates", {"a": 1}, "candidates must be a list of objects"),
    ("theta", [float("nan")] * 27, "theta is not finite"),
    ("best_theta", [1, 2], "best_theta must be a list of 27 numbers"),
    ("schema_version", True, "schema version True"),
    ("schema_version", 3.0, "schema version 3.0"),
    ("extra", 1, r"unknown field\(s\) \['extra'\]"),
])
def test_every_field_of_session_json_is_checked_on_load(tmp_path, trajectories, field, value,
                                                        message):
    version = save_session(tmp_path / "s", _record(trajectories))
    edit_saved_state(version, lambda state: state.__setitem__(field, value))
    with pytest.raises(ValueError, match=rf"session\.json: damaged \({message}"):
        load_session(tmp_path / "s")


def test_a_manifest_whose_entries_are_not_objects_is_named(tmp_path, trajectories):
    version = save_session(tmp_path / "s", _record(trajectories))
    for files in (["session.json"], {"session.json": "x", "critiques.npz": "y",
                                     "trajectories-0001.npz": "z"}):
        manifest = json.loads((version / "manifest.json").read_text())
        manifest["files"] = files
        (version / "manifest.json").write_text(json.dumps(manifest))
        with pytest.raises(ValueError, match=r"manifest\.json: damaged"):
            load_session(tmp_path / "s")


def test_a_session_saved_before_the_selection_fields_still_loads(tmp_path, trajectories):
    record = _record(trajectories)
    version = save_session(tmp_path / "s", record)

    def before_the_fields(state):  # the settings as saved before they existed
        for name in ("selection", "stable_tolerance"):
            del state["settings"][name]

    edit_saved_state(version, before_the_fields)
    back = load_session(tmp_path / "s")
    assert back.settings == record.settings and back.settings.selection == "best"


def test_a_chunk_saved_without_steps_is_not_taken_for_one_with_them(tmp_path, trajectories,
                                                                    more):
    # T saved by a release that kept no steps, then a stage adds battles with them: the
    # whole T is written again (its concatenation has no steps), never linked as a prefix
    folder = SessionFolder(tmp_path / "s")
    record = _record(trajectories)
    plain = TrajectorySet(*(getattr(trajectories, n) for n in TrajectorySet._fields))
    record.trajectories = plain
    folder.save(record)
    record.trajectories = TrajectorySet.concat([trajectories, more])  # with steps throughout
    version = folder.save(record)
    assert _chunks(version) == ["trajectories-0001.npz"]
    back = load_session(tmp_path / "s").trajectories
    assert back == record.trajectories and back.has_steps
    record.trajectories = TrajectorySet.concat([plain, more])  # mixed: no steps kept
    assert not record.trajectories.has_steps
    folder.save(record)
    assert load_session(tmp_path / "s").trajectories == record.trajectories


def test_a_save_never_replaces_a_session_it_has_not_read(tmp_path, trajectories):
    record = _record(trajectories)
    first = SessionFolder(tmp_path / "s")
    first.save(record)
    before = _snapshot(tmp_path / "s")
    with pytest.raises(ValueError, match=r"already holds a session \(CURRENT names "
                                         r"'v000001'\); nothing was written: load it first"):
        save_session(tmp_path / "s", record)
    second = SessionFolder(tmp_path / "s")
    second.load()
    second.save(record)  # a writer that read the current version may write
    after = _snapshot(tmp_path / "s")
    with pytest.raises(ValueError, match=r"CURRENT names 'v000002', not 'v000001' .*another "
                                         r"writer"):
        first.save(record)  # the first writer has not seen v000002
    assert _snapshot(tmp_path / "s") == after != before
    assert load_session(tmp_path / "s").labels == record.labels


def test_a_folder_without_its_pointer_is_not_replaced(tmp_path, trajectories):
    version = save_session(tmp_path / "s", _record(trajectories))
    (tmp_path / "s" / "CURRENT").unlink()
    before = _snapshot(tmp_path / "s")
    with pytest.raises(ValueError, match=rf"holds the version folder\(s\) \['{version.name}'\] "
                                         r"but no CURRENT pointer"):
        save_session(tmp_path / "s", _record(trajectories, seed=1))
    assert _snapshot(tmp_path / "s") == before
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a file, not a session folder"):
        save_session(tmp_path / "file", _record(trajectories))


def test_a_first_save_that_failed_midway_can_be_retried(tmp_path, trajectories, monkeypatch):
    record = _record(trajectories)
    folder = SessionFolder(tmp_path / "s")

    def broken(self, path):
        raise OSError("disk full")

    monkeypatch.setattr(type(record.trajectories), "save", broken)
    with pytest.raises(OSError, match="disk full"):
        folder.save(record)
    monkeypatch.undo()
    assert not (tmp_path / "s" / "CURRENT").exists()
    SessionFolder(tmp_path / "s").save(record)  # an incomplete version is no session
    assert load_session(tmp_path / "s").labels == record.labels


def test_the_battle_digest_is_saved_checked_and_optional_before_schema_4(tmp_path,
                                                                        trajectories):
    recording = simulate(np.zeros(27), "map1", 1, np.random.default_rng(0), record=True)
    digest = battle_sha256(recording)
    assert digest == battle_sha256(simulate(np.zeros(27), "map1", 1, np.random.default_rng(0),
                                            record=True))  # the same battle, recorded again
    assert digest != battle_sha256(simulate(np.zeros(27), "map1", 1,
                                            np.random.default_rng(1), record=True))
    record = dataclasses.replace(_record(trajectories), battle=digest)
    version = save_session(tmp_path / "s", record)
    assert load_session(tmp_path / "s").battle == digest
    edit_saved_state(version, lambda state: state.__setitem__("battle_sha256", "x"))
    with pytest.raises(ValueError, match="battle_sha256 must be 64 hexadecimal digits"):
        load_session(tmp_path / "s")

    def as_schema_3(state):
        state["schema_version"] = 3
        del state["battle_sha256"]

    edit_saved_state(version, as_schema_3)
    assert load_session(tmp_path / "s").battle is None
    edit_saved_state(version, lambda state: state.__setitem__("schema_version", 4))
    with pytest.raises(ValueError, match=r"missing field\(s\) \['battle_sha256'\]"):
        load_session(tmp_path / "s")


def test_a_first_save_that_fails_after_its_manifest_leaves_nothing(tmp_path, trajectories,
                                                                    monkeypatch):
    """A complete version that never became current is removed, so neither the same
    writer nor a new one takes the folder for a damaged session."""
    import critique.sessions as sessions

    record = _record(trajectories)
    folder = SessionFolder(tmp_path / "s")
    real = sessions.write_text

    def no_pointer(path, text, **kw):
        if path.name == "CURRENT":
            raise OSError("disk full")
        return real(path, text, **kw)

    monkeypatch.setattr(sessions, "write_text", no_pointer)
    with pytest.raises(OSError, match="disk full"):
        folder.save(record)
    assert list((tmp_path / "s").iterdir()) == []
    monkeypatch.undo()
    folder.save(record)
    assert load_session(tmp_path / "s").labels == record.labels


def test_a_save_that_fails_after_its_pointer_still_counts_as_this_writers(tmp_path,
                                                                         trajectories,
                                                                         monkeypatch):
    import critique.sessions as sessions

    record = _record(trajectories)
    folder = SessionFolder(tmp_path / "s")
    folder.save(record)
    real = sessions._fsync_dir

    def failing(path):
        if path == tmp_path / "s":
            raise OSError("fsync failed")
        return real(path)

    monkeypatch.setattr(sessions, "_fsync_dir", failing)
    with pytest.raises(OSError, match="fsync failed"):
        folder.save(record)
    assert (tmp_path / "s" / "CURRENT").read_text() == "v000002\n"
    monkeypatch.undo()
    assert folder.save(record).name == "v000003"  # not locked out as "another writer"


def test_the_battle_digest_leaves_out_the_floats_of_exp_and_log(trajectories):
    from critique.battle import SimulationResult

    recording = simulate(np.zeros(27), "map1", 1, np.random.default_rng(0), record=True)
    T = recording.trajectories
    moved = dataclasses.replace(T, behaviour_logp=np.nextafter(T.behaviour_logp, 0),
                                returns=T.returns + 1e-12)
    assert battle_sha256(recording) == battle_sha256(
        dataclasses.replace(recording, trajectories=moved))
    features = T.features.copy()
    features[0, 1, 13] = np.nextafter(features[0, 1, 13], 1)  # another state, by one ulp
    other = dataclasses.replace(T, features=features)
    assert battle_sha256(recording) != battle_sha256(
        dataclasses.replace(recording, trajectories=other))
    assert isinstance(recording, SimulationResult)
