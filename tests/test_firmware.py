"""Firmware: build the stub image for every target and run it over the serial protocol.

Targets: ``stm32f1`` in QEMU stm32vldiscovery (-icount), ``atmega328p`` in
QEMU uno, ``host`` on a pseudo-terminal; BENCH images in simavr
(cycle-accurate) and QEMU.  The stub controller (firmware/stub/) is modelled
exactly by :class:`StubModel`, so every control value, overflow count and
learned-parameter image the board sends is checked bit for bit.

Every read has a timeout: a silent board fails the test with the emulator's
log, nothing hangs.
"""

from __future__ import annotations

import os
import random
import re
import struct
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import serial

from hil import emulators
from hil import protocol as P
from hil.harness import Board

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
TARGETS = ("stm32f1", "atmega328p", "host")
BOARDS = [pytest.param("stm32f1", marks=pytest.mark.emulator),     # in QEMU; the host build on a pty
          pytest.param("atmega328p", marks=pytest.mark.emulator), "host"]
REPLY_TIMEOUT_S = 5.0          # one reply; generous for a loaded 2-core CI machine
SYNC_TIMEOUT_S = 15.0          # board up and answering INFO
BUILD_TIMEOUT_S = 240

# ---- stub controller model (firmware/stub/stub_controller.h) --------------------------

K_Q16 = 131072                 # 2.0
U_MAX = 6553600                # 100.0
THETA_MAX = 65536000           # 1000.0
INT32_MAX = 2**31 - 1
N_THETA = 16
MAGIC = 0x3349
IMAGE_BYTES = 4 + 4 * N_THETA + 2
INPUT_BYTES = 16
TS_US = 1000
Q = 65536


def _tdiv(a: int, b: int) -> int:
    """C integer division (toward zero)."""
    q = abs(a) // b
    return q if a >= 0 else -q


class StubModel:
    def __init__(self) -> None:
        self.theta = [0] * N_THETA
        self.steps = 0
        self.overflows = 0

    def _sat(self, v: int, lim: int) -> int:
        if v > lim:
            self.overflows += 1
            return lim
        if v < -lim:
            self.overflows += 1
            return -lim
        return v

    def step(self, y: int, r0: int) -> int:
        e = self._sat(y - r0, INT32_MAX)
        u = self._sat(_tdiv(-(K_Q16 * e), 65536), U_MAX)
        j = self.steps % N_THETA
        self.theta[j] = self._sat(self.theta[j] + _tdiv(e, 16) + 1, THETA_MAX)
        self.steps += 1
        return u

    def image(self) -> bytes:
        return make_image(self.theta)


def make_image(theta, magic: int = MAGIC, version: int = 1, count: int = N_THETA) -> bytes:
    body = struct.pack("<HBB", magic, version, count) + struct.pack(f"<{N_THETA}i", *theta)
    return body + struct.pack("<H", P.crc16(body))


INIT_IMAGE = make_image([0] * N_THETA)


def meas(y: int, r0: int = 0, r1: int = 0, r2: int = 0) -> bytes:
    return P.pack_meas([y, r0, r1, r2], P.Numeric.FIXED)


# ---- build ----------------------------------------------------------------------------

def _make(target: str, out: Path, bench: bool) -> tuple[Path, str]:
    cmd = ["make", "-C", str(FIRMWARE), f"TARGET={target}", f"OUT={out}"] + (["BENCH=1"] if bench else [])
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    except FileNotFoundError:
        pytest.fail("make not found")
    text = res.stdout + res.stderr
    if res.returncode != 0:
        pytest.fail(f"firmware build failed: {' '.join(cmd)}\n{text[-3000:]}")
    return out / "fw.elf", text


@pytest.fixture(scope="session")
def firmware(tmp_path_factory):
    """Build the stub firmware and BENCH image for every target (in parallel, once)."""
    root = tmp_path_factory.mktemp("firmware")
    jobs = [(t, b) for t in TARGETS for b in (False, True)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda tb: _make(tb[0], root / f"{tb[0]}{'-bench' if tb[1] else ''}", tb[1]),
                                jobs))
    return {job: res for job, res in zip(jobs, results)}


# ---- link ---------------------------------------------------------------------------------

