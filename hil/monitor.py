"""The laptop side of the radio link: ``it3gen monitor`` (docs/monitor.md).

The robot talks to the laptop through the radio bridge (an MCU with an
NRF24L01 on a USB serial port, docs/protocol.md §10). On the serial link
the bridge sends each radio payload it receives from the robot in a
``RADIO_RECV`` frame and its counters in a ``BRIDGE_STATUS`` frame every
500 ms; the laptop sends a radio payload for the robot in a ``RADIO_SEND``
frame, which the bridge answers with a serial ``ACK`` and puts in the
acknowledgement of the robot's next packet.

- :class:`BridgeLink`: the serial port (any pyserial URL: ``/dev/ttyUSB0``,
  ``/dev/pts/3``, ``socket://host:port``, ``loop://``), frames in and out.
- :class:`Monitor`: counts and logs what the robot sends (TELEM, the answers
  to commands), sends the commands one at a time with retries, and writes
  ``telemetry.csv``, ``monitor.json`` and ``params.bin`` (after a
  ``param-read``). The figure (``monitor.png``, the live window) is
  codegen.plots.monitor_figure of :meth:`Monitor.columns`: this module, of the
  lower layer, imports nothing of codegen.

Python API (``it3gen robot-sim`` uses it in a thread)::

    link = BridgeLink("/dev/pts/3")
    monitor = Monitor(link, ts=0.0025, out_dir=Path("out"), fault_bits=codegen.robot_sim.FAULT_BITS)
    summary = monitor.run(10.0, ["start", "amplitude=1.5"], stop_event)
    link.close()

``run`` returns the dict written to ``monitor.json``; ``summary["failed"]``
is None or the reason the run failed (a command not acknowledged or refused,
no frame at all, the port gone).

Counting (docs/protocol.md §9: TELEM's seq counts the robot's telemetry
payloads, mod 65536; an ACK or PARAM_DATA carries its command's seq).
``frames``: radio payloads that arrived valid (every type), ``telemetry``
the TELEMs among them. ``lost``: the gaps in TELEM's seq, so a TELEM that
arrived with a bad CRC is lost too;
``crc_errors``: the payloads whose radio CRC failed (``invalid_payloads``
those refused by another check), the serial decoder's errors apart in
``serial_errors``. ``link_quality``: telemetry / (telemetry + lost) over the
last 2 s. A command's ``attempts`` is the number of RADIO_SEND frames that carried
it; ``retries`` is the sum of attempts - 1.
"""

from __future__ import annotations

import csv
import io
import json
import os
import random
import struct
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Generator, Iterable, TextIO

import serial

from . import protocol as proto
from . import radio

DEFAULT_BAUD = 500000            # [radio] bridge_baud's default (codegen/radio.py)
DEFAULT_TS = 0.0025              # the robot's period when not given: t = period * ts in telemetry.csv
RETRY_S = 0.1                    # a command is sent again after this long without its answer
COMMAND_TIMEOUT_S = 3.0          # ... and given up after this long
QUALITY_WINDOW_S = 2.0           # link quality over the last 2 s
STATUS_PERIOD_S = 0.2            # the status line on a terminal: at most 5 times a second
TICK_PERIOD_S = 0.5              # on_tick (the live plot): about 2 Hz
READ_TIMEOUT_S = 0.01            # the longest a read waits for bytes: the loop's granularity

# the learned-parameter image (codegen/image.py's format): header = magic, version, numeric mode, design hash,
# data length; then the data; then the CRC-16 of all that
IMAGE_MAGIC = b"IT3L"
IMAGE_VERSION = 1
IMAGE_CRC_BYTES = 2
_IMAGE_HEADER = struct.Struct("<4sBBIH")
IMAGE_HEADER_BYTES = _IMAGE_HEADER.size

CSV_COLUMNS = ("t", "seq", "period", "r", "y", "u", "e1hat", "theta_a_max", "ja_hat", "delta_hat", "rate",
               "faults", "misses")
CSV_UNITS = ("s", "", "", "m", "m", "N", "m", "m/s^2", "m/s^2", "m/s^2", "microsteps/s", "ROBOT_FAULT_* bits",
             "")


def atomic_write(path: Path, data: bytes) -> None:
    """``data`` into ``path`` through a temporary file renamed over it: never half a file."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


class LinkError(Exception):
    """The bridge's port cannot be opened (a usage error) or went away during the run."""


# ---------------------------------------------------------------- the serial link


