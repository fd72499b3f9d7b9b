"""it3gen serial protocol, host side.

Mirrors ``firmware/core/it3_protocol.[ch]`` (docs/protocol.md is the
specification)::

    wire     = COBS(decoded) + b"\\x00"
    decoded  = version u8 (=1) | type u8 | seq u16 LE | payload (0..200) | crc u16 LE
    crc      = CRC-16/CCITT-FALSE over version..payload  (binascii.crc_hqx(data, 0xFFFF))

:func:`encode` builds a wire frame, :class:`Decoder` turns a byte stream
back into :class:`Frame` objects with the same counters and the same
resynchronisation rules as the C receiver; the ``pack_*`` / ``unpack_*``
helpers build and parse the payload of each message type.
"""

from __future__ import annotations

import binascii
import enum
import struct
from dataclasses import dataclass
from typing import Sequence

# ---- sizes (it3_protocol.h) ------------------------------------------------

VERSION = 1                  # the frame format: every frame's first byte
REVISION = 2                 # the messages' meaning: INFO_REPLY.protocol_version (docs/protocol.md)
MAX_PAYLOAD = 200
HEADER_BYTES = 4
CRC_BYTES = 2
MAX_DECODED = HEADER_BYTES + MAX_PAYLOAD + CRC_BYTES            # 206
MAX_ENCODED = MAX_DECODED + MAX_DECODED // 254 + 2              # 208, incl. the delimiter
RX_BUFFER = MAX_ENCODED      # bytes the receiver collects before a frame is "oversize" (sizeof it3p_rx_t.buf)
DIAG_BYTES = 12
PARAM_DATA_MAX = MAX_PAYLOAD - 2                                # data bytes after the u16 offset
INFO_FIXED_BYTES = 14
INFO_PREFIX_MAX = 32
COUNTER_MAX = 0xFFFF         # the receiver's counters saturate here, as the C uint16_t ones do


class MsgType(enum.IntEnum):
    MEAS = 0x01
    START = 0x02
    STOP = 0x03
    RESET = 0x04
    PARAM_READ = 0x05
    PARAM_WRITE = 0x06
    PARAM_COMMIT = 0x07
    INFO = 0x08
    RADIO_SEND = 0x0A     # laptop -> radio bridge: one 32-byte radio payload for the robot (docs/protocol.md §10)
    ACK = 0x80
    CTRL = 0x81
    PARAM_DATA = 0x85
    INFO_REPLY = 0x88
    LOG = 0x89
    TELEM = 0x8A     # the robot application's telemetry (firmware/apps/patrol_robot/telemetry.h)
    RADIO_RECV = 0x8B     # radio bridge -> laptop: one 32-byte radio payload received from the robot, as received
    BRIDGE_STATUS = 0x8C  # radio bridge -> laptop, every 500 ms: BridgeStatus


MEAS, START, STOP, RESET = MsgType.MEAS, MsgType.START, MsgType.STOP, MsgType.RESET
PARAM_READ, PARAM_WRITE, PARAM_COMMIT, INFO = (MsgType.PARAM_READ, MsgType.PARAM_WRITE,
                                               MsgType.PARAM_COMMIT, MsgType.INFO)
ACK, CTRL, PARAM_DATA, INFO_REPLY, LOG = (MsgType.ACK, MsgType.CTRL, MsgType.PARAM_DATA,
                                          MsgType.INFO_REPLY, MsgType.LOG)


class Mode(enum.IntEnum):
    LOCKSTEP = 0     # the board steps once per MEAS and answers with CTRL
    REALTIME = 1     # the board steps on its own timer every ts, using the latest MEAS
    STANDALONE = 2   # the board steps on its own timer with measurements from its own I/O layer


class Numeric(enum.IntEnum):
    FIXED = 0        # inputs/outputs are int32 (fixed point)
    FLOAT = 1        # inputs/outputs are float32


class Fault(enum.IntFlag):
    NONE = 0
    DEADLINE_MISS = 0x0001
    WATCHDOG_SAFE_OUTPUT = 0x0002
    BAD_INPUT_LENGTH = 0x0004
    STALE_MEAS = 0x0010          # realtime: a MEAS older than timeout_periods was dropped (0x0008 is retired)