class Link:
    """One serial connection to a board, with the protocol's framing and timeouts."""

    def __init__(self, board: emulators.Emulator, target: str) -> None:
        self.board = board
        self.target = target
        self.ser = serial.serial_for_url(board.url, timeout=0.02, write_timeout=REPLY_TIMEOUT_S)
        self.dec = P.Decoder()
        self.queue: list[P.Frame] = []
        self.seq = 0
        self.last_board_seq: int | None = None
        self.start_seq = 0                        # realtime: seq of the START
        self.rt_tick = 0                          # realtime: board period of the last CTRL read

    def close(self) -> None:
        self.ser.close()

    def fail(self, what: str) -> None:
        pytest.fail(f"{self.target}: {what}\n--- emulator log ({self.board.log}) ---\n{self.board.log_tail(1500)}")

    def next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFFFF
        return self.seq

    def send(self, type_: int, payload: bytes = b"", seq: int | None = None) -> int:
        seq = self.next_seq() if seq is None else seq
        self.ser.write(P.encode(P.Frame(type_, seq, payload)))
        return seq

    def send_raw(self, data: bytes) -> None:
        for i in range(0, len(data), 64):
            self.ser.write(data[i:i + 64])

    def _pump(self) -> None:
        data = self.ser.read(1)                   # returns at the first byte (or after 20 ms)
        if data:
            data += self.ser.read(self.ser.in_waiting)
            self.queue += self.dec.feed(data)

    def recv(self, types, seq: int | None = None, timeout: float = REPLY_TIMEOUT_S, what: str = "") -> P.Frame:
        """The next frame of one of ``types`` (and ``seq``); other frames are dropped."""
        types = (types,) if isinstance(types, int) else tuple(types)
        deadline = time.monotonic() + timeout
        while True:
            while self.queue:
                f = self.queue.pop(0)
                if f.type in types and (seq is None or f.seq == seq):
                    return f
            if time.monotonic() > deadline:
                names = "/".join(P.MsgType(t).name for t in types)
                self.fail(f"board silent: no {names}{'' if seq is None else f' seq={seq}'} "
                          f"within {timeout:.0f} s {what}".rstrip())
            self._pump()

    def frames_for(self, duration: float) -> list[P.Frame]:
        """Every frame received during ``duration`` seconds."""
        deadline = time.monotonic() + duration
        while time.monotonic() < deadline:
            self._pump()
        out, self.queue = self.queue, []
        return out

    def request(self, type_: int, payload: bytes, reply: int, what: str = "") -> P.Frame:
        seq = self.send(type_, payload)
        return self.recv(reply, seq, what=what or f"(request {P.MsgType(type_).name})")

    def ack(self, type_: int, payload: bytes = b"") -> P.Ack:
        seq = self.send(type_, payload)
        f = self.recv(P.ACK, seq, what=f"(ACK of {type_:#04x})")
        a = P.unpack_ack(f.payload)
        assert a.acked_type == type_, f"ACK for {a.acked_type:#x}, expected {type_:#x}"
        return a

    def ctrl(self, payload: bytes) -> tuple[list[int], P.Diagnostics, int]:
        seq = self.send(P.MEAS, payload)
        f = self.recv(P.CTRL, seq, what="(CTRL for MEAS)")
        u, d = P.unpack_ctrl(f.payload, 1, P.Numeric.FIXED)
        return u, d, f.seq

    def read_image(self, offset: int = 0, length: int = IMAGE_BYTES) -> bytes:
        out = b""
        while length > 0:
            n = min(length, 48)
            f = self.request(P.PARAM_READ, P.pack_param_read(offset, n), P.PARAM_DATA)
            off, data = P.unpack_param_data(f.payload)
            assert off == offset and len(data) == n, f"PARAM_DATA offset {off} len {len(data)}"
            out += data
            offset += n
            length -= n
        return out

    def write_image(self, image: bytes, chunk: int = 32) -> None:
        for off in range(0, len(image), chunk):
            a = self.ack(P.PARAM_WRITE, P.pack_param_write(off, image[off:off + chunk]))
            assert a.status == P.AckStatus.OK, f"PARAM_WRITE at {off}: status {a.status}"

    def sync(self) -> P.Info:
        """INFO until answered: bytes sent while a board boots (UART not yet on) are lost."""
        deadline = time.monotonic() + SYNC_TIMEOUT_S
        while time.monotonic() < deadline:
            self.ser.write(b"\x00")                       # end whatever partial frame the board holds
            seq = self.send(P.INFO)
            t = time.monotonic() + 0.3
            while time.monotonic() < t:
                self._pump()
                for f in self.queue:
                    if f.type == P.INFO_REPLY and f.seq == seq:
                        self.queue.clear()
                        return P.unpack_info(f.payload)
        self.fail(f"board silent: no INFO_REPLY within {SYNC_TIMEOUT_S:.0f} s of start")


def _start(target: str, elf: Path, log_dir: Path):
    if target == "stm32f1":
        return emulators.qemu_stm32f1(elf, icount=True, log_dir=log_dir)
    if target == "atmega328p":
        return emulators.qemu_atmega328p(elf, log_dir=log_dir)
    return emulators.host_pty(elf, log_dir=log_dir)


