"""Serial protocol: Python codec, shared test vectors, the C codec through tests/c/protocol_harness.c.

The vectors in tests/vectors/protocol.json were generated once with hil/protocol.py;
the C encoder/decoder (firmware/core/it3_protocol.c) is checked against them
independently, and both decoders are run on the same random streams.
"""

from __future__ import annotations

import json
import random
import re
import struct
import subprocess
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil import protocol as P

from conftest import compile_c, require_tool, run_lines

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "firmware" / "core"
HARNESS_SRC = ROOT / "tests" / "c" / "protocol_harness.c"
VECTORS = json.loads((ROOT / "tests" / "vectors" / "protocol.json").read_text())

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Wcast-qual", "-Werror"]
ERROR_COUNTER = {"crc": "crc_errors", "framing": "framing_errors", "truncated": "truncated",
                 "oversize": "oversize", "version": "version_errors"}

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def only(counter: str | None, frames: int = 0) -> dict[str, int]:
    """Counters of a fresh decoder that saw ``frames`` good frames and one ``counter`` error."""
    c = {name: 0 for name in P.Decoder.COUNTERS}
    c["frames_ok"] = frames
    if counter:
        c[counter] += 1
    return c


def frame_of(v: dict) -> P.Frame:
    return P.Frame(v["type"], v["seq"], bytes.fromhex(v["payload_hex"]))


# ---- Python codec -----------------------------------------------------------------

def test_constants_mirror_the_header():
    header = (CORE / "it3_protocol.h").read_text()
    for name, value in [("MEAS", 0x01), ("START", 0x02), ("STOP", 0x03), ("RESET", 0x04), ("PARAM_READ", 0x05),
                        ("PARAM_WRITE", 0x06), ("PARAM_COMMIT", 0x07), ("INFO", 0x08), ("ACK", 0x80),
                        ("CTRL", 0x81), ("PARAM_DATA", 0x85), ("INFO_REPLY", 0x88), ("LOG", 0x89)]:
        assert f"IT3P_{name} = 0x{value:02X}" in header
        assert P.MsgType[name] == value
    for flag in P.Fault:
        if flag.value:
            assert f"IT3P_FAULT_{flag.name}" in header and f"0x{flag.value:04X}u" in header
    for status in P.AckStatus:
        assert re.search(rf"#define IT3P_ACK_{status.name} +{status.value}u", header), status
    assert re.search(rf"#define IT3P_VERSION {P.VERSION}u", header)
    assert re.search(rf"#define IT3P_REVISION {P.REVISION}u", header)
    assert (P.MAX_PAYLOAD, P.MAX_DECODED, P.MAX_ENCODED) == (200, 206, 208)


def test_crc_is_ccitt_false():
    assert P.crc16(b"123456789") == 0x29B1          # the catalogued check value of CRC-16/CCITT-FALSE
    assert P.crc16(b"") == 0xFFFF


def test_cobs_textbook_examples():
    assert P.cobs_encode(b"") == b"\x01"
    assert P.cobs_encode(b"\x00") == b"\x01\x01"
    assert P.cobs_encode(b"\x00\x00") == b"\x01\x01\x01"
    assert P.cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert P.cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    run = bytes(range(1, 256))
    assert P.cobs_encode(run[:254]) == b"\xff" + run[:254]
    assert P.cobs_encode(run) == b"\xff" + run[:254] + b"\x02\xff"
    assert P.cobs_encode(b"\x00" + run[:254]) == b"\x01\xff" + run[:254]
    # the decoder also accepts the non-minimal trailing empty block
    assert P.cobs_decode(b"\xff" + run[:254] + b"\x01") == run[:254]
    for invalid in (b"\x05\x11", b"\x03\x11\x00", b"\x00"):
        with pytest.raises(ValueError):
            P.cobs_decode(invalid)


