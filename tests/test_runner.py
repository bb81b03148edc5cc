"""The task runner and its cache: a failed task stops the run without waiting for the
queued ones; the cache key covers the environment and every array's shape, dtype
and bytes; a damaged, swapped, foreign or unwritable cache entry is reported and the
run goes on; the worker processes are capped, end on an interrupt, and end when
their parent dies."""

import errno
import multiprocessing
import os
import pickle
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from critique import CritiqueSet, runner
from critique.runner import Task, make_executor, run_tasks

CALLS: list[tuple] = []


def _slow_or_failing(i, *, rng):
    if i == 0:
        raise RuntimeError("task 0 fails")
    time.sleep(0.2)
    return i


def _result(i, *, rng):
    """A result shaped like the experiments' (a frame, arrays, a data set, scalars)."""
    CALLS.append(i)
    X = np.full((2, 3, 2), 123456.789 + i)
    crit = CritiqueSet(X, np.ones((2, 3), bool), np.eye(2, 3, dtype=bool), np.zeros((2, 3), bool))
    frame = pd.DataFrame({"episodes": [0, 10], "value": [-117.35 + i, np.nan],
                          "user": ["User 1", "User 2"], "ok": [True, False]})
    return {"critiques": crit, "history": frame, "draw": rng.random(3), "i": i,
            "name": f"task {i}", "mean": np.float64(0.5), "none": None, "pair": (1, 2.5)}


def _same(a, b):
    assert a.keys() == b.keys()
    assert a["critiques"] == b["critiques"]
    pd.testing.assert_frame_equal(a["history"], b["history"], check_exact=True)
    np.testing.assert_array_equal(a["draw"], b["draw"])
    assert [a[k] for k in ("i", "name", "mean", "none", "pair")] == \
        [b[k] for k in ("i", "name", "mean", "none", "pair")]
    assert type(a["mean"]) is type(b["mean"]) and type(a["pair"]) is type(b["pair"])


def _tasks(n=2):
    return [Task(_result, (i,), (i,), 0) for i in range(n)]


@pytest.fixture
def fresh():
    CALLS.clear()
    first = [_result(t.args[0], rng=runner.task_rng(t.seed, t.key)) for t in _tasks()]
    CALLS.clear()
    return first


def test_a_failed_task_cancels_the_queued_ones(tmp_path):
    tasks = [Task(_slow_or_failing, (i,), (i,), 0) for i in range(8)]
    with ThreadPoolExecutor(1) as ex, pytest.raises(RuntimeError, match="task 0 fails"):
        run_tasks(tasks, ex, tmp_path, progress=False)
    # At most the task that had already started when task 0 failed was run.
    assert len([p for p in tmp_path.iterdir() if not p.name.startswith(".")]) <= 1


def test_the_cache_key_covers_library_versions(monkeypatch):
    task = Task(_slow_or_failing, (1,), (1,), 0)
    before = task.digest()
    runner._code_digest.cache_clear()
    monkeypatch.setattr("critique.tables.versions", lambda: {"numpy": "0.0"})
    try:
        assert task.digest() != before
    finally:
        runner._code_digest.cache_clear()


def test_the_cache_key_covers_every_file_of_the_package_but_its_bytecode(tmp_path):
    """For a task function from outside the package (this test's) every file counts
    (``tests/test_sources.py``: for the package's own tasks, their import closure)."""
    package = tmp_path / "critique"
    (package / "__pycache__").mkdir(parents=True)
    for name, text in (("__init__.py", ""), ("a.py", "x = 1"), ("expert_theta.json", "[0]"),
                       ("__pycache__/a.cpython-311.pyc", "old")):
        (package / name).write_text(text)
    digests = []
    for name, text in ((None, None), ("__pycache__/a.cpython-311.pyc", "new"),
                       ("expert_theta.json", "[1]"), ("a.py", "x = 2")):
        if name:
            (package / name).write_text(text)
        digests.append(runner._code_digest.__wrapped__((_slow_or_failing.__module__,), package))
    assert digests[0] == digests[1]  # bytecode is not the package
    assert len(set(digests[1:])) == 3  # a data file and a source file are


