"""Running experiment tasks on any ``concurrent.futures.Executor``, with a disk cache.

A *task* is a top-level function and its arguments (numbers, strings, arrays,
tuples, dicts and dataclasses of those, data sets), plus a *key*: a tuple of small
ints naming the task inside its experiment. The task's random generator comes from
``np.random.SeedSequence(seed, spawn_key=key)``, so a task gives the same result
whichever worker runs it, in whatever order, on one process, many, or a dask
cluster (whose workers have the same kind of CPU and the same libraries: the
compiled kernels' last bits depend on the CPU).

Seed streams. The first element of every key names the experiment (``SEED_STREAMS``),
so that no two experiments run with the same seed draw from the same stream:

====== ========================= =================================================
prefix experiment                task keys
====== ========================= =================================================
1      table1 collect            ``(1, user)``: a Table 1 user's critique collection
2      table1 rl                 ``(2, map, run)``: pure RL, 100 episodes
3      table1 rl_long            ``(3, map, run)``: pure RL, 500 episodes
4      table1 practice           ``(4, user, percent, run)``: practice from a cut
5      table2                    ``(5, participant, system)``, captive or not (the two
                                 clocks see the same sessions, on purpose)
6      user_model_variants       ``(6, user, repeat)`` (``repeated_study``)
7      misspecification          ``(7, user, repeat)``
8      naive_vs_all_battle       ``(8, user, repeat)``
9      naive_vs_all_synthetic    ``(9, p_single, noise, seed)`` (``studies``)
10     lambda_stability          ``(10, user, run)`` (``studies.stability_study``)
11     table1_robustness         Table 1 over fresh collections (``robustness``)
12     table2_robustness         Table 2 over fresh draws (``robustness``)
13     conjectures reactions     ``(13, draw, participant, system)`` (``conjectures``)
14     conjectures estimators    ``(14, map, run)`` (``conjectures``)
15     conjectures step weights  ``(15, map, run)`` (``conjectures``)
16-19  (reserved)                free for new experiments: add them to ``SEED_STREAMS``
====== ========================= =================================================

A finished task is written to ``cache_dir/<name>-<hash>.npz`` (``critique.cache``:
a format that cannot run code when read), where the hash covers the function, its
arguments (every array's dtype, shape and bytes), the key, the seed, the package
version, the package's code that the task can run, the versions of Python and of the
libraries in the provenance records (``critique.tables.versions``), and the machine
that rounds the numbers (``critique.tables.machine``: the CPU, the one the compiled
kernels are built for, numpy's SIMD extensions, OpenBLAS's kernels; so no result of
other code, other libraries or another kind of machine is reused); an interrupted
experiment run again only computes what is missing. The package's code that a task
can run is the import closure (``critique.sources.import_closure``: every package
module they can import, found statically) of the modules of its function, of its
arguments' classes, functions and bound methods, and of this module (which runs
every task and, through ``critique.cache``, stores its result), with every file of
the package that is not Python source (the saved expert); when the function or an
argument comes from code that is neither the package's nor an installed library's
(a notebook, a local script), every file of the package. The experiments' tasks
live in ``critique.tasks``, which imports none of the code that summarises results,
so a change to ``critique.stats``, the tables' assembly, the reports or the figures
reuses the cached sessions. The hashes of the code are computed once per process.

An entry that cannot be used (unreadable, damaged, another task's) is reported on
stderr with its path and recomputed; an entry that cannot be written (a full disk, a
folder in its place) is reported with its path, once per ``run_tasks`` call, and the
run goes on without it.

Local workers (``make_executor``) are started on demand, so never more than the
tasks queued; they ignore SIGINT (the main process handles it), are ended when the
executor's block exits with an exception (Ctrl-C included: the queue is
cancelled and the running tasks are stopped), and exit by themselves within a
second when their parent process dies (``kill -9`` included).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import multiprocessing
import os
import platform
import signal
import sys
import sysconfig
import threading
import time
import types
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from critique.cache import EntryError, fingerprint, read_entry, write_entry
from critique.checks import integer
from critique.sources import PACKAGE_ROOT, import_closure

__all__ = ["MAX_WORKERS", "SEED_STREAMS", "Task", "make_executor", "repeated_study", "run_tasks",
           "stream", "task_rng"]

MAX_WORKERS = 1024
"""The most local worker processes ``make_executor`` starts (each holds a Python and numpy)."""
SEED_STREAMS: dict[str, int] = {
    "table1 collect": 1, "table1 rl": 2, "table1 rl_long": 3, "table1 practice": 4,
    "table2": 5, "user_model_variants": 6, "misspecification": 7, "naive_vs_all_battle": 8,
    "naive_vs_all_synthetic": 9, "lambda_stability": 10, "table1_robustness": 11,
    "table2_robustness": 12, "conjectures reactions": 13, "conjectures estimators": 14,
    "conjectures step weights": 15}
"""The first key element of every experiment's tasks (the table in the module docstring)."""

