"""Session folders: round trip, atomic as a set, hard links, and damage named by file."""

import json
import os

import numpy as np
import pytest

from critique.battle import simulate
from critique.human import Label
from critique.sessions import SessionFolder, SessionRecord, load_session, save_session
from critique.teach import TeachSettings
from critique.usermodel import UserModel
from tests.helpers import random_critiques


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
    inode = os.stat(first / "trajectories.npz").st_ino
    record.labels = [Label(5, 2, 8, True)]
    second = folder.save(record)
    assert not first.exists() and (tmp_path / "s" / "CURRENT").read_text() == second.name + "\n"
    assert os.stat(second / "trajectories.npz").st_ino == inode, "unchanged data is linked"
    assert load_session(tmp_path / "s").labels == [Label(5, 2, 8, True)]


def test_a_save_that_fails_midway_leaves_the_previous_version(tmp_path, trajectories,
                                                              monkeypatch):
    folder = SessionFolder(tmp_path / "s")
    record = _record(trajectories)
    folder.save(record)
    changed = _record(trajectories, seed=1)

    def broken(self, path):
        raise OSError("disk full")

    monkeypatch.setattr(type(changed.trajectories), "save", broken)
    with pytest.raises(OSError, match="disk full"):
        SessionFolder(tmp_path / "s").save(changed)
    back = load_session(tmp_path / "s")
    np.testing.assert_array_equal(back.theta, record.theta)
    monkeypatch.undo()
    folder.save(changed)  # the next save clears the incomplete version
    assert sorted(p.name for p in (tmp_path / "s").iterdir() if p.is_dir()) == ["v000003"]


def _damage_cases(version):
    return {
        "CURRENT": lambda: (version.parent / "CURRENT").write_text("../etc\n"),
        "manifest.json": lambda: (version / "manifest.json").write_text("{"),
        "critiques.npz": lambda: (version / "critiques.npz").write_bytes(
            (version / "critiques.npz").read_bytes()[:-7] + b"garbage"),
        "trajectories.npz": lambda: (version / "trajectories.npz").unlink(),
    }


@pytest.mark.parametrize("name", ["CURRENT", "manifest.json", "critiques.npz",
                                  "trajectories.npz"])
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


def test_a_folder_of_schema_version_1_loads_without_an_undo_log(tmp_path, trajectories):
    import hashlib

    version = save_session(tmp_path / "s", _record(trajectories))
    state = json.loads((version / "session.json").read_text())
    state["schema_version"] = 1
    del state["undo_log"]
    text = json.dumps(state).encode()
    (version / "session.json").write_bytes(text)
    manifest = json.loads((version / "manifest.json").read_text())
    manifest["schema_version"] = 1
    manifest["files"]["session.json"] = {"bytes": len(text),
                                         "sha256": hashlib.sha256(text).hexdigest()}
    (version / "manifest.json").write_text(json.dumps(manifest))
    back = load_session(tmp_path / "s")
    assert back.undo_log is None and back.labels == [Label(3, 1, 7, True), Label(4, 0, 9, False)]
    del state["labels"]
    state["schema_version"] = 2
    text = json.dumps(state).encode()
    (version / "session.json").write_bytes(text)
    manifest["files"]["session.json"] = {"bytes": len(text),
                                         "sha256": hashlib.sha256(text).hexdigest()}
    (version / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"session.json: damaged \(missing field\(s\) "
                                         r"\['labels', 'undo_log'\]"):
        load_session(tmp_path / "s")


def test_a_session_saved_before_the_selection_fields_still_loads(tmp_path, trajectories):
    import hashlib

    record = _record(trajectories)
    version = save_session(tmp_path / "s", record)
    state = json.loads((version / "session.json").read_text())
    for name in ("selection", "stable_tolerance"):  # the settings as saved before they existed
        del state["settings"][name]
    text = json.dumps(state).encode()
    (version / "session.json").write_bytes(text)
    manifest = json.loads((version / "manifest.json").read_text())
    manifest["files"]["session.json"] = {"bytes": len(text),
                                         "sha256": hashlib.sha256(text).hexdigest()}
    (version / "manifest.json").write_text(json.dumps(manifest))
    back = load_session(tmp_path / "s")
    assert back.settings == record.settings and back.settings.selection == "best"
