"""The import closure of a module (critique.sources) and the task cache key built on it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from critique import sources
from critique.runner import Task, _code_digest, _key_modules, _modules_of
from critique.sources import PACKAGE_ROOT, import_closure, module_file


def _write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))


def test_closure_follows_every_kind_of_import(tmp_path):
    root = tmp_path / "critique"
    _write(root, {
        "__init__.py": "",
        "a.py": """
            \"\"\"Names critique.unrelated in prose, which is not an import.\"\"\"
            from typing import TYPE_CHECKING
            if TYPE_CHECKING:
                from critique.h import Hint
            def f():
                from critique.sub import b  # lazy, inside a function
                return b
            """,
        "sub/__init__.py": "from .g import z  # relative, inside a package's __init__\n",
        "sub/g.py": "z = 0\n",
        "sub/b.py": """
            from .c import x  # relative
            from .. import e as _  # relative, two levels up
            TABLE = {"y": "critique.sub.d", "entry": "critique.f:Thing"}
            """,
        "sub/c.py": "x = 1\n",
        "sub/d.py": "",
        "e.py": "",
        "f.py": "",
        "h.py": "",
        "unrelated.py": "import critique.a\n",  # imports a, but a does not import it
    })
    got = {p.relative_to(root).as_posix() for p in import_closure.__wrapped__("critique.a", root)}
    assert got == {"__init__.py", "a.py", "h.py", "sub/__init__.py", "sub/b.py", "sub/c.py",
                   "sub/d.py", "sub/g.py", "e.py", "f.py"}
    assert module_file("critique.sub", root) == root / "sub" / "__init__.py"
    assert module_file("critique.nothing", root) is None
    assert module_file("numpy", root) is None
    with pytest.raises(ValueError, match=r"'critique\.nothing' is not a module"):
        import_closure.__wrapped__("critique.nothing", root)


def test_the_tasks_import_no_code_that_summarises_results():
    names = {p.relative_to(PACKAGE_ROOT).as_posix() for p in import_closure("critique.tasks")}
    for needed in ("tasks.py", "teach.py", "objectives.py", "kernels.py", "reacting.py",
                   "battle/engine.py", "battle/_kernels.py", "battle/features.py"):
        assert needed in names
    for summary in ("stats.py", "experiments.py", "studies.py", "robustness.py",
                    "conjectures.py", "options.py", "findings.py", "report.py", "plots.py",
                    "tables.py", "paper.py", "widget.py", "runner.py"):
        assert summary not in names


def _digest(modules, root):
    sources.import_closure.cache_clear()
    return _code_digest.__wrapped__(modules, root)


def test_the_cache_key_covers_the_code_a_task_can_run_and_the_data(tmp_path):
    root = tmp_path / "critique"
    shutil.copytree(PACKAGE_ROOT, root, ignore=shutil.ignore_patterns("__pycache__"))
    tasks = _key_modules({"critique.tasks"})
    before, everything = _digest(tasks, root), _digest(("__main__",), root)
    with open(root / "stats.py", "a") as f:  # outside the closure: the sessions stay cached
        f.write("\n# an edit of how results are summarised\n")
    assert _digest(tasks, root) == before
    assert _digest(("__main__",), root) != everything  # a function from outside: every file
    for edited in ("teach.py", "battle/engine.py", "runner.py", "cache.py"):  # recomputed
        with open(root / edited, "a") as f:
            f.write("\n# an edit\n")
        assert _digest(tasks, root) != before
        before = _digest(tasks, root)
    expert = root / "expert_theta.json"  # data: always covered
    expert.write_text(json.dumps({**json.loads(expert.read_text()), "note": 1}))
    assert _digest(tasks, root) != before


def test_the_key_covers_the_modules_of_the_arguments_classes():
    import numpy as np

    from critique.profiles import TABLE1_USERS
    from critique.tasks import ExperimentSettings, collect_task

    user = TABLE1_USERS["User 4"].user
    found = _modules_of((1, "map1", np.zeros(3), ExperimentSettings()))
    assert found == {"builtins", "numpy", "critique.tasks"}
    assert _key_modules(found) == ("critique.runner", "critique.tasks")
    found = _modules_of(([user], {"settings": ExperimentSettings()}))
    assert {"critique.critics", "critique.oracles", "critique.tasks"} <= found
    a = Task(collect_task, ("User 4", ExperimentSettings()), (1, 0), 0)
    b = Task(collect_task, ("User 4", ExperimentSettings(runs=2)), (1, 0), 0)
    assert a.digest() != b.digest()


_RUN_EVERY_TASK = """
import sys
import tempfile
from dataclasses import replace

