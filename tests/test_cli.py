"""The command line: determinism across executors, resumption, bad arguments and
folders, all-or-nothing table sets, and interrupts that end the workers.

The ``slow`` tests run ``python -m critique table1 --quick`` on notebook 04's QUICK task
cache (it must compute nothing and write the notebook's tables), and ``table2 --quick``
(seconds) on two workers, on one worker, on a dask cluster, and killed part way on two
workers then resumed on one.
"""

import errno
import os
import re
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import pandas as pd
import pytest

from critique import __main__ as cli
from critique.data import CritiqueSet
from critique.tables import write_table

CSV = ("table", "runs", "cells", "rl_long", "collection", "work")


def _cli(*args, extra_env=None, **kw):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", **(extra_env or {})}
    return subprocess.run([sys.executable, "-m", "critique", *args], capture_output=True,
                          text=True, env=env, timeout=900, **kw)


def _tables(out: Path) -> dict[str, bytes]:
    return {name: (out / f"table1_quick_{name}.csv").read_bytes() for name in CSV}


@pytest.mark.slow
def test_quick_table1_equals_notebook_04s_from_its_cache(quick_runs, tmp_path):
    """``table1 --quick`` on notebook 04's QUICK task cache computes nothing and writes
    the notebook's tables byte for byte, in the paper's layout."""
    out, _ = quick_runs
    cache = out / "data" / "results" / ".cache"
    before = sorted(p.name for p in cache.iterdir())
    r = _cli("table1", "--quick", "--workers", "1", "--out", str(tmp_path), "--cache", str(cache))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in cache.iterdir()) == before  # every task was read
    mine = _tables(tmp_path)
    assert mine == _tables(out / "data" / "results")
    lines = mine["table"].decode().splitlines()
    assert lines[0].split(",") == ["map", "user", "percent"] + [str(e) for e in range(0, 101, 10)]
    rows = [tuple(line.split(",")[:3]) for line in lines[1:]]
    expect = []
    for map, users in (("map1", ("User 3", "User 4")), ("map2", ("User 1", "User 2"))):
        expect += [(map, "RL", "0")] + [(map, u, p) for u in users for p in ("25", "50", "75",
                                                                               "100")]
    assert rows == expect


def _tables2(out: Path) -> dict[str, bytes]:
    tables = {p.name: p.read_bytes() for p in sorted(out.glob("table2_quick_*.csv"))}
    assert set(tables) == {"table2_quick_table.csv", "table2_quick_participants.csv"}
    return tables


