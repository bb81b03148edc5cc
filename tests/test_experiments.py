"""Experiments of Tables 1 and 2 (``critique.experiments``) on cheap settings."""

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from critique import CritiqueSet
from critique.experiments import ExperimentSettings, critique_segments
from critique.profiles import TABLE1_USERS
from tests.helpers import random_critiques

CHEAP = ExperimentSettings(runs=1, stages=1, practice_episodes=2, lambdas=(0.0, 1.0), n_eval=2,
                           n_test=2, fit_max_iter=5)


def test_critique_segments_are_ordered_prefixes(rng):
    C = random_critiques(rng, M=40)
    segs = critique_segments(C)
    labels = [s.n_labels for s in segs]
    assert labels == sorted(labels) and segs[-1] == C
    for s, p in zip(segs, (25, 50, 75, 100), strict=True):
        assert s.n_labels <= C.n_labels * p / 100 < s.n_labels + C.plus.sum(1).max() + \
            C.minus.sum(1).max() + 1
        assert s == C.prefix(len(s))


def test_findings_hold_on_the_papers_table_and_fail_when_broken():
    from critique import paper
    from critique.experiments import table1_findings

    t = paper.table1()
    assert table1_findings(t)["holds"].all()
    broken = t.copy()
    broken.loc[("map2", "RL", 0), 100] = 5.0  # pure RL wins
    broken.loc[("map1", "User 3"), :] = -50.0  # a user that never wins and never improves
    got = table1_findings(broken).set_index("finding")["holds"]
    assert list(got) == [False, False, True, True, False]  # 3 of 4 users still improve
    assert "map2: best 5.0" in table1_findings(broken)["evidence"][0]


def test_table2_counts_participants_per_map_and_system(monkeypatch):
    import critique.experiments as experiments

    cases = [("supervised", "map1", 60.0), ("supervised", "map1", -10.0),
             ("combined", "map2", 85.0), ("supervised", "map2", 0.0)]
    rows = [{"user": f"P{i:02d}", "system": s, "map": m, "best_value": v}
            for i, (s, m, v) in enumerate(cases)]
    monkeypatch.setattr(experiments, "run_tasks", lambda tasks, *a, **k: rows)
    table = experiments.table2(CHEAP)["table"]
    assert table.loc[50, ("map1", "Supervised")] == "1/2"
    assert table.loc[0, ("map2", "Supervised")] == "1/1"
    assert table.loc[80, ("map2", "Combined")] == "1/1"
    assert table.loc[-50, ("both maps", "Supervised")] == "3/3"
    assert table.loc[100, ("both maps", "Combined")] == "0/1"


@pytest.mark.parametrize(("field", "value"), [
    ("n_test", 0), ("runs", 2.5), ("stages", -1), ("supervised_minutes", 0.0), ("l2", -1e-3),
    ("supervised_minutes", float("inf")), ("combined_minutes", float("nan")),
    ("l2", float("inf")), ("lambdas", ()), ("lambdas", (2.0,)), ("lambdas", [0.0, 1.0]),
])
def test_settings_are_validated(field, value):
    with pytest.raises(ValueError, match=f"ExperimentSettings.{field} must be"):
        ExperimentSettings(**{field: value})


@pytest.mark.parametrize(("field", "value"), [("combined_minutes", True), ("captive", "no"),
                                              ("supervised_minutes", "30"),
                                              ("lambdas", (True, 0.5))])
def test_settings_of_the_wrong_type_are_named(field, value):
    with pytest.raises(TypeError, match=f"ExperimentSettings.{field} must be"):
        ExperimentSettings(**{field: value})


# ---- Table 1: |T| = 0 is pure supervised; the battles are counted -------------------------

def _small_collection():
    from critique.critics import SimulatedUser
    from critique.studies import collect_critiques

    user = SimulatedUser(look_rate=0.3, budget=None)
    return collect_critiques(user, "map1", 1, rng=np.random.default_rng(1))