@pytest.fixture(params=BOARDS)
def link(request, firmware, tmp_path):
    target = request.param
    elf, _ = firmware[(target, False)]
    with _start(target, elf, tmp_path) as board:
        lk = Link(board, target)
        try:
            lk.sync()
            yield lk
        finally:
            lk.close()
        assert board.process.poll() is None, f"{target}: emulator died: {board.log_tail(800)}"


# ---- tests: build -----------------------------------------------------------------------------

@pytest.mark.parametrize("bench", [False, True], ids=["serve", "bench"])
@pytest.mark.parametrize("target", TARGETS)
def test_build_is_warning_free_and_fits(firmware, target, bench):
    elf, log = firmware[(target, bench)]
    assert elf.is_file()
    assert "warning" not in log.lower(), log
    m = re.search(r"^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+[0-9a-f]+\s+\S*fw\.elf$", log, re.M)
    assert m, f"no size output in the build log:\n{log[-1500:]}"
    text, data, bss = map(int, m.groups())
    if target == "atmega328p":
        assert (elf.parent / "fw.hex").is_file()
        assert text + data <= 32 * 1024
        assert data + bss <= 2048 - 256, f"RAM {data + bss} B leaves < 256 B of stack"
    elif target == "stm32f1":
        assert (elf.parent / "fw.hex").is_file() and (elf.parent / "fw.bin").is_file()
        assert text + data <= 128 * 1024 and data + bss <= 8 * 1024 - 1024


# ---- tests: protocol ------------------------------------------------------------------------------

def test_info(link):
    seq = link.send(P.INFO)
    info = P.unpack_info(link.recv(P.INFO_REPLY, seq).payload)
    assert info == P.Info(protocol_version=P.REVISION, numeric=P.Numeric.FIXED, n_channels=1, reserved=0,
                          input_bytes=INPUT_BYTES, output_bytes=4, export_bytes=IMAGE_BYTES, ts_us=TS_US,
                          prefix="stub")


def test_lockstep_control_matches_model(link):
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
    model = StubModel()
    rng = random.Random(7)
    for i in range(40):
        y = rng.randint(-3 * Q, 3 * Q)
        r0 = rng.randint(-2 * Q, 2 * Q)
        if i in (11, 12):
            y = 80 * Q                                     # saturates u at -100
        if i == 20:
            y, r0 = 2**31 - 1, -2**31                      # the error itself overflows int32
        u, d, _ = link.ctrl(meas(y, r0, rng.randint(-Q, Q), rng.randint(-Q, Q)))
        assert u == [model.step(y, r0)], f"step {i}: y={y} r={r0}"
        assert d.overflow_count == model.overflows, f"step {i}"
        assert d.faults & ~P.Fault.DEADLINE_MISS == 0
        assert d.rx_errors == 0            # also if the board came up in the middle of a sync INFO
        if link.target == "stm32f1":                    # instructions: deterministic, never 0
            assert 0 < d.step_cycles < 100_000
        elif link.target == "host":                     # ns, minus the clock's own cost: may be 0
            assert d.step_cycles < 1_000_000            # (QEMU avr's timer is not cycle-accurate)
    assert model.overflows >= 4
    # the learned parameters moved exactly as the model's
    assert link.read_image() == model.image()
    assert link.ack(P.STOP).status == P.AckStatus.OK


def test_lockstep_retransmission_is_not_stepped_twice(link):
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
    model = StubModel()
    seq = link.send(P.MEAS, meas(Q))
    first = link.recv(P.CTRL, seq)
    assert P.unpack_ctrl(first.payload, 1, 0)[0] == [model.step(Q, 0)]
    link.send(P.MEAS, meas(5 * Q), seq=seq)                  # same seq: the same CTRL, no step
    assert link.recv(P.CTRL, seq).payload == first.payload
    assert link.ctrl(meas(3 * Q))[0] == [model.step(3 * Q, 0)]
    assert link.read_image() == model.image()
    # RESET forgets the last seq (and the learned state)
    assert link.ack(P.RESET).status == P.AckStatus.OK
    model = StubModel()
    seq = link.seq
    link.send(P.MEAS, meas(2 * Q), seq=seq)
    u, d = P.unpack_ctrl(link.recv(P.CTRL, seq).payload, 1, 0)
    assert u == [model.step(2 * Q, 0)] and d.overflow_count == 0
    assert link.read_image() == model.image()


