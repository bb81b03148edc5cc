"""`make bench`: run every benchmark on one core, write benchmarks/results.json and
render benchmarks/README.md from it (``benchmarks/report.py``).

BLAS threads are pinned to 1 before numpy is imported, so the figures are
per-core figures whatever the machine.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import importlib  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from critique.atomic import write_text  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
SUITES = ("bench_core", "bench_battle", "bench_peer", "bench_experiments", "bench_widget")


def main() -> None:
    from critique.tables import machine

    results = {"python": platform.python_version(), "numpy": np.__version__,
               "machine": platform.machine(), "cpu": machine(), "cpus": os.cpu_count(),
               "threads": 1}
    for name in SUITES:
        if not (HERE / f"{name}.py").exists():
            continue
        print(f"running {name} ...", flush=True)
        results[name] = importlib.import_module(name).run()
    write_text(HERE / "results.json", json.dumps(results, indent=2) + "\n")
    for name in SUITES:
        for key, value in results.get(name, {}).items():
            for sub, v in (value.items() if isinstance(value, dict) else [("", value)]):
                if isinstance(v, float):
                    print(f"{name:17s} {key + (' ' + sub if sub else ''):40s} {v:12.4g}")
    print(f"written {HERE / 'results.json'}")
    from report import write_readme

    print(f"written {write_readme(HERE)}")


if __name__ == "__main__":
    main()
