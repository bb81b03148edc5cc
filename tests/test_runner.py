"""The task runner: a failed task stops the run without waiting for the queued ones,
and the cache key changes with the environment."""

import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from critique import runner
from critique.runner import Task, run_tasks


def _slow_or_failing(i, *, rng):
    if i == 0:
        raise RuntimeError("task 0 fails")
    time.sleep(0.2)
    return i


def test_a_failed_task_cancels_the_queued_ones(tmp_path):
    tasks = [Task(_slow_or_failing, (i,), (i,), 0) for i in range(8)]
    with ThreadPoolExecutor(1) as ex, pytest.raises(RuntimeError, match="task 0 fails"):
        run_tasks(tasks, ex, tmp_path, progress=False)
    # At most the task that had already started when task 0 failed was run.
    assert len(list(tmp_path.glob("*.pkl"))) <= 1


def test_the_cache_key_covers_library_versions(monkeypatch):
    task = Task(_slow_or_failing, (1,), (1,), 0)
    before = task.digest()
    runner._code_digest.cache_clear()
    monkeypatch.setattr("critique.tables.versions", lambda: {"numpy": "0.0"})
    try:
        assert task.digest() != before
    finally:
        runner._code_digest.cache_clear()