def test_bad_input_length_gives_safe_output(link):
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
    u, d, _ = link.ctrl(meas(5 * Q))
    assert u == [-10 * Q]
    for bad in (b"", meas(Q)[:-1], meas(Q) + b"\x00"):
        seq = link.send(P.MEAS, bad)
        u, d = P.unpack_ctrl(link.recv(P.CTRL, seq).payload, 1, P.Numeric.FIXED)
        assert u == [0] and d.faults & P.Fault.BAD_INPUT_LENGTH, (len(bad), d)
    u, d, _ = link.ctrl(meas(Q))                      # a good MEAS steps again, no fault
    assert u == [-2 * Q] and d.faults & P.Fault.BAD_INPUT_LENGTH == 0


def test_command_state_and_length_checks(link):
    # stopped: MEAS is refused, parameters may be written
    assert link.ack(P.MEAS, meas(Q)).status == P.AckStatus.BAD_STATE
    assert link.ack(0x42).status == P.AckStatus.UNKNOWN_TYPE
    assert link.ack(P.CTRL, b"\x00" * 16).status == P.AckStatus.UNKNOWN_TYPE   # a reply type sent to the board
    assert link.ack(P.START, b"\x00").status == P.AckStatus.BAD_LENGTH
    assert link.ack(P.START, struct.pack("<BH", 7, 5)).status == P.AckStatus.BAD_LENGTH   # no such mode
    assert link.ack(P.PARAM_READ, b"\x00\x00").status == P.AckStatus.BAD_LENGTH
    assert link.ack(P.PARAM_READ, struct.pack("<HB", 0, 0)).status == P.AckStatus.BAD_LENGTH
    assert link.ack(P.PARAM_READ, struct.pack("<HB", IMAGE_BYTES - 3, 4)).status == P.AckStatus.BAD_OFFSET
    assert link.ack(P.PARAM_READ, struct.pack("<HB", 0xFFFF, 1)).status == P.AckStatus.BAD_OFFSET
    assert link.ack(P.PARAM_WRITE, b"\x00").status == P.AckStatus.BAD_LENGTH
    assert link.ack(P.PARAM_WRITE, P.pack_param_write(IMAGE_BYTES - 1, b"\x00\x00")).status == P.AckStatus.BAD_OFFSET
    assert link.read_image(IMAGE_BYTES - 1, 1) == INIT_IMAGE[-1:]
    for t in (P.RESET, P.PARAM_COMMIT, P.INFO):                # empty-payload requests
        assert link.ack(t, b"\x00").status == P.AckStatus.BAD_LENGTH
    # running: parameters are read-only, START needs a STOP first
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
    assert link.ack(P.START, P.pack_start(P.Mode.REALTIME, 5)).status == P.AckStatus.BAD_STATE
    assert link.ack(P.PARAM_WRITE, P.pack_param_write(0, b"\x00")).status == P.AckStatus.BAD_STATE
    assert link.ack(P.PARAM_COMMIT).status == P.AckStatus.BAD_STATE
    assert link.read_image() == INIT_IMAGE
    assert link.ctrl(meas(Q))[0] == [-2 * Q]                    # still lockstep
    # STOP stops whatever its payload (and says the payload was wrong)
    assert link.ack(P.STOP, b"\x01").status == P.AckStatus.BAD_LENGTH
    assert link.ack(P.MEAS, meas(Q)).status == P.AckStatus.BAD_STATE
    assert link.ack(P.STOP).status == P.AckStatus.OK            # also when already stopped


def _bad_crc_frame(frame: P.Frame) -> bytes:
    dec = bytearray(P.decoded_bytes(frame))
    dec[5] ^= 0x5A
    return P.cobs_encode(bytes(dec)) + b"\x00"


def test_garbage_is_counted_and_dropped(link):
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
    model = StubModel()
    u, d, _ = link.ctrl(meas(Q))
    assert u == [model.step(Q, 0)]
    base = d.rx_errors
    rng = random.Random(1234)
    good = P.encode(P.Frame(P.MEAS, 999, meas(3 * Q)))
    body = struct.pack("<BBH", 2, P.INFO, 5)                        # protocol version 2
    bad = [
        _bad_crc_frame(P.Frame(P.MEAS, 77, meas(Q))),               # CRC error
        good[:7] + b"\x00",                                         # cut short: framing error
        P.cobs_encode(b"\x01\x08\x05") + b"\x00",                  # shorter than a header + CRC
        b"\x55" * 300 + b"\x00",                                    # longer than the receiver buffer
        P.cobs_encode(struct.pack("<BBH", 1, P.MEAS, 3) + bytes(201) + b"\x00\x00") + b"\x00",  # payload > 200
        P.cobs_encode(body + struct.pack("<H", P.crc16(body))) + b"\x00",                      # version
        bytes(rng.randrange(256) for _ in range(600)) + b"\x00",    # noise
    ]
    expected = 0
    for chunk in bad:
        mirror = P.Decoder()
        mirror.feed(b"\x00")                                       # in sync, as the board
        assert mirror.feed(chunk) == []
        expected += mirror.rx_errors
        assert mirror.rx_errors >= 1
        link.send_raw(chunk)
        u, d, _ = link.ctrl(meas(2 * Q))                           # still answers, counted exactly
        assert u == [model.step(2 * Q, 0)]
        assert d.rx_errors == base + expected, (chunk[:16], d)
    info = P.unpack_info(link.request(P.INFO, b"", P.INFO_REPLY).payload)
    assert info.prefix == "stub"
    # nothing of the garbage reached the controller
    assert link.read_image() == model.image()


