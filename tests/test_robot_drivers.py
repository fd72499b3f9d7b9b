"""The patrol robot's portable drivers (firmware/apps/patrol_robot: stepper_profile, mpu6050, sharp,
measure) through tests/c/robot_drivers_test.c.

The test program is built on the host with the strict flags and the undefined-behaviour sanitizer
(an overflow or a bad shift aborts it), fed commands, and its outputs compared with models
computed here independently: the drive profile, the rangefinder's curve and median, and the fused
filter in floating point (numpy), each within the error bound its C file documents; the odometry
and the conversion to Q formats against exact rationals; the MPU6050 driver against a byte-level
model of the part (in the C program). Every driver also compiles for the ATmega328P and the
Cortex-M3 with the strict flags, and the same program built for the ATmega328P runs its fixed
scenario in simavr: the same results as the host, each per-period call within its cycle budget.
"""

from __future__ import annotations

import math
import re
import struct
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from codegen.compiler import CFLAGS
from hil import emulators

from conftest import ROOT, compile_c

APP = ROOT / "firmware" / "apps" / "patrol_robot"
HARNESS = ROOT / "tests" / "c" / "robot_drivers_test.c"
DRIVERS = ["stepper_profile", "mpu6050", "sharp", "measure"]
UBSAN = ["-fsanitize=undefined", "-fno-sanitize-recover=all"]
TARGETS = {"host": ["gcc", "-O2"],
           "avr": ["avr-gcc", "-mmcu=atmega328p", "-Os"],
           "arm": ["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-Os"]}
AVR_CYCLE_BUDGET = 1500          # per per-period call: a 2 ms period is 32,000 cycles, the controller takes 18,200
ANSI = re.compile(r"\x1b\[[0-9;]*m")
INT32_MAX = 2**31 - 1

ROBOT_I2C_TIMEOUT, MPU6050_ABSENT, MPU6050_WRONG_ID = -2, -10, -11


# ---- building and running the test program ----------------------------------------------------

@pytest.fixture(scope="module")
def board_dir(tmp_path_factory) -> Path:
    """An empty robot_board.h: the drivers use no board constant (robot_hal.h includes it)."""
    d = tmp_path_factory.mktemp("robot-board")
    (d / "robot_board.h").write_text("/* the portable drivers use no board constant */\n")
    return d


def _sources() -> list[str]:
    return [str(HARNESS), *(str(APP / f"{name}.c") for name in DRIVERS)]


@pytest.fixture(scope="module")
def harness(board_dir, tmp_path_factory) -> Path:
    exe = tmp_path_factory.mktemp("robot-drivers") / "robot_drivers_test"
    compile_c(["gcc", *CFLAGS, "-O1", *UBSAN, f"-I{APP}", f"-I{board_dir}", *_sources(), "-o", str(exe)])
    return exe