def test_cached_results_come_back_exactly(tmp_path, fresh):
    first = run_tasks(_tasks(), None, tmp_path, progress=False)
    assert CALLS == [0, 1]
    again = run_tasks(_tasks(), None, tmp_path, progress=False)
    assert CALLS == [0, 1]  # read, not run
    for a, b, c in zip(fresh, first, again, strict=True):
        _same(a, b)
        _same(a, c)


def test_a_flipped_bit_in_a_cache_entry_is_reported_and_recomputed(tmp_path, capsys, fresh):
    run_tasks(_tasks(), None, tmp_path, progress=False)
    path = runner._cache_path(tmp_path, _tasks()[1])
    data = bytearray(path.read_bytes())
    at = data.find(np.float64(123456.789 + 1).tobytes())
    assert at >= 0
    data[at + 6] ^= 0x01  # still a valid float: the value moves by a little
    path.write_bytes(bytes(data))
    CALLS.clear()
    got = run_tasks(_tasks(), None, tmp_path, progress=False)
    assert CALLS == [1]
    _same(got[1], fresh[1])
    assert str(path) in capsys.readouterr().err
    assert run_tasks(_tasks(), None, tmp_path, progress=False) and CALLS == [1]  # rewritten


def test_swapped_cache_entries_are_reported_and_recomputed(tmp_path, capsys, fresh):
    run_tasks(_tasks(), None, tmp_path, progress=False)
    a, b = (runner._cache_path(tmp_path, t) for t in _tasks())
    da, db = a.read_bytes(), b.read_bytes()
    a.write_bytes(db)
    b.write_bytes(da)
    CALLS.clear()
    got = run_tasks(_tasks(), None, tmp_path, progress=False)
    assert sorted(CALLS) == [0, 1]
    for g, f in zip(got, fresh, strict=True):
        _same(g, f)
    err = capsys.readouterr().err
    assert str(a) in err and str(b) in err and "another task" in err


def test_an_entry_rewritten_with_other_numbers_fails_its_checksum(tmp_path, capsys, fresh):
    task = _tasks()[1]
    run_tasks([task], None, tmp_path, progress=False)
    path = runner._cache_path(tmp_path, task)
    with np.load(path) as npz:
        members = {name: npz[name] for name in npz.files}
    name = next(n for n, a in members.items() if a.dtype == np.float64 and a.size == 12)
    members[name] = members[name] + 4.0  # a valid archive, other numbers
    with path.open("wb") as fh:
        np.savez(fh, **members)
    CALLS.clear()
    _same(run_tasks([task], None, tmp_path, progress=False)[0], fresh[1])
    assert CALLS == [1]
    err = capsys.readouterr().err
    assert str(path) in err and "checksum" in err


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def test_reading_a_cache_entry_cannot_run_code(tmp_path, capsys, fresh):
    cache, marker = tmp_path / "cache", tmp_path / "ran"
    cache.mkdir()
    task = _tasks()[0]
    runner._cache_path(cache, task).write_bytes(pickle.dumps(_Evil(marker)))
    got = run_tasks([task], None, cache, progress=False)
    assert not marker.exists()
    _same(got[0], fresh[0])
    assert str(runner._cache_path(cache, task)) in capsys.readouterr().err


