"""Writing files atomically: a temporary file beside the target, then a rename.

Every file the package writes (data sets, tables, provenance, figures, executed
notebooks, cache entries) goes through :func:`atomic_write`, so a reader sees
either the old file or the new one, never half of one. The file gets the mode
the user's umask gives a new file (``mkstemp`` alone would leave it ``0600``).

A writer killed mid-way leaves its temporary file ``.<name>.<pid>.<random>.tmp``
behind; the next write of the same target removes those whose process is gone.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_write", "write_bytes", "write_text"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _remove_stale(path: Path) -> None:
    """Remove temporary files of ``path`` left by writers that are no longer running."""
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        parts = tmp.name[len(path.name) + 2:].split(".")
        if len(parts) == 3 and parts[0].isdigit() and not _alive(int(parts[0])):
            with contextlib.suppress(OSError):
                tmp.unlink()


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", *, fsync: bool = False,
                 encoding: str | None = None) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success rename it over ``path``.

    Args:
        path: the target file (its folder must exist).
        mode: ``"wb"`` or ``"w"``.
        fsync: flush the data to disk before the rename.
        encoding: the text encoding (``"w"`` only; default UTF-8).

    Yields:
        The open temporary file. If the block raises, the temporary file is removed
        and ``path`` is untouched.

    Raises:
        OSError: naming ``path``, if no file can be created in its folder (missing,
            read-only).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write: mode must be 'w' or 'wb'; got {mode!r}")
    path = Path(path)
    _remove_stale(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.",
                                   suffix=".tmp")
    except OSError as exc:  # its message would name the temporary file, not the target
        raise type(exc)(exc.errno, f"cannot write {path}: {exc.strerror} (its folder "
                                   f"{path.parent})") from exc
    try:
        kwargs: dict[str, Any] = ({} if mode == "wb"
                                  else {"encoding": encoding or "utf-8", "newline": ""})
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes(path: str | os.PathLike, data: bytes, *, fsync: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_write(path, "wb", fsync=fsync) as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str, *, fsync: bool = False) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically; returns the path."""
    with atomic_write(path, "w", fsync=fsync) as fh:
        fh.write(text)
    return Path(path)

