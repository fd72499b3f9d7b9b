"""The robot's radio link end to end in emulation (docs/radio.md, issue 14).

``it3gen robot-sim`` with a ``[radio]`` config runs the robot's firmware and the radio bridge's on two
virtual AVRs, each with a virtual NRF24L01, joined by a lossy air; ``it3gen monitor``'s code follows the
bridge's pseudo-terminal and sends the commands. What must hold: with 30 % of the packets and
acknowledgements lost the telemetry still arrives (>= 65 %) and the commands are acknowledged through
retransmissions; the control loop is that of the lossless run (rms_e_tail within 1 %); the learned
parameters read over the radio are one valid image, and written back they are accepted; START waits,
SET_AMPLITUDE scales the reference, STOP ends the run; what the robot refuses fails the run; a robot
without its radio never starts. Beside them the robot with its radio builds for both boards.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.monitor import image_problem

from conftest import ROOT, run_cli, require_tool

EXAMPLE = ROOT / "examples" / "patrol_robot_radio.toml"
RUN_T = 3.0                      # simulated seconds of the radio runs
LOSS = 0.3                       # the air
SHARE_MIN = 0.65                 # the telemetry that must arrive at that loss (issue 14)
RMS_SAME = 0.01                  # the control loop within 1 % of the lossless run's
CLI = [sys.executable, "-m", "codegen"]


@pytest.fixture(scope="module", autouse=True)
def tools():
    for tool in ("avr-gcc", "avr-nm"):
        require_tool(tool)


def robot_sim(out: Path, *args: str):
    return run_cli("robot-sim", str(EXAMPLE), "--duration", str(RUN_T), "--out", str(out), "--no-plot", *args)


def summary(out: Path) -> dict:
    return json.loads((out / "robot.json").read_text())


def trace(out: Path) -> dict[str, np.ndarray]:
    with open(out / "trace.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[float, Path]:
    """The same run without loss and with 30 % loss, the monitor reading the learned parameters twice."""
    out = {}
    for loss in (0.0, LOSS):
        d = tmp_path_factory.mktemp(f"radio-{loss}")
        proc = robot_sim(d, "--radio-loss", str(loss), "--command", "param-read", "--command", "wait=1",
                         "--command", "param-read")
        assert proc.returncode == 0, proc.stderr
        out[loss] = d
    return out


def test_telemetry_arrives_and_commands_are_acknowledged_under_loss(runs):
    s = summary(runs[LOSS])
    radio = s["radio"]
    assert s["deadline_misses"] == 0 and s["faults"] == [] and s["stack_free"] > 0
    assert radio["telemetry_frames_sent"] >= RUN_T * 50 * 0.9                  # 50 Hz from the start
    assert radio["telemetry_frames_received"] <= radio["telemetry_frames_sent"]
    assert radio["telemetry_received_share"] >= SHARE_MIN
    air = radio["air"]
    lost = air["air_lost_packets"] + air["air_lost_acks"]
    assert lost / (air["air_packets"] + air["air_acks"]) == pytest.approx(LOSS, abs=0.06)
    assert air["robot_retransmits"] > 0                                         # the radio repeated them
    assert radio["commands_sent"] >= 2 * 9 and radio["commands_acked"] == radio["commands_sent"]
    monitor = json.loads((runs[LOSS] / "monitor" / "monitor.json").read_text())
    assert monitor["telemetry_frames"] == radio["telemetry_frames_received"] and monitor["failed"] is None


def test_the_lossless_run_has_no_loss(runs):
    radio = summary(runs[0.0])["radio"]
    assert radio["air"]["air_lost_packets"] == radio["air"]["air_lost_acks"] == 0
    assert radio["telemetry_frames_received"] == radio["telemetry_frames_sent"]


def test_the_control_loop_does_not_see_the_loss(runs):
    lossless, lossy = summary(runs[0.0]), summary(runs[LOSS])
    assert lossy["rms_e_tail"] == pytest.approx(lossless["rms_e_tail"], rel=RMS_SAME)
    assert lossy["steps"] == lossless["steps"]


def test_the_parameters_read_are_one_valid_image(runs):
    image = (runs[LOSS] / "monitor" / "params.bin").read_bytes()
    assert image_problem(image) is None                      # header, size and checksum
    assert image[:12] == (runs[0.0] / "monitor" / "params.bin").read_bytes()[:12]     # the design's header


def test_start_amplitude_stop_and_parameters_written_back(runs, tmp_path):
    """start = "command": READY until START; the image read in the other run written back and
    committed while READY; SET_AMPLITUDE 0.5 halves r; STOP ends in DONE before the reference does."""
    params = runs[0.0] / "monitor" / "params.bin"
    proc = robot_sim(tmp_path, "--set", 'radio.start="command"', "--command", f"param-write={params}",
                     "--command", "commit", "--command", "amplitude=0.5", "--command", "start", "--command", "wait=1.5",
                     "--command", "stop")
    assert proc.returncode == 0, proc.stderr
    s, t = summary(tmp_path), trace(tmp_path)
    assert s["radio"]["commands_acked"] == s["radio"]["commands_sent"]
    states = t["state"].astype(int)
    first_run = int(np.flatnonzero(states == 1)[0])
    assert first_run > 0 and set(states[:first_run]) <= {0, 5}            # boot, then READY until START
    # DONE, by STOP; "overflow" (reported only) may come: the boot's odometry origin is a few mm off here, a
    # first error the fixed-point plan (from simulations starting on the reference) did not include
    assert states[-1] == 4 and set(s["faults"]) <= {"overflow"}
    assert np.count_nonzero(states == 1) * 0.005 == pytest.approx(1.5, abs=0.3)   # wait=1.5 s of robot time
    # r while running against the auto-start run's r of the same run periods: half of it
    auto = trace(runs[0.0])
    r_auto, r_half = auto["r_um"][auto["state"] == 1], t["r_um"][states == 1]
    n = min(len(r_auto), len(r_half))
    assert n > 100 and np.max(np.abs(r_half[:n] - 0.5 * r_auto[:n])) <= 3.0    # µm: the status's rounding only


def test_a_refused_command_fails_the_run(runs, tmp_path):
    params = runs[0.0] / "monitor" / "params.bin"
    proc = robot_sim(tmp_path, "--command", f"param-write={params}")          # while running: bad state
    assert proc.returncode == 1
    assert "--command param-write" in proc.stderr and "refused ParamWrite: bad state" in proc.stderr
    assert summary(tmp_path)["failed"]


def test_a_robot_without_its_radio_never_starts(tmp_path):
    proc = robot_sim(tmp_path, "--fault", "radio@0")
    assert proc.returncode == 0, proc.stderr
    s, t = summary(tmp_path), trace(tmp_path)
    assert {"radio", "selftest"} <= set(s["faults"])
    assert not np.any(t["state"] == 1) and not np.any(t["motor_enabled"] > 0)


@pytest.mark.parametrize("args, key", [
    (("--radio-loss", "0.3"), "--radio-loss"),
    (("--command", "start"), "--command"),
])
def test_radio_options_need_a_radio(tmp_path, args, key):
    proc = run_cli("robot-sim", str(ROOT / "examples" / "patrol_robot.toml"), "--duration", "1", "--out",
                   str(tmp_path), *args)
    assert proc.returncode == 2 and key in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_a_bad_command_is_refused_before_the_build(tmp_path):
    proc = robot_sim(tmp_path, "--command", "jump")
    assert proc.returncode == 2 and "--command" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "firmware").exists()


@pytest.mark.parametrize("target", ["atmega328p", "stm32f1"])
def test_the_robot_with_its_radio_builds(tmp_path, target):
    require_tool({"atmega328p": "avr-gcc", "stm32f1": "arm-none-eabi-gcc"}[target])
    proc = run_cli("build", str(EXAMPLE), "--target", target, "--app", "patrol-robot", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    image = json.loads((tmp_path / "build.json").read_text())
    assert (tmp_path / "gen" / "radio_config.h").exists()
    assert image["flash_bytes"] <= image["flash_limit"] and image["ram_bytes"] < image["ram_limit"]
    nm = {"atmega328p": "avr-nm", "stm32f1": "arm-none-eabi-nm"}[target]
    symbols = subprocess.run([nm, str(tmp_path / "build" / "fw.elf")], capture_output=True, text=True).stdout
    assert "radio_link_slot" in symbols and "it3rp_f16_of_fixed" in symbols


def test_it3gen_monitor_on_the_virtual_bridges_terminal(tmp_path):
    """--no-monitor: robot-sim prints the bridge's pseudo-terminal and `it3gen monitor` follows it, as it would
    a real bridge's USB port."""
    sim = subprocess.Popen([*CLI, "robot-sim", str(EXAMPLE), "--duration", "4", "--out", str(tmp_path / "sim"),
                            "--no-plot", "--no-monitor", "--radio-loss", str(LOSS)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = None
        for line in sim.stderr:
            if "the radio bridge is on " in line:
                port = line.split("the radio bridge is on ")[1].split(":")[0]
                break
        assert port is not None, "robot-sim never printed the bridge's terminal"
        mon = subprocess.run([*CLI, "monitor", "--port", port, "--duration", "2", "--ts", "0.005", "--out",
                              str(tmp_path / "mon"), "--command", "param-read", "--quiet"],
                             capture_output=True, text=True, timeout=120)
        sim_out, sim_err = sim.communicate(timeout=300)
    finally:
        sim.kill()
    assert mon.returncode == 0, mon.stderr
    assert sim.returncode == 0, sim_err
    monitor = json.loads((tmp_path / "mon" / "monitor.json").read_text())
    sent = summary(tmp_path / "sim")["radio"]["telemetry_frames_sent"]
    assert 0 < monitor["telemetry_frames"] < sent                 # it joined late and left early
    assert monitor["commands_acked"] == monitor["commands_sent"] > 0 and monitor["param_read"]["checksum_ok"]
    assert (tmp_path / "mon" / "monitor.png").stat().st_size > 10_000             # the session's plot
