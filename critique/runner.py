"""Running experiment tasks on any ``concurrent.futures.Executor``, with a disk cache.

A *task* is a top-level function and its arguments (frozen dataclasses, strings,
tuples of ints and data sets), plus a *key*: a tuple of small ints naming the task
inside its experiment. The task's random generator comes from
``np.random.SeedSequence(seed, spawn_key=key)``, so a task gives the same result
whichever worker runs it, in whatever order, on one process, many, or a dask
cluster (whose workers have the same kind of CPU and the same libraries: the
compiled kernels' last bits depend on the CPU).

A finished task is written to ``cache_dir/<name>-<hash>.pkl``, where the hash
covers the function, its arguments, the key, the seed, the package version, the
source code of the package, the versions of Python and of the libraries in the
provenance records (``critique.tables.versions``), and the CPU the compiled
kernels are built for (so no result of other code, other libraries or another
kind of machine is reused); an interrupted experiment run again only computes
what is missing. A cache file
that cannot be read is reported on stderr and recomputed (and rewritten).
"""

from __future__ import annotations

import functools
import hashlib
import json
import multiprocessing
import os
import pickle
import platform
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

import critique
from critique.atomic import atomic_write

__all__ = ["Task", "make_executor", "repeated_study", "run_tasks", "task_rng"]


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args, rng=task_rng(seed, key))``.

    Attributes:
        fn: a module-level function (picklable).
        args: its positional arguments (picklable, with a stable ``repr``).
        key: small non-negative ints naming the task within its experiment.
        seed: the experiment's seed.
    """

    fn: Callable[..., Any]
    args: tuple[Any, ...]
    key: tuple[int, ...]
    seed: int

    @property
    def name(self) -> str:
        """``fn``'s name and the key, e.g. ``practice_run-1-2-0``."""
        return "-".join([self.fn.__name__, *map(str, self.key)])

    def digest(self) -> str:
        """A hash of everything that determines the result."""
        h = hashlib.sha256()
        for part in (self.fn.__module__, self.fn.__qualname__, _code_digest(),
                     repr(self.key), repr(self.seed)):
            h.update(part.encode())
        for arg in self.args:
            h.update(_fingerprint(arg))
        return h.hexdigest()[:20]


@functools.cache
def _code_digest() -> str:
    """A hash of every source file of the package, the versions (``critique``'s,
    Python's, the libraries') and the CPU."""
    import llvmlite.binding

    from critique.tables import versions

    h = hashlib.sha256()
    for path in sorted(Path(critique.__file__).parent.rglob("*.py")):
        h.update(path.read_bytes())
    h.update(json.dumps(versions(), sort_keys=True).encode())
    h.update(f"{platform.machine()} {llvmlite.binding.get_host_cpu_name()}".encode())
    return h.hexdigest()


def _fingerprint(arg: Any) -> bytes:
    if hasattr(arg, "_fields") and hasattr(arg, "features"):  # a data set: hash its arrays
        h = hashlib.sha256()
        for name in arg._fields:
            h.update(np.ascontiguousarray(getattr(arg, name)).tobytes())
        return h.digest()
    return repr(arg).encode()


