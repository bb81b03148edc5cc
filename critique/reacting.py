"""Users who react to what they see: frustration after stages that ignore their critiques.

Section 6.2 of the paper explains why its users did better with the supervised
system: "for some users, the policies returned after certain practice sessions were
quite poor and even appeared to ignore the user's previous critiques. The users
found this quite frustrating, and it likely impacted the quality of their
critiques." A ``SimulatedUser`` gives advice of the same quality whatever happens;
a ``ReactingUser`` wraps one and lets its advice depend on the session.

The model. A ``ReactingUser`` around a ``SimulatedUser`` ``u`` keeps a frustration
level ``f`` in [0, 1], 0 when the session starts, and remembers the last battle it
watched. It sees only what a critic is given, each stage's recorded battle, and at
every critique stage it:

1. judges every decision of the battle with ``u``'s oracle (``O(s)`` on all decisions,
   not only the ones it will look at: it watches the whole battle) and computes the
   battle's *wrong share* ``w``, the share of decisions whose action lies outside
   ``O(s)``;
2. from the second stage on, decides whether the new policy *contradicts* its earlier
   critiques. It does when either

   a. ``w`` rises by more than ``threshold`` over the previous watched battle's (the
      policy got visibly worse), or
   b. the battle repeats more than ``repeat_share`` of the bad labels the user gave in
      the previous stage. A bad label on target ``k`` of friendly unit ``i`` at decision
      step ``t`` is *repeated* when the new battle has a decision of the same unit ``i``,
      at a step within ``repeat_window`` steps of ``t``, whose action is ``k`` while ``k``
      is outside ``O(s)`` there: the same mistake at the same moment of the battle.
      Only the bad labels whose unit decides within that window in the new battle
      count; when none does there is no evidence, and no contradiction by (b).

   After a contradicting stage ``f := min(1, f + strength)``; after a respecting one
   ``f := max(0, f - recovery)``;
3. labels the battle as ``u`` would (``SimulatedUser.label``, the labelling model of
   ``critique.critics``) with its parameters changed by the frustration ``f`` just
   updated:

   * ``look_rate x (1 - look_drop f)``: it looks at fewer decisions;
   * ``p_good x (1 - good_drop f)``: it gives fewer good labels (``p_bad`` is kept: a
     frustrated user still complains about the mistakes it looks at);
   * ``eps_plus_true + error_rise f`` and ``eps_minus_true + error_rise f``, each capped
     at ``max(error_cap, eps)`` (never below ``u``'s own): it errs more.

   At ``f = 0`` these are ``u``'s own parameters and the labels are ``u``'s, drawn with
   the same random numbers: with ``strength = 0`` a ``ReactingUser`` gives exactly
   ``u``'s labels, stage by stage.

The parameters and their defaults, fixed from the paper's description and
reasonableness alone, before any Table 2 run was made with them:

==============  =======  =====================================================================
parameter       default  why
==============  =======  =====================================================================
strength        0.25     a contradicting stage costs 1/8 of the looks; four in a row and the
                         user is fully frustrated (a captive combined session of Table 2
                         has about 9 stages)
recovery        0.1      trust comes back slower than it goes: 2.5 respecting stages undo
                         one contradicting stage
threshold       0.1      a rise of 10 points in the share of wrong decisions is plainly
                         visible; for a fixed policy the battle-to-battle change has a
                         standard deviation of 0.02-0.08 (20 battles each of the uniform
                         policy and of the expert at 1/3 and 1/10 of its temperature, on
                         both maps), so a policy that did not change trips it in 0-11% of
                         the stages
repeat_window   2        decision steps (20 game cycles, 2/3 s each): "the same moment"
repeat_share    0.5      the policy repeats most of the mistakes just marked
look_drop       0.5      a fully frustrated user looks at half as many decisions
good_drop       0.5      ... and gives good labels half as often
error_rise      0.1      ... and errs 10 points more (our users' own rates are 0.02-0.2)
error_cap       0.5      no error rate above 1/2 (a label no better than a coin)
==============  =======  =====================================================================

Every parameter is a number in [0, 1] except ``repeat_window``, an integer >= 0; a
value out of its range is a ``ValueError`` naming the parameter and its range (a value
that is not a number, a ``TypeError``).
``ReactingUser.log`` holds one row per critique stage (``frame()``): the wrong share,
the contradiction evidence, the frustration and the parameters used, the expected
number of decisions looked at, and the labels given and how many of them are errors.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from critique.battle import SimulationResult
from critique.critics import SimulatedUser, decision_states, recorded_battle
from critique.data import CritiqueSet

__all__ = ["DEFAULTS", "ReactingUser", "reacting"]

DEFAULTS: dict[str, float | int] = {
    "strength": 0.25, "recovery": 0.1, "threshold": 0.1, "repeat_window": 2,
    "repeat_share": 0.5, "look_drop": 0.5, "good_drop": 0.5, "error_rise": 0.1,
    "error_cap": 0.5}
"""The default reaction parameters (module docstring), fixed before any Table 2 run."""


@dataclass
class ReactingUser:
    """A ``SimulatedUser`` whose looks, good labels and errors follow its frustration.

    The model and every parameter are in the module docstring. The critic is stateful
    (its frustration and memory of the last battle): use one per session.

    Attributes:
        user: the wrapped user (its oracle, labelling model and budget).
        strength: frustration added by a contradicting stage.
        recovery: frustration removed by a respecting stage.
        threshold: rise of the wrong share that contradicts.
        repeat_window: decision steps within which a mistake counts as repeated.
        repeat_share: share of the last stage's bad labels repeated that contradicts.
        look_drop: at ``f = 1`` the looks are ``1 - look_drop`` of the user's.
        good_drop: at ``f = 1`` ``p_good`` is ``1 - good_drop`` of the user's.
        error_rise: at ``f = 1`` the error rates are this much higher.
        error_cap: the frustrated error rates stay at most ``max(error_cap, eps)``.
        frustration: the current level ``f`` (0 at the start).
        log: one dict per critique stage (see ``frame``).
    """

    user: SimulatedUser
    strength: float = DEFAULTS["strength"]
    recovery: float = DEFAULTS["recovery"]
    threshold: float = DEFAULTS["threshold"]
    repeat_window: int = int(DEFAULTS["repeat_window"])
    repeat_share: float = DEFAULTS["repeat_share"]
    look_drop: float = DEFAULTS["look_drop"]
    good_drop: float = DEFAULTS["good_drop"]
    error_rise: float = DEFAULTS["error_rise"]
    error_cap: float = DEFAULTS["error_cap"]
    frustration: float = field(default=0.0, init=False)
    log: list[dict[str, Any]] = field(default_factory=list, init=False)
    _last: dict[str, Any] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.user, SimulatedUser):
            raise TypeError(f"ReactingUser.user must be a SimulatedUser; got "
                            f"{type(self.user).__name__}")
        for name in DEFAULTS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise TypeError(f"ReactingUser.{name} must be a number; got {value!r}")
            if name == "repeat_window":
                if not isinstance(value, numbers.Integral) or value < 0:
                    raise ValueError(f"ReactingUser.repeat_window must be an integer >= 0; "
                                     f"got {value!r}")
            elif not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"ReactingUser.{name} must be in [0, 1]; got {value!r}")

    def labeller(self, frustration: float | None = None) -> SimulatedUser:
        """The ``SimulatedUser`` that labels at ``frustration`` (default: the current level):
        the wrapped user itself at 0, else its parameters changed as in step 3."""
        f = self.frustration if frustration is None else float(frustration)
        if f == 0.0:
            return self.user
        u = self.user
        return dataclasses.replace(
            u, look_rate=u.look_rate * (1 - self.look_drop * f),
            p_good=u.p_good * (1 - self.good_drop * f),
            eps_plus_true=min(max(self.error_cap, u.eps_plus_true),
                              u.eps_plus_true + self.error_rise * f),
            eps_minus_true=min(max(self.error_cap, u.eps_minus_true),
                               u.eps_minus_true + self.error_rise * f))

    def critique(self, recording: SimulationResult, *, rng: np.random.Generator,
                 labels_so_far: int = 0) -> CritiqueSet:
        """Critique one recorded battle: judge it, update the frustration, then label it.

        Args:
            recording: ``simulate(..., episodes=1, record=True)``.
            rng: the random generator (drawn from exactly as the wrapped user draws).
            labels_so_far: labels the session already holds (counted against the budget).

        Returns:
            A ``CritiqueSet`` of the labelled decisions, in scroll order.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError("ReactingUser.critique needs an explicit rng=np.random.Generator")
        recorded_battle(recording)
        states, units, rows = decision_states(recording)
        T, step = recording.trajectories, recording.decision_step
        assert T is not None and step is not None, "decision_states checked them"
        mask, actions, steps = T.mask[rows], T.actions[rows], step[rows]
        good = self.user.oracle.good_actions(states, units, rng) & mask
        n = len(actions)
        wrong = ~good[np.arange(n), actions]
        seen = {"share": float(wrong.mean()) if n else 0.0, "steps": steps, "units": units,
                "actions": actions, "wrong": wrong}
        row = self._react(seen)
        labeller = self.labeller()
        # label decision indices instead of features (the labels do not depend on them),
        # so that the labelled decisions, and so the steps of the bad labels, are known
        index = np.broadcast_to(np.arange(n, dtype=np.float64)[:, None, None],
                                (n, mask.shape[1], 1))
        tagged = labeller.label(index, mask, actions, good, rng=rng, labels_so_far=labels_so_far)
        kept = tagged.features[:, 0, 0].astype(np.int64)
        new = CritiqueSet(T.features[rows][kept], mask[kept], tagged.plus, tagged.minus)
        bad_i, bad_k = np.nonzero(new.minus)
        seen["bad"] = [(int(steps[kept[i]]), int(units[kept[i]]), int(k))
                       for i, k in zip(bad_i, bad_k, strict=True)]
        self._last = seen
        ok = good[kept]
        row.update(
            decisions=n, look_rate=labeller.look_rate, p_good=labeller.p_good,
            eps_plus=labeller.eps_plus_true, eps_minus=labeller.eps_minus_true,
            expected_looks=float(np.minimum(1.0, labeller.look_rate * np.where(
                wrong, labeller.mistake_bias, 1.0)).sum()),  # step 1 of the labelling model
            states=len(new), labels=new.n_labels, good_labels=int(new.plus.sum()),
            bad_labels=int(new.minus.sum()),
            errors=int((new.plus & ~ok).sum() + (new.minus & ok).sum()))
        self.log.append(row)
        return new

    def _react(self, seen: dict[str, Any]) -> dict[str, Any]:
        """Step 2: compare the battle ``seen`` with the last one, update the frustration,
        and start this stage's log row."""
        row: dict[str, Any] = {"stage": len(self.log) + 1, "wrong_share": seen["share"],
                               "share_rise": np.nan, "remembered": 0, "repeated": 0,
                               "contradicted": False}
        last = self._last
        if last is not None:
            rise = seen["share"] - last["share"]
            remembered = repeated = 0
            for t, unit, k in last["bad"]:
                near = (seen["units"] == unit) & (np.abs(seen["steps"] - t) <= self.repeat_window)
                if near.any():
                    remembered += 1
                    repeated += bool((near & (seen["actions"] == k) & seen["wrong"]).any())
            contradicted = bool(rise > self.threshold or (
                remembered > 0 and repeated / remembered > self.repeat_share))
            self.frustration = (min(1.0, self.frustration + self.strength) if contradicted
                                else max(0.0, self.frustration - self.recovery))
            row.update(share_rise=rise, remembered=remembered, repeated=repeated,
                       contradicted=contradicted)
        row["frustration"] = self.frustration
        return row

    def frame(self) -> pd.DataFrame:
        """The log as a DataFrame, one row per critique stage: ``stage``, ``wrong_share``,
        ``share_rise`` (nan at the first stage), ``remembered`` / ``repeated`` (the last
        stage's bad labels with a decision of their unit in the window / repeated),
        ``contradicted``, ``frustration`` (after the update, used to label),
        the labelling parameters used (``look_rate``, ``p_good``, ``eps_plus``,
        ``eps_minus``), ``decisions``, ``expected_looks`` (the sum of the look
        probabilities), ``states`` (labelled), ``labels``, ``good_labels``,
        ``bad_labels`` and ``errors`` (good labels outside ``O(s)`` plus bad ones inside)."""
        return pd.DataFrame(self.log)


def reacting(user: SimulatedUser, strength: float = DEFAULTS["strength"], **parameters: Any
             ) -> ReactingUser:
    """The reacting version of ``user``: ``reacting(get_profile("P03").user, strength=0.5)``.

    Args:
        user: the user to wrap.
        strength: frustration added by a contradicting stage (0: ``user`` itself).
        **parameters: any other parameter of ``ReactingUser`` (defaults: ``DEFAULTS``).

    Raises:
        ValueError: naming the parameter and its range if one is out of range, or an
            unknown parameter.
    """
    unknown = set(parameters) - (set(DEFAULTS) - {"strength"})
    if unknown:
        raise ValueError(f"reacting: unknown parameter(s) {sorted(unknown)}; the parameters "
                         f"are {sorted(DEFAULTS)}")
    return ReactingUser(user, strength=strength, **parameters)