import critique.tasks as t
from critique.profiles import TABLE1_USERS
from critique.runner import Task, run_tasks

s = replace(t.ExperimentSettings.quick(), stages=1, n_eval=2, n_test=2,
            supervised_minutes=4.0, combined_minutes=8.0)
with tempfile.TemporaryDirectory() as cache:
    for _ in range(2):  # run and store, then read back from the cache
        (got,) = run_tasks([Task(t.collect_task, ("User 4", s), (1,), 0)], None, cache,
                           progress=False)
        run_tasks([Task(t.practice_task, ("map1", got["critiques"], 1,
                                          replace(s, utility="pdis")), (2,), 0),
                   Task(t.practice_task, ("map2", None, 1, s), (3,), 0),
                   Task(t.participant_task, ("P01", "combined", replace(s, selection="stable"),
                                             1.0), (4,), 0),
                   Task(t.participant_task, ("P02", "supervised", s), (5,), 0),
                   Task(t.stability_task, (TABLE1_USERS["User 4"].user, 1,
                                           s.teach("combined", "map1"), ("paper",)), (6,), 0),
                   Task(t.step_weights_task, ("map1", 1, s), (7,), 0)],
                  None, cache, progress=False)
print("\\n".join(sorted(m for m in sys.modules if m.split(".")[0] == "critique")))
"""


def test_every_module_a_task_loads_is_in_its_closure():
    """The run-time check of the static closure: run every task of critique.tasks
    through the runner in a fresh process, store its result and read it back, and look
    at the package modules that loaded."""
    out = subprocess.run([sys.executable, "-c", _RUN_EVERY_TASK], capture_output=True,
                         text=True, check=True).stdout.split()
    closure = {f for m in _key_modules({"critique.tasks"}) for f in import_closure(m)}
    loaded = {m: module_file(m) for m in out}
    assert "critique.battle._kernels" in loaded and "critique.kernels" in loaded
    assert {m for m, f in loaded.items() if f not in closure} == set()


class _Outside:  # a class of code that is neither the package's nor a library's
    pass


def test_code_from_outside_the_package_is_keyed_on_every_file():
    from critique import stats

    assert _key_modules({"critique.tasks", "numpy", "builtins"}) == ("critique.runner",
                                                                     "critique.tasks")
    assert "__main__" in _key_modules({"critique.tasks", *_modules_of((_Outside(),))})
    assert "__main__" in _key_modules({"critique.tasks", "__main__"})
    assert "critique.stats" in _modules_of(([stats.group_means],))  # a function argument


def test_bound_methods_and_named_files_are_keyed_by_their_content(tmp_path):
    import numpy as np

    from critique.cache import fingerprint
    from critique.critics import SimulatedUser

    a, b = SimulatedUser(look_rate=0.1), SimulatedUser(look_rate=0.9)
    assert fingerprint(a.critique) != fingerprint(b.critique)
    assert "critique.critics" in _modules_of((a.critique,))
    path = tmp_path / "map.json"
    path.write_text('{"name": "m"}')
    first = [fingerprint(str(path)), fingerprint(path)]
    path.write_text('{"name": "n"}')
    assert fingerprint(str(path)) != first[0] and fingerprint(path) != first[1]
    assert fingerprint([1].append) != fingerprint([2].append)  # a builtin bound method
    with pytest.raises(TypeError, match="Generator object cannot be fingerprinted"):
        fingerprint(np.random.default_rng(0).random)  # its object has no content to hash
