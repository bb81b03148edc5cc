"""The task cache's entries and the fingerprints of task arguments.

An entry holds one finished task's result in a file that cannot run code when it
is read. It is an uncompressed numpy ``.npz`` archive, read with
``allow_pickle=False``: the result's arrays are its members ``arr_0``, ``arr_1``, ...,
and the member ``__entry__`` is JSON::

    {"format": 1, "task": <the task's digest>, "checksum": <sha256>, "value": <tree>}

The tree describes the result with tagged nodes: strings, integers, booleans and
``None`` as themselves; floats by ``float.hex`` (exact, NaN included); lists,
tuples and dicts (any keys); numpy arrays and scalars (``{"t": "array", "i": k}``:
member ``arr_<k>``; object arrays are refused); pandas ``DataFrame``, ``Series`` and
``Index`` (numpy-typed columns as arrays, object columns element by element); and
dataclasses of the ``critique`` package, rebuilt through their constructors (which
validate them). That covers every result of ``critique.experiments`` and
``critique.studies`` (DataFrames, dicts of ``CritiqueSet``, frames and numbers),
bit for bit, dtypes and index included.

Why not pickle: reading a pickle runs whatever code the file names, and a cache
folder is easy to share or to download. A keyed digest over a pickle would need a
key stored beside the files it protects (anyone who can write them can usually
read it) and would still unpickle; this format only ever builds arrays, numbers,
strings, frames and the package's own validated dataclasses.

On read, the entry's task digest must be the expected one (two swapped files are
caught) and the checksum over the tree and every array's dtype, shape and bytes
must match (a flipped bit is caught, beyond the archive's own CRC-32).

``fingerprint`` feeds a hash with everything that can change a task's result:
an array's dtype, shape and every byte (``repr`` would truncate it), at any depth
inside tuples, lists, dicts and dataclasses; the bytes of a file that a string or
path names (a map given as a JSON file); the object a bound method belongs to.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import importlib
import json
import os
import types
from pathlib import Path, PurePath
from typing import Any

import numpy as np
import pandas as pd

from critique.atomic import atomic_write

__all__ = ["FORMAT", "EntryError", "fingerprint", "read_entry", "write_entry"]

FORMAT = 1


class EntryError(ValueError):
    """A cache entry that cannot be used (damaged, foreign, another task's)."""


# ---- fingerprints ------------------------------------------------------------------------

def _put(h: Any, tag: str, payload: bytes = b"") -> None:
    h.update(tag.encode() + len(payload).to_bytes(8, "little") + payload)


def _feed(h: Any, value: Any) -> None:
    if value is None or isinstance(value, (bool, int, float, complex, str, bytes)):
        _put(h, type(value).__name__, repr(value).encode())
        if isinstance(value, str):
            _feed_file(h, value)
    elif isinstance(value, (np.ndarray, np.generic)):
        arr = np.asarray(value)
        if arr.dtype.hasobject:
            raise TypeError("an array of Python objects cannot be fingerprinted")
        _put(h, "ndarray", f"{arr.dtype.str} {arr.shape}".encode())
        _put(h, "bytes", np.ascontiguousarray(arr).tobytes())
    elif isinstance(value, (tuple, list)):
        _put(h, type(value).__name__, str(len(value)).encode())
        for item in value:
            _feed(h, item)
    elif isinstance(value, dict):
        _put(h, "dict", str(len(value)).encode())
        for k, v in value.items():
            _feed(h, k)
            _feed(h, v)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        cls = type(value)
        _put(h, "dataclass", f"{cls.__module__}.{cls.__qualname__}".encode())
        for field in dataclasses.fields(value):
            _put(h, "field", field.name.encode())
            _feed(h, getattr(value, field.name))
    elif isinstance(value, enum.Enum):
        _put(h, "enum", f"{type(value).__module__}.{type(value).__qualname__}.{value.name}"
             .encode())
    elif isinstance(value, PurePath):
        _put(h, "path", str(value).encode())
        _feed_file(h, value)
    elif isinstance(value, types.MethodType):  # a bound method: its object's content too
        _put(h, "method", f"{value.__func__.__module__}.{value.__func__.__qualname__}"
             .encode())
        _feed(h, value.__self__)
    elif isinstance(value, types.BuiltinMethodType) and not isinstance(
            value.__self__, (types.ModuleType, type(None))):  # a builtin bound to an object
        _put(h, "builtin method", f"{type(value.__self__).__qualname__}.{value.__name__}"
             .encode())
        _feed(h, value.__self__)
    elif callable(value) and "<" not in getattr(value, "__qualname__", "<"):
        _put(h, "callable", f"{value.__module__}.{value.__qualname__}".encode())
    else:
        raise TypeError(f"a {type(value).__module__}.{type(value).__qualname__} object cannot "
                        "be fingerprinted (use numbers, strings, arrays, tuples, lists, dicts "
                        "or dataclasses of those)")


def _feed_file(h: Any, name: str | PurePath) -> None:
    """The bytes of the file that ``name`` names, if it names one (a map given as a JSON
    file: an edit of the file is a new key)."""
    if isinstance(name, str) and (len(name) > 4096 or "\0" in name):
        return
    try:
        if os.path.isfile(name):
            _put(h, "file", Path(name).read_bytes())
    except OSError:
        pass


def fingerprint(value: Any) -> bytes:
    """A SHA-256 of ``value``'s content: types, numbers, strings, and every array's
    dtype, shape and bytes, at any depth; a string or path that names an existing file
    adds the file's bytes, a bound method the content of its object.

    Raises:
        TypeError: for an object of another kind (its ``repr`` could hide content).
    """
    h = hashlib.sha256()
    _feed(h, value)
    return h.digest()


# ---- the tree of a result ------------------------------------------------------------------

def _encode(value: Any, arrays: list[np.ndarray]) -> Any:
    if value is None or isinstance(value, (bool, str)) or type(value) is int:
        return value
    if type(value) is float:
        return {"t": "float", "v": value.hex()}
    if isinstance(value, (np.ndarray, np.generic)):
        arr = np.asarray(value)
        if arr.dtype.hasobject:
            raise TypeError("a numpy array of Python objects cannot be cached")
        arrays.append(arr)
        return {"t": "array" if isinstance(value, np.ndarray) else "scalar", "i": len(arrays) - 1}
    if type(value) in (list, tuple):
        return {"t": type(value).__name__, "v": [_encode(v, arrays) for v in value]}
    if type(value) is dict:
        return {"t": "dict", "k": [_encode(k, arrays) for k in value],
                "v": [_encode(v, arrays) for v in value.values()]}
    if type(value) is pd.DataFrame:
        return {"t": "frame", "index": _encode(value.index, arrays),
                "columns": _encode(value.columns, arrays),
                "data": [_column(value.iloc[:, j], arrays) for j in range(value.shape[1])]}
    if type(value) is pd.Series:
        return {"t": "series", "index": _encode(value.index, arrays),
                "name": _encode(value.name, arrays), "data": _column(value, arrays)}
    if type(value) is pd.RangeIndex:
        return {"t": "range", "start": value.start, "stop": value.stop, "step": value.step,
                "name": _encode(value.name, arrays)}
    if type(value) is pd.MultiIndex:
        return {"t": "multi", "names": _encode(list(value.names), arrays),
                "levels": [_column(value.get_level_values(k), arrays)
                           for k in range(value.nlevels)]}
    if type(value) is pd.Index:
        return {"t": "index", "name": _encode(value.name, arrays), "data": _column(value, arrays)}
    if dataclasses.is_dataclass(value) and not isinstance(value, type) \
            and type(value).__module__.split(".")[0] == "critique":
        fields = dataclasses.fields(value)
        if not all(f.init for f in fields):
            raise TypeError(f"{type(value).__qualname__} has fields its constructor does not take")
        return {"t": "dataclass", "cls": f"{type(value).__module__}:{type(value).__qualname__}",
                "k": [f.name for f in fields],
                "v": [_encode(getattr(value, f.name), arrays) for f in fields]}
    raise TypeError(f"a {type(value).__module__}.{type(value).__qualname__} cannot be cached")


def _column(values: Any, arrays: list[np.ndarray]) -> Any:
    if not isinstance(values.dtype, np.dtype):
        raise TypeError(f"a pandas column of dtype {values.dtype} cannot be cached")
    arr = values.to_numpy()
    if arr.dtype.hasobject:
        return {"t": "objects", "v": [_encode(v, arrays) for v in arr]}
    return _encode(np.ascontiguousarray(arr), arrays)


def _decode(node: Any, arrays: list[np.ndarray]) -> Any:
    if not isinstance(node, dict):
        return node
    t = node["t"]
    if t == "float":
        return float.fromhex(node["v"])
    if t == "array":
        return arrays[node["i"]]
    if t == "scalar":
        return arrays[node["i"]][()]
    if t in ("list", "tuple"):
        items = [_decode(v, arrays) for v in node["v"]]
        return items if t == "list" else tuple(items)
    if t == "dict":
        return {_decode(k, arrays): _decode(v, arrays) for k, v in zip(node["k"], node["v"],
                                                                          strict=True)}
    if t == "objects":
        out = np.empty(len(node["v"]), dtype=object)
        out[:] = [_decode(v, arrays) for v in node["v"]]
        return out
    if t == "frame":
        index, columns = _decode(node["index"], arrays), _decode(node["columns"], arrays)
        frame = pd.DataFrame({j: _decode(c, arrays) for j, c in enumerate(node["data"])},
                             index=index)
        frame.columns = columns
        return frame
    if t == "series":
        return pd.Series(_decode(node["data"], arrays), index=_decode(node["index"], arrays),
                         name=_decode(node["name"], arrays))
    if t == "range":
        return pd.RangeIndex(node["start"], node["stop"], node["step"],
                             name=_decode(node["name"], arrays))
    if t == "multi":
        return pd.MultiIndex.from_arrays([_decode(v, arrays) for v in node["levels"]],
                                         names=_decode(node["names"], arrays))
    if t == "index":
        data = _decode(node["data"], arrays)
        return pd.Index(data, dtype=data.dtype, name=_decode(node["name"], arrays))
    if t == "dataclass":
        module, _, qualname = node["cls"].partition(":")
        if module.split(".")[0] != "critique":
            raise EntryError(f"names a class outside the package ({node['cls']})")
        cls: Any = importlib.import_module(module)
        for part in qualname.split("."):
            cls = getattr(cls, part)
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
            raise EntryError(f"names {node['cls']}, which is not a dataclass")
        return cls(**{k: _decode(v, arrays) for k, v in zip(node["k"], node["v"], strict=True)})
    raise EntryError(f"unknown node type {t!r}")


def _checksum(tree: Any, arrays: list[np.ndarray]) -> str:
    h = hashlib.sha256(json.dumps(tree, sort_keys=True).encode())
    for arr in arrays:
        _put(h, "ndarray", f"{arr.dtype.str} {arr.shape}".encode())
        _put(h, "bytes", np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


# ---- entries -------------------------------------------------------------------------------

def write_entry(path: str | os.PathLike, task: str, value: Any) -> None:
    """Write ``value``, the result of the task whose digest is ``task``, to ``path``.

    Raises:
        TypeError: if ``value`` holds something this format cannot store.
        OSError: if the file cannot be written (``path`` is untouched).
    """
    arrays: list[np.ndarray] = []
    tree = _encode(value, arrays)
    meta = {"format": FORMAT, "task": task, "checksum": _checksum(tree, arrays), "value": tree}
    with atomic_write(path) as fh:  # the arrays become the members arr_0, arr_1, ...
        np.savez(fh, *arrays, __entry__=np.array(json.dumps(meta)))


def read_entry(path: str | os.PathLike, task: str) -> Any:
    """The result stored at ``path`` for the task whose digest is ``task``.

    Raises:
        FileNotFoundError: if there is no entry.
        EntryError: if the entry is not a regular file, is damaged (its checksum
            fails), was written in another format, or holds another task's result.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(path)
    if not path.is_file():
        raise EntryError("not a regular file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            meta = json.loads(str(npz["__entry__"]))
            arrays = [npz[f"arr_{i}"] for i in range(len(npz.files) - 1)]
    except Exception as exc:  # a truncated, foreign or damaged archive
        raise EntryError(f"not a readable cache entry ({exc!r})") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise EntryError("written in another format")
    if meta.get("task") != task:
        raise EntryError(f"holds the result of another task (digest {meta.get('task')!r}, "
                         f"expected {task!r})")
    if meta.get("checksum") != _checksum(meta.get("value"), arrays):
        raise EntryError("its checksum does not match its content (damaged)")
    try:
        return _decode(meta["value"], arrays)
    except EntryError:
        raise
    except Exception as exc:
        raise EntryError(f"cannot rebuild its content ({exc!r})") from exc
