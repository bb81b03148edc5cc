"""Command line: ``python -m critique table1|table2|teach ...`` (see ``--help``)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

QUICK_HELP = ("shrink the run: " + "1 run per cell, 3 lambdas (0, 0.5, 1), 4 validation and 20 "
              "test battles per policy, fits of at most 10 iterations, pure RL to 100 episodes "
              "only, Table 2 sessions of 10/20 minutes; the table keeps its layout "
              "(a table in under a minute)")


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
        p.add_argument("--quick", action="store_true", help=QUICK_HELP)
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
    p = sub.add_parser("teach", help="one teaching session, printed stage by stage")
    p.add_argument("--user", default=None,
                   help="a profile: 'User 1'..'User 4', 'P01'..'P10' (not needed for --system rl)")
    p.add_argument("--system", choices=("combined", "supervised", "rl"), default="combined")
    p.add_argument("--map", choices=("map1", "map2"), default=None,
                   help="the map (default: the profile's map; map1 without a profile)")
    p.add_argument("--stages", type=_positive, default=10, help="stages to run (default 10)")
    p.add_argument("--seed", type=_seed, default=0, help="session seed (default 0)")
    return parser


def _tables(args: argparse.Namespace) -> int:
    from critique.experiments import ExperimentSettings, table1, table2
    from critique.runner import make_executor
    from critique.tables import provenance, write_table

    settings = ExperimentSettings.quick() if args.quick else ExperimentSettings()
    not_captive = getattr(args, "not_captive", False)
    if not_captive:
        settings = ExperimentSettings(**{**settings.__dict__, "captive": False})
    suffix = "_quick" if args.quick else ""
    cache = args.cache if args.cache is not None else args.out / ".cache"
    start = time.perf_counter()
    with make_executor(args.workers, args.scheduler) as executor:
        run = table1 if args.command == "table1" else table2
        out = run(settings, seed=args.seed, executor=executor, cache_dir=cache)
    prov = provenance(settings, args.seed, command=" ".join(sys.argv[1:]))
    tag = args.command + ("_not_captive" if not_captive else "")
    for name, frame in out.items():
        path = write_table(frame, args.out / f"{tag}{suffix}_{name}.csv", prov,
                           index=name == "table")
        print(f"wrote {path}")
    print(out["table"].round(1).to_string())
    print(f"{args.command}: {time.perf_counter() - start:.1f} s")
    return 0


def _teach(args: argparse.Namespace) -> int:
    import numpy as np

    from critique.profiles import get_profile
    from critique.teach import TeachingSession, TeachSettings

    if args.user is None and args.system != "rl":
        raise ValueError(f"--system {args.system} needs a --user to give critiques")
    profile = None if args.user is None else get_profile(args.user)
    critic = None if args.system == "rl" else profile.user  # a profile unless rl (above)
    map = args.map or (profile.map if profile is not None else "map1")
    session = TeachingSession(TeachSettings(system=args.system, map=map), critic,
                              rng=np.random.default_rng(args.seed))
    for _ in range(args.stages):
        row = session.run_stage()
        print(f"stage {row['stage']:2d}  labels {row['labels']:4d}  |T| {row['episodes']:4d}  "
              f"lambda {row['lambda']:.1f}  value {row['value']:7.1f}  "
              f"best {row['best_value']:7.1f}  ({row['wall_time_s']:.1f} s)", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return _teach(args) if args.command == "teach" else _tables(args)
    except ValueError as exc:
        print(f"python -m critique {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
