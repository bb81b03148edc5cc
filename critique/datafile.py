"""The file format of the data sets (``CritiqueSet``, ``TrajectorySet``): one ``.npz``.

An uncompressed numpy ``.npz`` archive holding the fields of the set under their
names plus ``__schema__``, a JSON string
``{"kind": "CritiqueSet" | "TrajectorySet", "schema_version": 1}``.

* Writing goes through :func:`critique.atomic.atomic_write`: a temporary file in
  the target folder renamed over the target, so a failed save leaves what was on
  disk untouched, and a save killed mid-way leaves a temporary file that the next
  save of the same path removes.
* Reading opens regular files only: a FIFO, a device or a folder is an error
  naming the path, not a read that blocks forever. The archive is read without
  pickle, so reading a file cannot run code.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from critique.atomic import atomic_write

__all__ = ["SCHEMA_VERSION", "read_arrays", "write_arrays"]

SCHEMA_VERSION = 1


def write_arrays(path: str | os.PathLike, kind: str, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` and the schema of ``kind`` to ``path`` atomically; returns the path."""
    path = Path(path)
    schema = json.dumps({"kind": kind, "schema_version": SCHEMA_VERSION})
    members: dict[str, Any] = {"__schema__": np.array(schema), **arrays}  # schema first
    with atomic_write(path, fsync=True) as fh:
        np.savez(fh, **members)
    return path


def read_arrays(path: str | os.PathLike, kind: str) -> dict[str, np.ndarray]:
    """The arrays of a file written by :func:`write_arrays` for ``kind``.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        ValueError: if ``path`` is not a regular file (a FIFO, a folder), or the
            file is truncated or corrupted, holds another kind of set or another
            schema version; the message names the path.
    """
    path = Path(path)
    with _open_regular(path) as fh:
        head = fh.read(6)
        if not head.startswith(b"PK\x03\x04"):  # np.load's error would speak of pickles
            what = "a .npy array" if head == b"\x93NUMPY" else "not a zip file"
            raise ValueError(f"{path}: not a readable {kind} file ({what}, not an .npz archive)")
        fh.seek(0)
        try:
            npz = np.load(fh, allow_pickle=False)  # a zip file: an NpzFile
            with npz:
                meta = json.loads(str(npz["__schema__"]))
                arrays = {name: npz[name] for name in npz.files if name != "__schema__"}
            if not isinstance(meta, dict):
                raise ValueError(f"__schema__ holds a {type(meta).__name__}, not an object")
        except Exception as exc:  # any damage to the archive or its members
            raise ValueError(f"{path}: not a readable {kind} file ({exc})") from exc
    if meta.get("kind") != kind:
        raise ValueError(f"{path}: holds a {meta.get('kind')!r}, not a {kind}")
    if type(meta.get("schema_version")) is not int or meta["schema_version"] != SCHEMA_VERSION:
        raise ValueError(f"{path}: schema version {meta.get('schema_version')!r}; this "
                         f"version of critique reads version {SCHEMA_VERSION}")
    return arrays


def _open_regular(path: Path) -> BinaryIO:
    """``path`` opened for reading if it is a regular file.

    The file is opened without blocking and checked with ``fstat`` on the open
    descriptor, so a FIFO neither blocks the open nor can be swapped in after the check.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        ValueError: if it is not a regular file, naming the path and what it is.
    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        what = ("a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode)
                else "a device or socket")
        raise ValueError(f"{path}: not a regular file ({what})")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")
