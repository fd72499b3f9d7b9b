"""Output files and directories: a failure never leaves a half-written file or directory behind, and
nothing it3gen did not write is moved or deleted.

Every JSON file it3gen writes goes through :func:`write_json` (or
:func:`json_text`): strict JSON (RFC 8259), a non-finite number (NaN, ±inf)
written as ``null``. Files and directories get the modes a plain ``open``
and ``mkdir`` would give them under the umask.

A command's ``--out`` goes through :func:`output_directory`: a directory
it3gen writes carries the marker file :data:`MARKER` (``.it3gen``: JSON
naming it3gen, its version and the command); a missing one is created, an
empty one or one with the marker is used, a directory with other files and
no marker only with ``--force`` (its files kept, those of an output's name
replaced), and anything that is not a directory (a file, a symbolic link,
even to a directory) is refused and left as it is.
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import shutil
import stat
import tempfile
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import IO, Any, Callable, Iterator

import numpy as np

from .errors import ConfigError

MARKER = ".it3gen"


def umask() -> int:
    """The process's umask, read without changing it where Linux says it (/proc/self/status)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o077)               # elsewhere: set and put back, the restrictive mask in between
    os.umask(mask)
    return mask


def atomic_write(path: Path, write: Callable[[IO], None], binary: bool = False) -> Path:
    """Call ``write(f)`` on a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~umask())
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8", "newline": ""})) as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return path


def _refuse(path: Path, message: str) -> ConfigError:
    return ConfigError("--out", f"{path} {message}")


def _is_directory(path: Path) -> bool:
    """Whether ``path`` is a directory (False when nothing is there); anything else there is refused."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return False
    except OSError as err:
        raise _refuse(path, f"cannot be used: {err.strerror}") from None
    if stat.S_ISLNK(mode):
        raise _refuse(path, "is a symbolic link, not a directory: give another path (it is left as it is)")
    if not stat.S_ISDIR(mode):
        raise _refuse(path, "is not a directory: give another path (it is left as it is)")
    return True


def _write_marker(directory: Path, command: str, files: list[str] | None = None) -> None:
    try:
        version = importlib.metadata.version("it3gen")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    data = {"written_by": "it3gen", "version": version, "command": command}
    write_json(directory / MARKER, data if files is None else {**data, "files": files})


def _owned(directory: Path) -> set[str]:
    """The files the marker of ``directory`` says :func:`write_directory` wrote (none without a list)."""
    try:
        files = json.loads((directory / MARKER).read_text(encoding="utf-8")).get("files")
    except (OSError, ValueError, AttributeError):
        return set()
    return {name for name in files if isinstance(name, str)} if isinstance(files, list) else set()


@contextmanager
def output_directory(path: Path | None, command: str, force: bool = False) -> Iterator[None]:
    """``command``'s ``--out`` made ready (the rules are in the module's docstring), then the command.

    Raises ConfigError for a path it refuses. When the command raises before
    writing anything, what this made (the directories, the marker) is removed.
    """
    if path is None:
        yield
        return
    path = Path(path)
    created, marked = [], True
    try:
        if _is_directory(path):
            if os.path.isfile(path / MARKER) and not os.path.islink(path / MARKER):
                marked = False
            elif os.listdir(path) and not force:
                raise _refuse(path, f"is a directory it3gen did not write (no {MARKER} in it): pass --force to "
                                    "write into it (its other files are kept)")
        else:
            created = [d for d in (path, *path.parents) if not os.path.lexists(d)]
        for d in reversed(created):
            d.mkdir()
        if marked:
            _write_marker(path, command)
        before = set(os.listdir(path))
    except OSError as err:
        raise _refuse(path, f"cannot be written: {err.strerror}") from None
    try:
        yield
    except BaseException:
        with suppress(OSError):
            if marked and set(os.listdir(path)) <= before:      # nothing written: undo what was made
                os.unlink(path / MARKER)
                for d in created:
                    os.rmdir(d)
        raise


def write_directory(files: dict[str, str], out_dir: Path) -> None:
    """Write ``files`` (name -> text) into a fresh directory that takes the place of ``out_dir`` in one rename.

    Of what ``out_dir`` held, the files of the previous write (its marker's
    list) go and any other file (one it3gen did not write) is carried over;
    the new directory gets the old one's mode. A non-directory at
    ``out_dir`` is refused (ConfigError).
    """
    out_dir = Path(os.path.abspath(out_dir))          # "." and "gen/" have a name and a parent too
    exists = _is_directory(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    carried, old, moved = [], None, False
    try:
        for name, text in files.items():
            (tmp / name).write_text(text, encoding="utf-8")
        _write_marker(tmp, "generate", sorted(files))
        os.chmod(tmp, stat.S_IMODE(out_dir.stat().st_mode) if exists else 0o777 & ~umask())
        if exists:
            owned = _owned(out_dir) | set(files) | {MARKER}
            for name in os.listdir(out_dir):
                if name not in owned:
                    os.rename(out_dir / name, tmp / name)
                    carried.append(name)
            old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old.", dir=out_dir.parent))
            out_dir.rename(old)                   # onto the empty directory: rename(2) replaces it
            moved = True
        tmp.rename(out_dir)
    except BaseException:
        if moved:
            old.rename(out_dir)
        elif old is not None:
            old.rmdir()
        for name in carried:
            os.rename(tmp / name, out_dir / name)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old)


def json_safe(data: Any) -> Any:
    """``data`` with numpy scalars and arrays as Python values and every non-finite float as None."""
    if isinstance(data, dict):
        return {key: json_safe(value) for key, value in data.items()}
    if isinstance(data, (list, tuple, np.ndarray)):
        return [json_safe(value) for value in data]
    if isinstance(data, (bool, np.bool_)):
        return bool(data)
    if isinstance(data, (int, np.integer)):
        return int(data)
    if isinstance(data, (float, np.floating)):
        return float(data) if math.isfinite(data) else None
    return data


def json_text(data: Any, indent: int | None = 2) -> str:
    """``data`` as strict JSON text (non-finite numbers as null)."""
    return json.dumps(json_safe(data), indent=indent, allow_nan=False)


def write_json(path: Path, data: Any, indent: int | None = 2) -> Path:
    """Write ``data`` atomically as strict JSON (non-finite numbers as null), with a final newline."""
    text = json_text(data, indent) + "\n"
    return atomic_write(path, lambda f: f.write(text))
