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

numba reuses a cached function while the file that defines it is unchanged. It does
not see an edit of another file the function depends on: a compiled function it
calls, or a constant it imported (``critique.battle.state``'s cycle counts), which is
frozen into the compiled code. :func:`stamp_cache` closes that gap for every cached
kernel of the package (the lazy ones here, on first compilation; the others where
they are defined): it stamps the kernel's cache with a digest of
:func:`kernel_sources`, and deletes the cache files when the stamp differs.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from critique.atomic import write_text

__all__ = ["LazyDispatcher", "drop_stale_cache", "kernel_sources", "lazy_njit", "stamp_cache"]

_PACKAGE = Path(__file__).resolve().parent


def kernel_sources() -> tuple[Path, ...]:
    """The files whose edits can change a compiled kernel of the package: every module
    of ``critique.battle`` and ``critique.softmax``, ``critique.kernels`` and this one
    (a superset: editing any of them recompiles every cached kernel once)."""
    return (*sorted((_PACKAGE / "battle").glob("*.py")),
            *(_PACKAGE / f for f in ("softmax.py", "kernels.py", "jit.py")))


@functools.cache
def _sources_digest() -> str:
    return hashlib.sha256(b"".join(f.read_bytes() for f in kernel_sources())).hexdigest()


def drop_stale_cache(cache_dir: str | os.PathLike | None, name: str,
                     sources: tuple[str | os.PathLike, ...]) -> bool:
    """Delete numba's on-disk cache files ``cache_dir/name-*.nbi|nbc`` if ``sources`` changed.

    A stamp ``cache_dir/name.sources`` holds the SHA-256 of ``sources``' bytes; when it
    is missing or differs, the cache files go (numba compiles afresh and caches again)
    and the stamp is rewritten. ``cache_dir`` None (caching off) does nothing; a cache
    folder that cannot be written is left alone, as numba leaves it.

    Returns:
        Whether cache files were deleted.
    """
    if cache_dir is None:
        return False
    digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in sources)).hexdigest()
    return _restamp(Path(cache_dir), name, digest)


def _restamp(cache_dir: Path, name: str, digest: str) -> bool:
    stamp = cache_dir / f"{name}.sources"
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    stale = sorted(cache_dir.glob(f"{name}-*.nb[ci]"))
    try:
        for f in stale:
            f.unlink(missing_ok=True)
        stamp.parent.mkdir(parents=True, exist_ok=True)  # before numba's first cache file
        write_text(stamp, digest)
    except OSError:
        return False
    return bool(stale)


def stamp_cache(dispatcher: Any) -> bool:
    """:func:`drop_stale_cache` for a numba dispatcher compiled with ``cache=True``,
    against :func:`kernel_sources`; call it before the dispatcher's first call. A
    dispatcher without an on-disk cache is left alone.

    Returns:
        Whether cache files were deleted.
    """
    path = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None)
    if path is None:
        return False
    func = dispatcher.py_func
    name = f"{func.__module__.rsplit('.', 1)[-1]}.{func.__qualname__}"
    return _restamp(Path(path), name, _sources_digest())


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

            compiled = numba.njit(**self.options)(self.py_func)
            if self.options.get("cache"):
                stamp_cache(compiled)
            self._compiled = compiled
        return self._compiled


def lazy_njit(**options: Any) -> Callable[[Callable[..., Any]], LazyDispatcher]:
    """``numba.njit(**options)``, applied on the decorated function's first call."""
    return lambda func: LazyDispatcher(func, options)