def test_practice_starts_from_the_pure_supervised_fit_and_counts_its_battles(monkeypatch):
    import critique.experiments as experiments
    import critique.tasks as tasks
    from critique import fit
    from critique.teach import TeachingSession, TeachSettings

    played = {"test": 0}
    evaluate = tasks.evaluate_policies

    def counting(thetas, map, n, seed):
        played["test"] += len(np.atleast_2d(thetas)) * n
        return evaluate(thetas, map, n, seed)

    monkeypatch.setattr(tasks, "evaluate_policies", counting)
    C = _small_collection()
    settings = ExperimentSettings(runs=1, stages=2, practice_episodes=2, lambdas=(0.0, 0.5, 1.0),
                                  n_eval=2, n_test=3, fit_max_iter=5)
    rows = experiments.practice_task("map1", C, 2, settings, rng=np.random.default_rng(3))
    assert rows["lambda"].iloc[0] == 0.0 and rows["fits"].tolist() == [1, 3, 3]
    assert rows["practice_battles"].tolist() == [0, 2, 4]
    assert rows["validation_battles"].tolist() == [2, 2 + 6, 2 + 12]
    assert rows["test_battles"].iloc[-1] == played["test"]
    assert rows["test_battles"].iloc[0] == 3 and rows["test_battles"].is_monotonic_increasing
    # the |T| = 0 policy is the supervised system's fit (lambda = 0 from theta = 0)
    teach = settings.teach("supervised", "map1")
    assert teach == TeachSettings(system="supervised", map="map1", practice_episodes=2,
                                  lambdas=(0.0, 0.5, 1.0), n_eval=2, l2=settings.l2,
                                  fit_max_iter=5)
    session = TeachingSession(teach, None, rng=np.random.default_rng(0), critiques=C)
    expect = fit(0.0, session.trajectories, C, teach.user_model, theta0=np.zeros(27),
                 l2=teach.l2, max_iter=teach.fit_max_iter, ftol=teach.fit_ftol).theta
    value = evaluate(expect, "map1", 3, int(np.random.default_rng(3).integers(2**63)))[0]
    assert rows["value"].iloc[0] == value


def test_table1_work_sums_the_battles_of_every_task(monkeypatch):
    import critique.experiments as experiments

    def frame(scale):
        return pd.DataFrame({"episodes": [0, 10], "lambda": [0.0, 0.5], "fits": [1, 2],
                             "practice_battles": [0, 10 * scale],
                             "validation_battles": [2, 7 * scale], "test_battles": [3, 6],
                             "value": [1.0, 2.0]})

    C = _small_collection()
    history = pd.DataFrame({"fits": [2, 2], "critique_battles": [1, 2],
                            "practice_battles": [10, 20], "validation_battles": [40, 80]})

    def fake_run(tasks, *args, **kw):
        if tasks[0].fn is experiments.collect_task:
            return [{"critiques": C, "history": history} for _ in tasks]
        return [frame(1 + i % 3) for i in range(len(tasks))]

    monkeypatch.setattr(experiments, "run_tasks", fake_run)
    out = experiments.table1(CHEAP, progress=False)
    work = out["work"].set_index("phase")
    assert list(work.columns) == ["tasks", "fits", "critique_battles", "practice_battles",
                                  "validation_battles", "test_battles"]
    assert work.loc["collect"].tolist() == [4, 16, 8, 80, 320, 0]
    # the practice tasks run as rl_long (2 maps x 1 run), rl (2), practice (4 users x 4 cuts)
    scales = [1 + i % 3 for i in range(2 + 2 + 16)]
    assert work.loc["rl_long", "practice_battles"] == 10 * sum(scales[:2])
    assert work.loc["rl", "validation_battles"] == 7 * sum(scales[2:4])
    assert work.loc["practice", "practice_battles"] == 10 * sum(scales[4:])
    assert work.loc["practice", "fits"] == 3 * 16
    assert (work["test_battles"].drop("collect") == 6 * work["tasks"].drop("collect")).all()
    assert {"practice_battles", "validation_battles", "test_battles"} <= set(out["runs"].columns)
    # the users' O(s) on the states each collection critiqued
    sizes = out["oracle_sizes"]
    assert list(sizes["user"]) == list(TABLE1_USERS) and (sizes["states"] == len(C.features)).all()
    assert sizes["good_labelled"].tolist() == [int(C.plus.any(1).sum())] * 4


# ---- Table 2: the clock ----------------------------------------------------------------

