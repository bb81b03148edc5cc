"""Studies beyond the paper's tables: user-model variants, naive versus expected ALL,
misspecification, and the stability of practice (notebooks 02, 03 and 06).

Every study is a function of explicit settings and a seed; each returns a long
DataFrame (one row per measured quantity), which the notebooks summarise and plot.
Battle scores are means over ``n_test`` battles drawn from a seed shared by all
the policies compared in one call (common random numbers).

A battle study is repeated over fresh critique collections with
``repeated_study``: one task per (user, repeat) on any executor, cached like the
tables (``critique.runner``), so that a reader sees how much a result moves with
the critiques a user happens to give, not one draw of it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from critique.critics import SimulatedUser
from critique.data import CritiqueSet
from critique.optimize import CRITIQUE_LOSSES, fit_critiques
from critique.policy import probs
from critique.runner import Task, run_tasks
from critique.teach import TeachingSession, TeachSettings, evaluate_policies
from critique.usermodel import PAPER_USER_MODEL, UserModel

__all__ = ["any_label_problem", "collect_critiques", "loss_comparison", "loss_task",
           "mass_on_good", "naive_vs_expected_all", "repeated_study", "score_user_models",
           "stability_study", "user_model_task"]

L2 = 1e-2


def any_label_problem(rng: np.random.Generator, states: int, actions: int = 10,
                      features: int = 8, max_good: int = 4
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A synthetic any-label problem with known ``O(s)``.

    Features are standard normal; a hidden unit vector ``w`` scores every action;
    each state has ``k ~ U{1..max_good}`` good actions (``O(s)``), its ``k``
    best-scoring legal ones, and about 20% of its actions masked (at least ``k + 1``
    legal). So several actions are often equally good, and which ones is learnable.

    Returns:
        ``X (M, A, d)``, ``mask (M, A)``, ``good (M, A)``.
    """
    w = rng.normal(size=features)
    w /= np.linalg.norm(w)
    X = rng.normal(size=(states, actions, features))
    k = rng.integers(1, max_good + 1, states)
    mask = rng.random((states, actions)) > 0.2
    order = rng.permutation(actions)
    for i in np.flatnonzero(mask.sum(1) < k + 1):
        mask[i, order[: k[i] + 1]] = True
    quality = np.where(mask, X @ w, -np.inf)
    rank = np.argsort(np.argsort(-quality, axis=1), axis=1)
    return X, mask, rank < k[:, None]


def mass_on_good(theta: np.ndarray, X: np.ndarray, mask: np.ndarray, good: np.ndarray
                 ) -> float:
    """Mean probability ``pi_theta(O(s))`` over the states."""
    return float((probs(theta, X, mask) * good).sum(1).mean())


