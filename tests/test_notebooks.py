"""Every notebook executes in QUICK mode (parameters injected as papermill does, in a
copy of the layout: the ``quick_runs`` fixture of ``conftest.py``) without an error,
anything on stderr or an absolute path; the committed notebooks
carry a complete run; and the values the notebooks computed are checked.

The QUICK executions take minutes, so the tests that use them are in the slow tier
(``make test-slow``); the checks of the committed notebooks are fast."""

import nbformat
import numpy as np
import pandas as pd
import pytest

from tests.helpers import NOTEBOOKS, absolute_paths


def test_there_are_nine_notebooks():
    assert [p.stem[:2] for p in NOTEBOOKS] == ["00", "01", "02", "03", "04", "05", "06", "07",
                                               "08"]


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_quick_run_has_no_stderr(quick_runs, path):
    _, executed = quick_runs
    for i, cell in enumerate(executed[path.stem].cells):
        for output in cell.get("outputs", []):
            assert output.get("name") != "stderr", f"cell {i} wrote to stderr: {output['text']}"
            assert output.get("output_type") != "error", f"cell {i} failed"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_quick_run_with_the_injected_out_dir_holds_no_absolute_path(quick_runs, path):
    out, _ = quick_runs
    text = (out / "notebooks" / path.name).read_text()
    assert absolute_paths(text) == []


@pytest.mark.slow
@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if "save_figure(" in p.read_text()],
                         ids=lambda p: p.stem)
def test_quick_run_shows_its_figures_inline(quick_runs, path):
    # the tests run with MPLBACKEND=Agg; the kernel runs without it (reproduce.kernel_env)
    _, executed = quick_runs
    assert any(_images(c) for c in executed[path.stem].cells), (
        f"{path.name}: no figure is shown in the executed notebook")


@pytest.mark.slow
def test_quick_run_shows_saved_paths_relative_to_the_out_dir(quick_runs):
    out, executed = quick_runs
    assert (out / "figures" / "reference_scores.png").is_file()
    assert (out / "data" / "results" / "reference_scores.csv").is_file()
    outputs = [o for c in executed["01_battle_domain"].cells for o in c.get("outputs", [])]
    shown = [str(o.get("data", {}).get("text/plain", "")) for o in outputs]
    assert "['figures/reference_scores.png', 'figures/reference_scores.svg']" in shown


@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if "save_figure(" in p.read_text()],
                         ids=lambda p: p.stem)
def test_committed_notebook_shows_the_figures_it_saves(path):
    nb = nbformat.read(path, as_version=4)
    unshown = [i for i, c in enumerate(nb.cells)
               if c.cell_type == "code" and "save_figure(" in c.source and not _images(c)]
    assert not unshown, f"{path.name}: cells {unshown} save a figure and show none"


def _images(cell):
    return [o for o in cell.get("outputs", []) if "image/png" in o.get("data", {})]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_notebook_is_a_complete_run(path):
    nb = nbformat.read(path, as_version=4)
    assert path.stat().st_size < 5_000_000
    assert "parameters" in nb.cells[1].metadata.get("tags", [])
    counts = [c.execution_count for c in nb.cells if c.cell_type == "code"]
    assert None not in counts, "a code cell was not executed"
    assert counts == sorted(counts) and len(set(counts)) == len(counts), counts
    injected = [c for c in nb.cells if "injected-parameters" in c.metadata.get("tags", [])]
    assert injected and "QUICK = False" in injected[0].source, "not a full run"
    for cell in nb.cells:
        assert all(o.get("output_type") != "error" for o in cell.get("outputs", []))


@pytest.mark.slow
def test_quick_table1_keeps_the_papers_layout_and_checks_every_finding(quick_runs):
    out, _ = quick_runs
    table = pd.read_csv(out / "data/results/table1_quick_table.csv", index_col=[0, 1, 2])
    assert list(table.columns) == [str(e) for e in range(0, 101, 10)]
    from critique import paper

    assert sorted(table.index) == sorted(paper.table1().index)
    findings = pd.read_csv(out / "data/results/table1_quick_findings.csv")
    assert len(findings) == 5 and findings["holds"].isin([True, False]).all()
    assert findings["evidence"].str.len().gt(0).all()


@pytest.mark.slow
def test_quick_table2_has_the_papers_layout(quick_runs):
    out, _ = quick_runs
    from critique import paper

    for tag in ("table2", "table2_not_captive"):
        table = pd.read_csv(out / f"data/results/{tag}_quick_table.csv", header=[0, 1],
                            index_col=0)
        assert list(table.columns) == list(paper.table2().columns)
        assert list(table.index) == list(paper.table2().index)
        fractions = table.stack([0, 1], future_stack=True).str.split("/", expand=True).astype(int)
        assert (fractions[0] <= fractions[1]).all()
        n = table.loc[-50].str.split("/").str[1].astype(int)  # participants per column
        assert n[("map1", "Supervised")] == 6 and n[("map2", "Supervised")] == 4
        assert n[("map1", "Combined")] == 4 and n[("map2", "Combined")] == 6
        assert (n.xs("both maps", level=0) == 10).all()