class BridgeLink:
    """The radio bridge's serial port: RADIO_SEND out, RADIO_RECV / BRIDGE_STATUS / ACK frames in."""

    def __init__(self, url: str, baudrate: int = DEFAULT_BAUD, timeout: float = READ_TIMEOUT_S):
        self.url = url
        try:
            self.port = serial.serial_for_url(url, baudrate=baudrate, timeout=timeout)
        except (serial.SerialException, ValueError, OSError) as err:
            text = " ".join(str(err).split())                  # pyserial's message, on one line
            raise LinkError(text if url and url in text else f"cannot open {url!r}: {text}") from None
        self.decoder = proto.Decoder()
        self._seq = 0

    def send_radio(self, payload: bytes) -> None:
        """One RADIO_SEND frame carrying the 32-byte radio ``payload``."""
        frame = proto.Frame(proto.MsgType.RADIO_SEND, self._seq, bytes(payload))
        self._seq = (self._seq + 1) & 0xFFFF
        try:
            self.port.write(proto.encode(frame))
        except (serial.SerialException, OSError) as err:
            raise LinkError(f"{self.url} went away: {err}") from None

    def read(self) -> list[proto.Frame]:
        """The frames completed by what arrived (waits up to the port's timeout for a first byte)."""
        try:
            data = self.port.read(max(1, self.port.in_waiting))
        except (serial.SerialException, OSError) as err:
            raise LinkError(f"{self.url} went away: {err}") from None
        return self.decoder.feed(data) if data else []

    def close(self) -> None:
        self.port.close()


# ---------------------------------------------------------------- commands


@dataclass(frozen=True)
class Command:
    """One ``--command``: ``text`` as given, ``name`` (start, stop, amplitude, param-read, param-write,
    commit, wait), the amplitude's message, the image to write or the seconds to wait."""
    text: str
    name: str
    amplitude: radio.SetAmplitude | None = None
    image: bytes = b""
    seconds: float = 0.0


def image_problem(data: bytes) -> str | None:
    """Why ``data`` is not a whole learned-parameter image (codegen/image.py's format), or None."""
    if len(data) < IMAGE_HEADER_BYTES + IMAGE_CRC_BYTES:
        return f"{proto.n_bytes(len(data))} is too short for a parameter image"
    magic, version, _, _, data_bytes = _IMAGE_HEADER.unpack_from(data)
    if magic != IMAGE_MAGIC or version != IMAGE_VERSION:
        return f"no parameter image header (magic {magic!r}, version {version})"
    size = IMAGE_HEADER_BYTES + data_bytes + IMAGE_CRC_BYTES
    if len(data) != size:
        return f"{proto.n_bytes(len(data))}, the header says {size}"
    if proto.crc16(data[:-IMAGE_CRC_BYTES]) != int.from_bytes(data[-IMAGE_CRC_BYTES:], "little"):
        return "its checksum is wrong"
    return None


def parse_command(text: str) -> Command:
    """A ``--command`` (start, stop, amplitude=X, param-read, param-write=FILE, commit, wait=S); ValueError
    naming what is wrong."""
    name, _, value = text.partition("=")
    if name in ("start", "stop", "param-read", "commit") and not value:
        return Command(text, name)
    if name == "amplitude" and value:
        try:
            return Command(text, name, amplitude=radio.SetAmplitude.of(float(value)))
        except ValueError:
            raise ValueError(f"{text}: the amplitude must be a number in 0 .. 4") from None
    if name == "wait" and value:
        try:
            seconds = float(value)
        except ValueError:
            seconds = float("nan")
        if not 0 < seconds < 1e6:
            raise ValueError(f"{text}: the wait must be a number of seconds > 0")
        return Command(text, name, seconds=seconds)
    if name == "param-write" and value:
        try:
            data = Path(value).read_bytes()
        except OSError as err:
            raise ValueError(f"{text}: cannot read {value}: {err.strerror}") from None
        problem = image_problem(data)
        if problem:
            raise ValueError(f"{text}: {value} is not a parameter image to write: {problem}")
        return Command(text, name, image=data)
    raise ValueError(f"{text!r} is not a command: start, stop, amplitude=X, param-read, param-write=FILE, commit "
                     "or wait=S")


# A command runs as a generator: it yields each radio message to send and is sent back the answer (an Ack, a
# ParamData, or None when none came in time); it returns None, or why it failed.
Steps = Generator[radio.Message, "radio.Ack | radio.ParamData | None", "str | None"]