class AckStatus(enum.IntEnum):
    OK = 0
    BAD_LENGTH = 1
    BAD_OFFSET = 2
    IMPORT_FAILED = 3
    UNKNOWN_TYPE = 4
    BAD_STATE = 5
    BAD_HEADER = 6               # PARAM_COMMIT: the staged image is not this design's
    BAD_CRC = 7                  # PARAM_COMMIT: its checksum is wrong
    OUT_OF_RANGE = 8             # PARAM_COMMIT: a parameter is outside its box
    PARAMS_PENDING = 9           # START: staged bytes not committed, or the last commit refused


def ack_reason(status: int) -> str:
    """An ACK status in words ("bad crc"), also one this host does not know."""
    try:
        return AckStatus(status).name.lower().replace("_", " ")
    except ValueError:
        return f"status {status}"


# ---- frames -----------------------------------------------------------------

@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    payload: bytes = b""


def n_bytes(n: int) -> str:
    """A byte count in a message: "1 byte", "3 bytes"."""
    return f"{n} byte" if n == 1 else f"{n} bytes"


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout)."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """COBS (Cheshire & Baker) of ``data``, without the delimiter.

    Minimal form, as the C encoder: a final full block (code 0xFF) is not
    followed by an empty 0x01 block.
    """
    out = bytearray()
    n = len(data)
    i = 0
    while True:
        limit = min(n, i + 254)
        j = data.find(0, i, limit)
        run_end = j if j >= 0 else limit
        out.append(run_end - i + 1)
        out += data[i:run_end]
        if run_end >= n:
            break
        if j >= 0:                  # the block ended on a zero: its code byte stands for it
            i = run_end + 1
            if i >= n:              # data ended with a zero: an empty last block
                out.append(1)
                break
        else:                       # full block (code 0xFF): no zero consumed
            i = run_end
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode` (also accepts a trailing empty block); ValueError if invalid."""
    data = bytes(data)
    if 0 in data:
        raise ValueError("COBS: zero byte inside a frame")
    out = bytearray()
    n = len(data)
    r = 0
    while r < n:
        code = data[r]
        r += 1
        if code - 1 > n - r:
            raise ValueError(f"COBS: block of {n_bytes(code - 1)} runs past the end ({n - r} left)")
        out += data[r:r + code - 1]
        r += code - 1
        if code != 0xFF and r < n:
            out.append(0)
    return bytes(out)


def _check_frame(frame: Frame) -> None:
    if not 0 <= frame.type <= 0xFF:
        raise ValueError(f"frame type {frame.type} is not a u8")
    if not 0 <= frame.seq <= 0xFFFF:
        raise ValueError(f"frame seq {frame.seq} is not a u16")
    if len(frame.payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(frame.payload)} bytes exceeds the maximum of {MAX_PAYLOAD} bytes")


def decoded_bytes(frame: Frame) -> bytes:
    """The frame before COBS: header, payload and CRC."""
    _check_frame(frame)
    body = struct.pack("<BBH", VERSION, frame.type, frame.seq) + bytes(frame.payload)
    return body + struct.pack("<H", crc16(body))


def encode(frame: Frame) -> bytes:
    """The frame on the wire: COBS of header+payload+crc, then one 0x00."""
    return cobs_encode(decoded_bytes(frame)) + b"\x00"


