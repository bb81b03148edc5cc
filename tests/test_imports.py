"""The module seams: the simulator imports no learning code, ``import critique`` is lazy."""

import subprocess
import sys

import pytest

LEARNING = ("critique.policy", "critique.objectives", "critique.optimize", "critique.kernels",
            "scipy.optimize", "cvxpy", "matplotlib")


def _loaded_after(statement: str, names) -> list[str]:
    """The modules of ``names`` loaded by a fresh interpreter after ``statement``."""
    code = (f"import sys\n{statement}\n"
            f"print(' '.join(m for m in {list(names)!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_the_simulator_imports_no_learning_code_and_no_matplotlib():
    assert _loaded_after("import critique.battle", LEARNING) == []


def test_import_critique_loads_no_optimizer():
    assert _loaded_after("import critique", LEARNING) == []


def test_rendering_loads_matplotlib_when_it_draws():
    statement = ("import numpy as np, critique.battle as cb\n"
                 "cb.rgb_frame(cb.start(cb.MAP1, [np.random.default_rng(0)]), size=64)")
    assert _loaded_after(statement, ["matplotlib"]) == ["matplotlib"]


def test_the_documented_names_are_still_there():
    import critique

    for name in critique.__all__:
        assert getattr(critique, name) is not None
    assert critique.fit.__module__ == "critique.optimize"
    assert critique.LogLinearPolicy.__module__ == "critique.policy"
    assert set(critique.__all__) <= set(dir(critique))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        critique.nope  # noqa: B018