def test_encode_rejects_oversize_payload_naming_the_size():
    with pytest.raises(ValueError, match="201 bytes"):
        P.encode(P.Frame(P.MEAS, 0, bytes(201)))
    with pytest.raises(ValueError):
        P.encode(P.Frame(0x100, 0, b""))
    with pytest.raises(ValueError):
        P.encode(P.Frame(P.MEAS, 0x10000, b""))
    assert len(P.encode(P.Frame(P.MEAS, 0, bytes(200)))) == P.MAX_ENCODED


@FAST
@given(st.integers(0, 255), st.integers(0, 0xFFFF), st.binary(max_size=P.MAX_PAYLOAD))
def test_round_trip(type_, seq, payload):
    frame = P.Frame(type_, seq, payload)
    wire = P.encode(frame)
    assert wire[-1] == 0 and 0 not in wire[:-1]
    assert len(wire) <= P.MAX_ENCODED
    dec = P.Decoder()
    assert dec.feed(wire) == [frame]
    assert dec.counters() == only(None, 1)


@FAST
@given(st.binary(max_size=1200))
def test_cobs_round_trip_any_length(data):
    enc = P.cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + len(data) // 254 + 1
    assert P.cobs_decode(enc) == data


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    return [data[a:b] for a, b in zip([0] + points, points + [len(data)])]


@FAST
@given(st.lists(st.one_of(st.binary(max_size=300),
                          st.binary(min_size=200, max_size=600).map(lambda b: b.replace(b"\x00", b"\x01")),
                          st.builds(lambda t, s, p: P.encode(P.Frame(t, s, p)), st.integers(0, 255),
                                    st.integers(0, 0xFFFF), st.binary(max_size=200))),
                max_size=8).map(b"".join),
       st.lists(st.integers(0, 10_000), max_size=12),
       st.integers(0, 255), st.integers(0, 0xFFFF), st.binary(max_size=200))
def test_decoder_survives_any_stream(garbage, cuts, type_, seq, payload):
    dec = P.Decoder()
    frames = []
    for chunk in _chunks(garbage, cuts):
        frames += dec.feed(chunk)
        assert dec.buffered <= P.RX_BUFFER
    c = dec.counters()
    assert c["frames_ok"] == len(frames)
    assert c["frames_ok"] + dec.rx_errors <= garbage.count(0) + 1
    assert all(len(f.payload) <= P.MAX_PAYLOAD for f in frames)
    # chunking does not matter
    whole = P.Decoder()
    assert whole.feed(garbage) == frames and whole.counters() == c
    # after garbage and one resync zero, a valid frame still comes through
    good = P.Frame(type_, seq, payload)
    assert dec.feed(b"\x00" + P.encode(good)) == [good]


@pytest.mark.parametrize("kind,wire", [
    ("crc_errors", P.encode(P.Frame(P.MEAS, 1, b"abc"))[:-2] + b"\x55\x00"),
    ("framing_errors", b"\x09\x01\x02\x00"),
    ("truncated", P.cobs_encode(b"\x01\x08\x00") + b"\x00"),
    ("oversize", b"\x07" * 500 + b"\x00"),
    ("oversize", P.cobs_encode(b"\x01\x01\x00\x00" + bytes(201) + b"\x00\x00") + b"\x00"),
    ("version_errors", P.cobs_encode(b"\x07\x08\x00\x00" + struct.pack("<H", P.crc16(b"\x07\x08\x00\x00")))
     + b"\x00"),
])
def test_bad_frame_counted_dropped_and_next_decoded(kind, wire):
    dec = P.Decoder()
    nxt = P.Frame(P.CTRL, 99, b"\x00\x01\x02")
    assert dec.feed(b"\x00" + wire) == []                       # in sync: after a 0x00
    assert dec.feed(P.encode(nxt)) == [nxt]
    assert dec.counters() == only(kind, 1)
    assert dec.rx_errors == 1


# What a receiver may see first when it joins a stream midway (booted, or its UART enabled, in the middle
# of a frame): every tail of a frame, and a run longer than the buffer.
WIRE = P.encode(P.Frame(P.MEAS, 7, struct.pack("<4i", 65536, -3, 0, 12345)))
JOINED_MIDWAY = [WIRE[k:] for k in range(1, len(WIRE) - 1)] + [b"\x55" * 300 + b"\x00"]


