"""Figures: the one function that writes them (``save_figure``) and the plots of the notebooks.

``save_figure`` writes ``<name>.png`` and ``<name>.svg`` into ``figures/`` (or a
given folder), atomically, without time stamps, so that the same figure gives
the same files.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib as mpl
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from critique.atomic import atomic_write

__all__ = ["FIGURES", "OPTION_COLOURS", "SYSTEM_COLOURS", "UTILITY_COLOURS", "SavedPaths",
           "plot_estimators", "plot_forest", "plot_lambda_choice", "plot_learning_curves",
           "plot_levels", "plot_mass_curves", "plot_option_differences", "plot_reaction_effect",
           "plot_reaction_grid", "plot_reference_scores", "plot_score_grid", "plot_set_sizes",
           "plot_stability", "plot_step_weights", "plot_tolerance_sweep", "save_figure"]

SYSTEM_COLOURS = {"supervised": "tab:orange", "combined": "tab:blue",
                  "combined, stable": "tab:green", "combined, truncated": "tab:purple",
                  "combined, pois": "tab:brown", "combined, pdis": "tab:red"}
"""A colour per system of the reaction study (``critique.conjectures.SYSTEMS``, whose
order the figures' lines and legends follow)."""
UTILITY_COLOURS = {"paper": "tab:blue", "truncated": "tab:green", "pois": "tab:orange",
                   "pdis": "tab:red"}
"""A colour per practice utility (``critique.importance.UTILITIES``)."""
OPTION_COLOURS = {"paper": "tab:blue", "selection=stable": "tab:green",
                  "utility=truncated": "tab:purple", "utility=pois": "tab:orange",
                  "utility=pdis": "tab:red"}
"""A colour per option of ``critique.options.table1_options``, the same in every figure."""

FIGURES = Path(__file__).resolve().parent.parent / "figures"


class SavedPaths(list[Path]):
    """The paths :func:`save_figure` wrote: a list of ``Path`` that can show itself
    relative to a folder (the notebooks show ``save_figure(...).relative_to(OUT)``,
    so that their outputs name no folder of the machine that ran them)."""

    def relative_to(self, root: str | Path) -> list[str]:
        """The paths relative to ``root``, as POSIX strings.

        Raises:
            ValueError: if a path is not inside ``root``.
        """
        out = []
        for p in self:
            try:
                out.append(Path(p).relative_to(root).as_posix())
            except ValueError:
                raise ValueError(f"root: {p} is not inside {root}") from None
        return out


def save_figure(fig: plt.Figure, name: str, out_dir: str | Path | None = None) -> SavedPaths:
    """Write ``fig`` as ``<out_dir>/<name>.png`` and ``.svg`` (default ``figures/``).

    Returns:
        The two paths (``.relative_to(root)`` gives them relative to ``root``).

    Raises:
        ValueError: if ``name`` is not a plain file stem (letters, digits, ``_``, ``-``).
    """
    if not name or not all(c.isalnum() or c in "_-" for c in name):
        raise ValueError(f"figure name must be a plain file stem; got {name!r}")
    out = Path(out_dir) if out_dir is not None else FIGURES
    out.mkdir(parents=True, exist_ok=True)
    paths = SavedPaths()
    with mpl.rc_context({"svg.hashsalt": name}):
        for ext, meta in (("png", {"Software": None}), ("svg", {"Date": None})):
            path = out / f"{name}.{ext}"
            with atomic_write(path) as fh:
                fig.savefig(fh, format=ext, dpi=110, bbox_inches="tight", metadata=meta)
            paths.append(path)
    return paths


def plot_learning_curves(cells: pd.DataFrame, map: str, ax: plt.Axes | None = None,
                         paper: pd.DataFrame | None = None) -> plt.Axes:
    """Table 1 as curves: value against ``|T|`` per (user, percent), with 95% CI bands.

    Args:
        cells: ``table1(...)["cells"]`` (columns map, user, percent, episodes, mean,
            ci_low, ci_high).
        map: which map.
        ax: where to draw.
        paper: the paper's table (``critique.paper.table1()``), drawn dashed.
    """
    ax = ax or plt.subplots(figsize=(6, 4))[1]
    sel = cells[cells["map"] == map]
    groups = list(sel.groupby(["user", "percent"], sort=True))
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(groups)))
    for colour, ((user, pct), g) in zip(colours, groups, strict=True):
        label = "pure RL" if user == "RL" else f"{user}, {pct}%"
        colour = "k" if user == "RL" else colour
        ax.plot(g["episodes"], g["mean"], color=colour, label=label)
        if g["ci_low"].notna().any():
            ax.fill_between(g["episodes"], g["ci_low"], g["ci_high"], color=colour, alpha=0.15)
        if paper is not None and (map, user, pct) in paper.index:
            row = paper.loc[(map, user, pct)]
            ax.plot(row.index, row.to_numpy(), color=colour, ls="--", lw=0.8)
    ax.axhline(0, color="grey", lw=0.5)
    ax.set(xlabel="practice episodes |T|", ylabel="value of the best policy so far",
           title=f"{map}" + (" (dashed: the paper)" if paper is not None else ""))
    ax.legend(fontsize=7, ncol=2)
    return ax


