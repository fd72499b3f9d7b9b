"""The patrol robot application (firmware/apps/patrol_robot/, docs/robot.md).

Host units: the fault latch (safety.c) and the TELEM frame (telemetry.c) against hil.protocol's
encoding of the same values (docs/protocol.md's test vector). The whole application: built for both
boards by ``it3gen build --app patrol-robot`` and run on the virtual robot by ``it3gen robot-sim``:
a nominal run tracks without deadline misses, and every fault class ends in a stop.
"""

from __future__ import annotations

import json
import subprocess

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
