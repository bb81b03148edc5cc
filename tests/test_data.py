import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from critique import CritiqueSet, TrajectorySet
from critique.data import SCHEMA_VERSION
from tests.helpers import random_critiques, random_trajectories


def test_roundtrip_and_frozen(rng, tmp_path):
    for data in (random_critiques(rng), random_trajectories(rng)):
        path = data.save(tmp_path / f"{type(data).__name__}.npz")
        back = type(data).load(path)
        assert back == data
        with pytest.raises(ValueError, match="read-only"):
            back.features[0, 0, 0] = 1.0
        with pytest.raises(AttributeError):
            back.features = None
    assert sorted(os.listdir(tmp_path)) == ["CritiqueSet.npz", "TrajectorySet.npz"]


def test_caller_arrays_are_not_frozen_or_shared(rng):
    C = random_critiques(rng)
    X = np.array(C.features)
    C2 = CritiqueSet(X, C.mask, C.plus, C.minus)
    X[0, 0, 0] = 99.0  # the caller may still write its own array
    assert C2.features[0, 0, 0] != 99.0
    base = np.array(C.features)
    view = base.view()
    view.setflags(write=False)  # read-only, but its base is still writeable
    C3 = CritiqueSet(view, C.mask, C.plus, C.minus)
    base[0, 0, 0] = 99.0
    assert C3.features[0, 0, 0] != 99.0
    C4 = CritiqueSet(C.features, C.mask, C.plus, C.minus)  # read-only all the way: shared
    assert C4.features is C.features


def test_concat_prefix_subset(rng):
    C = random_critiques(rng, M=10)
    assert CritiqueSet.concat([C.prefix(4), C.subset(slice(4, 10))]) == C
    assert len(C.subset([1, 3])) == 2
    T = random_trajectories(rng, J=6)
    assert TrajectorySet.concat([T.prefix(2), T.subset([2, 3, 4, 5])]) == T
    sub = T.subset([4, 1])
    np.testing.assert_array_equal(sub.returns, T.returns[[4, 1]])
    np.testing.assert_array_equal(sub.lengths, T.lengths[[4, 1]])
    np.testing.assert_allclose(sub.behaviour_logp_total, T.behaviour_logp_total[[4, 1]])
    assert len(T.prefix(0)) == 0 and T.prefix(0).n_decisions == 0


def _critique_fields(rng):
    C = random_critiques(rng, M=4, A=5)
    return {n: np.array(getattr(C, n)) for n in ("features", "mask", "plus", "minus")}


def test_critique_validation_names_state_and_action(rng):
    f = _critique_fields(rng)
    f["mask"][2, 3], f["plus"][2, 3], f["minus"][2, 3] = False, True, False
    with pytest.raises(ValueError, match=r"state 2, action 3: labelled in 'plus' but .* masked"):
        CritiqueSet(**f)
    f = _critique_fields(rng)
    f["mask"][1, 4], f["plus"][1, 4], f["minus"][1, 4] = True, True, True
    with pytest.raises(ValueError, match="state 1, action 4 is in both 'plus' and 'minus'"):
        CritiqueSet(**f)
    for bad in (np.nan, np.inf):
        f = _critique_fields(rng)
        f["features"][3, 1, 2] = bad
        with pytest.raises(ValueError, match="not finite at state 3, action 1, feature 2"):
            CritiqueSet(**f)
    f = _critique_fields(rng)
    f["minus"] = f["minus"][:, :4]
    with pytest.raises(ValueError, match="field 'minus' has shape"):
        CritiqueSet(**f)
    f = _critique_fields(rng)
    f["plus"] = f["plus"].astype(float)
    with pytest.raises(ValueError, match="field 'plus' must be boolean"):
        CritiqueSet(**f)


def _trajectory_fields(rng):
    T = random_trajectories(rng, J=3, A=5)
    return {n: np.array(getattr(T, n)) for n in TrajectorySet._fields}