_DEFAULT_STREAM = {"user_model_task": "user_model_variants", "loss_task": "naive_vs_all_battle"}


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args, rng=task_rng(seed, key))``.

    Attributes:
        fn: a module-level function (picklable).
        args: its positional arguments (picklable; see ``critique.cache.fingerprint``
            for the kinds the cache key covers).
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
        """A hash of everything that determines the result (see the module docstring).

        Raises:
            TypeError: if an argument is of a kind whose content cannot be hashed.
        """
        h = hashlib.sha256()
        modules = _key_modules({self.fn.__module__, *_modules_of(self.args)})
        for part in (self.fn.__module__, self.fn.__qualname__, _code_digest(modules),
                     repr(self.key), repr(self.seed)):
            h.update(part.encode())
        for i, arg in enumerate(self.args):
            try:
                h.update(fingerprint(arg))
            except TypeError as exc:
                raise TypeError(f"task {self.name}: argument {i}: {exc}") from None
        return h.hexdigest()[:20]


def _modules_of(value: Any) -> set[str]:
    """The modules of the code that ``value`` brings into a task: the classes of it and
    of what it holds (tuples, lists, dicts, dataclass fields), the functions and
    classes among them, and the objects that bound methods belong to."""
    found: set[str] = set()
    todo = [value]
    while todo:
        v = todo.pop()
        found.add(type(v).__module__)
        if isinstance(v, (type, types.FunctionType, types.BuiltinFunctionType)):
            found.add(getattr(v, "__module__", None) or "builtins")
        elif isinstance(v, types.MethodType):
            todo += [v.__func__, v.__self__]
        elif isinstance(v, (tuple, list)):
            todo += v
        elif isinstance(v, dict):
            todo += [*v.keys(), *v.values()]
        elif dataclasses.is_dataclass(v) and not isinstance(v, type):
            todo += [getattr(v, f.name) for f in dataclasses.fields(v)]
    return found