def test_a_decoder_joining_a_stream_midway_counts_nothing_before_its_first_zero(harness):
    nxt = P.Frame(P.INFO_REPLY, 5, b"\x01\x00\x02")
    streams = [start + P.encode(nxt) for start in JOINED_MIDWAY]
    for stream, c_result in zip(streams, c_decode(harness, streams)):
        assert py_decode(stream) == c_result == ([nxt], only(None, 1)), stream.hex()
    # in sync, each is one error
    for start, (frames, counters) in zip(JOINED_MIDWAY, c_decode(harness, [b"\x00" + s for s in JOINED_MIDWAY])):
        assert py_decode(b"\x00" + start) == (frames, counters)
        assert frames == [] and sum(counters.values()) == 1 and counters["frames_ok"] == 0, start.hex()


def test_idle_zeros_are_not_errors_and_counters_saturate():
    dec = P.Decoder()
    assert dec.feed(b"\x00" * 50) == []
    assert dec.counters() == only(None)
    dec.feed(b"\x01\x00" * 70_000)                      # 70000 empty (truncated) frames
    assert dec.truncated == P.COUNTER_MAX and dec.rx_errors == P.COUNTER_MAX
    dec.feed(b"\x09\x00")
    assert dec.framing_errors == 1 and dec.rx_errors == P.COUNTER_MAX


def test_payload_helpers():
    assert P.unpack_start(P.pack_start(P.Mode.REALTIME, 300)) == (1, 300)
    assert P.unpack_start(P.pack_start(P.Mode.STANDALONE, 0)) == (2, 0)
    with pytest.raises(ValueError):
        P.pack_start(3, 0)
    u, d = P.unpack_ctrl(P.pack_ctrl([-5, 7, 1 << 30], P.Diagnostics(1, 2, 0x11, 4), P.Numeric.FIXED), 3,
                         P.Numeric.FIXED)
    assert u == [-5, 7, 1 << 30] and d == P.Diagnostics(1, 2, 0x11, 4)
    assert P.Fault(d.faults) == P.Fault.DEADLINE_MISS | P.Fault.STALE_MEAS
    u, d = P.unpack_ctrl(P.pack_ctrl([0.5, -2.0], P.Diagnostics(0, 0, 0, 0), P.Numeric.FLOAT), 2, P.Numeric.FLOAT)
    assert u == [0.5, -2.0]
    with pytest.raises(ValueError, match="CTRL payload is 20 bytes, expected 16"):
        P.unpack_ctrl(bytes(20), 1, P.Numeric.FIXED)
    assert P.pack_meas([1, -1], P.Numeric.FIXED) == b"\x01\x00\x00\x00\xff\xff\xff\xff"
    assert P.unpack_values(P.pack_meas([1.5], P.Numeric.FLOAT), P.Numeric.FLOAT) == [1.5]
    assert P.unpack_param_read(P.pack_param_read(513, 198)) == (513, 198)
    with pytest.raises(ValueError):
        P.pack_param_read(0, 199)
    assert P.unpack_param_data(P.pack_param_data(7, b"xyz")) == (7, b"xyz")
    assert P.unpack_param_write(P.pack_param_write(8, b"")) == (8, b"")
    with pytest.raises(ValueError, match="199 bytes"):
        P.pack_param_write(0, bytes(199))
    assert P.unpack_ack(P.pack_ack(P.PARAM_COMMIT, P.AckStatus.IMPORT_FAILED)) == P.Ack(0x07, 3)
    assert P.ack_reason(P.AckStatus.OUT_OF_RANGE) == "out of range" and P.ack_reason(200) == "status 200"
    for n in (0, 16, 200):                                   # the wire size the link budget uses
        assert P.wire_bytes(n) == len(P.encode(P.Frame(P.MEAS, 0x0101, bytes(range(1, n + 1)))))
    info = P.Info(1, 1, 4, 0, 40, 16, 1234, 500, "arm_" + "x" * 28)
    assert P.unpack_info(P.pack_info(info)) == info
    with pytest.raises(ValueError):
        P.pack_info(P.Info(1, 1, 4, 0, 40, 16, 1234, 500, "x" * 33))
    with pytest.raises(ValueError):
        P.unpack_info(bytes(13))
    assert P.unpack_log(P.pack_log("hello")) == "hello"


