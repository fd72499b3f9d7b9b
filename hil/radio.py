"""it3gen radio payloads (NRF24L01, 32 bytes), host side.

Mirrors ``firmware/core/it3_radio.[ch]`` (docs/protocol.md, "Radio payloads
(NRF24L01)", is the specification)::

    payload = version u8 (=1) | type u8 | seq u16 LE | body 26 bytes (unused tail zero) | crc u16 LE
    crc     = CRC-16/CCITT-FALSE over bytes 0..29 (hil.protocol.crc16)

One dataclass per message; :func:`encode` packs ``(seq, message)`` into 32
bytes, :func:`decode` unpacks them or raises :class:`RadioError`, whose
``reason`` names the failed check as the C decoder's ``IT3RP_ERR_*`` does.
Bad input to a message raises ValueError naming the field.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields
from typing import ClassVar, Union

from hil.protocol import AckStatus, crc16

VERSION = 1
PAYLOAD_BYTES = 32
HEADER_BYTES = 4
BODY_BYTES = 26
CRC_OFFSET = 30
PARAM_CHUNK_MAX = 22            # data bytes of a PARAM_WRITE / PARAM_DATA, length of a PARAM_READ
AMPLITUDE_MAX_Q16 = 4 << 16     # SET_AMPLITUDE: 4.0
TELEM_MISSES_MAX = 0xFF         # TELEM.misses saturates here (u8 on the air)
TELEM_FAULTS_MAX = 0xFF         # TELEM.faults is u8: every ROBOT_FAULT_* bit is in the low byte

# the C decoder's results (it3_radio.h), by reason
ERRORS = {"length": -1, "crc": -2, "version": -3, "type": -4, "body": -5, "value": -6}
# the ACK status the robot answers a decode failure with (it3rp_ack_status); the others are dropped
ACK_FOR = {"type": AckStatus.UNKNOWN_TYPE, "body": AckStatus.BAD_LENGTH, "value": AckStatus.OUT_OF_RANGE}


class RadioError(ValueError):
    """A payload that failed a check; ``reason`` is a key of :data:`ERRORS`."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def _check(name: str, value: int, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name} = {value!r} is not an integer in {lo}..{hi}")
    return value


def _sat(value: int, lo: int, hi: int) -> int:
    return max(lo, min(hi, value))


I32 = (-(1 << 31), (1 << 31) - 1)
U32 = (0, (1 << 32) - 1)


# ---- messages -----------------------------------------------------------------

@dataclass(frozen=True)
class Start:
    """Laptop -> robot: start the run (no body)."""
    TYPE: ClassVar[int] = 0x02

    def pack_body(self) -> bytes:
        return b""

    @classmethod
    def unpack_body(cls, body: bytes) -> "Start":
        return cls()


@dataclass(frozen=True)
class Stop:
    """Laptop -> robot: controlled stop (no body)."""
    TYPE: ClassVar[int] = 0x03

    def pack_body(self) -> bytes:
        return b""

    @classmethod
    def unpack_body(cls, body: bytes) -> "Stop":
        return cls()


@dataclass(frozen=True)
class ParamCommit:
    """Laptop -> robot: validate and apply the staged parameter image (no body)."""
    TYPE: ClassVar[int] = 0x07

    def pack_body(self) -> bytes:
        return b""

    @classmethod
    def unpack_body(cls, body: bytes) -> "ParamCommit":
        return cls()


@dataclass(frozen=True)
class SetAmplitude:
    """Laptop -> robot: scale of the reference, Q16 (65536 = 1.0), 0 .. 4.0."""
    TYPE: ClassVar[int] = 0x09
    scale_q16: int

    @classmethod
    def of(cls, scale: float) -> "SetAmplitude":
        """The message for a scale given as a number (rounded to Q16)."""
        return cls(_check("scale_q16", round(scale * 65536), 0, AMPLITUDE_MAX_Q16))

    def pack_body(self) -> bytes:
        return struct.pack("<I", _check("scale_q16", self.scale_q16, 0, AMPLITUDE_MAX_Q16))

    @classmethod
    def unpack_body(cls, body: bytes) -> "SetAmplitude":
        (q16,) = struct.unpack_from("<I", body)
        if q16 > AMPLITUDE_MAX_Q16:
            raise RadioError("value", f"SET_AMPLITUDE scale_q16 = {q16} exceeds {AMPLITUDE_MAX_Q16} (4.0)")
        return cls(q16)


