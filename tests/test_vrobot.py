"""The virtual robot (hil/vrobot/, codegen/virtual_robot.py) seen from a firmware's side.

A small probe firmware (tests/c/vrobot_probe.c, built here with avr-gcc in a few variants) pulses
the steppers at a known rate, talks to the MPU6050, reads both rangefinders and prints what it
sees on the UART, keeping a robot_status like the patrol robot's.  The runs are shared by the
tests of a module-scoped fixture each; every expectation is computed from the robot's numbers
below through the models hil/vrobot documents, never copied from a run.
"""

from __future__ import annotations

import ctypes
import json
import math
import re
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from codegen import virtual_robot as vr
from codegen.config import load_config
from codegen.errors import ConfigError
from conftest import MINIMAL_CONFIG, ROOT

G = 9.80665
PROBE = ROOT / "tests" / "c" / "vrobot_probe.c"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Werror"]
CALIBRATION = [(2.75, 0.15), (2.5, 0.2), (2.0, 0.3), (1.55, 0.4), (1.25, 0.5), (1.05, 0.6), (0.8, 0.8),
               (0.65, 1.0), (0.55, 1.2), (0.45, 1.5)]      # (volts, metres) of a GP2Y0A02
SUPPLY_V = 5.0
ADC_FULL = 1024                 # the datasheet's ADC scale, counts = Vin * 1024 / AREF (the virtual robot
                                # pre-scales what simavr 1.6 converts with 1023)
GENTLE_HZ, GENTLE_STEPS = 1000, 1000    # the probe's default stepping (0.2 s .. 1.2 s)
FAST_HZ, FAST_STEPS = 10000, 3000


def robot(**virtual) -> SimpleNamespace:
    """A stand-in for config.robot (codegen/config.py's RobotConfig, same names)."""
    v = dict(holding_torque=0.4, rotor_inertia=5.7e-6, pull_out_speed=30.0, motor_damping=0.02, slope=0.0,
             range_noise=0.005, imu_accel_noise=0.02, imu_accel_bias=1.0, imu_gyro_noise=0.001, seed=1)
    v.update(virtual)
    return SimpleNamespace(ts=0.002, wheel_diameter=0.07, steps_per_rev=200, microsteps=16, mass=1.5,
                           rangefinder=SimpleNamespace(wall_distance=1.0, calibration=list(CALIBRATION)),
                           obstacle=SimpleNamespace(distance=0.3), virtual=SimpleNamespace(**v))


def microstep_length(r) -> float:
    return math.pi * r.wheel_diameter / (r.steps_per_rev * r.microsteps)


def slope_lag(r) -> float:
    """How far (m) a robot held on its slope sits behind the commanded position: the load angle at which
    the motors' torque holds m g sin(slope), over the pole pairs, at the wheel."""
    v, radius = r.virtual, r.wheel_diameter / 2
    load = math.asin(r.mass * G * math.sin(math.radians(v.slope)) * radius / (2 * v.holding_torque))
    return load / (r.steps_per_rev / 4) * radius


def volts_at(distance: float) -> float:
    """The rangefinder's noiseless output on its calibration curve."""
    volts, metres = zip(*sorted(CALIBRATION, key=lambda p: p[1]))
    return float(np.interp(distance, metres, volts))


def adc_tolerance(r) -> float:
    """Counts a reading may be off: 4 sigma of the noise, one count of simavr's truncation."""
    return 4 * r.virtual.range_noise * ADC_FULL / SUPPLY_V + 1


def counts(volts: float) -> float:
    return volts * ADC_FULL / SUPPLY_V


@pytest.fixture(scope="module")
def config_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("vrobot-config") / "robot.toml"
    path.write_text(MINIMAL_CONFIG.replace("ts = 0.001", "ts = 0.002"))
    return path


def config_with(config_file: Path, r: SimpleNamespace):
    cfg = load_config(config_file)
    cfg.robot = r
    return cfg


def build_probe(out: Path, **defines) -> Path:
    elf = out / ("probe" + "".join(f"-{k}{v}" for k, v in defines.items()) + ".elf")
    flags = [f"-DPROBE_{k}={v}" for k, v in defines.items()]
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-DF_CPU=16000000UL", "-Os", *STRICT, *flags, str(PROBE),
                    "-o", str(elf)], check=True, timeout=120)
    return elf