# ---- shared vectors in Python -----------------------------------------------------

def test_vectors_cover_the_brief():
    frames = VECTORS["frames"]
    assert len(frames) >= 15
    assert {v["type"] for v in frames} >= {int(t) for t in P.MsgType}
    payloads = [bytes.fromhex(v["payload_hex"]) for v in frames]
    assert b"" in payloads and any(len(p) == P.MAX_PAYLOAD for p in payloads)
    assert any(b"\x00\x00" in p for p in payloads)
    assert any(len(bytes.fromhex(v["encoded_hex"])) == P.MAX_ENCODED for v in frames)
    # 0xFF COBS blocks: a frame cannot hold 254 non-zero bytes in a row (206 at most), so they are
    # exercised by the raw COBS vectors and by an oversize invalid vector
    assert any(P.cobs_encode(bytes.fromhex(v["data_hex"]))[0] == 0xFF for v in VECTORS["cobs"])
    assert any(bytes.fromhex(v["encoded_hex"])[0] == 0xFF for v in VECTORS["invalid"])
    assert {v["error"] for v in VECTORS["invalid"]} == set(ERROR_COUNTER)


@pytest.mark.parametrize("v", VECTORS["frames"], ids=lambda v: v["name"])
def test_vector_python(v):
    frame = frame_of(v)
    assert P.encode(frame).hex() == v["encoded_hex"]
    dec = P.Decoder()
    assert dec.feed(bytes.fromhex(v["encoded_hex"])) == [frame]


@pytest.mark.parametrize("v", VECTORS["cobs"], ids=lambda v: v["name"])
def test_cobs_vector_python(v):
    assert P.cobs_encode(bytes.fromhex(v["data_hex"])).hex() == v["encoded_hex"]
    assert P.cobs_decode(bytes.fromhex(v["encoded_hex"])).hex() == v["data_hex"]


@pytest.mark.parametrize("v", VECTORS["invalid"], ids=lambda v: v["name"])
def test_invalid_vector_python(v):
    dec = P.Decoder()
    assert dec.feed(b"\x00" + bytes.fromhex(v["encoded_hex"])) == []
    assert dec.counters() == only(ERROR_COUNTER[v["error"]])
    good = frame_of(VECTORS["frames"][2])
    assert dec.feed(P.encode(good)) == [good]


# ---- C codec ------------------------------------------------------------------------

@pytest.fixture(scope="session")
def harness_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("protocol_harness")


@pytest.fixture(scope="session")
def harness(harness_dir):
    gcc = require_tool("gcc")
    exe = harness_dir / "harness"
    compile_c([gcc, *STRICT, "-O2", f"-I{CORE}", str(HARNESS_SRC), str(CORE / "it3_protocol.c"), "-o", str(exe)],
        harness_dir)
    return exe


@pytest.fixture(scope="session")
def harness_asan(harness_dir):
    gcc = require_tool("gcc")
    exe = harness_dir / "harness_asan"
    compile_c([gcc, *STRICT, "-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
         "-fno-sanitize-recover=all", f"-I{CORE}", str(HARNESS_SRC), str(CORE / "it3_protocol.c"),
         "-o", str(exe)], harness_dir)
    return exe




def hexarg(b: bytes) -> str:
    return b.hex() if b else "-"