_LIBRARY_PATHS = tuple(Path(p).resolve() for p in {
    sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib", "purelib", "platlib")})


def _is_library(module: str) -> bool:
    """Whether ``module`` is Python's or an installed library's (covered by the versions
    in the key), not code of the user's (a notebook's ``__main__``, a local script)."""
    if module == "__main__":
        return False
    file = getattr(sys.modules.get(module), "__file__", None)
    if file is None:  # built into the interpreter
        return module in sys.builtin_module_names or module == "builtins"
    path = Path(file).resolve()
    return any(path.is_relative_to(p) for p in _LIBRARY_PATHS)


def _key_modules(modules: set[str]) -> tuple[str, ...]:
    """The modules ``_code_digest`` covers for a task that runs code from ``modules``:
    the package's own, and ``critique.runner`` (which runs and stores every task), or
    ``__main__`` (standing for every file of the package) when one is neither the
    package's nor a library's."""
    package = {m for m in modules if m.split(".")[0] == PACKAGE_ROOT.name}
    outside = {m for m in modules - package if not _is_library(m)}
    return tuple(sorted(package | {"critique.runner"} | ({"__main__"} if outside else set())))


@functools.cache
def _code_digest(modules: tuple[str, ...], root: Path = PACKAGE_ROOT) -> str:
    """A hash of the package files that can change the result of a task that runs code
    of ``modules`` (as ``_key_modules`` gives them): their import closure
    (``critique.sources.import_closure``) when all are package modules, every file of
    the package when one is not (code from elsewhere, say a notebook, may call
    anything), and every file that is not Python source (data, such as the saved
    expert); then the versions (``critique``'s, Python's, the libraries') and the
    machine record of the provenance (CPU, numba's target, numpy's SIMD, BLAS kernels).
    Computed once per process: a package edited while a kernel runs needs a restart."""
    from critique.tables import machine, versions

    files = {p for p in root.rglob("*") if p.is_file()
             and "__pycache__" not in p.relative_to(root).parts}
    inside = [m for m in modules if m.split(".")[0] == root.name]
    if len(inside) == len(modules):  # else: every file, as for code outside the package
        reach = {f for m in inside for f in import_closure(m, root)}
        files = {p for p in files if p.suffix != ".py" or p in reach}
    h = hashlib.sha256()
    for path in sorted(files):
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    h.update(json.dumps(versions(), sort_keys=True).encode())
    h.update(f"{platform.machine()} {json.dumps(machine(), sort_keys=True)}".encode())
    return h.hexdigest()


def task_rng(seed: int, key: Sequence[int]) -> np.random.Generator:
    """The generator of the task ``key`` of an experiment seeded with ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=tuple(key)))


def _execute(task: Task) -> Any:
    return task.fn(*task.args, rng=task_rng(task.seed, task.key))


def _cache_path(cache_dir: Path, task: Task) -> Path:
    return cache_dir / f"{task.name}-{task.digest()}.npz"


def _say(message: str) -> None:
    tqdm.write(message, file=sys.stderr)


class _Cache:
    """The cache folder of one ``run_tasks`` call: reads, and writes that warn once."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise ValueError(f"cache_dir {self.folder} is not a folder")
        self.warned = False
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            self._cannot_write(self.folder, exc)

    def read(self, task: Task) -> tuple[bool, Any]:
        path = _cache_path(self.folder, task)
        try:
            return True, read_entry(path, task.digest())
        except FileNotFoundError:
            return False, None
        except EntryError as exc:
            _say(f"cache entry {path}: {exc}; recomputing it")
            return False, None

    def write(self, task: Task, value: Any) -> None:
        path = _cache_path(self.folder, task)
        try:
            write_entry(path, task.digest(), value)
        except (OSError, TypeError) as exc:
            self._cannot_write(path, exc)

    def _cannot_write(self, path: Path, exc: Exception) -> None:
        if not self.warned:
            self.warned = True
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            _say(f"warning: cannot write the cache entry {path} ({reason}); the run goes on "
                 f"without caching what cannot be written (no further warnings)")


def run_tasks(tasks: Sequence[Task], executor: Executor | None, cache_dir: str | Path | None,
              desc: str = "tasks", progress: bool = True) -> list[Any]:
    """Run ``tasks`` (cached ones are read, not run); results in the order of ``tasks``.

    Args:
        tasks: the tasks.
        executor: where to run them; ``None`` runs them in this process, in order.
        cache_dir: the cache folder (created if missing); ``None`` disables caching.
        desc: label of the progress bar.
        progress: show a progress bar (with an ETA) on stderr.

    Raises:
        ValueError: if ``cache_dir`` exists and is not a folder.
    """
    cache = None if cache_dir is None else _Cache(cache_dir)
    results: list[Any] = [None] * len(tasks)
    todo = []
    for i, task in enumerate(tasks):
        found, value = cache.read(task) if cache else (False, None)
        if found:
            results[i] = value
        else:
            todo.append(i)
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc, disable=not progress,
               unit="task", dynamic_ncols=True)

    def finish(i: int, value: Any) -> None:
        results[i] = value
        if cache is not None:
            cache.write(tasks[i], value)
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
            except BaseException:  # a failed task or an interrupt: drop the queued ones
                for fut in futures:
                    fut.cancel()
                raise
    finally:
        bar.close()
    return results


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)  # the parent died (its results have nowhere to go)


