"""Hardware-in-the-loop with the generated controller on emulated boards.

Example 2 closes the loop over the serial protocol on QEMU STM32F1 and QEMU
ATmega328P; the board's learned parameters are checked bit for bit against
the same C compiled for the host.
"""

import json
import random
import time
from pathlib import Path

import numpy as np
import pytest

from codegen.config import load_config
from codegen.simulate import build_scenario, run
from codegen.verify import CLibrary, compile_shared
from hil import emulators, protocol as P
from codegen.interface import input_values
from codegen.board import BoardController
from hil.harness import Board, BoardError

from conftest import EXAMPLES, run_cli

FJ = EXAMPLES / "flexible_joint.toml"


@pytest.mark.slow
@pytest.mark.emulator
@pytest.mark.parametrize("target", ["qemu-stm32f1", "qemu-atmega328p"])
def test_hil_example2_on_emulated_board(target, tmp_path):
    proc = run_cli("hil", str(FJ), "--target", target, "--duration", "2", "--out", str(tmp_path), "--quiet")
    hil = json.loads((tmp_path / "hil.json").read_text())
    if target == "qemu-stm32f1":              # the step fits the 1 ms period: a clean run
        assert proc.returncode == 0 and hil["deadline_misses"] == 0, proc.stdout + proc.stderr
    else:                                     # an AVR step outlasts it: a failure, named (issue 11 item 8)
        assert proc.returncode == 1 and hil["deadline_misses"] > 0, proc.stdout + proc.stderr
        assert f"had {hil['deadline_misses']} deadline misses (--allow-misses to accept)" in proc.stderr
    assert hil["T"] == pytest.approx(2.0)
    assert hil["frames"] >= 2000
    assert hil["closed_loop_rms_rel_diff"] <= 0.02
    assert hil["crc_errors"] == 0 and hil["timeouts"] == 0 and hil["board_rx_errors"] == 0
    assert hil["overflow_count"] == 0
    assert hil["faults"] & ~int(P.Fault.DEADLINE_MISS) == 0
    if target == "qemu-stm32f1":              # QEMU's AVR timers do not count cycles
        assert hil["step_cycles_median"] > 0
    assert (tmp_path / "serial.log").stat().st_size > 0
    assert (tmp_path / "tracking.png").read_bytes()[:4] == b"\x89PNG"


def _images(config: Path, out: Path, targets) -> tuple[dict, dict, CLibrary]:
    """The protocol images of a design for the targets (and the host), plus the same C as a host library."""
    images = {}
    for target in ("host", *targets):
        proc = run_cli("build", str(config), "--target", target, "--out", str(out / target), "--quiet")
        assert proc.returncode == 0, proc.stderr
        images[target] = json.loads((out / target / "build.json").read_text())
    layout = json.loads((out / "host" / "gen" / "layout.json").read_text())
    return images, layout, CLibrary(compile_shared(out / "host" / "gen", out, layout["prefix"]), layout)


@pytest.fixture(scope="module")
def fj_images(tmp_path_factory):
    """Example 2 built for the host, the STM32F1 and the ATmega328P, plus the same C as a host library."""
    return _images(FJ, tmp_path_factory.mktemp("fj"), ("stm32f1", "atmega328p"))


def _measurements(n, config=FJ):
    cfg = load_config(config)
    rec = []
    run(build_scenario(cfg, duration=n * cfg.ts), on_step=lambda k, y, refs, *a: rec.append((y.copy(), refs)))
    return rec


def _emulator(target, elf, tmp_path):
    if target == "host":
        return emulators.host_pty(elf, log_dir=tmp_path)
    if target == "atmega328p":
        return emulators.qemu_atmega328p(elf, log_dir=tmp_path)
    return emulators.qemu_stm32f1(elf, log_dir=tmp_path)


def _lockstep_as_host(board, layout, lib, meas):
    """The board reset and stepped in lockstep over the measurements, every control value equal to the
    host library's bit for bit; the board stopped after. Returns the host library's state."""
    host_state = lib.new_state()
    board.connect()
    board.reset()
    board.start(P.Mode.LOCKSTEP, 0)
    ctrl = BoardController(board, layout)
    state = ctrl.initial_state()
    for y, refs in meas:
        u_board, state, _ = ctrl.step(state, y, refs)
        assert np.array_equal(u_board, lib.step(host_state, *lib.quantize(y, refs)))
    board.stop()
    return host_state


@pytest.mark.slow
@pytest.mark.parametrize("target", ["host", pytest.param("stm32f1", marks=pytest.mark.emulator),
                                    pytest.param("atmega328p", marks=pytest.mark.emulator)])
