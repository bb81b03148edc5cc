"""Atomic tables with their provenance, and the git commit they record."""

import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from critique.tables import _git_commit, provenance, write_table


def test_write_table_is_atomic_and_writes_provenance(tmp_path):
    path = tmp_path / "t.csv"
    write_table(pd.DataFrame({"x": [1, 2]}), path, {"seed": 0}, index=False)
    assert path.read_text().splitlines() == ["x", "1", "2"]
    assert (tmp_path / "t.provenance.json").exists()
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_git_commit_is_dirty_for_source_changes_but_not_for_outputs(tmp_path):
    def git(*args):
        return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
                              cwd=tmp_path, check=True, capture_output=True,
                              text=True).stdout.strip()

    git("init", "-q")
    for name in ("critique/a.py", "data/t.csv", "notebooks/n.ipynb", "docs/results.md",
                 "README.md"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_text("x\n")
    git("add", ".")
    git("commit", "-q", "-m", "c")
    assert _git_commit(tmp_path) == git("rev-parse", "HEAD")
    (tmp_path / "data/t.csv").write_text("y\n")  # a regenerated output
    (tmp_path / "data/new.csv").write_text("y\n")
    (tmp_path / "docs/results.md").write_text("y\n")  # rendered from the tables
    (tmp_path / "README.md").write_text("y\n")  # prose
    (tmp_path / ".gitignore").write_text("__pycache__/\n")
    git("add", ".gitignore")
    git("commit", "-q", "-m", "ignore")
    head = git("rev-parse", "HEAD")
    (tmp_path / "critique/__pycache__").mkdir()
    (tmp_path / "critique/__pycache__/a.pyc").write_text("y\n")  # ignored
    assert _git_commit(tmp_path) == head
    (tmp_path / "critique/b.py").write_text("y\n")  # an untracked module
    assert _git_commit(tmp_path) == head + "-dirty"
    (tmp_path / "critique/b.py").unlink()
    (tmp_path / "critique/a.py").write_text("y\n")  # a changed module
    assert _git_commit(tmp_path) == head + "-dirty"


def test_git_commit_is_none_outside_a_repository(tmp_path):
    if shutil.which("git") is not None and subprocess.run(
            ["git", "rev-parse"], cwd=tmp_path, capture_output=True).returncode == 0:
        pytest.skip(f"{tmp_path} is inside a git work tree")
    assert _git_commit(tmp_path) is None


def test_provenance_records_settings_seed_versions_and_commit():
    prov = provenance({"stages": 3}, 7, command="table1")
    assert prov["settings"] == {"stages": 3} and prov["seed"] == 7
    assert prov["command"] == "table1" and prov["versions"]["numpy"] == np.__version__
    assert "git_commit" in prov


def test_provenance_records_the_machine_that_rounds_the_numbers():
    import platform

    prov = provenance({}, 0)
    m = prov["machine"]
    assert set(m) == {"cpu", "numba_target", "numpy_simd", "blas"}
    assert isinstance(m["cpu"], str) and m["cpu"]
    assert isinstance(m["numba_target"], str) and m["numba_target"]
    assert isinstance(m["numpy_simd"], list)
    if platform.machine() == "x86_64":  # numpy's baseline there includes SSE2
        assert "SSE2" in m["numpy_simd"]
    assert m["blas"] and all(isinstance(b, str) for b in m["blas"])  # numpy's BLAS is loaded