def plot_lambda_choice(history: pd.DataFrame, candidates: pd.DataFrame, axes,
                       every: int = 1) -> None:
    """Which lambda validation chose (left: the mean over runs at each stage, one line per
    user) and the validated values ``U_i`` across lambda (right: the mean over users and
    runs, every ``every``-th stage), from ``critique.studies.stability_study``."""
    for name, g in history.groupby("user"):
        m = g.groupby("stage")["lambda"].mean()
        axes[0].plot(m.index, m.to_numpy(), marker="o", label=name)
    axes[0].set(xlabel="stage", ylabel="chosen lambda (mean over runs)", ylim=(-0.05, 1.05),
                title="lambda chosen by validation")
    axes[0].legend()
    for stage in sorted(candidates.stage.unique())[::every]:
        u = candidates[candidates.stage == stage].groupby("lambda", sort=False)["value"].mean()
        axes[1].plot(u.index, u.to_numpy(), marker=".", label=f"stage {stage}")
    axes[1].set(xlabel="lambda", ylabel="validated value U_i (mean)", title="U_i across lambda")
    axes[1].legend(fontsize=8)


def plot_stability(history: pd.DataFrame, ax: plt.Axes | None = None) -> plt.Axes:
    """Each stage's critique loss after against before (the stages with critiques before
    their selection), coloured by the chosen lambda: above the line the stage moved away
    from the critiques."""
    ax = ax or plt.subplots(figsize=(6, 3.5))[1]
    h = history.dropna(subset=["critique_loss_before"])
    ax.scatter(h["critique_loss_before"], h["critique_loss_after"], c=h["lambda"],
               cmap="coolwarm", s=14)
    losses = h[["critique_loss_before", "critique_loss_after"]]
    lim = [losses.min().min(), losses.max().max()]
    ax.plot(lim, lim, color="grey", lw=0.7)
    ax.set(xlabel="critique loss per state, before the stage", ylabel="after the stage",
           title="above the line: practice moved away from the critiques (colour: lambda)")
    return ax


def plot_levels(participants: pd.DataFrame, levels, ax: plt.Axes | None = None) -> plt.Axes:
    """Table 2 as bars: the share of participants reaching each level, per map and system."""
    ax = ax or plt.subplots(figsize=(6, 3.5))[1]
    keys = [(m, s) for m in ("map1", "map2") for s in ("supervised", "combined")]
    width = 0.8 / len(keys)
    for i, (m, s) in enumerate(keys):
        sel = participants[(participants["map"] == m) & (participants["system"] == s)]
        share = [(sel["best_value"] >= lv).mean() if len(sel) else np.nan for lv in levels]
        ax.bar(np.arange(len(levels)) + i * width, share, width, label=f"{m}, {s}")
    ax.set_xticks(np.arange(len(levels)) + 0.4 - width / 2, [str(lv) for lv in levels])
    ax.set(xlabel="performance level", ylabel="share of participants", ylim=(0, 1.05))
    ax.legend(fontsize=7)
    return ax


