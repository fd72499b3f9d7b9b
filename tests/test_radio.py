"""Radio payloads (NRF24L01): Python codec, shared vectors, the C codec through tests/c/radio_harness.c.

The vectors in tests/vectors/radio.json were generated once with hil/radio.py; the C encoder/decoder
(firmware/core/it3_radio.c) is checked against them independently, and both decoders are fuzzed with
the same random payloads.
"""

from __future__ import annotations

import dataclasses
import json
import re
import struct
import subprocess
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil import radio as R

from conftest import compile_c, require_tool, run_lines
from hil.protocol import AckStatus, crc16

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "firmware" / "core"
HARNESS_SRC = ROOT / "tests" / "c" / "radio_harness.c"
SAFETY_H = ROOT / "firmware" / "apps" / "patrol_robot" / "safety.h"
VECTORS = json.loads((ROOT / "tests" / "vectors" / "radio.json").read_text())

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Wcast-qual", "-Werror"]
FAST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
CLASSES = {cls.__name__: cls for cls in R.MESSAGES.values()}


def message_of(d: dict) -> R.Message:
    args = {k: (bytes.fromhex(v) if k == "data" else v) for k, v in d.items() if k != "message"}
    return CLASSES[d["message"]](**args)


def tokens(msg: R.Message) -> list[str]:
    """The harness's field tokens of a message (radio_harness.c, in dataclass field order)."""
    out = []
    for f in dataclasses.fields(msg):
        v = getattr(msg, f.name)
        out.append((v.hex() or "-") if isinstance(v, bytes) else str(v))
    return out


# ---- Python codec -----------------------------------------------------------------------

def test_constants_mirror_the_header():
    header = (CORE / "it3_radio.h").read_text()
    for cls in R.MESSAGES.values():
        name = re.sub(r"(?<!^)(?=[A-Z])", "_", cls.__name__).upper()
        assert f"IT3RP_{name} = 0x{cls.TYPE:02X}" in header, name
    for reason, code in R.ERRORS.items():
        assert re.search(rf"#define IT3RP_ERR_{reason.upper()} \({code}\)", header), reason
    for name, value in [("VERSION", R.VERSION), ("PAYLOAD_BYTES", R.PAYLOAD_BYTES), ("BODY_BYTES", R.BODY_BYTES),
                        ("CRC_OFFSET", R.CRC_OFFSET), ("PARAM_CHUNK_MAX", R.PARAM_CHUNK_MAX)]:
        assert re.search(rf"#define IT3RP_{name} {value}u", header), name
    assert f"#define IT3RP_AMPLITUDE_MAX_Q16 0x{R.AMPLITUDE_MAX_Q16:X}u" in header
    assert R.HEADER_BYTES + R.BODY_BYTES + 2 == R.PAYLOAD_BYTES == 32
    # the command types are the serial protocol's where the message is the same
    from hil import protocol as P
    for cls in (R.Start, R.Stop, R.ParamRead, R.ParamWrite, R.ParamCommit, R.Ack, R.ParamData, R.Telem):
        assert P.MsgType[re.sub(r"(?<!^)(?=[A-Z])", "_", cls.__name__).upper()] == cls.TYPE


def test_every_robot_fault_fits_the_u8_faults_field():
    """Every fault the radio can report fits TELEM's u8; ROBOT_FAULT_RADIO (no radio at boot) never goes
    over the air and is the only bit above it."""
    faults = dict(re.findall(r"#define ROBOT_FAULT_(\w+) +0x([0-9A-Fa-f]+)u", SAFETY_H.read_text()))
    bits = {name: int(v, 16) for name, v in faults.items()}
    assert bits.pop("RADIO") > R.TELEM_FAULTS_MAX
    assert len(bits) >= 8 and all(0 < b <= R.TELEM_FAULTS_MAX for b in bits.values())


def test_the_longest_bodies_fit():
    assert len(R.Telem(*(0,) * 11).pack_body()) == R.BODY_BYTES
    assert len(R.ParamWrite(0, bytes(R.PARAM_CHUNK_MAX)).pack_body()) <= R.BODY_BYTES
    assert all(len(R.encode(0, message_of(v["input"]))) == 32 for v in VECTORS["messages"])


