"""One BLAS thread inside the package's hot loops, the user's setting everywhere else.

L-BFGS-B calls BLAS on vectors of 27 numbers. With OpenBLAS's default thread
pool each call wakes the pool, which costs more than the arithmetic (``make
bench``: ``bench_core``'s ``cold_fit_one_blas_thread_s`` against
``cold_fit_default_blas_threads_s``). :func:`one_blas_thread`
limits every loaded BLAS library to one thread for the duration of a ``with``
block and restores the previous limits on exit, so a person in JupyterLab, the
CLI with ``--workers 1`` and the pinned process-pool workers all fit on one
thread while the rest of their session keeps its own setting.

The libraries are found once (``threadpoolctl.ThreadpoolController``, which
scans the loaded shared objects) and the controller is reused, so entering the
block costs a few calls into the libraries (measured by ``bench_core``), not a
scan. A BLAS library loaded after the first use is picked up by
:func:`refresh`. The limits are process-wide: blocks entered concurrently from
several threads restore in the order they exit.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from threadpoolctl import ThreadpoolController

__all__ = ["blas_threads", "one_blas_thread", "refresh"]

_controller: ThreadpoolController | None = None


def _blas() -> ThreadpoolController:
    global _controller
    if _controller is None:
        _controller = ThreadpoolController().select(user_api="blas")
    return _controller


def refresh() -> None:
    """Find the loaded BLAS libraries again (after one was loaded late)."""
    global _controller
    _controller = None


def blas_threads() -> list[int]:
    """The thread limit of every loaded BLAS library, in ``threadpoolctl``'s order."""
    return [lib.num_threads for lib in _blas().lib_controllers]


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Limit every loaded BLAS library to one thread inside the ``with`` block.

    Libraries already at one thread are left alone; the others get their limit
    back on exit, also when the block raises.
    """
    limited: list[tuple[Any, int]] = []  # (library, its limit before), as each is set
    try:
        for lib in _blas().lib_controllers:
            if lib.num_threads != 1:
                n = lib.num_threads
                lib.set_num_threads(1)
                limited.append((lib, n))
        yield
    finally:
        for lib, n in reversed(limited):
            lib.set_num_threads(n)
