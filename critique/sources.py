"""The package's files that a module's code can reach, found statically (for the task cache).

:func:`import_closure` follows, from one module, every import of the ``critique``
package that each reached file contains, wherever it stands: at module level, inside
a function (a lazy import), under ``if TYPE_CHECKING``, absolute or relative. A string
constant that is exactly a package module's name (``"critique.data"``, as in the
lazy-name table of ``critique/__init__.py``), or one with an attribute after a colon
(``"critique.battle.env:BattleEnv"``, an entry point), counts as an import too, so
``importlib.import_module`` of a literal name is followed. Importing a module runs
its packages' ``__init__`` first, so those count as well.

What it cannot see: a module name assembled at run time (no such import exists in
the package; ``tests/test_sources.py`` runs every task function of ``critique.tasks``
through ``critique.runner.run_tasks`` and checks that each package module it loaded
is in the closure that keys it), and code outside the package (the libraries'
versions go into the cache key separately, ``critique.runner``).
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

__all__ = ["PACKAGE_ROOT", "import_closure", "module_file"]

PACKAGE_ROOT = Path(__file__).resolve().parent
"""The folder of the ``critique`` package."""


def module_file(module: str, root: Path = PACKAGE_ROOT) -> Path | None:
    """The source file of ``module`` (``critique.x.y``) under the package folder ``root``:
    ``x/y.py`` or ``x/y/__init__.py``; None if it is not a module of the package."""
    parts = module.split(".")
    if parts[0] != root.name:
        return None
    path = root.joinpath(*parts[1:])
    for candidate in (path / "__init__.py", path.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


def _named_modules(path: Path, module: str, is_package: bool) -> set[str]:
    """Every module name ``path`` (the file of ``module``) imports or names in a string,
    with each ``from m import n`` giving both ``m`` and ``m.n`` (``n`` may be a
    submodule; names that are not modules are dropped by the caller)."""
    tree = ast.parse(path.read_bytes(), filename=str(path))
    package = module if is_package else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from .m import n, from .. import n
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            names.add(source)
            names.update(f"{source}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            names.add(node.value.partition(":")[0])
    return names


@functools.cache
def import_closure(module: str, root: Path = PACKAGE_ROOT) -> tuple[Path, ...]:
    """The source files of every package module that importing ``module`` can load.

    Args:
        module: a module of the package, e.g. ``"critique.tasks"``.
        root: the package folder (another copy of the package, in the tests).

    Returns:
        The files, sorted: ``module``'s own, its packages' ``__init__.py`` and, in turn,
        those of every package module any of them imports (see the module docstring).

    Raises:
        ValueError: if ``module`` is not a module of the package under ``root``.
    """
    if module_file(module, root) is None:
        raise ValueError(f"import_closure: {module!r} is not a module of the package at {root}")
    seen: dict[Path, None] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        parts = name.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]  # its packages
        path = module_file(name, root)
        if path is None or path in seen:
            continue
        seen[path] = None
        todo += sorted(_named_modules(path, name, path.name == "__init__.py"))
    return tuple(sorted(seen))