def test_reset_starts_the_receive_counters_anew(link):
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
    link.send_raw(_bad_crc_frame(P.Frame(P.MEAS, 77, meas(Q))))
    assert link.ctrl(meas(Q))[1].rx_errors == 1
    assert link.ack(P.RESET).status == P.AckStatus.OK
    assert link.ctrl(meas(Q))[1].rx_errors == 0                   # the session's dropped frames


def test_param_write_commit_read_back(link):
    # learn something, read it, wipe it, write it back
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
    model = StubModel()
    for i in range(21):
        y = (i * 7919 % 13 - 6) * Q // 3
        assert link.ctrl(meas(y))[0] == [model.step(y, 0)]
    assert link.ack(P.STOP).status == P.AckStatus.OK
    learned = link.read_image()
    assert learned == model.image() and learned != INIT_IMAGE
    assert link.ack(P.RESET).status == P.AckStatus.OK
    assert link.read_image() == INIT_IMAGE
    link.write_image(learned, chunk=32)
    assert link.ack(P.PARAM_COMMIT).status == P.AckStatus.OK
    assert link.read_image() == learned
    # an arbitrary valid image, written in odd-sized chunks
    theta = [(-1) ** k * (k * 123457 + 99) for k in range(N_THETA)]
    image = make_image(theta)
    link.write_image(image, chunk=13)
    assert link.ack(P.PARAM_COMMIT).status == P.AckStatus.OK
    assert link.read_image() == image
    # and the controller runs on from it
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
    m2 = StubModel()
    m2.theta = list(theta)
    u, d, _ = link.ctrl(meas(Q))
    assert u == [m2.step(Q, 0)] and d.faults & ~P.Fault.DEADLINE_MISS == 0   # (QEMU uno times in host time)
    assert link.ack(P.STOP).status == P.AckStatus.OK
    assert link.read_image() == m2.image()


REFUSAL = {"data": P.AckStatus.BAD_CRC, "crc": P.AckStatus.BAD_CRC, "magic": P.AckStatus.BAD_HEADER,
           "range": P.AckStatus.OUT_OF_RANGE, "partial": P.AckStatus.BAD_CRC}


@pytest.mark.parametrize("corruption", list(REFUSAL))
def test_corrupted_image_is_refused_and_the_parameters_stay(link, corruption):
    """Issue 11 item 2: staged bytes are not the controller's until a good commit; START waits for one."""
    good_theta = [(-1) ** k * k * 5000 for k in range(N_THETA)]
    link.write_image(make_image(good_theta))
    assert link.ack(P.PARAM_COMMIT).status == P.AckStatus.OK
    theta = [k * 1000 for k in range(N_THETA)]
    image = bytearray(make_image(theta))
    if corruption == "data":
        image[10] ^= 0x01
    elif corruption == "crc":
        image[-1] ^= 0x80
    elif corruption == "magic":
        image[:] = make_image(theta, magic=0x1234)
    elif corruption == "range":
        image[:] = make_image([THETA_MAX + 1] + theta[1:])
    link.write_image(bytes(image[:40]) if corruption == "partial" else bytes(image))
    assert link.read_image() == make_image(good_theta)              # written, not committed: not applied
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.PARAMS_PENDING
    assert link.ack(P.MEAS, meas(Q)).status == P.AckStatus.BAD_STATE   # not running
    assert link.ack(P.PARAM_COMMIT).status == REFUSAL[corruption]
    assert link.read_image() == make_image(good_theta)              # refused: the previous parameters
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.PARAMS_PENDING
    if corruption == "magic":                                       # RESET discards the update
        assert link.ack(P.RESET).status == P.AckStatus.OK
        good_theta = [0] * N_THETA
    else:                                                           # so does a good commit
        link.write_image(make_image(good_theta))
        assert link.ack(P.PARAM_COMMIT).status == P.AckStatus.OK
    assert link.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
    model = StubModel()
    model.theta = list(good_theta)
    u, d, _ = link.ctrl(meas(Q))
    assert u == [model.step(Q, 0)] and d.faults & ~P.Fault.DEADLINE_MISS == 0   # (QEMU uno times in host time)
    assert link.ack(P.STOP).status == P.AckStatus.OK
    assert link.read_image() == model.image()


