"""The learned-parameter image over the radio (firmware/apps/patrol_robot/param_image.c) on the host.

tests/c/param_image_test.c runs it against a stub controller whose 48-byte state is its own image's
data (the image: 48 bytes and the CRC-16 of them). What must hold: a read of offset 0 takes a
snapshot, and every later chunk comes from it however the state moves, with the snapshot's
checksum; a slot exports 11 bytes, so a read beyond what a slot can export is not answered yet and
is after enough slots; a staged write blocks the reads until a read of offset 0, and a commit
imports exactly the bytes staged, once.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from codegen.compiler import CFLAGS
from hil.protocol import AckStatus, crc16

from conftest import ROOT, compile_c, run_lines

APP = ROOT / "firmware" / "apps" / "patrol_robot"
CORE = ROOT / "firmware" / "core"
DATA = 48
NOT_YET = 0xFF
STUB_API = f"""/* a stub controller: its state is its image's data */
#include <stdint.h>
#define IT3_EXPORT_BYTES {DATA + 2}u
typedef struct {{ uint8_t b[{DATA}]; }} it3_stub_state_t;
#define IT3_STATE_T it3_stub_state_t
#define IT3_EXPORT_BYTE(s, k) ((s)->b[k])
int stub_import(it3_stub_state_t *s, const uint8_t *buf, uint16_t len);
#define IT3_IMPORT(s, buf, len) stub_import(s, buf, len)
"""


@pytest.fixture(scope="module")
def harness(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("param-image")
    (d / "it3_controller_api.h").write_text(STUB_API)
    exe = d / "param_image_test"
    compile_c(["gcc", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", *CFLAGS, f"-I{d}",
               f"-I{APP}", f"-I{CORE}", str(ROOT / "tests" / "c" / "param_image_test.c"), str(APP / "param_image.c"),
               str(CORE / "it3_protocol.c"), "-o", str(exe)])
    return exe


def run(exe: Path, *lines: str) -> list[tuple[str, int, bytes]]:
    out = []
    for line in run_lines(exe, list(lines)):
        kind, *rest = line.split()
        if kind == "import":
            out.append((kind, 0, bytes.fromhex(rest[0])))
        else:
            out.append((kind, int(rest[0]), bytes.fromhex(rest[1]) if len(rest) > 1 and rest[1] != "-" else b""))
    return out


def image_of(v: int) -> bytes:
    data = bytes((v + i) & 0xFF for i in range(DATA))
    return data + crc16(data).to_bytes(2, "little")


def test_a_read_is_one_snapshot_whatever_the_state_does(harness):
    reads = ["read 0 12", "set 100", "read 12 11", "slot", "slot", "set 200", "read 23 22", "slot", "read 45 5"]
    out = run(harness, *reads)
    got = b"".join(data for _, status, data in out if status == AckStatus.OK)
    assert [status for _, status, _ in out] == [0, 0, 0, 0]
    assert got == image_of(0)                                  # the state at the read of 0, with its checksum


def test_a_read_beyond_the_slots_export_waits(harness):
    # the read of 0 exports a chunk (22 bytes), every slot 11 more: 22, 33, 44, 50 (the whole, with its CRC)
    out = run(harness, "read 0 12", "read 34 16", "read 34 16", "read 34 16", "read 12 22")
    assert [status for _, status, _ in out] == [0, NOT_YET, NOT_YET, 0, 0]
    assert out[3][2] == image_of(0)[34:] and out[4][2] == image_of(0)[12:34]


def test_offset_0_takes_a_new_snapshot(harness):
    out = run(harness, "read 0 12", "set 7", "read 0 12", "slot", "slot", "slot", "slot", "read 12 22",
              "read 34 16")
    assert b"".join(d for _, _, d in out[1:]) == image_of(7)


def test_bad_offsets(harness):
    out = run(harness, f"read {DATA} 3", "write 49 0102", f"read 0 {DATA + 3}")
    assert [status for _, status, _ in out] == [AckStatus.BAD_OFFSET] * 3


def test_a_staged_write_blocks_reads_and_commits_once(harness):
    image = image_of(42)
    writes = [f"write {o} {image[o:o + 22].hex()}" for o in range(0, len(image), 22)]
    out = run(harness, *writes, "read 22 5", "commit", "commit")
    assert [status for kind, status, _ in out if kind == "write"] == [0, 0, 0]
    assert out[3][:2] == ("read", AckStatus.BAD_STATE)          # the buffer holds the write
    assert out[4] == ("import", 0, image) and out[5][:2] == ("commit", AckStatus.OK)
    assert out[6][:2] == ("commit", AckStatus.BAD_STATE)        # nothing staged any more


def test_a_read_of_0_drops_a_staged_write(harness):
    out = run(harness, "write 0 ffff", "read 0 12", "commit")
    assert out[1] == ("read", 0, image_of(0)[:12]) and out[2][:2] == ("commit", AckStatus.BAD_STATE)
