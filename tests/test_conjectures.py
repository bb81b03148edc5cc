"""The paper's conjectures as experiments (``critique.conjectures``)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import critique.conjectures as conjectures
import critique.robustness as robustness
from critique.conjectures import (
    ESTIMATORS_KEY,
    REACTIONS_KEY,
    SYSTEMS,
    ConjectureSettings,
    estimator_study,
    pooled_captive,
    reaction_study,
    stability_share,
    table1_options,
)
from critique.experiments import ExperimentSettings, participant_task, practice_task, table1
from critique.importance import UTILITIES
from critique.plots import OPTION_COLOURS, SYSTEM_COLOURS, UTILITY_COLOURS
from critique.profiles import PARTICIPANTS
from critique.robustness import RobustnessSettings, level_comparison
from critique.runner import task_rng

ROOT = Path(__file__).resolve().parent.parent
TINY = ExperimentSettings(runs=1, stages=2, practice_episodes=2, lambdas=(0.0, 1.0), n_eval=2,
                          n_test=2, fit_max_iter=5, collect_max_stages=6, rl_long_stages=1,
                          supervised_minutes=2.0, combined_minutes=3.0)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("strengths", (), "strengths must be a non-empty tuple"),
    ("strengths", (0.0, 1.5), "every strength must be a number in"),
    ("strengths", [0.0], "strengths must be a non-empty tuple"),
    ("strengths", (0.5, 0.5), "strengths must be distinct"),
    ("stable_strengths", (0.5,), "must be among strengths"),
    ("draws", 1, r"draws must be an integer in \[2"),
    ("rl_runs", 0, r"rl_runs must be an integer in \[1"),
    ("rl_long_runs", 6, "rl_long_runs .6. must be at most rl_runs"),
    ("rl_long_stages", 3, "rl_long_stages .3. must be at least experiment.stages"),
    ("utilities", ("paper", "per-decision"), "must be one of"),
    ("level", float("inf"), "level must be finite"),
    ("table1_users", (), "table1_users must be a non-empty tuple"),
    ("table1_users", ("User 9",), r"table1_users must be .* of \('User 1'"),
    ("table1_users", ("User 1", "User 1"), "table1_users must be .*distinct"),
    ("utilities", ("paper", "pois", "pois"), "utilities must be .*distinct"),
    ("reaction_utilities", ("paper",), r"reaction_utilities must be .* of \('truncated'"),
    ("reaction_utilities", ("pdis", "pdis"), "reaction_utilities must be .*distinct"),
    ("reaction_utilities", ["pdis"], "reaction_utilities must be a tuple"),
    ("experiment", replace(TINY, selection="stable"), "experiment must be the paper's system"),
    ("experiment", replace(TINY, utility="pois"), "experiment must be the paper's system"),
])
def test_settings_out_of_range_name_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        ConjectureSettings(**{field: value})


def test_an_unknown_selection_or_utility_lists_the_choices():
    with pytest.raises(ValueError, match=r"ExperimentSettings\.selection must be one of "
                                         r"\('best', 'stable'\)"):
        ExperimentSettings(selection="keep")
    with pytest.raises(ValueError, match=r"ExperimentSettings\.utility must be one of "
                                         r"\('paper', 'truncated'"):
        ExperimentSettings(utility="per-decision")
    with pytest.raises(ValueError, match=r"ConjectureSettings\.level must be finite"):
        ConjectureSettings(level="high")
    with pytest.raises(TypeError, match=r"ConjectureSettings\.experiment"):
        ConjectureSettings(experiment={"stages": 1})


def test_the_defaults_are_the_papers_system():
    assert ExperimentSettings().teach("combined", "map1").selection == "best"
    assert ExperimentSettings().teach("combined", "map1").utility == "paper"
    q = ConjectureSettings.quick()
    assert q.draws == 2 and set(q.stable_strengths) <= set(q.strengths)


def test_reaction_study_pairs_every_strength_and_system_on_one_key(monkeypatch):
    two = {name: PARTICIPANTS[name] for name in ("P01", "P07")}  # one supervised on each map
    monkeypatch.setattr(conjectures, "PARTICIPANTS", two)
    s = ConjectureSettings(strengths=(0.0, 1.0), stable_strengths=(1.0,),
                           reaction_utilities=("pdis",), draws=2, experiment=TINY)
    out = reaction_study(s, seed=3, progress=False)
    sessions = out["sessions"]
    n = len(two)
    assert len(sessions) == 2 * n * 3 + 2 * n * 4  # strength 0: three systems, 1: four
    assert set(sessions[sessions["strength"] == 0.0]["system"]) == {*SYSTEMS[:2],
                                                                    "combined, pdis"}
    # the first critique stage of a session does not depend on the strength, the selection
    # or the utility
    first = out["reactions"][out["reactions"]["stage"] == 1]
    combined = first[first["system"].str.startswith("combined")]
    for _, g in combined.groupby(["draw", "user"]):
        assert g["wrong_share"].nunique() == 1 and g["labels"].nunique() == 1
    # a session is participant_task on the documented key
    for strength, system, exp, k in [
            (1.0, "combined, stable", replace(TINY, selection="stable"), 3),
            (0.0, "combined, pdis", replace(TINY, utility="pdis"), 2)]:
        row = sessions[(sessions["strength"] == strength) & (sessions["system"] == system)
                       ].iloc[k]
        i, d = list(two).index(row["user"]), int(row["draw"])
        again = participant_task(row["user"], "combined", exp, strength,
                                 rng=task_rng(3, (REACTIONS_KEY, d, i, 1)))
        assert again["best_value"] == row["best_value"] and again["labels"] == row["labels"]
    # the levels are the sessions' counts
    per = out["per_draw"].set_index(["strength", "draw", "map", "system"])
    for (strength, d, system), g in sessions.groupby(["strength", "draw", "system"]):
        reached = int((g["best_value"] >= s.level).sum())
        assert per.loc[(strength, d, "both maps", system), "reached"] == reached
    # each system minus supervised, paired by draw
    frac = out["per_draw"][out["per_draw"]["map"] == "both maps"].pivot_table(
        index=["strength", "draw"], columns="system", values="fraction")
    comp = out["comparison"]
    for r in comp[comp["map"] == "both maps"].itertuples():
        diff = (frac.loc[r.strength, r.system] - frac.loc[r.strength, "supervised"]).mean()
        assert r.minus_baseline == pytest.approx(diff)
    assert set(comp[comp["strength"] == 0.0]["system"]) == {"combined", "combined, pdis"}
    assert set(comp[comp["strength"] == 1.0]["system"]) == {"combined", "combined, stable",
                                                            "combined, pdis"}
    # the utility's system minus the paper's combined one, paired by draw
    versus = out["versus_combined"]
    assert set(versus["system"]) == {"combined, pdis"} and len(versus) == 2 * 3
    for r in versus[versus["map"] == "both maps"].itertuples():
        diff = (frac.loc[r.strength, r.system] - frac.loc[r.strength, "combined"]).mean()
        assert r.minus_baseline == pytest.approx(diff)
    # every other system's sessions paired with the combined one's, participant by draw
    agree = out["agreement"].set_index(["strength", "system"])
    assert sorted(agree.index) == sorted([(0.0, "supervised"), (0.0, "combined, pdis"),
                                          (1.0, "supervised"), (1.0, "combined, stable"),
                                          (1.0, "combined, pdis")])
    wide = sessions.pivot_table(index=["strength", "draw", "user"], columns="system",
                                values="best_value") >= s.level
    for (strength, system), r in agree.iterrows():
        w = wide.loc[strength]
        assert r["sessions"] == 2 * n
        assert r["both"] == (w[system] & w["combined"]).sum()
        assert r["only_system"] == (w[system] & ~w["combined"]).sum()
        assert r["only_baseline"] == (~w[system] & w["combined"]).sum()
        assert r["both"] + r["neither"] + r["only_system"] + r["only_baseline"] == 2 * n
    # what the reactions did: means over the sessions, errors over all the labels given
    effect = out["effect"].set_index(["strength", "system"])
    assert len(effect) == 7
    for (strength, system), g in sessions.groupby(["strength", "system"]):
        e = effect.loc[(strength, system)]
        assert e["labels"] == pytest.approx(g["labels"].mean())
        assert e["contradicted"] == pytest.approx(g["contradicted"].mean())
        assert e["frustration"] == pytest.approx(g["frustration"].mean())
        assert e["best_value"] == pytest.approx(g["best_value"].mean())
        log = out["reactions"][(out["reactions"]["strength"] == strength)
                               & (out["reactions"]["system"] == system)]
        assert e["error_share"] == pytest.approx(log["errors"].sum() / log["labels"].sum())
        assert e["labels_ci_low"] <= e["labels"] <= e["labels_ci_high"]


def _fake_participant(user, system, exp, strength, *, rng):
    """A stand-in for participant_task whose numbers depend on its draw, its utility and
    the strength, so that every comparison and interval of the study is not degenerate."""
    from critique.profiles import get_profile

    p = get_profile(user)
    labels = int(rng.integers(10, 60))
    shift = {"paper": 0.0, "pdis": 25.0, "pois": -25.0}[exp.utility]
    return {"user": user, "system": system, "map": p.map if system == "supervised"
            else p.other_map, "labels": labels, "critique_battles": int(rng.integers(2, 9)),
            "contradicted": int(rng.integers(0, 2)), "frustration": strength * rng.random(),
            "best_value": float(rng.normal(50.0, 30.0)) + shift, "strength": strength,
            "reactions": [{"stage": 1, "frustration": 0.0, "errors": int(rng.integers(0, 5)),
                           "labels": labels}]}


def test_adding_a_utility_to_the_reaction_study_moves_no_other_row(monkeypatch):
    four = {name: PARTICIPANTS[name] for name in ("P01", "P02", "P07", "P08")}
    monkeypatch.setattr(conjectures, "PARTICIPANTS", four)
    monkeypatch.setattr(conjectures, "participant_task", _fake_participant)
    base = ConjectureSettings(strengths=(0.0, 1.0), stable_strengths=(1.0,), draws=8,
                              experiment=TINY)
    runs = {u: reaction_study(replace(base, reaction_utilities=u), seed=3, progress=False)
            for u in [(), ("pdis",), ("pdis", "pois")]}
    both = runs[("pdis", "pois")]
    assert set(both["sessions"]["system"]) == {*SYSTEMS[:3], "combined, pdis",
                                              "combined, pois"}
    # the utility reaches the sessions: a pdis session is the combined one's draw + 25
    s = both["sessions"].set_index(["strength", "draw", "user", "system"])["best_value"]
    combined = s.xs("combined", level="system")
    assert np.allclose(s.xs("combined, pdis", level="system") - combined, 25.0)
    reached = s.unstack("system") >= base.level  # agreement with the combined system
    agree = both["agreement"].set_index(["strength", "system"])
    ups = agree.xs("combined, pdis", level="system")  # 25 above the combined sessions
    downs = agree.xs("combined, pois", level="system")  # 25 below
    assert (ups["only_system"] > 0).all() and (ups["only_baseline"] == 0).all()
    assert (downs["only_baseline"] > 0).all() and (downs["only_system"] == 0).all()
    for (strength, system), r in agree.iterrows():
        w = reached.loc[strength][[system, "combined"]].dropna()
        assert (r["sessions"], r["only_system"], r["only_baseline"]) == (
            len(w), (w[system] & ~w["combined"]).sum(), (~w[system] & w["combined"]).sum())
    for name in ("levels", "comparison", "per_draw", "effect", "versus_combined",
                 "agreement"):
        frame = both[name]
        for u, run in runs.items():  # each system's rows as in the runs without the others
            if name == "versus_combined" and not u:  # no utility: no rows, the columns
                assert run[name].empty and list(run[name].columns) == list(frame.columns)
                continue
            keep = frame["system"].isin([*SYSTEMS[:3], *(f"combined, {x}" for x in u)])
            mine = frame[keep].reset_index(drop=True)
            if name == "effect":  # one row per strength and system, in the sessions' order
                order = ["strength", "system"]
                mine = mine.sort_values(order, ignore_index=True)
                run = {name: run[name].sort_values(order, ignore_index=True)}
            pd.testing.assert_frame_equal(mine, run[name], obj=f"{name} of {u}")
    # the intervals are not degenerate, so the equalities above depend on the seeds
    levels = both["levels"]
    assert (levels["ci_high"] > levels["ci_low"]).mean() > 0.8
    effect = both["effect"]
    assert (effect["labels_ci_high"] > effect["labels_ci_low"]).all()


def test_at_strength_0_a_reacting_participant_is_the_captive_one():
    for system in ("supervised", "combined"):
        key = (REACTIONS_KEY, 0, 4, int(system == "combined"))
        captive = participant_task("P05", system, TINY, None, rng=task_rng(5, key))
        still = participant_task("P05", system, TINY, 0.0, rng=task_rng(5, key))
        # the user still judges each stage (a count of its critique stages) but never reacts
        assert still["frustration"] == 0.0
        assert still["contradicted"] == int(still["contradicted"])
        assert 0 <= still["contradicted"] < still["critique_battles"]
        for name, value in captive.items():
            assert still[name] == value, name


def test_the_stable_selection_never_takes_a_policy_beyond_its_tolerance():
    s = ConjectureSettings(stability_runs=1, stability_stages=3, experiment=TINY)
    out = stability_share(s, seed=5, progress=False)
    h = out["history"].dropna(subset=["critique_loss_before"])
    stable, best = h[h["selection"] == "stable"], h[h["selection"] == "best"]
    tol = TINY.teach("combined", "map1").stable_tolerance
    assert (stable["critique_loss_after"] <= stable["critique_loss_before"] + tol + 1e-9).all()
    # on this seed "best" does take such a policy, so the bound above is the filter's doing
    assert (best["critique_loss_after"] > best["critique_loss_before"] + tol + 1e-9).any()
    assert len(stable) == len(best) > 0
    shares = out["shares"].set_index(["selection", "user"])
    for (selection, user), g in h.groupby(["selection", "user"]):
        worse = int((g["critique_loss_after"] > g["critique_loss_before"] + 1e-9).sum())
        assert shares.loc[(selection, user), "contradicting"] == worse
    assert {"ess[paper]", "ess[truncated]", "ess[pois]"} <= set(out["history"].columns)
    assert (out["history"]["ess[paper]"] >= 1 - 1e-9).all()


def test_the_stability_shares_count_kept_policies_and_average_the_sessions():
    nan = float("nan")
    history = pd.DataFrame({  # user A: two sessions of two stages, the second kept its policy
        "selection": "stable", "user": "A", "run": [0, 0, 1, 1], "stage": [1, 2, 1, 2],
        "lambda": [0.5, nan, 0.0, 1.0], "value": [10.0, nan, 30.0, 50.0],
        "best_value": [10.0, 10.0, 30.0, 50.0], "critique_loss_before": [nan, 0.2, nan, 0.3],
        "critique_loss_after": [0.2, 0.2, 0.3, 0.5]})
    row = conjectures._shares(history).iloc[0]
    assert (row["contradicting"], row["stages"], row["kept_current"]) == (1, 2, 1)
    assert row["value"] == 30.0  # the chosen policies' values; a kept stage chose none
    assert row["final_best_value"] == 30.0  # (10 + 50) / 2: each session's last best value
    assert row["critique_loss_after"] == pytest.approx(0.35)


def test_a_continued_pure_rl_run_starts_as_the_short_run():
    s = ConjectureSettings(rl_runs=2, rl_long_runs=1, rl_long_stages=3,
                           utilities=("paper", "truncated"), experiment=TINY)
    out = estimator_study(s, seed=2, progress=False)
    runs = out["runs"]
    long = runs[(runs["utility"] == "truncated") & (runs["map"] == "map2") & (runs["run"] == 0)]
    assert long["episodes"].tolist() == [0, 2, 4, 6]
    short = practice_task("map2", None, TINY.stages, replace(TINY, utility="truncated"),
                          rng=task_rng(2, (ESTIMATORS_KEY, 1, 0)))
    pd.testing.assert_frame_equal(long.iloc[:3][short.columns].reset_index(drop=True), short)
    cells = out["cells"].set_index(["utility", "map", "episodes"])
    assert cells.loc[("paper", "map1", 4), "n"] == 2 and cells.loc[("paper", "map1", 6), "n"] == 1
    assert np.isnan(runs[runs["episodes"] == 0]["ess"]).all()
    assert (runs[runs["episodes"] > 0]["ess"] >= 1 - 1e-9).all()


def test_the_committed_robustness_tables_follow_from_its_sessions(monkeypatch):
    results = ROOT / "data" / "results"
    sessions = pd.read_csv(results / "table2_robustness_participants.csv")
    by_key = {(r.draw, r.user, r.system): r._asdict() for r in sessions.itertuples(index=False)}

    def committed_sessions(tasks, *args, **kwargs):
        return [{k: v for k, v in by_key[(t.key[1], t.args[0], t.args[1])].items() if k != "draw"}
                for t in tasks]

    monkeypatch.setattr(robustness, "run_tasks", committed_sessions)
    out = robustness.table2_robustness(RobustnessSettings(draws=int(sessions["draw"].max()) + 1))
    for name in ("levels", "comparison", "per_draw"):
        committed = pd.read_csv(results / f"table2_robustness_{name}.csv")
        pd.testing.assert_frame_equal(out[name], committed, check_dtype=False, atol=5e-6)
    assert set(level_comparison(sessions, 50.0, 0)["comparison"]["system"]) == {"combined"}


def test_a_missing_system_in_a_group_is_named():
    sessions = pd.read_csv(ROOT / "data" / "results" / "table2_robustness_participants.csv")
    with pytest.raises(ValueError, match=r"no session of system 'combined' on map1 in "
                                         r"\{'draw': 0\}"):
        level_comparison(sessions[sessions["system"] == "supervised"], 50.0)


@pytest.mark.parametrize("systems, baseline", [(("combined",), "combined"),
                                               (("supervised", "combined"), "stable")])
def test_a_comparison_without_a_baseline_and_another_system_is_refused(systems, baseline):
    sessions = pd.read_csv(ROOT / "data" / "results" / "table2_robustness_participants.csv")
    with pytest.raises(ValueError, match=rf"systems must hold the baseline '{baseline}' and at "
                                         r"least one other system; got \("):
        level_comparison(sessions, 50.0, systems=systems, baseline=baseline)


def test_the_study_systems_come_in_one_order_and_an_unknown_one_is_named():
    assert conjectures.ordered_systems(["combined, pdis", "supervised", "combined"], "x") == [
        "supervised", "combined", "combined, pdis"]
    with pytest.raises(ValueError, match=r"levels.csv, system: \['greedy'\] not among the "
                                         r"reaction study's systems"):
        conjectures.ordered_systems(["combined", "greedy"], "levels.csv, system")


def test_level_agreement_counts_each_participants_paired_sessions():
    # two strengths, two draws, two participants; best values chosen so each count is known
    rows = []
    values = {  # (strength, draw, user): (supervised, combined, combined pdis)
        (0.0, 0, "P01"): (60, 70, 40), (0.0, 0, "P02"): (10, 20, 80),
        (0.0, 1, "P01"): (60, 55, 51), (0.0, 1, "P02"): (90, 10, 10),
        (1.0, 0, "P01"): (40, 30, 20), (1.0, 0, "P02"): (50, 49, 50),
    }
    for (strength, draw, user), vals in values.items():
        for system, v in zip(("supervised", "combined", "combined, pdis"), vals, strict=True):
            rows.append({"strength": strength, "draw": draw, "user": user, "system": system,
                         "best_value": float(v)})
    got = conjectures.level_agreement(pd.DataFrame(rows), 50)
    assert got[["strength", "system"]].values.tolist() == [
        [0.0, "supervised"], [0.0, "combined, pdis"], [1.0, "supervised"], [1.0, "combined, pdis"]]
    counts = got[["sessions", "both", "neither", "only_system", "only_baseline"]].values.tolist()
    assert counts == [[4, 2, 1, 1, 0], [4, 1, 1, 1, 1], [2, 0, 1, 1, 0], [2, 0, 1, 1, 0]]
    assert got["agree_share"].tolist() == [0.75, 0.5, 0.5, 0.5]
    first = pd.DataFrame(rows).query("strength == 0").drop(columns="strength")
    whole = conjectures.level_agreement(first, 50, baseline="supervised", by=())
    assert whole["system"].tolist() == ["combined", "combined, pdis"]
    assert whole[["sessions", "both", "neither", "only_system", "only_baseline"]
                 ].values.tolist() == [[4, 2, 1, 0, 1], [4, 1, 0, 1, 2]]
    with pytest.raises(ValueError, match="no session of the baseline 'combined, stable'"):
        conjectures.level_agreement(pd.DataFrame(rows), 50, baseline="combined, stable")
    with pytest.raises(ValueError, match=r"no column\(s\) \['strength'\]"):
        conjectures.level_agreement(pd.DataFrame(rows).drop(columns="strength"), 50)
    with pytest.raises(ValueError, match=r"two sessions of one system in one draw of \[\]"):
        conjectures.level_agreement(pd.DataFrame(rows), 50, by=())  # strengths together
    alone = conjectures.level_agreement(pd.DataFrame(rows).query("system == 'combined'"), 50)
    assert alone.empty and list(alone.columns) == list(got.columns)  # no pair: no rows


def test_every_system_and_option_has_one_colour():
    assert tuple(SYSTEM_COLOURS) == conjectures.SYSTEMS  # the figures' order
    assert len(set(SYSTEM_COLOURS.values())) == len(SYSTEM_COLOURS)
    names = {"paper", "selection=stable", *(f"utility={u}" for u in UTILITIES if u != "paper")}
    assert set(OPTION_COLOURS) == names
    assert len(set(OPTION_COLOURS.values())) == len(names)
    assert set(UTILITY_COLOURS) == set(UTILITIES)
    assert len(set(UTILITY_COLOURS.values())) == len(UTILITIES)


def test_table1_options_pair_every_option_with_table1s_own_runs():
    tiny = replace(TINY, stages=1, collect_max_stages=1)
    settings = ConjectureSettings(experiment=tiny, table1_users=("User 4", "User 1"))
    out = table1_options(settings, seed=3, progress=False)
    runs = out["runs"]
    assert list(runs["option"].unique()) == ["paper", "selection=stable", "utility=truncated",
                                             "utility=pois", "utility=pdis"]
    # the paper's option is Table 1 itself: the same collections, cuts, keys and values
    order = ["map", "user", "percent", "run", "episodes"]
    full = table1(tiny, seed=3, progress=False)["runs"]
    ref = full[full["user"].isin(["RL", "User 4", "User 1"])].sort_values(order,
                                                                          ignore_index=True)
    mine = runs[runs["option"] == "paper"].sort_values(order, ignore_index=True)
    for column in ref.columns:
        pd.testing.assert_series_equal(mine[column], ref[column], check_dtype=False)
    # one map's users alone: that map's pure-RL runs keep Table 1's keys
    alone = table1_options(replace(settings, table1_users=("User 1",), utilities=("paper",)),
                           seed=3, progress=False)["runs"]
    assert set(alone["map"]) == {"map2"}
    alone = alone[alone["option"] == "paper"].sort_values(order, ignore_index=True)
    ref = full[full["user"].isin(["RL", "User 1"]) & (full["map"] == "map2")].sort_values(
        order, ignore_index=True)
    pd.testing.assert_series_equal(alone["value"], ref["value"])
    # every option starts from the same cuts: the pure-supervised |T| = 0 point of the
    # critique rows does not depend on how practice selects or weighs
    start = runs[(runs["episodes"] == 0) & (runs["user"] != "RL")]
    assert start.groupby(["user", "percent", "run"])["value"].nunique().eq(1).all()
    assert set(out["comparison"]["option"]) == {"selection=stable", "utility=truncated",
                                                "utility=pois", "utility=pdis"}
    assert set(out["comparison"]["map"]) == {"map1", "map2", "both maps"}
    cmp = out["comparison"]
    cells = out["cells"]
    one = cmp[(cmp["option"] == "utility=truncated") & (cmp["map"] == "map1")
              & (cmp["episodes"] == 2)]
    a = cells[(cells["option"] == "utility=truncated") & (cells["map"] == "map1")
              & (cells["episodes"] == 2) & (cells["user"] != "RL")]["mean"].to_numpy()
    b = cells[(cells["option"] == "paper") & (cells["map"] == "map1")
              & (cells["episodes"] == 2) & (cells["user"] != "RL")]["mean"].to_numpy()
    assert one["mean"].item() == pytest.approx((a - b).mean()) and one["n"].item() == len(a) == 4
    assert one["better"].item() == int((a > b).sum()) and one["worse"].item() == int((a < b).sum())
    assert (cmp.loc[cmp["episodes"] > 0, "mean"] != 0).any()  # the options do differ
    both = cmp[(cmp["map"] == "both maps") & (cmp["option"] == "utility=truncated")
               & (cmp["episodes"] == 2)]
    assert both["n"].item() == 8
    assert set(out["findings"]["option"]) == set(runs["option"])
    assert out["table"].index.names == ["option", "map", "user", "percent"]
    assert set(out["collection"]["user"]) == {"User 4", "User 1"}


def _sessions(draws, reached, system, strength=None):
    """``draws`` draws of 10 sessions of ``system`` on map1 and map2, ``reached[d]`` of
    draw ``d`` at +60 and the others at 0."""
    rows = [{"draw": d, "user": f"P{i:02d}", "map": "map1" if i < 5 else "map2",
             "system": system, "best_value": 60.0 if i < reached[d] else 0.0}
            for d in range(draws) for i in range(10)]
    frame = pd.DataFrame(rows)
    return frame if strength is None else frame.assign(strength=strength)


def test_pooled_captive_puts_both_studies_draws_together():
    from scipy.stats import fisher_exact

    reactions = pd.concat([_sessions(3, [9, 8, 7], "supervised", 0.0),
                           _sessions(3, [6, 6, 6], "combined", 0.0),
                           _sessions(3, [0, 0, 0], "supervised", 1.0),  # reacting: left out
                           _sessions(3, [0, 0, 0], "combined", 1.0)])
    robustness = pd.concat([_sessions(2, [10, 10], "supervised"),
                            _sessions(2, [5, 7], "combined")])
    out = pooled_captive(reactions, robustness, 50.0)
    per_draw = out["per_draw"]
    assert sorted(per_draw["draw"].unique()) == [0, 1, 2, 3, 4]
    assert set(per_draw.loc[per_draw["draw"] >= 3, "study"]) == {"robustness"}
    both = out["levels"].set_index(["map", "system"]).loc[("both maps", "supervised")]
    assert both["n"] == 5 and np.isclose(both["mean"], (0.9 + 0.8 + 0.7 + 1 + 1) / 5)
    comp = out["comparison"].set_index("map").loc["both maps"]
    assert (comp.baseline_better, comp.system_better, comp.ties) == (5, 0, 0)
    studies = out["studies"].set_index("system")
    sup = studies.loc["supervised"]
    assert (sup.reactions_reached, sup.reactions_participants) == (24, 30)
    assert (sup.robustness_reached, sup.robustness_participants) == (20, 20)
    assert np.isclose(sup.fisher_p, fisher_exact([[24, 6], [20, 0]]).pvalue)
    with pytest.raises(ValueError, match=r"robustness has no captive session of \['combined'\]"):
        pooled_captive(reactions, robustness[robustness["system"] == "supervised"], 50.0)


def test_the_step_weights_study_weighs_all_the_practice_so_far_step_by_step():
    s = ConjectureSettings(rl_runs=2, rl_long_runs=0, experiment=TINY)
    out = conjectures.step_weights_study(s, seed=3, progress=False)
    steps, runs = out["steps"], out["runs"]
    assert sorted(runs[["map", "run", "stage"]].itertuples(index=False, name=None)) == [
        (m, r, st) for m in ("map1", "map2") for r in (0, 1) for st in (1, 2)]
    for (_, _, stage), g in steps.groupby(["map", "run", "stage"]):
        assert g["running"].iloc[0] == TINY.practice_episodes * stage  # every batch so far
        assert g["step"].tolist() == list(range(len(g)))
        assert np.isclose(g["reward_share"].sum(), 1.0)
        assert (g["ess"] >= 1 - 1e-9).all() and (g["ess"] <= g["running"].iloc[0] + 1e-9).all()
    row = runs.iloc[0]
    g = steps[(steps["map"] == row["map"]) & (steps["run"] == row["run"])
              & (steps["stage"] == row["stage"])]
    below = np.flatnonzero(g["ess"].to_numpy() < conjectures.STEP_ESS_FLOOR)
    assert row.collapse_step == (below[0] if below.size else len(g))
    assert np.isclose(row.reward_before_collapse, g["reward_share"].iloc[:row.collapse_step].sum())
    assert np.isclose(row.trajectory_ess, g["ess"].iloc[-1])
    again = conjectures.step_weights_study(s, seed=3, progress=False)
    pd.testing.assert_frame_equal(again["steps"], steps)
    med = out["summary"].set_index(["map", "stage"]).loc[("map1", 1), "trajectory_ess_median"]
    assert np.isclose(med, runs[(runs["map"] == "map1") & (runs["stage"] == 1)][
        "trajectory_ess"].median())