def test_a_cache_entry_holding_a_pickled_array_is_refused(tmp_path, capsys, fresh):
    task = _tasks()[0]
    run_tasks([task], None, tmp_path, progress=False)
    path = runner._cache_path(tmp_path, task)
    with np.load(path) as npz:
        members = {name: npz[name] for name in npz.files}
    first = next(n for n in members if n != "__entry__")
    members[first] = np.array([_Evil(tmp_path / "ran")], dtype=object)
    with path.open("wb") as fh:
        np.savez(fh, **members)
    CALLS.clear()
    _same(run_tasks([task], None, tmp_path, progress=False)[0], fresh[0])
    assert CALLS == [0] and not (tmp_path / "ran").exists()
    assert str(path) in capsys.readouterr().err


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600)])
def test_cache_entries_respect_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        run_tasks(_tasks(1), None, tmp_path, progress=False)
    finally:
        os.umask(old)
    assert runner._cache_path(tmp_path, _tasks(1)[0]).stat().st_mode & 0o777 == mode


def test_a_full_disk_under_the_cache_warns_once_and_the_run_goes_on(tmp_path, monkeypatch,
                                                                     capsys, fresh):
    real = os.replace

    def full(src, dst, *a, **k):
        if Path(dst).parent == tmp_path:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", full)
    got = run_tasks(_tasks(3), None, tmp_path, progress=False)
    assert CALLS == [0, 1, 2]
    for g, f in zip(got, fresh, strict=False):
        _same(g, f)
    err = capsys.readouterr().err
    assert err.count(os.strerror(errno.ENOSPC)) == 1 and str(tmp_path) in err
    assert not [p for p in tmp_path.iterdir()]  # no temporaries left behind


def test_a_folder_where_a_cache_entry_should_be_warns_and_the_run_goes_on(tmp_path, capsys,
                                                                          fresh):
    path = runner._cache_path(tmp_path, _tasks()[0])
    path.mkdir()
    got = run_tasks(_tasks(), None, tmp_path, progress=False)
    _same(got[0], fresh[0])
    assert str(path) in capsys.readouterr().err
    assert path.is_dir()


def test_a_cache_folder_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match=f"cache_dir {re.escape(str(tmp_path))}/f is not a folder"):
        run_tasks(_tasks(), None, tmp_path / "f", progress=False)


# ---- the fingerprint of the arguments --------------------------------------------------

def _arg(x, *, rng):
    return x


def _digest(arg):
    return Task(_arg, (arg,), (0,), 0).digest()


@dataclass(frozen=True)
class _Holder:
    values: np.ndarray


def _critiques(shape):
    M, A, d = shape
    return CritiqueSet(np.arange(48.0).reshape(M, A, d), np.ones((M, A), bool),
                       np.zeros((M, A), bool), np.zeros((M, A), bool))


def test_the_cache_key_covers_the_shape_of_a_data_set():
    assert _digest(_critiques((3, 4, 4))) != _digest(_critiques((4, 3, 4)))


def test_the_cache_key_covers_the_shape_and_dtype_of_an_array():
    x = np.arange(24.0)
    assert _digest(x.reshape(4, 6)) != _digest(x.reshape(6, 4))
    assert _digest(np.zeros(4, np.int32)) != _digest(np.zeros(2, np.int64))


@pytest.mark.parametrize("wrap", [lambda a: a, lambda a: (1, a), lambda a: {"x": a},
                                  lambda a: _Holder(a), lambda a: [{"y": (a,)}]],
                         ids=["array", "tuple", "dict", "dataclass", "nested"])
def test_the_cache_key_covers_every_element_of_a_long_array(wrap):
    a = np.zeros(10_000)
    b = a.copy()
    b[5_000] = 1.0  # numpy's repr shows neither
    assert _digest(wrap(a)) != _digest(wrap(b))
    assert _digest(wrap(a)) == _digest(wrap(a.copy()))


def test_an_argument_that_cannot_be_fingerprinted_is_refused():
    with pytest.raises(TypeError, match=r"argument 0: a builtins\.object"):
        _digest(object())


# ---- the worker processes ----------------------------------------------------------------

def _pid(i, *, rng):
    time.sleep(0.3)
    return os.getpid()


def _sleep_then_mark(path, *, rng):
    time.sleep(20)
    Path(path).touch()


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in "ZX"


