"""The on-board reference (firmware/apps/patrol_robot/reference.c with the generated robot_config.h and
robot_tables.c, codegen/robot.py) held to the float reference (codegen.reference.make_reference) over
every period: on the host with the strict flags, and on the AVR for its flash and its cycles.

The bounds are the mathematics of each encoding, not measured figures: for the spline the clamped cubic
spline's interpolation error (Hall & Meyer 1976: |f - s| <= 5/384 h^4 |f''''|, |f' - s'| <= 1/24 h^3
|f''''|, |f'' - s''| <= 3/8 h^2 |f''''|) plus the rounding of its integers; for the sine the quarter-wave
table's interpolation and rounding, the amplitudes' and the phase's rounding.
"""

import ctypes
import json
import math
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from codegen import pipeline
from codegen.cli import main
from codegen.compiler import CFLAGS, gcc
from codegen.config import load_config, parse_config, parse_toml
from codegen.errors import ConfigError
from codegen.reference import make_reference
from codegen.robot import design_config, robot_files

from conftest import EXAMPLES, ROOT

APP = ROOT / "firmware" / "apps" / "patrol_robot"
EXAMPLE = EXAMPLES / "patrol_robot.toml"
CHAOTIC = '''[channel.reference]
kind = "chaotic"                   # y11 of (49), Grunwald-Letnikov, time_scale 30, peak 0.5 m
amplitude = 0.5
'''
REFERENCES = {   # name: (the reference table, duration)
    "example1": (None, None),
    "sine": ('[channel.reference]\nkind = "sine"\namplitude = 0.3\nfrequency = 2.0\nphase = 0.4\noffset = 0.05\n',
             4.0),
    "step": ('[channel.reference]\nkind = "step"\namplitude = 0.4\ntime = 1.0007\npole = 5.0\n', 6.0),
    "constant": ('[channel.reference]\nkind = "constant"\nvalue = 0.123456\n', 2.0),
}
AVR_CFLAGS = [*CFLAGS, "-mmcu=atmega328p", "-Os"]


def _config_text(name: str) -> str:
    text = EXAMPLE.read_text()
    table, duration = REFERENCES[name]
    if table is not None:
        assert CHAOTIC in text
        text = text.replace(CHAOTIC, table).replace("duration = 30.0", f"duration = {duration}")
    return text


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """name -> (the design config, the generate output directory, the robot report), generated on demand."""
    cache = {}

    def get(name):
        if name not in cache:
            tmp = tmp_path_factory.mktemp(name)
            (tmp / "design.toml").write_text(_config_text(name))
            config = design_config(load_config(tmp / "design.toml"))
            out = pipeline.generate(config, tmp / "gen")
            assert out.robot is not None and set(out.files) >= {"robot_config.h", "robot_tables.c"}
            cache[name] = (config, tmp / "gen", out.robot)
        return cache[name]
    return get


def _run_on_host(gen: Path, periods: int) -> np.ndarray:
    """reference_eval(k) for k = 0 .. periods, compiled with the strict flags, as integers."""
    lib = gen / "libreference.so"
    gcc(["-O2", "-shared", "-fPIC", f"-I{gen}", f"-I{APP}", str(APP / "reference.c"), str(gen / "robot_tables.c"),
         "-o", str(lib)], "reference.c")
    n = int(_macro(gen, "ROBOT_REF_N"))
    c = ctypes.CDLL(str(lib))
    c.reference_eval.argtypes = [ctypes.c_uint32, ctypes.POINTER(ctypes.c_int32)]
    out = (ctypes.c_int32 * n)()
    values = np.zeros((periods + 1, n), dtype=np.int64)
    for k in range(periods + 1):
        c.reference_eval(k, out)
        values[k] = out[:]
    return values


def _macro(gen: Path, name: str) -> str:
    for line in (gen / "robot_config.h").read_text().splitlines():
        parts = line.split()
        if parts[:2] == ["#define", name]:
            return parts[2].rstrip("u").strip("()")
    raise AssertionError(f"{name} not in robot_config.h")