def _systems(frame: pd.DataFrame) -> list[str]:
    """The reaction study's systems in ``frame``, in its order (a ``ValueError`` names an
    unknown one)."""
    from critique.conjectures import ordered_systems

    return ordered_systems(frame["system"], "system")


def _offset(k: int, n: int) -> float:
    """The x shift of line ``k`` of ``n`` at one strength, centred, so that their error
    bars do not hide each other."""
    return (k - (n - 1) / 2) * 0.01


def plot_reaction_grid(levels: pd.DataFrame, map: str = "both maps",
                       ax: plt.Axes | None = None) -> plt.Axes:
    """The fraction of participants reaching the level against the reaction strength,
    one line per system, with 95% intervals over the draws.

    Args:
        levels: ``critique.conjectures.reaction_study(...)["levels"]``.
        map: which rows (``map1``, ``map2`` or ``both maps``).
        ax: where to draw.
    """
    ax = ax or plt.subplots(figsize=(6, 3.5))[1]
    sel = levels[levels["map"] == map]
    systems = _systems(sel)
    for k, system in enumerate(systems):
        g = sel[sel["system"] == system].sort_values("strength")
        x = g["strength"].to_numpy() + _offset(k, len(systems))
        mean = g["mean"].to_numpy()
        err = np.vstack([mean - g["ci_low"].to_numpy(), g["ci_high"].to_numpy() - mean])
        ax.errorbar(x, mean, yerr=err, marker="o", capsize=3, label=system,
                    color=SYSTEM_COLOURS[system])
    level = float(sel["level"].iloc[0]) if len(sel) else float("nan")
    ax.set(xlabel="reaction strength (0: captive users who do not react)", ylim=(0, 1.05),
           ylabel=f"fraction reaching {level:+.0f}\n(mean over draws, 95% CI)", title=map)
    ax.legend(frameon=False, fontsize=8)
    return ax


def plot_reaction_effect(reactions: pd.DataFrame, effect: pd.DataFrame, strength: float,
                         axes) -> None:
    """What the reactions did: the mean frustration after each critique stage at
    ``strength`` (left), and the fitted labels per session against the strength (right),
    one line per system.

    Args:
        reactions, effect: ``reaction_study(...)["reactions"]`` and ``["effect"]``.
        strength: the strength of the left panel.
        axes: two axes.

    Raises:
        ValueError: if no critique stage ran at ``strength``.
    """
    log = reactions[reactions["strength"] == strength]
    if log.empty:
        raise ValueError(f"strength: no critique stage ran at {strength!r}; the strengths are "
                         f"{sorted(set(reactions['strength']))}")
    for system in _systems(log):
        m = log[log["system"] == system].groupby("stage")["frustration"].mean()
        axes[0].plot(m.index, m.to_numpy(), marker=".", label=system,
                     color=SYSTEM_COLOURS[system])
    axes[0].set(xlabel="critique stage", ylabel="mean frustration", title=f"strength {strength:g}")
    systems = _systems(effect)
    for k, system in enumerate(systems):
        g = effect[effect["system"] == system].sort_values("strength")
        mean, low, high = (g[c].to_numpy() for c in ("labels", "labels_ci_low", "labels_ci_high"))
        axes[1].errorbar(g["strength"].to_numpy() + _offset(k, len(systems)), mean,
                         yerr=[mean - low, high - mean],
                         marker="o", capsize=3, label=system, color=SYSTEM_COLOURS[system])
    axes[1].set(xlabel="reaction strength",
                ylabel="labels fitted per session (mean, 95% CI)")
    for ax in axes:
        ax.legend(frameon=False, fontsize=8)