class Decoder:
    """Stream decoder with the C receiver's semantics (``it3p_rx_byte``).

    Bytes are collected up to the next 0x00 in a buffer of at most
    :data:`RX_BUFFER` bytes.  A longer run counts ``oversize`` once and
    everything up to the next 0x00 is dropped.  At the 0x00: an empty buffer
    is ignored (idle/resync delimiter); otherwise the buffer is COBS-decoded
    (``framing`` if invalid), then checked for size (``oversize`` above
    :data:`MAX_DECODED`, ``truncated`` below 6 bytes), CRC (``crc_errors``) and
    version (``version_errors``), in that order; one counter per dropped
    frame.  Counters saturate at 65535.  Before its first 0x00 a decoder
    cannot know where a frame starts (it may have joined one midway): a valid
    frame there is delivered, anything else dropped without being counted.
    """

    COUNTERS = ("frames_ok", "crc_errors", "framing_errors", "truncated", "oversize", "version_errors")

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self._synced = False          # a 0x00 has come: errors are counted from there on
        self.frames_ok = 0
        self.crc_errors = 0
        self.framing_errors = 0
        self.truncated = 0
        self.oversize = 0
        self.version_errors = 0

    @property
    def buffered(self) -> int:
        """Bytes held for the frame in progress (never more than :data:`RX_BUFFER`)."""
        return len(self._buf)

    @property
    def rx_errors(self) -> int:
        """Sum of the error counters, saturating (``it3p_rx_errors``)."""
        return min(COUNTER_MAX, self.crc_errors + self.framing_errors + self.truncated + self.oversize
                   + self.version_errors)

    def counters(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.COUNTERS}

    def _count(self, name: str) -> None:
        setattr(self, name, min(COUNTER_MAX, getattr(self, name) + 1))

    def feed(self, data: bytes) -> list[Frame]:
        """Consume ``data``; return the valid frames completed in it, in order."""
        frames: list[Frame] = []
        data = bytes(data)
        n = len(data)
        i = 0
        while i < n:
            j = data.find(0, i)
            end = n if j < 0 else j
            if end > i and not self._discarding:
                if end - i > RX_BUFFER - len(self._buf):
                    self._buf.clear()
                    self._discarding = True
                    if self._synced:
                        self._count("oversize")
                else:
                    self._buf += data[i:end]
            if j < 0:
                break
            i = j + 1
            synced, self._synced = self._synced, True
            if self._discarding:
                self._discarding = False
            elif self._buf:
                result = self._check(bytes(self._buf))
                if isinstance(result, Frame):
                    self._count("frames_ok")
                    frames.append(result)
                elif synced:
                    self._count(result)
            self._buf.clear()
        return frames

    @staticmethod
    def _check(raw: bytes) -> Frame | str:
        """The frame in the encoded bytes, or the counter of the first check that fails."""
        try:
            dec = cobs_decode(raw)
        except ValueError:
            return "framing_errors"
        if len(dec) > MAX_DECODED:
            return "oversize"
        if len(dec) < HEADER_BYTES + CRC_BYTES:
            return "truncated"
        if crc16(dec[:-CRC_BYTES]) != int.from_bytes(dec[-CRC_BYTES:], "little"):
            return "crc_errors"
        if dec[0] != VERSION:
            return "version_errors"
        return Frame(dec[1], int.from_bytes(dec[2:4], "little"), dec[HEADER_BYTES:-CRC_BYTES])


# ---- payloads -----------------------------------------------------------------

def _value_format(numeric: int) -> str:
    if numeric == Numeric.FIXED:
        return "i"
    if numeric == Numeric.FLOAT:
        return "f"
    raise ValueError(f"numeric must be 0 (fixed) or 1 (float), not {numeric}")


def _need(payload: bytes, size: int, what: str, exact: bool = True) -> None:
    if (len(payload) != size) if exact else (len(payload) < size):
        raise ValueError(f"{what} payload is {n_bytes(len(payload))}, expected {'' if exact else 'at least '}{size}")


def pack_values(values: Sequence[float], numeric: int) -> bytes:
    """int32 (fixed) or float32 (float) values, little-endian: MEAS payload, CTRL outputs."""
    fmt = _value_format(numeric)
    vals = [int(v) for v in values] if fmt == "i" else [float(v) for v in values]
    return struct.pack(f"<{len(vals)}{fmt}", *vals)


def unpack_values(data: bytes, numeric: int) -> list:
    fmt = _value_format(numeric)
    if len(data) % 4:
        raise ValueError(f"{n_bytes(len(data))} is not a whole number of 4-byte values")
    return list(struct.unpack(f"<{len(data) // 4}{fmt}", data))