@dataclass
class ProbeRun:
    robot: SimpleNamespace
    run: vr.VirtualRun
    boots: list[tuple[int, int, int]]           # (MCUSR, WHO_AM_I or TWI status, ACCEL_CONFIG) per boot
    reports: np.ndarray                         # rows: period steps status ax ay az temp gx gy gz adc0 adc1
    text: str

    def row_at(self, period: int) -> int:
        """The trace row of this firmware period (the first boot's)."""
        return int(np.flatnonzero(self.run.trace["period"] == period)[0])


def probe_run(config_file, out: Path, elf: Path, r, duration: float, faults=()) -> ProbeRun:
    run = vr.run(config_with(config_file, r), elf, duration, list(faults), out, progress=False)
    text = run.uart_path.read_bytes().decode("ascii")
    boot_lines = re.findall(r"^R (\w\w) W (\w\w) C (\w\w)$", text, re.M)
    boots = [(int(a, 16), int(b, 16), int(c, 16)) for a, b, c in boot_lines]
    reports = np.array([[int(v) for v in line.split()[1:]] for line in text.splitlines() if line.startswith("P ")])
    return ProbeRun(r, run, boots, reports, text)


@pytest.fixture(scope="module")
def probes(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("vrobot-probes")
    return {"gentle": build_probe(out, AFS=1),
            "fast": build_probe(out, AFS=2, STEP_HZ=FAST_HZ, STEPS=FAST_STEPS),
            "watchdog": build_probe(out, STEP_HZ=0, WATCHDOG=1)}


FAULT_AT = 2.0


@pytest.fixture(scope="module")
def gentle(config_file, probes, tmp_path_factory) -> ProbeRun:
    """A 5 degree slope uphill, gentle steps (0.2 .. 1.2 s), the sensor faults at FAULT_AT."""
    return probe_run(config_file, tmp_path_factory.mktemp("vrobot-gentle"), probes["gentle"], robot(slope=5.0),
                     2.6, [f"imu@{FAULT_AT}", f"range@{FAULT_AT}", f"obstacle@{FAULT_AT}"])


@pytest.fixture(scope="module")
def fast(config_file, probes, tmp_path_factory) -> ProbeRun:
    """A level floor, the stepping starts at 10 kHz (0.2 .. 0.5 s)."""
    return probe_run(config_file, tmp_path_factory.mktemp("vrobot-fast"), probes["fast"], robot(), 1.5)


# ---------------------------------------------------------------- no emulator

def test_the_plants_c_matches_its_casadi_rhs(config_file, tmp_path):
    cfg = load_config(config_file, ["plant.params.m=2.5", "plant.params.c_v=0.7"])
    plant = vr.plant_of(cfg)
    (tmp_path / "vrobot_plant.c").write_text(vr.plant_source(plant))
    lib_path = tmp_path / "libplant.so"
    subprocess.run(["gcc", "-O2", "-fPIC", "-shared", "-std=c99", str(tmp_path / "vrobot_plant.c"), "-o",
                    str(lib_path)], check=True)
    lib = ctypes.CDLL(str(lib_path))
    m = plant.model
    f = ca.Function("f", [m.x_vector, m.u_vector, m.t], [m.f()])
    gain = ca.Function("g", [m.x_vector, m.u_vector, m.t], [ca.jacobian(m.f(), m.u_vector)])
    rng = np.random.default_rng(3)

    def call(name: str, x, u, t) -> np.ndarray:
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(lib, f"{name}_work")(*[ctypes.byref(s) for s in sizes])
        args = [np.ascontiguousarray(x, dtype=float), np.array([u], dtype=float), np.array([t], dtype=float)]
        out = np.zeros(2)
        arg = (ctypes.c_void_p * max(3, sizes[0].value))(*[a.ctypes.data for a in args])
        res = (ctypes.c_void_p * max(1, sizes[1].value))(out.ctypes.data)
        iw = (ctypes.c_longlong * max(1, sizes[2].value))()
        w = (ctypes.c_double * max(1, sizes[3].value))()
        assert getattr(lib, name)(arg, res, iw, w, 0) == 0
        return out

    for _ in range(20):
        x, u, t = rng.uniform(-1, 1, 2), rng.uniform(-30, 30), rng.uniform(0, 10)
        np.testing.assert_allclose(call("vrobot_plant_rhs", x, u, t), np.array(f(x, u, t)).ravel(), rtol=1e-14,
                                   atol=1e-14)
        # and the stepper_robot's equation (codegen/plants.py) with the overridden m, c_v and the default F_c, v_s
        accel = (u - 0.7 * x[1] - 0.3 * math.tanh(x[1] / 0.01)) / 2.5
        np.testing.assert_allclose(call("vrobot_plant_rhs", x, u, t), [x[1], accel], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(call("vrobot_plant_input_gain", x, u, t), np.array(gain(x, u, t)).ravel(),
                                   rtol=1e-14, atol=1e-14)
    assert call("vrobot_plant_input_gain", np.zeros(2), 0.0, 0.0)[1] == pytest.approx(1 / 2.5)


@pytest.mark.parametrize("text, kind, seconds", [("imu@0", "imu", 0.0), ("steps@1.25", "steps", 1.25),
                                                  ("watchdog@3", "watchdog", 3.0)])
def test_a_fault_is_kind_at_seconds(text, kind, seconds):
    assert vr.parse_fault(text) == vr.Fault(kind, seconds)


@pytest.mark.parametrize("text", ["imu", "gyro@1", "range@", "range@-1", "range@soon", "obstacle@nan",
                                  "watchdog@0"])
def test_a_bad_fault_is_one_line_naming_the_option(text):
    with pytest.raises(ConfigError) as err:
        vr.parse_fault(text)
    assert err.value.key == "--fault" and "\n" not in str(err.value) and repr(text) in str(err.value)


def test_robot_numbers_the_model_cannot_take_are_refused(config_file):
    r = robot()
    r.steps_per_rev = 202
    with pytest.raises(ConfigError, match="multiple of 4") as err:
        vr.robot_params(config_with(config_file, r), vr.plant_of(config_with(config_file, r)))
    assert err.value.key == "robot.steps_per_rev"
    r = robot()
    r.rangefinder.calibration = [(1.0, 0.2), (1.2, 0.5)]
    with pytest.raises(ConfigError) as err:
        vr.robot_params(config_with(config_file, r), vr.plant_of(config_with(config_file, r)))
    assert err.value.key == "robot.rangefinder.calibration"


# ---------------------------------------------------------------- steppers and body

@pytest.mark.emulator
def test_gentle_steps_move_the_body_by_the_microsteps(gentle):
    r, trace, summary = gentle.robot, gentle.run.trace, gentle.run.summary
    expected = GENTLE_STEPS * microstep_length(r)
    assert summary["ended"] == "duration" and summary["lost_microsteps"] == 0
    assert np.all(trace["lost_microsteps"] == 0)
    assert summary["position_commanded"] == pytest.approx(expected, rel=1e-12)
    settled = (trace["t"] > 1.8) & (trace["t"] < FAULT_AT)       # 0.6 s after the last step
    assert slope_lag(r) > microstep_length(r) / 2               # the slope's lag is there to see
    assert np.all(np.abs(trace["position_true"][settled] - (expected - slope_lag(r))) < microstep_length(r) / 100)
    moving = (trace["t"] > 0.5) & (trace["t"] < 1.1)
    speed = GENTLE_HZ * microstep_length(r)
    assert np.mean(trace["velocity_true"][moving]) == pytest.approx(speed, rel=0.01)


@pytest.mark.emulator
def test_the_trace_reads_robot_status_every_period(gentle):
    trace = gentle.run.trace
    period = trace["period"]
    first = int(np.flatnonzero(period == 1)[0])
    p = period[first:]
    assert np.all(np.diff(p) == 1)                              # no period missed
    np.testing.assert_allclose(np.diff(trace["t"][first:]), 0.002, atol=5e-5)
    assert np.array_equal(trace["r_um"][first:], -p)
    assert np.array_equal(trace["u_mN"][first:], 3 * p)
    assert np.array_equal(trace["work_cycles_max"][first:], 7 * p)
    assert np.array_equal(trace["faults"][first:], p % 128)
    assert np.array_equal(trace["misses"][first:], p % 65536)
    assert np.array_equal(trace["state"][first:], p % 5)
    assert np.all(trace["rate"][first:] == GENTLE_HZ)
    # the firmware's count of its pulses, against the robot's count of the steps it saw
    commanded = trace["position_commanded"] / microstep_length(gentle.robot)   # the plant starts at 0
    np.testing.assert_allclose(commanded[first:], trace["y_um"][first:], atol=1.0)
    assert trace["y_um"][-1] == GENTLE_STEPS
    assert np.all(trace["motor_enabled"][first:] == 1)


@pytest.mark.emulator
def test_a_start_far_beyond_pull_in_loses_steps_and_counts_them(fast):
    r, trace, summary = fast.robot, fast.run.trace, fast.run.summary
    per_cycle = 4 * r.microsteps                                 # an electrical cycle: 4 full steps
    slips = summary["slip_microsteps"]
    assert summary["lost_microsteps"] > 0 and summary["lost_microsteps"] % per_cycle == 0
    assert all(s % per_cycle == 0 for s in slips)
    assert sum(abs(s) for s in slips) <= summary["lost_microsteps"]
    assert np.all(np.diff(trace["lost_microsteps"]) >= 0)
    assert trace["lost_microsteps"][trace["t"] < 0.2].max() == 0
    assert summary["position_commanded"] == pytest.approx(FAST_STEPS * microstep_length(r), rel=1e-12)
    # settled: the rotors sit in the equilibria their slips left them in (and behind by a slope's lag)
    expected = summary["position_commanded"] - np.mean(slips) * microstep_length(r) - slope_lag(r)
    assert summary["position_true"] == pytest.approx(expected, abs=microstep_length(r) / 100)


@pytest.mark.emulator
def test_a_wheel_jam_makes_the_steppers_slip(config_file, probes, tmp_path):
    jam = 0.5
    run = probe_run(config_file, tmp_path, probes["gentle"], robot(), 1.4, [f"steps@{jam}"])
    trace = run.run.trace
    assert trace["lost_microsteps"][trace["t"] < jam].max() == 0
    assert run.run.summary["lost_microsteps"] > 0
    assert trace["lost_microsteps"][trace["t"] < jam + 0.3].max() > 0     # while jammed


# ---------------------------------------------------------------- MPU6050

@pytest.mark.emulator
def test_the_imu_answers_who_am_i_and_bursts_at_the_configured_scale(gentle, fast):
    for run, afs in ((gentle, 1), (fast, 2)):
        mcusr, who, accel_config = run.boots[0]
        assert who == 0x68 and accel_config == afs << 3
    # at rest on the level floor before the steps (the reports of the first 0.2 s), +-8 g
    v = fast.robot.virtual
    lsb = 16384 / 2 ** 2 / G
    rest = fast.reports[fast.reports[:, 0] < 100]
    assert len(rest) >= 3 and np.all(rest[:, 2] == 0)
    noise = 4 * v.imu_accel_noise * lsb + 1
    assert np.all(np.abs(rest[:, 3] - v.imu_accel_bias * lsb) < noise)
    assert np.all(np.abs(rest[:, 4]) < noise)
    assert np.all(np.abs(rest[:, 5] - G * lsb) < noise)
    assert np.all(rest[:, 6] == round((25 - 36.53) * 340))
    assert np.all(np.abs(rest[:, 7:10]) < 4 * v.imu_gyro_noise * 131 * 180 / math.pi + 1)
    # held on the slope after the steps, +-4 g: the specific force, g sin(slope) forward, g cos(slope) down
    v = gentle.robot.virtual
    lsb = 16384 / 2 ** 1 / G
    slope = math.radians(v.slope)
    settled = gentle.reports[(gentle.reports[:, 0] * 0.002 > 1.8) & (gentle.reports[:, 0] * 0.002 < FAULT_AT)]
    assert len(settled) >= 3 and np.all(settled[:, 2] == 0)
    noise = 4 * v.imu_accel_noise * lsb + 1
    assert np.all(np.abs(settled[:, 3] - (G * math.sin(slope) + v.imu_accel_bias) * lsb) < noise)
    assert np.all(np.abs(settled[:, 5] - G * math.cos(slope) * lsb) < noise)


@pytest.mark.emulator
def test_the_imu_fault_stops_it_acknowledging(gentle):
    period = gentle.reports[:, 0] * 0.002
    before, after = gentle.reports[period < FAULT_AT - 0.01], gentle.reports[period > FAULT_AT + 0.01]
    assert len(before) and len(after)
    assert np.all(before[:, 2] == 0)
    assert np.all(after[:, 2] == 0x20)                          # SLA+W sent, NACK received
    assert gentle.run.summary["imu_transfers"] > 0


# ---------------------------------------------------------------- rangefinders

@pytest.mark.emulator
def test_the_range_adc_reads_the_calibrated_voltage_at_the_position(gentle):
    r = gentle.robot
    before = gentle.reports[gentle.reports[:, 0] * 0.002 < FAULT_AT - 0.01]
    assert len(before) > 20
    for report in before:
        x = gentle.run.trace["position_true"][gentle.row_at(int(report[0]))]
        assert abs(report[10] - counts(volts_at(r.rangefinder.wall_distance - x))) < adc_tolerance(r)
    assert before[-1][10] != before[0][10]                      # it saw the robot move


@pytest.mark.emulator
def test_the_range_fault_disconnects_it_and_the_obstacle_fault_shows_an_object(gentle):
    r = gentle.robot
    period = gentle.reports[:, 0] * 0.002
    before, after = gentle.reports[period < FAULT_AT - 0.01], gentle.reports[period > FAULT_AT + 0.01]
    assert np.all(after[:, 10] == 0)
    assert np.all(np.abs(before[:, 11] - counts(0.4)) < adc_tolerance(r))          # nothing in view
    near_end = min(m for _, m in CALIBRATION)
    obstacle = counts(volts_at(max(0.10, near_end + 0.02)))   # VROBOT_SHARP_OBSTACLE_INSIDE_M inside the curve
    assert np.all(np.abs(after[:, 11] - obstacle) < adc_tolerance(r))


@pytest.mark.emulator
@pytest.mark.parametrize("wall", [1.8, 0.10])
def test_beyond_its_curve_the_rangefinder_flattens_far_and_falls_near(config_file, probes, tmp_path, wall):
    r = robot()
    r.rangefinder.wall_distance = wall
    run = probe_run(config_file, tmp_path, probes["gentle"], r, 0.18)
    volts, metres = zip(*sorted(CALIBRATION, key=lambda p: p[1]))
    if wall > metres[-1]:
        expected = volts[-1]
    else:                                                       # below the 0.15 m peak: linear to 0 V at 0 m
        peak_at = min(0.15, metres[0])
        expected = volts_at(peak_at) * wall / peak_at
    assert len(run.reports) >= 3
    assert np.all(np.abs(run.reports[:, 10] - counts(expected)) < adc_tolerance(r))


# ---------------------------------------------------------------- watchdog, UART

@pytest.mark.emulator
def test_the_watchdog_fault_hangs_the_firmware_and_its_watchdog_resets_it(config_file, probes, tmp_path):
    hang = 0.5
    run = probe_run(config_file, tmp_path, probes["watchdog"], robot(), 0.8, [f"watchdog@{hang}"])
    summary, trace = run.run.summary, run.run.trace
    assert summary["watchdog_resets"] == 1 and summary["ended"] == "duration"
    assert [b[0] for b in run.boots] == [0x01, 0x08]             # power-on, then the watchdog (WDRF)
    drop = int(np.flatnonzero(np.diff(trace["period"]) < 0)[0]) + 1
    assert trace["t"][drop - 1] < hang + 0.003                   # the firmware stopped at the hang
    # WDTO_30MS: 4096 cycles of the 128 kHz oscillator after the last kick, then a boot of < 3 ms
    timeout = 4096 / 128e3
    assert hang - 0.002 + timeout < trace["t"][drop] < hang + timeout + 0.003
    assert np.all(np.diff(trace["period"][drop:]) == 1)         # and runs again


@pytest.mark.emulator
def test_the_uart_reaches_a_host_over_tcp_both_ways(config_file, probes, tmp_path):
    argv, _, uart_path = vr.command(config_with(config_file, robot()), probes["gentle"], 0.3, [], tmp_path,
                                    uart_port=0, uart_wait=30, progress=False)
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        port = int(re.fullmatch(r"vrobot: uart on 127\.0\.0\.1:(\d+)\n", line)[1])
        received = b""
        with socket.create_connection(("127.0.0.1", port), timeout=30) as host:
            host.sendall(b"hi")
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                chunk = host.recv(4096)
                if not chunk:
                    break
                received += chunk
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.wait()
    summary = json.loads(out)
    assert summary["uart_bytes_in"] == 2
    assert b"E 68\nE 69\n" in received                          # the probe echoed "hi"
    assert received.startswith(b"R 01 W 68")
    assert received == uart_path.read_bytes()                   # the host got every byte the file did
