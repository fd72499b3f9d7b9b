"""The host side of the serial link to a board running it3gen firmware.

:class:`Board` speaks the serial protocol (docs/protocol.md) over any pyserial
URL (``/dev/ttyUSB0``, ``socket://127.0.0.1:PORT`` for QEMU, a pty path for
the host build), with bounded waits and retries, and keeps the whole serial
log. It moves bytes and frames only; what they mean for a design is
:mod:`codegen.board`'s (this package imports nothing of ``codegen``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import serial

from . import protocol as proto


class BoardError(Exception):
    """The board did not answer, or answered wrongly; the message is one line."""


def realtime_baud(input_bytes: int, output_bytes: int, ts: float) -> int:
    """Baud (10 bits a byte, 8N1) a realtime run needs: one MEAS host to board and one CTRL board to
    host every period, each direction on its own wire, so the larger of the two frames sets it."""
    per_period = max(proto.wire_bytes(input_bytes), proto.wire_bytes(output_bytes + proto.DIAG_BYTES))
    return math.ceil(10 * per_period / ts)


@dataclasses.dataclass
class LinkStats:
    frames_sent: int = 0
    frames_received: int = 0
    timeouts: int = 0
    retries: int = 0
    latencies_s: list = dataclasses.field(default_factory=list)


class Board:
    """The protocol's host side on a pyserial URL, with a full serial log."""

    def __init__(self, url: str, timeout_s: float = 1.0, log_path: Path | None = None, baudrate: int = 1_000_000):
        try:
            self.port = serial.serial_for_url(url, baudrate=baudrate, timeout=0.02)
        except (serial.SerialException, OSError, ValueError) as err:
            raise BoardError(f"cannot open {url}: {err}") from None
        self.url = url
        self.timeout_s = timeout_s
        self.decoder = proto.Decoder()
        self.seq = 0
        self.start_seq = 0               # seq of the last START: realtime MEAS seqs count periods from it
        self.stats = LinkStats()
        self.pending: list[proto.Frame] = []
        self.log = open(log_path, "w", encoding="ascii") if log_path else None
        self.t0 = time.perf_counter()

    def close(self) -> None:
        try:
            self.port.close()
        finally:
            if self.log:
                self.log.close()

    def __enter__(self) -> "Board":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _log(self, direction: str, data: bytes) -> None:
        if self.log and data:
            self.log.write(f"{time.perf_counter() - self.t0:10.6f} {direction} {data.hex()}\n")

    def _write(self, data: bytes) -> None:
        self._log(">", data)
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as err:
            raise BoardError(f"write to {self.url} failed: {err}") from None

    def send(self, msg_type: int, payload: bytes = b"", seq: int | None = None) -> int:
        if seq is None:
            self.seq = (self.seq + 1) & 0xFFFF
            seq = self.seq
        self._write(proto.encode(proto.Frame(msg_type, seq, payload)))
        self.stats.frames_sent += 1
        return seq

    def receive(self, types: tuple[int, ...], seq: int | None, timeout_s: float) -> proto.Frame | None:
        """The next frame of one of ``types`` (and ``seq`` if given), or None on timeout."""
        deadline = time.perf_counter() + timeout_s
        while True:
            for i, frame in enumerate(self.pending):
                if frame.type in types and (seq is None or frame.seq == seq):
                    del self.pending[i]
                    return frame
            if time.perf_counter() > deadline:
                return None
            self._read(wait=True)

    def _read(self, wait: bool) -> None:
        """Decode what the port holds into ``pending``; ``wait``: at least one byte or the port's read timeout."""
        try:
            waiting = self.port.in_waiting
            data = self.port.read(max(1, waiting)) if wait or waiting else b""
        except (serial.SerialException, OSError) as err:
            raise BoardError(f"read from {self.url} failed: {err}") from None
        if data:
            self._log("<", data)
            for frame in self.decoder.feed(data):
                self.stats.frames_received += 1
                if frame.type != proto.LOG:
                    self.pending.append(frame)
            self.pending = self.pending[-64:]

    def drain(self) -> list[proto.Frame]:
        """Read what has arrived, without waiting, and drop the pending frames (stale controls in realtime
        mode); returns them."""
        self._read(wait=False)
        dropped, self.pending = self.pending, []
        return dropped

    def request(self, msg_type: int, payload: bytes, reply_types: tuple[int, ...], retries: int = 2) -> proto.Frame:
        """Send and wait for the reply with the same seq; resend (same seq) on timeout."""
        seq = None
        for attempt in range(retries + 1):
            start = time.perf_counter()
            seq = self.send(msg_type, payload, seq)
            frame = self.receive(reply_types, seq, self.timeout_s)
            if frame is not None:
                latency = time.perf_counter() - start
                self.stats.latencies_s.append(latency)
                return frame
            self.stats.timeouts += 1
            if attempt < retries:
                self.stats.retries += 1
        raise BoardError(f"board on {self.url} is silent: no reply to {proto.MsgType(msg_type).name} "
                         f"after {retries + 1} tries of {self.timeout_s:g} s")

    def command(self, msg_type: int, payload: bytes = b"") -> int:
        """A request answered by ACK; BoardError naming the reason unless it is OK. Returns its seq."""
        frame = self.request(msg_type, payload, (proto.ACK,))
        ack = proto.unpack_ack(frame.payload)
        if not ack.ok:
            raise BoardError(f"board refused {proto.MsgType(msg_type).name}: {proto.ack_reason(ack.status)}")
        return frame.seq

    def connect(self, within_s: float = 10.0) -> proto.Info:
        """Wait for a booting board: INFO every 0.2 s until it answers (not counted as timeouts).

        A 0x00 goes first: it ends whatever the board holds (a frame cut by the last host, stray
        bytes of the adapter), so that the first INFO is decoded on its own.
        """
        self._write(b"\x00")
        deadline = time.perf_counter() + within_s
        while time.perf_counter() < deadline:
            seq = self.send(proto.INFO)
            frame = self.receive((proto.INFO_REPLY,), seq, 0.2)
            if frame is not None:
                self.pending.clear()
                return proto.unpack_info(frame.payload)
        raise BoardError(f"board on {self.url} is silent: no INFO reply within {within_s:g} s of connecting")

    def info(self) -> proto.Info:
        return proto.unpack_info(self.request(proto.INFO, b"", (proto.INFO_REPLY,)).payload)

    def start(self, mode: int, timeout_periods: int = 0) -> None:
        self.start_seq = self.command(proto.START, proto.pack_start(mode, timeout_periods))

    def send_meas(self, meas: bytes, period: int) -> None:
        """Realtime: the measurements for the board's ``period`` (1 = the first tick after START)."""
        self.send(proto.MEAS, meas, (self.start_seq + period) & 0xFFFF)

    def stop(self) -> None:
        self.command(proto.STOP)

    def reset(self) -> None:
        self.command(proto.RESET)

    def step(self, meas: bytes, n_channels: int, numeric: int) -> tuple[list, proto.Diagnostics]:
        """Lockstep: one MEAS, its CTRL."""
        frame = self.request(proto.MEAS, meas, (proto.CTRL,))
        return proto.unpack_ctrl(frame.payload, n_channels, numeric)

    def read_params(self, size: int, chunk: int = 48) -> bytes:
        data = b""
        while len(data) < size:
            n = min(chunk, size - len(data))
            frame = self.request(proto.PARAM_READ, proto.pack_param_read(len(data), n), (proto.PARAM_DATA, proto.ACK))
            if frame.type == proto.ACK:
                raise BoardError(f"board refused PARAM_READ at offset {len(data)}")
            offset, part = proto.unpack_param_data(frame.payload)
            if offset != len(data) or not part:
                raise BoardError(f"PARAM_DATA for offset {offset} with {proto.n_bytes(len(part))}, "
                                 f"expected offset {len(data)}")
            data += part
        return data[:size]

    def write_params(self, image: bytes, chunk: int = 48) -> None:
        """Stage the image and commit it; BoardError with the board's reason (bad crc, out of range, ...)
        if refused, the board then keeps its previous parameters and refuses START until a good commit
        or RESET."""
        for offset in range(0, len(image), chunk):
            self.command(proto.PARAM_WRITE, proto.pack_param_write(offset, image[offset:offset + chunk]))
        self.command(proto.PARAM_COMMIT)