def plot_estimators(cells: pd.DataFrame, runs: pd.DataFrame, history: pd.DataFrame,
                    reference: dict[str, float], axes) -> None:
    """Pure RL with each practice utility: the value against ``|T|`` on each map beside
    ``reference`` (the paper's value after 500 episodes; first two axes), and the median
    effective sample size of the weights, in pure RL and in the combined sessions of
    ``history`` (third axis), a line per utility of ``runs``, in its order.

    Args:
        cells, runs: ``estimator_study(...)["cells"]`` and ``["runs"]``.
        history: ``stability_share(...)["history"]``, with an ``ess[<utility>]`` column
            per utility of ``runs``; only its ``"best"`` selection is drawn.
        reference: the paper's value per map.
        axes: three axes.
    """
    utilities = list(dict.fromkeys(runs["utility"]))
    for ax, map in zip(axes[:2], ("map1", "map2"), strict=True):
        for utility, g in cells[cells["map"] == map].groupby("utility", sort=False):
            ax.plot(g["episodes"], g["mean"], marker=".", label=utility,
                    color=UTILITY_COLOURS[utility])
            ax.fill_between(g["episodes"], g["ci_low"], g["ci_high"], alpha=0.15, lw=0,
                            color=UTILITY_COLOURS[utility])
        ax.axhline(reference[map], color="grey", ls=":", lw=1, label="paper, 500 episodes")
        ax.set(xlabel="practice episodes |T|", ylabel="value of the best policy (95% CI)",
               title=map)
        ax.legend(frameon=False, fontsize=8)
    for utility, g in runs.dropna(subset=["ess"]).groupby("utility", sort=False):
        m = g.groupby("episodes")["ess"].median()
        axes[2].plot(m.index, m.to_numpy(), marker=".", label=f"pure RL, {utility}",
                     color=UTILITY_COLOURS[utility])
    combined = history[history["selection"] == "best"]
    for utility in utilities:
        m = combined.groupby("episodes")[f"ess[{utility}]"].median()
        axes[2].plot(m.index, m.to_numpy(), ls="--", label=f"combined (notebook 06), {utility}",
                     color=UTILITY_COLOURS[utility])
    axes[2].set(xlabel="practice episodes |T|", ylabel="effective sample size (median)",
                yscale="log", title="how many trajectories carry the weight")
    axes[2].legend(frameon=False, fontsize=7)


def plot_step_weights(steps: pd.DataFrame, floor: float, axes) -> None:
    """The weights of a per-decision estimator step by step, a map per axis: the median
    over the runs of the effective sample size at every step after the first stage and
    after the last (log scale, with ``floor``, where the weights count as collapsed),
    and on a second axis the median cumulative share of the reward by that step after
    the last stage.

    Args:
        steps: ``step_weights_study(...)["steps"]``.
        floor: ``critique.conjectures.STEP_ESS_FLOOR``.
        axes: one axis per map of ``steps``, in sorted order.
    """
    maps = sorted(steps["map"].unique())
    for ax, map in zip(axes, maps, strict=True):
        g = steps[steps["map"] == map]
        first, last = g["stage"].min(), g["stage"].max()
        for stage, style in ((first, ":"), (last, "-")):
            m = g[g["stage"] == stage].groupby("step")["ess"].median()
            practice = int(g.loc[g["stage"] == stage, "episodes"].iloc[0])
            ax.plot(m.index, m.to_numpy(), ls=style, color="tab:blue",
                    label=f"ESS after {practice} battles")
        ax.axhline(floor, color="grey", lw=1, ls="--", label=f"ESS {floor:g}")
        ax.set(xlabel="decision step t", ylabel="effective sample size (median over runs)",
               yscale="log", title=map)
        share = g[g["stage"] == last].assign(
            cumulative=lambda f: f.groupby("run")["reward_share"].cumsum())
        c = share.groupby("step")["cumulative"].median()
        twin = ax.twinx()
        twin.plot(c.index, c.to_numpy(), color="tab:red", label="reward by step t (share)")
        twin.set(ylim=(0, 1.02), ylabel="share of the reward by step t")
        lines = ax.get_legend_handles_labels()
        more = twin.get_legend_handles_labels()
        ax.legend(lines[0] + more[0], lines[1] + more[1], frameon=False, fontsize=7,
                  loc="center right")