def _rt_ctrl(link: Link, what: str = "(realtime CTRL)"):
    f = link.recv(P.CTRL, what=what)
    u, d = P.unpack_ctrl(f.payload, 1, P.Numeric.FIXED)
    period = (f.seq - link.start_seq) & 0xFFFF                # a realtime CTRL's seq: START's + its period
    if link.last_board_seq is not None:
        assert 0 < (f.seq - link.last_board_seq) & 0xFFFF < 0x8000, "realtime CTRL: period not increasing"
    link.rt_tick = period
    link.last_board_seq = f.seq
    return u[0], d


def _rt_start(link: Link, timeout: int) -> None:
    """START realtime; the CTRLs that follow are periods 1, 2, ..."""
    link.last_board_seq, link.rt_tick = None, 0
    link.start_seq = link.send(P.START, P.pack_start(P.Mode.REALTIME, timeout))
    assert P.unpack_ack(link.recv(P.ACK, link.start_seq).payload).status == P.AckStatus.OK


def _rt_meas(link: Link, payload: bytes, period_offset: int = 1) -> None:
    """A realtime MEAS for the period after the last CTRL read, plus period_offset - 1."""
    link.send(P.MEAS, payload, (link.start_seq + link.rt_tick + period_offset) & 0xFFFF)


def _rt_catch_up(link: Link) -> tuple[int, P.Diagnostics]:
    """Read every CTRL that has arrived (at least one): rt_tick is then the board's period."""
    u, d = _rt_ctrl(link)
    link._pump()
    while any(f.type == P.CTRL for f in link.queue):
        u, d = _rt_ctrl(link)
    return u, d


def test_realtime_watchdog_falls_back_to_safe_output(link):
    timeout = 20                                           # periods (1 ms each)
    _rt_start(link, timeout)
    u, d = _rt_ctrl(link)                                  # before any MEAS: safe output, flagged
    assert u == 0 and d.faults & P.Fault.WATCHDOG_SAFE_OUTPUT and d.step_cycles == 0
    _rt_meas(link, meas(3 * Q))
    stepped = 0
    deadline = time.monotonic() + 20
    while True:                                            # safe ... then exactly `timeout` steps
        if time.monotonic() > deadline:
            link.fail(f"realtime: no WATCHDOG_SAFE_OUTPUT within 20 s ({stepped} stepped CTRLs)")
        u, d = _rt_ctrl(link)
        if d.faults & P.Fault.WATCHDOG_SAFE_OUTPUT:
            assert u == 0 and d.step_cycles == 0, d
            if stepped:
                break
        else:
            assert u == -6 * Q, d
            stepped += 1
    assert stepped == timeout, f"{stepped} periods stepped on one MEAS, expected {timeout}"
    for _ in range(3):                                     # still safe while silent
        u, d = _rt_ctrl(link)
        assert u == 0 and d.faults & P.Fault.WATCHDOG_SAFE_OUTPUT
    # a new MEAS brings the controller back; a bad one is dropped and flagged in the next CTRL
    _rt_catch_up(link)
    _rt_meas(link, meas(-Q))
    while (c := _rt_ctrl(link, "(realtime CTRL after a new MEAS)"))[1].faults & P.Fault.WATCHDOG_SAFE_OUTPUT:
        pass
    assert c[0] == 2 * Q
    _rt_meas(link, meas(Q)[:-2])
    while not (c := _rt_ctrl(link, "(CTRL flagging the bad MEAS)"))[1].faults & P.Fault.BAD_INPUT_LENGTH:
        pass
    assert c[0] in (2 * Q, 0)                              # the good MEAS's control, or safe if it timed out
    # STOP: acknowledged, then silence
    assert link.ack(P.STOP).status == P.AckStatus.OK
    late = [f for f in link.frames_for(0.3) if f.type == P.CTRL]
    assert late == [], f"{len(late)} CTRL frames after STOP"


