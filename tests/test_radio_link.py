"""The robot's end of the radio link (firmware/apps/patrol_robot/radio_link.c) on the host.

tests/c/radio_link_test.c runs radio_link.c with the payload codec's robot half (IT3RP_ROBOT_SIDE)
behind a scripted fake of the NRF24L01 driver and of the application's robot_command; the payloads
it sends are decoded here with hil/radio.py.  What must hold (docs/protocol.md §9): TELEM's seq counts
the telemetry payloads and an answer carries its command's seq; a pending answer goes before the
telemetry; a repeated command is answered again without being
executed again (except PARAM_READ, which changes nothing); a command the application cannot answer
yet gets no answer and is executed again when repeated; a payload that fails its CRC gets no
answer; a type the robot does not take is answered UNKNOWN_TYPE; a busy radio sends nothing and
the answer waits for the next free slot.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from codegen.compiler import CFLAGS
from hil import radio
from hil.protocol import AckStatus, MsgType

from conftest import ROOT, compile_c, run_lines

APP = ROOT / "firmware" / "apps" / "patrol_robot"
CORE = ROOT / "firmware" / "core"
HARNESS = ROOT / "tests" / "c" / "radio_link_test.c"
RADIO_CONFIG = """#define RADIO_CHANNEL 76u
#define RADIO_RATE 1u
#define RADIO_POWER 3u
#define RADIO_RETRANSMITS 15u
#define RADIO_RETRY_DELAY 2u
#define RADIO_USE_IRQ 1u
#define RADIO_ADDRESS_INIT { 0xE7u, 0xE7u, 0xE7u, 0xE7u, 0xE7u }
"""


@pytest.fixture(scope="module")
def harness(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("radio-link")
    (d / "radio_config.h").write_text(RADIO_CONFIG)
    exe = d / "radio_link_test"
    compile_c(["gcc", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", *CFLAGS,
               "-DIT3RP_ROBOT_SIDE", f"-I{CORE}", f"-I{APP}", f"-I{d}", str(HARNESS), str(APP / "radio_link.c"),
               str(CORE / "it3_radio.c"), str(CORE / "it3_protocol.c"), "-o", str(exe)])
    return exe


def run(exe: Path, *lines: str) -> tuple[list[tuple[int, object]], list[tuple[int, int]], list[list[int]]]:
    """The script's payloads sent (decoded: (seq, message)), commands executed ((type, seq)) and counters."""
    sent, executed, counters = [], [], []
    for line in run_lines(exe, list(lines)):
        kind, *rest = line.split()
        if kind == "tx":
            sent.append(radio.decode(bytes.fromhex(rest[0])))
        elif kind == "exec":
            executed.append((int(rest[0]), int(rest[1])))
        else:
            counters.append([int(v) for v in rest])
    return sent, executed, counters


def rx(seq: int, message) -> str:
    return f"rx {radio.encode(seq, message).hex()}"


def test_telemetry_takes_consecutive_seqs(harness):
    sent, executed, counters = run(harness, "telem", "slot", "telem", "telem", "counters")
    assert [seq for seq, _ in sent] == [0, 1, 2]
    assert all(isinstance(m, radio.Telem) for _, m in sent)
    assert [m.period for _, m in sent] == [1, 3, 4]          # the script's line numbers: slot 2 sent nothing
    assert executed == [] and counters == [[3, 0, 0, 0, 0]]


def test_answer_goes_before_telemetry(harness):
    sent, executed, _ = run(harness, rx(7, radio.Start()), "telem", "telem")
    assert executed == [(MsgType.START, 7)]
    assert sent[0] == (7, radio.Ack(MsgType.START, 7, AckStatus.OK))
    assert sent[1][0] == 0 and isinstance(sent[1][1], radio.Telem)


def test_repeat_answered_not_executed_twice(harness):
    sent, executed, counters = run(harness, rx(3, radio.Stop()), "slot", rx(3, radio.Stop()), "slot",
                                   rx(4, radio.Stop()), "slot", "counters")
    assert executed == [(MsgType.STOP, 3), (MsgType.STOP, 4)]
    assert sent == [(3, radio.Ack(MsgType.STOP, 3, AckStatus.OK))] * 2 + [(4, radio.Ack(MsgType.STOP, 4, 0))]
    assert counters == [[0, 3, 0, 2, 0]]


def test_param_read_is_read_again(harness):
    read = radio.ParamRead(offset=22, length=4)
    sent, executed, _ = run(harness, rx(9, read), "slot", rx(9, read), "slot")
    assert executed == [(MsgType.PARAM_READ, 9)] * 2
    assert sent == [(9, radio.ParamData(offset=22, data=bytes([22, 23, 24, 25])))] * 2


def test_bad_crc_dropped_unknown_type_answered(harness):
    good = bytearray(radio.encode(5, radio.Start()))
    good[10] ^= 0x01                                            # a body byte: the CRC fails
    telem = radio.encode(6, radio.Telem(period=1, r_um=0, y_um=0, u_mN=0, e1hat_um=0, theta_a_max_f16=0,
                                        ja_hat_f16=0, delta_hat_f16=0, rate=0, faults=0, misses=0))
    sent, executed, counters = run(harness, f"rx {good.hex()}", "slot", f"rx {telem.hex()}", "slot", "counters")
    assert executed == []
    assert sent == [(6, radio.Ack(MsgType.TELEM, 6, AckStatus.UNKNOWN_TYPE))]
    assert counters == [[0, 1, 0, 0, 1]]


def test_busy_radio_holds_the_answer(harness):
    sent, executed, counters = run(harness, "busy", rx(1, radio.Start()), "telem", "free", "telem", "telem",
                                   "counters")
    assert executed == [(MsgType.START, 1)]                     # read while the radio was busy
    assert sent[0] == (1, radio.Ack(MsgType.START, 1, AckStatus.OK))
    assert sent[1][0] == 0 and isinstance(sent[1][1], radio.Telem) and len(sent) == 2
    assert counters == [[1, 1, 1, 1, 0]]


def test_not_yet_is_not_answered_and_runs_again(harness):
    later = radio.ParamRead(offset=150, length=22)            # the fake answers reads at >= 100 "not yet"
    sent, executed, counters = run(harness, rx(2, later), "telem", rx(2, later), "slot", "counters")
    assert executed == [(MsgType.PARAM_READ, 2)] * 2
    assert [type(m) for _, m in sent] == [radio.Telem]        # no answer: the telemetry went out
    assert counters == [[1, 0, 0, 0, 0]]
