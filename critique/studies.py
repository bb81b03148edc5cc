"""Studies beyond the paper's tables: user-model variants, naive versus expected ALL,
misspecification, and the stability of practice (notebooks 02, 03 and 06).

Every study is a function of explicit settings and a seed; each returns a long
DataFrame (one row per measured quantity), which the notebooks summarise and plot.
Battle scores are means over ``n_test`` battles drawn from a seed shared by all
the policies compared in one call (common random numbers).

A battle study is repeated over fresh critique collections with
``critique.runner.repeated_study``: one task per (user, repeat) on any executor,
cached like the tables, so that a reader sees how much a result moves with the
critiques a user happens to give, not one draw of it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from critique.battle import evaluate_policies, reference_scores
from critique.critics import SimulatedUser
from critique.data import CritiqueSet
from critique.findings import contradicting
from critique.optimize import CRITIQUE_LOSSES, fit_critiques
from critique.policy import probs
from critique.runner import Task, run_tasks, stream, task_rng
from critique.stats import summarize
from critique.tasks import stability_task  # re-exported: the public API
from critique.teach import TeachingSession, TeachSettings
from critique.usermodel import PAPER_USER_MODEL, UserModel

__all__ = ["any_label_problem", "collect_critiques", "lambda_stability_summary",
           "loss_comparison", "loss_task", "mass_on_good", "naive_vs_expected_all",
           "reference_table", "score_user_models", "stability_study", "stability_task",
           "user_model_task"]

L2 = 1e-2


def reference_table(maps: Sequence[str] = ("map1", "map2"), episodes: int = 200, seed: int = 0
                    ) -> pd.DataFrame:
    """The reference policies (``critique.battle.reference_scores``) on each map.

    Map ``i`` plays its ``episodes`` battles from ``default_rng([seed, i])``, the same
    battles for every policy.

    Returns:
        One row per map and policy: ``mean`` score with its normal 95% interval
        (``ci_low``, ``ci_high``; ``critique.stats.summarize``), the share of ``wins``
        and ``timeouts``, the mean ``steps`` (decisions per battle) and ``return``.
    """
    rows = []
    for i, name in enumerate(maps):
        for policy, res in reference_scores(name, episodes, np.random.default_rng([seed, i])
                                            ).items():
            mean, low, high = summarize(res.scores)
            rows.append({"map": name, "policy": policy, "mean": mean, "ci_low": low,
                         "ci_high": high, "wins": res.wins.mean(), "timeouts": res.timeouts.mean(),
                         "steps": res.lengths.mean(), "return": res.returns.mean()})
    return pd.DataFrame(rows)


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

    For every ``(p_single, noise, seed)``: a fresh problem (drawn from the stream
    ``(9, 1000 p_single, 1000 noise, seed)`` of ``critique.runner.SEED_STREAMS``);
    the agent's action is uniform over the legal ones; a ``SimulatedUser`` that looks at every state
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
                rng = task_rng(seed, (stream("naive_vs_all_synthetic"), round(ps * 1000),
                                      round(eps * 1000), r))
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


def stability_study(users: Mapping[str, SimulatedUser], stages: int, settings: TeachSettings,
                    seeds: int, seed: int = 0, executor=None, cache_dir=None,
                    progress: bool = False, utilities: tuple[str, ...] = ()
                    ) -> dict[str, pd.DataFrame]:
    """Combined-system sessions of every user, ``seeds`` runs each (``stability_task``;
    run ``r`` of the ``i``-th user draws from the stream ``(10, i, r)`` of
    ``critique.runner.SEED_STREAMS``, whatever the settings).

    Args:
        users, stages, settings: the sessions.
        seeds: runs per user.
        seed: the study's seed.
        executor, cache_dir, progress: as in :func:`critique.runner.run_tasks`
            (the default runs the sessions here, in order, uncached).
        utilities: as in :func:`stability_task`.

    Returns:
        ``"candidates"``: every validated candidate in long form
        (``TeachingSession.candidates_frame``: one row per user, run, stage and
        lambda); ``"history"``: one row per user, run and stage
        (``TeachingSession.frame``) with the value of each candidate beside it, in a
        column ``U[lambda]`` per lambda and the stage's ``contradicting`` flag
        (``critique.findings.contradicting``; empty where not compared), the layout of
        ``lambda_stability.csv``.
        From them the notebook measures which lambda validation chooses and how
        often practice returns a policy that disagrees more with the critiques.
    """
    prefix = stream("lambda_stability")
    names = list(users)
    tasks = [Task(stability_task, (users[name], stages, settings, tuple(utilities)),
                  (prefix, i, r), seed) for i, name in enumerate(names) for r in range(seeds)]
    done = run_tasks(tasks, executor, cache_dir, "stability sessions", progress)
    histories, candidates = [], []
    for t, out in zip(tasks, done, strict=True):
        name, r = names[t.key[1]], t.key[2]
        histories.append(_beside(out["history"], out["candidates"]).assign(user=name, run=r))
        candidates.append(out["candidates"].assign(user=name, run=r))
    history = pd.concat(histories, ignore_index=True)
    return {"history": history.assign(contradicting=contradicting(history)),
            "candidates": pd.concat(candidates, ignore_index=True)}


def lambda_stability_summary(history: pd.DataFrame, high: float = 0.55, noisy: float = 0.8,
                             ) -> dict[str, pd.DataFrame]:
    """What notebook 06 reads off ``stability_study``'s history (``lambda_stability.csv``).

    Args:
        history: the study's ``"history"``, with its ``U[lambda]`` columns.
        high: a chosen lambda above it counts as practice-heavy.
        noisy: the candidates with lambda up to it are compared within a stage.

    Returns:
        ``"chosen"``: per user, the lowest and highest mean chosen lambda of a stage
        (mean over runs); ``"values"``: the mean validated value ``U_i`` of each lambda
        over every stage; ``"spread"``: over the stages, the median, lowest and highest
        spread (best minus worst) of ``U_i`` among the candidates with lambda <=
        ``noisy``; ``"contradicting"``: per user and over all, the stages compared, those
        contradicting the critiques (``critique.findings.contradicting``) and their
        share, with the mean chosen lambda of those stages and of the others, and the
        share of contradicting stages among those that chose lambda > ``high`` and <=
        ``high``.
    """
    chosen = (history.groupby(["user", "stage"])["lambda"].mean().groupby("user")
              .agg(lowest="min", highest="max"))
    columns = [c for c in history.columns if c.startswith("U[")]
    values = history[columns].mean().to_frame("mean U_i").T
    close = history[[c for c in columns if float(c[2:-1]) <= noisy]]
    spread = (close.max(axis=1) - close.min(axis=1)).agg(["median", "min", "max"])
    h = history.dropna(subset=["critique_loss_before"])
    worse = contradicting(h)
    rows = []
    for user, g in [*h.groupby("user"), ("all", h)]:
        w = worse[g.index]
        heavy = g["lambda"] > high
        rows.append({"user": user, "stages": len(g), "contradicting": int(w.sum()),
                     "share": float(w.mean()),
                     "lambda if contradicting": float(g.loc[w, "lambda"].mean()),
                     "lambda otherwise": float(g.loc[~w, "lambda"].mean()),
                     f"share if lambda > {high:g}": float(w[heavy].mean()),
                     f"share if lambda <= {high:g}": float(w[~heavy].mean())})
    return {"chosen": chosen, "values": values,
            "spread": spread.to_frame(f"spread of U_i, lambda <= {noisy:g}").T,
            "contradicting": pd.DataFrame(rows).set_index("user")}


def _beside(history: pd.DataFrame, candidates: pd.DataFrame) -> pd.DataFrame:
    """``history`` with a column ``U[lambda]`` per lambda (in the order validated): the
    value of that stage's candidate (``U[0.3]`` on the 0.1 grid, else ten significant
    digits)."""
    out = history.copy()
    for lam, group in candidates.groupby("lambda", sort=False):
        lam = round(float(lam), 10)
        name = f"U[{lam:.1f}]" if lam == round(lam, 1) else f"U[{lam:.10g}]"
        out[name] = group.set_index("stage")["value"].reindex(out["stage"]).to_numpy()
    return out