def test_trajectory_validation(rng):
    f = _trajectory_fields(rng)
    f["mask"][2, f["actions"][2]] = False
    f["mask"][2, (f["actions"][2] + 1) % 5] = True
    with pytest.raises(ValueError, match=rf"decision 2: action {f['actions'][2]} is masked"):
        TrajectorySet(**f)
    f = _trajectory_fields(rng)
    f["offsets"][-1] += 1
    with pytest.raises(ValueError, match="field 'offsets'"):
        TrajectorySet(**f)
    f = _trajectory_fields(rng)
    f["returns"] = f["returns"][:2]
    with pytest.raises(ValueError, match="field 'returns' has shape"):
        TrajectorySet(**f)
    f = _trajectory_fields(rng)
    f["behaviour_logp"][1] = np.nan
    with pytest.raises(ValueError, match="field 'behaviour_logp' is not finite at row 1"):
        TrajectorySet(**f)
    f = _trajectory_fields(rng)
    f["features"][0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="not finite at decision 0"):
        TrajectorySet(**f)


def test_truncated_or_corrupted_file(rng, tmp_path):
    path = random_critiques(rng).save(tmp_path / "c.npz")
    blob = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(ValueError, match=r"trunc\.npz: not a readable CritiqueSet"):
        CritiqueSet.load(tmp_path / "trunc.npz")
    (tmp_path / "junk.npz").write_bytes(b"not an archive at all")
    with pytest.raises(ValueError, match=r"junk\.npz: not a readable CritiqueSet file \(not a "
                                         r"zip file, not an \.npz archive\)"):
        CritiqueSet.load(tmp_path / "junk.npz")
    with pytest.raises(ValueError, match="holds a 'CritiqueSet', not a TrajectorySet"):
        TrajectorySet.load(path)
    np.save(tmp_path / "plain.npy", np.zeros(3))  # a single array, not an archive
    with pytest.raises(ValueError, match=r"plain\.npy: not a readable CritiqueSet file \(a \.npy "
                                         r"array, not an \.npz archive\)"):
        CritiqueSet.load(tmp_path / "plain.npy")


def test_the_sets_print_as_their_sizes(rng):
    z = np.zeros((2, 3), dtype=bool)
    plus, minus = z.copy(), z.copy()
    plus[0, 0] = plus[1, 1] = minus[1, 2] = True
    C = CritiqueSet(np.zeros((2, 3, 4)), ~z, plus, minus)
    assert repr(C) == "CritiqueSet(2 states, 2 good and 1 bad labels, A=3, d=4)"
    assert repr(TrajectorySet.empty(10, 27)) == ("TrajectorySet(0 trajectories, 0 decisions, "
                                                 "A=10, d=27)")


def test_other_schema_version_and_invalid_content(rng, tmp_path):
    C = random_critiques(rng)
    arrays = {n: getattr(C, n) for n in C._fields}
    meta = {"kind": "CritiqueSet", "schema_version": SCHEMA_VERSION + 1}
    np.savez(tmp_path / "v2.npz", __schema__=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match="schema version 2"):
        CritiqueSet.load(tmp_path / "v2.npz")
    meta["schema_version"] = SCHEMA_VERSION
    arrays["plus"] = arrays["plus"] | arrays["minus"]
    np.savez(tmp_path / "bad.npz", __schema__=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match=r"bad\.npz: CritiqueSet: state .* in both"):
        CritiqueSet.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "list.npz", __schema__=np.array("[1]"), **arrays)
    with pytest.raises(ValueError, match=r"list\.npz: .*__schema__ holds a list"):
        CritiqueSet.load(tmp_path / "list.npz")


def test_failed_save_leaves_disk_untouched(rng, tmp_path, monkeypatch):
    old = random_critiques(rng)
    path = old.save(tmp_path / "c.npz")
    before = path.read_bytes()

    def broken_savez(fh, **arrays):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        random_critiques(rng).save(path)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["c.npz"]


