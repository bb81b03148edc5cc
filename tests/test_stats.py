"""Group means with bootstrap intervals, and atomic tables with provenance."""

import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from critique.results import _git_commit, bootstrap_ci, group_means, paired_differences, write_table


def test_group_means_by_hand_and_independent_of_row_order():
    frame = pd.DataFrame({"g": ["a", "a", "a", "b", "b"], "v": [1.0, 2.0, 3.0, 10.0, 20.0]})
    out = group_means(frame, ["g"], "v", seed=1)
    assert out["mean"].tolist() == [2.0, 15.0] and out["n"].tolist() == [3, 2]
    assert (out.ci_low <= out["mean"]).all() and (out["mean"] <= out.ci_high).all()
    shuffled = group_means(frame.sample(frac=1, random_state=0), ["g"], "v", seed=1)
    pd.testing.assert_frame_equal(out, shuffled)
    with pytest.raises(ValueError, match="no column"):
        group_means(frame, ["g"], "score")


def test_bootstrap_ci_covers_the_mean_and_needs_two_values():
    rng = np.random.default_rng(0)
    low, high = bootstrap_ci(rng.normal(5, 1, 200), rng=rng)
    assert low < 5 < high and high - low < 0.5
    assert np.isnan(bootstrap_ci(np.ones(1), rng=rng)).all()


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
    for name in ("critique/a.py", "data/t.csv", "notebooks/n.ipynb"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_text("x\n")
    git("add", ".")
    git("commit", "-q", "-m", "c")
    assert _git_commit(tmp_path) == git("rev-parse", "HEAD")
    (tmp_path / "data/t.csv").write_text("y\n")  # a regenerated output
    (tmp_path / "data/new.csv").write_text("y\n")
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


def test_paired_differences_subtract_the_baseline_within_each_pair():
    frame = pd.DataFrame({"noise": [0, 0, 0, 0, 1, 1], "repeat": [0, 0, 1, 1, 0, 0],
                          "method": ["a", "b", "b", "a", "a", "b"],
                          "score": [1.0, 4.0, 7.0, 2.0, 10.0, 9.0], "labels": 3})
    got = paired_differences(frame, ["noise", "repeat"], "method", "score", "a")
    assert got.to_dict("list") == {"noise": [0, 0, 1], "repeat": [0, 1, 0],
                                   "method": ["b", "b", "b"], "score": [3.0, 5.0, -1.0]}
    with pytest.raises(ValueError, match="baseline 'c'"):
        paired_differences(frame, ["noise", "repeat"], "method", "score", "c")
    with pytest.raises(ValueError, match="lacks a method"):
        paired_differences(frame.iloc[:5], ["noise", "repeat"], "method", "score", "a")
    with pytest.raises(ValueError, match="twice"):
        paired_differences(frame, ["noise"], "method", "score", "a")
    with pytest.raises(ValueError, match="no column"):
        paired_differences(frame, ["seed"], "method", "score", "a")
    with pytest.raises(ValueError, match="non-empty list"):
        paired_differences(frame, ["noise", "method"], "method", "score", "a")
    with pytest.raises(ValueError, match=r"'score' is missing \(NaN\) in row 3"):
        paired_differences(frame.assign(score=[1, 4, 7, None, 10, 9]), ["noise", "repeat"],
                           "method", "score", "a")