def plot_option_differences(comparison: pd.DataFrame, axes) -> None:
    """Each option's Table 1 cells minus the paper's against ``|T|``: the mean over the
    cells with its 95% interval, one line per option; one axis per map of
    ``comparison`` (``both maps`` first).

    Args:
        comparison: ``table1_options(...)["comparison"]``.
        axes: one axis per map.
    """
    maps = ["both maps", *sorted(set(comparison["map"]) - {"both maps"})]
    for ax, map in zip(axes, maps, strict=True):
        for option, g in comparison[comparison["map"] == map].groupby("option", sort=False):
            ax.plot(g["episodes"], g["mean"], marker=".", label=option,
                    color=OPTION_COLOURS[option])
            ax.fill_between(g["episodes"], g["ci_low"], g["ci_high"], alpha=0.15,
                            color=OPTION_COLOURS[option])
        ax.axhline(0, color="grey", lw=1, ls=":")
        ax.set(xlabel="practice episodes |T|", title=map,
               ylabel="cell minus the paper's system\n(mean over the cells, 95% CI)")
        ax.legend(frameon=False, fontsize=8)


def _require(frame: pd.DataFrame, columns, what: str) -> None:
    """Raise ``ValueError`` naming the columns ``frame`` lacks."""
    missing = [c for c in columns if c is not None and c not in frame.columns]
    if missing:
        raise ValueError(f"{what}: no column(s) {missing}")


def plot_reference_scores(reference: pd.DataFrame, paper_random: dict[str, float] | None = None,
                          ax: plt.Axes | None = None) -> plt.Axes:
    """The reference policies' mean scores as bars with their 95% intervals, a bar per
    map, and the paper's random policy per map as a dotted line.

    Args:
        reference: ``critique.studies.reference_table(...)`` (columns map, policy, mean,
            ci_low, ci_high).
        paper_random: the paper's score of the random policy per map (``|T| = 0`` of its
            pure RL rows, ``critique.paper.table1()``).
        ax: where to draw.

    Raises:
        ValueError: if a column is missing, or a map lacks a policy another map has.
    """
    _require(reference, ("map", "policy", "mean", "ci_low", "ci_high"), "reference")
    policies = list(dict.fromkeys(reference["policy"]))
    maps = list(dict.fromkeys(reference["map"]))
    for name in maps:
        lacking = sorted(set(policies) - set(reference.loc[reference["map"] == name, "policy"]))
        if lacking:
            raise ValueError(f"reference: map {name!r} has no row for policy(s) {lacking}")
    ax = ax or plt.subplots(figsize=(7, 3.5))[1]
    width = 0.8 / len(maps)
    for j, name in enumerate(maps):
        sel = reference[reference["map"] == name].set_index("policy").loc[policies]
        x = np.arange(len(policies)) + width * j
        ax.bar(x, sel["mean"], width, label=name, color=f"C{j}",
               yerr=[sel["mean"] - sel["ci_low"], sel["ci_high"] - sel["mean"]], capsize=3)
        if paper_random is not None and name in paper_random:
            ax.axhline(paper_random[name], color=f"C{j}", ls=":", lw=1)
    ax.set_xticks(np.arange(len(policies)) + width * (len(maps) - 1) / 2, policies)
    ax.axhline(0, color="grey", lw=0.5)
    ax.set(ylabel="mean score (95% CI)", title="reference policies"
           + (" (dotted: the paper's random policy)" if paper_random is not None else ""))
    ax.legend()
    return ax