def wire_bytes(payload_bytes: int) -> int:
    """Bytes a frame with this payload takes on the wire: header, CRC, COBS and the delimiter."""
    decoded = HEADER_BYTES + payload_bytes + CRC_BYTES
    return decoded + decoded // 254 + 2


def pack_meas(values: Sequence[float], numeric: int) -> bytes:
    """MEAS payload: the controller's inputs struct (y and references, in its field order)."""
    data = pack_values(values, numeric)
    if len(data) > MAX_PAYLOAD:
        raise ValueError(f"MEAS payload of {len(data)} bytes exceeds the maximum of {MAX_PAYLOAD} bytes")
    return data


def _unpack_exact(layout: struct.Struct, payload: bytes, what: str) -> tuple:
    _need(payload, layout.size, what)
    return layout.unpack(payload)


@dataclass(frozen=True)
class Diagnostics:
    overflow_count: int
    step_cycles: int
    faults: int
    rx_errors: int


_DIAG = struct.Struct("<IIHH")
assert _DIAG.size == DIAG_BYTES
_START = struct.Struct("<BH")
_PARAM_READ = struct.Struct("<HB")


def pack_ctrl(u: Sequence[float], diag: Diagnostics, numeric: int) -> bytes:
    """CTRL payload (as a board sends it): outputs, then the 12 diagnostic bytes."""
    data = pack_values(u, numeric) + _DIAG.pack(diag.overflow_count, diag.step_cycles, diag.faults, diag.rx_errors)
    if len(data) > MAX_PAYLOAD:
        raise ValueError(f"CTRL payload of {len(data)} bytes exceeds the maximum of {MAX_PAYLOAD} bytes")
    return data


def unpack_ctrl(payload: bytes, n_channels: int, numeric: int) -> tuple[list, Diagnostics]:
    """CTRL payload -> (u per channel, Diagnostics)."""
    _need(payload, 4 * n_channels + DIAG_BYTES, "CTRL")
    u = unpack_values(payload[:4 * n_channels], numeric)
    return u, Diagnostics(*_DIAG.unpack(payload[4 * n_channels:]))


def pack_start(mode: int, timeout_periods: int) -> bytes:
    if mode not in tuple(Mode):
        raise ValueError(f"mode must be 0 (lockstep), 1 (realtime) or 2 (standalone), not {mode}")
    return _START.pack(mode, timeout_periods)


def unpack_start(payload: bytes) -> tuple[int, int]:
    return _unpack_exact(_START, payload, "START")


@dataclass(frozen=True)
class Ack:
    acked_type: int
    status: int

    @property
    def ok(self) -> bool:
        return self.status == AckStatus.OK


def pack_ack(acked_type: int, status: int) -> bytes:
    return struct.pack("<BB", acked_type, status)


def unpack_ack(payload: bytes) -> Ack:
    _need(payload, 2, "ACK")
    return Ack(payload[0], payload[1])


def pack_param_read(offset: int, length: int) -> bytes:
    if not 1 <= length <= PARAM_DATA_MAX:
        raise ValueError(f"PARAM_READ length {length} is outside 1..{PARAM_DATA_MAX}")
    return _PARAM_READ.pack(offset, length)


def unpack_param_read(payload: bytes) -> tuple[int, int]:
    return _unpack_exact(_PARAM_READ, payload, "PARAM_READ")


def _pack_offset_data(offset: int, data: bytes, what: str) -> bytes:
    if len(data) > PARAM_DATA_MAX:
        raise ValueError(f"{what} data of {len(data)} bytes exceeds the maximum of {PARAM_DATA_MAX} bytes")
    return struct.pack("<H", offset) + bytes(data)


def pack_param_write(offset: int, data: bytes) -> bytes:
    return _pack_offset_data(offset, data, "PARAM_WRITE")


def pack_param_data(offset: int, data: bytes) -> bytes:
    return _pack_offset_data(offset, data, "PARAM_DATA")


def unpack_param_data(payload: bytes) -> tuple[int, bytes]:
    """PARAM_DATA (and PARAM_WRITE) payload -> (offset, data)."""
    _need(payload, 2, "PARAM_DATA", exact=False)
    return int.from_bytes(payload[:2], "little"), bytes(payload[2:])


