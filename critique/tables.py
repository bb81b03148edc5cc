"""Writing result tables with their provenance.

Every table is a CSV written atomically, with ``<name>.provenance.json`` beside
it: the settings, the seed, the package versions, the git commit and the machine.
The same seed gives byte-identical tables on any number of workers of one machine.
Another CPU may round differently (OpenBLAS and numpy choose their kernels by CPU, and
that choice moves the fits, so the critiques and battles built on them drift apart;
``critique.arithmetic`` pins the kernels against it), so the machine is recorded
(:func:`machine`): the one that writes the table, which on a dask cluster is the
client's, not the workers'.
"""

from __future__ import annotations

import importlib
import json
import platform
import subprocess
from dataclasses import asdict, is_dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

import critique
from critique.atomic import write_text

__all__ = ["machine", "provenance", "versions", "write_table"]

_PACKAGES = ("numpy", "scipy", "pandas", "cvxpy", "gymnasium", "matplotlib", "dask", "numba")


_REPOSITORY = Path(__file__).resolve().parent.parent


def _git_commit(root: Path = _REPOSITORY) -> str | None:
    """The commit of the repository at ``root``, with ``-dirty`` if its source has changed;
    ``None`` outside a git repository."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=root, timeout=10, check=True)
        # dirty: a tracked file changed outside the generated outputs (notebooks run in
        # place, figures, tables) and the prose (docs/results.md, which `make reproduce`
        # renders before `make conjectures` runs, and every other Markdown file), or a
        # file in the package that git does not track
        dirty = any(subprocess.run(["git", "status", "--porcelain", *args],
                                   capture_output=True, text=True, timeout=10,
                                   cwd=root).stdout.strip()
                    for args in (["--untracked-files=no", "--", ".", ":!notebooks", ":!figures",
                                  ":!data", ":!*.md"],
                                 ["--untracked-files=normal", "--", "critique"]))
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def machine() -> dict[str, Any]:
    """What this machine's floating-point results depend on: the CPU model, the CPU that
    numba compiles for, numpy's SIMD extensions found at run time, and OpenBLAS's kernels."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((line.split(":", 1)[1].strip() for line in fh
                        if line.startswith("model name")), cpu)
    except OSError:
        pass
    out: dict[str, Any] = {"cpu": cpu}
    try:
        import llvmlite.binding as llvm

        out["numba_target"] = llvm.get_host_cpu_name()
    except ImportError:  # pragma: no cover - numba is a dependency
        out["numba_target"] = None
    out["numpy_simd"] = None
    for module in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):  # 2.x, 1.x
        try:
            features = importlib.import_module(module).__cpu_features__
        except (ImportError, AttributeError):
            continue
        out["numpy_simd"] = sorted(k for k, on in features.items() if on)
        break
    from threadpoolctl import threadpool_info

    out["blas"] = sorted({f"{i.get('internal_api')} {i.get('architecture')}"
                          for i in threadpool_info() if i.get("user_api") == "blas"})
    return out


def versions() -> dict[str, str | None]:
    """The versions of critique, Python and the libraries a result depends on."""
    found: dict[str, str | None] = {"critique": critique.__version__,
                                    "python": platform.python_version()}
    for name in _PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def provenance(settings: Any, seed: int, **extra: Any) -> dict[str, Any]:
    """The provenance record of a result: settings, seed, versions, git commit, machine."""
    if is_dataclass(settings) and not isinstance(settings, type):  # an instance
        settings = asdict(settings)
    return {"settings": settings, "seed": seed, "versions": versions(),
            "git_commit": _git_commit(), "machine": machine(), **extra}


def write_table(frame: pd.DataFrame, path: str | Path, prov: dict[str, Any],
                index: bool = True) -> Path:
    """Write ``frame`` as CSV at ``path`` and its provenance beside it, both atomically.

    Floats are written with 6 significant digits, so the same numbers give
    byte-identical files.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, frame.to_csv(index=index, float_format="%.6g", lineterminator="\n"))
    write_text(path.with_suffix(".provenance.json"),
                 json.dumps(prov, indent=2, default=str) + "\n")
    return path