def plot_set_sizes(checks, tolerance: float, ax: plt.Axes | None = None) -> plt.Axes:
    """The distribution of ``|O(s)|`` (1 and more) over the decisions of each
    ``critique.expert.PremiseCheck``, a bar per map, on a log scale."""
    ax = ax or plt.subplots(figsize=(6, 3))[1]
    width = 0.8 / max(len(checks), 1)
    for j, c in enumerate(checks):
        share = c.sizes[1:] / max(int(c.sizes.sum()), 1)
        ax.bar(np.arange(1, len(share) + 1) + width * (j - (len(checks) - 1) / 2), share, width,
               label=c.map)
    ax.set(xlabel="|O(s)|", ylabel="share of decisions", yscale="log",
           title=f"|O(s)| at tolerance {tolerance}")
    ax.legend()
    return ax


def plot_tolerance_sweep(sweep: pd.DataFrame, tolerance: float, axes,
                         gap_limit: float = -10.0) -> None:
    """The oracle's tolerance trade-off, a line per map: the premise gap (uniform within
    ``O(s)`` minus greedy, 95% CI) with ``gap_limit`` dotted (left), and the share of
    decisions with ``|O(s)| >= 2`` (right); the chosen ``tolerance`` is a vertical line.

    Args:
        sweep: ``critique.expert.tolerance_sweep(...)``.
        tolerance: the tolerance the users use.
        axes: two axes.
        gap_limit: the premise's limit on the gap.
    """
    for name, part in sweep.groupby("map"):
        axes[0].errorbar(part["tolerance"], part["gap"], yerr=[part["gap"] - part["gap_low"],
                         part["gap_high"] - part["gap"]], marker="o", capsize=3, label=name)
        axes[1].plot(part["tolerance"], part["share_ties"], marker="o", label=name)
    axes[0].axhline(gap_limit, color="grey", ls=":", lw=1)
    axes[0].set(xlabel="tolerance (logits)", ylabel="uniform within O(s) - greedy (95% CI)")
    axes[1].set(xlabel="tolerance (logits)", ylabel="share of decisions with |O(s)| >= 2")
    for ax in axes:
        ax.axvline(tolerance, color="k", lw=0.8)
        ax.legend()


def plot_forest(summary: pd.DataFrame, label: str, ax: plt.Axes | None = None,
                group: str | None = None, order: list | None = None,
                xlabel: str = "mean (95% CI)") -> plt.Axes:
    """Means with their intervals as a forest plot: a row per level of ``label`` (in
    ``order``, default sorted), one series per level of ``group`` (offset a little),
    and a vertical line at 0.

    Args:
        summary: a frame with the columns ``label``, ``mean``, ``ci_low``, ``ci_high``
            (and ``group``), such as ``critique.stats.group_means(...)``.
        label: the column whose levels are the rows.
        ax: where to draw.
        group: a column whose levels are drawn as separate series.
        order: the rows from the bottom up (the first at y = 0); it must name every level.
        xlabel: the x axis's label.

    Raises:
        ValueError: if a column is missing, ``order`` leaves out a level, or a level
            occurs twice in a series.
    """
    _require(summary, (label, group, "mean", "ci_low", "ci_high"), "summary")
    rows = list(order) if order is not None else sorted(summary[label].unique())
    left_out = sorted(set(summary[label]) - set(rows), key=str)
    if left_out:
        raise ValueError(f"order: leaves out the level(s) {left_out} of {label!r}")
    series = [(None, summary)] if group is None else list(summary.groupby(group))
    for key, g in series:
        if g[label].duplicated().any():
            raise ValueError(f"summary: a level of {label!r} occurs twice"
                             + ("" if key is None else f" in {group} {key}"))
    ax = ax or plt.subplots(figsize=(7, 2.8))[1]
    for k, (key, g) in enumerate(series):
        g = g.set_index(label).reindex([r for r in rows if r in set(g[label])])
        y = np.array([rows.index(r) for r in g.index]) + 0.15 * k
        ax.errorbar(g["mean"], y, xerr=[g["mean"] - g["ci_low"], g["ci_high"] - g["mean"]],
                    fmt="o", capsize=3, label=None if group is None else f"{group} {key}")
    ax.set_yticks(np.arange(len(rows)), rows)
    ax.axvline(0, color="grey", lw=0.5)
    ax.set(xlabel=xlabel)
    if group is not None:
        ax.legend(fontsize=8)
    return ax