def test_board_learns_exactly_what_the_host_c_learns(fj_images, target, tmp_path):
    """Learned parameters read from the board equal the host-compiled C's, bit for bit;
    written back to a reset board they read back identical; a corrupted image is refused.
    On the ATmega328P this is what holds the AVR-only asm of the step (products, adds) to the portable C."""
    images, layout, lib = fj_images
    with _emulator(target, images[target]["elf"], tmp_path) as emu, \
            Board(emu.url, timeout_s=5.0, log_path=tmp_path / "serial.log") as board:
        host_state = _lockstep_as_host(board, layout, lib, _measurements(300))
        image = board.read_params(layout["export_bytes"])
        assert image == lib.export(host_state)
        assert image != lib.export(lib.new_state())        # it learned something
        board.reset()
        assert board.read_params(layout["export_bytes"]) == lib.export(lib.new_state())
        if not images[target]["param_write"]:       # no RAM for a staged copy (the ATmega328P's 1,004 bytes)
            with pytest.raises(BoardError, match="refused PARAM_WRITE"):
                board.write_params(image)
            return
        board.write_params(image)
        assert board.read_params(layout["export_bytes"]) == image
        bad = bytearray(image)
        bad[40] ^= 0x10
        with pytest.raises(BoardError, match="refused PARAM_COMMIT: bad crc"):
            board.write_params(bytes(bad))
        # refused: the board keeps the parameters it had, and still answers
        assert board.read_params(layout["export_bytes"]) == image
        assert board.info().prefix == layout["prefix"]


@pytest.mark.slow
@pytest.mark.emulator
def test_avr_step_of_example1_is_the_host_step(tmp_path):
    """Example 1 (a one-input b reading a's memberships, one-input cut groups) on the ATmega328P: every
    control value and the learned parameters equal the host C's, bit for bit (the AVR-only asm paths)."""
    images, layout, lib = _images(EXAMPLES / "patrol_robot.toml", tmp_path / "b", ("atmega328p",))
    with _emulator("atmega328p", images["atmega328p"]["elf"], tmp_path) as emu, \
            Board(emu.url, timeout_s=5.0, log_path=tmp_path / "serial.log") as board:
        host_state = _lockstep_as_host(board, layout, lib, _measurements(300, EXAMPLES / "patrol_robot.toml"))
        assert board.read_params(layout["export_bytes"]) == lib.export(host_state) != lib.export(lib.new_state())


IMAGE_HEADER = 12        # "IT3L", version, numeric mode, design hash u32, data length u16 (templates/image.c.j2)


def _out_of_range(image: bytes) -> bytes:
    """The image with its first parameter's high word far outside its box, and a correct checksum."""
    body = bytearray(image[:-2])
    body[IMAGE_HEADER:IMAGE_HEADER + 4] = (0x7FFF0000).to_bytes(4, "little")
    return bytes(body) + P.crc16(bytes(body)).to_bytes(2, "little")


@pytest.mark.slow
def test_an_image_the_board_refuses_is_never_used(fj_images, tmp_path):
    """Issue 11 item 2, the reported scenario: an out-of-range image written but not committed, then
    START, was acknowledged and the first step output u = -2471 N·m.  Now START is refused until a
    good commit or RESET, and the refused commit keeps the previous parameters (PARAM_READ)."""
    images, layout, lib = fj_images
    y, refs = _measurements(1)[0]
    with _emulator("host", images["host"]["elf"], tmp_path) as emu, \
            Board(emu.url, timeout_s=5.0, log_path=tmp_path / "serial.log") as board:
        board.connect()
        board.reset()
        before = board.read_params(layout["export_bytes"])
        bad = _out_of_range(before)
        assert bad != before
        for offset in range(0, len(bad), 48):                   # the host dies before PARAM_COMMIT
            board.command(P.PARAM_WRITE, P.pack_param_write(offset, bad[offset:offset + 48]))
        with pytest.raises(BoardError, match="refused START: params pending"):
            board.start(P.Mode.LOCKSTEP, 0)
        assert board.read_params(layout["export_bytes"]) == before
        with pytest.raises(BoardError, match="refused PARAM_COMMIT: out of range"):
            board.command(P.PARAM_COMMIT)
        assert board.read_params(layout["export_bytes"]) == before
        with pytest.raises(BoardError, match="refused START: params pending"):
            board.start(P.Mode.LOCKSTEP, 0)
        board.reset()                                            # discards the update
        board.start(P.Mode.LOCKSTEP, 0)
        ctrl = BoardController(board, layout)
        u_board, _, _ = ctrl.step(ctrl.initial_state(), y, refs)
        assert np.array_equal(u_board, lib.step(lib.new_state(), *lib.quantize(y, refs)))
        board.stop()


