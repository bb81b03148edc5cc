"""critique: reinforcement learning via practice and critique advice.

A reference implementation of Judah, Roy, Fern and Dietterich, "Reinforcement
Learning via Practice and Critique Advice" (AAAI 2010). The public API:

* ``critique.policy`` and ``LogLinearPolicy``: the log-linear policy.
* ``UserModel``: the user model ``(eps+, eps-, delta)`` of Section 4.
* ``CritiqueSet``, ``TrajectorySet``: the data sets ``C`` and ``T``.
* ``critique.objectives``: ``expected_all_loss``, ``naive_loss``,
  ``trajectory_utility``, ``combined_objective``; their passes over the features are
  compiled loops in ``critique.kernels`` (numba). ``critique.importance``: the
  estimators of ``U`` (``TeachSettings(utility=...)``).
* ``critique.optimize``: ``fit`` (L-BFGS-B), ``fit_critiques`` (one critique loss) and
  ``fit_ccp`` (the convex-concave check).
* ``critique.battle``: the 5-vs-5 battle simulator, its features and Gymnasium env.
* ``critique.oracles``: the users' ``O(s)``; ``critique.critics`` and
  ``critique.profiles``: simulated end-users;
  ``critique.reacting``: users who react to the policy.
* ``critique.teach``: Algorithm 1, one stage at a time (``TeachingSession``);
  ``critique.widget``: a person critiques in JupyterLab.
* ``critique.experiments``, ``critique.runner``: Tables 1 and 2 on any executor;
  ``critique.robustness`` (over fresh draws) and ``critique.conjectures`` (the paper's
  own explanations as experiments).
* ``critique.studies``, ``critique.stats``, ``critique.tables``, ``critique.plots``,
  ``critique.paper``: what the notebooks use.

The classes and functions of ``__all__`` are imported on first use (``critique.fit``
loads ``critique.optimize``), so ``import critique`` is cheap; a submodule is imported
as usual (``import critique.battle``). It sets the
environment variables that pin OpenBLAS's and numpy's kernels, unless they are set
(``critique.arithmetic``), so that x86-64 CPUs with and without AVX-512 compute alike.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from critique.arithmetic import pin as _pin

_pin()

if TYPE_CHECKING:
    from critique.data import CritiqueSet, TrajectorySet
    from critique.optimize import FitResult, fit, fit_ccp
    from critique.policy import LogLinearPolicy
    from critique.usermodel import PAPER_USER_MODEL, UserModel

__version__ = "0.1.0"

__all__ = [
    "PAPER_USER_MODEL",
    "CritiqueSet",
    "FitResult",
    "LogLinearPolicy",
    "TrajectorySet",
    "UserModel",
    "__version__",
    "fit",
    "fit_ccp",
]

# The public names, imported on first use (PEP 562), so that ``import critique`` or a
# submodule such as ``critique.battle`` does not load the optimizers (scipy, cvxpy).
_LAZY = {"CritiqueSet": "critique.data", "TrajectorySet": "critique.data",
         "FitResult": "critique.optimize", "fit": "critique.optimize",
         "fit_ccp": "critique.optimize", "LogLinearPolicy": "critique.policy",
         "PAPER_USER_MODEL": "critique.usermodel", "UserModel": "critique.usermodel"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'critique' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