def plot_score_grid(summary: pd.DataFrame, panel: str, rows: str, columns: str,
                    fig: plt.Figure | None = None, value_label: str = "mean") -> plt.Figure:
    """Heat maps of ``summary["mean"]`` over ``rows`` x ``columns``, one per level of
    ``panel``, on one colour scale; each cell shows its mean and the half-width of its
    95% interval.

    Args:
        summary: ``critique.stats.group_means(...)`` over ``[panel, rows, columns]``.
        panel, rows, columns: its columns.
        fig: where to draw (a new figure by default).
        value_label: the colour bar's label.

    Raises:
        ValueError: if a column is missing or ``summary`` has no rows.
    """
    _require(summary, (panel, rows, columns, "mean", "ci_low", "ci_high"), "summary")
    summary = summary.assign(half_width=(summary["ci_high"] - summary["ci_low"]) / 2)
    panels = list(summary.groupby(panel))
    if not panels:
        raise ValueError("summary: no rows to draw")
    fig = fig or plt.figure(figsize=(4.3 * len(panels), 3.5))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    lo, hi = summary["mean"].min(), summary["mean"].max()
    for ax, (key, g) in zip(axes, panels, strict=True):
        means = g.pivot(index=rows, columns=columns, values="mean")
        widths = g.pivot(index=rows, columns=columns, values="half_width").to_numpy()
        im = ax.imshow(means.to_numpy(), origin="lower", cmap="viridis", vmin=lo, vmax=hi)
        ax.set_xticks(range(means.shape[1]), list(means.columns))
        ax.set_yticks(range(means.shape[0]), list(means.index))
        for (i, j), v in np.ndenumerate(means.to_numpy()):
            light = im.norm(v) > 0.6  # dark text on the light end of the colour map
            ax.text(j, i, f"{v:.0f}\n±{widths[i, j]:.0f}", ha="center", va="center",
                    color="k" if light else "w", fontsize=7)
        ax.set(xlabel=columns, ylabel=rows, title=f"{panel} {key}")
    fig.colorbar(axes[-1].get_images()[0], ax=axes.tolist(), label=value_label)
    return fig


def plot_mass_curves(summary: pd.DataFrame, axes) -> None:
    """The naive-against-expected-ALL study on synthetic problems: the held-out mass
    on ``O(s)`` (mean with 95% interval, a line per method) against ``p_single`` without
    noise (left) and against the noise at the largest ``p_single`` (right).

    Args:
        summary: ``critique.stats.group_means(naive_vs_expected_all(...), ["p_single",
            "noise", "method"], "mass")``.
        axes: two axes.

    Raises:
        ValueError: if a column is missing.
    """
    _require(summary, ("p_single", "noise", "method", "mean", "ci_low", "ci_high"), "summary")
    last = summary["p_single"].max()
    for method, g in summary.groupby("method"):
        for ax, part, x in ((axes[0], g[g["noise"] == 0.0], "p_single"),
                            (axes[1], g[g["p_single"] == last], "noise")):
            ax.errorbar(part[x], part["mean"], [part["mean"] - part["ci_low"],
                        part["ci_high"] - part["mean"]], label=method, capsize=3, marker="o")
    axes[0].set(xlabel="p_single (share of users marking one good action)",
                ylabel="held-out pi(O(s)) (95% CI)", title="no noise: fewer good labels")
    axes[1].set(xlabel="label noise", ylabel="held-out pi(O(s)) (95% CI)",
                title=f"p_single = {last}: noise")
    axes[0].legend(fontsize=8)