def test_concat_rejects_mismatched_sets(rng):
    with pytest.raises(ValueError, match=r"concat: CritiqueSet 1 has \(A, d\)"):
        CritiqueSet.concat([random_critiques(rng, A=6), random_critiques(rng, A=5)])
    with pytest.raises(ValueError, match="item 1 is a CritiqueSet, not a TrajectorySet"):
        TrajectorySet.concat([random_trajectories(rng), random_critiques(rng)])


def test_behaviour_logp_whose_trajectory_sum_overflows_is_rejected():
    X, mask = np.zeros((3, 2, 1)), np.ones((3, 2), bool)
    logp = np.array([-1.0, -1e308, -1e308])  # each finite; trajectory 1's sum is -inf
    with pytest.raises(ValueError, match=r"trajectory 1: the sum of field 'behaviour_logp' "
                                         r"over its decisions overflows \(-inf\)"):
        TrajectorySet(X, mask, np.zeros(3, int), logp, [0, 1, 3], [0.0, 0.0])


def test_no_features_or_no_actions_is_rejected():
    with pytest.raises(ValueError, match="CritiqueSet: field 'features' has d = 0 features"):
        CritiqueSet(np.zeros((2, 3, 0)), np.ones((2, 3), bool), np.zeros((2, 3), bool),
                    np.zeros((2, 3), bool))
    with pytest.raises(ValueError, match="CritiqueSet: field 'features' has d = 0 features"):
        CritiqueSet.empty(3, 0)
    with pytest.raises(ValueError, match="TrajectorySet: field 'features' has d = 0 features"):
        TrajectorySet.empty(3, 0)
    with pytest.raises(ValueError, match="CritiqueSet: field 'features' has A = 0 actions"):
        CritiqueSet.empty(0, 5)


def test_load_refuses_a_fifo_naming_the_path(rng, tmp_path):
    fifo = tmp_path / "critiques.npz"
    os.mkfifo(fifo)
    # Hold a writer open with some bytes in the pipe, so that a load that does open the
    # FIFO fails on them instead of blocking forever.
    fd = os.open(fifo, os.O_RDWR | os.O_NONBLOCK)
    try:
        os.write(fd, b"not an archive")
        for kind in (CritiqueSet, TrajectorySet):
            with pytest.raises(ValueError, match=re.escape(f"{fifo}: not a regular file (a FIFO)")):
                kind.load(fifo)
    finally:
        os.close(fd)
    folder = re.escape(f"{tmp_path}: not a regular file (a directory)")
    with pytest.raises(ValueError, match=folder):
        CritiqueSet.load(tmp_path)
    with pytest.raises(FileNotFoundError):
        CritiqueSet.load(tmp_path / "missing.npz")


