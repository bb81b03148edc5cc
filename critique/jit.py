"""Numba compilation on first call, so that importing a module does not import numba.

``import numba`` takes about 0.4 s; the simulator's modules (``critique.softmax``,
``critique.battle.features``, ``critique.battle.engine``) import without it and
load it, with their compiled code (from numba's on-disk cache, ``cache=True``), when
a battle is first played. ``lazy_njit(**options)`` decorates a module-level
function like ``numba.njit(**options)``; the function is handed to ``numba.njit``
on its first call, and every call after goes to the compiled dispatcher.

Only functions that call no other compiled function can be decorated this way (a
compiled caller needs a dispatcher at compile time); the engine's kernels, which
call each other, live in their own module, imported on first use.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

__all__ = ["LazyDispatcher", "lazy_njit"]


class LazyDispatcher:
    """A function compiled by ``numba.njit(**options)`` when it is first called."""

    def __init__(self, func: Callable[..., Any], options: dict[str, Any]) -> None:
        self.py_func, self.options = func, options
        self._compiled: Callable[..., Any] | None = None
        functools.update_wrapper(self, func)

    def __call__(self, *args: Any) -> Any:
        compiled = self._compiled
        if compiled is None:
            compiled = self.compiled()
        return compiled(*args)

    def compiled(self) -> Callable[..., Any]:
        """The numba dispatcher (imports numba and decorates the function the first time)."""
        if self._compiled is None:
            import numba

            self._compiled = numba.njit(**self.options)(self.py_func)
        return self._compiled


def lazy_njit(**options: Any) -> Callable[[Callable[..., Any]], LazyDispatcher]:
    """``numba.njit(**options)``, applied on the decorated function's first call."""
    return lambda func: LazyDispatcher(func, options)