def c_decode(exe: Path, streams: list[bytes]) -> list[tuple[list[P.Frame], dict[str, int]]]:
    """Decode each stream with a fresh C receiver: (frames, counters) per stream."""
    out = run_lines(exe, [f"D {hexarg(s)}" for s in streams])
    results, frames = [], []
    for line in out:
        tag, *f = line.split()
        if tag == "F":
            frames.append(P.Frame(int(f[0]), int(f[1]), b"" if f[2] == "-" else bytes.fromhex(f[2])))
        else:
            assert tag == "C"
            results.append((frames, dict(zip(P.Decoder.COUNTERS, map(int, f)))))
            frames = []
    assert len(results) == len(streams)
    return results


def py_decode(stream: bytes) -> tuple[list[P.Frame], dict[str, int]]:
    dec = P.Decoder()
    frames = dec.feed(stream)
    return frames, dec.counters()


def test_c_selftest_and_sizes(harness):
    out = run_lines(harness, ["T", "S"])
    assert out[0] == "T ok"
    _, rx, frame = out[1].split()
    assert int(rx) <= 224 and int(frame) <= 206


def test_c_vectors_encode(harness):
    frames = VECTORS["frames"]
    out = run_lines(harness, [f"E {v['type']} {v['seq']} {hexarg(bytes.fromhex(v['payload_hex']))}"
                                for v in frames] + [f"E 1 0 {'aa' * 201}"])
    assert out[:-1] == [v["encoded_hex"] for v in frames]
    assert out[-1] == "ERR"                                   # len > IT3P_MAX_PAYLOAD


def test_c_vectors_decode(harness):
    frames = VECTORS["frames"]
    results = c_decode(harness, [bytes.fromhex(v["encoded_hex"]) for v in frames])
    for v, (got, counters) in zip(frames, results):
        assert got == [frame_of(v)], v["name"]
        assert counters == only(None, 1), v["name"]
    # all vectors back to back in one stream
    (got, counters), = c_decode(harness, [b"".join(bytes.fromhex(v["encoded_hex"]) for v in frames)])
    assert got == [frame_of(v) for v in frames] and counters == only(None, len(frames))


def test_c_cobs_vectors(harness):
    cobs = VECTORS["cobs"]
    out = run_lines(harness, [f"X {hexarg(bytes.fromhex(v['data_hex']))}" for v in cobs]
                      + [f"Y {hexarg(bytes.fromhex(v['encoded_hex']))}" for v in cobs]
                      + ["Y 0511", "Y 031100", "K 313233343536373839"])
    n = len(cobs)
    assert out[:n] == [v["encoded_hex"] for v in cobs]
    assert out[n:2 * n] == [v["data_hex"] or "-" for v in cobs]
    assert out[2 * n:] == ["ERR", "ERR", str(0x29B1)]


def test_c_invalid_vectors(harness):
    inv = VECTORS["invalid"]
    good = frame_of(VECTORS["frames"][2])
    results = c_decode(harness, [b"\x00" + bytes.fromhex(v["encoded_hex"]) + P.encode(good) for v in inv])
    for v, (got, counters) in zip(inv, results):
        assert got == [good], v["name"]
        assert counters == only(ERROR_COUNTER[v["error"]], 1), v["name"]


def _random_stream(rng: random.Random) -> bytes:
    parts = []
    for _ in range(rng.randrange(1, 14)):
        kind = rng.randrange(8)
        frame = P.Frame(rng.randrange(256), rng.randrange(65536),
                        bytes(rng.choice((rng.randrange(256), 0, 1, 255)) for _ in range(rng.randrange(201))))
        wire = P.encode(frame)
        if kind == 0:
            parts.append(bytes(rng.randrange(256) for _ in range(rng.randrange(300))))
        elif kind == 1:
            parts.append(bytes(rng.choice((0, 0, rng.randrange(256))) for _ in range(rng.randrange(60))))
        elif kind == 2:
            parts.append(wire)
        elif kind == 3:                                          # one byte replaced
            i = rng.randrange(len(wire))
            parts.append(wire[:i] + bytes([rng.randrange(256)]) + wire[i + 1:])
        elif kind == 4:                                          # cut short
            parts.append(wire[:rng.randrange(len(wire))])
        elif kind == 5:                                          # long non-zero run
            parts.append(bytes(rng.randrange(1, 256) for _ in range(rng.randrange(150, 500))))
        elif kind == 6:                                          # bad version, good CRC
            body = bytes([rng.randrange(256), frame.type]) + struct.pack("<H", frame.seq) + frame.payload
            parts.append(P.cobs_encode(body + struct.pack("<H", P.crc16(body))) + b"\x00")
        else:                                                    # decoded length around the limits
            n = rng.choice((0, 1, 5, 6, 7, 205, 206, 207, 208))
            parts.append(P.cobs_encode(bytes(rng.randrange(256) for _ in range(n))) + b"\x00")
    return b"".join(parts)