def test_realtime_stale_measurements_are_dropped(link):
    """Issue 11 item 7: a MEAS counts by its seq (its period), not by its arrival: frames more than
    timeout periods away from the board's period clock, as a link's queue delivers them, are dropped
    and do not feed the watchdog.  START's seq is set so that the MEAS seqs wrap past 0xFFFF."""
    timeout = 20
    link.seq = 0xFFFC                                      # START seq 0xFFFD: period 3 is seq 0x0000
    _rt_start(link, timeout)
    _rt_catch_up(link)
    _rt_meas(link, meas(3 * Q))                            # fresh: stepped on
    while (c := _rt_ctrl(link, "(CTRL on the fresh MEAS)"))[1].faults & P.Fault.WATCHDOG_SAFE_OUTPUT:
        pass
    assert c[0] == -6 * Q and not c[1].faults & P.Fault.STALE_MEAS
    while not (c := _rt_ctrl(link, "(watchdog)"))[1].faults & P.Fault.WATCHDOG_SAFE_OUTPUT:
        pass
    _rt_catch_up(link)
    # a queue's worth of old frames (and one from too far ahead): none of them brings the control back
    _rt_meas(link, meas(5 * Q), 1000)                      # first: on QEMU uno's slow link (~2 KB/s) the
    for age in range(timeout + 2, timeout + 12):          # frames behind it arrive ~100 periods later
        _rt_meas(link, meas(5 * Q), 1 - age)
    flagged = 0
    for _ in range(3 * timeout):
        u, d = _rt_ctrl(link, "(CTRL after stale MEAS)")
        assert u == 0 and d.faults & P.Fault.WATCHDOG_SAFE_OUTPUT, (u, d)
        flagged += bool(d.faults & P.Fault.STALE_MEAS)
    assert flagged >= 1, "no CTRL flagged STALE_MEAS"
    _rt_catch_up(link)
    _rt_meas(link, meas(-Q))                               # fresh again: the controller is back
    while (c := _rt_ctrl(link, "(CTRL after a fresh MEAS)"))[1].faults & P.Fault.WATCHDOG_SAFE_OUTPUT:
        pass
    assert c[0] == 2 * Q
    assert link.ack(P.STOP).status == P.AckStatus.OK


def test_realtime_without_watchdog_and_reset_while_running(link):
    _rt_start(link, 0)
    link.send(P.MEAS, meas(80 * Q), 0x1234)                # no watchdog: any seq is taken                        # saturates: one overflow per step
    n, last_ov = 0, 0
    while n < 60:                                          # timeout 0: steps on the one MEAS forever
        u, d = _rt_ctrl(link)
        if n or not d.faults & P.Fault.WATCHDOG_SAFE_OUTPUT:
            assert u == -U_MAX and not d.faults & P.Fault.WATCHDOG_SAFE_OUTPUT, (n, d)
            assert d.overflow_count == last_ov + 1
            last_ov = d.overflow_count
            n += 1
    # RESET is allowed while running: the controller starts over and runs on
    assert link.ack(P.RESET).status == P.AckStatus.OK
    link.last_board_seq = None                             # (ack() skipped the CTRLs in between)
    u, d = _rt_ctrl(link)
    assert u == -U_MAX and d.overflow_count < last_ov
    ov = d.overflow_count
    u, d = _rt_ctrl(link)
    assert d.overflow_count == ov + 1
    assert link.ack(P.STOP).status == P.AckStatus.OK


def test_standalone_mode_steps_on_its_own(link):
    assert link.ack(P.START, struct.pack("<BH", 2, 0)).status == P.AckStatus.OK
    assert link.ack(P.MEAS, meas(Q)).status == P.AckStatus.BAD_STATE
    first = link.read_image()
    deadline = time.monotonic() + 10
    while link.read_image() == first:                  # the default hal_read_inputs: zeros -> theta += 1
        if time.monotonic() > deadline:
            link.fail("standalone: the learned parameters never changed")
        time.sleep(0.02)
    assert link.ack(P.STOP).status == P.AckStatus.OK
    frozen = link.read_image()
    time.sleep(0.05)
    assert link.read_image() == frozen
    assert [f for f in link.frames_for(0.1) if f.type == P.CTRL] == []


@pytest.mark.parametrize("target", BOARDS)
def test_a_frame_cut_at_boot_is_not_an_error(firmware, target, tmp_path):
    """The board's first bytes are the tail of a frame (QEMU stm32 drops what comes before the
    guest enables its USART): dropped without being counted; in sync, the same tail is counted."""
    elf, _ = firmware[(target, False)]
    cut = P.encode(P.Frame(P.MEAS, 9, meas(Q)))[4:]
    with _start(target, elf, tmp_path) as board:
        lk = Link(board, target)
        try:
            if target == "stm32f1":                 # let the guest enable its USART (the others keep the bytes)
                time.sleep(0.5)
            lk.send_raw(cut)
            assert P.unpack_info(lk.request(P.INFO, b"", P.INFO_REPLY).payload).prefix == "stub"
            assert lk.ack(P.START, P.pack_start(P.Mode.LOCKSTEP, 0)).status == P.AckStatus.OK
            assert lk.ctrl(meas(Q))[1].rx_errors == 0
            lk.send_raw(cut)
            assert lk.ctrl(meas(Q))[1].rx_errors == 1
        finally:
            lk.close()


