"""`make reproduce`: regenerate every notebook, table and figure.

Executes every ``notebooks/NN_topic.ipynb`` in place with nbclient, in full mode
(``QUICK = False``), so the committed notebooks carry the outputs of a full run;
the notebooks in :data:`SEPARATE` (the paper's conjectures and the robustness
study, the longest; the README gives their minutes) only with ``--only`` (``make conjectures``,
``make robustness``);
the notebooks write ``figures/`` and ``data/results/``. Then ``docs/results.md``
(and the reference-score block of ``docs/battle.md``) is rendered from the new
tables by :func:`critique.report.write_results_md`. Prints what it ran and how
long each step took.

``OUT_DIR`` is injected relative to the notebook (``".."``: the notebooks run with
their own folder as the working directory), so the committed notebooks hold no
path of the machine that ran them.

Parameters are injected as papermill does: a new cell, tagged
``injected-parameters``, right after the cell tagged ``parameters``. ``--workers`` and
``--scheduler`` set ``WORKERS`` and ``SCHEDULER`` in the notebooks whose parameters
cell has them (02-05, 07 and 08), with a warning for the notebooks run without
them; the tables do not depend on either.

``--check`` regenerates nothing: it executes each notebook in a scratch copy of the
layout (the committed tables beside it, an empty task cache) and compares every table
it writes with the committed one, byte for byte (:func:`check_notebook`); it exits 1
when one differs. That tells whether this machine reproduces the committed tables.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

from critique.arithmetic import pinned
from critique.atomic import atomic_write

ROOT = Path(__file__).resolve().parent.parent
KERNEL = "critique"
CELL_TIMEOUT = 6 * 3600
"""Seconds one cell may run (the longest, notebook 07's Table 1 with every practice option,
takes about 2 hours on 2 cores)."""
SEPARATE = ("07_paper_conjectures", "08_robustness")
"""Notebooks too long for ``make reproduce``: run by ``--only`` (``make conjectures``,
``make robustness``)."""
COMMITTED = {"SCRIPTED": True}
"""Parameters that a notebook's own parameters cell must keep at these values to be run
here (notebook 00 with ``SCRIPTED = False`` is a person's session, not a result)."""


def inject_parameters(nb, parameters: dict) -> None:
    """Insert a cell assigning ``parameters`` after the cell tagged ``parameters``.

    Raises:
        ValueError: if the notebook has no cell tagged ``parameters``.
    """
    import nbformat

    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    if not tagged:
        raise ValueError("notebook has no cell tagged 'parameters'")
    source = "\n".join(f"{k} = {v!r}" for k, v in parameters.items())
    cell = nbformat.v4.new_code_cell(source, metadata={"tags": ["injected-parameters"]})
    nb.cells = [c for c in nb.cells if "injected-parameters" not in c.metadata.get("tags", [])]
    nb.cells.insert(tagged[0] + 1, cell)


def check_committed(nb, path: Path) -> None:
    """Raise if ``nb``'s parameters cell sets a :data:`COMMITTED` parameter otherwise.

    Raises:
        ValueError: naming the file, the parameter and the value found.
    """
    for cell in nb.cells:
        if "parameters" not in cell.metadata.get("tags", []):
            continue
        for name, value in COMMITTED.items():
            for m in re.finditer(rf"^{name}\s*=\s*([^#\n]*)", cell.source, re.MULTILINE):
                if m.group(1).strip() != repr(value):
                    raise ValueError(f"{path}: its parameters cell sets {name} = "
                                     f"{m.group(1).strip()}; set it back to {value!r} to run "
                                     "the notebook here (it is not a result otherwise)")


def parameter_names(nb) -> set[str]:
    """The names the cell tagged ``parameters`` assigns (``NAME = ...`` lines)."""
    return {m.group(1) for c in nb.cells if "parameters" in c.metadata.get("tags", [])
            for m in re.finditer(r"^([A-Z_][A-Z0-9_]*)\s*=", c.source, re.MULTILINE)}


def _parameter_names_of(path: Path) -> set[str]:
    import nbformat

    return parameter_names(nbformat.read(path, as_version=4))


def execute_notebook(path: Path, out: Path, parameters: dict, timeout: int = CELL_TIMEOUT
                     ) -> float:
    """Execute ``path`` with ``parameters`` (the kernel in ``kernel_env()``) and write the
    executed notebook to ``out`` atomically.

    Returns:
        The wall time in seconds.

    Raises:
        ValueError: from :func:`check_committed`, before anything runs.
    """
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    check_committed(nb, path)
    inject_parameters(nb, parameters)
    start = time.perf_counter()
    NotebookClient(nb, timeout=timeout, kernel_name=KERNEL,
                   resources={"metadata": {"path": str(path.parent)}}).execute(env=kernel_env())
    with atomic_write(out, "w") as fh:
        nbformat.write(nb, fh)
    return time.perf_counter() - start


def kernel_env(environ: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a notebook's kernel.

    Args:
        environ: the caller's environment (default ``os.environ``).

    Returns:
        A copy of ``environ`` without ``MPLBACKEND``, so that matplotlib's inline backend
        shows every figure in the executed notebook even when the caller runs with
        ``MPLBACKEND=Agg`` (as ``make test`` does), and with the kernels pinned
        (:func:`critique.arithmetic.pinned`).
    """
    return {k: v for k, v in pinned(os.environ if environ is None else environ).items()
            if k != "MPLBACKEND"}


def out_dir_for(notebook: Path, root: Path = ROOT) -> str:
    """The ``OUT_DIR`` to inject: ``root`` relative to ``notebook``'s folder (``".."``)."""
    return Path(os.path.relpath(root, notebook.parent)).as_posix()


def compare_tables(written: Path, committed: Path) -> str:
    """``"identical"``, ``"not committed"``, or where the CSV ``written`` first differs
    from ``committed`` (its line number and both lines, shortened)."""
    if not committed.exists():
        return "not committed"
    new, old = written.read_bytes(), committed.read_bytes()
    if new == old:
        return "identical"
    a, b = new.decode().splitlines(), old.decode().splitlines()
    line = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y),
                min(len(a), len(b)))
    new_line, old_line = ((rows[line][:100] if line < len(rows) else "(no line)")
                          for rows in (a, b))
    return (f"differs at line {line + 1}: {new_line!r}, committed {old_line!r}"
            f" ({len(a)} lines, committed {len(b)})")