def run(exe: Path, commands: list[str]) -> list[list[str]]:
    """One reply per command, without the command's echo."""
    proc = subprocess.run([str(exe)], input="\n".join(commands) + "\n", capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert len(lines) == len(commands), proc.stdout[-2000:]
    replies = []
    for command, line in zip(commands, lines):
        name, *values = line.split()
        assert name == command.split()[0], (command, line)
        replies.append(values)
    return replies


def ints(replies: list[list[str]]) -> np.ndarray:
    return np.array([[int(v) for v in r] for r in replies], dtype=np.int64)


# ---- compiling for the targets -------------------------------------------------------------------

@pytest.mark.parametrize("target", sorted(TARGETS))
def test_every_driver_compiles_with_the_strict_flags(target, board_dir, tmp_path):
    for name in DRIVERS:
        compile_c([*TARGETS[target], *CFLAGS, f"-I{APP}", f"-I{board_dir}", "-c", str(APP / f"{name}.c"),
                  "-o", str(tmp_path / f"{name}.o")])


def test_avr_drivers_call_no_signed_16bit_libgcc_product(board_dir, tmp_path):
    """__mulhisi3 / __usmulhisi3 end in a skip over `ret` that qemu-system-avr 7.2 loops on
    (docs/fixed-point.md, "Products"): the drivers form signed products from unsigned ones."""
    for name in DRIVERS:
        obj = tmp_path / f"{name}.o"
        compile_c([*TARGETS["avr"], *CFLAGS, f"-I{APP}", f"-I{board_dir}", "-c", str(APP / f"{name}.c"),
                  "-o", str(obj)])
        undefined = subprocess.run(["avr-nm", "-u", str(obj)], capture_output=True, text=True,
                                   check=True).stdout.split()
        assert not {"__mulhisi3", "__usmulhisi3"} & set(undefined), (name, undefined)


# ---- stepper_profile ---------------------------------------------------------------------------

EXAMPLE_DRIVE = dict(accel_per_u=700_000_000, u_frac=26, max_rate=10_000, max_accel=100_000, ts_us=2000,
                     tick_hz=16_000_000)     # ~10681 microsteps/s^2 per N (16,000 microsteps/m, 1.5 kg)
EDGE_DRIVE = dict(accel_per_u=2**32 - 1, u_frac=16, max_rate=32_767, max_accel=2**23 - 1, ts_us=1953,
                  tick_hz=16_000_000)   # the ranges at their documented ends (max_accel ts < 2^14)
TS_PPM = 4295 * 1e6 / 2**32 - 1    # ts_q32 = ts_us * 4295 is this much long


def stepper_cfg_line(c: dict) -> str:
    return "stepper_cfg {accel_per_u} {u_frac} {max_rate} {max_accel} {ts_us} {tick_hz}".format(**c)


def drive_model(c: dict, us: np.ndarray):
    """The exact profile (floats): clamped acceleration, integrated, clamped rate; each period's
    C error bound (stepper_profile.c): half a Q16 LSB, the accel's 2^-8 truncation times ts, ts's ppm."""
    ts = c["ts_us"] * 1e-6
    rate, rates, accels, acc_sat, rate_margin, tol, bound = 0.0, [], [], [], [], [], 0.0
    for u in us:
        a_raw = float(Fraction(int(u) * c["accel_per_u"], 2 ** (16 + c["u_frac"])))
        a = max(-c["max_accel"], min(c["max_accel"], a_raw))
        bound += 0.5 / 65536 + 2**-8 * ts + abs(a) * ts * TS_PPM
        unclamped = rate + a * ts
        rate = max(-c["max_rate"], min(c["max_rate"], unclamped))
        rates.append(rate)
        accels.append(a)
        acc_sat.append(abs(a_raw) - c["max_accel"])
        rate_margin.append(abs(unclamped) - c["max_rate"])
        tol.append(bound)
    return [np.array(v) for v in (rates, accels, acc_sat, rate_margin, tol)]


def interval_bounds(tick_hz: int, rate_q16: int) -> tuple[float, float]:
    """The interval of a rate (microsteps/s = rate_q16 2^-16): round(tick 2^8 / s8) with
    s8 = floor(|rate_q16| 2^-8) in (256 r - 1, 256 r]."""
    r = abs(rate_q16) / 65536
    return tick_hz / r - 0.5, tick_hz * 256 / (256 * r - 1) + 0.5


@pytest.mark.parametrize("cfg", [EXAMPLE_DRIVE, EDGE_DRIVE, dict(EXAMPLE_DRIVE, accel_per_u=2**32 - 1, u_frac=30,
                                                                     ts_us=1000, tick_hz=1_000_000)],
                         ids=["example", "edges", "stm32"])
def test_stepper_profile_integrates_the_limited_acceleration(harness, cfg):
    rng = np.random.default_rng(13)
    # the force of twice the acceleration limit
    full = min(2**31 - 1, 2 * cfg["max_accel"] * 2 ** (16 + cfg["u_frac"]) / cfg["accel_per_u"])
    k = np.arange(1500)
    wave = 1.3 * np.sin(2 * np.pi * k / 400) + rng.normal(0, 0.1, k.size)
    us = np.clip(wave * full, -2**31, 2**31 - 1).astype(np.int64)
    us[::97] = 2**31 - 1                                         # and the extremes now and then
    us[50::97] = -2**31
    us[1000:1300] = int(0.9 * full)                              # long enough to reach the rate limit
    out = ints(run(harness, [stepper_cfg_line(cfg), *(f"stepper_update {u}" for u in us)])[1:])
    rate_q16, accel, saturated, interval, reverse = out.T
    rates, accels, acc_margin, rate_margin, tol = drive_model(cfg, us)

    err = np.abs(rate_q16 / 65536 - rates)
    assert np.all(err <= tol), (int(np.argmax(err - tol)), err.max())
    assert np.all(np.abs(rate_q16) <= cfg["max_rate"] * 65536)
    assert np.all(np.abs(accel - accels) <= 0.5 + 2**-8)
    clear_sat = (acc_margin > 1) | (rate_margin > tol)
    clear_free = (acc_margin < -1) & (rate_margin < -tol)
    assert clear_sat.sum() > 50 and clear_free.sum() > 50
    assert np.all(saturated[clear_sat] == 1) and np.all(saturated[clear_free] == 0)
    assert (rate_q16 == cfg["max_rate"] * 65536).any()           # the limit is reached, exactly
    moving = np.abs(rate_q16) >= 65536
    assert np.all(interval[~moving] == 0) and moving.sum() > 100
    lo, hi = np.array([interval_bounds(cfg["tick_hz"], int(r)) for r in rate_q16[moving]]).T
    assert np.all((interval[moving] >= lo) & (interval[moving] <= hi))
    assert np.array_equal(reverse, (rate_q16 < 0).astype(int))


@pytest.mark.parametrize("u_frac", [0, 55])
def test_stepper_profile_at_the_ends_of_the_u_format(harness, u_frac):
    """The widest product (u_frac 0: 2^31 (2^32 - 1) / 2^8) and the longest shift (u_frac 55: 63
    places) stay defined (the sanitizer would abort) and keep the sign."""
    cfg = dict(EDGE_DRIVE, u_frac=u_frac)
    us = [2**31 - 1, -2**31, 1, -1, 0]
    out = ints(run(harness, [stepper_cfg_line(cfg), *(f"stepper_update {u}" for u in us)])[1:])
    accel = out[:, 1]
    if u_frac == 0:
        assert accel.tolist() == [cfg["max_accel"], -cfg["max_accel"], 65536, -65536, 0]
    else:
        assert accel.tolist() == [0, 0, 0, 0, 0]                   # below 2^-8 microstep/s^2


def test_stepper_rate_step_is_rounded_to_nearest(harness):
    """A constant acceleration of an exact integer (no truncation): every period adds the rate step
    rounded half up (measure the drift over many periods), not floored: 11 microsteps/s^2 at 2 ms is
    0.022 microstep/s = 1441.79 Q16 LSB a period."""
    cfg = dict(accel_per_u=65536, u_frac=0, max_rate=32767, max_accel=2**20, ts_us=2000, tick_hz=16_000_000)
    n, accel = 2000, 11
    out = ints(run(harness, [stepper_cfg_line(cfg), *[f"stepper_update {accel}"] * n])[1:])
    step_lsb = accel * cfg["ts_us"] * 1e-6 * 65536
    per_period = (out[-1, 0] - n * step_lsb) / n                 # the error each period adds, Q16 LSB
    assert abs(per_period) <= 0.5 + step_lsb * TS_PPM, per_period
    assert np.all(out[:, 1] == accel) and np.all(out[:, 2] == 0)


def test_stepper_interval_of_a_rate(harness):
    cfg = EXAMPLE_DRIVE
    rng = np.random.default_rng(5)
    rates = [0, 1, -1, 65535, -65535, 65536, -65536, 32767 * 65536, -32767 * 65536, 3 * 65536 + 12345,
             *rng.integers(-32767 * 65536, 32767 * 65536, 400)]
    out = ints(run(harness, [stepper_cfg_line(cfg), *(f"stepper_set {r}" for r in rates)])[1:])
    for rate, (interval, reverse) in zip(rates, out):
        assert reverse == (rate < 0)
        if abs(rate) < 65536:                                    # below 1 microstep/s: standing
            assert interval == 0, rate
        else:
            lo, hi = interval_bounds(cfg["tick_hz"], rate)
            assert lo <= interval <= hi, (rate, interval, lo, hi)
    assert out[5][0] == cfg["tick_hz"]                           # 1 microstep/s: one step a second


@pytest.mark.parametrize("start", [100 * 65536 + 17, -(9_999 * 65536 + 40_000), 201 * 65536, -3 * 65536])
def test_stepper_brake_decelerates_at_the_limit_to_a_standstill(harness, start):
    cfg = EXAMPLE_DRIVE
    step = cfg["max_accel"] * cfg["ts_us"] * 1e-6                # microsteps/s per period
    step_tol = 0.5 / 65536 + step * TS_PPM
    commands = [stepper_cfg_line(cfg), f"stepper_set {start}", *["stepper_brake"] * 400]
    out = ints(run(harness, commands)[2:])
    done, rate, accel, saturated = out[:, 0], out[:, 1] / 65536, out[:, 2], out[:, 3]
    periods = int(np.argmax(done)) + 1                            # the first period reporting done
    assert done[periods - 1] == 1 and rate[periods - 1] == 0
    n = abs(start) / 65536 / step                                 # periods at the full deceleration
    assert math.ceil(n * (1 - step_tol / step)) <= periods <= math.ceil(n * (1 + step_tol / step))
    before = np.concatenate([[start / 65536], rate[:-1]])
    moved = np.abs(before) - np.abs(rate)
    braking = slice(0, periods - 1)                              # the whole steps, before the last
    assert np.all(np.abs(moved[braking] - step) <= step_tol)
    assert np.all(np.sign(rate[:periods]) * np.sign(start) >= 0)   # never through zero
    assert np.all(accel[:periods] == -np.sign(start) * cfg["max_accel"]) and np.all(saturated[:periods] == 1)
    assert np.all(done[periods:] == 1) and np.all(rate[periods:] == 0)
    assert np.all(accel[periods:] == 0) and np.all(saturated[periods:] == 0)


# ---- sharp ------------------------------------------------------------------------------------------

def random_curve(rng, n: int, lo_mv: int = 400, hi_mv: int = 2800) -> tuple[np.ndarray, np.ndarray]:
    mv = np.sort(rng.choice(np.arange(lo_mv, hi_mv), n, replace=False))[::-1]
    um = 150_000 + np.concatenate([[0], np.cumsum(rng.integers(1_000, 300_000, n - 1))])
    return mv, um


def sharp_cfg_line(mv, um, min_um, max_um, median, bits, vref) -> str:
    return (f"sharp_cfg {len(mv)} {min_um} {max_um} {median} {bits} {vref} "
            + " ".join(map(str, mv)) + " " + " ".join(map(str, um)))


def curve_model(mv_table: np.ndarray, um_table: np.ndarray, mv) -> tuple[np.ndarray, np.ndarray]:
    """np.interp on the curve (increasing mV for numpy), and the C's bound there (sharp.c): the
    segment's span / 2^17 + 1/2."""
    x, f = mv_table[::-1].astype(float), um_table[::-1].astype(float)
    mv = np.asarray(mv, dtype=float)
    seg = np.clip(np.searchsorted(x, mv) - 1, 0, len(x) - 2)
    span = np.where((mv <= x[0]) | (mv >= x[-1]), 0, np.abs(f[seg + 1] - f[seg]))
    return np.interp(mv, x, f), span / 2**17 + 0.5 + 1e-6


@pytest.mark.parametrize("n", [2, 5, 16, 37])
def test_sharp_curve_is_the_piecewise_line_of_the_calibration(harness, n):
    rng = np.random.default_rng(n)
    mv, um = random_curve(rng, n)
    probes = [*mv, *rng.integers(0, 5000, 600), 0, 65535, mv[0] + 1, mv[-1] - 1]
    out = ints(run(harness, [sharp_cfg_line(mv, um, 0, 2**31 - 1, 1, 10, 5000),
                             *(f"sharp_curve {v}" for v in probes)])[1:])[:, 0]
    want, tol = curve_model(mv, um, probes)
    assert np.all(np.abs(out - want) <= tol), np.max(np.abs(out - want) - tol)
    assert np.array_equal(out[:n], um)                          # exact at the calibration points
    assert out[-4] == um[-1] and out[-3] == um[0]                # clamped at both ends


def test_sharp_curve_of_a_two_metre_segment(harness):
    """The largest spans the format allows: the Q16 fraction times a 31-bit span."""
    mv, um = np.array([3000, 100]), np.array([0, 2**31 - 1])
    probes = list(range(100, 3001, 7))
    out = ints(run(harness, [sharp_cfg_line(mv, um, 0, 2**31 - 1, 1, 10, 5000),
                             *(f"sharp_curve {v}" for v in probes)])[1:])[:, 0]
    want, tol = curve_model(mv, um, probes)
    assert np.all(np.abs(out - want) <= tol)


def sharp_model(counts, mv_table, um_table, min_um, max_um, median, bits, vref):
    """mV = round(counts vref 2^-bits); the median of the last `median` (fewer at the start, the floor
    of the two middle ones' mean for an even count); the curve; the window."""
    mvs = [(2 * c * vref + 2**bits) // 2 ** (bits + 1) for c in counts]
    meds = np.array([math.floor(np.median(mvs[max(0, k + 1 - median):k + 1])) for k in range(len(mvs))])
    d, tol = curve_model(mv_table, um_table, meds)
    outside = (meds > mv_table[0]) | (meds < mv_table[-1]) | (d < min_um) | (d > max_um)
    near_edge = (np.abs(d - min_um) <= tol) | (np.abs(d - max_um) <= tol)
    return np.clip(d, min_um, max_um), tol, outside, near_edge


@pytest.mark.parametrize("median,bits,vref", [(7, 10, 5000), (5, 12, 3300), (3, 10, 5000), (1, 12, 3300)])
def test_sharp_update_median_curve_and_window(harness, median, bits, vref):
    rng = np.random.default_rng(median * 100 + bits)
    mv, um = random_curve(rng, 14)
    min_um, max_um = int(um[1] + 5_000), int(um[-2] - 7_000)
    full = 2**bits
    slow = (full * (0.45 + 0.4 * np.sin(np.linspace(0, 9, 1200)))).astype(int)
    counts = np.clip(slow + rng.integers(-full // 40, full // 40, slow.size), 0, full - 1)
    spikes = rng.random(counts.size) < 0.05
    counts[spikes] = rng.choice([0, full - 1], spikes.sum())    # dropouts and saturations
    out = ints(run(harness, [sharp_cfg_line(mv, um, min_um, max_um, median, bits, vref),
                             *(f"sharp_update {c}" for c in counts)])[1:])
    flag, distance = out.T
    want, tol, outside, near_edge = sharp_model(counts, mv, um, min_um, max_um, median, bits, vref)
    assert np.all(np.abs(distance - want) <= tol), np.max(np.abs(distance - want) - tol)
    assert np.all((distance >= min_um) & (distance <= max_um))
    decided = ~near_edge
    assert np.array_equal(flag[decided], outside[decided].astype(int))
    assert 50 < outside[decided].sum() < decided.sum() - 50      # both kinds of readings were seen


def test_sharp_readings_beyond_the_curve_are_out_of_range(harness):
    """With the window as wide as the curve, only the calibrated span tells a reading out of range."""
    mv, um = np.array([2800, 1500, 400]), np.array([150_000, 400_000, 1_500_000])
    counts = [574, 573, 82, 81, 1023, 0]                   # 2803, 2798, 400, 396, 4995, 0 mV
    replies = []
    for c in counts:                                       # one sample each, from a fresh filter
        replies += run(harness, [sharp_cfg_line(mv, um, 150_000, 1_500_000, 1, 10, 5000), f"sharp_update {c}"])[1:]
    out = ints(replies)
    want_mv = [(2 * c * 5000 + 1024) // 2048 for c in counts]
    assert want_mv == [2803, 2798, 400, 396, 4995, 0]
    assert out[:, 0].tolist() == [1, 0, 0, 1, 1, 1]
    assert out[0, 1] == out[4, 1] == 150_000 and out[2, 1] == out[3, 1] == out[5, 1] == 1_500_000


def test_sharp_median_rejects_single_spikes(harness):
    mv, um = np.array([2800, 1500, 400]), np.array([150_000, 400_000, 1_500_000])
    counts = [307] * 5 + [0, 307, 307, 1023, 307, 307, 0, 307] * 4      # 1499 mV with lone spikes
    out = ints(run(harness, [sharp_cfg_line(mv, um, 0, 2_000_000, 5, 10, 5000),
                             *(f"sharp_update {c}" for c in counts)])[1:])
    want, tol = curve_model(mv, um, [1499])
    assert np.all(out[:, 0] == 0) and len(set(out[:, 1])) == 1 and abs(out[0, 1] - want[0]) <= tol[0]
    flat = ints(run(harness, [sharp_cfg_line(mv, um, 0, 2_000_000, 1, 10, 5000),
                              *(f"sharp_update {c}" for c in counts)])[1:])
    assert len(set(flat[:, 1])) > 1                             # without the median the spikes show


# ---- measure ------------------------------------------------------------------------------------------

def measure_cfg_line(mode=0, wall_um=1_000_000, um_per_step_q16=4_096_000, accel_q8=153_252, axis=0,
                     k1_q16=1165, k2_q16=5174, ts_us=2000, bias=0) -> str:
    return f"measure_cfg {mode} {wall_um} {um_per_step_q16} {accel_q8} {axis} {k1_q16} {k2_q16} {ts_us} {bias}"


def round_half_up(x: Fraction) -> int:
    return math.floor(x + Fraction(1, 2))


def test_odometry_is_exact(harness):
    rng = np.random.default_rng(1)
    cases = [(s, q) for q in (4_096_000, 1, 2**23 - 1, 65_536 * 100 + 3, *rng.integers(1, 2**23, 5))
             for s in (0, 1, -1, 2**24, -2**24, *rng.integers(-2**24, 2**24, 60))]
    commands = []
    for s, q in cases:
        commands += [measure_cfg_line(mode=1, um_per_step_q16=q), f"measure_odometry {s}",
                     f"measure_update 0 {s} 0 0 0"]
    out = run(harness, commands)
    for k, (s, q) in enumerate(cases):
        want = round_half_up(Fraction(int(s) * int(q), 65536))
        assert int(out[3 * k + 1][0]) == want == int(out[3 * k + 2][0]), (s, q)
    sat = run(harness, [measure_cfg_line(um_per_step_q16=2**30), f"measure_odometry {2**31 - 1}",
                        f"measure_odometry {-2**31}"])
    assert [int(sat[1][0]), int(sat[2][0])] == [INT32_MAX, -INT32_MAX]


def test_range_y_is_the_wall_less_the_distance(harness):
    rng = np.random.default_rng(2)
    pairs = rng.integers(-2**29, 2**29, (100, 2))
    commands = []
    for wall, r in pairs:
        commands += [measure_cfg_line(mode=0, wall_um=wall), f"measure_range {r}", f"measure_update {r} 99 1 2 3"]
    out = run(harness, commands)
    for k, (wall, r) in enumerate(pairs):
        assert int(out[3 * k + 1][0]) == wall - r == int(out[3 * k + 2][0])


def test_um_to_q_rounds_and_saturates(harness):
    rng = np.random.default_rng(3)
    cases = [(int(u), int(f)) for f in range(32) for u in (0, 1, -1, 500_000, -1_234_567, 2**31 - 1, -2**31,
                                                          *rng.integers(-2**31, 2**31, 40),
                                                          *rng.integers(-10**7, 10**7, 40))]
    out = run(harness, [f"um_to_q {u} {f}" for u, f in cases])
    exactly_right = 0
    for (u, f), (got,) in zip(cases, out):
        exact = Fraction(u * 2**f, 10**6)
        want = max(-INT32_MAX, min(INT32_MAX, round_half_up(exact)))
        # the Q50 constant's 1.4e-10 relative error may move a value this close to a tie (measure.c):
        # under 0.3 LSB below 2^31, under 0.003 LSB below 2^24
        close = abs(exact - math.floor(exact) - Fraction(1, 2)) <= abs(exact) * Fraction(14, 10**11)
        if abs(exact) < 2**31 and close:
            assert abs(int(got) - want) <= 1, (u, f)
        else:
            assert int(got) == want, (u, f, got, want)
            exactly_right += 1
    assert exactly_right > 0.9 * len(cases)


FUSED = dict(accel_q8=153_252, k1_q16=1165, k2_q16=5174, ts_us=2000, bias=-37)  # 2 g; w = 2 pi rad/s, zeta 0.71


def fused_model(y: np.ndarray, d: np.ndarray, c: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The filter of measure.c in floating point (um, um/s), and its state's velocity and acceleration."""
    ts, k1, k2 = c["ts_us"] * 1e-6, c["k1_q16"] / 65536, c["k2_q16"] / 65536
    a_all = d * c["accel_q8"] / 256
    p, v, ps, vs = float(y[0]), 0.0, [float(y[0])], [0.0]
    for yk, a in zip(y[1:], a_all[1:]):
        p += ts * (v + a * ts / 2)
        v += a * ts
        e = yk - p
        p += k1 * e
        v += k2 * e
        ps.append(p)
        vs.append(v)
    return np.array(ps), np.array(vs), a_all


def fused_bound(vs: np.ndarray, a: np.ndarray, c: dict) -> np.ndarray:
    """How far the C's p may be from the model's: each period's roundings (measure.c) propagated
    through the error dynamics d' = M d + n, |d_N| <= sum |M^(N-j)| n_j."""
    ts, k1, k2 = c["ts_us"] * 1e-6, c["k1_q16"] / 65536, c["k2_q16"] / 65536
    lsb = 1 / 256
    pred_p = 0.5 * lsb + ts * 0.5 * lsb + np.abs(vs) * ts * TS_PPM        # v ts rounding, dv halving, ts's ppm
    pred_v = 0.5 * lsb + 0.5 * ts + np.abs(a) * ts * TS_PPM               # dv rounding, a rounding, ts's ppm
    n_p = (1 - k1) * pred_p + 0.5 * lsb                                   # + the k1 e rounding
    n_v = pred_v + k2 * pred_p + 0.5 * lsb                                # + the k2 e rounding
    m = np.array([[1 - k1, (1 - k1) * ts], [-k2, 1 - k2 * ts]])
    powers = [np.eye(2)]
    for _ in range(len(vs)):
        powers.append(m @ powers[-1])
    g_p = np.abs(np.array([pw[0, 0] for pw in powers]))
    g_v = np.abs(np.array([pw[0, 1] for pw in powers]))
    return np.convolve(g_p, n_p)[:len(vs)] + np.convolve(g_v, n_v)[:len(vs)]


def run_fused(harness, y_range: np.ndarray, d: np.ndarray, c: dict, wall: int = 1_000_000) -> np.ndarray:
    counts = d + c["bias"]
    commands = [measure_cfg_line(mode=2, wall_um=wall, axis=1, **c)]
    commands += [f"measure_update {wall - yk} 0 {-999} {ck} {999}" for yk, ck in zip(y_range, counts)]
    return ints(run(harness, commands)[1:])[:, 0]


def test_fused_filter_matches_the_float_filter(harness):
    rng = np.random.default_rng(7)
    c = FUSED
    t = np.arange(2500) * c["ts_us"] * 1e-6
    x = 200_000 * np.sin(np.pi * t) + 10_000 * np.sin(6 * np.pi * t)                          # um
    a = -200_000 * np.pi**2 * np.sin(np.pi * t) - 10_000 * (6 * np.pi) ** 2 * np.sin(6 * np.pi * t)
    d = np.round(a * 256 / c["accel_q8"]).astype(np.int64) + rng.integers(-4, 5, t.size)      # IMU counts
    y_range = np.round(x + rng.normal(0, 3_000, t.size)).astype(np.int64)                    # 3 mm noise
    y = run_fused(harness, y_range, d, c)
    p, vs, a_model = fused_model(y_range.astype(float), d.astype(float), c)
    bound = fused_bound(vs, a_model, c)
    assert y[0] == y_range[0]                                        # the first call: p = the range's y
    err = np.abs(y - p)
    assert np.all(err <= 0.5 + bound + 1e-6), (int(np.argmax(err - bound)), err.max(), bound.max())
    assert bound.max() < 20                                          # a bound that says something (um)
    settled = slice(1000, None)
    assert np.std(y[settled] - x[settled]) < 0.3 * np.std(y_range[settled] - x[settled])   # it filters


def test_fused_filter_settles_on_a_range_step(harness):
    c = FUSED
    n = 3000
    y_range = np.where(np.arange(n) < 10, 0, 100_000)
    d = np.zeros(n, dtype=np.int64)                                   # standing still as the IMU sees it
    y = run_fused(harness, y_range, d, c)
    p, vs, a_model = fused_model(y_range.astype(float), d.astype(float), c)
    assert np.all(np.abs(y - p) <= 0.5 + fused_bound(vs, a_model, c) + 1e-6)
    assert np.all(np.abs(y[-500:] - 100_000) <= 1)                  # settled, no dead band beyond 1 um


def test_fused_filter_offset_of_an_accelerometer_bias(harness):
    """A constant acceleration b (a bias the boot average missed) against a still range leaves the
    steady-state offset (1 - k1) b / w^2 with w^2 = k2 / ts: the gains' units of measure.h."""
    c = FUSED
    n, delta = 8000, 40                                              # 40 counts = 0.024 m/s^2
    y_range, d = np.full(n, 250_000), np.full(n, delta)
    y = run_fused(harness, y_range, d, c)
    ts, k1, k2 = c["ts_us"] * 1e-6, c["k1_q16"] / 65536, c["k2_q16"] / 65536
    b = delta * c["accel_q8"] / 256
    offset = (1 - k1) * b * ts / k2
    assert 500 < offset < 700
    _, vs, a_model = fused_model(y_range.astype(float), d.astype(float), c)
    bound = fused_bound(vs, a_model, c)
    assert np.all(np.abs(y[-1000:] - (250_000 + offset)) <= 0.5 + bound[-1000:] + 1e-3)


def test_measure_dispatches_on_the_mode(harness):
    cfg = dict(wall_um=900_000, um_per_step_q16=4_096_000)
    out = run(harness, [measure_cfg_line(mode=0, **cfg), "measure_update 123456 1000 5 5 5",
                        measure_cfg_line(mode=1, **cfg), "measure_update 123456 1000 5 5 5",
                        measure_cfg_line(mode=2, **cfg), "measure_update 123456 1000 5 5 5"])
    assert [int(out[k][0]) for k in (1, 3, 5)] == [900_000 - 123456, 62_500, 900_000 - 123456]


# ---- mpu6050 -----------------------------------------------------------------------------------------

def run_mpu(harness, kind: str, cfg=(3, 1, 2, 9)) -> tuple[int, list[int], list[tuple[str, int, int]]]:
    (reply,) = run(harness, [f"mpu {kind} " + " ".join(map(str, cfg))])
    regs_at, log_at = reply.index("regs"), reply.index("log")
    log = [(k, int(r, 16), int(n)) for k, r, n in (e.split(":") for e in reply[log_at + 1:])]
    return int(reply[0]), [int(v) for v in reply[regs_at + 1:log_at]], log


@pytest.mark.parametrize("cfg", [(3, 1, 2, 9), (0, 0, 0, 0), (6, 3, 3, 255), (15, 7, 6, 4)])
def test_mpu6050_init_wakes_configures_and_checks_the_part(harness, cfg):
    dlpf, accel_fs, gyro_fs, div = cfg
    rc, regs, log = run_mpu(harness, "ok", cfg)
    assert rc == 0
    # PWR_MGMT_1, SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG (each value masked to its field)
    assert regs == [0x01, div, dlpf & 7, (gyro_fs & 3) << 3, (accel_fs & 3) << 3]
    assert log[0] == ("R", 0x75, 1)                                  # WHO_AM_I before anything else
    writes = [r for k, r, _ in log if k == "W"]
    assert writes[0] == 0x6B and sorted(writes) == [0x19, 0x1A, 0x1B, 0x1C, 0x6B]   # woken first
    last_write = max(i for i, (k, _, _) in enumerate(log) if k == "W")
    assert sorted(r for k, r, _ in log[last_write + 1:] if k == "R") == sorted(writes)   # all read back


def test_mpu6050_absent_is_reported_without_a_write(harness):
    rc, regs, log = run_mpu(harness, "absent")
    assert rc == MPU6050_ABSENT and log == [] and regs[0] == 0x40       # still asleep, untouched


def test_mpu6050_of_another_identity_is_left_alone(harness):
    rc, regs, log = run_mpu(harness, "wrong_id")
    assert rc == MPU6050_WRONG_ID and log == [("R", 0x75, 1)] and regs[0] == 0x40


def test_mpu6050_that_does_not_keep_its_configuration(harness):
    rc, regs, _ = run_mpu(harness, "forgetful", (3, 2, 1, 9))
    assert rc == MPU6050_WRONG_ID and regs[4] == 0                    # ACCEL_CONFIG dropped the write


def test_mpu6050_bus_error_is_passed_on(harness):
    rc, _, log = run_mpu(harness, "stuck")
    assert rc == ROBOT_I2C_TIMEOUT and log == []


def test_mpu6050_burst_decodes_big_endian_samples(harness):
    rng = np.random.default_rng(11)
    blocks = [bytes([0x80, 0, 0x7F, 0xFF, 0xFF, 0xFF, 0, 1, 0xC0, 0, 0x12, 0x34, 0x80, 1]),
              *(bytes(rng.integers(0, 256, 14).tolist()) for _ in range(30))]
    out = run(harness, ["mpu_burst " + " ".join(map(str, b)) for b in blocks])
    for block, reply in zip(blocks, out):
        rc, busy, reg, length, *sample = map(int, reply)
        assert (rc, busy, reg, length) == (0, 3, 0x3B, 14)           # one started read of the 14 bytes
        assert tuple(sample) == struct.unpack(">7h", block)          # accel x y z, temp, gyro x y z


# ---- the ATmega328P ------------------------------------------------------------------------------------

def bench_lines(text: str) -> tuple[list[str], dict[str, list[int]]]:
    results, cycles = [], {}
    for line in (ANSI.sub("", ln).strip().removesuffix(".") for ln in text.splitlines()):
        if line.startswith("R "):
            results.append(line)
        elif line.startswith("C "):
            _, name, value = line.split()
            cycles.setdefault(name, []).append(int(value))
    return results, cycles


@pytest.mark.emulator
def test_avr_computes_the_host_results_within_the_cycle_budget(harness, board_dir, tmp_path):
    elf = tmp_path / "robot_drivers_test.elf"
    compile_c([*TARGETS["avr"], *CFLAGS, f"-I{APP}", f"-I{board_dir}", *_sources(), "-o", str(elf)])
    text = emulators.run_simavr(elf, timeout_s=60)
    assert "DONE" in ANSI.sub("", text), text[-500:]
    avr_results, cycles = bench_lines(text)
    host = subprocess.run([str(harness)], input="bench\n", capture_output=True, text=True, timeout=60)
    host_results, _ = bench_lines(host.stdout)
    assert len(host_results) == 22 and avr_results == host_results
    assert host_results[0].split()[2:] == ["-12345", "65535", "-2000000000", "32767", "40000", "123456789"]
    per_period = {"stepper_profile_update", "stepper_profile_interval", "stepper_profile_brake", "sharp_update",
                  "measure_update_fused", "measure_update_odometry", "measure_update_range", "measure_um_to_q",
                  "mpu6050_decode"}
    assert set(cycles) == per_period
    worst = {name: max(v) for name, v in cycles.items()}
    assert all(c <= AVR_CYCLE_BUDGET for c in worst.values()), worst
    print("AVR cycles, worst of the scenario:", worst)
