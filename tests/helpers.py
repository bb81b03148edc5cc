"""Shared test helpers: random instances of the data sets and a finite-difference check.

Imported by the tests as ``from tests.helpers import ...``; ``conftest.py`` holds only fixtures."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

from critique import CritiqueSet, TrajectorySet
from critique.policy import log_probs, sample


def random_critiques(
    rng: np.random.Generator, M: int = 12, A: int = 6, d: int = 5, p_mask: float = 0.25,
    empty_plus: bool = False, empty_minus: bool = False, scale: float = 1.0,
) -> CritiqueSet:
    """A random critique set with masked actions and, per state, random c+ and c-."""
    X = scale * rng.normal(size=(M, A, d))
    mask = rng.random((M, A)) > p_mask
    mask[np.arange(M), rng.integers(0, A, M)] = True
    label = rng.integers(0, 4, (M, A))
    plus = (label == 1) & mask & (not empty_plus)
    minus = (label == 2) & mask & (not empty_minus)
    return CritiqueSet(X, mask, plus, minus)


def consistent_critiques(
    rng: np.random.Generator, M: int = 25, A: int = 6, d: int = 4, p_mask: float = 0.25,
) -> CritiqueSet:
    """A random critique set whose labels agree with a hidden linear scorer ``w``:
    per state, up to 2 of the best legal actions under ``w`` are in c+ and up to 2
    of the worst in c- (as a consistent teacher would label them)."""
    X = rng.normal(size=(M, A, d))
    mask = rng.random((M, A)) > p_mask
    mask[np.arange(M), rng.integers(0, A, M)] = True
    w = rng.normal(size=d)
    plus, minus = np.zeros((M, A), bool), np.zeros((M, A), bool)
    for i in range(M):
        legal = np.flatnonzero(mask[i])
        order = legal[np.argsort(-(X[i, legal] @ w))]  # best first
        n_plus = min(int(rng.integers(0, 3)), max(len(order) - 1, 1))
        n_minus = min(int(rng.integers(0, 3)), len(order) - max(n_plus, 1))  # one not in c-
        plus[i, order[:n_plus]] = True
        minus[i, order[len(order) - n_minus:]] = n_minus > 0
    return CritiqueSet(X, mask, plus, minus)


def random_trajectories(
    rng: np.random.Generator, J: int = 8, A: int = 6, d: int = 5, max_len: int = 7,
    behaviour: np.ndarray | None = None, p_mask: float = 0.25, steps: bool = False,
) -> TrajectorySet:
    """Random ragged trajectories whose actions are drawn from ``behaviour`` (default theta = 0).

    With ``steps``, the decisions are grouped into steps at random (each decision
    starts a new step with probability 1/2) with a random reward per step, on the
    step's last decision; the returns are their sums.
    """
    lengths = rng.integers(1, max_len + 1, J)
    N = int(lengths.sum())
    X = rng.normal(size=(N, A, d))
    mask = rng.random((N, A)) > p_mask
    mask[np.arange(N), rng.integers(0, A, N)] = True
    theta_b = np.zeros(d) if behaviour is None else behaviour
    actions = sample(theta_b, X, mask, rng=rng)
    logp = log_probs(theta_b, X, mask)[np.arange(N), actions]
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    if not steps:
        return TrajectorySet(X, mask, actions, logp, offsets, rng.normal(size=J) * 10)
    step, reward = np.zeros(N, np.int64), np.zeros(N)
    for j in range(J):
        lo, hi = offsets[j], offsets[j + 1]
        step[lo:hi] = np.cumsum(np.r_[0, rng.random(hi - lo - 1) < 0.5])
        last = np.r_[np.diff(step[lo:hi]) != 0, True]
        reward[lo:hi][last] = rng.normal(size=int(last.sum())) * 10
    returns = np.bincount(np.repeat(np.arange(J), lengths), reward, minlength=J)
    return TrajectorySet(X, mask, actions, logp, offsets, returns, step, reward)


def check_gradient(f, theta: np.ndarray, h: float = 1e-6, rtol: float = 1e-5) -> None:
    """Central differences against the analytic gradient of ``f(theta) -> (value, grad)``."""
    _, grad = f(theta)
    numeric = np.array([(f(theta + h * e)[0] - f(theta - h * e)[0]) / (2 * h)
                        for e in np.eye(len(theta))])
    np.testing.assert_allclose(grad, numeric, rtol=rtol, atol=1e-6 * max(1.0, abs(f(theta)[0])),
                               err_msg="analytic gradient differs from central differences")


def edit_saved_state(version, edit) -> None:
    """Apply ``edit`` to a saved session version's ``session.json`` (a dict) and write it
    back with a matching manifest entry: a folder as an older release would have saved it."""
    state = json.loads((version / "session.json").read_text())
    edit(state)
    text = json.dumps(state).encode()
    (version / "session.json").write_bytes(text)
    manifest = json.loads((version / "manifest.json").read_text())
    manifest["files"]["session.json"] = {"bytes": len(text),
                                         "sha256": hashlib.sha256(text).hexdigest()}
    (version / "manifest.json").write_text(json.dumps(manifest))


NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob(
    "[0-9][0-9]_*.ipynb"))
"""The repository's notebooks, ``notebooks/NN_topic.ipynb``, in order."""

ABSOLUTE = re.compile(r"(?:^|[^A-Za-z0-9_.])(/(?:work|tmp|home|root|Users)/[A-Za-z0-9_.-]+)",
                      re.MULTILINE)


def absolute_paths(text: str) -> list[str]:
    """The absolute paths (under /work, /tmp, /home, /root or /Users) that ``text`` shows."""
    return [m.group(1) for m in ABSOLUTE.finditer(text)]


def stability_history():
    """A small history of notebook 06's study: two users, two stages, two lambdas."""
    return pd.DataFrame({"user": ["A", "A", "B", "B"], "run": 0, "stage": [1, 2, 1, 2],
                         "lambda": [0.2, 0.8, 0.0, 0.6],
                         "critique_loss_before": [float("nan"), 0.5, 0.4, 0.3],
                         "critique_loss_after": [0.5, 0.6, 0.3, 0.3],
                         "U[0.0]": [1.0, 2.0, 3.0, 4.0], "U[1.0]": [-5.0, -6.0, -7.0, -8.0]})