@dataclass(frozen=True)
class ParamRead:
    """Laptop -> robot: read ``length`` (1..22) bytes of the parameter image at ``offset``."""
    TYPE: ClassVar[int] = 0x05
    offset: int
    length: int

    def pack_body(self) -> bytes:
        return struct.pack("<HB", _check("offset", self.offset, 0, 0xFFFF),
                           _check("length", self.length, 1, PARAM_CHUNK_MAX))

    @classmethod
    def unpack_body(cls, body: bytes) -> "ParamRead":
        return cls(*struct.unpack_from("<HB", body))


@dataclass(frozen=True)
class _OffsetData:
    offset: int
    data: bytes = b""

    def pack_body(self) -> bytes:
        data = bytes(self.data)
        if len(data) > PARAM_CHUNK_MAX:
            raise ValueError(f"data of {len(data)} bytes exceeds the maximum of {PARAM_CHUNK_MAX} bytes")
        return struct.pack("<HB", _check("offset", self.offset, 0, 0xFFFF), len(data)) + data

    @classmethod
    def unpack_body(cls, body: bytes):
        offset, n = struct.unpack_from("<HB", body)
        return cls(offset, bytes(body[3:3 + n]))


@dataclass(frozen=True)
class ParamWrite(_OffsetData):
    """Laptop -> robot: stage 0..22 bytes of the parameter image at ``offset``."""
    TYPE: ClassVar[int] = 0x06


@dataclass(frozen=True)
class ParamData(_OffsetData):
    """Robot -> laptop: the answer to a PARAM_READ (same seq), bytes ``offset ..`` of the image."""
    TYPE: ClassVar[int] = 0x85


@dataclass(frozen=True)
class Ack:
    """Robot -> laptop: the command ``acked_type`` with seq ``acked_seq`` got ``status`` (AckStatus)."""
    TYPE: ClassVar[int] = 0x80
    acked_type: int
    acked_seq: int
    status: int

    @property
    def ok(self) -> bool:
        return self.status == AckStatus.OK

    def pack_body(self) -> bytes:
        return struct.pack("<BHB", _check("acked_type", self.acked_type, 0, 0xFF),
                           _check("acked_seq", self.acked_seq, 0, 0xFFFF), _check("status", self.status, 0, 0xFF))

    @classmethod
    def unpack_body(cls, body: bytes) -> "Ack":
        return cls(*struct.unpack_from("<BHB", body))


_TELEM = struct.Struct("<IiihhHHHhBB")
assert _TELEM.size == BODY_BYTES


def f16_value(bits: int) -> float:
    """The value of IEEE 754 binary16 ``bits`` (TELEM's adaptive quantities)."""
    return struct.unpack("<e", struct.pack("<H", bits))[0]


def f16_bits(value: float) -> int:
    """``value`` as binary16 bits, rounded to nearest (ties to even), 65504 beyond (it3rp_f16_of_fixed)."""
    return struct.unpack("<H", struct.pack("<e", max(-65504.0, min(65504.0, value))))[0]


@dataclass(frozen=True)
class Telem:
    """Robot -> laptop telemetry.  Packing saturates ``u_mN``, ``e1hat_um``, ``rate`` (i16) and ``misses``
    (u8), so decode(encode(x)) == x for values inside those ranges.  The ``*_f16`` fields are binary16
    bits (:func:`f16_value`)."""
    TYPE: ClassVar[int] = 0x8A
    period: int            # periods since the run started
    r_um: int              # reference, micrometres
    y_um: int              # measured output, micrometres
    u_mN: int              # the controller's force, mN
    e1hat_um: int          # the observer's tracking error estimate, micrometres
    theta_a_max_f16: int   # max |theta_a|, binary16, in y^(n)'s unit (m/s^2 for a position in m, n = 2)
    ja_hat_f16: int        # |Ja_hat|, binary16, same unit
    delta_hat_f16: int     # |delta_hat|, binary16, same unit
    rate: int              # commanded step rate, microsteps/s
    faults: int            # ROBOT_FAULT_* bits (firmware/apps/patrol_robot/safety.h)
    misses: int            # deadline misses

    def pack_body(self) -> bytes:
        c = {f.name: getattr(self, f.name) for f in fields(self)}
        _check("period", c["period"], *U32)
        for name in ("r_um", "y_um", "u_mN", "e1hat_um", "rate"):
            _check(name, c[name], *I32)
        for name in ("theta_a_max_f16", "ja_hat_f16", "delta_hat_f16"):
            _check(name, c[name], 0, 0xFFFF)
        _check("faults", c["faults"], 0, TELEM_FAULTS_MAX)
        _check("misses", c["misses"], 0, 0xFFFF)
        i16 = (-(1 << 15), (1 << 15) - 1)
        return _TELEM.pack(c["period"], c["r_um"], c["y_um"], _sat(c["u_mN"], *i16), _sat(c["e1hat_um"], *i16),
                           c["theta_a_max_f16"], c["ja_hat_f16"], c["delta_hat_f16"],
                           _sat(c["rate"], *i16), c["faults"], _sat(c["misses"], 0, TELEM_MISSES_MAX))

    @classmethod
    def unpack_body(cls, body: bytes) -> "Telem":
        return cls(*_TELEM.unpack_from(body))


