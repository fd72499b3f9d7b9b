"""The virtual radio (hil/vrobot/vrobot_nrf24l01.c, vrobot_air.c, the bridge AVR and its pty) end to end.

Two small ATmega328P programs (tests/c/vradio_ptx.c, vradio_prx.c) built here with avr-gcc on the
robot board's SPI and the NRF24L01 driver (firmware/apps/patrol_robot/nrf24l01.c), unchanged: the
PTX as the robot sends numbered packets and prints what nrf24l01_poll_tx said and the ACK payloads
it read; the PRX as the bridge prints every packet it received, queues numbered ACK payloads and
echoes its UART.  Every expectation comes from the link's numbers below through Enhanced
ShockBurst as the datasheet (and vrobot_nrf24l01.h) says: nothing is copied from a run.
"""

from __future__ import annotations

import math
import re
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import serial

from codegen import virtual_robot as vr
from codegen.errors import ConfigError
from conftest import MINIMAL_CONFIG, ROOT, compile_c, require_tool
from test_vrobot import config_with, robot

APP = ROOT / "firmware" / "apps" / "patrol_robot"
BOARD = APP / "boards" / "atmega328p"
PROGRAMS = ROOT / "tests" / "c"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Werror"]
CPU_HZ = 16_000_000
CYCLES_PER_US = CPU_HZ // 1_000_000

# the link of vradio_common.h: 1 Mbps, 5-byte address, 2-byte CRC, 32-byte payloads, ARD 750 us
PAYLOAD, ADDRESS, CRC = 32, 5, 2
ARD_US = (2 + 1) * 250
SETTLE_US = 130
PACKETS = 100                       # the PTX's default
SENT, LOST = 2, 3                   # nrf24l01_poll_tx's results
ERR_MISSING = -2                    # nrf24l01_init without a part
POLL_CYCLES = 64                    # the resolution of a measured time: the driver's poll loop and hal_cycles
SIGMAS = 4.0                        # the bound of a binomial count: P(outside) < 1e-4


def air_us(length: int) -> float:
    """A frame's air time at 1 Mbps: preamble, address, the 9-bit packet control field, payload, CRC."""
    return 8 * (1 + ADDRESS + length + CRC) + 9


def within_binomial(count: int, n: int, p: float) -> bool:
    return abs(count - n * p) <= SIGMAS * math.sqrt(n * p * (1 - p))


@pytest.fixture(scope="module")
def config_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("vradio-config") / "robot.toml"
    path.write_text(MINIMAL_CONFIG.replace("ts = 0.001", "ts = 0.002"))
    return path


def build(out: Path, role: str, **defines) -> Path:
    elf = out / (f"vradio_{role}" + "".join(f"-{k}{v}" for k, v in defines.items()) + ".elf")
    baud = ["-DIT3_BAUD=500000u"] if role == "prx" else []
    compile_c(["avr-gcc", "-mmcu=atmega328p", "-DF_CPU=16000000UL", "-Os", *STRICT, *baud,
               *[f"-DVRADIO_{k}={v}" for k, v in defines.items()], "-ffunction-sections", "-fdata-sections",
               "-Wl,--gc-sections", f"-I{ROOT / 'firmware' / 'core'}", f"-I{APP}", f"-I{BOARD}",
               PROGRAMS / f"vradio_{role}.c", APP / "nrf24l01.c", BOARD / "robot_board_atmega328p.c",
               ROOT / "firmware" / "boards" / "atmega328p" / "hal_atmega328p.c", "-o", elf])
    return elf


@pytest.fixture(scope="module")
def elves(tmp_path_factory) -> dict[str, Path]:
    require_tool("avr-gcc")
    out = tmp_path_factory.mktemp("vradio-elves")
    return {"ptx": build(out, "ptx"), "prx": build(out, "prx"),
            "ptx_arc1": build(out, "ptx", RETRANSMITS="1u", PACKETS="200u"),
            "ptx_polled": build(out, "ptx", USE_IRQ="0u", PACKETS="30u")}


@dataclass
class LinkRun:
    run: vr.VirtualRun
    init: tuple[int, int]                       # the PTX's nrf24l01_init result and its cycles
    sends: list[tuple[int, int, int]]           # (packet, poll_tx result, cycles)
    acks: list[tuple[int, int]]                 # (ACK payload number, its bytes right)
    counters: tuple[int, ...] | None            # the driver's sent lost retransmits received dropped
    received: list[tuple[int, int]]             # the PRX's (packet, its bytes right)
    radio: dict

    def times(self, result: int) -> list[int]:
        return [cycles for _, r, cycles in self.sends if r == result]


