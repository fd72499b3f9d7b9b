"""Start and stop the emulators that run it3gen firmware images without a board.

Context managers (each ALWAYS stops what it started: on normal exit, on an
exception and on Ctrl-C, by killing the emulator's whole process group)::

    with qemu_stm32f1("build/stm32f1/fw.elf") as board:      # QEMU -M stm32vldiscovery
        ser = serial.serial_for_url(board.url, timeout=1)     # socket://127.0.0.1:PORT
    with qemu_atmega328p("build/atmega328p/fw.elf") as board: # QEMU -M uno
        ...
    with host_pty("build/host/fw.elf") as board:              # the POSIX build; board.url = /dev/pts/N
        ...

``board.log`` is the file that captures the emulator's stdout and stderr,
``board.process`` the :class:`subprocess.Popen`.  For BENCH images, which
print text and stop::

    text = run_simavr("build/atmega328p-bench/fw.elf", timeout_s=30)       # cycle-accurate
    text = run_qemu_serial_stdout(elf, "stm32f1", timeout_s=30, until="DONE")

Missing emulators raise :class:`EmulatorNotFound` (one line naming the
executable and the Debian package); nothing waits without a timeout
(:class:`EmulatorTimeout`, with the log's tail).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import itertools
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

__all__ = [
    "EmulatorError", "EmulatorNotFound", "EmulatorTimeout", "Emulator",
    "qemu_stm32f1", "qemu_atmega328p", "host_pty", "run_simavr", "run_qemu_serial_stdout",
    "QEMU_ARM", "QEMU_AVR", "SIMAVR", "qemu_stm32f1_command", "qemu_atmega328p_command",
]

QEMU_ARM = "qemu-system-arm"
QEMU_AVR = "qemu-system-avr"
SIMAVR = "simavr"
_PACKAGES = {QEMU_ARM: "qemu-system-arm", QEMU_AVR: "qemu-system-misc", SIMAVR: "simavr"}

START_TIMEOUT_S = 10.0          # emulator up and listening / PTY printed
STOP_TIMEOUT_S = 3.0            # SIGTERM -> SIGKILL

# Deterministic instruction counting: 1 instruction = 2^0 ns of virtual time,
# no pacing to the host clock, no sleeping in WFI.
ICOUNT = "shift=0,align=off,sleep=off"



# What each emulated link carries host to board while the board runs in realtime, in baud (10 bits a
# byte), measured (docs/firmware.md, "Emulators"): QEMU hands the guest's USART a byte only once the
# previous one was read, far below the 1 Mbaud the firmware is built for; the board to host direction
# is faster. The host build's pseudo-terminal is a memory copy.
LINK_BAUD = {"qemu-stm32f1": 20_000, "qemu-atmega328p": 16_000, "host": 10_000_000}

class EmulatorError(RuntimeError):
    """An emulator could not be started or misbehaved."""


class EmulatorNotFound(EmulatorError, FileNotFoundError):
    """The emulator executable is not installed."""


class EmulatorTimeout(EmulatorError, TimeoutError):
    """An emulator did not do what was expected in time."""


@dataclass
class Emulator:
    """A running emulator (or host firmware process)."""
    url: str                   # pyserial URL: socket://127.0.0.1:PORT, or a PTY path
    log: Path                  # captured stdout + stderr
    process: subprocess.Popen
    command: list[str]

    def log_tail(self, n: int = 2000) -> str:
        return _tail(self.log, n)


# ---- process hygiene ----------------------------------------------------------

_live: set[subprocess.Popen] = set()
PR_SET_PDEATHSIG = 1                                  # prctl(2)


def _kill_group(proc: subprocess.Popen) -> None:
    """Stop proc and everything in its process group; never raises, never hangs."""
    try:
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except (ProcessLookupError, PermissionError):
                proc.terminate()
            try:
                proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(proc.pid, signal.SIGKILL)      # stragglers in the group, if any
        except (ProcessLookupError, PermissionError):
            pass
        if proc.poll() is None:
            proc.kill()
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pass
    except Exception:                                 # noqa: BLE001 - cleanup must not fail
        pass
    finally:
        _live.discard(proc)


@atexit.register
def _kill_all() -> None:
    for proc in list(_live):
        _kill_group(proc)


def _require(exe: str) -> str:
    path = shutil.which(exe)
    if path is None:
        pkg = _PACKAGES.get(exe, exe)
        raise EmulatorNotFound(f"{exe} not found on PATH (Debian package {pkg}: apt-get install {pkg})")
    return path


def _check_image(elf: str | os.PathLike) -> Path:
    path = Path(elf)
    if not path.is_file():
        raise EmulatorError(f"firmware image {path} does not exist (build it with make -C firmware)")
    return path.resolve()


def _tail(path: Path, n: int = 2000) -> str:
    try:
        data = Path(path).read_bytes()
    except OSError:
        return ""
    return data[-n:].decode("utf-8", errors="replace")


def _new_log(prefix: str, log_dir: str | os.PathLike | None) -> Path:
    d = Path(log_dir) if log_dir is not None else Path(tempfile.gettempdir())
    d.mkdir(parents=True, exist_ok=True)
    for n in itertools.count(1):
        path = d / f"{prefix}{n}.log"
        try:                                 # a new name, with the mode a plain open gives under the umask
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return path


def _die_with_parent() -> None:
    """In the child before exec: the kernel sends SIGKILL when the parent dies, even by SIGKILL (Linux)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):           # not Linux: the parent's atexit and signal handlers remain
        pass