def check_notebook(path: Path, parameters: dict, root: Path | None = None) -> dict[str, str]:
    """Execute a copy of ``path`` in a scratch copy of ``root``'s layout and compare each
    table (CSV under ``data/results``) that it writes with ``root``'s, by
    :func:`compare_tables`.

    The scratch layout holds the notebook, an empty ``figures/`` and the committed
    tables (a notebook may read another's), not the task cache, so every task is
    computed afresh; nothing under ``root`` (default: the repository) is written.

    Returns:
        The verdict for each table the notebook wrote, by file name.
    """
    root = ROOT if root is None else root
    with tempfile.TemporaryDirectory(prefix="critique-check-") as scratch:
        out = Path(scratch)
        results = out / "data" / "results"
        results.mkdir(parents=True)
        (out / "figures").mkdir()
        (out / "notebooks").mkdir()
        for table in (root / "data" / "results").glob("*.*"):
            if table.is_file():  # the tables and their provenance, not the task cache .cache/
                shutil.copy2(table, results / table.name)
        before = {p.name: p.stat().st_mtime_ns for p in results.glob("*.csv")}
        copy = Path(shutil.copy(path, out / "notebooks" / path.name))
        execute_notebook(copy, copy, {**parameters, "OUT_DIR": out_dir_for(copy, out)})
        return {p.name: compare_tables(p, root / "data" / "results" / p.name)
                for p in sorted(results.glob("*.csv"))
                if before.get(p.name) != p.stat().st_mtime_ns}


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m critique.reproduce`` with ``argv`` (default ``sys.argv[1:]``);
    returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m critique.reproduce", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="run the notebooks in QUICK mode")
    parser.add_argument("--seed", type=int, default=0, help="the notebooks' SEED (default 0)")
    parser.add_argument("--only", nargs="+", metavar="NOTEBOOK",
                        help="run only these notebooks (names without .ipynb, e.g. "
                             "08_robustness); by default every notebook but "
                             + ", ".join(SEPARATE))
    parser.add_argument("--workers", type=int, metavar="N",
                        help="WORKERS, the local worker processes of the notebooks that have "
                             "it (their default: 2)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="SCHEDULER, a dask scheduler (tcp://host:8786) for the notebooks "
                             "that have it")
    parser.add_argument("--check", action="store_true",
                        help="regenerate nothing: run each notebook in a scratch copy and "
                             "compare its tables with the committed ones (exit 1 if any "
                             "differs)")
    args = parser.parse_args(argv)
    if args.seed < 0:
        parser.error(f"--seed must be >= 0; got {args.seed}")
    if args.workers is not None and args.workers < 1:
        parser.error(f"--workers must be >= 1; got {args.workers}")
    optional = {k: v for k, v in (("WORKERS", args.workers), ("SCHEDULER", args.scheduler))
                if v is not None}
    found = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    if args.only:
        unknown = sorted(set(args.only) - {p.stem for p in found})
        if unknown:
            parser.error(f"--only: no notebook {', '.join(unknown)} in notebooks/ (there are "
                         f"{', '.join(p.stem for p in found)})")
        notebooks = [p for p in found if p.stem in args.only]
    else:
        notebooks = [p for p in found if p.stem not in SEPARATE]
    if not notebooks:
        print("make reproduce: there are no notebooks yet (notebooks/NN_topic.ipynb); "
              "nothing to regenerate.")
        return 0
    if args.check:
        return _check(notebooks, {"QUICK": args.quick, "SEED": args.seed}, optional)
    total = 0.0
    for path in notebooks:
        print(f"executing {path.relative_to(ROOT)} ...", flush=True)
        seconds = execute_notebook(path, path, {"QUICK": args.quick, "SEED": args.seed,
                                                "OUT_DIR": out_dir_for(path, ROOT),
                                                **_applicable(path, optional)})
        total += seconds
        print(f"  done in {seconds:.1f} s", flush=True)
    print(f"make reproduce: executed {len(notebooks)} notebook(s) in {total:.1f} s")
    if args.quick:
        print("QUICK run: docs/results.md left as it is (it shows the full tables)")
    else:
        from critique.report import write_results_md

        written = write_results_md(ROOT / "data" / "results", ROOT / "docs")
        print("rendered " + ", ".join(str(p.relative_to(ROOT)) for p in written))
    return 0


def _applicable(path: Path, optional: dict) -> dict:
    """The entries of ``optional`` that ``path``'s parameters cell has; warns of the others."""
    names = _parameter_names_of(path) if optional else set()
    ignored = sorted(set(optional) - names)
    if ignored:
        print(f"  warning: {path.name} has no parameter {', '.join(ignored)}; "
              f"--{'/--'.join(k.lower() for k in ignored)} does not apply to it",
              file=sys.stderr, flush=True)
    return {k: v for k, v in optional.items() if k in names}


def _check(notebooks: list[Path], parameters: dict, optional: dict) -> int:
    """``--check``: :func:`check_notebook` for each notebook, printed; 1 if a table differs."""
    differ = 0
    for path in notebooks:
        print(f"checking {path.relative_to(ROOT)} in a scratch copy ...", flush=True)
        start = time.perf_counter()
        verdicts = check_notebook(path, {**parameters, **_applicable(path, optional)})
        for name, verdict in verdicts.items():
            print(f"  {name}: {verdict}", flush=True)
        differ += sum(v.startswith("differs") for v in verdicts.values())
        print(f"  {len(verdicts)} table(s) in {time.perf_counter() - start:.1f} s", flush=True)
    print(f"make reproduce --check: {differ} table(s) differ from the committed ones")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