def _fracs(gen: Path, n: int) -> np.ndarray:
    return np.array([int(_macro(gen, f"ROBOT_REF_FRAC_{j}")) for j in range(n)])


def _float_reference(config):
    channel = config.channels[0]
    periods = round(config.duration / config.robot.ts)
    return make_reference(channel.reference, channel.order, config.robot.ts, periods)


def _c_errors(name, generated):
    config, gen, report = generated(name)
    samples = _float_reference(config)
    periods = len(samples) - 1
    values = _run_on_host(gen, periods + 3)
    real = values * 2.0 ** -_fracs(gen, samples.shape[1])
    return config, gen, report, samples, values, np.max(np.abs(real[: periods + 1] - samples), axis=0)


def _spline_bound(report, samples, fracs) -> np.ndarray:
    """Hall-Meyer with max |r''''| of the float reference over the table (its second differences of r''),
    plus the rounding of every integer of reference.c (the value V to 2^-value_frac, d = V_i+1 - V_i exact,
    M to 2^-m_frac, each weight to half an LSB of at least 2^13 of them, half an LSB of every shift);
    after the table's end the hold, within the tolerance by construction."""
    ts, h = report["ts"], report["h"]
    start, hold = report["start_period"], report["hold_period"]
    r4 = np.max(np.abs(np.diff(samples[start: hold + 1, 2], 2))) / ts ** 2
    lsb_v, lsb_m, lsb_out = 2.0 ** -report["value_frac"], 2.0 ** -report["m_frac"], 2.0 ** -fracs
    r1_max, m_max = np.max(np.abs(samples[:, 1])), np.max(np.abs(samples[:, 2]))
    cubic, slope = h * h / 6 * 0.77, h / 2 * 2 / 3 * 2      # max of |c(a)| + |c(b)|, of |s(a)| + |s(b)|, times h
    weight = 2.0 ** -14                                     # a weight's rounding, relative to its bound
    bound = np.array([
        5 / 384 * h ** 4 * r4 + 1.5 * lsb_v + weight * h * r1_max + cubic * (lsb_m + weight * m_max),
        h ** 3 / 24 * r4 + lsb_v / h + weight * r1_max + slope * (lsb_m + weight * m_max) + lsb_v / h * 2.0 ** -13,
        3 / 8 * h ** 2 * r4 + lsb_m + weight * 2 * m_max,
    ]) + 0.5 * lsb_out
    if hold < report["periods"]:
        bound = np.maximum(bound, report["tolerance"] * np.max(np.abs(samples), axis=0) + lsb_out)
    return bound


