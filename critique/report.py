"""``docs/results.md``: the result tables rendered from ``data/results/*.csv``.

``make reproduce`` calls :func:`write_results_md` after the notebooks have written
their tables, so the document is generated, never copied by hand. The prose lives
in a hand-written template (``docs/results.template.md``) whose ``{{ name }}``
lines are replaced by the tables of :func:`result_tables`. The reference scores of
the battle domain are a marked block of ``docs/battle.md``
(``<!-- begin generated: reference_scores -->`` ... ``<!-- end generated -->``),
refreshed by the same call. ``tests/test_docs.py`` checks that both committed
files equal what these functions render from the committed CSVs.
"""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pandas as pd

from critique import paper
from critique.atomic import write_text

__all__ = ["fill_template", "markdown_table", "reference_scores_markdown", "result_tables",
           "results_markdown", "update_block", "write_results_md"]

ROOT = Path(__file__).resolve().parent.parent
TEMPLATE = ROOT / "docs" / "results.template.md"
_PLACEHOLDER = re.compile(r"^\{\{ *([a-z0-9_]+) *\}\}$", re.MULTILINE)
_POLICY_NAMES = {"random": "random (theta = 0)", "random_enemies": "random over enemies",
                 "builtin": "built-in", "focus_fire": "focus fire",
                 "focus_fire_naive": "focus fire, naive"}


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub markdown table (no trailing newline); cells are ``str()``-ed, ``|`` escaped.

    Raises:
        ValueError: if a row's length differs from the header's.
    """
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise ValueError(f"row {i} has {len(row)} cells; the header has {len(header)}")
    def line(cells: Sequence[object]) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(header), "|" + " --- |" * len(header), *map(line, rows)])


def _f(x: float, digits: int = 1, sign: bool = False) -> str:
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def _ci(low: float, high: float, digits: int = 1, sign: bool = False) -> str:
    return f"[{_f(low, digits, sign)}, {_f(high, digits, sign)}]"


class _TableFileError(ValueError):
    """A table file that is missing or unreadable (the message names it)."""


def _read(results_dir: Path, name: str, **kw) -> pd.DataFrame:
    path = results_dir / f"{name}.csv"
    if not path.is_file():
        raise _TableFileError(f"results_dir: {path} is missing (run `make reproduce`)")
    try:
        return pd.read_csv(path, **kw)
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError) as exc:  # EmptyDataError too
        raise _TableFileError(f"{path}: not a readable table ({exc})") from exc


@contextlib.contextmanager
def _rendering(what: str, results_dir: Path) -> Iterator[None]:
    """Name the table and the folder when a CSV there lacks a column or holds text where
    a number belongs (a file of another layout)."""
    try:
        yield
    except _TableFileError:
        raise  # it names the file already
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        raise ValueError(f"{what}: a CSV in {results_dir} is not of the layout the notebooks "
                         f"write ({type(exc).__name__}: {exc}); regenerate it") from exc


def reference_scores_markdown(results_dir: str | Path) -> str:
    """The reference-policy table of ``docs/battle.md`` from ``reference_scores.csv``."""
    with _rendering("the reference scores of docs/battle.md", Path(results_dir)):
        return _reference_scores(Path(results_dir))


def _reference_scores(results_dir: Path) -> str:
    ref = _read(results_dir, "reference_scores")
    rows = [(r["map"], _POLICY_NAMES.get(r["policy"], r["policy"]), _f(r["mean"], 1, True),
             _ci(r["ci_low"], r["ci_high"], 1, True), f"{r['wins']:.3f}", f"{r['timeouts']:g}",
             _f(r["steps"]), _f(r["return"], 1, True)) for _, r in ref.iterrows()]
    return markdown_table(("map", "policy", "mean score", "95% CI", "wins", "timeouts", "steps",
                           "return"), rows)


def _paper_layout(t: pd.DataFrame) -> str:
    """A Table 1 in the paper's layout (rows ``(map, user, percent)``, columns ``|T|``)."""
    rows = [(m, u, pct, *(_f(v) for v in r)) for (m, u, pct), r in t.iterrows()]
    return markdown_table(("map", "user", "%C", *t.columns), rows)


