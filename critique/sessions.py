"""A teaching session on disk: saved after every change, resumed later, never half written.

A session folder holds numbered versions and a pointer to the current one::

    session/
      CURRENT              "v000007": the name of the current version
      v000007/
        session.json       settings, theta, best value, history, rng state, labels,
                           the undo log of the labels, the SHA-256 of the battle
                           on screen
        critiques.npz      C  (CritiqueSet.save; loads with CritiqueSet.load)
        trajectories-0001.npz   T in chunks (TrajectorySet.save), in order: T is
        trajectories-0002.npz   their concatenation (no chunk while T is empty)
        manifest.json      the files' sizes and SHA-256, the chunks' order; written last

Saving writes a complete new version folder (every file through
``critique.atomic``, flushed to disk), then replaces ``CURRENT`` atomically, then
removes the older versions. A crash at any moment leaves ``CURRENT`` naming a
complete version: the set of files changes all at once or not at all. A file
that did not change since the last save by the same ``SessionFolder`` is
hard-linked into the new version instead of written again: a label click writes
only ``session.json``, and a save after a stage writes ``C`` and one new chunk
holding that stage's practice battles, when the new ``T`` begins with the ``T``
saved before (``TeachingSession`` only appends to it; any other ``T`` is written
again as one chunk).

Loading reads only: it checks the pointer, the manifest and every checksum; any
damage raises a ``ValueError`` naming the file. One writer per folder, and a save
checks it: a ``SessionFolder`` writes into a folder that holds a session only when
``CURRENT`` still names the version it last read or wrote (so a second widget on the
same folder, a ``save_session`` over a session, or a save into a folder whose
``CURRENT`` is lost is a ``ValueError`` and writes nothing, instead of replacing a
session it has not seen).

The random state saved is the session generator's state *before* the battle on
screen was recorded: resuming records the same battle again (``simulate`` is
deterministic), with the labels already given to it and their undo log (the
``HumanCritic.undo_log`` marks), so that undo still goes back through them. The
battle's SHA-256 (``battle_sha256``: its decisions' features, masks and actions)
lets ``resume`` check that it is the same battle: after a change of the simulator,
the features or the policy code, the labels on screen would otherwise attach to
other states. Folders of older schema versions still load: version 3 has no
battle digest (nothing to check), version 2 holds ``T`` in one
``trajectories.npz`` (the next save links it in as the first chunk), and version 1
has, besides, no undo log (its labels cannot be undone).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from critique.atomic import write_text
from critique.checks import integer
from critique.data import CritiqueSet, TrajectorySet
from critique.human import Label
from critique.teach import TeachSettings
from critique.usermodel import UserModel

__all__ = ["SESSION_SCHEMA", "SessionFolder", "SessionRecord", "battle_sha256", "load_session",
           "save_session"]

SESSION_SCHEMA = 4
READABLE = (1, 2, 3, SESSION_SCHEMA)  # 1 has no undo log; 1, 2 hold T in one file; 1-3 no digest
POINTER = "CURRENT"
MANIFEST = "manifest.json"
STATE = "session.json"
CRITIQUES = "critiques.npz"
WHOLE_T = "trajectories.npz"  # T in one file (schema versions 1 and 2)
VERSION = re.compile(r"v(\d{6})")
_Saved = tuple[Path, dict[str, Any]]  # a file written or read, and its manifest entry


@dataclass
class SessionRecord:
    """Everything a session folder holds.

    Attributes:
        settings: the session's ``TeachSettings``.
        theta: ``(27,)`` the current policy.
        best_value: the best validated value so far; ``best_theta`` its policy.
        history: the ``TeachingSession.history`` rows.
        candidates: the ``TeachingSession.candidates`` rows (every validated lambda).
        critiques: ``C``; trajectories: ``T``.
        rng_state: the session generator's ``bit_generator.state`` before the battle on
            screen was recorded.
        labels: the labels given so far to the battle on screen.
        label_log: every label that went into ``C``: ``(stage, step, unit, target, good)``.
        undo_log: the marks that undo can still revert (``HumanCritic.undo_log``);
            ``None`` when the labels cannot be undone (a folder of schema version 1).
        battle: ``battle_sha256`` of the battle on screen; ``None`` when unknown (a
            folder of schema version 1-3, or a record made without one).
    """

    settings: TeachSettings
    theta: np.ndarray
    best_value: float
    best_theta: np.ndarray | None
    history: list[dict[str, Any]]
    candidates: list[dict[str, Any]]
    critiques: CritiqueSet
    trajectories: TrajectorySet
    rng_state: dict[str, Any]
    labels: list[Label] = field(default_factory=list)
    label_log: list[tuple[int, int, int, int, bool]] = field(default_factory=list)
    undo_log: list[Label] | None = field(default_factory=list)
    battle: str | None = None

    def rng(self) -> np.random.Generator:
        """A generator in ``rng_state``."""
        name = self.rng_state.get("bit_generator")
        bit_generator = getattr(np.random, str(name), None)
        if not (isinstance(bit_generator, type)
                and issubclass(bit_generator, np.random.BitGenerator)):
            raise ValueError(f"rng_state: unknown bit generator {name!r}")
        gen = np.random.Generator(bit_generator())
        gen.bit_generator.state = self.rng_state
        return gen


_BATTLE_ARRAYS = ("offsets", "actions", "mask", "features", "decision_step")
"""What ``battle_sha256`` covers: the decisions and their states. Not the floats made by
``exp`` and ``log`` (behaviour log-probabilities, returns), which libm and numpy's SIMD
paths may round otherwise on another CPU for the same battle."""


def battle_sha256(recording: Any) -> str:
    """The SHA-256 of a recorded battle's decisions: its trajectories' offsets, actions,
    masks, features and decision steps (``_BATTLE_ARRAYS``), dtype, shape and bytes."""
    T = recording.trajectories
    if T is None:
        raise ValueError("battle_sha256: the recording holds no trajectories (record=True)")
    digest = hashlib.sha256()
    for name in _BATTLE_ARRAYS:
        array = getattr(T, name)
        if array is None:
            continue
        array = np.ascontiguousarray(array)
        digest.update(f"{name}:{array.dtype.str}:{array.shape};".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into JSON types."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v) for v in value]
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _settings_json(settings: TeachSettings) -> dict[str, Any]:
    if not isinstance(settings.map, str):
        raise ValueError(f"settings.map: a session folder needs a named map; got "
                         f"{type(settings.map).__name__}")
    return _plain(dataclasses.asdict(settings))


def _settings(data: dict[str, Any]) -> TeachSettings:
    kinds = {f.name: f for f in dataclasses.fields(TeachSettings)}
    unknown = set(data) - set(kinds)
    if unknown:
        raise ValueError(f"settings: unknown field(s) {sorted(unknown)}")
    values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    if "user_model" in values:
        values["user_model"] = UserModel(**values["user_model"])
    return TeachSettings(**values)


def _state_json(record: SessionRecord) -> str:
    theta = np.asarray(record.theta, dtype=np.float64)
    data = {
        "schema_version": SESSION_SCHEMA, "settings": _settings_json(record.settings),
        "theta": theta.tolist(), "best_value": float(record.best_value),
        "best_theta": None if record.best_theta is None else _plain(record.best_theta),
        "history": _plain(record.history), "candidates": _plain(record.candidates),
        "rng_state": _plain(record.rng_state),
        "labels": [[lb.step, lb.unit, lb.target, lb.good] for lb in record.labels],
        "label_log": _plain(record.label_log),
        "undo_log": None if record.undo_log is None else [
            [lb.step, lb.unit, lb.target, lb.good] for lb in record.undo_log],
        "battle_sha256": record.battle}
    return json.dumps(data, indent=1) + "\n"


_FIELDS = {"schema_version", "settings", "theta", "best_value", "best_theta", "history",
           "candidates", "rng_state", "labels", "label_log", "undo_log", "battle_sha256"}


def _label(name: str, value: Any) -> Label:
    """A ``[step, unit, target, good]`` list as a ``Label``, each field checked."""
    if not (isinstance(value, list) and len(value) == 4):
        raise ValueError(f"{name} must be [step, unit, target, good]; got {value!r}")
    step, unit, target, good = value
    if type(good) is not bool:
        raise ValueError(f"{name}: good must be true or false; got {good!r}")
    return Label(integer(f"{name}: step", step, 0), integer(f"{name}: unit", unit, 0, 4),
                 integer(f"{name}: target", target, 0, 9), good)


def _vector(name: str, value: Any, d: int) -> np.ndarray:
    """A list of ``d`` finite numbers as a float64 vector."""
    if not (isinstance(value, list) and len(value) == d
            and all(type(v) in (int, float) for v in value)):
        raise ValueError(f"{name} must be a list of {d} numbers")
    vector = np.asarray(value, dtype=np.float64)
    if not np.isfinite(vector).all():
        raise ValueError(f"{name} is not finite")
    return vector


def _rows(name: str, value: Any) -> list[dict[str, Any]]:
    if not (isinstance(value, list) and all(isinstance(row, dict) for row in value)):
        raise ValueError(f"{name} must be a list of objects (one per row)")
    return list(value)


def _record(data: Any, critiques: CritiqueSet, trajectories: TrajectorySet) -> SessionRecord:
    """The ``SessionRecord`` that ``session.json``'s ``data`` describes, every field
    checked (``ValueError`` naming the field: nothing is converted silently)."""
    if not isinstance(data, dict):
        raise ValueError(f"holds a {type(data).__name__}, not an object")
    version = data.get("schema_version")
    if type(version) is not int or version not in READABLE:
        raise ValueError(f"schema version {version!r}; this version of critique reads "
                         f"versions {list(READABLE)}")
    missing = {"settings", "theta", "best_value", "best_theta", "history", "candidates",
               "rng_state", "labels", "label_log",
               *(("undo_log",) if version >= 2 else ()),
               *(("battle_sha256",) if version >= 4 else ())} - set(data)
    if missing:
        raise ValueError(f"missing field(s) {sorted(missing)}")
    unknown = set(data) - _FIELDS
    if unknown:
        raise ValueError(f"unknown field(s) {sorted(unknown)}")
    d = critiques.features.shape[2]
    if trajectories.features.shape[1:] != critiques.features.shape[1:]:
        raise ValueError(f"its trajectories have (A, d) = {trajectories.features.shape[1:]}, "
                         f"its critiques {critiques.features.shape[1:]}")
    theta = _vector("theta", data["theta"], d)
    best = data["best_theta"]
    best_value = data["best_value"]
    if type(best_value) not in (int, float) or np.isnan(best_value) or best_value == np.inf:
        raise ValueError(f"best_value must be a number or -Infinity; got {best_value!r}")
    for name in ("labels", "label_log", "undo_log"):
        if not isinstance(data.get(name, []), list | type(None)) or (
                name != "undo_log" and data[name] is None):
            raise ValueError(f"{name} must be a list")
    labels = [_label(f"labels[{i}]", v) for i, v in enumerate(data["labels"])]
    log = []
    for i, entry in enumerate(data["label_log"]):
        if not (isinstance(entry, list) and len(entry) == 5):
            raise ValueError(f"label_log[{i}] must be [stage, step, unit, target, good]; "
                             f"got {entry!r}")
        label = _label(f"label_log[{i}]", entry[1:])
        log.append((integer(f"label_log[{i}]: stage", entry[0], 1), label.step, label.unit,
                    label.target, label.good))
    undo = data.get("undo_log")
    undo_log = None if undo is None else [_label(f"undo_log[{i}]", v)
                                          for i, v in enumerate(undo)]
    if not isinstance(data["rng_state"], dict):
        raise ValueError("rng_state must be an object")
    if not isinstance(data["settings"], dict):
        raise ValueError("settings must be an object")
    battle = data.get("battle_sha256")
    if battle is not None and not (isinstance(battle, str) and re.fullmatch(r"[0-9a-f]{64}",
                                                                            battle)):
        raise ValueError(f"battle_sha256 must be 64 hexadecimal digits or null; got {battle!r}")
    return SessionRecord(
        settings=_settings(data["settings"]), theta=theta, best_value=float(best_value),
        best_theta=None if best is None else _vector("best_theta", best, d),
        history=_rows("history", data["history"]),
        candidates=_rows("candidates", data["candidates"]),
        critiques=critiques, trajectories=trajectories,
        rng_state=dict(data["rng_state"]), labels=labels, label_log=log, undo_log=undo_log,
        battle=battle)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _chunk(i: int) -> str:
    """The file name of chunk ``i`` (from 1) of ``T``."""
    return f"trajectories-{i:04d}.npz"


def _extends(longer: TrajectorySet, shorter: TrajectorySet) -> bool:
    """Whether the first ``len(shorter)`` trajectories of ``longer`` are ``shorter``."""
    k, n = len(shorter), shorter.n_decisions
    return longer is shorter or (
        len(longer) >= k and longer.features.shape[1:] == shorter.features.shape[1:]
        and np.array_equal(longer.offsets[: k + 1], shorter.offsets)
        and np.array_equal(longer.returns[:k], shorter.returns)
        and longer.has_steps == shorter.has_steps
        and all(np.array_equal(getattr(longer, name)[:n], getattr(shorter, name))
                for name in ("actions", "behaviour_logp", "mask", "features", "decision_step",
                             "decision_reward") if getattr(shorter, name) is not None))


def _link(source: Path, target: Path) -> None:
    """``target`` as a hard link of ``source`` (a copy where links are not supported)."""
    try:
        os.link(source, target)
    except OSError:
        shutil.copyfile(source, target)


def _write(data: CritiqueSet | TrajectorySet, path: Path) -> dict[str, Any]:
    """Save ``data`` to ``path``; its manifest entry."""
    data.save(path)
    return {"bytes": path.stat().st_size, "sha256": _sha256(path)}


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class SessionFolder:
    """One session folder (module docstring); remembers what it last wrote, to link it.

    Args:
        path: the folder (created by the first ``save``).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._critiques: tuple[CritiqueSet, _Saved] | None = None  # the last written or read
        self._chunks: tuple[TrajectorySet, list[_Saved]] | None = None  # T and its chunks
        self._current: str | None = None  # the version last read or written

    def exists(self) -> bool:
        """Whether the folder holds a session (a ``CURRENT`` pointer)."""
        return (self.path / POINTER).exists()

    def check_writable(self, settings: TeachSettings | None = None) -> None:
        """Raise unless a ``save`` may write here, and of ``settings`` (nothing is written).

        A save may write into a folder that does not exist, holds no session (no
        ``CURRENT`` and no complete version folder), or whose ``CURRENT`` names the
        version this ``SessionFolder`` last read or wrote.

        Raises:
            ValueError: naming the folder, if it is a file, holds a session this
                ``SessionFolder`` has not read (``load`` it first), holds complete
                version folders without ``CURRENT`` (damaged: nothing is replaced), or
                its ``CURRENT`` has moved since (another writer); or if
                ``settings.map`` is not a map's name (a folder saves the name).
        """
        if settings is not None:
            _settings_json(settings)
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"{self.path}: is a file, not a session folder")
        pointer = self.path / POINTER
        current = (pointer.read_text(encoding="utf-8", errors="replace").strip()
                   if pointer.is_file() else None)
        complete = [p.name for p in self._versions() if (p / MANIFEST).is_file()]
        if (current is None and not complete) or (current is not None
                                                  and current == self._current):
            return  # nothing to replace (an incomplete version, a failed save, is none)
        if current is None:
            raise ValueError(f"{self.path}: holds the version folder(s) {complete} but no "
                             f"{POINTER} pointer (a damaged session); nothing was written: "
                             "move the folder away to start a new session there")
        if self._current is None:
            raise ValueError(f"{self.path}: already holds a session ({POINTER} names "
                             f"{current!r}); nothing was written: load it first "
                             "(SessionFolder(path).load(), or resume(path) for the widget) "
                             "or save to another folder")
        raise ValueError(f"{self.path}: {POINTER} names {current!r}, not {self._current!r} "
                         "that this SessionFolder last read or wrote: another writer has "
                         "saved to the folder since; nothing was written")

    def _versions(self) -> list[Path]:
        if not self.path.is_dir():
            return []
        return sorted(p for p in self.path.iterdir() if p.is_dir() and VERSION.fullmatch(p.name))

    def save(self, record: SessionRecord) -> Path:
        """Write ``record`` as a new version and make it current; returns the version folder.

        Raises:
            ValueError: as ``check_writable`` (nothing is written), or if
                ``record.settings.map`` is not a map's name.
        """
        self.check_writable()
        text = _state_json(record)  # before anything is written: it checks the settings
        try:  # what load would refuse is refused here, before a good version is replaced
            _record(json.loads(text), record.critiques, record.trajectories).rng()
        except (ValueError, TypeError, KeyError) as exc:
            raise ValueError(f"{self.path}: not saved, the record cannot be loaded back "
                             f"({exc})") from exc
        self.path.mkdir(parents=True, exist_ok=True)
        versions = self._versions()
        last = VERSION.fullmatch(versions[-1].name) if versions else None  # _versions matched
        number = int(last.group(1)) + 1 if last else 1
        new = self.path / f"v{number:06d}"
        new.mkdir()
        try:
            return self._write_version(record, text, new, versions)
        except BaseException:
            if self._current != new.name:  # not made current: no trace of it is left
                shutil.rmtree(new, ignore_errors=True)
            raise

    def _write_version(self, record: SessionRecord, text: str, new: Path,
                       versions: list[Path]) -> Path:
        """The files of ``new``, then ``CURRENT`` naming it, then the old versions gone."""
        write_text(new / STATE, text, fsync=True)
        files = {STATE: {"bytes": len(text.encode()),
                         "sha256": hashlib.sha256(text.encode()).hexdigest()}}
        old = self._critiques
        if old is not None and old[0] is record.critiques and old[1][0].exists():
            _link(old[1][0], new / CRITIQUES)
            files[CRITIQUES] = old[1][1]
        else:
            files[CRITIQUES] = _write(record.critiques, new / CRITIQUES)
        chunks = self._save_chunks(record.trajectories, new)
        files.update((path.name, entry) for path, entry in chunks)
        manifest = {"schema_version": SESSION_SCHEMA, "files": files,
                    "trajectories": [path.name for path, _ in chunks]}
        write_text(new / MANIFEST, json.dumps(manifest, indent=1) + "\n", fsync=True)
        _fsync_dir(new)
        write_text(self.path / POINTER, new.name + "\n", fsync=True)
        self._current = new.name  # from here on it is the current version, whatever follows
        _fsync_dir(self.path)
        self._critiques = (record.critiques, (new / CRITIQUES, files[CRITIQUES]))
        self._chunks = (record.trajectories, chunks)
        for old_version in versions:
            shutil.rmtree(old_version, ignore_errors=True)
        return new

    def _save_chunks(self, trajectories: TrajectorySet, new: Path) -> list[_Saved]:
        """Link the chunks of the ``T`` saved before into ``new`` where ``trajectories``
        begins with it, and write the trajectories after them as one new chunk."""
        before, old = self._chunks or (trajectories.prefix(0), [])
        if not (all(path.exists() for path, _ in old) and _extends(trajectories, before)):
            before, old = trajectories.prefix(0), []
        done, saved = len(before), []
        for i, (path, entry) in enumerate(old, start=1):
            _link(path, new / _chunk(i))
            saved.append((new / _chunk(i), entry))
        if len(trajectories) > done:
            path = new / _chunk(len(old) + 1)
            saved.append((path, _write(trajectories.suffix(done), path)))
        return saved

    def load(self) -> SessionRecord:
        """Read the current version (read only).

        Raises:
            ValueError: naming the file, if the folder holds no session or any file is
                missing, damaged, changed since it was saved, or of another schema.
        """
        pointer = self.path / POINTER
        if not self.path.is_dir():
            raise ValueError(f"{self.path}: no such session folder")
        if not pointer.is_file():
            raise ValueError(f"{pointer}: missing; {self.path} holds no saved session")
        try:
            name = pointer.read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{pointer}: unreadable ({exc})") from exc
        if not VERSION.fullmatch(name):
            raise ValueError(f"{pointer}: damaged (holds {name[:40]!r}, not a version name)")
        version = self.path / name
        manifest_path = version / MANIFEST
        try:
            manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
            files = manifest["files"]
            schema = manifest.get("schema_version")
            if type(schema) is not int or schema not in READABLE:
                raise ValueError(f"schema version {schema!r}")
            chunks = manifest["trajectories"] if schema >= 3 else [WHOLE_T]
            if schema >= 3 and not (isinstance(chunks, list) and chunks == [
                    _chunk(i) for i in range(1, len(chunks) + 1)]):
                raise ValueError(f"lists the chunks of T as {chunks!r}")
            if not (isinstance(files, dict)
                    and all(isinstance(entry, dict) for entry in files.values())):
                raise ValueError("its files must be an object of objects (size, SHA-256)")
            if set(files) != {STATE, CRITIQUES, *chunks}:
                raise ValueError(f"lists {sorted(files)}")
        except FileNotFoundError as exc:
            raise ValueError(f"{manifest_path}: missing (the version {name} is incomplete)"
                             ) from exc
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"{manifest_path}: damaged ({exc})") from exc
        for fname, entry in files.items():
            path = version / fname
            if not path.is_file():
                raise ValueError(f"{path}: missing")
            if path.stat().st_size != entry.get("bytes") or _sha256(path) != entry.get("sha256"):
                raise ValueError(f"{path}: damaged (its size or SHA-256 differs from "
                                 f"{manifest_path})")
        critiques = CritiqueSet.load(version / CRITIQUES)
        trajectories, kept = _load_chunks([version / name for name in chunks], critiques)
        state_path = version / STATE
        try:
            data = json.loads(state_path.read_text(encoding="utf-8"))
            record = _record(data, critiques, trajectories)
            record.rng()
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{state_path}: damaged ({exc})") from exc
        self._current = name
        self._critiques = (critiques, (version / CRITIQUES, files[CRITIQUES]))
        self._chunks = (trajectories, [(path, files[path.name]) for path in kept])
        return record  # the next save links what it read