@pytest.mark.parametrize("name", ["example1", "step"])
def test_spline_matches_the_float_reference_within_its_bound(name, generated):
    config, gen, report, samples, values, c_err = _c_errors(name, generated)
    fracs = _fracs(gen, samples.shape[1])
    assert report["kind"] == "spline"
    assert np.all(c_err <= np.array(report["max_err"]) * (1 + 1e-12)), (c_err, report["max_err"])
    bound = _spline_bound(report, samples, fracs)
    assert np.all(np.array(report["max_err"]) <= bound), (report["max_err"], bound)
    assert report["bytes"] <= report["budget"]
    periods = report["periods"]
    assert np.array_equal(values[periods + 1], np.r_[values[periods, 0], 0, 0])       # after the end: held
    assert np.array_equal(values[periods + 3], values[periods + 1])
    if name == "example1":
        # Example 1 fills the budget: the table runs to the end and its P is the smallest whose table fits
        # [robot] reference_bytes (P - 1 does not), its flash per knot d and M, a base per block, the phases.
        p, budget = report["periods_per_knot"], report["budget"]
        assert budget == config.robot.reference_bytes and report["hold_period"] == periods

        def knots(p):
            return (periods - report["start_period"]) // p + 2

        def table_bytes(p):
            return 4 * knots(p) + 4 * -(-knots(p) // 16) + 6 * (p + 1)
        assert report["knots"] == knots(p) and report["bytes"] == table_bytes(p) <= budget < table_bytes(p - 1)
        assert report["h"] == pytest.approx(p * config.robot.ts, rel=1e-12)
        # At h ~ 32 ms (4 KB) the bound gives r 0.2 %, r' 1 %, r'' 5 % of max |r^(j)| with room, and so the
        # report; the default budget's coarser knots keep r and r' within those.
        peak = np.max(np.abs(samples), axis=0)
        assert np.all(bound[:2] / peak[:2] <= [2e-3, 1e-2]), bound / peak
        layout = json.loads((gen / "layout.json").read_text())
        _, fine = robot_files(replace(config, robot=replace(config.robot, reference_bytes=4096)), layout)
        fine_bound = _spline_bound(fine, samples, fracs)
        assert np.all(np.array(fine["max_err"]) <= fine_bound), (fine["max_err"], fine_bound)
        assert np.all(fine_bound / peak <= [2e-3, 1e-2, 5e-2]), fine_bound / peak
    else:
        start = report["start_period"]
        assert start == math.ceil(1.0007 / config.robot.ts) and not values[:start].any()     # 0 before the step
        assert report["hold_period"] < periods                                 # settled: the table ends early


def test_sine_matches_the_float_reference_within_its_bound(generated):
    config, gen, report, samples, values, c_err = _c_errors("sine", generated)
    ref, ts = config.channels[0].reference, config.robot.ts
    assert report["kind"] == "sine"
    assert np.all(c_err <= np.array(report["max_err"]) * (1 + 1e-12))
    fracs = _fracs(gen, samples.shape[1])
    periods = report["periods"]
    turn = 2 * math.pi
    phase = turn * (periods * 0.5 + 0.5 + 2 ** 8) / 2 ** 32       # dphase and phase0 rounding, the 8 bits dropped
    table = (math.pi / 2 / 256) ** 2 / 8 + 2 * 0.5 / 32768        # interpolation, entries and interpolation rounded
    amplitude = 0.5 / 2 ** 14                                     # A w^j in [2^14, 2^15) before rounding
    scale = np.abs(ref.amplitude) * ref.frequency ** np.arange(samples.shape[1])
    bound = scale * (phase + table + amplitude) + 2.0 ** -fracs + np.r_[2.0 ** -fracs[0], 0, 0]
    assert np.all(np.array(report["max_err"]) <= bound), (report["max_err"], bound)
    assert np.array_equal(values[periods + 2], np.r_[values[periods, 0], 0, 0])


def test_constant_is_its_value_in_the_controllers_format(generated):
    config, gen, report, samples, values, c_err = _c_errors("constant", generated)
    frac = _fracs(gen, 1)[0]
    assert report["kind"] == "constant" and report["bytes"] == 0
    assert c_err[0] <= 2.0 ** -(frac + 1) and not values[:, 1:].any()
    assert np.all(values[:, 0] == values[0, 0])


def _avr_object(gen: Path, source: Path, tmp: Path) -> dict[str, int]:
    """avr-gcc -mmcu=atmega328p -Os with the strict flags; the object's section sizes (avr-size -A)."""
    obj = tmp / (source.stem + ".o")
    proc = subprocess.run(["avr-gcc", *AVR_CFLAGS, f"-I{gen}", f"-I{APP}", "-c", str(source), "-o", str(obj)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    sizes = subprocess.run(["avr-size", "-A", str(obj)], capture_output=True, text=True, check=True).stdout
    return {p[0]: int(p[1]) for p in (line.split() for line in sizes.splitlines()) if len(p) >= 2 and p[1].isdigit()}


needs_avr = pytest.mark.skipif(shutil.which("avr-gcc") is None, reason="avr-gcc is not installed")


@needs_avr
@pytest.mark.parametrize("name", list(REFERENCES))
def test_the_tables_are_in_avr_flash_within_the_budget(name, generated, tmp_path):
    config, gen, report = generated(name)
    tables = _avr_object(gen, gen / "robot_tables.c", tmp_path)
    code = _avr_object(gen, APP / "reference.c", tmp_path)
    calibration = 6 * len(config.robot.rangefinder.calibration)          # uint16 mV + int32 um per point
    assert tables.get(".progmem.data", 0) == report["bytes"] + calibration
    assert report["bytes"] <= config.robot.reference_bytes
    for sizes in (tables, code):                                         # nothing in the 2 KB of RAM
        assert sizes.get(".data", 0) == 0 and sizes.get(".bss", 0) == 0


@needs_avr
@pytest.mark.emulator
@pytest.mark.parametrize("name", ["example1", "sine", "step"])
def test_reference_eval_costs_under_2000_avr_cycles(name, generated, tmp_path):
    """Every period of the reference timed in simavr (cycle-accurate): the aim is under 2,000 cycles of the
    40,000 of a 2.5 ms period (the controller's step takes ~19,000)."""
    from hil.emulators import run_simavr
    _, gen, _ = generated(name)
    elf = tmp_path / "cycles.elf"
    sources = [ROOT / "tests" / "c" / "reference_cycles_avr.c", APP / "reference.c", gen / "robot_tables.c",
               ROOT / "firmware" / "boards" / "atmega328p" / "hal_atmega328p.c"]
    proc = subprocess.run(["avr-gcc", *AVR_CFLAGS, "-DF_CPU=16000000UL", f"-I{gen}", f"-I{APP}",
                           f"-I{ROOT / 'firmware' / 'core'}", *map(str, sources), "-o", str(elf)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    words = run_simavr(elf, timeout_s=60).split("cycles max ")[1].split()
    worst, mean = int(words[0]), int(words[2])
    assert 0 < mean <= worst < 2000, (worst, mean)


# ---------------------------------------------------------------- what robot_files refuses

def test_robot_files_refuses_what_the_robot_cannot_run(generated):
    config, gen, _ = generated("example1")
    layout = json.loads((gen / "layout.json").read_text())

    def refused(cfg, lay=layout):
        with pytest.raises(ConfigError) as err:
            robot_files(cfg, lay)
        return err.value.key

    assert refused(replace(config, channels=config.channels * 2)) == "channel"
    assert refused(config, {**layout, "numeric": "float"}) == "--numeric"
    assert refused(config, {**layout, "ts": 0.001}) == "robot.ts"             # a controller at 1 ms
    robot = config.robot
    speed = float(np.max(np.abs(_float_reference(config)[:, 1])))            # the reference's top speed, m/s
    short = math.floor(speed / robot.metres_per_microstep)                   # microsteps/s just short of it
    assert refused(replace(config, robot=replace(robot, max_step_rate=short))) == "robot.max_step_rate"
    robot_files(replace(config, robot=replace(robot, max_step_rate=short + 1)), layout)     # just beyond: runs
    assert refused(replace(config, robot=replace(robot, max_acceleration=3.0))) == "robot.max_acceleration"
    wall = replace(robot.rangefinder, wall_distance=0.6)                      # the wall 0.1 m away at r = 0.5
    assert refused(replace(config, robot=replace(robot, rangefinder=wall))) == "robot.rangefinder.wall_distance"
    assert refused(replace(config, robot=replace(robot, reference_bytes=64))) == "robot.reference_bytes"


def test_a_larger_budget_gives_a_finer_table_and_smaller_errors(generated):
    config, gen, report = generated("example1")
    layout = json.loads((gen / "layout.json").read_text())
    _, finer = robot_files(replace(config, robot=replace(config.robot, reference_bytes=8192)), layout)
    assert finer["periods_per_knot"] < report["periods_per_knot"] and finer["bytes"] <= 8192
    assert np.all(np.array(finer["max_err"]) < np.array(report["max_err"]))


def test_a_tolerance_met_takes_the_coarsest_table_that_meets_it(generated):
    """At a budget of 4 KB, where the step's finest table meets the default tolerance (at 2 KB it does not)."""
    config, gen, _ = generated("step")
    layout = json.loads((gen / "layout.json").read_text())
    robot = replace(config.robot, reference_bytes=4096)
    _, report = robot_files(replace(config, robot=robot), layout)
    assert max(report["max_err_rel"]) <= report["tolerance"]
    _, coarser = robot_files(replace(config, robot=replace(robot, reference_tolerance=1e-2)), layout)
    assert coarser["periods_per_knot"] > report["periods_per_knot"] and coarser["bytes"] < report["bytes"]
    assert max(coarser["max_err_rel"]) <= 1e-2


def test_it3gen_generate_writes_the_robot_files_and_reports_the_table(generated, tmp_path, capsys):
    """The example as it is: the table of the robot's ts and budget (the report of
    test_spline_matches_the_float_reference_within_its_bound[example1])."""
    _, _, report = generated("example1")
    capsys.readouterr()
    assert main(["generate", str(EXAMPLE), "--out", str(tmp_path / "gen")]) == 0
    out = capsys.readouterr().out
    assert "robot_config.h, robot_tables.c" in out
    line = next(line for line in out.splitlines() if line.startswith("robot reference: "))
    config = load_config(EXAMPLE)
    robot = config.robot
    assert f"spline of {report['knots']} knots every {report['periods_per_knot']} periods" in line
    assert f"{report['bytes']:,} bytes of {robot.reference_bytes:,}" in line and "r''" in line
    ts_us = f"#define ROBOT_TS_US                   {round(robot.ts * 1e6)}u"
    assert ts_us in (tmp_path / "gen" / "robot_config.h").read_text()
    layout = json.loads((tmp_path / "gen" / "layout.json").read_text())
    assert layout["ts"] == robot.ts != config.ts                              # the robot's controller


def test_a_controller_not_the_robots_comes_without_robot_files(tmp_path):
    """verify, build and hil generate at the design's own ts: no robot files for a 1 ms controller."""
    config = parse_config(parse_toml(EXAMPLE.read_text().replace("duration = 30.0", "duration = 1.0")))
    out = pipeline.generate(config, tmp_path / "gen")
    assert out.robot is None and "robot_config.h" not in out.files


def test_a_table_beyond_65535_periods_counts_them_in_32_bits(generated, tmp_path):
    """70,000 periods of the robot's ts (175 s at 2.5 ms) in a 4 KB table (2 KB holds none of them):
    reference.c's 32-bit span (its 16-bit one serves the examples); on the host within the report, on the
    AVR it compiles."""
    config, gen, _ = generated("example1")
    layout = json.loads((gen / "layout.json").read_text())
    duration = round(70_000 * config.robot.ts, 9)
    (tmp_path / "design.toml").write_text(EXAMPLE.read_text().replace("duration = 30.0", f"duration = {duration!r}"))
    long_config = design_config(load_config(tmp_path / "design.toml"))
    long_config = replace(long_config, robot=replace(long_config.robot, reference_bytes=4096))
    files, report = robot_files(long_config, layout)
    assert report["kind"] == "spline" and report["hold_period"] - report["start_period"] > 0xFFFF
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    samples = _float_reference(long_config)
    values = _run_on_host(tmp_path, report["periods"])
    c_err = np.max(np.abs(values * 2.0 ** -_fracs(tmp_path, 3) - samples), axis=0)
    assert np.all(c_err <= np.array(report["max_err"]) * (1 + 1e-12))
    assert np.all(np.array(report["max_err"]) <= _spline_bound(report, samples, _fracs(tmp_path, 3)))
    if shutil.which("avr-gcc"):
        _avr_object(tmp_path, APP / "reference.c", tmp_path)