@dataclass
class _Pending:
    """The radio command sent and not answered yet."""
    request: radio.Message       # the message
    seq: int
    payload: bytes               # the 32 bytes sent each attempt
    entry: dict                  # its entry in monitor.json's "commands"
    first: float                 # when it was first sent (time.monotonic)
    last: float                  # when it was last sent
    answer: radio.Ack | radio.ParamData | None = None


class _StatusLine:
    """The monitor's status on stderr, in codegen.progress's manner: on a terminal one line rewritten at most
    5 times a second; elsewhere a line per tenth of the duration (every 10 s without one)."""

    def __init__(self, stream: TextIO | None, duration: float | None):
        self.stream = stream
        self.tty = stream is not None and hasattr(stream, "isatty") and stream.isatty()
        self.period = STATUS_PERIOD_S if self.tty else (duration / 10 if duration else 10.0)
        self.next = time.monotonic() + (0.0 if self.tty else self.period)
        self.width = 0

    def show(self, monitor: "Monitor", now: float) -> None:
        if self.stream is None or now < self.next:
            return
        self.next = now + self.period
        line = monitor.status_text(now)
        if self.tty:
            self.stream.write("\r" + line.ljust(self.width))
            self.width = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.width:
            self.stream.write("\n")
            self.stream.flush()


