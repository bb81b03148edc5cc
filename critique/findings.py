"""Table 1 in the paper's layout, and the paper's five findings of Section 6.1 checked on it.

Section 6.1 draws five findings from Table 1; :func:`table1_findings` states each
as a check on a table in the paper's layout (:func:`paper_layout`), so that
notebook 04 (one collection per user) and the robustness study (one table per fresh
collection, ``critique.robustness``) judge them alike. ``critique.experiments``
re-exports both.

Section 6.2 explains the user study by practice stages whose policies "appeared to
ignore the user's previous critiques"; :func:`contradicting` is that rule on a
session's history, shared by notebook 06, ``critique.conjectures`` and the report.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["CONTRADICTION_TOLERANCE", "contradicting", "paper_layout", "table1_findings"]

CONTRADICTION_TOLERANCE = 1e-4
"""A stage contradicts the critiques when its critique loss (mean expected-ALL loss per
critiqued state, nats) rises by more than this. Smaller rises are the fits' own noise:
in the sessions of notebooks 06 and 07 every rise below it (at most 2e-6) came from a
lambda = 0 refit, which minimises this very loss (its L2 term and its stopping rule
move it), and the smallest rise of any other stage was 4e-4. The value was chosen after
seeing those sessions; every tolerance from 1e-5 to 4e-4 counts the same stages there."""


def contradicting(history: pd.DataFrame) -> pd.Series:
    """Per stage of a session history (``TeachingSession.frame``): True where the new
    policy contradicts the critiques more than the one it replaced, its critique loss
    (``critique_loss_after``) above ``critique_loss_before`` by more than
    :data:`CONTRADICTION_TOLERANCE`. Stages without critiques before their selection
    (``critique_loss_before`` nan) are not compared and are left out."""
    h = history.dropna(subset=["critique_loss_before"])
    return h["critique_loss_after"] > h["critique_loss_before"] + CONTRADICTION_TOLERANCE


def paper_layout(cells: pd.DataFrame, value: str) -> pd.DataFrame:
    """Cells ``(map, user, percent, episodes, value)`` as a Table 1 in the paper's layout:
    rows ``(map, user, percent)`` with pure RL first on each map, columns ``|T|``."""
    table = cells.pivot_table(index=["map", "user", "percent"], columns="episodes",
                              values=value, sort=False)
    return table.reindex(sorted(table.index, key=lambda k: (k[0], k[1] != "RL", k[1], k[2])))


def table1_findings(table: pd.DataFrame, share: float = 0.75) -> pd.DataFrame:
    """The paper's five findings of Section 6.1, checked on a Table 1 (``table1()["table"]``).

    A finding stated "in almost all cases" holds when at least ``share`` of its
    comparisons go the paper's way; each row says how many did.

    Returns:
        One row per finding: ``finding``, ``holds`` (bool) and ``evidence`` (text).
    """
    cols = list(table.columns)
    users = table[table.index.get_level_values("user") != "RL"]
    rl = table[table.index.get_level_values("user") == "RL"]
    rows = []
    best_rl = rl.max(axis=1)
    rows.append(("pure RL finds no winning policy within 100 episodes on either map",
                 bool((best_rl <= 0).all()),
                 "; ".join(f"{m}: best {v:.1f}" for (m, _, _), v in best_rl.items())))
    up = total = 0
    for _, g in users.groupby(level=["map", "user"], sort=False):
        g = g.sort_index(level="percent")
        diffs = np.diff(g.to_numpy(), axis=0)
        up, total = up + int((diffs > 0).sum()), total + diffs.size
    rows.append(("at a fixed |T|, more critique data does better", up >= share * total,
                 f"{up} of {total} steps from one share of the data to the next improve"))
    better = users[cols[-1]] > users[cols[0]]
    rows.append(("for fixed critique data, practice improves the value",
                 bool(better.mean() >= share),
                 f"{int(better.sum())} of {len(better)} rows end above where they start"))
    full = users.xs(100, level="percent")[cols[0]]
    rows.append(("with 100% of the critiques, pure supervised (|T| = 0) wins for most users",
                 bool((full > 0).sum() > len(full) / 2),
                 "; ".join(f"{u}: {v:.1f}" for (_, u), v in full.items())))
    upto75 = users[users.index.get_level_values("percent") <= 75].max(axis=1)
    per_user = upto75.groupby(level="user").max()
    rows.append(("every user reaches a winning policy with at most 75% of its critiques",
                 bool((per_user > 0).all()),
                 "; ".join(f"{u}: best {v:.1f}" for u, v in per_user.items())))
    return pd.DataFrame(rows, columns=["finding", "holds", "evidence"])