def _table1(d: Path) -> str:
    return _paper_layout(_read(d, "table1_table").set_index(["map", "user", "percent"]))


def _table1_findings(d: Path) -> str:
    f = _read(d, "table1_findings")
    rows = [(i + 1, r.finding, "holds" if r.holds else "**does not hold**", r.evidence)
            for i, r in enumerate(f.itertuples())]
    return markdown_table(("#", "finding (the paper's)", "ours", "evidence"), rows)


def _table1_rl_500(d: Path) -> str:
    long = _read(d, "table1_rl_long")
    rows = []
    for name, g in long.groupby("map"):
        for episodes in (100, int(g.episodes.max())):
            r = g[g.episodes == episodes].iloc[0]
            rows.append((name, episodes, _f(r["mean"], 1, True), _ci(r.ci_low, r.ci_high, 1, True),
                         _f(paper.RL_500[name], 1, True) if episodes == 500 else ""))
    return markdown_table(("map", "episodes", "pure RL (mean of 5 runs)", "95% CI", "the paper"),
                          rows)


def _table1_work(d: Path) -> str:
    w = _read(d, "table1_work")
    counts = ["fits", "critique_battles", "practice_battles", "validation_battles",
              "test_battles"]
    rows = [(r.phase, r.tasks, *(f"{getattr(r, c):,}" for c in counts)) for r in w.itertuples()]
    rows.append(("all", int(w.tasks.sum()), *(f"{int(w[c].sum()):,}" for c in counts)))
    return markdown_table(("phase", "tasks", "fits", "critique battles", "practice battles",
                           "validation battles", "test battles"), rows)


def _oracle_sizes(d: Path) -> str:
    one = _read(d, "table1_oracle_sizes").set_index("user")
    many = _read(d, "table1_robustness_oracle_sizes").groupby("user")
    share = ["share_ties", "partial", "outside"]
    mean, low, high = many[share].mean(), many[share].min(), many[share].max()
    rows = [(u, r["map"], r["states"], *(f"{100 * r[c]:.1f}%" for c in share),
             *(f"{100 * mean.loc[u, c]:.1f}% [{100 * low.loc[u, c]:.1f}, "
               f"{100 * high.loc[u, c]:.1f}]" for c in share))
            for u, r in one.iterrows()]
    return markdown_table(("user", "map", "states (04)", "ties (04)", "partial (04)",
                           "outside (04)", "ties (08)", "partial (08)", "outside (08)"), rows)


def _table1_robustness(d: Path) -> str:
    f = _read(d, "table1_robustness_findings")
    rows = [(i + 1, r.finding, f"{r.holds} of {r.collections}", _f(r.share, 2),
             _ci(r.ci_low, r.ci_high, 2)) for i, r in enumerate(f.itertuples())]
    return markdown_table(("#", "finding (the paper's)", "holds in", "share",
                           "95% CI (Wilson)"), rows)


def _table2_robustness(d: Path) -> str:
    levels = _read(d, "table2_robustness_levels").set_index(["map", "system"])
    comp = _read(d, "table2_robustness_comparison")
    rows = []
    for r in comp.itertuples():
        sup, com = levels.loc[(r.map, "supervised")], levels.loc[(r.map, "combined")]
        rows.append((r.map, f"{_f(sup['mean'], 2)} {_ci(sup.ci_low, sup.ci_high, 2)}",
                     f"{_f(com['mean'], 2)} {_ci(com.ci_low, com.ci_high, 2)}",
                     f"{_f(r.combined_minus_supervised, 2, True)} "
                     f"{_ci(r.ci_low, r.ci_high, 2, True)}",
                     f"{r.supervised_better} / {r.combined_better} / {r.ties}",
                     f"{_f(r.share_supervised_better, 2)} "
                     f"{_ci(r.share_low, r.share_high, 2)}"))
    level = f"{comp.level.iloc[0]:+.0f}" if len(comp) else ""
    return markdown_table(("map", f"supervised reaching {level}", f"combined reaching {level}",
                           "combined - supervised", "draws: supervised better / combined "
                           "better / same", "share supervised better"), rows)