def test_c_and_python_decoders_agree_on_random_streams(harness):
    rng = random.Random(20240601)
    streams = [_random_stream(rng) for _ in range(300)]
    totals = dict.fromkeys(P.Decoder.COUNTERS, 0)
    for stream, c_result in zip(streams, c_decode(harness, streams)):
        py = py_decode(stream)
        assert c_result == py, stream.hex()
        for k, v in py[1].items():
            totals[k] += v
    assert all(totals.values()), totals                        # every path was exercised


@settings(max_examples=40, deadline=None)
@given(st.lists(st.binary(max_size=400), min_size=1, max_size=20))
def test_c_and_python_decoders_agree_hypothesis(harness, streams):
    for stream, c_result in zip(streams, c_decode(harness, streams)):
        assert c_result == py_decode(stream)


def test_c_fuzz_under_asan_ubsan(harness_asan):
    out = run_lines(harness_asan, ["T"] + [f"Z {seed} 150000" for seed in (1, 2, 3, 0xDEADBEEF)])
    assert out[0] == "T ok"
    for line in out[1:]:
        tag, ok, fed, frames, *_ = line.split()
        assert (tag, ok) == ("Z", "ok") and int(fed) >= 150000 and int(frames) > 100


# ---- cross compilers --------------------------------------------------------------

@pytest.mark.parametrize("cc,target", [
    ("arm-none-eabi-gcc", ["-mcpu=cortex-m3", "-mthumb"]),
    ("avr-gcc", ["-mmcu=atmega328p"]),
])
def test_cross_compile_warning_free(cc, target, tmp_path):
    path = require_tool(cc)
    compile_c([path, *target, "-Os", *STRICT, "-c", str(CORE / "it3_protocol.c"), "-o", str(tmp_path / "p.o")], tmp_path)


def test_avr_ram_footprint(tmp_path):
    cc = require_tool("avr-gcc")
    nm = require_tool("avr-nm")
    probe = tmp_path / "probe.c"
    probe.write_text('#include "it3_protocol.h"\n'
                     "char size_rx[sizeof(it3p_rx_t)];\nchar size_frame[sizeof(it3p_frame_t)];\n")
    obj = tmp_path / "probe.o"
    compile_c([cc, "-mmcu=atmega328p", "-Os", *STRICT, f"-I{CORE}", "-c", str(probe), "-o", str(obj)], tmp_path)
    r = subprocess.run([nm, "-S", str(obj)], capture_output=True, text=True, check=True)
    sizes = {parts[-1]: int(parts[1], 16) for parts in (line.split() for line in r.stdout.splitlines())
             if len(parts) == 4}
    assert sizes["size_rx"] == 224          # 208 buffer + n + discarding + synced + 6 counters, no padding on AVR
    assert sizes["size_frame"] == 205       # type + seq + len + 200 payload
    # the codec itself uses no static RAM (no tables in .data/.bss)
    size = require_tool("avr-size")
    obj2 = tmp_path / "p.o"
    compile_c([cc, "-mmcu=atmega328p", "-Os", *STRICT, "-c", str(CORE / "it3_protocol.c"), "-o", str(obj2)], tmp_path)
    r = subprocess.run([size, str(obj2)], capture_output=True, text=True, check=True)
    text, data, bss = map(int, r.stdout.splitlines()[1].split()[:3])
    assert data == 0 and bss == 0 and text < 4096
