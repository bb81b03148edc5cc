"""Command line: ``python -m critique table1|table2|teach ...`` (see ``--help``).

Bad arguments, output or cache folders that cannot be written (checked before
anything is computed), an unreachable scheduler and I/O errors end the run with one
``error:`` line on stderr and exit status 2. SIGINT (Ctrl-C) and SIGTERM cancel the
queued tasks, end the worker processes and exit with 128 + the signal's number. A
table set is written whole or not at all (``write_tables``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

_QUICK = ("shrink the run (ExperimentSettings.quick()): 3 lambdas (0, 0.5, 1), 4 validation "
          "and 20 test battles per policy, fits of at most 10 iterations, ")
QUICK_HELP = {
    "table1": _QUICK + "1 run per cell, pure RL to 100 episodes only; the table keeps its "
              "layout (1-2 minutes on 2 workers)",
    "table2": _QUICK + "sessions of 10 and 20 minutes; the table keeps its layout",
}
TEACH_HELP = ("one teaching session (Algorithm 1) of a simulated user, printed stage by stage: "
              "labels in C, practice episodes |T|, the chosen lambda, its validated value and "
              "the best so far (mean battle score), the stage's wall time")


def _int_at_least(low: int, what: str):
    """An argparse type: an integer >= ``low``, described as ``what`` in errors."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value
    return parse


_positive = _int_at_least(1, "a positive integer")
_seed = _int_at_least(0, "a seed (an integer >= 0)")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m critique",
        description="Experiments of 'Reinforcement Learning via Practice and Critique Advice'.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, what in (("table1", "Table 1: simulated users' critiques plus practice"),
                       ("table2", "Table 2: the simulated user study")):
        p = sub.add_parser(name, help=what, description=what)
        p.add_argument("--quick", action="store_true", help=QUICK_HELP[name])
        p.add_argument("--workers", type=_positive, default=None,
                       help="local worker processes (default: all cores; 1 = this process)")
        p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on a dask.distributed scheduler at ADDRESS instead")
        p.add_argument("--out", type=Path, default=Path("data/results"), metavar="DIR",
                       help="where the CSV tables go (default: data/results)")
        p.add_argument("--cache", type=Path, default=None, metavar="DIR",
                       help="task cache (default: DIR/.cache); finished tasks are not rerun")
        p.add_argument("--seed", type=_seed, default=0, help="experiment seed (default 0)")
        if name == "table2":
            p.add_argument("--not-captive", action="store_true",
                           help="the user does not wait through practice stages")
    p = sub.add_parser("teach", help="one teaching session, printed stage by stage",
                       description=TEACH_HELP)
    p.add_argument("--user", default=None,
                   help="a profile: 'User 1'..'User 4', 'P01'..'P10' (not needed for --system rl)")
    p.add_argument("--system", choices=("combined", "supervised", "rl"), default="combined",
                   help="combined (critique and practice, lambda by validation), supervised "
                        "(lambda = 0) or rl (lambda = 1, no user); default combined")
    p.add_argument("--map", choices=("map1", "map2"), default=None,
                   help="the map (default: the profile's map; map1 without a profile)")
    p.add_argument("--stages", type=_positive, default=10, help="stages to run (default 10)")
    p.add_argument("--seed", type=_seed, default=0, help="session seed (default 0)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="after every stage, write DIR/teach_history.csv (one row per stage) "
                        "and DIR/teach_theta.json (theta, best_theta, best_value)")
    return parser


def _writable_folder(path: Path, flag: str) -> None:
    """Create ``path`` if missing and check that a file can be written in it.

    Raises:
        ValueError: naming ``flag`` and ``path``, if ``path`` is not a writable folder.
    """
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag} {path}: not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{flag} {path}: cannot create the folder ({exc.strerror})") from None
    try:
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise ValueError(f"{flag} {path}: cannot write there ({exc.strerror})") from None


def _dead_staging(folder: Path) -> None:
    """Remove the staging folders of ``write_tables`` runs that are no longer running."""
    from critique.atomic import _alive

    for stage in folder.glob(".tables.*.tmp"):
        pid = stage.name.split(".")[2]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(stage, ignore_errors=True)