def _levels(table: pd.DataFrame) -> str:
    header = ["level", *(f"{m} {s}" for m, s in table.columns)]
    rows = [(level, *table.loc[level]) for level in table.index]
    return markdown_table(header, rows)


def _table2(name: str) -> Callable[[Path], str]:
    def render(d: Path) -> str:
        return _levels(_read(d, name, header=[0, 1], index_col=0))
    return render


def _table2_effort(d: Path) -> str:
    rows = []
    for tag, label in (("table2", "captive"), ("table2_not_captive", "not captive")):
        p = _read(d, f"{tag}_participants")
        for system, g in p.groupby("system", sort=False):
            rows.append((label, system, _f(g.labels.mean()), _f(g.labels_unfitted.mean()),
                         _f(g.stages.mean()), _f(g.minutes.mean()),
                         _f(g.practice_battles.mean()), _f(g.validation_battles.mean())))
    return markdown_table(("users", "system", "fitted labels", "unfitted labels",
                           "fitted stages", "minutes", "practice battles",
                           "validation battles"), rows)


def _paired(frame: pd.DataFrame, keys: Sequence[str]) -> str:
    rows = [(*(r[k] for k in keys), _f(r["mean"], 1, True), _ci(r.ci_low, r.ci_high, 1, True),
             r.n) for _, r in frame.iterrows()]
    return markdown_table((*keys, "paired difference", "95% CI", "collections"), rows)


def _user_model_variants(d: Path) -> str:
    scores = _read(d, "user_model_variants").groupby("model", sort=False).score.mean()
    paired = _read(d, "user_model_variants_paired").set_index("model")
    rows = []
    for model, mean in scores.items():
        if model in paired.index:
            r = paired.loc[model]
            diff, ci = _f(r["mean"], 1, True), _ci(r.ci_low, r.ci_high, 1, True)
        else:
            diff, ci = "(baseline)", ""
        rows.append((model, _f(mean, 1, True), diff, ci))
    return markdown_table(("assumed user model", "mean score", "minus the paper's model", "95% CI"),
                          rows)


def _misspecification(d: Path) -> str:
    m = _read(d, "misspecification_paired")
    out = []
    for noise, g in m.groupby("true_noise"):
        rates = g.model.str.split(",")
        g = g.assign(eps_plus=rates.str[0], eps_minus=rates.str[1])
        minus = sorted(set(g.eps_minus) | {"0.0"})
        cells = {(r.eps_plus, r.eps_minus):
                 _f(r.mean, 1, True) + ("*" if r.ci_low > 0 or r.ci_high < 0 else "")
                 for r in g.itertuples()}
        rows = [(p, *(cells.get((p, q), "0 (baseline)") for q in minus))
                for p in sorted(set(g.eps_plus) | {"0.0"})]
        out.append(f"True noise {noise:g}:\n\n"
                   + markdown_table(("assumed eps+ \\ eps-", *minus), rows))
    return "\n\n".join(out)


def _naive_vs_all_synthetic(d: Path) -> str:
    s = _read(d, "naive_vs_all_synthetic")
    means = s.groupby(["p_single", "noise", "method"]).mass.mean().unstack("method")
    methods = list(means.columns)
    rows = [(f"{p:g}", f"{n:g}", *(f"{v:.3f}" for v in means.loc[(p, n)]))
            for p, n in means.index]
    return markdown_table(("p_single", "noise", *methods), rows)


def _naive_vs_all_battle(d: Path) -> str:
    return _paired(_read(d, "naive_vs_all_battle_paired"), ("noise", "method"))


def _lambda_stability(d: Path) -> str:
    # the flag computed from the losses before they were rounded into the CSV
    h = _read(d, "lambda_stability").dropna(subset=["critique_loss_before"])
    h = h.assign(away=h["contradicting"].astype(bool), high=h["lambda"] > 0.55)
    rows = [(user, len(g), int(g.away.sum()), _f(g["lambda"].mean(), 2))
            for user, g in h.groupby("user")]
    rows += [(f"all, lambda {'>' if high else '<='} 0.55", len(g), int(g.away.sum()), "")
             for high, g in h.groupby("high")]
    return markdown_table(("stages of", "stages", "moved away from the critiques",
                           "mean chosen lambda"), rows)