def _wait_dead(pids, deadline_s=60.0):
    end = time.monotonic() + deadline_s
    while any(map(_alive, pids)) and time.monotonic() < end:
        time.sleep(0.2)
    return [p for p in pids if _alive(p)]


def test_workers_above_the_tasks_and_cores_start_one_process_per_task(capsys):
    workers = (os.cpu_count() or 1) + 2
    with make_executor(workers) as ex:
        pids = run_tasks([Task(_pid, (i,), (i,), 0) for i in range(2)], ex, None, progress=False)
        started = multiprocessing.active_children()
    assert len(started) <= 2 and set(pids) <= {p.pid for p in started}
    assert f"{workers} workers" in capsys.readouterr().err


def test_a_worker_count_that_is_not_a_positive_integer_is_refused():
    for workers in (0, 2.5, "2", True):
        with pytest.raises(ValueError, match=r"workers must be an integer >= 1; got"), \
                make_executor(workers):
            pass


def test_a_huge_worker_count_is_capped():
    with make_executor(10**12) as ex:
        assert run_tasks([Task(_pid, (0,), (0,), 0)], ex, None, progress=False)


def test_an_interrupt_cancels_the_queue_and_ends_the_workers(tmp_path):
    # Ctrl-C as in a terminal, also when pytest was started with SIGINT ignored (as a
    # background job of a non-interactive shell is): Python's own handler for the test
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _interrupt_the_queue(tmp_path)
    finally:
        signal.signal(signal.SIGINT, previous)


def _interrupt_the_queue(tmp_path):
    tasks = [Task(_sleep_then_mark, (str(tmp_path / f"done{i}"),), (i,), 0) for i in range(4)]
    seen: list[int] = []

    def interrupt():
        while len(multiprocessing.active_children()) < 2:
            time.sleep(0.1)
        time.sleep(1.0)  # the tasks have started
        seen.extend(p.pid for p in multiprocessing.active_children())
        os.kill(os.getpid(), signal.SIGINT)  # to the process, as Ctrl-C: the main thread

    threading.Thread(target=interrupt, daemon=True).start()
    with pytest.raises(KeyboardInterrupt), make_executor(2) as ex:
        run_tasks(tasks, ex, None, progress=False)
    assert len(seen) == 2 and not _wait_dead(seen, 10)
    time.sleep(0.5)
    assert not list(tmp_path.iterdir())  # no task ran to its end, none was started after


def test_workers_exit_when_their_parent_is_killed(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent("""
        import multiprocessing, sys, threading, time
        from critique.runner import Task, make_executor, run_tasks

        def nap(i, *, rng):
            time.sleep(120)

        def report():
            while len(multiprocessing.active_children()) < 2:
                time.sleep(0.1)
            print(*[p.pid for p in multiprocessing.active_children()], flush=True)

        if __name__ == "__main__":
            threading.Thread(target=report, daemon=True).start()
            with make_executor(2) as ex:
                run_tasks([Task(nap, (i,), (i,), 0) for i in range(2)], ex, None,
                          progress=False)
    """))
    env = {**os.environ, "PYTHONPATH": str(Path(runner.__file__).parents[1])}
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                            env=env, cwd=tmp_path)
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert len(pids) == 2 and all(map(_alive, pids))
    finally:
        proc.kill()
        proc.wait()
    assert not _wait_dead(pids, 60)


# ---- seed streams: one prefix per experiment ------------------------------------------