@pytest.mark.slow
def test_quick_figures_written(quick_runs):
    out, _ = quick_runs
    names = {p.stem for p in (out / "figures").glob("*.png")}
    assert {"battle_maps", "reference_scores", "user_model_loss", "misspecification",
            "naive_vs_all_synthetic", "naive_vs_all_battle", "user_model_variants",
            "table1_learning_curves", "table2_levels",
            "lambda_choice", "stability", "conjectures_reaction_grid",
            "conjectures_reaction_effect", "conjectures_estimators", "conjectures_step_weights",
            "conjectures_table1_options", "table1_robustness_findings",
            "table2_robustness_levels"} <= names
    for p in (out / "figures").glob("*.png"):
        assert (out / "figures" / f"{p.stem}.svg").exists()


@pytest.mark.slow
def test_quick_conjectures_tables_follow_from_their_sessions(quick_runs):
    out, _ = quick_runs
    results = out / "data/results"
    history = pd.read_csv(results / "conjectures_quick_stability_history.csv")
    shares = pd.read_csv(results / "conjectures_quick_stability_shares.csv")
    flags = history.groupby(["selection", "user"])["contradicting"].apply(
        lambda s: int(s.eq(True).sum()))
    for r in shares.itertuples():
        assert r.contradicting == flags[(r.selection, r.user)]
        assert r.ci_low <= r.share <= r.ci_high
    effect = pd.read_csv(results / "conjectures_quick_reactions_effect.csv")
    sessions = pd.read_csv(results / "conjectures_quick_reactions_sessions.csv")
    labels = sessions.groupby(["strength", "system"])["labels"].mean()
    for r in effect.itertuples():  # a bootstrap interval need not hold the mean: its ends
        assert r.labels == pytest.approx(labels[(r.strength, r.system)])
        assert r.labels_ci_low <= r.labels_ci_high
    per_draw = pd.read_csv(results / "conjectures_quick_reactions_per_draw.csv")
    wide = per_draw.pivot_table(index=["strength", "map", "draw"], columns="system",
                                values="fraction")
    versus = pd.read_csv(results / "conjectures_quick_reactions_versus_combined.csv")
    assert set(versus["system"]) == {"combined, pdis"} and len(versus) == len(
        wide.groupby(level=["strength", "map"]))
    for r in versus.itertuples():  # each utility's system minus the paper's combined one
        g = wide.loc[(r.strength, r.map)]
        diff = g[r.system] - g["combined"]
        assert r.minus_baseline == pytest.approx(diff.mean(), abs=1e-5)  # both CSVs rounded
        assert (r.system_better, r.baseline_better, r.ties) == (
            (diff > 0).sum(), (diff < 0).sum(), (diff == 0).sum())
    cells = pd.read_csv(results / "conjectures_quick_estimators_cells.csv")
    assert set(cells["utility"]) == {"paper", "truncated", "pois", "pdis"}
    defined = cells["ci_method"] != "none"
    assert (cells.ci_low[defined] <= cells.ci_high[defined]).all()
    assert cells.ci_low[~defined].isna().all() and (cells.n[~defined] == 1).all()
    steps = pd.read_csv(results / "conjectures_quick_step_weights_steps.csv")
    shares = steps.groupby(["map", "run", "stage"])["reward_share"].sum()
    assert np.allclose(shares, 1.0) and (steps["ess"] >= 1 - 1e-9).all()
    first = steps[steps["step"] == 0]
    assert (first["running"] == first["episodes"]).all()  # every practice battle counts
    weights = pd.read_csv(results / "conjectures_quick_step_weights_runs.csv")
    assert len(weights) == len(shares) and (weights["reward_before_collapse"] <= 1 + 1e-9).all()


@pytest.mark.slow
def test_quick_battle_studies_are_repeated_over_collections(quick_runs):
    out, _ = quick_runs
    battle = pd.read_csv(out / "data/results/naive_vs_all_battle.csv")
    per = battle.groupby(["noise", "repeat"]).method.nunique()
    assert (per == 4).all() and battle.groupby("noise").repeat.nunique().eq(2).all()
    paired = pd.read_csv(out / "data/results/naive_vs_all_battle_paired.csv")
    assert set(paired.method) == {"naive", "naive_negatives", "expected_all_matched"}
    assert (paired.ci_low <= paired["mean"]).all() and (paired["mean"] <= paired.ci_high).all()
    mis = pd.read_csv(out / "data/results/misspecification.csv")
    assert mis.groupby(["true_noise", "model"]).repeat.nunique().eq(2).all()
    mis_paired = pd.read_csv(out / "data/results/misspecification_paired.csv")
    assert len(mis_paired) == mis.true_noise.nunique() * (mis.model.nunique() - 1)
    assert "0.0,0.0" not in set(mis_paired.model) and mis_paired.n.eq(2).all()
    variants = pd.read_csv(out / "data/results/user_model_variants_paired.csv")
    assert "paper (0, 0, 0.5)" not in set(variants.model) and len(variants) == 4