def task_rng(seed: int, key: Sequence[int]) -> np.random.Generator:
    """The generator of the task ``key`` of an experiment seeded with ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=tuple(key)))


def _execute(task: Task) -> Any:
    return task.fn(*task.args, rng=task_rng(task.seed, task.key))


def _cache_path(cache_dir: Path, task: Task) -> Path:
    return cache_dir / f"{task.name}-{task.digest()}.pkl"


def _read_cache(path: Path) -> tuple[bool, Any]:
    if not path.exists():
        return False, None
    try:
        with path.open("rb") as fh:
            return True, pickle.load(fh)
    except Exception as exc:  # a truncated or foreign file: say so, recompute
        print(f"cache file {path} is unreadable ({exc!r}); recomputing it", file=sys.stderr)
        return False, None


def _write_cache(path: Path, value: Any) -> None:
    with atomic_write(path) as fh:
        pickle.dump(value, fh, protocol=pickle.HIGHEST_PROTOCOL)


def run_tasks(tasks: Sequence[Task], executor: Executor | None, cache_dir: str | Path | None,
              desc: str = "tasks", progress: bool = True) -> list[Any]:
    """Run ``tasks`` (cached ones are read, not run); results in the order of ``tasks``.

    Args:
        tasks: the tasks.
        executor: where to run them; ``None`` runs them in this process, in order.
        cache_dir: the cache folder (created if missing); ``None`` disables caching.
        desc: label of the progress bar.
        progress: show a progress bar (with an ETA) on stderr.
    """
    cache = None if cache_dir is None else Path(cache_dir)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
    results: list[Any] = [None] * len(tasks)
    todo = []
    for i, task in enumerate(tasks):
        found, value = _read_cache(_cache_path(cache, task)) if cache else (False, None)
        if found:
            results[i] = value
        else:
            todo.append(i)
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc, disable=not progress,
               unit="task", dynamic_ncols=True)

    def finish(i: int, value: Any) -> None:
        results[i] = value
        if cache is not None:
            _write_cache(_cache_path(cache, tasks[i]), value)
        bar.update(1)

    try:
        if executor is None:
            for i in todo:
                finish(i, _execute(tasks[i]))
        else:
            futures: dict[Future, int] = {executor.submit(_execute, tasks[i]): i for i in todo}
            try:
                for fut in as_completed(futures):
                    finish(futures[fut], fut.result())
            except BaseException:  # a failed task: do not wait for the queued ones
                for fut in futures:
                    fut.cancel()
                raise
    finally:
        bar.close()
    return results


@contextmanager
def make_executor(workers: int | None = None, scheduler: str | None = None
                  ) -> Iterator[Executor | None]:
    """The executor of an experiment, as a context manager.

    Args:
        workers: local worker processes (default: all cores); 1 runs in this process.
        scheduler: the address of a ``dask.distributed`` scheduler; overrides ``workers``.

    Local workers are started with ``spawn`` and one BLAS thread each, so that
    ``workers`` processes use ``workers`` cores.
    """
    if scheduler is not None:
        from dask.distributed import Client

        with Client(scheduler) as client:
            yield client.get_executor()
        return
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"workers must be >= 1; got {workers}")
    if workers == 1:
        yield None
        return
    saved = {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    os.environ.update(dict.fromkeys(saved, "1"))  # inherited by the spawned workers
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            yield ex
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


def repeated_study(task: Callable[..., pd.DataFrame], users: Mapping[Any, Any],
                   args: tuple, repeats: int, seed: int = 0, executor=None, cache_dir=None,
                   progress: bool = False) -> pd.DataFrame:
    """``task(user, *args, rng=...)`` for every user and ``repeats`` fresh collections.

    Args:
        task: a module-level function, such as ``critique.studies.user_model_task``
            or ``loss_task``.
        users: the simulated users (``critique.critics.SimulatedUser``), by a label
            that becomes the ``user`` column.
        args: the task's arguments after the user.
        repeats: critique collections per user.
        seed: the study's seed; task ``(i, r)`` (user ``i``, repeat ``r``) draws from
            ``SeedSequence(seed, spawn_key=(i, r))``.
        executor, cache_dir, progress: as in :func:`run_tasks`.

    Returns:
        The tasks' rows with the columns ``user`` and ``repeat`` added.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1; got {repeats}")
    keys = list(users)
    tasks = [Task(task, (users[k], *args), (i, r), seed)
             for i, k in enumerate(keys) for r in range(repeats)]
    done = run_tasks(tasks, executor, cache_dir, task.__name__, progress)
    return pd.concat([frame.assign(user=keys[t.key[0]], repeat=t.key[1])
                      for t, frame in zip(tasks, done, strict=True)], ignore_index=True)
