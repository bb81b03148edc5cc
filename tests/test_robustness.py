"""Robustness of Tables 1 and 2 over fresh collections and draws (``critique.robustness``)."""

import numpy as np
import pandas as pd
import pytest

import critique.robustness as robustness
from critique.experiments import ExperimentSettings
from critique.profiles import PARTICIPANTS, TABLE1_USERS
from critique.robustness import RobustnessSettings, table1_robustness, table2_robustness
from critique.runner import make_executor

TINY = ExperimentSettings(runs=1, stages=1, practice_episodes=2, lambdas=(0.0, 1.0), n_eval=2,
                          n_test=2, fit_max_iter=5, collect_max_stages=6, rl_long_stages=1,
                          supervised_minutes=4.0, combined_minutes=8.0)


@pytest.mark.parametrize(("field", "value"), [("collections", 1), ("collections", 1001),
                                              ("draws", 0), ("draws", 2.5), ("runs", 0),
                                              ("rl_runs", True), ("level", float("nan"))])
def test_settings_out_of_range_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"RobustnessSettings.{field} must be"):
        RobustnessSettings(**{field: value})
    with pytest.raises(TypeError, match=r"RobustnessSettings\.experiment"):
        RobustnessSettings(experiment={"runs": 1})
    for level in ("50", True):
        with pytest.raises(TypeError, match=r"RobustnessSettings\.level must be a real number"):
            RobustnessSettings(level=level)


def test_quick_settings_are_small_and_valid():
    q = RobustnessSettings.quick()
    assert (q.collections, q.draws, q.rl_runs, q.experiment.stages) == (2, 2, 1, 4)
    assert q.experiment == ExperimentSettings(**{**ExperimentSettings.quick().__dict__,
                                                 "stages": 4})


def test_table2_robustness_counts_each_draw_and_compares_the_systems(monkeypatch):
    # draw 0: supervised better on map1; draw 1: combined better on map1; map2 always tied
    values = {(0, "supervised", "map1"): 60.0, (0, "combined", "map1"): 10.0,
              (1, "supervised", "map1"): 10.0, (1, "combined", "map1"): 70.0,
              (0, "supervised", "map2"): 55.0, (0, "combined", "map2"): 51.0,
              (1, "supervised", "map2"): 50.0, (1, "combined", "map2"): 80.0}
    monkeypatch.setattr(robustness, "PARTICIPANTS", {"P01": PARTICIPANTS["P01"],
                                                    "P07": PARTICIPANTS["P07"]})

    def fake(tasks, *a, **k):
        rows = []
        for t in tasks:
            user, system = t.args[0], t.args[1]
            map = PARTICIPANTS[user].map if system == "supervised" else PARTICIPANTS[user].other_map
            rows.append({"user": user, "system": system, "map": map,
                         "best_value": values[(t.key[1], system, map)]})
        return rows

    monkeypatch.setattr(robustness, "run_tasks", fake)
    out = table2_robustness(RobustnessSettings(draws=2, experiment=TINY))
    per = out["per_draw"].set_index(["draw", "map", "system"])
    assert per.loc[(0, "map1", "supervised"), "fraction"] == 1.0
    assert per.loc[(0, "map1", "combined"), "fraction"] == 0.0
    assert per.loc[(1, "both maps", "combined"), "reached"] == 2
    assert per.loc[(0, "both maps", "supervised"), "participants"] == 2
    comp = out["comparison"].set_index("map")
    assert comp.loc["map1", ["supervised_better", "combined_better", "ties"]].tolist() == [1, 1, 0]
    assert comp.loc["map2", ["supervised_better", "combined_better", "ties"]].tolist() == [0, 0, 2]
    assert comp.loc["both maps", "combined_minus_supervised"] == 0.0  # draw 0: -1/2, 1: +1/2
    lv = out["levels"].set_index(["map", "system"])
    assert lv.loc[("map1", "supervised"), "mean"] == 0.5
    assert lv.loc[("map2", "supervised"), "mean"] == 1.0 and out["levels"]["level"].eq(50).all()
    assert set(out["participants"]["draw"]) == {0, 1}


def _two_users(monkeypatch):
    monkeypatch.setattr(robustness, "TABLE1_USERS", {u: TABLE1_USERS[u] for u in ("User 1",
                                                                              "User 4")})
    monkeypatch.setattr(robustness, "PARTICIPANTS", {u: PARTICIPANTS[u] for u in ("P02", "P07")})


