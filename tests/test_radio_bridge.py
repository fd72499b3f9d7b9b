"""The radio bridge (firmware/apps/radio_bridge/, docs/protocol.md §10).

Its loop (bridge.c) runs on the host in tests/c/bridge_test.c against fakes of the clock, the
UART transmit ring, the watchdog and the NRF24L01 driver's API, driven by a script; what the UART
sent is decoded here with hil/protocol.py.  Beside it: `it3gen build --app radio-bridge` for the
ATmega328P (and the STM32F1), the exit 2 without [radio], and §10's worked example.
"""

from __future__ import annotations

import random
import re
import struct
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from codegen.compiler import CFLAGS
from codegen.radio import RadioConfig, radio_config_h
from hil import protocol as P
from hil import radio as R

from conftest import MINIMAL_CONFIG, ROOT, compile_c, require_tool, run_cli

BRIDGE = ROOT / "firmware" / "apps" / "radio_bridge"
ROBOT = ROOT / "firmware" / "apps" / "patrol_robot"
CORE = ROOT / "firmware" / "core"
HARNESS = ROOT / "tests" / "c" / "bridge_test.c"
HOST = ["gcc", "-O1", "-fsanitize=undefined", "-fno-sanitize-recover=all"]

RADIO_SEND, RADIO_RECV, BRIDGE_STATUS = 0x0A, 0x8B, 0x8C
STATUS = struct.Struct("<bIIIH")                     # radio_status, received, dropped, acks_queued, serial_rx_errors
ERR_SPI, ERR_MISSING = -1, -2                        # nrf24l01.h
WATCHDOG_US = 30_000                                 # the ATmega328P board's ROBOT_WATCHDOG_MS
MS = 1000                                            # the harness's times are microseconds


@pytest.fixture(scope="module")
def bridge_exe(tmp_path_factory) -> Path:
    require_tool("gcc")
    d = tmp_path_factory.mktemp("bridge")
    (d / "robot_board.h").write_text("/* the bridge uses no board constant */\n")
    (d / "radio_config.h").write_text(radio_config_h(RadioConfig()))
    exe = d / "bridge_test"
    compile_c([*HOST, *CFLAGS, f"-I{BRIDGE}", f"-I{ROBOT}", f"-I{CORE}", f"-I{d}", str(HARNESS),
               str(BRIDGE / "bridge.c"), str(CORE / "it3_protocol.c"), "-o", str(exe)])
    return exe


@dataclass
class Run:
    events: list[tuple[str, int, list[str]]] = field(default_factory=list)   # (name, time_us, args)
    tx: list[bytes] = field(default_factory=list)                            # per dump
    kick_gap_us: list[int] = field(default_factory=list)

    def frames(self, k: int = -1) -> list[P.Frame]:
        return P.Decoder().feed(self.tx[k])

    def of(self, name: str) -> list[tuple[int, list[str]]]:
        return [(t, args) for n, t, args in self.events if n == name]


