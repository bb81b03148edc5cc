"""A fast simulation of the paper's domain: 5 friendly vs 5 enemy footmen in Wargus.

See ``docs/battle.md`` for the rules, maps, features, reward and score, and the
measured scores of the reference policies.

The simulator imports no learning code (``critique.policy``, ``critique.objectives``,
``critique.optimize``, ``critique.kernels``) and draws with matplotlib only when a
frame is rendered: it shares the policy's forward pass through the leaf module
``critique.softmax``. Importing it is cheap: numba is imported, and the compiled
loops loaded from numba's cache, by the first battle played (``critique.jit``,
``critique.battle.engine``); Gymnasium by the first use of ``BattleEnv``.

Gymnasium's id ``ENV_ID`` (``critique/Battle5v5-v0``) is registered by this import
if Gymnasium is already imported, and otherwise as soon as it is, so that
``gymnasium.make(ENV_ID)`` works in either order of the two imports.
"""

import importlib.machinery
import sys
from types import ModuleType
from typing import TYPE_CHECKING, Any

ENV_ID = "critique/Battle5v5-v0"

from critique.battle.engine import advance, legal_targets, order, start, step  # noqa: E402
from critique.battle.features import FEATURE_NAMES, N_FEATURES, features  # noqa: E402
from critique.battle.maps import (  # noqa: E402
    MAP1,
    MAP2,
    BattleMap,
    get_map,
    load_map,
    random_map,
)
from critique.battle.policies import (  # noqa: E402
    builtin,
    focus_fire,
    focus_fire_naive,
    log_linear,
)
from critique.battle.render import draw_frame, rgb_frame  # noqa: E402
from critique.battle.simulate import (  # noqa: E402
    SimulationResult,
    evaluate_policies,
    reference_scores,
    run,
    score,
    simulate,
)
from critique.battle.state import BattleState, StepOutcome  # noqa: E402

if TYPE_CHECKING:
    from critique.battle.env import BattleEnv

__all__ = [
    "ENV_ID", "FEATURE_NAMES", "MAP1", "MAP2", "N_FEATURES", "BattleEnv", "BattleMap",
    "BattleState", "SimulationResult", "StepOutcome", "advance", "builtin", "draw_frame",
    "evaluate_policies", "features", "focus_fire", "focus_fire_naive", "get_map",
    "legal_targets", "load_map", "log_linear", "order", "random_map", "reference_scores",
    "register_env", "rgb_frame", "run", "score", "simulate", "start", "step",
]


def __getattr__(name: str) -> Any:
    if name == "BattleEnv":  # imports Gymnasium
        from critique.battle.env import BattleEnv

        return BattleEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def register_env() -> None:
    """Register ``ENV_ID`` with Gymnasium (imports it), unless it is registered already."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="critique.battle.env:BattleEnv")


class _RegisterAfterImport:  # a meta path finder (importlib.abc is slow to import)
    """Finds nothing itself: it makes the next ``import gymnasium`` end with
    :func:`register_env`, then takes itself off ``sys.meta_path``."""

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        loader = None if spec is None else spec.loader
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        exec_module = loader.exec_module

        def exec_then_register(module: ModuleType) -> None:
            exec_module(module)
            register_env()

        loader.exec_module = exec_then_register  # type: ignore[method-assign]
        return spec


if "gymnasium" in sys.modules:
    register_env()
elif not any(isinstance(f, _RegisterAfterImport) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterImport())
