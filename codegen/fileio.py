"""Atomic file output: a failure never leaves a half-written file or directory behind.

Every JSON file it3gen writes goes through :func:`write_json` (or
:func:`json_text`): strict JSON (RFC 8259), a non-finite number (NaN, ±inf)
written as ``null``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import IO, Any, Callable

import numpy as np


def atomic_write(path: Path, write: Callable[[IO], None], binary: bool = False) -> Path:
    """Call ``write(f)`` on a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8", "newline": ""})) as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return path


def write_directory(files: dict[str, str], out_dir: Path) -> None:
    """Write ``files`` (name -> text) into a fresh temporary directory, then move it to ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        for name, text in files.items():
            (tmp / name).write_text(text, encoding="utf-8")
        if out_dir.exists():
            old = out_dir.with_name(f".{out_dir.name}.old")
            if old.exists():
                shutil.rmtree(old)
            out_dir.rename(old)
            tmp.rename(out_dir)
            shutil.rmtree(old)
        else:
            tmp.rename(out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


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
