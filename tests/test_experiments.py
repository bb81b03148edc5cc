"""Experiments of Tables 1 and 2 (``critique.experiments``) on cheap settings."""

import pytest

from critique.experiments import ExperimentSettings, critique_segments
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


@pytest.mark.parametrize(("field", "value"), [("n_test", 0), ("runs", 2.5), ("stages", -1),
                                              ("supervised_minutes", 0.0), ("l2", -1e-3)])
def test_settings_are_validated(field, value):
    with pytest.raises(ValueError, match=f"ExperimentSettings.{field} must be"):
        ExperimentSettings(**{field: value})
