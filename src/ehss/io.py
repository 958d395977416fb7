"""Strict JSON and atomic output files: one place for how the package writes to disk.

Every JSON file the package writes goes through :func:`write_json_atomic` (or
:func:`dumps_strict` where the text goes elsewhere): non-finite numbers become ``null``
(strict JSON, ``allow_nan=False``), numpy scalars and arrays become Python values,
dataclasses their fields, and the file is written to a unique temporary file in the same
folder and renamed into place, so a reader (or a crash, Ctrl-C or a full disk) never sees
half a file. Every JSON file the package reads goes through :func:`read_json_strict` (or
:func:`loads_strict`), which refuses ``NaN`` and ``Infinity``.
:class:`OutputSet` does the same for a group of files that belong together (a simulation
folder): all are written to temporaries first and renamed only when every one succeeded,
the summary last. :class:`OutputLock` lets one command at a time write into a folder, and
:func:`refuse_symlinks` keeps a write inside it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = [
    "to_jsonable",
    "dumps_strict",
    "loads_strict",
    "read_json_strict",
    "write_json",
    "write_json_atomic",
    "atomic_path",
    "OutputSet",
    "OutputLock",
    "clean_stale",
    "check_out_dir",
    "refuse_symlinks",
]


def to_jsonable(obj):
    """``obj`` as plain JSON types: non-finite floats -> None, numpy -> Python, tuples -> lists,
    a dataclass instance -> the dict of its fields.

    Anything else that JSON cannot hold (a path, a callable) becomes its ``str``.
    """
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [to_jsonable(v) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    return str(obj)


def dumps_strict(data, *, indent: int | None = 2) -> str:
    """Strict JSON text of ``data`` (see :func:`to_jsonable`); never emits NaN or Infinity."""
    return json.dumps(to_jsonable(data), indent=indent, allow_nan=False)


def _reject_constant(name):
    raise ValueError(f"non-standard JSON constant {name!r} (strict JSON has no NaN/Infinity)")


def loads_strict(text: str):
    """Parse strict JSON text; ``NaN``, ``Infinity`` and ``-Infinity`` are errors.

    Raises
    ------
    ValueError
        ``json.JSONDecodeError`` (a ValueError) for text that is not JSON, a ValueError
        naming the constant for a non-standard one.
    """
    return json.loads(text, parse_constant=_reject_constant)


def read_json_strict(path, *, what: str = "the file", where: str | None = None):
    """The strict JSON held by file ``path`` (see :func:`loads_strict`).

    Raises
    ------
    ValueError
        One line ``WHERE: cannot read WHAT: reason`` (missing, unreadable, not UTF-8) or
        ``WHERE: not valid JSON: reason``; ``where`` defaults to the path.
    """
    path = Path(path)
    where = str(path) if where is None else where
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{where}: cannot read {what}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where}: cannot read {what}: not UTF-8 text: {exc}") from None
    try:
        return loads_strict(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: not valid JSON: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _temp_in(folder: Path, name: str) -> Path:
    # the pid in the name lets a later run remove what a killed one left (clean_stale)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.{os.getpid()}.", suffix=".tmp")
    os.close(fd)
    os.chmod(tmp, 0o644)  # mkstemp's 0600 would make every output private
    return Path(tmp)


def stale_owner(path: Path) -> int | None:
    """The pid of a temporary ``.NAME.PID.XXXX.tmp`` (or a staging folder ``.KIND-PID-XXXX``)
    whose process is gone, else None."""
    name = path.name
    if name.endswith(".tmp"):
        parts = name.split(".")
        pid = parts[-3] if len(parts) >= 5 else ""
    else:
        parts = name.split("-")
        pid = parts[1] if len(parts) >= 3 else ""
    if not pid.isdigit() or _pid_alive(int(pid)):
        return None
    return int(pid)


def clean_stale(folder, patterns=(".*.tmp",)) -> int:
    """Remove what a killed run left in ``folder``: temporaries (and staging folders, with
    their pattern) whose pid is no longer running. Returns how many were removed."""
    import shutil

    folder = Path(folder)
    n = 0
    if not folder.is_dir():
        return 0
    for pattern in patterns:
        for p in folder.glob(pattern):
            if p.is_symlink() or stale_owner(p) is None:
                continue
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                _unlink_quietly(p)
            n += 1
    return n


def _unlink_quietly(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a unique temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception (including KeyboardInterrupt and a full disk) the temporary file is
    removed and ``path`` keeps its old content.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_in(path.parent, path.name)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        _unlink_quietly(tmp)
        raise


def write_json(path, data, *, indent: int | None = 2) -> Path:
    """Write ``data`` as strict JSON (:func:`dumps_strict`, one trailing newline) to ``path``
    itself: for a temporary that is renamed into place later (:meth:`OutputSet.path`)."""
    text = dumps_strict(data, indent=indent)
    Path(path).write_text(text + "\n", encoding="utf-8")
    return Path(path)


def write_json_atomic(path, data, *, indent: int | None = 2) -> Path:
    """Write ``data`` as strict JSON (:func:`write_json`) to ``path`` through a temporary
    file in the same folder."""
    text = dumps_strict(data, indent=indent)  # before the temporary: a bad value leaves none
    with atomic_path(path) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    return Path(path)


class OutputSet:
    """Files of one result, written to temporaries and renamed into place together.

    ``path(name)`` gives the temporary to write ``folder/name`` to. On a clean exit of the
    ``with`` block the old ``last`` file (the summary) is removed first, every other file is
    renamed into place, and ``last`` comes last: a folder with a summary always holds one
    complete result. On an exception every temporary is removed and the folder is left as
    it was.
    """

    def __init__(self, folder, *, last: str):
        self.folder = Path(folder)
        self.last = last
        self._staged: dict[str, Path] = {}
        clean_stale(self.folder)  # temporaries of a run that was killed (SIGKILL)

    def path(self, name: str) -> Path:
        if name not in self._staged:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._staged[name] = _temp_in(self.folder, name)
        return self._staged[name]

    def write_json(self, name: str, data, *, indent: int | None = 2) -> Path:
        """Stage ``folder/name`` as strict JSON (:func:`write_json`); returns the temporary."""
        return write_json(self.path(name), data, indent=indent)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.commit()
        else:
            self.discard()
        return False

    def commit(self) -> None:
        _unlink_quietly(self.folder / self.last)
        names = [n for n in self._staged if n != self.last]
        if self.last in self._staged:
            names.append(self.last)
        for name in names:
            os.replace(self._staged.pop(name), self.folder / name)

    def discard(self) -> None:
        for tmp in self._staged.values():
            _unlink_quietly(tmp)
        self._staged.clear()


def check_out_dir(path, option: str = "--out") -> Path:
    """Refuse an output folder that is a file or cannot be written, before any work."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option} must be a directory, got {str(out)!r}, which is a file")
    probe = out
    while not probe.exists():  # the nearest existing ancestor must be writable
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{option} {str(out)!r} cannot be created: {str(probe)!r} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(
            f"{option} {str(out)!r} is not writable (no write access to {str(probe)!r})"
        )
    return out