class Monitor:
    """Logs the robot's radio stream through a :class:`BridgeLink` and sends commands (module docstring).

    ``ts``: the robot's period (telemetry.csv's t = period * ts); ``out_dir``: where the files go (None:
    none written); ``fault_bits``: the names of the TELEM ``faults`` bits (codegen.robot_sim.FAULT_BITS;
    a bit without a name is shown in hex); ``status``: the stream of the status line (None: none);
    ``first_seq``: the first command's radio seq (default random, so that a robot that remembers the
    last command of an earlier session does not take the first one of this for a retransmission).
    """

    def __init__(self, link: BridgeLink, ts: float = DEFAULT_TS, out_dir: Path | None = None,
                 fault_bits: dict[str, int] | None = None, status: TextIO | None = sys.stderr, retry_s: float = RETRY_S,
                 command_timeout_s: float = COMMAND_TIMEOUT_S, first_seq: int | None = None):
        self.link = link
        self.ts = ts
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.fault_bits = dict(fault_bits or {})
        self.status = status
        self.retry_s = retry_s
        self.command_timeout_s = command_timeout_s
        self.next_seq = random.randrange(0x10000) if first_seq is None else first_seq & 0xFFFF
        self.frames = 0                    # radio payloads that arrived valid
        self.telemetry_frames = 0          # the TELEMs among them
        self.lost = 0                      # gaps in TELEM's seq
        self.crc_errors = 0                # radio payloads whose CRC failed
        self.invalid_payloads = 0          # radio payloads refused by another check, bad BRIDGE_STATUS frames
        self.seq_restarts = 0              # TELEM's seq jumped back (the robot reset): not counted as lost
        self.last_telem_seq: int | None = None
        self.last_faults = 0
        self.telemetry: list[tuple] = []   # rows of CSV_COLUMNS
        self.commands: list[dict] = []     # one entry per radio command sent: monitor.json's "commands"
        self.skipped: list[str] = []       # the --commands not run after one failed
        self.param_read: dict | None = None
        self.bridge_status: proto.BridgeStatus | None = None
        self.bridge_refusals: dict[str, int] = {}   # RADIO_SEND refused by the bridge, by reason
        self._window: deque[tuple[float, int, int]] = deque()   # (time, frames, lost) of the last 2 s
        self._steps: Steps | None = None   # the command running
        self.robot_time: float | None = None   # the last TELEM's period * ts
        self._wait: list | None = None     # a wait=S running: [S, the robot time it ends at (None: from the next TELEM)]
        self._pending: _Pending | None = None
        self._start = time.monotonic()

    # ---- what arrives

    def _receive(self, frame: proto.Frame, now: float) -> None:
        if frame.type == proto.MsgType.RADIO_RECV:
            self._radio_payload(frame.payload, now)
        elif frame.type == proto.MsgType.BRIDGE_STATUS:
            try:
                self.bridge_status = proto.unpack_bridge_status(frame.payload)
            except ValueError:
                self.invalid_payloads += 1
        elif frame.type == proto.MsgType.ACK and frame.payload[:1] == bytes([proto.MsgType.RADIO_SEND]):
            status = frame.payload[1] if len(frame.payload) == 2 else proto.AckStatus.BAD_LENGTH
            if status != proto.AckStatus.OK:
                reason = proto.ack_reason(status)
                self.bridge_refusals[reason] = self.bridge_refusals.get(reason, 0) + 1

    def _radio_payload(self, payload: bytes, now: float) -> None:
        try:
            seq, msg = radio.decode(payload)
        except radio.RadioError as err:
            if err.reason == "crc":
                self.crc_errors += 1
            else:
                self.invalid_payloads += 1
            return
        self.frames += 1
        if isinstance(msg, radio.Telem):
            self._count_telem(seq, now)
            self._telem(seq, msg)
        elif self._pending is not None and self._pending.answer is None and self._answers(seq, msg):
            self._pending.answer = msg

    def _count_telem(self, seq: int, now: float) -> None:
        """TELEM's seq: a gap is that many telemetry payloads lost."""
        gap = 0
        if self.last_telem_seq is not None:
            step = (seq - self.last_telem_seq) & 0xFFFF
            if step == 0 or step >= 0x8000:        # the same payload again, or the robot reset
                self.seq_restarts += step != 0
            else:
                gap = step - 1
        self.last_telem_seq = seq
        self.telemetry_frames += 1
        self.lost += gap
        self._window.append((now, 1, gap))

    def _answers(self, seq: int, msg: radio.Message) -> bool:
        """Whether ``msg`` (header ``seq``) answers the command pending: an ACK naming its type and seq, or
        for a PARAM_READ the PARAM_DATA with its seq, offset and length."""
        p = self._pending
        if isinstance(msg, radio.Ack):
            return msg.acked_type == p.request.TYPE and msg.acked_seq == p.seq
        return (isinstance(msg, radio.ParamData) and isinstance(p.request, radio.ParamRead) and seq == p.seq
                and (msg.offset, len(msg.data)) == (p.request.offset, p.request.length))

    def _telem(self, seq: int, m: radio.Telem) -> None:
        """A row of telemetry.csv in SI units (docs/protocol.md §9): µm -> m, mN -> N, binary16 -> float."""
        self.last_faults = m.faults
        self.robot_time = m.period * self.ts
        self.telemetry.append((m.period * self.ts, seq, m.period, m.r_um / 1e6, m.y_um / 1e6, m.u_mN / 1e3,
                               m.e1hat_um / 1e6, radio.f16_value(m.theta_a_max_f16), radio.f16_value(m.ja_hat_f16),
                               radio.f16_value(m.delta_hat_f16),
                               m.rate, m.faults, m.misses))

    def link_quality(self, now: float | None = None) -> float | None:
        """TELEMs received / (received + lost) over the last 2 s; None when none came in that time."""
        now = time.monotonic() if now is None else now
        while self._window and self._window[0][0] < now - QUALITY_WINDOW_S:
            self._window.popleft()
        frames = sum(f for _, f, _ in self._window)
        lost = sum(g for _, _, g in self._window)
        return frames / (frames + lost) if frames + lost else None

    def fault_names(self, bits: int) -> list[str]:
        names = [name for name, bit in self.fault_bits.items() if bits & bit]
        rest = bits & ~sum(self.fault_bits.values())
        return names + [f"0x{1 << k:02x}" for k in range(rest.bit_length()) if rest >> k & 1]

    def status_text(self, now: float) -> str:
        quality = self.link_quality(now)
        link = "-" if quality is None else f"{100 * quality:5.1f} %"
        line = (f"monitor {now - self._start:6.1f} s: {self.frames} frames, {self.lost} lost, link {link}, "
                f"faults {', '.join(self.fault_names(self.last_faults)) or 'none'}")
        p = self._pending
        if p is not None:
            line += f"; {p.entry['command']}: {p.entry['type']} seq {p.seq} attempt {p.entry['attempts']}"
        return line

    # ---- commands

    def _waited(self) -> bool:
        """A wait=S is over: S seconds of the robot's time (TELEM's period * ts) have passed since it began."""
        if self.robot_time is None:
            return False
        if self._wait[1] is None:
            self._wait[1] = self.robot_time + self._wait[0]
        return self.robot_time >= self._wait[1]

    def _steps_of(self, command: Command) -> Steps:
        """The radio messages of ``command`` (see :data:`Steps`)."""
        if command.name == "param-read":
            return self._read_image()
        if command.name == "param-write":
            return self._write_image(command.image)
        msg = {"start": radio.Start(), "stop": radio.Stop(), "commit": radio.ParamCommit(),
               "amplitude": command.amplitude}[command.name]
        return self._one(msg)

    @staticmethod
    def _refused(msg: radio.Message, answer) -> str | None:
        """Why the command failed (no answer, or an ACK refusing it), or None."""
        if answer is None:
            return f"{type(msg).__name__} was not acknowledged"
        if isinstance(answer, radio.Ack) and not answer.ok:
            return f"the robot refused {type(msg).__name__}: {proto.ack_reason(answer.status)}"
        return None

    def _one(self, msg: radio.Message) -> Steps:
        return self._refused(msg, (yield msg))

    def _read_image(self) -> Steps:
        """The image's 12-byte header first (it holds the data length, so the image's size), then the rest
        in chunks of 22 bytes; saved as params.bin and its checksum checked."""
        data = b""
        size = IMAGE_HEADER_BYTES
        while len(data) < size:
            msg = radio.ParamRead(len(data), min(radio.PARAM_CHUNK_MAX, size - len(data)))
            answer = yield msg
            why = self._refused(msg, answer)
            if why:
                return why
            if not isinstance(answer, radio.ParamData) or (answer.offset, len(answer.data)) != (msg.offset, msg.length):
                return f"the answer to PARAM_READ({msg.offset}, {msg.length}) is {answer}"
            data += answer.data
            if len(data) == IMAGE_HEADER_BYTES:
                magic, _, _, _, data_bytes = _IMAGE_HEADER.unpack(data)
                if magic != IMAGE_MAGIC:
                    return f"the robot's parameter image has no header (magic {magic!r})"
                size = IMAGE_HEADER_BYTES + data_bytes + IMAGE_CRC_BYTES
        problem = image_problem(data)
        self.param_read = {"bytes": len(data), "file": None, "checksum_ok": problem is None}
        if self.out_dir is not None:
            atomic_write(self.out_dir / "params.bin", data)
            self.param_read["file"] = "params.bin"
        return f"the parameter image read is not valid: {problem}" if problem else None

    def _write_image(self, data: bytes) -> Steps:
        for offset in range(0, len(data), radio.PARAM_CHUNK_MAX):
            msg = radio.ParamWrite(offset, data[offset:offset + radio.PARAM_CHUNK_MAX])
            why = self._refused(msg, (yield msg))
            if why:
                return why
        return None

    def _resume(self, command: Command, answer, now: float) -> str | None:
        """Give the running command the answer to its last message: send its next one, or end it.
        Returns why the command failed, or None."""
        try:
            msg = self._steps.send(answer)
        except StopIteration as done:
            self._steps = self._pending = None
            return None if done.value is None else f"--command {command.text}: {done.value}"
        seq, self.next_seq = self.next_seq, (self.next_seq + 1) & 0xFFFF
        entry = {"command": command.text, "type": type(msg).__name__, "seq": seq, "attempts": 0,
                 "status": "pending"}
        self.commands.append(entry)
        self._pending = _Pending(msg, seq, radio.encode(seq, msg), entry, now, now)
        self._send(now)
        return None

    def _send(self, now: float) -> None:
        self.link.send_radio(self._pending.payload)
        self._pending.entry["attempts"] += 1
        self._pending.last = now

    def _answered(self, p: _Pending) -> str:
        if p.answer is None:
            return "timeout"
        return proto.ack_reason(p.answer.status) if isinstance(p.answer, radio.Ack) else "ok"

    # ---- the run

    def run(self, duration: float | None = None, commands: Iterable[Command | str] = (),
            stop_event: threading.Event | None = None,
            on_tick: Callable[["Monitor"], None] | None = None, end_on_close: bool = False) -> dict:
        """Send ``commands`` in order (strings are parsed by :func:`parse_command`; ValueError), log until
        ``duration`` seconds from now (None: until ``stop_event``) or until ``stop_event`` is set, write the
        files, return the summary (monitor.json). A failed command skips the commands after it; the logging
        goes on. ``on_tick(self)`` is called about twice a second from this thread (the live plot).
        ``end_on_close``: the port closing ends the session as ``stop_event`` does (a virtual bridge whose
        run ended, it3gen robot-sim), and a command not answered or not sent by then fails it."""
        queue = deque(c if isinstance(c, Command) else parse_command(c) for c in commands)
        stop_event = stop_event or threading.Event()
        self._start = time.monotonic()
        end = None if duration is None else self._start + duration
        status = _StatusLine(self.status, duration)
        failed, stopped_by, command = None, "duration", None
        next_tick = self._start + TICK_PERIOD_S
        try:
            while not stop_event.is_set():
                now = time.monotonic()
                p = self._pending
                if self._wait is not None and self._waited():
                    self._wait = None
                if self._wait is None and self._steps is None and queue and failed is None:
                    command = queue.popleft()
                    if command.name == "wait":
                        self._wait = [command.seconds, None]
                    else:
                        self._steps = self._steps_of(command)
                        failed = self._resume(command, None, now)
                elif p is not None and (p.answer is not None or now - p.first >= self.command_timeout_s):
                    p.entry["status"] = self._answered(p)
                    failed = self._resume(command, p.answer, now)
                elif p is not None and now - p.last >= self.retry_s:
                    self._send(now)
                elif self._steps is None and end is not None and now >= end:
                    break
                for frame in self.link.read():
                    self._receive(frame, time.monotonic())
                status.show(self, now)
                if on_tick is not None and now >= next_tick:
                    next_tick = now + TICK_PERIOD_S
                    on_tick(self)
            else:
                stopped_by = "stop"
        except LinkError as err:
            if end_on_close:
                stopped_by = "port closed"
            else:
                failed, stopped_by = failed or str(err), "link"     # a command's failure stays the reason
        finally:
            status.close()
        if self._pending is not None:
            self._pending.entry["status"] = "interrupted"
        self.skipped = [c.text for c in queue]
        if end_on_close and failed is None and (self._pending is not None or self.skipped):
            cut = command.text if self._pending is not None else self.skipped[0]
            failed = f"the session ended before --command {cut} was done"
        elapsed = time.monotonic() - self._start
        if failed is None and self.frames == 0:
            seen = "none seen" if self.bridge_status is None else f"radio_status {self.bridge_status.radio_status}"
            failed = (f"no radio payload from the robot arrived in {elapsed:.1f} s on {self.link.url} "
                      f"(bridge status: {seen})")
        summary = self.summary(elapsed, stopped_by, failed)
        if self.out_dir is not None:
            self.write(summary)
        return summary

    # ---- the results

    def summary(self, elapsed: float, stopped_by: str, failed: str | None) -> dict:
        """monitor.json's content."""
        answered = [e for e in self.commands if e["status"] not in ("timeout", "interrupted", "pending")]
        counters = self.link.decoder.counters()
        counters.pop("frames_ok")
        telem = self.telemetry_frames
        quality_all = telem / (telem + self.lost) if telem + self.lost else None
        return {
            "port": self.link.url, "duration": elapsed, "stopped_by": stopped_by, "failed": failed,
            "ts": self.ts, "frames": self.frames, "telemetry_frames": self.telemetry_frames, "lost": self.lost,
            "crc_errors": self.crc_errors,
            "invalid_payloads": self.invalid_payloads, "seq_restarts": self.seq_restarts,
            "serial_errors": counters, "link_quality": self.link_quality(), "link_quality_overall": quality_all,
            "telemetry_rows": len(self.telemetry), "telemetry_units": dict(zip(CSV_COLUMNS, CSV_UNITS)),
            "last_faults": self.fault_names(self.last_faults),
            "commands_sent": len(self.commands), "commands_acked": len(answered),
            "retries": sum(e["attempts"] - 1 for e in self.commands if e["attempts"]),
            "commands": self.commands, "skipped": self.skipped, "param_read": self.param_read,
            "bridge": {"status": None if self.bridge_status is None else vars(self.bridge_status),
                       "radio_send_refused": self.bridge_refusals},
        }

    def columns(self) -> dict[str, list]:
        """The telemetry by column (CSV_COLUMNS)."""
        return {name: [row[i] for row in self.telemetry] for i, name in enumerate(CSV_COLUMNS)}

    def write(self, summary: dict) -> None:
        """telemetry.csv and monitor.json into ``out_dir``, each atomically."""
        text = io.StringIO(newline="")
        writer = csv.writer(text)
        writer.writerow(CSV_COLUMNS)
        writer.writerows(self.telemetry)
        atomic_write(self.out_dir / "telemetry.csv", text.getvalue().encode())
        atomic_write(self.out_dir / "monitor.json", (json.dumps(summary, indent=2, allow_nan=False) + "\n").encode())