def _cell(mean: float, low: float, high: float, digits: int = 2, sign: bool = False) -> str:
    return f"{_f(mean, digits, sign)} {_ci(low, high, digits, sign)}"


def _conjectures_reactions(d: Path) -> str:
    levels = _read(d, "conjectures_reactions_levels")
    comp = _read(d, "conjectures_reactions_comparison")
    levels = levels[levels["map"] == "both maps"].set_index(["strength", "system"])
    comp = comp[comp["map"] == "both maps"].set_index(["strength", "system"])
    from critique.conjectures import ordered_systems

    rows = []
    systems = ordered_systems(levels.index.get_level_values("system"),
                              "conjectures_reactions_levels.csv, system")
    for strength in sorted(levels.index.get_level_values("strength").unique()):
        for system in systems:
            if (strength, system) not in levels.index:
                continue
            lv = levels.loc[(strength, system)]
            row = [f"{strength:g}", system, _cell(lv["mean"], lv.ci_low, lv.ci_high)]
            if system == "supervised":
                row += ["", ""]
            else:
                c = comp.loc[(strength, system)]
                row += [_cell(c.minus_baseline, c.ci_low, c.ci_high, sign=True),
                        f"{c.baseline_better} / {c.system_better} / {c.ties}"]
            rows.append(row)
    level = f"{levels['level'].iloc[0]:+.0f}" if len(levels) else ""
    return markdown_table(("strength", "system", f"fraction reaching {level}",
                           "minus supervised (paired by draw)",
                           "draws: supervised better / worse / same"), rows)


def _pooled_settings(d: Path) -> float:
    """The level of the two studies that ``pooled_captive`` puts together, once their
    provenance shows that they ran one protocol (the same experiment settings, captive
    users, the same level)."""
    names = ("conjectures_reactions_sessions", "table2_robustness_participants")
    settings = []
    for name in names:
        path = d / f"{name}.provenance.json"
        if not path.is_file():
            raise ValueError(f"results_dir: {path} is missing (run `make reproduce`)")
        prov = json.loads(path.read_text())
        found = prov.get("settings") if isinstance(prov, dict) else None
        if not isinstance(found, dict) or not isinstance(found.get("experiment"), dict) \
                or "level" not in found:
            raise ValueError(f"{path}: needs settings.experiment and settings.level")
        settings.append(found)
    (a, b), (fa, fb) = settings, (f"{n}.provenance.json" for n in names)
    for field in ("experiment", "level"):
        if a.get(field) != b.get(field):
            raise ValueError(f"{fa} and {fb}: settings.{field} differ ({a.get(field)!r} and "
                             f"{b.get(field)!r}); their captive draws are not one protocol")
    if a["experiment"].get("captive") is not True:
        raise ValueError(f"{fa}: settings.experiment.captive is "
                         f"{a['experiment'].get('captive')!r}; the pooled draws need captive users")
    return float(a["level"])


def _conjectures_pooled(d: Path) -> str:
    from critique.conjectures import pooled_captive

    level = _pooled_settings(d)
    out = pooled_captive(_read(d, "conjectures_reactions_sessions"),
                         _read(d, "table2_robustness_participants"), level)
    levels = out["levels"][out["levels"]["map"] == "both maps"].set_index("system")
    comp = out["comparison"][out["comparison"]["map"] == "both maps"].set_index("system")
    rows = []
    for _, st in out["studies"].iterrows():
        lv = levels.loc[st.system]
        row = [st.system, f"{st.reactions_reached} / {st.reactions_participants}",
               f"{st.robustness_reached} / {st.robustness_participants}", f"{st.fisher_p:.2f}",
               _cell(lv["mean"], lv.ci_low, lv.ci_high, digits=3)]
        if st.system in comp.index:
            c = comp.loc[st.system]
            row += [_cell(c.minus_baseline, c.ci_low, c.ci_high, digits=3, sign=True),
                    f"{c.baseline_better} / {c.system_better} / {c.ties}"]
        else:
            row += ["", ""]
        rows.append(row)
    n = int(levels["n"].iloc[0])
    return markdown_table(("system", "07 (strength 0): reached", "08: reached",
                           "Fisher's p, 07 against 08",
                           f"fraction reaching {level:+.0f}, {n} draws",
                           "minus supervised (paired by draw)",
                           "draws: supervised better / worse / same"), rows)