@pytest.mark.parametrize("msg,field", [
    (R.Telem(-1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0), "period"),
    (R.Telem(0, 1 << 31, 0, 0, 0, 0, 0, 0, 0, 0, 0), "r_um"),
    (R.Telem(0, 0, 0, 1.5, 0, 0, 0, 0, 0, 0, 0), "u_mN"),
    (R.Telem(0, 0, 0, 0, 0, -1, 0, 0, 0, 0, 0), "theta_a_max_f16"),
    (R.Telem(0, 0, 0, 0, 0, 0, 0x10000, 0, 0, 0, 0), "ja_hat_f16"),
    (R.Telem(0, 0, 0, 0, 0, 0, 0, 0, 0, 0x100, 0), "faults"),
    (R.Telem(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x10000), "misses"),
    (R.SetAmplitude(R.AMPLITUDE_MAX_Q16 + 1), "scale_q16"),
    (R.ParamRead(0, 0), "length"),
    (R.ParamRead(0, 23), "length"),
    (R.ParamRead(0x10000, 1), "offset"),
    (R.ParamWrite(0, bytes(23)), "23 bytes"),
    (R.ParamData(-1, b""), "offset"),
    (R.Ack(0x100, 0, 0), "acked_type"),
    (R.Ack(2, 0, 256), "status"),
])
def test_bad_input_names_the_field(msg, field):
    with pytest.raises(ValueError, match=field):
        R.encode(1, msg)


def test_bad_seq_and_foreign_objects_are_refused():
    with pytest.raises(ValueError, match="seq"):
        R.encode(0x10000, R.Start())
    with pytest.raises(ValueError, match="not a radio message"):
        R.encode(0, object())
    assert R.SetAmplitude.of(1.5) == R.SetAmplitude(0x18000)
    with pytest.raises(ValueError, match="scale_q16"):
        R.SetAmplitude.of(4.01)


def test_ack_status_of_decode_failures_are_the_serial_protocols():
    assert (R.ACK_FOR["type"], R.ACK_FOR["body"], R.ACK_FOR["value"]) == (4, 1, 8)
    assert R.Ack(2, 5, AckStatus.OK).ok and not R.Ack(2, 5, AckStatus.BAD_STATE).ok


# ---- shared vectors in Python -----------------------------------------------------------

def test_vectors_cover_the_brief():
    msgs = VECTORS["messages"]
    assert {v["type"] for v in msgs} == set(R.MESSAGES)
    assert sum(v["input"] != v["decoded"] for v in msgs) >= 2                 # saturations
    telem_fields = [f.name for f in dataclasses.fields(R.Telem)]
    saturated = {k for v in msgs if v["input"] != v["decoded"] for k in telem_fields
                 if v["input"][k] != v["decoded"][k]}
    assert saturated == {"u_mN", "e1hat_um", "rate", "misses"}
    assert any(bytes.fromhex(v["payload_hex"])[4:30] == bytes(26) for v in msgs)   # a body of zeros
    assert any(len(v["input"].get("data", "")) == 2 * R.PARAM_CHUNK_MAX for v in msgs)
    assert {v["error"] for v in VECTORS["invalid"]} == set(R.ERRORS)


@pytest.mark.parametrize("v", VECTORS["messages"], ids=lambda v: v["name"])
def test_vector_python(v):
    payload = bytes.fromhex(v["payload_hex"])
    assert R.encode(v["seq"], message_of(v["input"])) == payload
    assert R.decode(payload) == (v["seq"], message_of(v["decoded"]))
    assert R.encode(v["seq"], message_of(v["decoded"])) == payload


@pytest.mark.parametrize("v", VECTORS["invalid"], ids=lambda v: v["name"])
def test_invalid_vector_python(v):
    with pytest.raises(R.RadioError) as e:
        R.decode(bytes.fromhex(v["payload_hex"]))
    assert e.value.reason == v["error"]