def naive_vs_expected_all(p_single: Sequence[float], noise: Sequence[float], seeds: int,
                          train: int = 200, test: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Held-out ``pi(O(s))`` of each critique loss on synthetic any-label problems.

    For every ``(p_single, noise, seed)``: a fresh problem; the agent's action is
    uniform over the legal ones; a ``SimulatedUser`` that looks at every state
    labels it (``p_single`` = probability of marking one good action rather than
    all of ``O(s)``; ``noise`` = ``eps_plus_true = eps_minus_true``). Each loss is
    fitted with ``l2 = 0.01``; expected ALL twice, with the paper's model and with
    the user's true noise rates (``delta = 0.5``).

    Returns:
        Rows ``(p_single, noise, seed, method, mass, labels)``.
    """
    rows = []
    for ps in p_single:
        for eps in noise:
            for r in range(seeds):
                rng = np.random.default_rng([seed, int(ps * 1000), int(eps * 1000), r])
                X, mask, good = any_label_problem(rng, train + test)
                tr, te = slice(0, train), slice(train, None)
                acts = np.array([rng.choice(np.flatnonzero(m)) for m in mask[tr]])
                user = SimulatedUser(look_rate=1.0, mistake_bias=1.0, p_bad=1.0, p_good=1.0,
                                     p_single=ps, eps_plus_true=eps, eps_minus_true=eps)
                C = user.label(X[tr], mask[tr], acts, good[tr], rng=rng)
                for method, theta in _fit_all(C, UserModel(eps, eps, 0.5)).items():
                    rows.append({"p_single": ps, "noise": eps, "seed": r, "method": method,
                                 "labels": C.n_labels,
                                 "mass": mass_on_good(theta, X[te], mask[te], good[te])})
    return pd.DataFrame(rows)


def _fit_all(C: CritiqueSet, matched: UserModel) -> dict[str, np.ndarray]:
    """The parameters of every critique loss on ``C``."""
    out = {loss: fit_critiques(C, loss, l2=L2).theta for loss in CRITIQUE_LOSSES}
    out["expected_all_matched"] = fit_critiques(C, "expected_all", matched, l2=L2).theta
    return out


def collect_critiques(user: SimulatedUser, map: str, stages: int, *,
                      rng: np.random.Generator, settings: TeachSettings | None = None
                      ) -> CritiqueSet:
    """The critiques ``user`` gives in ``stages`` stages of the pure supervised system."""
    settings = settings or TeachSettings(system="supervised", map=map)
    session = TeachingSession(settings, user, rng=rng)
    session.run(stages)
    return session.critiques


def score_user_models(critiques: CritiqueSet, models: Mapping[str, UserModel], map: str,
                      n_test: int, seed: int) -> pd.DataFrame:
    """Battle score of the supervised fit of ``critiques`` under each assumed user model.

    Returns:
        Rows ``(model, eps_plus, eps_minus, delta, score)``.
    """
    thetas = [fit_critiques(critiques, "expected_all", m, l2=L2).theta for m in models.values()]
    scores = evaluate_policies(np.array(thetas), map, n_test, seed)
    return pd.DataFrame([{"model": name, "eps_plus": m.eps_plus, "eps_minus": m.eps_minus,
                          "delta": m.delta, "score": float(v)}
                         for (name, m), v in zip(models.items(), scores, strict=True)])


def loss_comparison(critiques: CritiqueSet, map: str, n_test: int, seed: int,
                    matched: UserModel = PAPER_USER_MODEL) -> pd.DataFrame:
    """Battle score of the supervised fit of ``critiques`` under every critique loss."""
    fits = _fit_all(critiques, matched)
    scores = evaluate_policies(np.array(list(fits.values())), map, n_test, seed)
    return pd.DataFrame({"method": list(fits), "score": scores})


def user_model_task(user: SimulatedUser, map: str, stages: int,
                    models: Mapping[str, UserModel], n_test: int, *,
                    rng: np.random.Generator) -> pd.DataFrame:
    """One repeat: ``user``'s critiques of ``stages`` supervised stages, fitted under
    every assumed model in ``models`` and scored on the same ``n_test`` fresh battles
    (``score_user_models``); the rows also carry the critiques' ``labels``."""
    critiques = collect_critiques(user, map, stages, rng=rng)
    frame = score_user_models(critiques, models, map, n_test, int(rng.integers(2**63)))
    return frame.assign(labels=critiques.n_labels)


def loss_task(user: SimulatedUser, map: str, stages: int, n_test: int, *,
              rng: np.random.Generator) -> pd.DataFrame:
    """One repeat: ``user``'s critiques fitted by every critique loss (``loss_comparison``;
    "matched" assumes the user's true noise rates) and scored on the same fresh battles."""
    critiques = collect_critiques(user, map, stages, rng=rng)
    matched = UserModel(user.eps_plus_true, user.eps_minus_true, 0.5)
    frame = loss_comparison(critiques, map, n_test, int(rng.integers(2**63)), matched=matched)
    return frame.assign(labels=critiques.n_labels)


def repeated_study(task: Callable[..., pd.DataFrame], users: Mapping[Any, SimulatedUser],
                   args: tuple, repeats: int, seed: int = 0, executor=None, cache_dir=None,
                   progress: bool = False) -> pd.DataFrame:
    """``task(user, *args, rng=...)`` for every user and ``repeats`` fresh collections.

    Args:
        task: ``user_model_task`` or ``loss_task`` (a module-level function).
        users: the simulated users, by a label that becomes the ``user`` column.
        args: the task's arguments after the user.
        repeats: critique collections per user.
        seed: the study's seed; task ``(i, r)`` (user ``i``, repeat ``r``) draws from
            ``SeedSequence(seed, spawn_key=(i, r))``.
        executor, cache_dir, progress: as in ``critique.runner.run_tasks``.

    Returns:
        The tasks' rows with the columns ``user`` and ``repeat`` added.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1; got {repeats}")
    keys = list(users)
    tasks = [Task(task, (users[k], *args), (i, r), seed)
             for i, k in enumerate(keys) for r in range(repeats)]
    done = run_tasks(tasks, executor, cache_dir, task.__name__, progress)
    return pd.concat([frame.assign(user=keys[t.key[0]], repeat=t.key[1])
                      for t, frame in zip(tasks, done, strict=True)], ignore_index=True)


def stability_study(users: Mapping[str, SimulatedUser], stages: int, settings: TeachSettings,
                    seeds: int, seed: int = 0) -> pd.DataFrame:
    """Combined-system sessions: the history of every stage (``TeachingSession.frame``).

    The rows carry every ``U[lambda]``, the chosen lambda, and the critique loss of
    the policy before and after the stage, from which the notebook measures how
    often practice returns a policy that disagrees more with the critiques.
    """
    frames = []
    for name, user in users.items():
        for r in range(seeds):
            session = TeachingSession(settings, user, rng=np.random.default_rng([seed, r]))
            frames.append(session.run(stages).assign(user=name, run=r))
    return pd.concat(frames, ignore_index=True)