def _conjectures_stability(d: Path) -> str:
    s = _read(d, "conjectures_stability_shares")
    rows = [(r.selection, r.user, f"{r.contradicting} of {r.stages}",
             _cell(r.share, r.ci_low, r.ci_high), _f(r.critique_loss_after, 3),
             str(r.kept_current), _f(r.final_best_value, 1, True))
            for r in s.itertuples()]
    return markdown_table(("selection", "user", "stages contradicting the critiques",
                           "share (Wilson 95% CI)", "mean critique loss after a stage",
                           "stages that kept the current policy",
                           "best value after the last stage (mean over the sessions)"), rows)


def _conjectures_estimators(d: Path) -> str:
    cells = _read(d, "conjectures_estimators_cells")
    runs = _read(d, "conjectures_estimators_runs")
    rows = []
    for (map, utility), g in cells.groupby(["map", "utility"], sort=False):
        g = g.set_index("episodes")
        every = g.index[g["n"] == g["n"].max()].max()  # the last |T| that every run reached
        ends = sorted({every, g.index.max()} | ({100} & set(g.index)))  # 100: Table 1's |T|
        values = [f"{e}: {_cell(r['mean'], r['ci_low'], r['ci_high'], 1, True)} ({int(r['n'])})"
                  for e in ends for r in [g.loc[e]]]
        ess = runs[(runs["map"] == map) & (runs["utility"] == utility)]["ess"].dropna()
        rows.append((map, utility, " / ".join(values), _f(float(ess.median()), 2),
                     _f(float(ess.quantile(0.9)), 2), _f(paper.RL_500[map], 1, True)))
    return markdown_table(("map", "utility", "pure RL at |T|: mean [95% CI] (runs)",
                           "ESS, median over stages and runs", "ESS, 90th percentile",
                           "the paper, 500 episodes"), rows)


def _conjectures_step_weights(d: Path) -> str:
    from critique.conjectures import STEP_ESS_FLOOR

    summary = _read(d, "conjectures_step_weights_summary")
    rows = []
    for map, g in summary.groupby("map", sort=True):
        for _, r in g[g["stage"].isin([g["stage"].min(), g["stage"].max()])].iterrows():
            weighted = (f"{_f(r.reward_weighted_ess_median, 2)} "
                        f"({_f(r.reward_weighted_ess_min, 2)}-{_f(r.reward_weighted_ess_max, 2)})")
            rows.append((map, int(r.practice), _f(r.trajectory_ess_median, 2), weighted,
                         f"{r.collapse_step_median:g} ({r.collapse_step_min:g}-"
                         f"{r.collapse_step_max:g})",
                         f"{_f(100 * r.reward_before_collapse_median, 1)}% "
                         f"({_f(100 * r.reward_before_collapse_max, 1)}%)"))
    return markdown_table(("map", "practice battles", "ESS of the whole trajectories",
                           "ESS weighted by the reward (range over runs)",
                           f"first step with ESS < {STEP_ESS_FLOOR:g} (range)",
                           "reward before it, median (largest)"), rows)


def _conjectures_table1(d: Path) -> str:
    cmp = _read(d, "conjectures_table1_comparison")
    options = list(dict.fromkeys(_read(d, "conjectures_table1_findings")["option"]))
    cmp = cmp[cmp["episodes"] == cmp["episodes"].max()].assign(
        o=lambda f: f["option"].map(options.index),
        m=lambda f: f["map"].map(["map1", "map2", "both maps"].index)).sort_values(["o", "m"])
    rows = [(r.option, r.map, _cell(r.mean, r.ci_low, r.ci_high, 1, True),
             f"{r.better} / {r.worse} of {r.n}") for r in cmp.itertuples()]
    last = int(cmp["episodes"].max()) if len(cmp) else ""
    return markdown_table(("option", "map", f"cell minus the paper's at |T| = {last} (mean "
                           "over the cells, 95% CI)", "cells higher / lower"), rows)