@pytest.mark.slow
@pytest.mark.emulator
def test_garbage_is_dropped_and_the_next_frame_answered(fj_images, tmp_path):
    images, layout, lib = fj_images
    rng = random.Random(7)
    y, refs = _measurements(1)[0]
    meas = P.pack_meas(input_values(layout, y, refs), P.Numeric.FIXED)
    with _emulator("stm32f1", images["stm32f1"]["elf"], tmp_path) as emu, \
            Board(emu.url, timeout_s=5.0) as board:
        board.connect()
        board.start(P.Mode.LOCKSTEP, 0)
        junk = [bytes(rng.randrange(1, 256) for _ in range(300)) + b"\x00",                  # oversized run
                P.encode(P.Frame(P.MEAS, 9, meas))[:10] + b"\x00",                              # truncated
                bytes(rng.randrange(256) for _ in range(500)) + b"\x00"]                       # random bytes
        bad_crc = bytearray(P.cobs_decode(P.encode(P.Frame(P.MEAS, 11, meas))[:-1]))
        bad_crc[-1] ^= 0xFF
        junk.append(P.cobs_encode(bytes(bad_crc)) + b"\x00")
        for data in junk:
            board.port.write(data)
        time.sleep(0.3)
        u, diag = board.step(meas, 1, P.Numeric.FIXED)
        assert diag.rx_errors >= 3                   # counted and dropped
        assert board.stats.timeouts == 0             # and the next valid frame answered at once
        assert np.isfinite(u[0])


@pytest.mark.slow
def test_realtime_board_falls_back_to_safe_output_when_host_stops(fj_images, tmp_path):
    images, layout, lib = fj_images
    y, refs = _measurements(1)[0]
    meas = P.pack_meas(input_values(layout, y, refs), P.Numeric.FIXED)
    with _emulator("host", images["host"]["elf"], tmp_path) as emu, Board(emu.url, timeout_s=2.0) as board:
        board.connect()
        board.start(P.Mode.REALTIME, 20)
        for _ in range(5):
            board.send(P.MEAS, meas)
            time.sleep(0.002)
        time.sleep(0.2)                              # the host stops: 200 periods, watchdog at 20
        board.drain()
        frame = board.receive((P.CTRL,), None, 1.0)
        assert frame is not None
        u, diag = P.unpack_ctrl(frame.payload, 1, P.Numeric.FIXED)
        assert diag.faults & P.Fault.WATCHDOG_SAFE_OUTPUT
        assert u == [0]
        board.stop()


@pytest.mark.slow
def test_build_refuses_a_design_that_does_not_fit(tmp_path):
    proc = run_cli("build", str(EXAMPLES / "two_link_manipulator.toml"), "--target", "atmega328p",
                   "--out", str(tmp_path), "--quiet")
    assert proc.returncode == 2
    assert "atmega328p" in proc.stderr and "bytes of static RAM" in proc.stderr and "2048" in proc.stderr


@pytest.mark.slow
def test_flash_dry_run(fj_images, tmp_path):
    images, _, _ = fj_images
    build_dir = Path(images["stm32f1"]["elf"]).parents[1]
    proc = run_cli("flash", str(build_dir), "--dry-run")
    assert proc.returncode == 0 and proc.stdout.startswith("st-flash --reset write") and "fw.bin" in proc.stdout
    proc = run_cli("flash", str(build_dir), "--programmer", "openocd", "--dry-run")
    assert proc.returncode == 0 and "openocd" in proc.stdout and "program" in proc.stdout
    proc = run_cli("flash", str(tmp_path), "--dry-run")
    assert proc.returncode == 2 and "build.json" in proc.stderr


@pytest.mark.slow
def test_build_falls_back_to_small_code_when_the_fast_image_overflows_flash(tmp_path, monkeypatch):
    """An AVR design that fits only without the inlined products is built with <P>_SMALL_CODE.

    With the flash set one byte short of Example 2's fast image (about 24 KB; its small one takes a few
    KB less) the build must come back small and fitting.
    """
    import dataclasses

    from codegen import firmware, pipeline
    from codegen.config import load_config
    fast = pipeline.build(load_config(FJ), tmp_path / "fast", "atmega328p")
    assert not fast["small_code"]
    limit = fast["flash_bytes"] - 1
    monkeypatch.setitem(firmware.TARGETS, "atmega328p",
                        dataclasses.replace(firmware.TARGETS["atmega328p"], flash_bytes=limit))
    image = pipeline.build(load_config(FJ), tmp_path, "atmega328p")
    assert image["small_code"] and image["flash_bytes"] <= limit
    assert "CTL_SMALL_CODE" in (tmp_path / "build" / "flags.txt").read_text()


