"""Fixtures shared by the tests (helpers live in ``tests/helpers.py``)."""

import multiprocessing
import shutil
from concurrent.futures import ProcessPoolExecutor

import nbformat
import numpy as np
import pytest

from critique.reproduce import execute_notebook, out_dir_for
from tests.helpers import NOTEBOOKS


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20101)


QUICK_SECONDS: dict[str, float] = {}  # wall time of each notebook's QUICK run (quick_runs)


def pytest_terminal_summary(terminalreporter):
    """After a run that executed the QUICK notebooks, their wall times (two run at once)."""
    if QUICK_SECONDS:
        terminalreporter.write_line("QUICK notebooks, wall seconds (two at a time): " + ", ".join(
            f"{stem[:2]} {sec:.0f}" for stem, sec in QUICK_SECONDS.items()))


@pytest.fixture(scope="session")
def quick_runs(tmp_path_factory):
    """Execute every notebook once in QUICK mode, as `make reproduce` runs it but in a
    copy of the layout: the notebook in ``out/notebooks``, run there, with the relative
    ``OUT_DIR`` it injects (``".."``). Two at a time, each in its own kernel (on two
    cores one notebook's serial parts overlap with another's); their outputs land in
    ``out``, under names no two notebooks share. Used by ``test_notebooks.py`` and by the
    CLI's Table 1 test, which reads notebook 04's task cache."""
    out = tmp_path_factory.mktemp("quick")
    (out / "notebooks").mkdir()
    pool = ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn"))
    try:
        runs = {}
        for path in NOTEBOOKS:
            copy = shutil.copy(path, out / "notebooks" / path.name)
            params = {"QUICK": True, "SEED": 0, "OUT_DIR": out_dir_for(copy, out)}
            runs[path.stem] = pool.submit(execute_notebook, copy, copy, params, 600)
        for stem, future in runs.items():
            QUICK_SECONDS[stem] = future.result()
    finally:  # a failed notebook cancels the ones not started
        pool.shutdown(cancel_futures=True)
    return out, {stem: nbformat.read(out / "notebooks" / f"{stem}.ipynb", as_version=4)
                 for stem in runs}
