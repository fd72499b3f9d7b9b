"""Logs of a robot's measurements (``--profile-from LOG.csv``), read and checked, as the controller's inputs.

A log is a CSV file with a header line: a column ``t`` in seconds, uniform
at the config's ``ts`` (each row within 1% of ``ts`` after the one before);
a column ``y[<channel>]`` for every channel of the config and, optionally,
``r[<channel>]``; any other column is ignored, so every ``trace.csv`` that
``it3gen simulate`` or ``it3gen hil`` writes is a log. Row ``k`` is the
period ``k`` of the controller.

The controller takes ``r, r', .., r^(n)`` of a channel of order ``n``:

* with ``r[<channel>]`` in the log, its derivatives come from a
  Savitzky-Golay differentiator (``scipy.signal.savgol_filter``, ``deriv=j``):
  a least-squares polynomial of degree ``n + 2`` over a centred window of
  ``DIFFERENTIATOR_WINDOW`` (31 rows at ts = 1 ms, at least ``n + 3``), at
  the ends the polynomial of the first and last window. The window trades
  the bias on a fast reference against the log's rounding, which the j-th
  derivative amplifies as ``window^-j``: on Example 2's step (10 rad/s,
  n = 4, a ``trace.csv`` of 9 significant digits) the maxima of r' .. r''''
  are within 0.01% of the exact ones and r'''' within 4% of its peak at
  every step; at 11 rows the rounding noise on r'''' is 140 times larger, at
  51 rows the bias 4 times larger (docs/fixed-point.md, "Ranges");
* without it, the channel follows the config's ``[channel.reference]``
  from the log's first row on (row ``k`` at time ``k ts``).

Bad input raises :class:`ConfigError` naming the file and the line (as an
editor counts them, the header being line 1) and column.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

from .config import Config
from .errors import ConfigError
from .reference import make_reference

DIFFERENTIATOR_WINDOW = 0.03      # seconds
T_TOLERANCE = 0.01                # of ts, for the spacing of t


@dataclass(frozen=True)
class Log:
    """The measurements of a log, one row per period."""
    path: str
    t: np.ndarray                 # (N,)
    y: np.ndarray                 # (N, C)
    refs: list[np.ndarray]        # per channel (N, n + 1): r, r', .., r^(n)

    @property
    def rows(self) -> int:
        return len(self.t)

    def measurements(self) -> list[tuple[np.ndarray, list[np.ndarray]]]:
        """Per row, ``(y, refs)`` as :meth:`codegen.controller.Controller.step` takes them."""
        return [(self.y[k], [r[k] for r in self.refs]) for k in range(self.rows)]


def differentiator_window(order: int, ts: float) -> int:
    """Rows of the Savitzky-Golay window for a channel of this order: odd, about DIFFERENTIATOR_WINDOW."""
    rows = 2 * int(round(DIFFERENTIATOR_WINDOW / (2 * ts))) + 1
    return max(rows, (order + 3) | 1)          # at least the n + 3 coefficients of the polynomial


def read_log(path: str | Path, config: Config) -> Log:
    """The log at ``path`` for the channels of ``config``; ConfigError names the file, line and column."""
    path = str(path)
    table, lines = _read_columns(path, ["t"] + [f"y[{ch.name}]" for ch in config.channels],
                                 [f"r[{ch.name}]" for ch in config.channels])
    t = table["t"]
    if len(t) < 2:
        raise ConfigError("", f"too short: {len(t)} data row{'s' if len(t) != 1 else ''}, "
                              "at least 2 are needed", path)
    ts = config.ts
    steps = np.diff(t)
    bad = np.flatnonzero(np.abs(steps - ts) > T_TOLERANCE * ts)
    if bad.size:
        k = int(bad[0]) + 1
        raise ConfigError(f"line {lines[k]}, column t",
                          f"t = {t[k]:.9g} is {steps[k - 1]:.6g} s after the row before; a log is uniform "
                          f"at the config's ts = {ts:g} s", path)
    y = np.column_stack([table[f"y[{ch.name}]"] for ch in config.channels])
    design_steps = max(1, int(round(config.duration / ts)))
    refs = []
    for ch in config.channels:
        column = f"r[{ch.name}]"
        if column in table:
            refs.append(_differentiated(table[column], ch.order, ts, column, path))
            continue
        try:
            refs.append(make_reference(ch.reference, ch.order, ts, len(t) - 1, design_steps))
        except ConfigError as err:                    # the chaotic system diverged
            raise err.with_prefix(f"{ch.key}.reference") from None
    return Log(path, t, y, refs)


def _differentiated(r: np.ndarray, order: int, ts: float, column: str, path: str) -> np.ndarray:
    """[r, r', .., r^(order)] per row, by the Savitzky-Golay differentiator (module docstring)."""
    window = differentiator_window(order, ts)
    if len(r) < window:
        raise ConfigError(f"column {column}", f"too short to differentiate: {len(r)} rows, the "
                                              f"differentiator's window is {window} rows", path)
    return np.column_stack([r] + [savgol_filter(r, window, order + 2, deriv=j, delta=ts)
                                  for j in range(1, order + 1)])


def _read_columns(path: str, required: list[str], optional: list[str]
                  ) -> tuple[dict[str, np.ndarray], list[int]]:
    """The named columns of a CSV file as arrays (optional ones only when present), and each data row's line."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise ConfigError("", f"is empty: a log has a header with t and {required[1]}", path)
            header = [name.strip() for name in header]
            columns = {}
            for name in required + optional:
                if header.count(name) > 1:
                    raise ConfigError("line 1", f"column {name} appears {header.count(name)} times", path)
                if name in header:
                    columns[name] = header.index(name)
                elif name in required:
                    raise ConfigError("line 1", f"no column {name}; the header has {', '.join(header)}", path)
            values: dict[str, list[float]] = {name: [] for name in columns}
            lines = []
            for row in reader:
                if not row:                       # a blank line
                    continue
                if len(row) != len(header):
                    raise ConfigError(f"line {reader.line_num}", f"the header has {len(header)} columns, "
                                                                 f"this line {len(row)}", path)
                for name, i in columns.items():
                    values[name].append(_number(row[i], path, reader.line_num, name))
                lines.append(reader.line_num)
    except OSError as err:
        raise ConfigError("", f"cannot read: {err.strerror}", path) from None
    except UnicodeDecodeError:
        raise ConfigError("", "not UTF-8 text", path) from None
    except csv.Error as err:
        raise ConfigError("", f"not CSV: {err}", path) from None
    return {name: np.array(v) for name, v in values.items()}, lines


def _number(cell: str, path: str, line: int, column: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise ConfigError(f"line {line}, column {column}", f"{cell!r} is not a number", path) from None
    if not math.isfinite(value):
        raise ConfigError(f"line {line}, column {column}", f"{cell!r} is not a finite number", path)
    return value
