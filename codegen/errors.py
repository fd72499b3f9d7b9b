"""Errors that the CLI turns into one-line messages and exit codes, and the wording of counts in them."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator


class ConfigError(Exception):
    """A config value is missing, unknown or invalid.

    ``key`` is the dotted key path from the config root
    (``channel[0].fls_a.sigma``), or a command-line option (``--prefix``);
    ``source`` the file it came from, filled in by :func:`config_file`. The
    CLI prints ``source: key: message`` and exits 2.
    """

    def __init__(self, key: str, message: str, source: str | None = None):
        super().__init__(key, message)
        self.key = key
        self.message = message
        self.source = source

    def with_prefix(self, prefix: str) -> "ConfigError":
        """The same error with ``prefix`` put in front of its key path."""
        key = f"{prefix}.{self.key}" if self.key else prefix
        return ConfigError(key, self.message, self.source)

    def __str__(self) -> str:
        where = f"{self.source}: " if self.source else ""
        key = f"{self.key}: " if self.key else ""
        return f"{where}{key}{self.message}"


@contextmanager
def config_file(source: str | None) -> Iterator[None]:
    """Attach ``source`` to a ConfigError passing through that has none.

    The one place a file is attached to an error. Errors about a
    command-line option (key ``--name``) are not about the file and pass
    unchanged.
    """
    try:
        yield
    except ConfigError as err:
        if err.source is None and not err.key.startswith("--"):
            err.source = source
        raise


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and the noun, plural unless n is 1: "1 input", "3 inputs", "1 entry"."""
    return f"{n} {noun if n == 1 else plural or noun + 's'}"


class DoesNotFit(ConfigError):
    """A design whose firmware image exceeds the target's flash or RAM (a usage error: exit 2)."""


class RunFailed(Exception):
    """A run that did not succeed (a build or a compiler that failed, a missing tool): exit 1, one line
    (a compiler's refusal adds its diagnostics, indented, on the lines below)."""


class SimulationDiverged(Exception):
    """The closed loop left its valid range; names the time and the signal."""

    def __init__(self, time: float, signal: str, value: float):
        self.time = time
        self.signal = signal
        self.value = value
        super().__init__(f"simulation diverged at t = {time:.4f} s: {signal} = {value:.4g}")
