"""A fast simulation of the paper's domain: 5 friendly vs 5 enemy footmen in Wargus.

See ``docs/battle.md`` for the rules, maps, features, reward and score, and the
measured scores of the reference policies.

The simulator imports no learning code (``critique.policy``, ``critique.objectives``,
``critique.optimize``, ``critique.kernels``) and draws with matplotlib only when a
frame is rendered: it shares the policy's forward pass through the leaf module
``critique.softmax``.
"""

import gymnasium

from critique.battle.engine import advance, legal_targets, order, start, step
from critique.battle.env import ENV_ID, BattleEnv
from critique.battle.features import FEATURE_NAMES, N_FEATURES, features
from critique.battle.maps import MAP1, MAP2, BattleMap, get_map, load_map, random_map
from critique.battle.policies import builtin, focus_fire, focus_fire_naive, log_linear
from critique.battle.render import draw_frame, rgb_frame
from critique.battle.simulate import (
    SimulationResult,
    evaluate_policies,
    reference_scores,
    run,
    score,
    simulate,
)
from critique.battle.state import BattleState, StepOutcome

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="critique.battle.env:BattleEnv")

__all__ = [
    "ENV_ID", "FEATURE_NAMES", "MAP1", "MAP2", "N_FEATURES", "BattleEnv", "BattleMap",
    "BattleState", "SimulationResult", "StepOutcome", "advance", "builtin", "draw_frame",
    "evaluate_policies", "features", "focus_fire", "focus_fire_naive", "get_map",
    "legal_targets", "load_map", "log_linear", "order", "random_map", "reference_scores",
    "rgb_frame", "run", "score", "simulate", "start", "step",
]