def test_every_experiment_has_its_own_seed_stream(monkeypatch):
    import critique.experiments as experiments
    import critique.studies as studies
    from critique.critics import SimulatedUser
    from critique.experiments import ExperimentSettings
    from critique.teach import TeachSettings

    assert len(set(runner.SEED_STREAMS.values())) == len(runner.SEED_STREAMS)
    used: dict[str, set[int]] = {}

    class Stop(Exception):
        pass

    def capture(name):
        def fake(tasks, *args, **kw):
            used.setdefault(name, set()).update(t.key[0] for t in tasks)
            raise Stop
        return fake

    settings = ExperimentSettings.quick()
    for name, call in (("table1", lambda: experiments.table1(settings, progress=False)),
                       ("table2", lambda: experiments.table2(settings, progress=False))):
        monkeypatch.setattr(experiments, "run_tasks", capture(name))
        with pytest.raises(Stop):
            call()
    user = SimulatedUser(look_rate=0.2)
    for study, task in (("user_model_variants", studies.user_model_task),
                        ("misspecification", studies.user_model_task),
                        ("naive_vs_all_battle", studies.loss_task)):
        monkeypatch.setattr(runner, "run_tasks", capture(study))
        with pytest.raises(Stop):
            runner.repeated_study(task, {"u": user}, (), 2,
                                  study=None if study != "misspecification" else study)

    def keys_of(name):
        def fake(seed, key):
            used.setdefault(name, set()).add(key[0])
            raise Stop
        return fake

    monkeypatch.setattr(studies, "run_tasks", capture("lambda_stability"))
    with pytest.raises(Stop):
        studies.stability_study({"u": user}, 1, TeachSettings(), 1)
    monkeypatch.setattr(studies, "task_rng", keys_of("naive_vs_all_synthetic"))
    with pytest.raises(Stop):
        studies.naive_vs_expected_all([0.5], [0.0], 1)
    import critique.conjectures as conjectures

    quick = conjectures.ConjectureSettings.quick()
    for name, call in (("conjectures reactions", conjectures.reaction_study),
                       ("conjectures estimators", conjectures.estimator_study)):
        monkeypatch.setattr(conjectures, "run_tasks", capture(name))
        with pytest.raises(Stop):
            call(quick, progress=False)
    # Table 1 collects before it practises: its first run_tasks call is the collection
    assert used.pop("table1") == {runner.SEED_STREAMS["table1 collect"]}
    assert used.pop("table2") == {runner.SEED_STREAMS["table2"]}
    for name, prefixes in used.items():
        assert prefixes == {runner.SEED_STREAMS[name]}, name


def test_table1_phases_draw_from_their_own_streams(monkeypatch):
    import critique.experiments as experiments
    from critique.experiments import ExperimentSettings
    from tests.test_experiments import _small_collection

    C = _small_collection()
    seen: list[tuple[int, ...]] = []
    frame = pd.DataFrame({"episodes": [0], "lambda": [0.0], "fits": [1],
                          "practice_battles": [0], "validation_battles": [2],
                          "test_battles": [3], "value": [1.0]})

    def fake(tasks, *args, **kw):
        seen.extend(t.key for t in tasks)
        if tasks[0].fn is experiments.collect_task:
            return [{"critiques": C, "history": pd.DataFrame({"fits": [1]})} for _ in tasks]
        return [frame for _ in tasks]

    monkeypatch.setattr(experiments, "run_tasks", fake)
    experiments.table1(ExperimentSettings.quick(), progress=False)
    by_fn = {}
    for key in seen:
        by_fn.setdefault(key[0], []).append(key)
    streams = runner.SEED_STREAMS
    assert sorted(by_fn) == sorted(streams[f"table1 {p}"]
                                   for p in ("collect", "rl", "rl_long", "practice"))
    assert len(set(seen)) == len(seen), "every task has its own key"


def test_a_study_must_name_its_stream():
    def custom_task(user, *, rng):
        return pd.DataFrame({"x": [1]})

    with pytest.raises(ValueError, match="study: custom_task has no default study"):
        runner.repeated_study(custom_task, {"u": 1}, (), 1)
    with pytest.raises(ValueError, match="stream: unknown experiment 'nope'"):
        runner.repeated_study(custom_task, {"u": 1}, (), 1, study="nope")
