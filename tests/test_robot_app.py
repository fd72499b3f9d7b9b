"""The patrol robot application (firmware/apps/patrol_robot/, docs/robot.md).

Host units: the fault latch (safety.c) and the TELEM frame (telemetry.c) against hil.protocol's
encoding of the same values (docs/protocol.md's test vector). The whole application: built for both
boards by ``it3gen build --app patrol-robot`` and run on the virtual robot by ``it3gen robot-sim``:
a nominal run tracks without deadline misses, and every fault class ends in a stop.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest

from codegen.compiler import CFLAGS
from hil.protocol import Frame, MsgType, encode, pack_telem

from conftest import ROOT, run_cli

APP = ROOT / "firmware" / "apps" / "patrol_robot"
EXAMPLE = ROOT / "examples" / "patrol_robot.toml"
VECTOR = dict(period=1, r_um=2, y_um=3, u_mN=-4, rate=5, work_cycles_max=6, faults=0x11, misses=7, state=2,
              odometry_um=8, range_um=9, accel_x=-10, dropped=11)


def test_safety_latch_and_telem_frame_match_the_protocol(tmp_path):
    (tmp_path / "robot_board.h").write_text("/* host test: no board constants needed */\n")
    exe = tmp_path / "units"
    cmd = ["gcc", *CFLAGS, f"-I{tmp_path}", f"-I{APP}", f"-I{ROOT / 'firmware' / 'core'}",
           str(ROOT / "tests" / "c" / "robot_app_units_test.c"), str(APP / "safety.c"), str(APP / "telemetry.c"),
           str(ROOT / "firmware" / "core" / "it3_protocol.c"), "-o", str(exe)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    proc = subprocess.run([str(exe)], capture_output=True, text=True)
    assert "FAIL" not in proc.stdout and proc.returncode == 0, proc.stdout
    frame = proc.stdout.split("FRAME ")[1].strip()
    assert frame == encode(Frame(MsgType.TELEM, 0x1234, pack_telem(VECTOR))).hex()
    assert pack_telem(VECTOR).hex().startswith("0100000002000000030000" "00fcffffff")


# ---------------------------------------------------------------- the whole application

from codegen import pipeline                       # noqa: E402
from codegen.firmware import TARGETS               # noqa: E402
from codegen.robot import design_config            # noqa: E402
from codegen.robot_sim import FAULT_BITS, FAULT_OF_KIND, RobotSimOptions, robot_sim   # noqa: E402

NOMINAL_T = 3.0          # simulated seconds of CI's nominal run (the closing note's run is 10 s)
FAULT_AT = 3.2           # when the fault classes are injected (the robot near its top speed: a jam shows)
FAULT_T = 4.0            # and how long those runs last
JAM_S = 0.3              # the virtual robot's wheel jam (steps@): lost steps must be seen while it lasts
BOOT_S = 0.1             # a reboot's self-test and start (the watchdog fault's detection after the reset)


@pytest.fixture(scope="module")
def config():
    return pipeline.load(EXAMPLE, [])


@pytest.fixture(scope="module")
def avr_image(config, tmp_path_factory):
    return pipeline.build(config, tmp_path_factory.mktemp("robot-avr"), "atmega328p", app="patrol-robot")


def _braking_bound(config) -> float:
    """The longest the controlled stop may take once a fault is latched: braking from the top rate within
    the acceleration limit, plus a period."""
    robot = design_config(config).robot
    top_speed = robot.max_step_rate * math.pi * robot.wheel_diameter / (robot.steps_per_rev * robot.microsteps)
    return top_speed / robot.max_acceleration + robot.ts


def _detection_bound(config, kind: str, at: float) -> float:
    """The longest from a fault to its latch: fault_periods bad periods, the median filter's half window
    and two periods of sensor latency; a jam while it lasts; a hang the watchdog's timeout and a reboot;
    a device missing at boot the self-test."""
    robot = design_config(config).robot
    if at == 0.0:
        return BOOT_S
    periods = robot.fault_periods + robot.rangefinder.median // 2 + 1 + 2
    if kind == "obstacle":
        periods *= 2                                # its rangefinder is read in the odd periods only
    if kind == "imu":
        periods *= 4 if robot.measurement != "fused" else 1    # its burst every 4th period
    return {"steps": JAM_S, "watchdog": 0.030 + BOOT_S}.get(kind, periods * robot.ts)


@pytest.mark.slow
@pytest.mark.parametrize("target", ["atmega328p", "stm32f1"])
def test_build_app_fits_both_boards(config, target, tmp_path, avr_image):
    image = avr_image if target == "atmega328p" else pipeline.build(config, tmp_path, target, app="patrol-robot")
    spec = TARGETS[target]
    assert image["app"] == "patrol-robot" and image["ts"] == design_config(config).robot.ts
    assert image["flash_bytes"] <= spec.flash_bytes
    assert image["ram_bytes"] + image["stack_reserve"] <= spec.ram_bytes
    assert image["reference"]["kind"] == "spline"
    command = pipeline.flash_command(Path(image["elf"]).parent.parent)      # it3gen flash of that image
    assert Path(command[-1].split(":")[2] if target == "atmega328p" else command[-2]).is_file(), command


@pytest.mark.slow
@pytest.mark.emulator
def test_nominal_run_tracks_without_deadline_misses(config, avr_image, tmp_path):
    s = robot_sim(design_config(config), tmp_path, avr_image, RobotSimOptions(duration=NOMINAL_T, plots=False,
                                                                              progress=False))
    assert s["deadline_misses"] == 0
    assert s["step_cycles_max"] < design_config(config).robot.ts * 16e6      # the period at 16 MHz
    assert s["faults"] == [] and s["stopped_at"] is None
    assert s["lost_steps"] == 0
    assert s["rms_e_tail"] <= 0.05 * s["rms_r"]
    # the controller's own tracking (y - r) against the float loop's; the true error also holds the steppers'
    # lag and the step quantisation, which the float loop has not (robot.json reports both)
    assert s["rms_e_tail_measured"] <= 2.0 * s["float_rms_e_tail"]
    assert s["telemetry_frames"] >= int(NOMINAL_T * design_config(config).robot.telemetry_rate) - 1
    trace = json.loads((tmp_path / "robot.json").read_text())
    assert trace["steps"] == s["steps"] and (tmp_path / "trace.csv").exists()


@pytest.mark.slow
@pytest.mark.emulator
@pytest.mark.parametrize("kind,at", [("imu", 0.0), ("imu", FAULT_AT), ("range", FAULT_AT), ("steps", FAULT_AT),
                                     ("obstacle", FAULT_AT), ("watchdog", FAULT_AT)])
def test_every_fault_class_ends_in_a_stop(config, avr_image, tmp_path, kind, at):
    s = robot_sim(design_config(config), tmp_path, avr_image,
                  RobotSimOptions(duration=FAULT_T, faults=((kind, at),), plots=False, progress=False))
    entry, = s["injected"]
    assert FAULT_OF_KIND[kind] in s["faults"]
    assert entry["detected_at"] - at <= _detection_bound(config, kind, at)
    assert entry["stopped_at"] is not None and entry["stopped_at"] - entry["detected_at"] <= _braking_bound(config)
    assert s["deadline_misses"] == 0
    if at == 0.0:
        assert "selftest" in s["faults"]
    assert FAULT_BITS[FAULT_OF_KIND[kind]] & max(int(v) for v in _faults_column(tmp_path))


def _faults_column(out):
    import csv
    with open(out / "trace.csv") as f:
        return [row["faults"] for row in csv.DictReader(f)]


def test_robot_sim_refuses_a_bad_fault_and_a_config_without_robot(tmp_path, write_config):
    proc = run_cli("robot-sim", str(EXAMPLE), "--fault", "gremlin@1", "--out", str(tmp_path / "a"))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "gremlin" in proc.stderr
    proc = run_cli("robot-sim", str(write_config()), "--out", str(tmp_path / "b"))
    assert proc.returncode == 2 and "no [robot] section" in proc.stderr
    proc = run_cli("build", str(EXAMPLE), "--target", "host", "--app", "patrol-robot", "--out", str(tmp_path / "c"))
    assert proc.returncode == 2 and "atmega328p or stm32f1" in proc.stderr