def _spawn(cmd: Sequence[str], log: Path, stdout=None) -> subprocess.Popen:
    with open(log, "ab") as logf:
        proc = subprocess.Popen(list(cmd), stdin=subprocess.DEVNULL,
                                stdout=stdout if stdout is not None else logf, stderr=logf,
                                start_new_session=True,       # own process group: killpg
                                preexec_fn=_die_with_parent)
    _live.add(proc)
    return proc


# ---- QEMU with a TCP serial port ------------------------------------------------

def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool | None:
    """True/False from /proc/net/tcp (LISTEN on 127.0.0.1:port); None if that is unavailable."""
    try:
        lines = Path("/proc/net/tcp").read_text().splitlines()[1:]
    except OSError:
        return None
    want = f"0100007F:{port:04X}"
    return any(parts[1] == want and parts[3] == "0A" for parts in (ln.split() for ln in lines) if len(parts) > 3)


def _wait_listening(proc: subprocess.Popen, port: int, log: Path, timeout_s: float) -> None:
    """Wait until the emulator listens on port, without connecting (QEMU's wait=on would
    take a probe connection as the client and start the guest)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise EmulatorError(f"{Path(proc.args[0]).name} exited with status {proc.returncode} "
                                f"before listening on port {port}: {_tail(log, 600).strip()}")
        state = _listening(port)
        if state:
            return
        if state is None:                       # no /proc: a plain connect probe (wait=on not used then)
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
                return
        time.sleep(0.02)
    raise EmulatorTimeout(f"{Path(proc.args[0]).name} did not listen on 127.0.0.1:{port} "
                          f"within {timeout_s:.0f} s: {_tail(log, 600).strip()}")


def qemu_stm32f1_command(elf: str | os.PathLike, serial: str, icount: bool = True) -> list[str]:
    cmd = [QEMU_ARM, "-M", "stm32vldiscovery", "-nographic", "-monitor", "none",
           "-kernel", str(elf), "-serial", serial]
    if icount:
        cmd += ["-icount", ICOUNT]
    return cmd


def qemu_atmega328p_command(elf: str | os.PathLike, serial: str) -> list[str]:
    return [QEMU_AVR, "-M", "uno", "-nographic", "-monitor", "none", "-bios", str(elf), "-serial", serial]


def _qemu_for(target: str, icount: bool):
    """(executable, command builder(image, serial)) of the QEMU machine for a target."""
    if target == "stm32f1":
        return QEMU_ARM, (lambda image, serial: qemu_stm32f1_command(image, serial, icount))
    if target == "atmega328p":
        return QEMU_AVR, qemu_atmega328p_command
    raise ValueError(f"target must be 'stm32f1' or 'atmega328p', not {target!r}")


@contextlib.contextmanager
def _qemu_tcp(exe: str, build_cmd, elf, log_dir, start_timeout_s: float) -> Iterator[Emulator]:
    _require(exe)
    image = _check_image(elf)
    log = _new_log(f"{exe}-", log_dir)
    proc = None
    try:
        for attempt in range(3):               # the free port may be taken in between: retry
            port = _free_port()
            cmd = build_cmd(image, f"tcp:127.0.0.1:{port},server=on,wait=on,nodelay=on")
            proc = _spawn(cmd, log)
            try:
                _wait_listening(proc, port, log, start_timeout_s)
                break
            except EmulatorError as exc:
                _kill_group(proc)
                if attempt == 2 or isinstance(exc, EmulatorTimeout) or "ddress already in use" not in str(exc):
                    raise
        yield Emulator(url=f"socket://127.0.0.1:{port}", log=log, process=proc, command=cmd)
    finally:
        if proc is not None:
            _kill_group(proc)


def qemu_stm32f1(elf: str | os.PathLike, icount: bool = True, log_dir: str | os.PathLike | None = None,
                 start_timeout_s: float = START_TIMEOUT_S):
    """QEMU stm32vldiscovery (STM32F100, Cortex-M3) running elf, USART1 on a TCP port.

    icount=True: deterministic, instruction-counted virtual time (see ICOUNT);
    the firmware then reports step costs in instructions.
    """
    return _qemu_tcp(*_qemu_for("stm32f1", icount), elf, log_dir, start_timeout_s)


def qemu_atmega328p(elf: str | os.PathLike, log_dir: str | os.PathLike | None = None,
                    start_timeout_s: float = START_TIMEOUT_S):
    """QEMU uno (ATmega328P) running elf, USART0 on a TCP port (timers not cycle-accurate)."""
    return _qemu_tcp(*_qemu_for("atmega328p", False), elf, log_dir, start_timeout_s)


# ---- host build on a PTY ---------------------------------------------------------

@contextlib.contextmanager
def host_pty(exe: str | os.PathLike, log_dir: str | os.PathLike | None = None,
             start_timeout_s: float = START_TIMEOUT_S) -> Iterator[Emulator]:
    """The host firmware build; it prints ``PTY <path>`` and serves the protocol there."""
    image = _check_image(exe)
    log = _new_log("it3-host-", log_dir)
    out = log.with_suffix(".stdout")
    cmd = [str(image)]
    proc = None
    try:
        with open(out, "wb") as outf:
            proc = _spawn(cmd, log, stdout=outf)
        deadline = time.monotonic() + start_timeout_s
        path = None
        while time.monotonic() < deadline:
            for line in out.read_text(errors="replace").splitlines():
                if line.startswith("PTY "):
                    path = line[4:].strip()
            if path:
                break
            if proc.poll() is not None:
                raise EmulatorError(f"{image} exited with status {proc.returncode} before printing its PTY: "
                                    f"{_tail(log, 600).strip()}")
            time.sleep(0.01)
        if not path:
            raise EmulatorTimeout(f"{image} printed no 'PTY <path>' line within {start_timeout_s:.0f} s")
        yield Emulator(url=path, log=log, process=proc, command=cmd)
    finally:
        if proc is not None:
            _kill_group(proc)
        with contextlib.suppress(OSError):
            if out.exists():
                with open(log, "ab") as logf:
                    logf.write(out.read_bytes())
                out.unlink()


# ---- BENCH images: text out, then stop ----------------------------------------------

def run_simavr(elf: str | os.PathLike, timeout_s: float = 60.0, mcu: str = "atmega328p",
               freq: int = 16_000_000, log_dir: str | os.PathLike | None = None) -> str:
    """Run elf in simavr (cycle-accurate) until it stops (``cli; sleep``); return its output.

    simavr prints the UART output (on stderr, merged here) as lines with its own
    decoration (colour codes, a "." for the newline), kept as they are. Raises
    EmulatorError if the firmware crashes (simavr then waits for a debugger: it is
    killed at once) and EmulatorTimeout if it does not stop in time.
    """
    _require(SIMAVR)
    image = _check_image(elf)
    log = _new_log("simavr-", log_dir)
    cmd = [SIMAVR, "-m", mcu, "-f", str(freq), str(image)]
    if shutil.which("stdbuf"):                 # line-buffered, so a crash message shows at once
        cmd = ["stdbuf", "-oL", "-eL", *cmd]
    proc = _spawn(cmd, log)                    # stdout and stderr both to the log
    try:
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None:
            text = log.read_text(errors="replace")
            if "avr_gdb_init" in text or "CRASH" in text:
                raise EmulatorError(f"simavr: the firmware crashed (bad opcode/address or stack overflow): "
                                    f"{text[-600:].strip()}")
            if time.monotonic() > deadline:
                raise EmulatorTimeout(f"simavr did not stop within {timeout_s:.0f} s: {text[-600:].strip()}")
            time.sleep(0.02)
        text = log.read_text(errors="replace")
        with contextlib.suppress(OSError):
            log.unlink()                       # kept only when something went wrong
        return text
    finally:
        _kill_group(proc)


def run_qemu_serial_stdout(elf: str | os.PathLike, target: str, timeout_s: float = 60.0,
                           until: str = "DONE", icount: bool = True,
                           log_dir: str | os.PathLike | None = None) -> str:
    """Run elf in QEMU with the UART going to a file; return the text once ``until`` appears
    (QEMU is then killed: a halted guest does not exit by itself).

    target: "stm32f1" (with -icount when icount) or "atmega328p".
    """
    exe, build = _qemu_for(target, icount)
    _require(exe)
    image = _check_image(elf)
    log = _new_log(f"{exe}-", log_dir)
    uart = log.with_suffix(".uart")
    cmd = build(image, f"file:{uart}")
    proc = _spawn(cmd, log)
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            text = uart.read_text(errors="replace") if uart.exists() else ""
            if until in text:
                return text
            if proc.poll() is not None:
                raise EmulatorError(f"{exe} exited with status {proc.returncode} before printing {until!r}: "
                                    f"{_tail(log, 600).strip()} | UART: {text[-300:]!r}")
            if time.monotonic() > deadline:
                raise EmulatorTimeout(f"{exe}: no {until!r} on the UART within {timeout_s:.0f} s "
                                      f"(UART so far: {text[-300:]!r})")
            time.sleep(0.02)
    finally:
        _kill_group(proc)
        with contextlib.suppress(OSError):
            uart.unlink()