Message = Union[Start, Stop, ParamCommit, SetAmplitude, ParamRead, ParamWrite, ParamData, Ack, Telem]
MESSAGES: dict[int, type] = {m.TYPE: m for m in (Start, Stop, ParamCommit, SetAmplitude, ParamRead, ParamWrite,
                                                 ParamData, Ack, Telem)}
COMMANDS = (Start, Stop, SetAmplitude, ParamRead, ParamWrite, ParamCommit)   # laptop -> robot


# ---- payloads -----------------------------------------------------------------

def encode(seq: int, msg: Message) -> bytes:
    """The 32-byte payload of ``msg`` with sequence number ``seq``."""
    if type(msg) not in MESSAGES.values():
        raise ValueError(f"{type(msg).__name__} is not a radio message")
    body = msg.pack_body()
    head = struct.pack("<BBH", VERSION, msg.TYPE, _check("seq", seq, 0, 0xFFFF))
    data = head + body + bytes(BODY_BYTES - len(body))
    return data + struct.pack("<H", crc16(data))


def _body_used(type_: int, body: bytes) -> int:
    if type_ in (Start.TYPE, Stop.TYPE, ParamCommit.TYPE):
        return 0
    if type_ == ParamRead.TYPE:
        if not 1 <= body[2] <= PARAM_CHUNK_MAX:
            raise RadioError("body", f"PARAM_READ length {body[2]} is outside 1..{PARAM_CHUNK_MAX}")
        return 3
    if type_ in (ParamWrite.TYPE, ParamData.TYPE):
        if body[2] > PARAM_CHUNK_MAX:
            raise RadioError("body", f"{MESSAGES[type_].__name__} length {body[2]} exceeds {PARAM_CHUNK_MAX}")
        return 3 + body[2]
    return {SetAmplitude.TYPE: 4, Ack.TYPE: 4, Telem.TYPE: BODY_BYTES}[type_]


def decode(payload: bytes) -> tuple[int, Message]:
    """``(seq, message)`` of a received payload; RadioError (a ValueError) naming the failed check,
    in the C decoder's order: length, crc, version, type, body, value."""
    payload = bytes(payload)
    if len(payload) != PAYLOAD_BYTES:
        raise RadioError("length", f"radio payload is {len(payload)} bytes, expected {PAYLOAD_BYTES}")
    (crc,) = struct.unpack_from("<H", payload, CRC_OFFSET)
    if crc16(payload[:CRC_OFFSET]) != crc:
        raise RadioError("crc", f"radio payload crc 0x{crc:04x} != 0x{crc16(payload[:CRC_OFFSET]):04x}")
    version, type_, seq = struct.unpack_from("<BBH", payload)
    if version != VERSION:
        raise RadioError("version", f"radio payload version {version}, expected {VERSION}")
    if type_ not in MESSAGES:
        raise RadioError("type", f"radio payload type 0x{type_:02x} is unknown")
    body = payload[HEADER_BYTES:CRC_OFFSET]
    used = _body_used(type_, body)
    if any(body[used:]):
        raise RadioError("body", f"{MESSAGES[type_].__name__} has non-zero bytes after its {used}-byte body")
    return seq, MESSAGES[type_].unpack_body(body)