def test_table1_robustness_evaluates_every_finding_per_collection(monkeypatch):
    _two_users(monkeypatch)
    s = RobustnessSettings(collections=2, rl_runs=1, experiment=TINY)
    out = table1_robustness(s, seed=3, progress=False)
    per, findings = out["per_collection"], out["findings"]
    assert sorted(per["collection"].unique()) == [0, 1] and len(per) == 10
    assert (findings["collections"] == 2).all() and len(findings) == 5
    assert (findings["holds"] == per.groupby("finding", sort=False)["holds"].sum().to_numpy()).all()
    assert ((findings.ci_low <= findings.share) & (findings.share <= findings.ci_high)).all()
    assert findings["ci_method"].eq("wilson").all()
    # pure RL is shared: one set of runs, and finding 1 the same in both collections
    runs = out["runs"]
    assert set(runs.loc[runs.user == "RL", "collection"]) == {-1}
    assert per[per.finding.str.startswith("pure RL")]["holds"].nunique() == 1
    cells = out["cells"]
    users = cells[cells.user != "RL"]
    assert (users["n"] == 2).all() and len(users) == 2 * 4 * 2  # users x cuts x |T|
    by_hand = runs[(runs.user == "User 4") & (runs.percent == 50) & (runs.episodes == 0)]
    got = users[(users.user == "User 4") & (users.percent == 50) & (users.episodes == 0)]
    assert got["mean"].item() == pytest.approx(by_hand["value"].mean())
    assert set(out["collection"]["percent"]) == {25, 50, 75, 100}
    # the battles each run played, and every phase's total (as Table 1 reports them)
    work = out["work"].set_index("phase")
    assert list(work.index) == ["collect", "rl", "practice"]
    assert work.loc["collect", "tasks"] == 2 * 2 and work.loc["collect", "critique_battles"] > 0
    last = runs[runs.episodes == runs.episodes.max()]
    for phase, sel in (("rl", last.user == "RL"), ("practice", last.user != "RL")):
        assert work.loc[phase, "tasks"] == sel.sum()
        for b in ("practice_battles", "validation_battles", "test_battles", "fits"):
            total = last.loc[sel, b].sum() if b != "fits" else runs.loc[
                (runs.user == "RL") == (phase == "rl"), "fits"].sum()
            assert work.loc[phase, b] == total > 0, (phase, b)
    sizes = out["oracle_sizes"]
    pairs = sorted(zip(sizes.user, sizes.collection, strict=True))
    assert pairs == [(u, c) for u in ("User 1", "User 4") for c in (0, 1)]
    assert (sizes["states"] > 0).all() and sizes["share_ties"].between(0, 1).all()


@pytest.mark.slow
def test_the_studies_are_the_same_on_one_and_two_workers(monkeypatch):
    _two_users(monkeypatch)
    s = RobustnessSettings(collections=2, draws=2, rl_runs=1, experiment=TINY)
    one = {**table1_robustness(s, seed=1, progress=False),
           **table2_robustness(s, seed=1, progress=False)}
    with make_executor(2) as ex:
        two = {**table1_robustness(s, seed=1, executor=ex, progress=False),
               **table2_robustness(s, seed=1, executor=ex, progress=False)}
    for name in one:
        pd.testing.assert_frame_equal(one[name], two[name], obj=name)
    assert not np.isnan(one["runs"]["value"]).any()


def test_the_plots_draw_each_share_and_fraction_with_its_interval():
    import matplotlib
    matplotlib.use("Agg")
    findings = pd.DataFrame({"finding": ["a", "b"], "share": [0.2, 0.9], "ci_low": [0.1, 0.6],
                             "ci_high": [0.5, 1.0], "collections": [10, 10]})
    ax = robustness.plot_finding_shares(findings)
    assert [round(p.get_width(), 6) for p in ax.patches] == [0.2, 0.9]
    assert "10 collections" in ax.get_xlabel()
    levels = pd.DataFrame([{"map": m, "system": s, "mean": v, "ci_low": v - 0.1,
                            "ci_high": v + 0.1, "level": 50.0}
                           for (m, s), v in zip([(m, s) for s in robustness.SYSTEMS
                                                 for m in robustness.MAPS],
                                                [0.1, 0.2, 0.3, 0.4, 0.5, 0.6], strict=True)])
    ax = robustness.plot_level_fractions(levels)
    heights = [round(p.get_height(), 6) for p in ax.patches]
    assert heights == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]  # supervised on each map, then combined
    assert "+50" in ax.get_ylabel()
