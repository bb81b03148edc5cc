"""The command line: determinism across executors, resumption, and bad arguments.

These run ``python -m critique table1 --quick`` three times (about a minute each).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

CSV = ("table", "runs", "cells", "rl_long", "collection", "work")


def _cli(*args, **kw):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "critique", *args], capture_output=True,
                          text=True, env=env, timeout=900, **kw)


def _tables(out: Path) -> dict[str, bytes]:
    return {name: (out / f"table1_quick_{name}.csv").read_bytes() for name in CSV}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("workers2")
    r = _cli("table1", "--quick", "--workers", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return _tables(out)


def test_quick_table_has_the_paper_layout(reference):
    lines = reference["table"].decode().splitlines()
    assert lines[0].split(",") == ["map", "user", "percent"] + [str(e) for e in range(0, 101, 10)]
    rows = [tuple(line.split(",")[:3]) for line in lines[1:]]
    expect = []
    for map, users in (("map1", ("User 3", "User 4")), ("map2", ("User 1", "User 2"))):
        expect += [(map, "RL", "0")] + [(map, u, p) for u in users for p in ("25", "50", "75",
                                                                               "100")]
    assert rows == expect


def test_dask_cluster_gives_identical_csvs(reference, tmp_path):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        r = _cli("table1", "--quick", "--scheduler", cluster.scheduler_address,
                 "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert _tables(tmp_path) == reference


def test_one_worker_killed_half_way_and_resumed_gives_identical_csvs(reference, tmp_path):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "critique", "table1", "--quick", "--workers", "1",
           "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    cache = tmp_path / ".cache"
    deadline = time.monotonic() + 600
    while len(list(cache.glob("*.pkl"))) < 12 and proc.poll() is None:
        assert time.monotonic() < deadline, "the run made no progress"
        time.sleep(0.2)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(cache.glob("*.pkl")))
    assert not (tmp_path / "table1_quick_table.csv").exists() and 12 <= done < 24
    r = _cli("table1", "--quick", "--workers", "1", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert f"{done - 4}/20" in r.stderr  # resumed: the cached tasks are not run again
    assert _tables(tmp_path) == reference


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
