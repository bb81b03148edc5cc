"""The simulated users' expert: a log-linear policy found by a seeded search, and the
premise check of the oracle built from it.

The focus-fire rule is not a good enough expert for the users' ``O(s)``: a policy
picking uniformly inside ``FocusFireOracle``'s ties scores far below focus fire itself
on ``map1`` (the ties are not equally good). The expert here is the greedy policy of
the paper's own log-linear form, ``argmax_k f(s, u, k) . theta`` (ties: the lowest
slot), with ``theta`` found by the cross-entropy method (:func:`search`):

* each iteration draws ``population`` candidates from a diagonal Gaussian,
  scores each by its greedy policy's mean score over ``battles`` battles on each map
  of ``maps`` (common random numbers: every candidate of an iteration plays the same
  battles, drawn from ``SeedSequence([seed, iteration])``),
* refits the Gaussian to the ``elite`` best (mean and standard deviation, smoothed
  by ``smoothing``, the standard deviation kept above ``min_std``),
* after ``iterations`` returns the final mean, scaled to unit Euclidean norm (the
  greedy policy does not depend on the scale; the oracle's tolerance is in logits of
  the unit-norm ``theta``).

``python -m critique.expert`` reruns the search with :data:`DEFAULT_SEARCH` and
writes ``critique/expert_theta.json`` (the ``theta`` and the settings that give it),
which :class:`critique.oracles.ExpertOracle` loads.

:func:`premise_check` and :func:`tolerance_sweep` measure the any-label premise:
the greedy expert against a policy picking uniformly inside ``O(s)``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from critique.atomic import write_text
from critique.battle import get_map, run
from critique.battle.features import FEATURE_NAMES, N_FEATURES
from critique.battle.policies import Policy, log_linear
from critique.battle.state import SIDE, BattleState
from critique.checks import finite, integer, nonnegative, positive_int
from critique.data import CritiqueSet
from critique.oracles import EXPERT_THETA_PATH, ExpertOracle
from critique.stats import summarize

__all__ = ["DEFAULT_SEARCH", "PremiseCheck", "SearchSettings", "critique_set_sizes", "greedy",
           "learner_set_sizes", "main", "premise_check", "save_expert", "search", "set_sizes",
           "size_shares", "tolerance_sweep", "uniform_within", "within_tolerance"]


@dataclass(frozen=True)
class SearchSettings:
    """Settings of the cross-entropy search (module docstring).

    Attributes:
        maps: the maps whose mean score is maximised (equal weight).
        population: candidates per iteration.
        elite: candidates the Gaussian is refitted to.
        iterations: iterations.
        battles: battles per candidate and map.
        init_std: initial standard deviation of every parameter (initial mean 0).
        min_std: floor of the standard deviation (keeps the search exploring).
        smoothing: weight of the new elite statistics against the old ones.
        seed: seed of the candidates' draws and of the battles.
        tolerance: the objective is the score of the policy picking uniformly within
            this tolerance of the best logit (the users' ``O(s)``) of the unit-norm
            candidate; ``None``: of its greedy policy.
    """

    maps: tuple[str, ...] = ("map1", "map2")
    population: int = 40
    elite: int = 8
    iterations: int = 30
    battles: int = 24
    init_std: float = 3.0
    min_std: float = 0.3
    smoothing: float = 0.8
    seed: int = 0
    tolerance: float | None = None

    def __post_init__(self) -> None:
        for name in ("population", "elite", "iterations", "battles"):
            positive_int(f"SearchSettings.{name}", getattr(self, name))
        integer("SearchSettings.seed", self.seed)
        if self.elite > self.population:
            raise ValueError(f"SearchSettings.elite must be <= population; got {self.elite}")
        finite("SearchSettings.smoothing", self.smoothing, 0.0, 1.0)
        if not self.smoothing > 0:
            raise ValueError(f"SearchSettings.smoothing must be in (0, 1]; got {self.smoothing}")
        finite("SearchSettings.init_std", self.init_std)
        nonnegative("SearchSettings.min_std", self.min_std)
        if not self.init_std > 0:
            raise ValueError(f"SearchSettings.init_std must be > 0; got {self.init_std}")
        if not (isinstance(self.maps, tuple) and self.maps):
            raise ValueError(f"SearchSettings.maps must be a non-empty tuple of map names; got "
                             f"{self.maps!r}")
        for name in self.maps:
            get_map(name)  # a ValueError naming an unknown map
        if self.tolerance is not None and not (np.isfinite(self.tolerance)
                                               and self.tolerance >= 0):
            raise ValueError(f"SearchSettings.tolerance must be >= 0 or None; got "
                             f"{self.tolerance}")


DEFAULT_SEARCH = SearchSettings()


def greedy(theta: np.ndarray) -> Policy:
    """The greedy log-linear policy: every living friend takes its highest-logit legal
    target (ties: the lowest slot); ``logp = 0``.

    Args:
        theta: ``(27,)`` for every battle, or ``(B, 27)``, one row per battle of the
            batch it is called on.
    """
    theta = np.asarray(theta, dtype=np.float64)
    if theta.shape[-1] != N_FEATURES or theta.ndim not in (1, 2):
        raise ValueError(f"theta must be (27,) or (B, 27); got shape {theta.shape}")

    def policy(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray]:
        z = X @ theta if theta.ndim == 1 else np.einsum("bsad,bd->bsa", X, theta)
        return np.where(mask, z, -np.inf).argmax(-1), np.zeros(mask.shape[:2])

    return policy


def _pick(good: np.ndarray, mask: np.ndarray, uniforms: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Uniform choice inside ``good`` (``(B, 5, 10)``, empty rows fall back to ``mask``) by
    inverse CDF on ``uniforms`` ``(B, 5)``; ``logp = -log |good|``."""
    good = np.where(good.any(-1, keepdims=True), good, mask)
    size = good.sum(-1)
    k = np.minimum((uniforms * size).astype(np.int64), np.maximum(size - 1, 0))
    actions = np.minimum((np.cumsum(good, -1) <= k[..., None]).sum(-1), mask.shape[-1] - 1)
    return actions, np.where(size > 0, -np.log(np.maximum(size, 1)), 0.0)


def within_tolerance(theta: np.ndarray, tolerance: float) -> Policy:
    """Every living friend picks uniformly among its legal targets whose logit
    ``f . theta`` is within ``tolerance`` of its best (``ExpertOracle``'s ``O(s)``).

    Args:
        theta: ``(27,)``, or ``(B, 27)`` one row per battle of the batch.
        tolerance: logits; 0 keeps the exact ties only.
    """
    theta = np.asarray(theta, dtype=np.float64)

    def policy(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray]:
        z = np.where(mask, X @ theta if theta.ndim == 1
                     else np.einsum("bsad,bd->bsa", X, theta), -np.inf)
        return _pick(mask & (z >= z.max(-1, keepdims=True) - tolerance), mask, uniforms)

    return policy


def uniform_within(oracle: Any) -> Policy:
    """Every living friend picks uniformly (on its uniform, by inverse CDF) inside the
    oracle's ``O(s)`` of its own decision, independently of the others, at every step.

    Args:
        oracle: any oracle with ``good_actions(states, units, rng=None)`` (an empty
            ``O(s)`` falls back to every legal action). An ``ExpertOracle`` takes the
            shortcut :func:`within_tolerance` (the same sets, from the features the
            simulator computed; tested).
    """
    if isinstance(oracle, ExpertOracle):
        return within_tolerance(np.asarray(oracle.theta), oracle.tolerance)

    def policy(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray]:
        B = state.batch
        good = oracle.good_actions(state.take(np.repeat(np.arange(B), SIDE)),
                                   np.tile(np.arange(SIDE), B)).reshape(mask.shape)
        return _pick(good & mask, mask, uniforms)

    return policy


def _battle_rngs(seed: Any, battles: int) -> list[np.random.Generator]:
    return [np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(battles)]


def _scores(thetas: np.ndarray, map: str, battles: int, seed: Any, tolerance: float | None
            ) -> np.ndarray:
    """``(K, battles)`` scores of the policies ``thetas`` (greedy if ``tolerance`` is None,
    else uniform within ``tolerance``) on the same battles."""
    K = len(thetas)
    rngs = [g for _ in range(K) for g in _battle_rngs(seed, battles)]  # the same battles
    rows = np.repeat(thetas, battles, axis=0)
    policy = greedy(rows) if tolerance is None else within_tolerance(rows, tolerance)
    result = run(policy, map, K * battles, None, rngs=rngs, batch_size=K * battles)
    return result.scores.reshape(K, battles)


def search(settings: SearchSettings, *, start: np.ndarray | None = None, log: bool = False
           ) -> tuple[np.ndarray, pd.DataFrame]:
    """The cross-entropy search of the module docstring.

    Args:
        settings: the search's settings (and seed).
        start: the initial mean, scaled to unit norm (default: 0).
        log: print one line per iteration.

    Returns:
        ``(theta, history)``: the unit-norm ``(27,)`` parameters, and one row per
        iteration (``iteration``, ``best``, ``elite_mean``, ``mean_std``: scores of the
        candidates on that iteration's battles, averaged over the maps).
    """
    s = settings
    rng = np.random.default_rng([s.seed, 0])
    mean = (np.zeros(N_FEATURES) if start is None
            else np.asarray(start, dtype=np.float64) / np.linalg.norm(start))
    std = np.full(N_FEATURES, s.init_std)
    rows = []
    for it in range(s.iterations):
        cand = mean + std * rng.standard_normal((s.population, N_FEATURES))
        unit = cand / np.linalg.norm(cand, axis=1, keepdims=True)
        value = np.mean([_scores(unit, m, s.battles, [s.seed, 1, it, j], s.tolerance).mean(1)
                         for j, m in enumerate(s.maps)], axis=0)
        elite = cand[np.argsort(-value, kind="stable")[: s.elite]]
        mean = s.smoothing * elite.mean(0) + (1 - s.smoothing) * mean
        std = np.maximum(s.smoothing * elite.std(0) + (1 - s.smoothing) * std, s.min_std)
        rows.append({"iteration": it, "best": float(value.max()),
                     "elite_mean": float(np.sort(value)[-s.elite:].mean()),
                     "mean_std": float(std.mean())})
        if log:
            print(rows[-1], flush=True)
    return mean / np.linalg.norm(mean), pd.DataFrame(rows)


def save_expert(theta: np.ndarray, settings: SearchSettings, path: str | Path = EXPERT_THETA_PATH
                ) -> Path:
    """Write the expert's ``theta`` with the search settings that give it (atomically)."""
    record = {"theta": [float(v) for v in theta], "features": list(FEATURE_NAMES),
              "search": asdict(settings),
              "note": "python -m critique.expert regenerates this file (critique.expert.search)"}
    return write_text(path, json.dumps(record, indent=1) + "\n")


@dataclass(frozen=True)
class PremiseCheck:
    """The any-label premise on one map: the greedy expert against a policy picking
    uniformly inside ``O(s)``, on the same battles.

    Attributes:
        map: the map.
        battles: battles per policy.
        greedy: ``(mean, low, high)`` score of the greedy expert, 95% CI.
        uniform: ``(mean, low, high)`` of the uniform-within-``O(s)`` policy.
        gap: ``(mean, low, high)`` of the paired difference uniform - greedy.
        sizes: ``(11,)`` counts of ``|O(s)| = 0 ... 10`` over the uniform policy's
            decisions.
    """

    map: str
    battles: int
    greedy: tuple[float, float, float]
    uniform: tuple[float, float, float]
    gap: tuple[float, float, float]
    sizes: np.ndarray

    @property
    def share_ties(self) -> float:
        """The share of decisions with ``|O(s)| >= 2``."""
        return size_shares(self.sizes)["share_ties"]

    def row(self) -> dict[str, Any]:
        """One table row: the three intervals, the share of ties and the shares of
        ``|O(s)| = 1 ... 5`` and ``>= 6``."""
        out: dict[str, Any] = {"map": self.map, "battles": self.battles}
        for name in ("greedy", "uniform", "gap"):
            out[name], out[f"{name}_low"], out[f"{name}_high"] = getattr(self, name)
        return {**out, **size_shares(self.sizes)}


def size_shares(sizes: np.ndarray) -> dict[str, float]:
    """``share_ties`` (``|O(s)| >= 2``) and the shares of ``|O(s)| = 1 ... 5`` and ``>= 6``
    (``size_1`` ... ``size_5``, ``size_6_plus``) of counts ``sizes (11,)`` of
    ``|O(s)| = 0 ... 10``."""
    total = max(int(sizes.sum()), 1)
    out = {"share_ties": float(sizes[2:].sum() / total)}
    for k in range(1, 6):
        out[f"size_{k}"] = float(sizes[k] / total)
    out["size_6_plus"] = float(sizes[6:].sum() / total)
    return out


def set_sizes(oracle: ExpertOracle, X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(11,)`` counts of ``|O(s)| = 0 ... 10`` over the decisions ``X (n, 10, 27)``,
    ``mask (n, 10)`` that have a legal action (``ExpertOracle.good_in``)."""
    rows = mask.any(-1)
    if not rows.any():
        return np.zeros(2 * SIDE + 1, dtype=np.int64)
    return np.bincount(oracle.good_in(X[rows], mask[rows]).sum(-1), minlength=2 * SIDE + 1)


def learner_set_sizes(oracle: ExpertOracle, map: str, battles: int = 200, seed: Any = 0,
                      theta: np.ndarray | None = None) -> np.ndarray:
    """``(11,)`` counts of ``|O(s)|`` over the decisions of ``battles`` battles of the
    log-linear policy ``theta`` (default 0: uniformly random among the legal targets,
    the policy whose battle every user watches first), drawn from ``SeedSequence(seed)``.

    These are the states a user critiques, where :class:`PremiseCheck` counts the
    states of the uniform-within-``O(s)`` policy, which plays like the expert.
    """
    inner = log_linear(np.zeros(N_FEATURES) if theta is None else np.asarray(theta))
    seen: list[np.ndarray] = []

    def policy(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray]:
        seen.append(set_sizes(oracle, X.reshape(-1, *X.shape[2:]),
                              mask.reshape(-1, mask.shape[-1])))  # an ended battle: no row
        return inner(state, X, mask, uniforms)

    run(policy, map, battles, None, rngs=_battle_rngs(seed, battles))
    return np.sum(seen, axis=0)


def critique_set_sizes(oracle: ExpertOracle, critiques: CritiqueSet) -> dict[str, float]:
    """``|O(s)|`` over the critiqued states, where the naive loss's premise (``c+`` is
    ``O(s)``) can fail in two ways.

    Returns:
        ``states``; the shares of :func:`size_shares`; ``good_labelled``, the states with
        a good label; and as shares of those: ``partial``, the good labels all inside
        ``O(s)`` but part of ``O(s)`` left unlabelled (a tie labelled in part), and
        ``outside``, a good label outside ``O(s)`` (a wrong good label).
    """
    C = critiques
    good = oracle.good_in(C.features, C.mask) if len(C.features) else np.zeros_like(C.mask)
    sizes = np.bincount(good.sum(-1), minlength=2 * SIDE + 1)
    labelled = C.plus.any(-1)
    outside = labelled & (C.plus & ~good).any(-1)
    partial = labelled & ~outside & (good & ~C.plus).any(-1)
    n = max(int(labelled.sum()), 1)
    return {"states": len(C.features), **size_shares(sizes),
            "good_labelled": int(labelled.sum()), "partial": float(partial.sum() / n),
            "outside": float(outside.sum() / n)}


def _uniform_scores(oracle: Any, map: str, battles: int, seed: Any
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Scores of the uniform-within-``O(s)`` policy and the counts of ``|O(s)|``."""
    inner, seen = uniform_within(oracle), []

    def policy(state: BattleState, X: np.ndarray, mask: np.ndarray, uniforms: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray]:
        actions, logp = inner(state, X, mask, uniforms)
        rows = mask.any(-1) & ~state.done[:, None]
        seen.append(np.rint(np.exp(-logp[rows])).astype(np.int64))
        return actions, logp

    result = run(policy, map, battles, None, rngs=_battle_rngs(seed, battles))
    return result.scores, np.bincount(np.concatenate(seen), minlength=2 * SIDE + 1)


def _greedy_scores(theta: np.ndarray, map: str, battles: int, seed: Any) -> np.ndarray:
    return run(greedy(theta), map, battles, None, rngs=_battle_rngs(seed, battles)).scores


def premise_check(oracle: ExpertOracle, map: str, battles: int = 200, seed: Any = 0
                  ) -> PremiseCheck:
    """Play the oracle's greedy expert and the uniform-within-``O(s)`` policy (each unit
    independently, at every decision) on the same ``battles`` battles drawn from
    ``SeedSequence(seed)``.

    The premise holds when the uniform policy scores close to the greedy one (every
    action of ``O(s)`` is about as good) while ``O(s)`` often has two or more actions.
    """
    if battles < 2:
        raise ValueError(f"battles must be >= 2 (for a confidence interval); got {battles}")
    g = _greedy_scores(np.asarray(oracle.theta), map, battles, seed)
    u, sizes = _uniform_scores(oracle, map, battles, seed)
    return PremiseCheck(map, battles, summarize(g), summarize(u), summarize(u - g), sizes)


def tolerance_sweep(tolerances: list[float] | np.ndarray, maps: tuple[str, ...] = ("map1", "map2"),
                    battles: int = 200, seed: int = 0, theta: tuple[float, ...] | None = None
                    ) -> pd.DataFrame:
    """The premise check over the oracle's tolerance, one row per map and tolerance.

    The users' tolerance must be chosen from this sweep alone, before any table of
    the study (Table 1, Table 2) is seen: a simulated user's parameters are fixed
    before the outcome they produce.

    Args:
        tolerances: the tolerances to try.
        maps: the maps; map ``j`` plays the battles of ``SeedSequence([seed, 2, j])``
            (the search's battles are ``[seed, 1, iteration, j]``: never the same).
        battles: battles per policy, map and tolerance (the same battles for all).
        seed: the seed.
        theta: the expert (default: the saved one).

    Returns:
        Columns ``map, tolerance, greedy, greedy_low, greedy_high, uniform,
        uniform_low, uniform_high, gap, gap_low, gap_high, share_ties, mean_size``.
    """
    rows = []
    for j, m in enumerate(maps):
        base = ExpertOracle(0.0) if theta is None else ExpertOracle(0.0, theta)
        g = _greedy_scores(np.asarray(base.theta), m, battles, [seed, 2, j])
        for tol in tolerances:
            u, sizes = _uniform_scores(ExpertOracle(float(tol), base.theta), m, battles,
                                       [seed, 2, j])
            row: dict[str, Any] = {"map": m, "tolerance": float(tol)}
            for name, v in (("greedy", g), ("uniform", u), ("gap", u - g)):
                row[name], row[f"{name}_low"], row[f"{name}_high"] = summarize(v)
            row["share_ties"] = size_shares(sizes)["share_ties"]
            row["mean_size"] = float((sizes * np.arange(len(sizes))).sum() / max(sizes.sum(), 1))
            rows.append(row)
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> None:
    """``python -m critique.expert [--out PATH]``: rerun the search with
    :data:`DEFAULT_SEARCH` and save the expert (by default over the package's own
    ``critique/expert_theta.json``, which ``ExpertOracle``, the profiles' oracle, loads).
    ``PATH`` is checked before the search: its folder must exist and it must not be one."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m critique.expert",
        description="Rerun the seeded cross-entropy search for the simulated users' expert "
                    "(critique.expert.DEFAULT_SEARCH, a few CPU minutes) and write its theta; it "
                    "gives the committed theta again, to 1e-12 (a slow test checks it).")
    parser.add_argument("--out", type=Path, default=EXPERT_THETA_PATH, metavar="PATH",
                        help=f"where to write it (default: {EXPERT_THETA_PATH}, the file "
                             f"ExpertOracle loads: the profiles' users take O(s) from it)")
    args = parser.parse_args(argv)
    if args.out.is_dir() or not args.out.parent.is_dir():
        parser.error(f"--out {args.out}: " + ("is a folder" if args.out.is_dir() else
                                             f"its folder {args.out.parent} does not exist"))
    theta, _ = search(DEFAULT_SEARCH, log=True)
    print(save_expert(theta, DEFAULT_SEARCH, args.out))


if __name__ == "__main__":
    main()