def link_run(config_file, out: Path, ptx: Path, duration: float, prx: Path | None = None, faults=(),
             finish: bool = True, **radio) -> LinkRun:
    """The PTX on the robot (and the PRX as the bridge) for duration s; finish: the PTX must have sent all."""
    run = vr.run(config_with(config_file, robot()), ptx, duration, list(faults), out, progress=False,
                 bridge_elf=prx, **radio)
    text = run.uart_path.read_bytes().decode("ascii")
    assert text.rstrip().endswith("D") or not finish, f"the PTX did not finish: {text[-300:]!r}"
    init = tuple(int(v) for v in re.search(r"^I (-?\d+) (\d+)$", text, re.M).groups())
    sends = [tuple(map(int, m)) for m in re.findall(r"^S (\d+) (-?\d+) (\d+)$", text, re.M)]
    acks = [tuple(map(int, m)) for m in re.findall(r"^A (\d+) (\d)$", text, re.M)]
    counters = re.search(r"^C ([\d ]+)$", text, re.M)
    received = []
    if prx is not None:
        received = [tuple(map(int, m)) for m in
                    re.findall(r"^R (\d+) (\d)$", run.bridge_uart_path.read_bytes().decode("ascii"), re.M)]
    return LinkRun(run, init, sends, acks, tuple(map(int, counters[1].split())) if counters else None, received,
                   run.summary["radio"])


@pytest.fixture(scope="module")
def clean(config_file, elves, tmp_path_factory) -> LinkRun:
    return link_run(config_file, tmp_path_factory.mktemp("vradio-clean"), elves["ptx"], 0.6, elves["prx"])


LOSS = 0.3


@pytest.fixture(scope="module")
def lossy(config_file, elves, tmp_path_factory) -> LinkRun:
    """ARC 1 (one retransmit), so that packets are also given up."""
    return link_run(config_file, tmp_path_factory.mktemp("vradio-lossy"), elves["ptx_arc1"], 1.6, elves["prx"],
                    radio_loss=LOSS, radio_seed=7)


# ---------------------------------------------------------------- no emulator

@pytest.mark.parametrize("key, value", [("radio_loss", 1.5), ("radio_loss", -0.1), ("radio_delay_us", -1.0),
                                        ("radio_seed", -1), ("radio_seed", 0.5)])
def test_radio_numbers_out_of_range_are_refused_naming_the_option(config_file, tmp_path, key, value):
    elf = tmp_path / "fw.elf"
    elf.write_bytes(b"")
    option = "--" + key.replace("_", "-")
    with pytest.raises(ConfigError, match=re.escape(option)):
        vr.command(config_with(config_file, robot()), elf, 1.0, [], tmp_path, **{key: value})


def test_the_radio_fault_is_a_fault_kind():
    assert vr.parse_fault("radio@0.5") == vr.Fault("radio", 0.5)


# ---------------------------------------------------------------- on the virtual robot

@pytest.mark.emulator
def test_without_loss_every_packet_is_delivered_once_and_acknowledged_with_its_ack_payload(clean):
    assert clean.init[0] == 0 and clean.counters is not None
    assert [(k, r) for k, r, _ in clean.sends] == [(k, SENT) for k in range(PACKETS)]
    assert clean.received == [(k, 1) for k in range(PACKETS)]
    assert clean.acks == [(k, 1) for k in range(PACKETS)], "ACK payload k rides on packet k's acknowledgement"
    sent, lost, retransmits, received, dropped = clean.counters
    assert (sent, lost, retransmits, received, dropped) == (PACKETS, 0, 0, PACKETS, 0)
    radio = clean.radio
    assert radio["robot_packets"] == radio["air_packets"] == radio["acks_received"] == PACKETS
    assert radio["robot_retransmits"] == radio["air_lost_packets"] == radio["air_lost_acks"] == 0
    assert radio["bridge_packets_received"] == radio["bridge_acks_sent"] == PACKETS


