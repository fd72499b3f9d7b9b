"""The host gcc with the strict flags of the generated C: the check of ``it3gen generate`` and the
build of ``it3gen verify``, both failing with gcc's whole message."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from .errors import RunFailed, counted

CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Wcast-qual", "-Werror"]
MAX_LINES = 40                # of gcc's message in an error; the rest is counted


class CompileError(RunFailed):
    """gcc refused the generated code (or a harness)."""


def gcc(args: list[str], what: str, cwd: Path | None = None) -> None:
    """Run ``gcc CFLAGS args``; CompileError carrying gcc's message if it fails, RunFailed if gcc is missing."""
    if shutil.which("gcc") is None:
        raise RunFailed("gcc is not installed: the generated C is checked and verified with the host gcc")
    proc = subprocess.run(["gcc", *CFLAGS, *args], capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise CompileError(f"gcc refused {what}:\n{_diagnostics(proc.stderr + proc.stdout)}")


def _diagnostics(text: str) -> str:
    """gcc's message, every non-blank line indented, cut after MAX_LINES lines."""
    lines = [line.rstrip() for line in text.splitlines() if line.strip()] or ["(no message)"]
    cut = [f"  {line}" for line in lines[:MAX_LINES]]
    if len(lines) > MAX_LINES:
        cut.append(f"  ... {counted(len(lines) - MAX_LINES, 'more line')}")
    return "\n".join(cut)


def check_compiles(files: dict[str, str], source: str) -> None:
    """Compile ``source`` of the rendered ``files`` (name -> text) in a temporary directory, unoptimised.

    Every warning of the strict flags is an error, those of unused static
    functions too (``-fsyntax-only`` would miss them); only the warnings that
    need the optimiser wait for verify's ``-O2``. gcc's message names the
    files as ``files`` calls them.
    """
    with tempfile.TemporaryDirectory(prefix="it3gen-cc-") as tmp:
        for name, text in files.items():
            if name.endswith((".c", ".h")):
                (Path(tmp) / name).write_text(text, encoding="utf-8")
        gcc(["-O0", "-c", source, "-o", "check.o"], f"the generated {source}", cwd=Path(tmp))
