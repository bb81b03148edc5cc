"""A fast simulation of the paper's domain: 5 friendly vs 5 enemy footmen in Wargus.

See ``docs/battle.md`` for the rules, maps, features, reward and score, and the
measured scores of the reference policies.
"""

from critique.battle.engine import BattleState, StepOutcome, legal_targets, start, step
from critique.battle.features import FEATURE_NAMES, N_FEATURES, features
from critique.battle.maps import MAP1, MAP2, BattleMap, get_map, load_map, random_map
from critique.battle.policies import builtin, focus_fire, log_linear
from critique.battle.simulate import SimulationResult, run, score, simulate, summarize

__all__ = [
    "FEATURE_NAMES", "MAP1", "MAP2", "N_FEATURES", "BattleMap", "BattleState",
    "SimulationResult", "StepOutcome", "builtin", "features", "focus_fire", "get_map",
    "legal_targets", "load_map", "log_linear", "random_map", "run", "score", "simulate",
    "start", "step", "summarize",
]