unpack_param_write = unpack_param_data


@dataclass(frozen=True)
class Info:
    protocol_version: int
    numeric: int
    n_channels: int
    reserved: int
    input_bytes: int
    output_bytes: int
    export_bytes: int
    ts_us: int
    prefix: str


_INFO = struct.Struct("<BBBBHHHI")
assert _INFO.size == INFO_FIXED_BYTES


def pack_info(info: Info) -> bytes:
    prefix = info.prefix.encode("ascii")
    if len(prefix) > INFO_PREFIX_MAX:
        raise ValueError(f"INFO prefix of {len(prefix)} bytes exceeds the maximum of {INFO_PREFIX_MAX} bytes")
    return _INFO.pack(info.protocol_version, info.numeric, info.n_channels, info.reserved, info.input_bytes,
                      info.output_bytes, info.export_bytes, info.ts_us) + prefix


def unpack_info(payload: bytes) -> Info:
    _need(payload, INFO_FIXED_BYTES, "INFO_REPLY", exact=False)
    if len(payload) > INFO_FIXED_BYTES + INFO_PREFIX_MAX:
        raise ValueError(f"INFO_REPLY payload is {len(payload)} bytes, "
                         f"at most {INFO_FIXED_BYTES + INFO_PREFIX_MAX} expected")
    fields = _INFO.unpack(payload[:INFO_FIXED_BYTES])
    try:
        prefix = payload[INFO_FIXED_BYTES:].decode("ascii")
    except UnicodeDecodeError:
        raise ValueError("INFO_REPLY prefix is not ASCII") from None
    return Info(*fields, prefix=prefix)


# TELEM: robot_status_t then robot_extra_t, little-endian (telemetry.c); 42 bytes
_TELEM = struct.Struct("<IiiiiIHHBiihHx")
TELEM_FIELDS = ("period", "r_um", "y_um", "u_mN", "rate", "work_cycles_max", "faults", "misses", "state",
                "odometry_um", "range_um", "accel_x", "dropped")


def pack_telem(values: dict) -> bytes:
    return _TELEM.pack(*(values[name] for name in TELEM_FIELDS))


def unpack_telem(payload: bytes) -> dict:
    """A TELEM payload as a dict of TELEM_FIELDS."""
    values = _unpack_exact(_TELEM, payload, "TELEM")
    return dict(zip(TELEM_FIELDS, values))


@dataclass(frozen=True)
class BridgeStatus:
    """The radio bridge's BRIDGE_STATUS payload (15 bytes, little-endian)."""
    radio_status: int       # i8: 0 = radio initialised, else the nrf24l01_init error
    received: int           # u32: radio payloads received from the robot
    dropped: int            # u32: payloads the bridge dropped (docs/protocol.md §10 says which)
    acks_queued: int        # u32: RADIO_SEND payloads queued as ACK payloads
    serial_rx_errors: int   # u16: frames from the laptop the bridge's receiver dropped


_BRIDGE_STATUS = struct.Struct("<bIIIH")
BRIDGE_STATUS_BYTES = _BRIDGE_STATUS.size
assert BRIDGE_STATUS_BYTES == 15


def pack_bridge_status(status: BridgeStatus) -> bytes:
    return _BRIDGE_STATUS.pack(status.radio_status, status.received, status.dropped, status.acks_queued,
                               status.serial_rx_errors)


def unpack_bridge_status(payload: bytes) -> BridgeStatus:
    return BridgeStatus(*_unpack_exact(_BRIDGE_STATUS, payload, "BRIDGE_STATUS"))


def pack_log(text: str) -> bytes:
    data = text.encode("utf-8")
    if len(data) > MAX_PAYLOAD:
        raise ValueError(f"LOG text of {len(data)} bytes exceeds the maximum of {MAX_PAYLOAD} bytes")
    return data


def unpack_log(payload: bytes) -> str:
    return bytes(payload).decode("utf-8", errors="replace")


__all__ = [name for name in dir() if not name.startswith("_")]