@pytest.mark.parametrize("target", BOARDS)
def test_a_host_session_after_a_cut_frame_starts_clean(firmware, target, tmp_path):
    """The board holds a frame the last host cut off (killed mid-write): Board.connect is answered
    at its first INFO, and after its RESET the board counts no dropped frame."""
    elf, _ = firmware[(target, False)]
    with _start(target, elf, tmp_path) as emu, Board(emu.url, timeout_s=REPLY_TIMEOUT_S) as board:
        if target == "stm32f1":
            time.sleep(0.5)
        board.port.write(b"\x00" + P.encode(P.Frame(P.INFO, 1))[:5])
        assert board.connect().prefix == "stub" and board.stats.frames_sent == 1
        board.reset()
        board.start(P.Mode.LOCKSTEP)
        assert board.step(meas(Q), 1, P.Numeric.FIXED)[1].rx_errors == 0


# ---- tests: BENCH images --------------------------------------------------------------------------

ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _bench_values(text: str) -> list[int]:
    lines = [ANSI.sub("", ln).strip().rstrip(".") for ln in text.splitlines()]
    values = [int(m.group(1)) for ln in lines if (m := re.fullmatch(r"C (\d+)", ln))]
    assert "DONE" in lines, text[-500:]
    return values


@pytest.mark.emulator
def test_bench_simavr_cycle_counts(firmware):
    elf, _ = firmware[("atmega328p", True)]
    values = _bench_values(emulators.run_simavr(elf, timeout_s=60))
    assert len(values) == 64
    assert all(200 < v < 20000 for v in values), values          # CPU cycles of one stub step
    # cycle-accurate and deterministic: the same again
    assert _bench_values(emulators.run_simavr(elf, timeout_s=60)) == values


@pytest.mark.emulator
def test_bench_qemu_stm32f1_instruction_counts(firmware):
    elf, _ = firmware[("stm32f1", True)]
    values = _bench_values(emulators.run_qemu_serial_stdout(elf, "stm32f1", timeout_s=60))
    assert len(values) == 64
    assert all(0 < v < 20000 for v in values), values
    again = _bench_values(emulators.run_qemu_serial_stdout(elf, "stm32f1", timeout_s=60))
    assert again == values, "with -icount the instruction counts must repeat exactly"


@pytest.mark.emulator
def test_bench_qemu_atmega328p_and_host(firmware):
    elf, _ = firmware[("atmega328p", True)]
    assert len(_bench_values(emulators.run_qemu_serial_stdout(elf, "atmega328p", timeout_s=60))) == 64
    exe, _ = firmware[("host", True)]
    res = subprocess.run([str(exe)], capture_output=True, text=True, timeout=30)
    assert res.returncode == 0
    assert len(_bench_values(res.stdout)) == 64


# ---- tests: emulator launchers --------------------------------------------------------------------

def test_missing_emulator_is_one_clear_line(firmware, monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    elf, _ = firmware[("stm32f1", False)]
    for start, exe in ((lambda: emulators.qemu_stm32f1(elf), "qemu-system-arm"),
                       (lambda: emulators.qemu_atmega328p(elf), "qemu-system-avr")):
        with pytest.raises(emulators.EmulatorNotFound) as exc:
            with start():
                pass
        msg = str(exc.value)
        assert exe in msg and "\n" not in msg
    with pytest.raises(emulators.EmulatorNotFound, match="simavr"):
        emulators.run_simavr(elf, timeout_s=1)


@pytest.mark.emulator
def test_emulator_is_stopped_on_exception(firmware, tmp_path):
    elf, _ = firmware[("stm32f1", False)]
    with pytest.raises(RuntimeError, match="boom"):
        with emulators.qemu_stm32f1(elf, log_dir=tmp_path) as board:
            proc = board.process
            raise RuntimeError("boom")
    assert proc.poll() is not None
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)


@pytest.mark.emulator
def test_simavr_crash_is_reported_at_once(tmp_path):
    """A crashing image makes simavr wait for a debugger: reported at once, not a timeout."""
    src = tmp_path / "crash.c"
    src.write_text("#include <stdint.h>\n"
                   "volatile uint8_t big[1900];\n"
                   "static uint16_t rec(uint16_t n) { volatile uint8_t b[64]; b[0] = (uint8_t)n;\n"
                   "  return n ? (uint16_t)(rec((uint16_t)(n - 1)) + b[0]) : 0; }\n"
                   "int main(void) { big[0] = 1; return rec(100); }\n")
    elf = tmp_path / "crash.elf"
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-Os", str(src), "-o", str(elf)], check=True, timeout=60)
    t0 = time.monotonic()
    with pytest.raises(emulators.EmulatorError, match="crashed"):
        emulators.run_simavr(elf, timeout_s=30)
    assert time.monotonic() - t0 < 10
