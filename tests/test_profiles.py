"""The simulated users of Tables 1 and 2 (``critique.profiles``): the documented table is the
profiles, and each Table 1 user gives the paper's label total."""

import re

import numpy as np
import pytest

from critique import profiles
from critique.experiments import ExperimentSettings, collect_task
from critique.profiles import PARTICIPANTS, TABLE1_USERS, get_profile

CHEAP = ExperimentSettings(runs=1, stages=1, practice_episodes=2, lambdas=(0.0, 1.0), n_eval=2,
                           n_test=2, fit_max_iter=5)


def _doc_rows():
    """The rows of the profile tables in the module docstring, by name."""
    rows = {}
    for line in profiles.__doc__.splitlines():
        m = re.match(r"^(User \d|P\d\d)\s+(map\d)\s+(.*)$", line)
        if m:
            rows[m.group(1)] = (m.group(2), [float(x) for x in m.group(3).split()])
    return rows


def test_documented_table_is_the_profiles():
    rows = _doc_rows()
    assert set(rows) == set(TABLE1_USERS) | set(PARTICIPANTS)
    for name, (map, numbers) in rows.items():
        p = get_profile(name)
        u = p.user
        knobs = [u.look_rate, u.mistake_bias, u.p_bad, u.p_good, u.p_single, u.eps_plus_true,
                 u.eps_minus_true, p.seconds_per_label, p.seconds_per_watch]
        if name in TABLE1_USERS:
            knobs = [u.budget, *knobs]
        assert map == p.map and numbers == knobs, name
    assert [TABLE1_USERS[f"User {i}"].user.budget for i in range(1, 5)] == [36, 91, 115, 33]
    sup = [p.map for p in PARTICIPANTS.values()]
    assert sup.count("map1") == 6 and sup.count("map2") == 4


@pytest.mark.parametrize("user", list(TABLE1_USERS))
def test_profiles_give_their_label_totals(user):
    out = collect_task(user, CHEAP, rng=np.random.default_rng(1))
    assert out["critiques"].n_labels == TABLE1_USERS[user].user.budget


def test_unknown_profile():
    with pytest.raises(ValueError, match="unknown user 'User 9'; known users: User 1"):
        get_profile("User 9")


def test_collect_task_needs_a_table1_user():
    with pytest.raises(ValueError, match="user 'P01': has no label budget"):
        collect_task("P01", CHEAP, rng=np.random.default_rng(0))