def test_every_single_bit_error_is_a_crc_error():
    for v in VECTORS["messages"]:
        payload = bytes.fromhex(v["payload_hex"])
        for bit in range(8 * 32):
            bad = bytearray(payload)
            bad[bit // 8] ^= 1 << (bit % 8)
            with pytest.raises(R.RadioError) as e:
                R.decode(bytes(bad))
            assert e.value.reason == "crc"


# ---- hypothesis: round trip and random payloads (Python) --------------------------------

U16 = st.integers(0, 0xFFFF)
I16 = st.integers(-(1 << 15), (1 << 15) - 1)
CHUNK = st.binary(max_size=R.PARAM_CHUNK_MAX)
MESSAGES = st.one_of(
    st.just(R.Start()), st.just(R.Stop()), st.just(R.ParamCommit()),
    st.builds(R.SetAmplitude, st.integers(0, R.AMPLITUDE_MAX_Q16)),
    st.builds(R.ParamRead, U16, st.integers(1, R.PARAM_CHUNK_MAX)),
    st.builds(R.ParamWrite, U16, CHUNK), st.builds(R.ParamData, U16, CHUNK),
    st.builds(R.Ack, st.integers(0, 255), U16, st.integers(0, 255)),
    st.builds(R.Telem, st.integers(0, (1 << 32) - 1), st.integers(*R.I32), st.integers(*R.I32), I16, I16,
              U16, U16, U16, I16, st.integers(0, 0xFF), st.integers(0, 0xFF)))


def with_crc(data30: bytes) -> bytes:
    return data30 + struct.pack("<H", crc16(data30))


# random payloads: raw bytes (the CRC almost always fails), and bodies behind a good header and CRC,
# mostly zero so that the body checks and the decoders' accepting paths are reached
BODIES = st.lists(st.one_of(st.just(0), st.just(0), st.integers(0, 255)), min_size=26, max_size=26).map(bytes)
PAYLOADS = st.one_of(
    st.binary(min_size=32, max_size=32),
    st.builds(lambda v, t, s, b: with_crc(bytes([v, t]) + struct.pack("<H", s) + b),
              st.sampled_from([1, 1, 1, 0, 2]), st.sampled_from(sorted(R.MESSAGES) + [0x01, 0x08, 0xFF]), U16,
              BODIES))
TRUNCATED = st.tuples(PAYLOADS, st.integers(0, 40)).map(lambda pn: (pn[0] + bytes(8))[:pn[1]])


@FAST
@given(U16, MESSAGES)
def test_round_trip_python(seq, msg):
    payload = R.encode(seq, msg)
    assert len(payload) == 32
    assert R.decode(payload) == (seq, msg)


def check_python_decode(payload: bytes) -> str:
    """Python decode of a random payload: the error reason, or 'ok' after checking it is canonical."""
    try:
        seq, msg = R.decode(payload)
    except R.RadioError as e:
        assert e.reason in R.ERRORS
        return e.reason
    assert crc16(payload[:30]) == struct.unpack_from("<H", payload, 30)[0]     # never a bad CRC
    assert R.encode(seq, msg) == payload                                       # one encoding per message
    return "ok"


@FAST
@given(st.one_of(PAYLOADS, TRUNCATED))
def test_python_decoder_on_random_payloads(payload):
    reason = check_python_decode(payload)
    if len(payload) != 32:
        assert reason == "length"


# ---- C codec -------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def harness(tmp_path_factory):
    """The harness with the C codec, built with the strict flags and address/undefined sanitizers."""
    gcc = require_tool("gcc")
    d = tmp_path_factory.mktemp("radio_harness")
    exe = d / "harness"
    compile_c([gcc, *STRICT, "-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", f"-I{CORE}",
         str(HARNESS_SRC), str(CORE / "it3_radio.c"), str(CORE / "it3_protocol.c"), "-o", str(exe)], d)
    return exe


def run_harness(exe: Path, lines: list[str]) -> list[str]:
    out = run_lines(exe, lines)
    assert len(out) == len(lines)
    return out


def c_encode_line(seq: int, msg: R.Message) -> str:
    return " ".join(["E", str(msg.TYPE), str(seq), *tokens(msg)])


def expected_c_decode(payload: bytes) -> str:
    """What the harness must print for D <payload>, from the Python decoder."""
    try:
        seq, msg = R.decode(payload)
    except R.RadioError as e:
        return f"ERR {R.ERRORS[e.reason]} {int(R.ACK_FOR.get(e.reason, -1))}"
    return " ".join(["M", str(msg.TYPE), str(seq), *tokens(msg), payload.hex()])


def test_c_vectors_encode(harness):
    msgs = VECTORS["messages"]
    out = run_harness(harness, [c_encode_line(v["seq"], message_of(v["input"])) for v in msgs])
    assert out == [v["payload_hex"] for v in msgs]


def test_c_vectors_decode_and_reencode(harness):
    msgs = VECTORS["messages"]
    out = run_harness(harness, [f"D {v['payload_hex']}" for v in msgs])
    for v, line in zip(msgs, out):
        decoded = message_of(v["decoded"])
        assert line == " ".join(["M", str(v["type"]), str(v["seq"]), *tokens(decoded), v["payload_hex"]]), v["name"]


def test_c_invalid_vectors(harness):
    inv = VECTORS["invalid"]
    out = run_harness(harness, [f"D {v['payload_hex'] or '-'}" for v in inv])
    for v, line in zip(inv, out):
        assert line == f"ERR {R.ERRORS[v['error']]} {int(R.ACK_FOR.get(v['error'], -1))}", v["name"]


def test_c_encoder_refuses_what_python_refuses(harness):
    telem = R.Telem(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    lines = [" ".join(["E", "138", "1", *tokens(telem)[:-2], "256", "0"]),     # faults beyond u8
             "E 9 1 262145",                                                    # amplitude above 4.0
             "E 5 1 0 0", "E 5 1 0 23",                                         # PARAM_READ length 0, 23
             f"E 6 1 0 {'aa' * 23}", f"E 133 1 0 {'aa' * 23}",                  # 23 data bytes
             "E 1 1", "E 255 1"]                                                # unknown types
    assert run_harness(harness, lines) == ["ERR -6", "ERR -6", "ERR -5", "ERR -5", "ERR -5", "ERR -5",
                                           "ERR -4", "ERR -4"]


def test_c_message_size(harness):
    (line,) = run_harness(harness, ["S"])
    assert int(line.split()[1]) <= 48


def test_c_retransmission_rule(harness):
    """A repeated (type, seq) is not executed again and gets the first ACK's status; anything else is new."""
    script = [("R 2 10 0", "0"),          # START seq 10: new, executed, ACK ok
              ("R 2 10 0", "1 0"),        # the laptop missed the ACK and retries: ACK ok again, not started twice
              ("R 2 10 0", "1 0"),
              ("R 9 11 8", "0"),          # the next command (SET_AMPLITUDE, refused: out of range)
              ("R 9 11 0", "1 8"),        # its retry is answered with the recorded status
              ("R 3 11 0", "0"),          # same seq, another type: a new command
              ("R 2 10 0", "0"),          # an old seq again is new (only the last command is remembered)
              ("I", "I"),                 # a robot reset forgets
              ("R 2 10 0", "0"),
              ("R 2 65535 0", "0"), ("R 2 0 0", "0"), ("R 2 0 0", "1 0")]   # seq wraps
    assert run_harness(harness, [cmd for cmd, _ in script]) == [want for _, want in script]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(U16, MESSAGES), min_size=1, max_size=30))