def write_tables(tables: Mapping[str, tuple[Any, Path, bool]], prov: dict[str, Any],
                 texts: Mapping[Path, str] | None = None) -> list[Path]:
    """Write a set of tables (CSV and provenance, ``critique.tables.write_table``), and
    of ``texts``, whole or not at all.

    Every file is first written to a staging folder beside the targets; only when
    all are written are they renamed into place. If a rename fails, the files
    already renamed are put back as they were (or removed, if new).

    Args:
        tables: per table, ``(frame, path, index)``; all paths in one folder.
        prov: the provenance record written beside each table.
        texts: more files of the set, ``{path: text}`` (UTF-8), in the same folder.

    Returns:
        The paths of the tables, in order.

    Raises:
        ValueError: if the paths are not all in one folder.
        OSError: if a file cannot be written; no target has changed.
    """
    from critique.atomic import write_text
    from critique.tables import write_table

    texts = dict(texts or {})
    folders = {Path(path).parent for _, path, _ in tables.values()} | {
        Path(path).parent for path in texts}
    if len(folders) != 1:
        raise ValueError(f"write_tables: the tables must share one folder; got {sorted(folders)}")
    folder = folders.pop()
    folder.mkdir(parents=True, exist_ok=True)
    _dead_staging(folder)
    stage = Path(tempfile.mkdtemp(dir=folder, prefix=f".tables.{os.getpid()}.", suffix=".tmp"))
    backup = stage / ".old"
    backup.mkdir()
    placed: list[tuple[Path, bool]] = []  # (target, had an old version)
    try:
        for frame, path, index in tables.values():
            write_table(frame, stage / Path(path).name, prov, index=index)
        for path, text in texts.items():
            write_text(stage / Path(path).name, text)
        names = sorted(p.name for p in stage.iterdir() if p != backup)
        try:
            for name in names:
                target = folder / name
                had = target.exists()
                if had:
                    os.link(target, backup / name)
                os.replace(stage / name, target)
                placed.append((target, had))
        except BaseException:
            for target, had in reversed(placed):
                with contextlib.suppress(OSError):
                    if had:
                        os.replace(backup / target.name, target)
                    else:
                        target.unlink()
            raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return [Path(path) for _, path, _ in tables.values()]


def _tables(args: argparse.Namespace) -> int:
    cache = args.cache if args.cache is not None else args.out / ".cache"
    _writable_folder(args.out, "--out")
    _writable_folder(cache, "--cache" if args.cache is not None else "--out (its .cache)")

    from critique.experiments import ExperimentSettings, table1, table2
    from critique.runner import make_executor
    from critique.tables import provenance

    settings = ExperimentSettings.quick() if args.quick else ExperimentSettings()
    not_captive = getattr(args, "not_captive", False)
    if not_captive:
        settings = dataclasses.replace(settings, captive=False)
    suffix = "_quick" if args.quick else ""
    start = time.perf_counter()
    with make_executor(args.workers, args.scheduler) as executor:
        run = table1 if args.command == "table1" else table2
        out = run(settings, seed=args.seed, executor=executor, cache_dir=cache)
    prov = provenance(settings, args.seed, command=" ".join(sys.argv[1:]))
    tag = args.command + ("_not_captive" if not_captive else "")
    paths = write_tables({name: (frame, args.out / f"{tag}{suffix}_{name}.csv", name == "table")
                          for name, frame in out.items()}, prov)
    for path in paths:
        print(f"wrote {path}")
    print(out["table"].round(1).to_string())
    print(f"{args.command}: {time.perf_counter() - start:.1f} s")
    return 0


def _teach(args: argparse.Namespace) -> int:
    import numpy as np

    from critique.profiles import get_profile
    from critique.tables import provenance
    from critique.teach import TeachingSession, TeachSettings

    if args.user is None and args.system != "rl":
        raise ValueError(f"--system {args.system} needs a --user to give critiques")
    profile = None if args.user is None else get_profile(args.user)
    if args.out is not None:
        _writable_folder(args.out, "--out")
    critic = profile.user if profile is not None and args.system != "rl" else None
    map = args.map or (profile.map if profile is not None else "map1")
    session = TeachingSession(TeachSettings(system=args.system, map=map), critic,
                              rng=np.random.default_rng(args.seed))
    prov = provenance(session.settings, args.seed, command=" ".join(sys.argv[1:]),
                      user=args.user)
    for _ in range(args.stages):
        row = session.run_stage()
        print(f"stage {row['stage']:2d}  labels {row['labels']:4d}  |T| {row['episodes']:4d}  "
              f"lambda {row['lambda']:.1f}  value {row['value']:7.1f}  "
              f"best {row['best_value']:7.1f}  ({row['wall_time_s']:.1f} s)", flush=True)
        if args.out is not None:
            _save_teaching(session, args.out, prov)
    return 0


def _save_teaching(session: Any, out: Path, prov: dict[str, Any]) -> None:
    """``teach --out``: the history (CSV with provenance; without the wall times, so that
    the same seed gives the same files) and the policies (JSON) of the same stage, written
    as one set (``write_tables``)."""
    import json

    from critique.battle import FEATURE_NAMES

    best = session.best_theta
    policies = {"feature_names": list(FEATURE_NAMES), "stage": len(session.history),
                "theta": session.theta.tolist(),
                "best_theta": None if best is None else best.tolist(),
                "best_value": float(session.best_value), **prov}
    write_tables({"history": (session.frame().drop(columns="wall_time_s"),
                              out / "teach_history.csv", False)}, prov,
                 {out / "teach_theta.json": json.dumps(policies, indent=2, default=str) + "\n"})


class _Terminated(BaseException):
    """Raised in the main thread by SIGTERM, so that the workers are ended on the way out."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Terminated


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m critique`` with ``argv`` (default ``sys.argv[1:]``); returns the
    exit status (module docstring for the commands)."""
    args = _parser().parse_args(argv)
    prog = f"python -m critique {args.command}"
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None
    try:
        return _teach(args) if args.command == "teach" else _tables(args)
    except (ValueError, OSError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted (SIGINT); the workers were ended", file=sys.stderr)
        return 128 + signal.SIGINT
    except _Terminated:
        print(f"{prog}: interrupted (SIGTERM); the workers were ended", file=sys.stderr)
        return 128 + signal.SIGTERM
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