@pytest.mark.emulator
def test_a_packet_takes_its_settling_and_air_times(clean):
    """From the send to TX_DS: CE pulse, 130 us settling, the packet, 130 us turnaround, the ACK with its
    32-byte payload, plus what the driver does around them over the SPI (one 33-byte write, a few short
    commands: under 300 us at 4 MHz SPI)."""
    radio_us = SETTLE_US + air_us(PAYLOAD) + SETTLE_US + air_us(PAYLOAD)
    for t in clean.times(SENT):
        assert radio_us * CYCLES_PER_US < t < (radio_us + 300) * CYCLES_PER_US


@pytest.mark.emulator
def test_the_air_delay_adds_to_the_packet_and_to_its_ack(config_file, elves, clean, tmp_path):
    delay_us = 40
    slow = link_run(config_file, tmp_path, elves["ptx"], 0.6, elves["prx"], radio_delay_us=delay_us)
    assert [r for _, r, _ in slow.sends] == [SENT] * PACKETS
    mean = lambda ts: sum(ts) / len(ts)
    assert abs(mean(slow.times(SENT)) - mean(clean.times(SENT)) - 2 * delay_us * CYCLES_PER_US) < POLL_CYCLES


@pytest.mark.emulator
def test_an_ack_later_than_the_retransmit_delay_does_not_count(config_file, elves, tmp_path):
    """2 delays + the PRX's turnaround beyond ARD: the ACKs come too late, every packet is given up after
    its retransmits, though the bridge received each once (the repeats are duplicates)."""
    delay_us = (ARD_US - SETTLE_US) / 2 + 20
    late = link_run(config_file, tmp_path, elves["ptx_polled"], 0.8, elves["prx"], radio_delay_us=delay_us)
    n = len(late.sends)
    assert n == 30 and [r for _, r, _ in late.sends] == [LOST] * n
    assert late.received == [(k, 1) for k in range(n)]
    assert late.radio["bridge_duplicates"] == 15 * n and late.radio["acks_received"] == 0
    assert late.counters[:3] == (0, n, 15 * n)


@pytest.mark.emulator
def test_with_loss_retransmits_happen_and_the_shares_are_binomial(lossy):
    """Each frame lost with LOSS on its own: an attempt succeeds with q = (1 - LOSS)^2; with ARC 1 a packet
    is given up with (1 - q)^2, needs its retransmit with 1 - q, reaches the bridge with 1 - LOSS^2."""
    radio, n = lossy.radio, len(lossy.sends)
    q = (1 - LOSS) ** 2
    assert n == 200
    assert within_binomial(radio["air_lost_packets"], radio["air_packets"], LOSS)
    assert within_binomial(radio["air_lost_acks"], radio["air_acks"], LOSS)
    lost = sum(1 for _, r, _ in lossy.sends if r == LOST)
    assert lost > 0 and within_binomial(lost, n, (1 - q) ** 2)
    assert within_binomial(radio["robot_retransmits"], n, 1 - q)
    assert within_binomial(len(lossy.received), n, 1 - LOSS ** 2)
    # the firmware's view and the model's agree
    sent, lost_driver, retransmits, received, _ = lossy.counters
    assert (sent, lost_driver, retransmits) == (n - lost, lost, radio["robot_retransmits"])
    assert radio["robot_max_rt"] == lost and radio["acks_received"] == sent
    assert radio["air_packets"] == n + retransmits
    assert radio["air_acks"] == radio["bridge_acks_sent"] == radio["air_packets"] - radio["air_lost_packets"]


@pytest.mark.emulator
def test_a_repeated_packet_is_acknowledged_but_not_delivered_twice(lossy):
    numbers = [k for k, _ in lossy.received]
    assert lossy.radio["bridge_duplicates"] > 0
    assert len(set(numbers)) == len(numbers) and numbers == sorted(numbers)
    assert all(ok for _, ok in lossy.received)
    assert lossy.radio["bridge_packets_received"] == len(numbers)
    delivered = {k for k, r, _ in lossy.sends if r == SENT}
    assert delivered <= set(numbers), "an acknowledged packet the bridge never received"


@pytest.mark.emulator
def test_ack_payloads_reach_the_ptx_in_order_with_their_bytes(lossy):
    """An ACK payload is released only by a new packet: the PTX reads each at most once, in order, one with
    every acknowledgement (the PRX always has one queued)."""
    numbers = [k for k, _ in lossy.acks]
    assert all(ok for _, ok in lossy.acks)
    assert numbers == sorted(set(numbers))
    assert len(numbers) == lossy.radio["acks_received"] == lossy.radio["ack_payloads_received"]
    assert numbers[-1] < len(lossy.received)


