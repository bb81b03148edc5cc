"""Table 2's modelled clock: what a stage costs the participant, and the session's limit.

A participant's session (``critique.tasks.participant_task``) spends the
profile's ``seconds_per_watch`` per watched battle and ``seconds_per_label`` per
label, ``UPDATE_SECONDS`` per supervised update, and ``PRACTICE_SECONDS`` per
practice stage for a captive user (the paper: "practice session times ranged from 3
to 7 minutes"). ``SessionClock`` refuses anything that would end past the limit;
the rules built on it are in ``docs/protocol.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["PRACTICE_SECONDS", "UPDATE_SECONDS", "SessionClock"]

PRACTICE_SECONDS = 300.0
"""A practice stage, its fits included, as a captive user waits through it."""
UPDATE_SECONDS = 10.0
"""A supervised update (the fit after a critique stage)."""


@dataclass
class SessionClock:
    """Table 2's modelled clock of one session: nothing may end past ``limit`` seconds.

    Attributes:
        limit: the session's length in seconds.
        used: the seconds used so far (never above ``limit``).
    """

    limit: float
    used: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.limit) and self.limit > 0):
            raise ValueError(f"clock: limit must be finite and > 0 seconds; got {self.limit!r}")
        if not 0 <= self.used <= self.limit:
            raise ValueError(f"clock: used must be in [0, limit]; got {self.used!r}")

    def fits(self, seconds: float) -> bool:
        """Whether something lasting ``seconds`` would end by the limit."""
        return self.used + seconds <= self.limit

    def spend(self, seconds: float) -> None:
        """Advance the clock by ``seconds``.

        Raises:
            ValueError: if ``seconds`` < 0, or if that would end past the limit (check
                ``fits`` first).
        """
        if not seconds >= 0:
            raise ValueError(f"clock: seconds must be >= 0; got {seconds!r}")
        if not self.fits(seconds):
            raise ValueError(f"clock: {seconds:g} s from {self.used:g} s would end past the "
                             f"session's {self.limit:g} s")
        self.used += seconds

    def stop(self) -> None:
        """End the session at the limit (a stage was cut off by it)."""
        self.used = self.limit
