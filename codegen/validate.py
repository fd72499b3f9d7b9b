"""Typed readers of config values: each checks one value and names its key.

A reader takes ``(value, key)`` and returns the value in its Python type, or
raises :class:`ConfigError` with ``key``, the dotted path of the value from
the config root (``channel[0].fls_a.sigma[1]``). :class:`Table` reads a TOML
table with such readers, tracks its path and refuses unknown keys; a
dataclass whose fields are :func:`key_field` is read by :func:`read_fields`.
:func:`is_real` is the one test of "a finite real number, not a bool".
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
from typing import Any, Callable, Iterable

from .errors import ConfigError, counted

Reader = Callable[[Any, str], Any]
_REQUIRED = object()


def is_real(value: Any) -> bool:
    """A finite real number (int, float, numpy scalar), bools excluded."""
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(value))


def number(value: Any, key: str) -> float:
    if not is_real(value):
        raise ConfigError(key, f"expected a finite number, got {value!r}")
    return float(value)


def positive(value: Any, key: str) -> float:
    value = number(value, key)
    if value <= 0:
        raise ConfigError(key, f"must be > 0, got {value:g}")
    return value


def non_negative(value: Any, key: str) -> float:
    value = number(value, key)
    if value < 0:
        raise ConfigError(key, f"must be >= 0, got {value:g}")
    return value


def integer(value: Any, key: str, minimum: int | None = None, maximum: int | None = None) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool):
        raise ConfigError(key, f"expected an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(key, f"must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ConfigError(key, f"must be <= {maximum:,}, got {value:,}")
    return int(value)


def at_least(minimum: int, maximum: int | None = None) -> Reader:
    """An integer >= ``minimum`` (and <= ``maximum`` if given)."""
    return lambda value, key: integer(value, key, minimum, maximum)


def boolean(value: Any, key: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(key, f"expected true or false, got {value!r}")
    return value


def string(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(key, f"expected a non-empty string, got {value!r}")
    return value


NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,31}")      # what C, CSV headers and file systems take as they are


def c_name(value: Any, key: str) -> str:
    """A name that reaches generated C, trace columns or file names: ASCII letters, digits and _, starting
    with a letter, at most 32 characters (a full match: no trailing newline)."""
    if not isinstance(value, str) or not NAME.fullmatch(value):
        raise ConfigError(key, f"{value!r} is not a name: ASCII letters, digits and _, starting with a letter, "
                               "at most 32 characters")
    return value


def choice(options: tuple[str, ...]) -> Reader:
    def read(value: Any, key: str) -> str:
        if value not in options:
            raise ConfigError(key, f"must be one of {', '.join(options)}, got {value!r}")
        return value
    return read


def vector(length: int | None = None) -> Reader:
    def read(value: Any, key: str) -> list[float]:
        if not isinstance(value, list):
            raise ConfigError(key, f"expected a list of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise ConfigError(key, f"expected {counted(length, 'number')}, got {len(value)}")
        return [number(v, f"{key}[{i}]") for i, v in enumerate(value)]
    return read


def square_matrix(n: int) -> Reader:
    """A number (times the identity) or an n x n list of lists."""
    def read(value: Any, key: str) -> list[list[float]]:
        if is_real(value):
            scale = positive(value, key)
            return [[scale if i == j else 0.0 for j in range(n)] for i in range(n)]
        if not isinstance(value, list) or len(value) != n:
            raise ConfigError(key, f"expected a number or a {n}x{n} matrix")
        return [vector(n)(row, f"{key}[{i}]") for i, row in enumerate(value)]
    return read


def range_pair(value: Any, key: str) -> tuple[float, float]:
    """A symmetric limit ``L`` (meaning [-L, L]) or ``[lo, hi]`` with lo < hi."""
    if is_real(value):
        limit = positive(value, key)
        return (-limit, limit)
    low, high = vector(2)(value, key)
    if not low < high:
        raise ConfigError(key, f"expected [low, high] with low < high, got {value!r}")
    return (low, high)


def as_given(value: Any, key: str) -> Any:
    """The value as given (checked by the caller)."""
    return value


class Table:
    """A TOML table being read: tracks its key path and refuses unknown keys."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, dict):
            raise ConfigError(path, f"expected a table, got {type(data).__name__}")
        self.data = data
        self.path = path
        self._used: dict[str, None] = {}      # the keys asked for, in order: the known keys

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        return name in self.data

    def names(self) -> list[str]:
        """Every key of the table, in the file's order."""
        return list(self.data)

    def get(self, name: str, read: Reader, default: Any = _REQUIRED) -> Any:
        self._used[name] = None
        if name not in self.data:
            if default is _REQUIRED:
                raise ConfigError(self.key(name), "is required")
            return default
        return read(self.data[name], self.key(name))

    def table(self, name: str, required: bool = False) -> "Table | None":
        self._used[name] = None
        if name not in self.data:
            if required:
                raise ConfigError(self.key(name), "is required")
            return None
        return Table(self.data[name], self.key(name))

    def section(self, name: str) -> "Table":
        """The sub-table ``name``, empty when absent (every key at its default)."""
        return self.table(name) or Table({}, self.key(name))

    def finish(self, what: str | None = None) -> None:
        """Refuse a key nobody asked for; ``what`` (e.g. "key for a sine
        reference") makes the message name the known keys."""
        unknown = sorted(set(self.data) - set(self._used))
        if unknown:
            known = f"unknown {what}; known: {', '.join(self._used)}" if what else "unknown key"
            raise ConfigError(self.key(unknown[0]), known)


def key_field(default: Any, read: Reader, **metadata: Any) -> Any:
    """A dataclass field read from the key of its name by ``read``, else ``default``."""
    return dataclasses.field(default=default, metadata={"read": read, **metadata})


def read_fields(table: Table, fields: Iterable[dataclasses.Field]) -> dict[str, Any]:
    """The values of these :func:`key_field` fields from ``table``, by name."""
    return {f.name: table.get(f.name, f.metadata["read"], f.default) for f in fields}
