"""Named simulated end-users: the four users of Table 1 and the ten participants of Table 2.

The paper's recorded critique data is not available, so each user is a
``SimulatedUser`` with the ``ExpertOracle`` (the searched log-linear expert of
``critique.expert``, one for both maps, at ``EXPERT_TOLERANCE``: it needs no map,
so a participant teaching on ``map`` and on ``other_map`` keeps one oracle); the
knobs are chosen to match what the paper reports about them (how many labels, who
did well), not tuned to its numbers. Columns: ``look`` = ``look_rate``, ``bias`` =
``mistake_bias``, ``bad`` = ``p_bad``, ``good`` = ``p_good``, ``single`` =
``p_single``, ``eps+`` / ``eps-`` = ``eps_plus_true`` / ``eps_minus_true``;
``s/label`` and ``s/watch`` the
modelled seconds to give one label and to watch one battle (Table 2's clock).

Table 1 (Section 6.1): ``budget`` is the user's total number of labels in the paper.

========= ===== ====== ===== ==== ===== ==== ====== ==== ==== ======= =======
user      map   budget look  bias bad   good single eps+ eps- s/label s/watch
========= ===== ====== ===== ==== ===== ==== ====== ==== ==== ======= =======
User 1    map2  36     0.025 3    0.7   0.4  0.8    0.10 0.10 8       60
User 2    map2  91     0.030 4    0.9   0.6  0.6    0.03 0.03 6       60
User 3    map1  115    0.040 2    0.8   0.6  0.5    0.15 0.15 5       45
User 4    map1  33     0.015 5    0.9   0.5  0.9    0.02 0.02 10      60
========= ===== ====== ===== ==== ===== ==== ====== ==== ==== ======= =======

Table 2 (Section 6.2): ten participants; ``map`` is where the participant
teaches the supervised system; the combined system is taught on the other map
(6 + 4 supervised on Map 1 and Map 2, 4 + 6 combined, as in the paper). No
budget: the study's clock ends the session.

========= ===== ===== ==== ===== ==== ====== ==== ==== ======= =======
user      map   look  bias bad   good single eps+ eps- s/label s/watch
========= ===== ===== ==== ===== ==== ====== ==== ==== ======= =======
P01       map1  0.040 4    0.9   0.6  0.6    0.03 0.03 5       45
P02       map1  0.024 3    0.8   0.5  0.7    0.08 0.05 7       60
P03       map1  0.050 2    0.7   0.6  0.5    0.15 0.10 4       40
P04       map1  0.020 5    0.9   0.4  0.9    0.02 0.02 10      75
P05       map1  0.030 3    0.6   0.3  0.8    0.20 0.15 6       50
P06       map1  0.016 4    0.9   0.5  0.9    0.05 0.05 12      90
P07       map2  0.040 3    0.8   0.6  0.6    0.05 0.05 5       45
P08       map2  0.024 2    0.7   0.5  0.7    0.10 0.10 8       60
P09       map2  0.044 4    0.9   0.7  0.5    0.02 0.03 6       50
P10       map2  0.018 3    0.8   0.4  0.8    0.12 0.08 9       80
========= ===== ===== ==== ===== ==== ====== ==== ==== ======= =======
"""

from __future__ import annotations

from dataclasses import dataclass

from critique.critics import SimulatedUser
from critique.oracles import ExpertOracle

__all__ = ["PARTICIPANTS", "TABLE1_USERS", "Profile", "get_profile"]


@dataclass(frozen=True)
class Profile:
    """A named simulated user.

    Attributes:
        name: e.g. ``"User 3"`` or ``"P07"``.
        map: the map of Table 1, or the supervised system's map in Table 2.
        user: the ``SimulatedUser`` (its ``budget`` is the Table 1 label total).
        seconds_per_label: modelled time to give one label.
        seconds_per_watch: modelled time to watch (and scroll through) one battle.
    """

    name: str
    map: str
    user: SimulatedUser
    seconds_per_label: float
    seconds_per_watch: float

    @property
    def other_map(self) -> str:
        """The map of the participant's combined-system session (Table 2)."""
        return "map2" if self.map == "map1" else "map1"


def _profile(name, map, look, bias, bad, good, single, ep, em, s_label, s_watch, budget=None):
    user = SimulatedUser(ExpertOracle(), look_rate=look, mistake_bias=bias, p_bad=bad,
                         p_good=good, p_single=single, eps_plus_true=ep, eps_minus_true=em,
                         budget=budget)
    return Profile(name, map, user, float(s_label), float(s_watch))


TABLE1_USERS: dict[str, Profile] = {p.name: p for p in (
    _profile("User 1", "map2", 0.025, 3, 0.7, 0.4, 0.8, 0.10, 0.10, 8, 60, budget=36),
    _profile("User 2", "map2", 0.030, 4, 0.9, 0.6, 0.6, 0.03, 0.03, 6, 60, budget=91),
    _profile("User 3", "map1", 0.040, 2, 0.8, 0.6, 0.5, 0.15, 0.15, 5, 45, budget=115),
    _profile("User 4", "map1", 0.015, 5, 0.9, 0.5, 0.9, 0.02, 0.02, 10, 60, budget=33),
)}

PARTICIPANTS: dict[str, Profile] = {p.name: p for p in (
    _profile("P01", "map1", 0.040, 4, 0.9, 0.6, 0.6, 0.03, 0.03, 5, 45),
    _profile("P02", "map1", 0.024, 3, 0.8, 0.5, 0.7, 0.08, 0.05, 7, 60),
    _profile("P03", "map1", 0.050, 2, 0.7, 0.6, 0.5, 0.15, 0.10, 4, 40),
    _profile("P04", "map1", 0.020, 5, 0.9, 0.4, 0.9, 0.02, 0.02, 10, 75),
    _profile("P05", "map1", 0.030, 3, 0.6, 0.3, 0.8, 0.20, 0.15, 6, 50),
    _profile("P06", "map1", 0.016, 4, 0.9, 0.5, 0.9, 0.05, 0.05, 12, 90),
    _profile("P07", "map2", 0.040, 3, 0.8, 0.6, 0.6, 0.05, 0.05, 5, 45),
    _profile("P08", "map2", 0.024, 2, 0.7, 0.5, 0.7, 0.10, 0.10, 8, 60),
    _profile("P09", "map2", 0.044, 4, 0.9, 0.7, 0.5, 0.02, 0.03, 6, 50),
    _profile("P10", "map2", 0.018, 3, 0.8, 0.4, 0.8, 0.12, 0.08, 9, 80),
)}


def get_profile(name: str) -> Profile:
    """A profile by name (``"User 1"`` ... ``"User 4"``, ``"P01"`` ... ``"P10"``).

    Raises:
        ValueError: naming the known profiles if ``name`` is not one of them.
    """
    for table in (TABLE1_USERS, PARTICIPANTS):
        if name in table:
            return table[name]
    known = ", ".join([*TABLE1_USERS, *PARTICIPANTS])
    raise ValueError(f"unknown user {name!r}; known users: {known}")