def refuse_symlinks(folder, names, option: str = "--out") -> None:
    """Refuse to write ``folder/name`` for any of ``names`` that is a symbolic link, or whose
    real path lies outside ``folder``: a planted link would make the rename or the write land
    outside the output folder."""
    folder = Path(folder)
    real = os.path.realpath(folder)
    for name in names:
        p = folder / name
        inside = os.path.realpath(p).startswith(real.rstrip(os.sep) + os.sep)
        if p.is_symlink() or not inside:
            raise ValueError(
                f"{option} {str(folder)!r}: {str(p)!r} is a symbolic link (or leads outside "
                "the folder); ehss does not write through it: remove it or use another "
                f"{option}"
            )


class OutputLock:
    """``<out>/.ehss-<command>.lock`` holding the pid: one such command per folder at a time.

    A lock whose pid is no longer running is taken over (the process was killed). A folder
    the lock created is removed again when the work raised and left it empty.
    """

    NAME = ".ehss-reproduce.lock"

    def __init__(self, out, command: str = "reproduce"):
        self.command = command
        self.path = Path(out) / (self.NAME if command == "reproduce" else f".ehss-{command}.lock")
        self._held = False

    def __enter__(self):
        self._created = not self.path.parent.exists()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pid = self._owner()
                if pid is not None and not _pid_alive(pid):
                    import sys

                    print(f"removing stale lock {self.path} (pid {pid} is not running)",
                          file=sys.stderr)  # fmt: skip
                    self.path.unlink(missing_ok=True)
                    continue
                raise ValueError(
                    f"--out {str(self.path.parent)!r} is in use by another ehss {self.command} "
                    f"(pid {pid if pid is not None else 'unknown'}, lock file "
                    f"{str(self.path)!r}); wait for it, use another --out, or delete the lock "
                    "file if that process is gone"
                ) from None
            with os.fdopen(fd, "w") as fh:
                fh.write(f"{os.getpid()}\n")
            self._held = True
            return self
        raise ValueError(f"could not take the lock file {str(self.path)!r}")  # pragma: no cover

    def _owner(self) -> int | None:
        try:
            return int(self.path.read_text().strip())
        except (OSError, ValueError):
            return None

    def __exit__(self, exc_type, *exc):
        if self._held:
            self.path.unlink(missing_ok=True)
            self._held = False
            folder = self.path.parent
            if exc_type is not None and self._created and not any(folder.iterdir()):
                folder.rmdir()  # a refused or failed run into a new folder leaves none
        return False


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