@pytest.mark.slow
def test_realtime_refused_when_the_link_cannot_carry_it(tmp_path):
    """Issue 11 item 7: 1 kHz of MEAS and CTRL frames overran QEMU's emulated USART (the watchdog
    then judged queued frames fresh); the harness now refuses the rate, naming the baud it needs."""
    proc = run_cli("hil", str(FJ), "--target", "qemu-stm32f1", "--realtime", "--duration", "5",
                   "--out", str(tmp_path), "--quiet")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs a link of at least 320000 baud" in lines[0] and "20000 baud" in lines[0]
    assert not (tmp_path / "serial.log").exists()                 # refused before any emulator ran


def _fake_hil(monkeypatch, **summary):
    """cmd_hil on a canned run: a clean realtime summary with ``summary`` on top."""
    import types
    from codegen import pipeline
    s = {"target": "host", "mode": "realtime", "frames": 100, "crc_errors": 0, "framing_errors": 0,
         "timeouts": 0, "max_latency_ms": 0.1, "closed_loop_rms_rel_diff": 0.01, "deadline_misses": 0,
         "watchdog_safe_outputs": 0, "stale_meas": 0, "stale_frames": 0, "board_rx_errors": 0,
         "metrics": {"warnings": [], "lost": [None]}, **summary}
    monkeypatch.setattr(pipeline, "load", lambda *a: types.SimpleNamespace(source="x.toml"))
    monkeypatch.setattr(pipeline, "hil", lambda *a: types.SimpleNamespace(
        summary=s, result=types.SimpleNamespace(diverged=None)))


@pytest.mark.parametrize("allow", [False, True])
def test_hil_misses_fail_the_run_unless_allowed(monkeypatch, capsys, tmp_path, allow):
    """Issue 11 item 8: deadline misses, watchdog safe outputs and dropped frames are a failure."""
    from codegen import cli
    _fake_hil(monkeypatch, deadline_misses=887, watchdog_safe_outputs=3, stale_meas=2, stale_frames=1)
    argv = ["hil", "x.toml", "--target", "host", "--realtime", "--out", str(tmp_path)]
    assert cli.main(argv + (["--allow-misses"] if allow else [])) == (0 if allow else 1)
    err = capsys.readouterr().err.strip().splitlines()
    what = ("had 887 deadline misses, 3 watchdog safe outputs, 2 stale measurement frames dropped by the "
            "board, 1 late control frame dropped by the host")
    assert err == ([f"it3gen: warning: the board's run {what}"] if allow else
                   [f"it3gen: error: the board's run {what} (--allow-misses to accept); "
                    f"trace and hil.json kept in {tmp_path}/"])


def test_a_lost_loop_fails_even_with_allow_misses(monkeypatch, capsys, tmp_path):
    from codegen import cli
    _fake_hil(monkeypatch, deadline_misses=5, metrics={"warnings": [], "lost": [{"message": "channel a is lost"}]})
    assert cli.main(["hil", "x.toml", "--target", "host", "--allow-misses", "--out", str(tmp_path)]) == 1
    assert "the board's run is lost: channel a is lost" in capsys.readouterr().err


def test_a_clean_run_passes(monkeypatch, tmp_path):
    from codegen import cli
    _fake_hil(monkeypatch)
    assert cli.main(["hil", "x.toml", "--target", "host", "--realtime", "--out", str(tmp_path)]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("example, staged", [("two_link_manipulator", False), ("patrol_robot", True)])
def test_a_board_without_ram_for_the_staging_buffer_takes_no_image(tmp_path, example, staged):
    """Issue 11 item 2 on the STM32F1 (8 KiB): the two-link arm's 5,954-byte image leaves no RAM for a staged
    copy, so its protocol image is built without PARAM_WRITE (and says so) rather than not at all; the patrol
    robot's keeps it."""
    from conftest import EXAMPLES, run_cli
    proc = run_cli("build", str(EXAMPLES / f"{example}.toml"), "--target", "stm32f1", "--out", str(tmp_path / "b"),
                   "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "b" / "build.json").read_text())["param_write"] is staged
    assert ("no PARAM_WRITE" in proc.stdout) is not staged