@pytest.mark.emulator
def test_without_a_bridge_every_packet_is_retransmitted_then_lost(config_file, elves, tmp_path):
    """No bridge: the robot's radio is there, nobody answers.  ARC 15 and ARC 1 differ by 14 attempts of
    air time + ARD each."""
    runs = {arc: link_run(config_file, tmp_path / f"arc{arc}", elves[name], 0.5, finish=False)
            for arc, name in ((15, "ptx"), (1, "ptx_arc1"))}
    for arc, link in runs.items():
        assert link.init[0] == 0 and link.sends and [r for _, r, _ in link.sends] == [LOST] * len(link.sends)
        n, radio = len(link.sends), link.radio           # the run ends with one more packet on its way
        assert radio["robot_max_rt"] == n and radio["robot_packets"] in (n, n + 1) and radio["acks_received"] == 0
        assert arc * n <= radio["robot_retransmits"] <= arc * (n + 1)
        assert radio["bridge_ended"] == "none"
    mean = {arc: sum(link.times(LOST)) / len(link.times(LOST)) for arc, link in runs.items()}
    assert abs(mean[15] - mean[1] - 14 * (air_us(PAYLOAD) + ARD_US) * CYCLES_PER_US) < POLL_CYCLES


@pytest.mark.emulator
def test_a_missing_radio_is_the_drivers_init_error_not_a_hang(config_file, elves, clean, tmp_path):
    """The radio fault from boot: MISO reads 0x00, nrf24l01_init gives up after its 100 ms bound; the
    present radio answers after its power-on reset (VROBOT_NRF_POR_US, 10 ms) and powers up in 5 ms."""
    missing = link_run(config_file, tmp_path, elves["ptx"], 0.3, elves["prx"], faults=["radio@0"])
    assert missing.init[0] == ERR_MISSING and not missing.sends
    assert 100_000 * CYCLES_PER_US <= missing.init[1] < 110_000 * CYCLES_PER_US
    assert missing.radio["air_packets"] == 0 and missing.radio["bridge_packets_received"] == 0
    assert missing.run.summary["ended"] == "duration"
    assert (10_000 + 5_000) * CYCLES_PER_US <= clean.init[1] < (10_000 + 5_000 + 1_000) * CYCLES_PER_US


@pytest.mark.emulator
def test_the_bridge_pty_passes_bytes_both_ways_while_the_run_goes_on(config_file, elves, tmp_path):
    sent = bytes([0, 1, 65, 250, 255])
    got = bytearray()
    seen: list[str] = []
    stop = threading.Event()

    def on_pty(path: str) -> None:
        seen.append(path)
        port = serial.Serial(path, timeout=0.05)

        def read() -> None:
            try:
                while not stop.is_set():
                    got.extend(port.read(4096))
            except serial.SerialException:      # the program closed the pty's master
                pass
            port.close()
        threading.Thread(target=read, daemon=True).start()
        port.write(sent)

    run = vr.run(config_with(config_file, robot()), elves["ptx"], 0.6, [], tmp_path, progress=False,
                 bridge_elf=elves["prx"], on_pty=on_pty)
    time.sleep(0.3)                             # the last bytes through the pty
    stop.set()
    assert seen == [run.pty_path] and Path(seen[0]).name.isdigit()
    assert (tmp_path / vr.BRIDGE_PTY_FILE).read_text().strip() == seen[0]
    text = got.decode("ascii")
    assert [int(b) for b in re.findall(r"^E (\d+)$", text, re.M)] == list(sent)
    assert re.findall(r"^R (\d+) 1$", text, re.M) == [str(k) for k in range(PACKETS)]
    assert run.summary["radio"]["bridge_uart_bytes_in"] == len(sent) and run.summary["radio"]["pty_dropped"] == 0
    assert got == run.bridge_uart_path.read_bytes()


@pytest.mark.emulator
def test_bad_radio_options_of_the_program_are_one_line_and_exit_2(config_file, elves, tmp_path):
    argv, _, _ = vr.command(config_with(config_file, robot()), elves["ptx"], 0.1, [], tmp_path)
    for extra, word in ((["--radio-loss", "2"], "--radio-loss"), (["--bridge-pty", "x"], "--bridge-pty"),
                        (["--radio-seed", "1.5"], "--radio-seed")):
        done = subprocess.run(argv + extra, capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and word in done.stderr