@pytest.fixture(scope="module")
def reference2(tmp_path_factory):
    # Table 2 (20 sessions, seconds) rather than Table 1 (a minute): the same runner
    out = tmp_path_factory.mktemp("table2_workers2")
    r = _cli("table2", "--quick", "--workers", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return _tables2(out)


@pytest.mark.slow
def test_one_worker_from_an_empty_cache_gives_identical_csvs(reference2, tmp_path):
    r = _cli("table2", "--quick", "--workers", "1", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert re.search(r"(?<!\d)0/20", r.stderr)  # every task computed here, none read from a cache
    assert _tables2(tmp_path) == reference2


@pytest.mark.slow
def test_dask_cluster_gives_identical_csvs(reference2, tmp_path):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        r = _cli("table2", "--quick", "--scheduler", cluster.scheduler_address,
                 "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert _tables2(tmp_path) == reference2


@pytest.mark.slow
def test_a_run_killed_part_way_and_resumed_on_one_worker_gives_identical_csvs(reference2,
                                                                              tmp_path):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "critique", "table2", "--quick", "--workers", "2",
           "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    cache = tmp_path / ".cache"
    deadline = time.monotonic() + 600
    while len(list(cache.glob("*.npz"))) < 6 and proc.poll() is None:
        assert time.monotonic() < deadline, "the run made no progress"
        time.sleep(0.1)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(cache.glob("*.npz")))
    assert not (tmp_path / "table2_quick_table.csv").exists() and 6 <= done < 20
    r = _cli("table2", "--quick", "--workers", "1", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert f"{done}/20" in r.stderr  # resumed: the cached tasks are not run again
    assert _tables2(tmp_path) == reference2


@pytest.mark.parametrize(("args", "message"), [
    (["table1", "--workers", "0"], "expected a positive integer"),
    (["table1", "--workers", "two"], "expected a positive integer"),
    (["teach", "--user", "Nobody"], "unknown user 'Nobody'"),
    (["teach", "--user", "User 1", "--system", "magic"], "invalid choice: 'magic'"),
    (["table3"], "invalid choice: 'table3'"),
    (["table1", "--seed", "-1"], "argument --seed: expected a seed (an integer >= 0), got -1"),
    (["table1", "--not-captive"], "unrecognized arguments: --not-captive"),
    (["teach", "--system", "supervised"], "--system supervised needs a --user"),
])
def test_bad_arguments_fail_clearly(args, message):
    r = _cli(*args)
    assert r.returncode != 0 and message in r.stderr, r.stderr


def test_teach_out_writes_the_history_and_the_policies(tmp_path, capsys):
    import json

    assert cli.main(["teach", "--system", "rl", "--stages", "2", "--out", str(tmp_path)]) == 0
    history = pd.read_csv(tmp_path / "teach_history.csv")
    saved = json.loads((tmp_path / "teach_theta.json").read_text())
    assert list(history["stage"]) == [1, 2] and len(saved["theta"]) == 27
    assert saved["stage"] == 2  # the policies of the history's last stage, written as a set
    assert saved["best_value"] == pytest.approx(history["best_value"].iloc[-1], rel=1e-5)
    assert saved["settings"]["system"] == "rl" and saved["seed"] == 0
    assert (tmp_path / "teach_history.provenance.json").is_file()
    assert capsys.readouterr().out.count("stage") == 2
    again = tmp_path / "again"
    assert cli.main(["teach", "--system", "rl", "--stages", "2", "--out", str(again)]) == 0
    for name in ("teach_history.csv", "teach_theta.json"):  # the same seed, the same files
        assert (again / name).read_bytes() == (tmp_path / name).read_bytes(), name


def test_write_tables_writes_its_texts_in_the_set_or_nothing(tmp_path, monkeypatch):
    frame = pd.DataFrame({"a": [1]})
    (tmp_path / "t.json").write_text("old")
    calls = []

    def failing(path, text, **kw):
        calls.append(path)
        raise OSError("disk full")

    monkeypatch.setattr("critique.atomic.write_text", failing)
    with pytest.raises(OSError, match="disk full"):
        cli.write_tables({"t": (frame, tmp_path / "t.csv", False)}, {"seed": 0},
                         {tmp_path / "t.json": "new"})
    assert calls and not (tmp_path / "t.csv").exists()  # the table waited for the text
    assert (tmp_path / "t.json").read_text() == "old"
    monkeypatch.undo()
    cli.write_tables({"t": (frame, tmp_path / "t.csv", False)}, {"seed": 0},
                     {tmp_path / "t.json": "new"})
    assert (tmp_path / "t.json").read_text() == "new" and (tmp_path / "t.csv").is_file()
    with pytest.raises(ValueError, match="must share one folder"):
        cli.write_tables({"t": (frame, tmp_path / "t.csv", False)}, {},
                         {tmp_path / "sub" / "t.json": "x"})


def test_teach_out_that_is_a_file_fails_before_the_session(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    assert cli.main(["teach", "--system", "rl", "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr()
    assert f"--out {tmp_path / 'f'}: not a folder" in err.err and "stage" not in err.out


# ---- folders, schedulers and table sets -------------------------------------------------

def _error_line(r):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "error:" in lines[0], r.stderr
    return lines[0]


def test_an_out_folder_that_is_a_file_fails_clearly(tmp_path):
    (tmp_path / "f").write_text("x")
    line = _error_line(_cli("table1", "--quick", "--out", str(tmp_path / "f")))
    assert f"--out {tmp_path / 'f'}" in line


def test_a_cache_folder_that_is_a_file_fails_clearly(tmp_path):
    (tmp_path / "f").write_text("x")
    line = _error_line(_cli("table1", "--quick", "--out", str(tmp_path / "out"),
                            "--cache", str(tmp_path / "f")))
    assert f"--cache {tmp_path / 'f'}" in line


def _main_as_nobody(argv):
    """``cli.main(argv)`` in a forked child, as user nobody if we are root (root writes
    anywhere); returns its exit status and stderr."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        code = 99
        try:
            os.close(read)
            os.dup2(write, 2)
            sys.stderr = os.fdopen(2, "w", closefd=False)
            if os.geteuid() == 0:
                os.setgid(65534)
                os.setuid(65534)
            code = cli.main(argv)
        except BaseException:
            traceback.print_exc()
        finally:
            sys.stderr.flush()
            os._exit(code)
    os.close(write)
    with os.fdopen(read) as fh:
        err = fh.read()
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]), err


def test_a_read_only_out_folder_fails_before_computing():
    base = Path(tempfile.mkdtemp())  # outside pytest's 0700 folders, so that nobody can enter
    try:
        base.chmod(0o777)
        out, cache = base / "out", base / "cache"
        out.mkdir()
        out.chmod(0o555)
        cache.mkdir()
        cache.chmod(0o777)
        code, err = _main_as_nobody(["table1", "--quick", "--workers", "1", "--out", str(out),
                                     "--cache", str(cache)])
        line = _error_line(subprocess.CompletedProcess([], code, "", err))
        assert f"--out {out}" in line and "cannot write" in line
        assert not list(cache.iterdir())  # nothing was computed
    finally:
        out.chmod(0o755)
        shutil.rmtree(base)


def test_an_unreachable_scheduler_fails_clearly(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    line = _error_line(_cli("table1", "--quick", "--out", str(tmp_path),
                            "--scheduler", f"tcp://127.0.0.1:{port}"))
    assert f"tcp://127.0.0.1:{port}" in line and "scheduler" in line


def _small_tables(settings, seed, executor, cache_dir):
    return {name: pd.DataFrame({"x": [1.5, 2.5]}, index=pd.Index(["a", "b"], name="k"))
            for name in CSV}


def test_a_table_set_is_written_whole_or_not_at_all(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("critique.experiments.table1", _small_tables)
    old = tmp_path / "table1_quick_table.csv"
    old.write_text("old\n")
    calls = []

    def failing(frame, path, prov, index=True):
        calls.append(path)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return write_table(frame, path, prov, index=index)

    monkeypatch.setattr(write_table.__module__ + ".write_table", failing)
    assert cli.main(["table1", "--quick", "--workers", "1", "--out", str(tmp_path)]) == 2
    assert len(calls) == 3
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == \
        ["table1_quick_table.csv"] and old.read_text() == "old\n"
    assert "error:" in capsys.readouterr().err


def test_a_failed_rename_puts_the_old_table_set_back(tmp_path, monkeypatch):
    old = {n: f"old {n}\n" for n in ("a.csv", "b.csv")}
    for n, text in old.items():
        (tmp_path / n).write_text(text)
    frames = {n: (pd.DataFrame({"x": [1.0]}), tmp_path / n, False) for n in ("a.csv", "b.csv",
                                                                          "c.csv")}
    real, done = os.replace, []

    def flaky(src, dst, *a, **k):
        if Path(dst).parent == tmp_path and Path(src).parent != tmp_path:
            done.append(dst)
            if len(done) == 2:
                raise OSError(errno.EIO, os.strerror(errno.EIO))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", flaky)
    with pytest.raises(OSError, match=os.strerror(errno.EIO)):
        cli.write_tables(frames, {"seed": 0})
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == old


def test_a_table_set_lands_with_its_provenance(tmp_path):
    frames = {n: (pd.DataFrame({"x": [1.0]}), tmp_path / n, False) for n in ("a.csv", "b.csv")}
    assert cli.write_tables(frames, {"seed": 0}) == [tmp_path / "a.csv", tmp_path / "b.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "a.csv", "a.provenance.json", "b.csv", "b.provenance.json"]


def test_not_captive_changes_only_captive(tmp_path, monkeypatch):
    from critique.experiments import ExperimentSettings

    seen = []

    def table2(settings, seed, executor, cache_dir):
        seen.append(settings)
        return _small_tables(settings, seed, executor, cache_dir)

    monkeypatch.setattr("critique.experiments.table2", table2)
    assert cli.main(["table2", "--quick", "--not-captive", "--workers", "1",
                     "--out", str(tmp_path)]) == 0
    assert seen == [ExperimentSettings(**{**ExperimentSettings.quick().__dict__,
                                          "captive": False})]


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_tables_and_data_sets_respect_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        path = write_table(pd.DataFrame({"x": [1.0]}), tmp_path / "t.csv", {"seed": 0})
        crit = CritiqueSet([[[1.0]]], [[True]], [[True]], [[False]]).save(tmp_path / "c.npz")
    finally:
        os.umask(old)
    for p in (path, path.with_suffix(".provenance.json"), crit):
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask, p


# ---- interrupts ------------------------------------------------------------------------

def _children(pid: int) -> list[int]:
    out = []
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] not in "ZX":
            out.append(int(stat_file.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in "ZX"
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_a_run_ends_all_its_workers(tmp_path, sig):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    # SIGINT as in a terminal even when these tests run with it ignored (as a background
    # job of a non-interactive shell does): the run must start with the default disposition
    proc = subprocess.Popen([sys.executable, "-m", "critique", "table1", "--quick", "--workers",
                             "2", "--out", str(tmp_path)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while len(kids := _children(proc.pid)) < 3 and proc.poll() is None:  # 2 + the tracker
            assert time.monotonic() < deadline, "the workers did not start"
            time.sleep(0.2)
        time.sleep(1.0)
        kids = _children(proc.pid)
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)  # as Ctrl-C in a terminal: the whole group
        else:
            proc.send_signal(sig)
        err = proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 128 + sig, err
    assert "interrupted" in err.strip().splitlines()[-1]
    end = time.monotonic() + 30
    while any(map(_alive, kids)) and time.monotonic() < end:
        time.sleep(0.2)
    assert not [p for p in kids if _alive(p)]