def run(exe: Path, script: list[str]) -> Run:
    done = subprocess.run([str(exe)], input="\n".join(script) + "\n", capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and not done.stderr, done.stderr[-3000:]
    assert "FAIL" not in done.stdout, done.stdout[-3000:]
    out = Run()
    lines = iter(done.stdout.splitlines())
    for line in lines:
        name, *args = line.split()
        if name == "tx":
            out.tx.append(bytes.fromhex(args[0] if args else ""))
            out.kick_gap_us.append(int(next(lines).split()[1]))
            next(lines)                                  # polls
        else:
            out.events.append((name, int(args[0]), args[1:]))
    return out


def serial(*frames: P.Frame) -> str:
    return "serial " + b"".join(P.encode(f) for f in frames).hex()


def send(seq: int, payload: bytes) -> P.Frame:
    return P.Frame(RADIO_SEND, seq, payload)


def command(seq: int) -> bytes:
    """A radio payload of the laptop's: a START command."""
    return R.encode(seq, R.Start())


def telem(seq: int) -> bytes:
    """A radio payload of the robot's: a TELEM."""
    return R.encode(seq, R.Telem(period=seq, r_um=1, y_um=2, u_mN=3, e1hat_um=4, theta_a_max_f16=5, ja_hat_f16=6,
                                 delta_hat_f16=7, rate=8, faults=0, misses=0))


def statuses(frames: list[P.Frame]) -> list[tuple]:
    return [STATUS.unpack(f.payload) for f in frames if f.type == BRIDGE_STATUS]


def acks(frames: list[P.Frame]) -> list[tuple[int, int, int]]:
    return [(f.seq, a.acked_type, a.status) for f in frames if f.type == P.MsgType.ACK
            for a in [P.unpack_ack(f.payload)]]


def test_boot_and_status_every_500_ms(bridge_exe):
    r = run(bridge_exe, ["boot", "run 2100", "dump"])
    (_, (how, rc)), = r.of("init")
    assert how == "boot" and rc == "0"
    names = [name for name, _, _ in r.events]
    assert names.index("init") < names.index("watchdog"), "the radio set up after the watchdog started"
    frames = r.frames()
    assert [f.type for f in frames] == [BRIDGE_STATUS] * 5          # one after boot, then at 0.5 .. 2.0 s
    assert [f.seq for f in frames] == list(range(5))
    assert all(len(f.payload) == 15 for f in frames)
    assert statuses(frames)[0] == (0, 0, 0, 0, 0)
    assert 0 < r.kick_gap_us[0] < WATCHDOG_US


def test_radio_send_queues_the_ack_payload(bridge_exe):
    p1, p2 = command(7), command(8)
    r = run(bridge_exe, ["boot", "run 1", serial(send(100, p1)), "run 1", serial(send(101, p2)), "run 600", "dump"])
    assert [args[0] for _, args in r.of("queue")] == [p1.hex(), p2.hex()]
    flushes, queues = [t for t, _ in r.of("flush")], [t for t, _ in r.of("queue")]
    assert len(flushes) == 2 and all(f <= q for f, q in zip(flushes, queues)), "no FLUSH_TX before each queue"
    frames = r.frames()
    assert acks(frames) == [(100, RADIO_SEND, P.AckStatus.OK), (101, RADIO_SEND, P.AckStatus.OK)]
    assert statuses(frames)[-1][3] == 2                                # acks_queued


@pytest.mark.parametrize("length", [0, 31, 33, 64])
def test_radio_send_of_a_wrong_length(bridge_exe, length):
    r = run(bridge_exe, ["boot", serial(send(5, bytes(range(length)))), "run 600", "dump"])
    assert r.of("queue") == [] and r.of("flush") == []
    frames = r.frames()
    assert acks(frames) == [(5, RADIO_SEND, P.AckStatus.BAD_LENGTH)]
    assert statuses(frames)[-1][3] == 0


def test_an_unknown_type_is_answered(bridge_exe):
    r = run(bridge_exe, ["boot", serial(P.Frame(P.MsgType.INFO, 9, b"")), "run 10", "dump"])
    assert acks(r.frames()) == [(9, P.MsgType.INFO, P.AckStatus.UNKNOWN_TYPE)]


def test_a_radio_payload_becomes_radio_recv_byte_exact(bridge_exe):
    payloads = [telem(1), telem(2)]
    r = run(bridge_exe, ["boot", "run 1", "dump", *(f"air {p.hex()}" for p in payloads), "run 5", "dump"])
    boot_status, = r.frames(0)
    # the bridge's own frames count on from the status sent after boot
    expected = b"".join(P.encode(P.Frame(RADIO_RECV, boot_status.seq + 1 + k, p)) for k, p in enumerate(payloads))
    assert r.tx[1] == expected
    seq, msg = R.decode(r.frames(1)[0].payload)
    assert seq == 1 and isinstance(msg, R.Telem)


def test_status_counts(bridge_exe):
    garbage = bytes([0x00, 0x05, 0x11, 0x22, 0x00])               # a 0x00, then a truncated frame
    script = ["boot", "run 1", "air " + telem(1).hex(), "air " + telem(2)[:20].hex(), "air " + telem(3).hex(),
              serial(send(1, command(1))), f"serial {garbage.hex()}", "run 600", "dump"]
    r = run(bridge_exe, script)
    radio_status, received, dropped, acks_queued, rx_errors = statuses(r.frames())[-1]
    assert (radio_status, received, dropped, acks_queued) == (0, 2, 1, 1)   # the 20-byte payload dropped
    decoder = P.Decoder()
    decoder.feed(P.encode(send(1, command(1))) + garbage)
    assert rx_errors == decoder.rx_errors == 1


def test_garbage_on_the_serial_line(bridge_exe):
    rng = random.Random(14)
    garbage = b"\x00" + bytes(rng.randrange(256) for _ in range(4000))
    good = P.encode(send(77, command(3)))
    r = run(bridge_exe, ["boot", f"serial {garbage.hex()}", "run 200", serial(P.Frame(0, 0, b"")), "run 1",
                         "serial 00" + good.hex(), "run 600", "dump"])
    decoder = P.Decoder()
    decoder.feed(garbage + P.encode(P.Frame(0, 0, b"")) + b"\x00" + good)
    frames = r.frames()
    assert (77, RADIO_SEND, P.AckStatus.OK) in acks(frames), "a RADIO_SEND after the garbage was not answered"
    rx_errors = statuses(frames)[-1][4]
    assert rx_errors == decoder.rx_errors and rx_errors > 10
    assert r.kick_gap_us[0] < WATCHDOG_US


def test_a_missing_radio_is_reported_and_retried(bridge_exe):
    r = run(bridge_exe, ["fail 3 -2", "boot", serial(send(3, command(1))), "run 3600", serial(send(4, command(1))),
                         "run 600", "dump"])
    inits = r.of("init")
    assert [(args[0], int(args[1])) for _, args in inits] == [("boot", ERR_MISSING)] + [("retry", ERR_MISSING)] * 2 \
        + [("retry", 0)]
    gaps = [b - a for (a, _), (b, _) in zip(inits[1:], inits[2:])]
    assert all(abs(g - 1000 * MS) < 5 * MS for g in gaps), gaps
    frames = r.frames()
    assert acks(frames) == [(3, RADIO_SEND, P.AckStatus.BAD_STATE), (4, RADIO_SEND, P.AckStatus.OK)]
    radio = [s[0] for s in statuses(frames)]
    # the clocks start after the boot's init: statuses at 0, 0.5 .. 2.5 s report it, the retry at 3 s set it up
    assert radio[:6] == [ERR_MISSING] * 6 and set(radio[6:]) == {0}
    assert r.kick_gap_us[0] < WATCHDOG_US


def test_a_radio_error_later_is_retried(bridge_exe):
    r = run(bridge_exe, ["boot", "run 100", "rxerr -1", "run 1000", "ackerr -1", serial(send(6, command(1))),
                         "run 1100", "dump"])
    assert [args for _, args in r.of("init")] == [["boot", "0"], ["retry", "0"], ["retry", "0"]]
    frames = r.frames()
    assert [s[0] for s in statuses(frames)][1:3] == [ERR_SPI, 0]
    assert acks(frames) == [(6, RADIO_SEND, P.AckStatus.BAD_STATE)]


def test_a_full_uart_ring_drops_whole_frames(bridge_exe):
    n = 10
    r = run(bridge_exe, ["boot", "run 2", "dump", "stall 1", *(f"air {telem(k).hex()}" for k in range(n)),
                         "run 600", "stall 0", "run 500", "dump"])
    frames = r.frames(1)                                # every frame whole: the decoder found no error
    decoder = P.Decoder()
    decoder.feed(r.tx[1])
    assert decoder.rx_errors == 0
    seqs = [f.seq for f in frames]
    status_seq = frames[-1].seq
    missing = len(set(range(1, status_seq)) - set(seqs))
    received, dropped = statuses(frames)[-1][1:3]
    assert received == n and 0 < dropped == missing                # a dropped frame is a gap in seq
    assert r.kick_gap_us[1] < WATCHDOG_US


# ---- the firmware image --------------------------------------------------------------------

RADIO_TABLE = "\n[radio]\nchannel = 90\nbridge_baud = 250000\n"


@pytest.mark.parametrize("target, tool", [("atmega328p", "avr-gcc"), ("stm32f1", "arm-none-eabi-gcc")])
def test_build_radio_bridge(write_config, tmp_path, target, tool):
    require_tool(tool)
    cfg = write_config(MINIMAL_CONFIG + RADIO_TABLE)
    out = tmp_path / "out"
    done = run_cli("build", str(cfg), "--app", "radio-bridge", "--target", target, "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert "radio-bridge" in done.stdout and re.search(r"flash \d+ of \d+ bytes, static RAM \d+", done.stdout)
    header = (out / "gen" / "radio_config.h").read_text()
    assert "#define RADIO_CHANNEL 90u" in header and "#define RADIO_BRIDGE_BAUD 250000u" in header
    assert not list((out / "gen").glob("*.c")), "a controller generated for the bridge"
    flags = (out / "build" / "flags.txt").read_text()
    assert "-DIT3_BAUD=250000u" in flags
    syms = subprocess.run([tool.replace("gcc", "nm"), str(out / "build" / "fw.elf")], capture_output=True,
                          text=True).stdout
    assert " bridge_poll" in syms and " nrf24l01_flush_ack" in syms


def test_build_radio_bridge_needs_radio(write_config, tmp_path):
    cfg = write_config()
    done = run_cli("build", str(cfg), "--app", "radio-bridge", "--target", "atmega328p", "--out", str(tmp_path / "o"))
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and "[radio]" in done.stderr and str(cfg) in done.stderr


# ---- docs/protocol.md §10 ---------------------------------------------------------------------

def test_the_worked_example_in_the_docs():
    text = (ROOT / "docs" / "protocol.md").read_text()
    section = text[text.index("## 10."):]
    example = re.search(r"worked example.*?```\n(.*?)```", section, re.S | re.I)
    assert example, "no worked example in §10"
    lines = dict(line.split(":", 1) for line in example.group(1).strip().splitlines())
    payload = R.encode(int(lines["radio seq"]), R.Start())
    assert bytes.fromhex(lines["radio payload"]) == payload
    frame = P.encode(send(int(lines["serial seq"]), payload))
    assert bytes.fromhex(lines["serial frame"]) == frame
    answer = P.encode(P.Frame(P.MsgType.ACK, int(lines["serial seq"]), P.pack_ack(RADIO_SEND, P.AckStatus.OK)))
    assert bytes.fromhex(lines["serial answer"]) == answer


def test_the_worked_example_is_what_the_bridge_answers(bridge_exe):
    """§10's frame sent to the bridge: its payload queued, the documented answer sent."""
    text = (ROOT / "docs" / "protocol.md").read_text()
    block = re.search(r"worked example.*?```\n(.*?)```", text[text.index("## 10."):], re.S | re.I).group(1)
    lines = dict(line.split(": ", 1) for line in block.strip().splitlines())
    r = run(bridge_exe, ["boot", "run 1", "dump", f"serial {lines['serial frame']}", "run 2", "dump"])
    assert [args[0] for _, args in r.of("queue")] == [lines["radio payload"]]
    assert r.tx[1] == bytes.fromhex(lines["serial answer"])
