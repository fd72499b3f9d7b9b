"""The patrol robot firmware's generated constants: ``robot_config.h`` and ``robot_tables.c``.

:func:`robot_files` turns a config's ``[robot]`` (:class:`codegen.config.RobotConfig`) and the
generated controller's ``layout.json`` into the two files the application
(``firmware/apps/patrol_robot/``) is built with: every constant as an integer
literal with its physical value in a comment, the rangefinder's calibration
tables, and the on-board reference that ``reference.c`` evaluates:

- a constant: its value in the controller's format of r;
- a sine: a 32-bit phase per period (k dphase + phase0, exact, no drift), a
  quarter-wave table (256 segments, Q15) and A w^j per derivative;
- anything else (the chaotic path of (49), a step through its prefilter): a cubic
  spline through the float reference (:func:`codegen.reference.make_reference` at
  the robot's ts), a knot every P periods; per knot the difference to the next
  value and the second derivative M as int16 (each table with its own shift), the
  value in full (int32) every SPLINE_BLOCK knots, and per phase of an interval the
  weights of the value and of M (:func:`_spline_eval` is the C's arithmetic, bit
  for bit). Differences keep r' = d / h as fine as the value, however dense the knots.
  P is the smallest whose table fits ``[robot] reference_bytes``, or larger while
  the error stays below ``reference_tolerance``; the table ends where holding the
  reference is within the tolerance (a settled step) or at the reference's end.
  A step is tabulated from its first nonzero period, so the prefilter's kink at
  the step lies before the table.

The report gives the table and the largest error of r, r', r'' over every period
of the reference against the float reference, in SI units and relative to
max |r^(j)|. The controller is designed at the robot's period: :func:`design_config`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.interpolate import CubicSpline

from .config import (ACCEL_RANGES_G, GRAVITY, GYRO_RANGES_DPS, IMU_AXES, MEASUREMENTS, ON_FAULT, Config,
                     RobotConfig, apply_overrides, check_periods, parse_config)
from .errors import ConfigError, config_file
from .radio import RadioConfig, radio_config_h
from .qformat import I32_MAX, I32_MIN, q_literal
from .reference import ConstantReference, SineReference, make_reference

ROBOT_FILES = ("robot_config.h", "robot_tables.c")
REF_KINDS = {"constant": 0, "sine": 1, "spline": 3}    # ROBOT_REF_*; 2 (a step) is tabulated as a spline
SINE_SEGMENTS = 256         # per quarter wave (reference.c splits the phase for 256)
Q14_BITS = 14
Q14, Q16 = 1 << Q14_BITS, 1 << 16
INT16_MAX = (1 << 15) - 1
MAX_SHIFT = 31              # a shift beyond it gives what 31 gives (0, or saturation): clamped to it
SPLINE_BLOCK = 16           # knots per full value of a spline table (reference.c sums <= 15 differences)


def design_config(config: Config) -> Config:
    """The config with ``ts`` replaced by ``[robot] ts``: the controller the robot runs, designed at its
    period. Re-parsed from the document, so every check runs again at the new ts."""
    robot = _robot(config)
    with config_file(config.source):
        return parse_config(apply_overrides(config.raw, [f"ts = {robot.ts!r}"]), config.source)


def _robot(config: Config) -> RobotConfig:
    if config.robot is None:
        raise ConfigError("robot", "the config has no [robot] section (the patrol robot's constants)")
    return config.robot


# ---------------------------------------------------------------- integer arithmetic of reference.c

def _round_shr(x: np.ndarray, s: int) -> np.ndarray:
    """reference_round_shr: round(x / 2^s), ties up, as ((x >> (s - 1)) + 1) >> 1."""
    return x if s == 0 else ((x >> (s - 1)) + 1) >> 1


def _to_frac(x: np.ndarray, shift: int) -> np.ndarray:
    """reference_to_frac: shift > 0 drops bits (rounded), shift < 0 adds them (saturated)."""
    if shift >= 0:
        return _round_shr(x, shift)
    up = -shift
    return np.where(x > I32_MAX >> up, I32_MAX, np.where(x < I32_MIN >> up, I32_MIN, x << up))


def _clamp_shift(shift: int) -> int:
    """A shift of a value below 2^31 beyond MAX_SHIFT gives what MAX_SHIFT gives: 0, or saturation."""
    return max(-MAX_SHIFT, min(MAX_SHIFT, shift))


def _frac_within(values: np.ndarray, limit: int = INT16_MAX) -> int:
    """The largest frac s <= 30 with |round(values 2^s)| <= limit (30 for all zeros)."""
    peak = float(np.max(np.abs(values))) if len(values) else 0.0
    s = 30 if peak == 0.0 else min(30, math.floor(math.log2(limit / peak)))
    while np.max(np.abs(np.round(values * 2.0 ** s))) > limit:
        s -= 1
    return s


# ---------------------------------------------------------------- the reference's encodings

@dataclass
class Encoded:
    """One on-board reference: its kind, constants (name, C literal, comment), flash tables (C
    definitions with their extern declarations), bytes of flash, and the C's values per period."""
    kind: str
    macros: list[tuple[str, str, str]]
    declarations: list[str]
    definitions: list[str]
    table_bytes: int
    hold: int                                   # ROBOT_REF_HOLD_PERIODS
    values: np.ndarray = field(repr=False)      # (periods + 1, n + 1) integers at the output formats
    detail: dict = field(default_factory=dict)  # kind-specific report entries