def test_save_removes_stale_temporaries_of_dead_writers(rng, tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    pid = int(dead.stdout)  # a process that has exited
    for data in (random_critiques(rng), random_trajectories(rng)):
        path = tmp_path / f"{type(data).__name__}.npz"
        stale = tmp_path / f".{path.name}.{pid}.k3x9q.tmp"
        live = tmp_path / f".{path.name}.{os.getpid()}.a1b2c.tmp"  # a writer still running
        stale.write_bytes(b"half an archive")
        live.write_bytes(b"being written")
        data.save(path)
        assert not stale.exists() and live.exists()
        live.unlink()
        assert type(data).load(path) == data
    assert sorted(os.listdir(tmp_path)) == ["CritiqueSet.npz", "TrajectorySet.npz"]


# ---- the optional steps of a TrajectorySet: decision_step, decision_reward --------------

def _stepped_fields(rng):
    T = random_trajectories(rng, J=4, max_len=6, steps=True)
    names = (*TrajectorySet._fields, "decision_step", "decision_reward")
    return {n: np.array(getattr(T, n)) for n in names}


def test_steps_roundtrip_and_follow_every_operation(rng, tmp_path):
    T = random_trajectories(rng, J=7, steps=True)
    assert T.has_steps and not random_trajectories(rng).has_steps
    back = TrajectorySet.load(T.save(tmp_path / "T.npz"))
    assert back == T and back.has_steps
    assert TrajectorySet.concat([T.prefix(3), T.suffix(3)]) == T
    assert T.suffix(0) is T and len(T.suffix(7)) == 0
    sub = T.subset([5, 2])
    rows = np.r_[T.offsets[5]:T.offsets[6], T.offsets[2]:T.offsets[3]]
    np.testing.assert_array_equal(sub.decision_reward, T.decision_reward[rows])
    np.testing.assert_array_equal(sub.decision_step, T.decision_step[rows])
    plain = TrajectorySet(*(getattr(T, n) for n in TrajectorySet._fields))
    assert plain != T  # the steps are part of the set
    mixed = TrajectorySet.concat([T, plain])  # kept only if every set has them
    assert not mixed.has_steps and len(mixed) == 14
    assert TrajectorySet.concat([TrajectorySet.empty(6, 5), T]) == T
    assert not TrajectorySet.concat([], like=plain).has_steps
    assert plain.subset([]) == plain.prefix(0) and T.subset([]) == T.prefix(0)
    seg = T.step_segments
    assert seg.offsets[0] == 0 and seg.offsets[-1] == T.n_decisions
    np.testing.assert_allclose(np.bincount(seg.trajectory, seg.reward), T.returns)
    np.testing.assert_allclose(np.bincount(seg.trajectory, seg.behaviour_logp),
                               T.behaviour_logp_total)
    with pytest.raises(ValueError, match="no decision_step and decision_reward"):
        _ = plain.step_segments


def test_step_validation_names_the_decision(rng):
    f = _stepped_fields(rng)
    del f["decision_reward"]
    with pytest.raises(ValueError, match="'decision_step' is given without 'decision_reward'"):
        TrajectorySet(**f)
    f = _stepped_fields(rng)
    f["decision_step"] = f["decision_step"].astype(float)
    with pytest.raises(ValueError, match="'decision_step' must be integer"):
        TrajectorySet(**f)
    f = _stepped_fields(rng)
    f["decision_reward"] = f["decision_reward"][:-1]
    with pytest.raises(ValueError, match="'decision_reward' has shape"):
        TrajectorySet(**f)
    f = _stepped_fields(rng)
    j = int(np.argmax(np.diff(f["offsets"]) > 1))
    n = int(f["offsets"][j]) + 1  # the second decision of a trajectory
    f["decision_step"][n:f["offsets"][j + 1]] += 2
    with pytest.raises(ValueError, match=rf"decision {n}: .*must rise by 0 or 1"):
        TrajectorySet(**f)
    f = _stepped_fields(rng)
    f["decision_step"][f["offsets"][1]:f["offsets"][2]] += 1
    with pytest.raises(ValueError, match=rf"decision {f['offsets'][1]}: .*must be 0"):
        TrajectorySet(**f)
    f = _stepped_fields(rng)
    f["decision_step"][:] = 0  # one step each: its reward must be on its last decision
    f["decision_reward"] = np.zeros(len(f["actions"]))
    f["decision_reward"][f["offsets"][1:] - 1] = f["returns"]
    TrajectorySet(**f)
    n = int(f["offsets"][j])
    f["decision_reward"][n], f["decision_reward"][f["offsets"][j + 1] - 1] = f["returns"][j], 0
    with pytest.raises(ValueError, match=rf"decision {n}: .*not the last of its step"):
        TrajectorySet(**f)
    f = _stepped_fields(rng)
    f["returns"][1] += 1.0
    with pytest.raises(ValueError, match="trajectory 1: field 'decision_reward' sums to"):
        TrajectorySet(**f)
    f = _stepped_fields(rng)
    f["decision_reward"][0] = np.nan
    with pytest.raises(ValueError, match="'decision_reward' is not finite at row 0"):
        TrajectorySet(**f)


def test_a_file_without_steps_still_loads(rng, tmp_path):
    T = random_trajectories(rng)
    path = T.save(tmp_path / "old.npz")  # as a set without steps is, and every older file was
    assert set(np.load(path).files) == {"__schema__", *TrajectorySet._fields}
    assert TrajectorySet.load(path) == T


def test_a_trajectory_without_decisions_has_no_steps_and_no_reward(rng):
    f = _stepped_fields(rng)
    f["offsets"] = np.insert(f["offsets"], 1, 0)  # trajectory 0: no decision
    f["returns"] = np.insert(f["returns"], 0, 0.0)
    T = TrajectorySet(**f)
    assert T.lengths[0] == 0 and len(T.step_segments.trajectory) == len(
        set(zip(T.trajectory_index, T.decision_step, strict=True)))
    f["returns"][0] = 1.0
    with pytest.raises(ValueError, match="trajectory 0: field 'decision_reward' sums to 0"):
        TrajectorySet(**f)


def test_a_file_with_one_step_field_is_named(rng, tmp_path):
    T = random_trajectories(rng, steps=True)
    arrays = {n: getattr(T, n) for n in TrajectorySet._fields}
    from critique.datafile import write_arrays

    path = write_arrays(tmp_path / "half.npz", "TrajectorySet",
                        {**arrays, "decision_step": T.decision_step})
    with pytest.raises(ValueError, match=r"half\.npz: .*'decision_step' is given without "
                                         r"'decision_reward'"):
        TrajectorySet.load(path)


def test_prefix_and_suffix_take_a_count_in_range_and_nothing_else(rng):
    C = random_critiques(rng, M=5)
    T = random_trajectories(rng, J=4)
    for k in (-1, 6, 1.7, "1", True, None):
        with pytest.raises(ValueError, match=r"k must be an integer in \[0, 5\]"):
            C.prefix(k)
    for method in (T.prefix, T.suffix):
        for k in (-3, 5, 1.0, True):
            with pytest.raises(ValueError, match=r"k must be an integer in \[0, 4\]"):
                method(k)
    assert len(T.prefix(np.int64(2))) == 2 and len(T.suffix(4)) == 0


def test_concat_names_a_first_item_of_the_wrong_kind(rng):
    C = random_critiques(rng, M=2)
    for cls, other in ((CritiqueSet, 3), (TrajectorySet, C)):
        with pytest.raises(ValueError, match=f"concat: item 0 is a {type(other).__name__}, "
                                             f"not a {cls.__name__}"):
            cls.concat([other])


def test_a_file_with_a_member_the_set_does_not_hold_is_refused(tmp_path, rng):
    from critique.datafile import write_arrays

    T = random_trajectories(rng, J=2)
    arrays = {name: getattr(T, name) for name in T._fields}
    arrays["decision_steps"] = np.zeros(T.n_decisions, np.int64)  # misspelt: lost silently
    write_arrays(tmp_path / "t.npz", "TrajectorySet", arrays)
    with pytest.raises(ValueError, match=r"t\.npz: unknown field\(s\) \['decision_steps'\]"):
        TrajectorySet.load(tmp_path / "t.npz")


def test_a_schema_version_that_is_not_the_integer_is_refused(tmp_path, rng):
    import json
    import zipfile

    C = random_critiques(rng, M=2)
    C.save(tmp_path / "c.npz")
    with zipfile.ZipFile(tmp_path / "c.npz") as z:
        members = {n: z.read(n) for n in z.namelist()}
    for version in (1.0, True):
        meta = json.dumps({"kind": "CritiqueSet", "schema_version": version})
        buffer = tmp_path / "meta.npy"
        np.save(buffer, np.array(meta))
        with zipfile.ZipFile(tmp_path / "d.npz", "w") as z:
            for name, data in members.items():
                z.writestr(name, buffer.read_bytes() if name == "__schema__.npy" else data)
        with pytest.raises(ValueError, match=f"schema version {version!r}"):
            CritiqueSet.load(tmp_path / "d.npz")


def test_a_save_into_a_missing_folder_names_the_target_not_a_temporary_file(tmp_path, rng):
    target = tmp_path / "no" / "such" / "c.npz"
    with pytest.raises(FileNotFoundError, match=re.escape(f"cannot write {target}: No such "
                                                          f"file or directory")) as info:
        random_critiques(rng, M=2).save(target)
    assert ".tmp" not in str(info.value)