def _conjectures_table1_findings(d: Path) -> str:
    f = _read(d, "conjectures_table1_findings")
    options = list(dict.fromkeys(f["option"]))
    held = f.pivot(index="finding", columns="option", values="holds")
    rows = [(finding, *("holds" if held.loc[finding, o] else "fails" for o in options))
            for finding in dict.fromkeys(f["finding"])]
    return markdown_table(("finding", *options), rows)


_TABLES: dict[str, Callable[[Path], str]] = {
    "table1": _table1, "table1_paper": lambda d: _paper_layout(paper.table1()),
    "table1_findings": _table1_findings, "table1_rl_500": _table1_rl_500,
    "table1_work": _table1_work, "oracle_sizes": _oracle_sizes,
    "table2": _table2("table2_table"),
    "table1_robustness": _table1_robustness, "table2_robustness": _table2_robustness,
    "table2_paper": lambda d: _levels(paper.table2()),
    "table2_not_captive": _table2("table2_not_captive_table"), "table2_effort": _table2_effort,
    "user_model_variants": _user_model_variants, "misspecification": _misspecification,
    "naive_vs_all_synthetic": _naive_vs_all_synthetic,
    "naive_vs_all_battle": _naive_vs_all_battle, "lambda_stability": _lambda_stability,
    "reference_scores": reference_scores_markdown,
    "conjectures_reactions": _conjectures_reactions,
    "conjectures_pooled": _conjectures_pooled,
    "conjectures_stability": _conjectures_stability,
    "conjectures_estimators": _conjectures_estimators,
    "conjectures_step_weights": _conjectures_step_weights,
    "conjectures_table1": _conjectures_table1,
    "conjectures_table1_findings": _conjectures_table1_findings,
}


def result_tables(results_dir: str | Path) -> dict[str, str]:
    """Every generated table, by placeholder name, rendered from ``results_dir``'s CSVs."""
    d = Path(results_dir)
    tables = {}
    for name, render in _TABLES.items():
        with _rendering(f"the table {name!r} of docs/results.md", d):
            tables[name] = render(d)
    return tables


def fill_template(template: str, tables: dict[str, str]) -> str:
    """Replace every ``{{ name }}`` line of ``template`` by ``tables[name]``.

    Raises:
        ValueError: naming a placeholder that ``tables`` does not have.
    """
    unknown = sorted(set(_PLACEHOLDER.findall(template)) - set(tables))
    if unknown:
        raise ValueError(f"template: unknown placeholder(s) {unknown}; known: {sorted(tables)}")
    return _PLACEHOLDER.sub(lambda m: tables[m.group(1)], template)


def results_markdown(results_dir: str | Path, template: str | Path = TEMPLATE) -> str:
    """``docs/results.md`` as rendered from ``results_dir`` (``data/results``) and ``template``."""
    return fill_template(Path(template).read_text(), result_tables(results_dir))


def update_block(text: str, name: str, content: str) -> str:
    """Replace the marked block ``name`` of ``text`` by ``content``.

    Raises:
        ValueError: if ``text`` does not hold exactly one such block.
    """
    begin, end = f"<!-- begin generated: {name} -->\n", "<!-- end generated -->"
    start = text.find(begin)
    stop = text.find(end, start + len(begin)) if start >= 0 else -1
    if start < 0 or stop < 0 or text.count(begin) != 1:
        raise ValueError(f"text must hold exactly one block {begin.strip()} ... {end}")
    return text[:start + len(begin)] + content + "\n" + text[stop:]


def write_results_md(results_dir: str | Path = ROOT / "data" / "results",
                     docs_dir: str | Path = ROOT / "docs") -> list[Path]:
    """Write ``docs/results.md`` and refresh the reference-score block of ``docs/battle.md``.

    Returns:
        The two paths written.
    """
    docs = Path(docs_dir)
    results = docs / "results.md"
    write_text(results, results_markdown(results_dir, docs / "results.template.md"))
    battle = docs / "battle.md"
    write_text(battle, update_block(battle.read_text(), "reference_scores",
                                    reference_scores_markdown(results_dir)))
    return [results, battle]