def _load_chunks(paths: list[Path], critiques: CritiqueSet
                 ) -> tuple[TrajectorySet, list[Path]]:
    """``T``, the concatenation of the chunks at ``paths`` (each of ``C``'s ``(A, d)``),
    and the paths of the chunks that hold trajectories (an old empty ``T`` holds none)."""
    shape = critiques.features.shape[1:]
    parts, kept = [], []
    for path in paths:
        part = TrajectorySet.load(path)
        if part.features.shape[1:] != shape:
            raise ValueError(f"{path}: damaged (its trajectories have (A, d) = "
                             f"{part.features.shape[1:]}, the critiques {shape})")
        if len(part):
            parts.append(part)
            kept.append(path)
    if len(parts) == 1:
        return parts[0], kept
    return (TrajectorySet.concat(parts) if parts else TrajectorySet.empty(*shape)), kept


def save_session(path: str | os.PathLike, record: SessionRecord) -> Path:
    """Save ``record`` as a new session in ``path``, a folder that holds none yet; returns
    the version folder. To save a session again, keep the ``SessionFolder`` that loaded
    or saved it (``SessionFolder.check_writable`` says why a save is refused)."""
    return SessionFolder(path).save(record)


def load_session(path: str | os.PathLike) -> SessionRecord:
    """Load the current version of the session folder ``path`` (see ``SessionFolder.load``)."""
    return SessionFolder(path).load()