def test_the_session_clock_never_passes_its_limit():
    from critique.experiments import SessionClock

    clock = SessionClock(100.0)
    assert clock.fits(100.0) and not clock.fits(100.5)
    clock.spend(60.0)
    with pytest.raises(ValueError, match="clock: 50 s from 60 s would end past"):
        clock.spend(50.0)
    assert clock.used == 60.0
    clock.stop()
    assert clock.used == 100.0 and not clock.fits(1e-9)
    with pytest.raises(ValueError, match="clock: seconds must be >= 0"):
        SessionClock(100.0).spend(-1.0)
    for limit in (0.0, float("inf"), float("nan")):  # an infinite session would never end
        with pytest.raises(ValueError, match="clock: limit must be finite and > 0"):
            SessionClock(limit)
    with pytest.raises(ValueError, match=r"clock: used must be in \[0, limit\]"):
        SessionClock(10.0, used=11.0)


class _Stub:
    """Stands in for the teaching session's stages: ``labels`` labels per critique stage;
    records when each stage happened."""

    def __init__(self, monkeypatch, labels):
        from critique.teach import TeachingSession

        self.calls: list[str] = []
        stub = self

        def critique_stage(session, recording=None):
            stub.calls.append("critique")
            session.critique_battles += 1
            n = labels(len(stub.calls))
            m = max(1, -(-n // 10))  # states of ten actions, n labels among them
            new = CritiqueSet(np.zeros((m, 10, 27)), np.ones((m, 10), bool),
                              np.arange(10 * m).reshape(m, 10) < n, np.zeros((m, 10), bool))
            session.critiques = CritiqueSet.concat([session.critiques, new])
            return new

        def practice_stage(session):
            stub.calls.append("practice")

        def select(session, system=None):
            stub.calls.append("select")
            session.history.append({})
            session.best_theta = session.theta

        monkeypatch.setattr(TeachingSession, "critique_stage", critique_stage)
        monkeypatch.setattr(TeachingSession, "practice_stage", practice_stage)
        monkeypatch.setattr(TeachingSession, "select", select)
        monkeypatch.setattr("critique.tasks.evaluate_policies", lambda *a: np.zeros(1))


@pytest.mark.parametrize(("system", "labels", "expect"), [
    # P01: 45 s to watch, 5 s a label; supervised 1800 s, stages of 45 + 100 + 10 = 155 s:
    # 11 stages end at 1705 s; the 12th critique stage would end at 1850 s: cut off at 1800 s
    ("supervised", 20, dict(stages=11, labels=220, labels_unfitted=20, minutes=30.0,
                            critique_battles=12)),
    # 45 + 50 + 10 = 105 s: 17 stages end at 1785 s; the 18th battle would end at 1830 s
    ("supervised", 10, dict(stages=17, labels=170, labels_unfitted=0, minutes=29.75,
                            critique_battles=17)),
    # combined, captive, 3600 s; stages of 45 + 5 + 300 = 350 s: 10 end at 3500 s; the 11th
    # critique stage ends at 3550 s, its practice stage would end at 3850 s: it does not start
    ("combined", 1, dict(stages=10, labels=10, labels_unfitted=1, minutes=3550 / 60,
                         critique_battles=11)),
    # 45 + 55 + 300 = 400 s: 9 stages end at 3600 s; no battle can be watched after them
    ("combined", 11, dict(stages=9, labels=99, labels_unfitted=0, minutes=60.0,
                          critique_battles=9)),
])
def test_a_session_stops_before_its_limit(monkeypatch, system, labels, expect):
    import critique.experiments as experiments

    stub = _Stub(monkeypatch, lambda _: labels)
    row = experiments.participant_task("P01", system, ExperimentSettings(),
                                       rng=np.random.default_rng(0))
    assert {k: row[k] for k in expect} == pytest.approx(expect)
    assert stub.calls.count("select") == row["stages"]
    assert stub.calls.count("practice") == (row["stages"] if system == "combined" else 0)
    assert stub.calls[-1] == ("critique" if row["labels_unfitted"] else "select")


@pytest.mark.parametrize("captive", [True, False])
def test_no_participant_session_exceeds_its_minutes(monkeypatch, captive):
    import critique.experiments as experiments
    from critique.profiles import PARTICIPANTS

    draws = np.random.default_rng(7)
    _Stub(monkeypatch, lambda _: int(draws.integers(0, 11)))
    settings = dataclasses.replace(ExperimentSettings.quick(), captive=captive)
    for user in PARTICIPANTS:
        for system in ("supervised", "combined"):
            row = experiments.participant_task(user, system, settings,
                                               rng=np.random.default_rng(0))
            limit = settings.supervised_minutes if system == "supervised" or not captive \
                else settings.combined_minutes
            assert row["minutes_limit"] == limit
            assert 0 < row["minutes"] <= limit, (user, system)
            assert row["stages"] >= 1 and row["labels_unfitted"] >= 0


def test_a_real_participant_session_reports_what_it_fitted_and_played():
    import critique.experiments as experiments

    settings = ExperimentSettings(practice_episodes=2, lambdas=(0.0, 1.0), n_eval=2, n_test=3,
                                  fit_max_iter=5, supervised_minutes=4.0, combined_minutes=12.0)
    for system in ("supervised", "combined"):
        row = experiments.participant_task("P03", system, settings, rng=np.random.default_rng(2))
        assert row["minutes"] <= row["minutes_limit"]
        assert row["critique_battles"] in (row["stages"], row["stages"] + 1)
        assert row["validation_battles"] == row["stages"] * 2 * (1 if system == "supervised"
                                                                 else 2)
        assert row["practice_battles"] == row["episodes"] == (
            0 if system == "supervised" else 2 * row["stages"])
        assert row["test_battles"] == 3 and row["stages"] >= 1


def test_protocol_md_quotes_the_codes_constants():
    from critique import experiments
    from critique.battle.state import CYCLE_LIMIT, DECISION_CYCLES, KILL_BONUS
    from critique.runner import SEED_STREAMS
    from critique.teach import LAMBDA_GRID, TeachSettings

    text = (Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text()
    t, e = TeachSettings(), ExperimentSettings()
    quoted = {
        "practice_episodes": t.practice_episodes, "explore_prob": t.explore_prob,
        "explore_divisor": t.explore_divisor, "n_eval": t.n_eval, "fit_max_iter": t.fit_max_iter,
        "fit_ftol": f"{t.fit_ftol:.0e}".replace("e-0", "e-"),
        "l2": f"{t.l2:.0e}".replace("e-0", "e-"), "KILL_BONUS": KILL_BONUS,
        "PRACTICE_SECONDS": experiments.PRACTICE_SECONDS,
        "UPDATE_SECONDS": experiments.UPDATE_SECONDS, "n_test": e.n_test, "runs": e.runs,
        "stages": e.stages, "rl_long_stages": e.rl_long_stages,
        "collect_max_stages": e.collect_max_stages, "supervised_minutes": e.supervised_minutes,
        "combined_minutes": e.combined_minutes, "DECISION_CYCLES": DECISION_CYCLES,
        "CYCLE_LIMIT": CYCLE_LIMIT}
    for name, value in quoted.items():
        assert f"`{name} = {value}`" in text, name
    assert len(LAMBDA_GRID) == 11 and "11 x 20 = 220" in text and t.n_eval == 20
    rows = [line.split(" | ") for line in text.splitlines()
            if line.startswith("| ") and line.split(" | ")[0][2:].isdigit()]
    assert [int(r[0][2:]) for r in rows] == sorted(SEED_STREAMS.values())  # a row per prefix
    assert {r[1].strip("`"): int(r[0][2:]) for r in rows} == SEED_STREAMS  # and its name


def test_a_stage_contradicts_the_critiques_when_its_loss_rises_beyond_rounding():
    from critique.findings import CONTRADICTION_TOLERANCE, contradicting

    h = pd.DataFrame({"critique_loss_before": [np.nan, 0.5, 0.5, 0.5, 0.5],
                      "critique_loss_after": [0.7, 0.6, 0.4, 0.5 + CONTRADICTION_TOLERANCE / 2,
                                              0.5 + 2 * CONTRADICTION_TOLERANCE]})
    assert contradicting(h).tolist() == [True, False, False, True]
    assert list(contradicting(h).index) == [1, 2, 3, 4]  # the stage without critiques is out