def test_c_round_trip_hypothesis(harness, items):
    payloads = [R.encode(seq, msg) for seq, msg in items]
    out = run_harness(harness, [c_encode_line(seq, msg) for seq, msg in items]
                      + [f"D {p.hex()}" for p in payloads])
    n = len(items)
    assert out[:n] == [p.hex() for p in payloads]                           # C encode == Python encode
    assert out[n:] == [expected_c_decode(p) for p in payloads]              # C decode == the message, re-encoded


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(PAYLOADS, TRUNCATED), min_size=1, max_size=40))
def test_c_and_python_decoders_agree_on_random_payloads(harness, payloads):
    out = run_harness(harness, [f"D {p.hex() or '-'}" for p in payloads])
    for p, line in zip(payloads, out):
        check_python_decode(p)
        assert line == expected_c_decode(p), p.hex()


# ---- cross compilers -------------------------------------------------------------------------

@pytest.mark.parametrize("cc,target", [
    ("arm-none-eabi-gcc", ["-mcpu=cortex-m3", "-mthumb"]),
    ("avr-gcc", ["-mmcu=atmega328p"]),
])
def test_cross_compile_warning_free_no_static_ram(cc, target, tmp_path):
    path = require_tool(cc)
    obj = tmp_path / "radio.o"
    compile_c([path, *target, "-Os", *STRICT, f"-I{CORE}", "-c", str(CORE / "it3_radio.c"), "-o", str(obj)], tmp_path)
    size = require_tool(cc.replace("gcc", "size"))
    r = subprocess.run([size, str(obj)], capture_output=True, text=True, check=True)
    text, data, bss = map(int, r.stdout.splitlines()[1].split()[:3])
    assert data == 0 and bss == 0 and text < 2048


# ---- binary16 of the adaptive quantities --------------------------------------------------

F16_EDGES = [(0, 0), (1, 0), (-1, 0), (65504, 0), (65505, 0), (65519, 0), (65520, 0), ((1 << 31) - 1, 0),
             (-(1 << 31), 0), (1, 24), (1, 25), (3, 26), (1, 26), (2047, 24), (2049, 35), (3, 1), (5, 3),
             (0x7FF, 11), (0xFFF, 12), (1, -8), (1 << 30, -20), (12345, 8)]


def test_c_f16_of_fixed_edges(harness):
    """it3rp_f16_of_fixed against Python's binary16 (struct 'e', ties to even): 0, the largest finite, the
    subnormals, the ties, both ends of int32 and negative fracs."""
    out = run_harness(harness, [f"F {q} {frac}" for q, frac in F16_EDGES])
    assert out == [f"F {R.f16_bits(abs(q) * 2.0 ** -frac)}" for q, frac in F16_EDGES]


@FAST
@given(st.lists(st.tuples(st.integers(*R.I32), st.integers(-10, 60)), min_size=1, max_size=50))
def test_c_f16_of_fixed_random(harness, cases):
    out = run_harness(harness, [f"F {q} {frac}" for q, frac in cases])
    assert out == [f"F {R.f16_bits(abs(q) * 2.0 ** -frac)}" for q, frac in cases]