def _worker_init(parent: int) -> None:
    """In each local worker: leave Ctrl-C to the parent, and exit when the parent dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True,
                     name="critique-watch-parent").start()


def _end(pool: ProcessPoolExecutor) -> None:
    """Cancel the queue of ``pool`` and stop its workers, running tasks included."""
    procs = list((pool._processes or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(5)
        if proc.exitcode is None:
            proc.kill()
            proc.join()


@contextmanager
def _dask_executor(scheduler: str, timeout: float) -> Iterator[Executor]:
    from dask.distributed import Client

    try:
        client = Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ConnectionError(f"cannot reach the dask scheduler at {scheduler} within "
                              f"{timeout:g} s ({exc})") from None
    with client:
        yield client.get_executor()


@contextmanager
def make_executor(workers: int | None = None, scheduler: str | None = None, *,
                  timeout: float = 10.0) -> Iterator[Executor | None]:
    """The executor of an experiment, as a context manager.

    Args:
        workers: local worker processes (default: all cores); 1 runs in this process.
            More than the cores is allowed, with a warning on stderr; at most
            ``MAX_WORKERS`` are used, and a process is only started for a queued task.
        scheduler: the address of a ``dask.distributed`` scheduler; overrides ``workers``.
        timeout: seconds to wait for the scheduler to answer.

    Raises:
        ValueError: if ``workers`` < 1.
        ConnectionError: if the scheduler does not answer within ``timeout``.

    Local workers are started with ``spawn`` and one BLAS and one numba thread each, so that
    ``workers`` processes use ``workers`` cores. If the block raises (a failed task,
    Ctrl-C, ``SystemExit`` from a SIGTERM handler), the queue is cancelled and the
    workers are terminated rather than waited for.
    """
    if scheduler is not None:
        with _dask_executor(scheduler, timeout) as ex:
            yield ex
        return
    cores = os.cpu_count() or 1
    if workers is None:
        workers = cores
    integer("workers", workers, 1)
    if workers == 1:
        yield None
        return
    if workers > cores:
        _say(f"warning: {workers} workers on {cores} cores: tasks will share the cores"
             + (f"; using {MAX_WORKERS}" if workers > MAX_WORKERS else ""))
    saved = {v: os.environ.get(v)
             for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")}
    os.environ.update(dict.fromkeys(saved, "1"))  # inherited by the spawned workers
    try:
        pool = ProcessPoolExecutor(min(workers, MAX_WORKERS), initializer=_worker_init,
                                   initargs=(os.getpid(),),
                                   mp_context=multiprocessing.get_context("spawn"))
        try:
            yield pool
        except BaseException:
            _end(pool)
            raise
        pool.shutdown(wait=True)
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


def stream(name: str) -> int:
    """The seed-stream prefix of the experiment ``name`` (``SEED_STREAMS``).

    Raises:
        ValueError: naming the known experiments if ``name`` is not one of them.
    """
    if name not in SEED_STREAMS:
        raise ValueError(f"stream: unknown experiment {name!r}; known: {', '.join(SEED_STREAMS)}")
    return SEED_STREAMS[name]


def repeated_study(task: Callable[..., pd.DataFrame], users: Mapping[Any, Any],
                   args: tuple, repeats: int, seed: int = 0, executor=None, cache_dir=None,
                   progress: bool = False, study: str | None = None) -> pd.DataFrame:
    """``task(user, *args, rng=...)`` for every user and ``repeats`` fresh collections.

    Args:
        task: a module-level function, such as ``critique.studies.user_model_task``
            or ``loss_task``.
        users: the simulated users (``critique.critics.SimulatedUser``), by a label
            that becomes the ``user`` column.
        args: the task's arguments after the user.
        repeats: critique collections per user.
        seed: the study's seed; task ``(p, i, r)`` (user ``i``, repeat ``r``) draws from
            ``SeedSequence(seed, spawn_key=(p, i, r))``, where ``p`` is the study's prefix.
        executor, cache_dir, progress: as in :func:`run_tasks`.
        study: the study's name in ``SEED_STREAMS``, which gives the prefix ``p``; by
            default ``"user_model_variants"`` for ``user_model_task`` and
            ``"naive_vs_all_battle"`` for ``loss_task`` (another study with the same
            task, such as ``"misspecification"``, must name itself).

    Returns:
        The tasks' rows with the columns ``user`` and ``repeat`` added.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1; got {repeats}")
    if study is None:
        if task.__name__ not in _DEFAULT_STREAM:
            raise ValueError(f"study: {task.__name__} has no default study; name one of "
                             f"{', '.join(SEED_STREAMS)}")
        study = _DEFAULT_STREAM[task.__name__]
    prefix = stream(study)
    keys = list(users)
    tasks = [Task(task, (users[k], *args), (prefix, i, r), seed)
             for i, k in enumerate(keys) for r in range(repeats)]
    done = run_tasks(tasks, executor, cache_dir, task.__name__, progress)
    return pd.concat([frame.assign(user=keys[t.key[1]], repeat=t.key[2])
                      for t, frame in zip(tasks, done, strict=True)], ignore_index=True)