def _lit(value: int, unsigned: bool = False) -> str:
    """An integer literal of C (negative ones in parentheses, INT32_MIN as an expression)."""
    value = int(value)
    if unsigned:
        return f"{value}u"
    if value == I32_MIN:
        return "(-2147483647 - 1)"
    return f"({value})" if value < 0 else str(value)


def _rows(values, per_line: int = 12, indent: str = "    ") -> str:
    """C initialiser lines of integers (or of initialisers given as text)."""
    items = [v if isinstance(v, str) else str(int(v)) for v in values]
    return ",\n".join(indent + ", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line))


def _encode_constant(value: float, order: int, fracs: list[int], end: int) -> Encoded:
    q = q_literal(value, fracs[0])
    values = np.zeros((end + 1, order + 1), dtype=np.int64)
    values[:, 0] = q
    return Encoded("constant", [("ROBOT_REF_CONSTANT_Q", _lit(q), f"r = {value:.9g} (Q{fracs[0]})")],
                   [], [], 0, end, values)


def _sine_quarter() -> np.ndarray:
    return np.round(np.sin(np.pi / 2 * np.arange(SINE_SEGMENTS + 1) / SINE_SEGMENTS) * 32768).astype(np.int64)


def _sine_eval(theta: np.ndarray, quarter: np.ndarray) -> np.ndarray:
    """reference_sine: sin(theta 2 pi / 2^32) in Q15."""
    x = theta & 0x3FFFFFFF
    quadrant = theta >> 30
    x = np.where(quadrant & 1, (1 << 30) - x, x)
    i = x >> 22
    lo, hi = quarter[np.minimum(i, SINE_SEGMENTS)], quarter[np.minimum(i + 1, SINE_SEGMENTS)]
    s = np.where(i >= SINE_SEGMENTS, quarter[SINE_SEGMENTS], lo + (((hi - lo) * ((x >> 8) & 0x3FFF) + 0x2000) >> 14))
    return np.where(quadrant & 2, -s, s)


def _encode_sine(ref: SineReference, order: int, fracs: list[int], ts: float, end: int) -> Encoded:
    turn = 2.0 ** 32
    dphase = int(round(ref.frequency * ts / (2 * math.pi) * turn)) % (1 << 32)
    phase0 = int(round(ref.phase / (2 * math.pi) * turn)) % (1 << 32)
    amplitudes = np.array([ref.amplitude * ref.frequency ** j for j in range(order + 1)])
    amp_shift = [_frac_within(np.array([a])) for a in amplitudes]
    amp = [int(round(a * 2.0 ** s)) for a, s in zip(amplitudes, amp_shift)]
    out_shift = [_clamp_shift(15 + s - f) for s, f in zip(amp_shift, fracs)]
    offset = q_literal(ref.offset, fracs[0])
    quarter = _sine_quarter()

    k = np.arange(end + 1, dtype=np.int64)
    theta = (k * dphase + phase0) & 0xFFFFFFFF
    values = np.column_stack([_to_frac(_sine_eval((theta + j * (1 << 30)) & 0xFFFFFFFF, quarter) * amp[j],
                                       out_shift[j]) for j in range(order + 1)])
    values[:, 0] = np.clip(values[:, 0] + offset, I32_MIN, I32_MAX)

    n = order + 1
    macros = [
        ("ROBOT_SINE_DPHASE", _lit(dphase, True), f"w ts = {ref.frequency * ts:.9g} rad per period (2^32 a turn)"),
        ("ROBOT_SINE_PHASE0", _lit(phase0, True), f"phase {ref.phase:.9g} rad"),
        ("ROBOT_SINE_OFFSET_Q", _lit(offset), f"offset {ref.offset:.9g} (Q{fracs[0]})"),
        ("ROBOT_SINE_SEGMENTS", _lit(SINE_SEGMENTS, True), "segments of robot_sine_quarter (Q15)"),
    ]
    declarations = ["extern const uint16_t robot_sine_quarter[ROBOT_SINE_SEGMENTS + 1u] ROBOT_ROM;",
                    "extern const int16_t robot_sine_amp[ROBOT_REF_N] ROBOT_ROM;     /* A w^j * 2^shift_j */",
                    "extern const int16_t robot_sine_shift[ROBOT_REF_N] ROBOT_ROM;   "
                    "/* Q15 + shift_j - ROBOT_REF_FRAC_j */"]
    amp_comment = ", ".join(f"A w^{j} = {a:.6g} (2^{s})" for j, (a, s) in enumerate(zip(amplitudes, amp_shift)))
    definitions = [
        "/* sin(pi/2 i / ROBOT_SINE_SEGMENTS), Q15 */\n"
        f"const uint16_t robot_sine_quarter[ROBOT_SINE_SEGMENTS + 1u] ROBOT_ROM = {{\n{_rows(quarter)}\n}};",
        f"/* {amp_comment} */\nconst int16_t robot_sine_amp[ROBOT_REF_N] ROBOT_ROM = {{ {', '.join(map(str, amp))} }};",
        f"const int16_t robot_sine_shift[ROBOT_REF_N] ROBOT_ROM = {{ {', '.join(map(str, out_shift))} }};",
    ]
    return Encoded("sine", macros, declarations, definitions, 2 * (SINE_SEGMENTS + 1) + 4 * n, end, values,
                   {"segments": SINE_SEGMENTS})


@dataclass(frozen=True)
class SplineTable:
    """A cubic spline in reference.c's integers: knots every ``p`` periods from period ``start``.

    The knot values V_i (int32, 2^-v_frac) are stored as their differences d_i = V_i+1 - V_i (int16)
    with V of every SPLINE_BLOCK-th knot in full: r' takes d_i / h, so its resolution is that of V over
    h, and V needs the bits of the reference's finest step, not only those of its size."""
    start: int
    p: int
    knots: np.ndarray          # (K, 2) int16: d_i (the last 0), M_i (second derivative, 2^-m_frac)
    bases: np.ndarray          # (ceil(K / SPLINE_BLOCK),) int32: V of knots 0, SPLINE_BLOCK, ..
    phase: np.ndarray          # (p + 1, 3) int16: b (Q14), h^2/6 c(b) (2^-c_frac), h/2 s(b) (2^-s_frac)
    inv_h: int                 # 1/h, 2^-i_frac
    v_frac: int
    m_frac: int
    c_frac: int
    s_frac: int
    i_frac: int
    shifts: dict               # the C's shifts by macro suffix (R0_CUB_SHR .. R2_SHIFT)

    @property
    def table_bytes(self) -> int:
        return 2 * (self.knots.size + self.phase.size) + 4 * self.bases.size

    def knot_values(self) -> np.ndarray:
        """V_i as reference.c forms it: the block's base plus the differences before i in the block."""
        running = np.concatenate([[0], np.cumsum(self.knots[:, 0])])
        i = np.arange(len(self.knots))
        first = i // SPLINE_BLOCK * SPLINE_BLOCK
        return self.bases[i // SPLINE_BLOCK] + running[i] - running[first]


def spline_bytes(knots: int, p: int) -> int:
    """Flash of a spline table: per knot d and M, a base per block, the phase table."""
    return 4 * knots + 4 * -(-knots // SPLINE_BLOCK) + 6 * (p + 1)


def _value_frac(values: np.ndarray) -> int:
    """The largest frac <= 30 with |V| <= 2^29 (room for the spline's terms) and every difference an int16."""
    frac = _frac_within(values, 1 << 29)
    while np.max(np.abs(np.diff(np.round(values * 2.0 ** frac)))) > INT16_MAX:
        frac -= 1
    return frac


def _spline_table(samples: np.ndarray, start: int, hold: int, p: int, ts: float, fracs: list[int]) -> SplineTable:
    """The spline through ``samples`` (the float reference, R[k, j]) at knots start + m p covering
    start .. hold, clamped with the reference's own r' at both ends."""
    count = (hold - start) // p + 2
    at = start + p * np.arange(count)
    h = p * ts
    spline = CubicSpline(at * ts, samples[at, 0], bc_type=((1, samples[at[0], 1]), (1, samples[at[-1], 1])))
    v_real, m_real = samples[at, 0], spline(at * ts, 2)
    v_frac, m_frac = _value_frac(v_real), _frac_within(m_real)
    v = np.round(v_real * 2.0 ** v_frac).astype(np.int64)
    knots = np.column_stack([np.append(np.diff(v), 0), np.round(m_real * 2.0 ** m_frac)]).astype(np.int64)

    u = np.arange(p + 1) / p
    # The weights' formats from their bounds over [0, 1] (|x^3 - x| <= 2 / 3^1.5, |x^2 - 1/3| <= 2/3): <= 2^14.
    c_frac = math.floor(math.log2(Q14 / (h * h / 6 * 2 / 3 ** 1.5)))
    s_frac = math.floor(math.log2(Q14 / (h / 2 * 2 / 3)))
    i_frac = math.floor(math.log2(Q14 * h))
    phase = np.column_stack([np.round(u * Q14), np.round(h * h / 6 * (u ** 3 - u) * 2.0 ** c_frac),
                             np.round(h / 2 * (u ** 2 - 1 / 3) * 2.0 ** s_frac)]).astype(np.int64)
    inv_h = int(round(2.0 ** i_frac / h))

    # Each sum of two terms at the finer format of the two (the other shifted right), then the output's.
    shifts = {}
    for name, lin, cub, out in (("R0", v_frac, c_frac + m_frac, fracs[0]),
                                ("R1", v_frac + i_frac, s_frac + m_frac, fracs[1])):
        work = min(lin, cub)
        shifts[f"{name}_LIN_SHR"] = min(MAX_SHIFT, lin - work)
        shifts[f"{name}_CUB_SHR"] = min(MAX_SHIFT, cub - work)
        shifts[f"{name}_SHIFT"] = _clamp_shift(work - out)
    if len(fracs) > 2:
        shifts["R2_SHIFT"] = _clamp_shift(Q14_BITS + m_frac - fracs[2])
    return SplineTable(start, p, knots, v[::SPLINE_BLOCK].copy(), phase, inv_h, v_frac, m_frac, c_frac, s_frac,
                       i_frac, shifts)


def _spline_eval(t: SplineTable, k: np.ndarray, n_out: int) -> np.ndarray:
    """reference_at of ROBOT_REF_SPLINE for periods k (k <= the table's end), bit for bit."""
    out = np.zeros((len(k), n_out), dtype=np.int64)
    inside = k >= t.start
    n = k[inside] - t.start
    i, q = n // t.p, n % t.p
    v0, d, m0, m1 = t.knot_values()[i], t.knots[i, 0], t.knots[i, 1], t.knots[i + 1, 1]
    b = t.phase[q, 0]
    s = t.shifts
    r0 = (_round_shr(v0 + _round_shr(b * d, Q14_BITS), s["R0_LIN_SHR"])
          + _round_shr(t.phase[t.p - q, 1] * m0 + t.phase[q, 1] * m1, s["R0_CUB_SHR"]))
    r1 = (_round_shr(d * t.inv_h, s["R1_LIN_SHR"])
          + _round_shr(t.phase[q, 2] * m1 - t.phase[t.p - q, 2] * m0, s["R1_CUB_SHR"]))
    columns = [_to_frac(r0, s["R0_SHIFT"]), _to_frac(r1, s["R1_SHIFT"])]
    if n_out > 2:
        columns.append(_to_frac((Q14 - b) * m0 + b * m1, s["R2_SHIFT"]))
    out[inside] = np.column_stack(columns)
    return out


def _held(values_at: Callable[[np.ndarray], np.ndarray], hold: int, end: int) -> np.ndarray:
    """reference_eval over k = 0 .. end: after ``hold`` the value at hold, derivatives 0."""
    k = np.arange(end + 1, dtype=np.int64)
    values = values_at(np.minimum(k, hold))
    values[k > hold, 1:] = 0
    return values


def _settled(samples: np.ndarray, start: int, end: int, tolerance: float) -> int:
    """The first period p >= start after which holding r(p) with derivatives 0 is within ``tolerance``
    (relative to each max |r^(j)|) up to ``end`` (at the latest ``end`` itself)."""
    r = samples[: end + 1]
    peak = np.max(np.abs(r), axis=0)
    # Over k > p: the largest rise and fall of r from r(p), and the largest |r^(j)|.
    later_max = np.maximum.accumulate(r[::-1, 0])[::-1]
    later_min = np.minimum.accumulate(r[::-1, 0])[::-1]
    later_abs = np.maximum.accumulate(np.abs(r[::-1, 1:]), axis=0)[::-1]
    ok = np.ones(end + 1, dtype=bool)               # at end nothing follows
    ok[:-1] = ((later_max[1:] - r[:-1, 0] <= tolerance * peak[0]) & (r[:-1, 0] - later_min[1:] <= tolerance * peak[0])
               & np.all(later_abs[1:] <= tolerance * peak[1:], axis=1))
    return start + int(np.argmax(ok[start:]))


def _errors(values: np.ndarray, samples: np.ndarray, fracs: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(max |C - float| per derivative in SI units, relative to max |r^(j)|)."""
    real = values * 2.0 ** -np.array(fracs, dtype=float)
    err = np.max(np.abs(real - samples), axis=0)
    peak = np.max(np.abs(samples), axis=0)
    return err, np.divide(err, peak, out=np.zeros_like(err), where=peak > 0)


def _encode_spline(ref, order: int, fracs: list[int], ts: float, end: int, budget: int,
                   tolerance: float, key: str) -> Encoded:
    if order > 2:
        raise ConfigError(key, f"a {type(ref).__name__} on board is a spline, which gives r, r', r'' (order <= 2); "
                               f"the channel has order {order}")
    # P: the phase table alone takes 6 (p + 1) bytes; SPLINE_BLOCK p periods must be an unsigned int of
    # the AVR (16 bits) in reference.c.
    longest = min(budget // 6, 0xFFFF // SPLINE_BLOCK)
    samples = make_reference(ref, order, ts, end + longest + 1, scale_steps=end)
    nonzero = np.flatnonzero(np.any(samples[: end + 1] != 0.0, axis=1))
    if len(nonzero) == 0:
        return _encode_constant(0.0, order, fracs, end)
    start = int(nonzero[0])
    hold = _settled(samples, start, end, tolerance)

    def bytes_at(p: int) -> int:
        return spline_bytes((hold - start) // p + 2, p)

    fitting = [p for p in range(1, longest + 1) if bytes_at(p) <= budget]
    if not fitting:
        smallest = min(bytes_at(p) for p in range(1, longest + 1))
        raise ConfigError("robot.reference_bytes", f"{budget:,} bytes hold no spline of this reference: the "
                                                   f"smallest takes {smallest:,}")

    def build(p: int) -> tuple[SplineTable, np.ndarray, np.ndarray]:
        table = _spline_table(samples, start, hold, p, ts, fracs)
        values = _held(lambda k: _spline_eval(table, k, order + 1), hold, end)
        return table, values, _errors(values, samples[: end + 1], fracs)[1]

    # The finest table that fits, or a coarser one while every error stays below the tolerance.
    chosen = build(fitting[0])
    if np.max(chosen[2]) <= tolerance:
        for p in fitting[1:]:
            candidate = build(p)
            if np.max(candidate[2]) > tolerance:
                break
            chosen = candidate
    table, values, _ = chosen

    h = table.p * ts
    shift_meaning = {"R0_LIN_SHR": "r: the value term to the common format", "R0_CUB_SHR": "r: the M term to it",
                     "R0_SHIFT": "r: common format - ROBOT_REF_FRAC_0 (< 0: to the left)",
                     "R1_LIN_SHR": "r': the d / h term to the common format", "R1_CUB_SHR": "r': the M term to it",
                     "R1_SHIFT": "r': common format - ROBOT_REF_FRAC_1",
                     "R2_SHIFT": "r'': 14 + M's frac - ROBOT_REF_FRAC_2"}
    macros = [
        ("ROBOT_SPLINE_START", _lit(table.start, True), "first period of the table (before it r = 0)"),
        ("ROBOT_SPLINE_P", _lit(table.p, True), f"periods per knot interval: h = {h:.9g} s"),
        ("ROBOT_SPLINE_KNOTS", _lit(len(table.knots), True), "knots"),
        ("ROBOT_SPLINE_BLOCK", _lit(SPLINE_BLOCK, True), "knots per full value in robot_spline_base"),
        ("ROBOT_SPLINE_INV_H", _lit(table.inv_h), f"1/h = {1 / h:.9g} /s (2^-{table.i_frac})"),
    ] + [(f"ROBOT_SPLINE_{name}", _lit(value), shift_meaning[name]) for name, value in table.shifts.items()]
    declarations = [
        f"extern const int16_t robot_spline_knots[ROBOT_SPLINE_KNOTS][2] ROBOT_ROM;   "
        f"/* V_i+1 - V_i (2^-{table.v_frac} m), M_i (2^-{table.m_frac} m/s^2) */",
        f"extern const int32_t robot_spline_base[{len(table.bases)}] ROBOT_ROM;   "
        f"/* V of knots 0, ROBOT_SPLINE_BLOCK, .. (2^-{table.v_frac} m) */",
        f"extern const int16_t robot_spline_phase[ROBOT_SPLINE_P + 1u][3] ROBOT_ROM;  "
        f"/* b (Q14), h^2/6 c(b) (2^-{table.c_frac}), h/2 s(b) (2^-{table.s_frac}) */",
    ]
    definitions = [
        f"/* per knot t_i = (ROBOT_SPLINE_START + i ROBOT_SPLINE_P) ts: V_i+1 - V_i where V_i = r(t_i) * "
        f"2^{table.v_frac}, and M_i = the spline's r''(t_i) * 2^{table.m_frac} */\n"
        f"const int16_t robot_spline_knots[ROBOT_SPLINE_KNOTS][2] ROBOT_ROM = {{\n"
        + _rows([f"{{{d}, {m}}}" for d, m in table.knots], per_line=6) + "\n};",
        f"const int32_t robot_spline_base[{len(table.bases)}] ROBOT_ROM = {{\n"
        + _rows(table.bases, per_line=8) + "\n};",
        "/* per phase q = 0 .. P of an interval, at b = q / P: b * 2^14, (b^3 - b) h^2/6 * "
        f"2^{table.c_frac}, (b^2 - 1/3) h/2 * 2^{table.s_frac} */\n"
        "const int16_t robot_spline_phase[ROBOT_SPLINE_P + 1u][3] ROBOT_ROM = {\n"
        + _rows([f"{{{b}, {c}, {s}}}" for b, c, s in table.phase], per_line=4) + "\n};",
    ]
    return Encoded("spline", macros, declarations, definitions, table.table_bytes, hold, values,
                   {"knots": len(table.knots), "periods_per_knot": table.p, "h": h, "start_period": table.start,
                    "value_frac": table.v_frac, "m_frac": table.m_frac})


def encode_reference(config: Config, fracs: list[int]) -> tuple[Encoded, np.ndarray]:
    """The on-board reference of the config's channel at the robot's ts over its duration, and the float
    reference R[k, j] (k = 0 .. the periods of the duration) it is held to."""
    robot = _robot(config)
    channel = config.channels[0]
    ref, order = channel.reference, channel.order
    end = check_periods(config.duration, robot.ts, "robot.ts")
    samples = make_reference(ref, order, robot.ts, end)
    if isinstance(ref, ConstantReference):
        encoded = _encode_constant(ref.value, order, fracs, end)
    elif isinstance(ref, SineReference):
        encoded = _encode_sine(ref, order, fracs, robot.ts, end)
    else:
        encoded = _encode_spline(ref, order, fracs, robot.ts, end, robot.reference_bytes,
                                 robot.reference_tolerance, f"{channel.key}.reference.kind")
    return encoded, samples


# ---------------------------------------------------------------- the files

def _check_reachable(robot: RobotConfig, samples: np.ndarray) -> None:
    """The robot can follow the reference at all: speed and acceleration within its limits, the
    rangefinder's distance (wall - r) within its window."""
    speed = float(np.max(np.abs(samples[:, 1])))
    top_speed = robot.max_step_rate * robot.metres_per_microstep
    if speed > top_speed:
        raise ConfigError("robot.max_step_rate", f"{robot.max_step_rate} microsteps/s is {top_speed:.4g} m/s; the "
                                                 f"reference moves at up to {speed:.4g} m/s")
    if samples.shape[1] > 2 and float(np.max(np.abs(samples[:, 2]))) > robot.max_acceleration:
        raise ConfigError("robot.max_acceleration", f"{robot.max_acceleration:g} m/s^2; the reference accelerates "
                                                    f"at up to {float(np.max(np.abs(samples[:, 2]))):.4g} m/s^2")
    rf = robot.rangefinder
    nearest = rf.wall_distance - float(np.max(samples[:, 0]))
    farthest = rf.wall_distance - float(np.min(samples[:, 0]))
    if nearest < rf.min_distance or farthest > rf.max_distance:
        raise ConfigError("robot.rangefinder.wall_distance",
                          f"{rf.wall_distance:g} m: along the reference the wall is {nearest:.4g} .. {farthest:.4g} m "
                          f"away, outside the rangefinder's window [{rf.min_distance:g}, {rf.max_distance:g}] m")


def is_robot_controller(config: Config, layout: dict) -> bool:
    """The controller of ``layout`` is the one the robot runs: the config has [robot] and the controller
    is fixed point at its ts (a design generated from :func:`design_config`)."""
    return (config.robot is not None and layout["numeric"] == "fixed"
            and abs(layout["ts"] - config.robot.ts) <= 1e-12)


def _channel_formats(config: Config, layout: dict) -> dict:
    """layout.json's channel of a single-channel fixed-point controller at the robot's ts."""
    robot = _robot(config)
    if len(config.channels) != 1 or len(layout["channels"]) != 1:
        raise ConfigError("channel", f"the patrol robot drives one channel; the design has {len(config.channels)}")
    if layout["numeric"] != "fixed":
        raise ConfigError("--numeric", "the robot firmware is integer only: generate the controller with "
                                       "--numeric fixed")
    if abs(layout["ts"] - robot.ts) > 1e-12:
        raise ConfigError("robot.ts", f"the controller was generated at ts = {layout['ts']:g} s, the robot runs "
                                      f"at {robot.ts:g} s: generate it from codegen.robot.design_config(config)")
    return layout["channels"][0]


def _robot_macros(robot: RobotConfig, channel: dict, order: int) -> list[tuple[str, str, str] | str]:
    """The robot's constants (strings are section comments)."""
    m_per_step = robot.metres_per_microstep
    rf, imu = robot.rangefinder, robot.imu
    accel_lsb = imu.sign * GRAVITY * imu.accel_range_g / 32768.0           # m/s^2 per count
    gyro_hz = 8000 if imu.dlpf == 0 else 1000                                # MPU6050 gyro output rate
    sample_div = min(255, max(0, round(gyro_hz * robot.ts) - 1))
    k1, k2 = robot.fused_gains
    return [
        "timing and formats",
        ("ROBOT_TS_US", _lit(round(robot.ts * 1e6), True),
         f"control period {robot.ts:g} s (= the controller's IT3_TS_US)"),
        ("ROBOT_MEASUREMENT", _lit(MEASUREMENTS.index(robot.measurement), True),
         f"y: {robot.measurement} (measure.h: MEASURE_RANGE 0, MEASURE_ODOMETRY 1, MEASURE_FUSED 2)"),
        ("ROBOT_Y_FRAC", _lit(channel["y_frac"]), "the controller's y: int * 2^-ROBOT_Y_FRAC m"),
        ("ROBOT_U_FRAC", _lit(channel["u_frac"]), "the controller's u: int * 2^-ROBOT_U_FRAC N"),
        ("ROBOT_REF_N", _lit(order + 1, True), f"r .. r^({order})"),
        *[(f"ROBOT_REF_FRAC_{j}", _lit(f), f"r^({j}): int * 2^-{f}") for j, f in enumerate(channel["ref_frac"])],
        "drive (stepper_profile.h)",
        ("ROBOT_UM_PER_STEP_Q16", _lit(round(m_per_step * 1e6 * Q16), True),
         f"{m_per_step * 1e6:.6g} um per microstep: pi {robot.wheel_diameter:g} m / ({robot.steps_per_rev} x "
         f"{robot.microsteps})"),
        ("ROBOT_ACCEL_PER_U_Q16", _lit(round(Q16 / (robot.mass * m_per_step)), True),
         f"{1 / (robot.mass * m_per_step):.6g} microsteps/s^2 per N (mass {robot.mass:g} kg), Q16: the "
         "acceleration is u_int * this / 2^(16 + ROBOT_U_FRAC)"),
        ("ROBOT_MAX_STEP_RATE", _lit(robot.max_step_rate, True),
         f"microsteps/s ({robot.max_step_rate * m_per_step:.4g} m/s)"),
        ("ROBOT_MAX_ACCEL", _lit(round(robot.max_acceleration / m_per_step), True),
         f"microsteps/s^2 ({robot.max_acceleration:g} m/s^2)"),
        "rangefinder (sharp.h, measure.h)",
        ("ROBOT_WALL_UM", _lit(round(rf.wall_distance * 1e6)), f"rangefinder to wall at y = 0: {rf.wall_distance:g} m"),
        ("ROBOT_RANGE_CAL_N", _lit(len(rf.calibration), True), "points of robot_range_cal_mv/_um"),
        ("ROBOT_RANGE_MIN_UM", _lit(round(rf.min_distance * 1e6)), f"valid window {rf.min_distance:g} .."),
        ("ROBOT_RANGE_MAX_UM", _lit(round(rf.max_distance * 1e6)), f".. {rf.max_distance:g} m"),
        ("ROBOT_RANGE_MEDIAN", _lit(rf.median, True), "samples in the median filter"),
        ("ROBOT_OBSTACLE_UM", _lit(round(robot.obstacle.distance * 1e6)),
         f"an obstacle closer than {robot.obstacle.distance:g} m stops the robot (0: no obstacle sensor)"),
        ("ROBOT_LOST_STEPS_UM", _lit(round(robot.lost_steps.threshold * 1e6)),
         f"|odometry y - rangefinder y| beyond {robot.lost_steps.threshold:g} m: lost steps"),
        "IMU (mpu6050.h)",
        ("ROBOT_IMU_DLPF", _lit(imu.dlpf, True), "CONFIG.DLPF_CFG"),
        ("ROBOT_IMU_ACCEL_FS", _lit(ACCEL_RANGES_G.index(imu.accel_range_g), True),
         f"ACCEL_CONFIG.AFS_SEL: +-{imu.accel_range_g} g"),
        ("ROBOT_IMU_GYRO_FS", _lit(GYRO_RANGES_DPS.index(imu.gyro_range_dps), True),
         f"GYRO_CONFIG.FS_SEL: +-{imu.gyro_range_dps} deg/s"),
        ("ROBOT_IMU_SAMPLE_DIV", _lit(sample_div, True),
         f"SMPLRT_DIV: {gyro_hz} Hz / {sample_div + 1} = {gyro_hz / (sample_div + 1):.6g} Hz"),
        ("ROBOT_IMU_AXIS", _lit(IMU_AXES.index(imu.axis), True), f"the drive axis: {imu.axis} (0 x, 1 y, 2 z)"),
        ("ROBOT_IMU_ACCEL_UM_PER_LSB_Q8", _lit(round(accel_lsb * 1e6 * 256)),
         f"{accel_lsb * 1e6:.6g} um/s^2 per count along the drive, mounting sign {imu.sign:+d}"),
        "complementary filter of MEASURE_FUSED, per period: e = y_range - pos; pos += vel ts + K1 e; "
        "vel += a ts + K2 e",
        ("ROBOT_FUSED_K1_Q16", _lit(round(k1 * Q16), True),
         f"K1 = 2 damping crossover ts = {k1:.6g} (crossover {robot.fused.crossover:g} rad/s, "
         f"damping {robot.fused.damping:g})"),
        ("ROBOT_FUSED_K2_Q16", _lit(round(k2 * Q16), True), f"K2 = crossover^2 ts = {k2:.6g} /s"),
        "faults and telemetry",
        ("ROBOT_FAULT_PERIODS", _lit(robot.fault_periods, True),
         "consecutive bad periods of a sensor before its fault"),
        ("ROBOT_ON_FAULT_STOP", "0u", "controlled stop, then drivers off"),
        ("ROBOT_ON_FAULT_DISABLE", "1u", "drivers off at once"),
        ("ROBOT_ON_FAULT", _lit(ON_FAULT.index(robot.on_fault), True), f"on_fault = \"{robot.on_fault}\""),
        ("ROBOT_TELEMETRY_EVERY", _lit(robot.telemetry_every, True),
         f"periods between telemetry frames ({robot.telemetry_rate:g} Hz)"),
    ]


def _radio_macros(radio: RadioConfig | None, channel: dict) -> list[tuple[str, str, str] | str]:
    """Whether the robot has its radio (radio_link.h), and where TELEM's adaptive quantities are in the
    controller's state (layout.json: param_hi[offset] is int * 2^-frac)."""
    accs = channel["accs"]
    entries: list[tuple[str, str, str] | str] = [
        "radio (radio_link.h; radio_config.h has the link)",
        ("ROBOT_RADIO", "1u" if radio is not None else "0u",
         "telemetry and commands over the NRF24L01" if radio is not None else "no [radio]: telemetry on the UART"),
        ("ROBOT_START_ON_COMMAND", "1u" if radio is not None and radio.start == "command" else "0u",
         "the run waits for START" if radio is not None and radio.start == "command" else "the run starts by itself"),
        ("ROBOT_EHAT1_FRAC", _lit(channel["ehat_frac"][0]), "the observer's e1hat: state c0_ehat[0] * 2^-frac m"),
    ]
    for macro, name in (("THETA_A", "theta_a"), ("JA", "Ja"), ("DELTA", "delta")):
        acc = accs.get(name)       # a design without it (e.g. no compensator): TELEM carries 0
        entries += [(f"ROBOT_{macro}_COUNT", _lit(acc["count"] if acc else 0, True), f"{name}: param_hi[offset ..]"),
                    (f"ROBOT_{macro}_OFFSET", _lit(acc["offset"] if acc else 0, True), ""),
                    (f"ROBOT_{macro}_FRAC", _lit(acc["frac"] if acc else 0), "int * 2^-frac")]
    return entries


def _header(robot: RobotConfig, radio: RadioConfig | None, channel: dict, order: int, encoded: Encoded,
            end: int) -> str:
    entries = _robot_macros(robot, channel, order) + _radio_macros(radio, channel) + [
        f"on-board reference (reference.c): {encoded.kind}",
        ("ROBOT_REF_CONSTANT", "0u", ""),
        ("ROBOT_REF_SINE", "1u", ""),
        ("ROBOT_REF_SPLINE", "3u", "(2, a step iterated on board, is not generated: a step is a spline)"),
        ("ROBOT_REF_KIND", _lit(REF_KINDS[encoded.kind], True), encoded.kind),
        ("ROBOT_REF_END_PERIODS", _lit(end, True), f"the reference's end: {end * robot.ts:g} s"),
        ("ROBOT_REF_HOLD_PERIODS", _lit(encoded.hold, True), "after it r holds, derivatives 0"),
        *encoded.macros,
    ]
    width = max(len(e[0]) for e in entries if not isinstance(e, str)) + 1
    lines = ["/*", " * The patrol robot's constants, generated by it3gen (codegen/robot.py) from [robot].",
             " * Integer literals only; the comments give the physical values.  Do not edit.", " */",
             "#ifndef ROBOT_CONFIG_H", "#define ROBOT_CONFIG_H", "", "#include <stdint.h>", "",
             "#include \"robot_rom.h\"   /* ROBOT_ROM */"]
    for entry in entries:
        if isinstance(entry, str):
            lines += ["", f"/* ---- {entry} */"]
            continue
        name, literal, comment = entry
        text = f"#define {name.ljust(width)}{literal}"
        lines.append(f"{text.ljust(width + 20)}/* {comment} */" if comment else text)
    lines += ["", "/* tables in robot_tables.c */",
              "extern const uint16_t robot_range_cal_mv[ROBOT_RANGE_CAL_N] ROBOT_ROM;   /* decreasing */",
              "extern const int32_t robot_range_cal_um[ROBOT_RANGE_CAL_N] ROBOT_ROM;    /* increasing */",
              *encoded.declarations, "", "#endif /* ROBOT_CONFIG_H */", ""]
    return "\n".join(lines)


def _tables(robot: RobotConfig, encoded: Encoded) -> str:
    cal = robot.rangefinder.calibration
    parts = [
        "/* The patrol robot's tables in flash, generated by it3gen (codegen/robot.py).  Do not edit. */",
        "#include \"robot_config.h\"",
        "/* the rangefinder's curve: millivolts (decreasing) and the distance of each (micrometres) */\n"
        "const uint16_t robot_range_cal_mv[ROBOT_RANGE_CAL_N] ROBOT_ROM = {\n"
        + _rows([round(v * 1e3) for v, _ in cal]) + "\n};",
        "const int32_t robot_range_cal_um[ROBOT_RANGE_CAL_N] ROBOT_ROM = {\n"
        + _rows([round(m * 1e6) for _, m in cal]) + "\n};",
        *encoded.definitions,
    ]
    return "\n\n".join(parts) + "\n"


def robot_files(config: Config, layout: dict) -> tuple[dict[str, str], dict]:
    """robot_config.h and robot_tables.c for the controller of ``layout`` (generated from
    :func:`design_config`), and the report of the on-board reference."""
    robot = _robot(config)
    channel = _channel_formats(config, layout)
    order = config.channels[0].order
    fracs = list(channel["ref_frac"])
    encoded, samples = encode_reference(config, fracs)
    _check_reachable(robot, samples)
    err, rel = _errors(encoded.values, samples, fracs)
    end = len(samples) - 1
    report = {
        "kind": encoded.kind, "source": type(config.channels[0].reference).__name__.removesuffix("Reference").lower(),
        "periods": end, "hold_period": encoded.hold, "ts": robot.ts,
        "bytes": encoded.table_bytes, "budget": robot.reference_bytes, "tolerance": robot.reference_tolerance,
        **encoded.detail,
        "max_abs": np.max(np.abs(samples), axis=0).tolist(), "max_err": err.tolist(), "max_err_rel": rel.tolist(),
    }
    files = {"robot_config.h": _header(robot, config.radio, channel, order, encoded, end),
             "robot_tables.c": _tables(robot, encoded)}
    if config.radio is not None:
        files["radio_config.h"] = radio_config_h(config.radio)
    return files, report


def report_line(report: dict) -> str:
    """One line of the on-board reference for the CLI."""
    names = ["r", "r'", "r''", "r'''"]
    units = ["m", "m/s", "m/s^2", "m/s^3"]
    errors = ", ".join(f"{names[j]} {e:.2g} {units[j]} ({rel:.2g})" for j, (e, rel) in
                       enumerate(zip(report["max_err"], report["max_err_rel"])) if j < len(names))
    if report["kind"] == "spline":
        table = (f"spline of {report['knots']} knots every {report['periods_per_knot']} periods "
                 f"({report['h'] * 1e3:.4g} ms), {report['bytes']:,} bytes of {report['budget']:,}")
    elif report["kind"] == "sine":
        table = f"sine, quarter-wave table of {report['segments']} segments, {report['bytes']:,} bytes"
    else:
        table = "constant"
    return f"robot reference: {table}; max error {errors} (relative to max |r^(j)|)"
