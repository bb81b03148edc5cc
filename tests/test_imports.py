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


def test_the_simulator_imports_numba_and_gymnasium_only_when_it_needs_them():
    assert _loaded_after("import critique.battle", ["numba", "gymnasium"]) == []
    played = ("import numpy as np, critique.battle as cb\n"
              "cb.simulate(np.zeros(27), 'map1', episodes=1, rng=np.random.default_rng(0))")
    assert _loaded_after(played, ["numba", "gymnasium"]) == ["numba"]
    assert _loaded_after("import critique.battle as cb\ncb.BattleEnv",
                         ["gymnasium", "critique.battle.env"]) == ["gymnasium",
                                                                  "critique.battle.env"]


@pytest.mark.parametrize("imports", ["import critique.battle\nimport gymnasium",
                                     "import gymnasium\nimport critique.battle",
                                     "import critique.battle\nimport gymnasium.spaces"])
def test_the_env_id_is_registered_whichever_is_imported_first(imports):
    statement = (f"{imports}\nimport gymnasium as gym\n"
                 "env = gym.make('critique/Battle5v5-v0', map='map2')\n"
                 "assert env.unwrapped.__class__.__name__ == 'BattleEnv'\n"
                 "assert env.reset(seed=0)[0].shape == (10, 6)")
    assert _loaded_after(statement, ["critique.battle.env"]) == ["critique.battle.env"]


def test_the_env_id_is_not_registered_without_importing_the_simulator():
    statement = ("import gymnasium as gym\n"
                 "ok = 'critique/Battle5v5-v0' not in gym.registry\n"
                 "import critique.battle\n"
                 "assert ok and 'critique/Battle5v5-v0' in gym.registry")
    assert _loaded_after(statement, ["gymnasium"]) == ["gymnasium"]
