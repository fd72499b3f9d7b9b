"""The virtual patrol robot (``it3gen robot-sim``): the robot firmware's ELF, unchanged, on a
simulated robot.

The simulator is a C program on libsimavr, ``hil/vrobot/`` (its files say what each part models):
simavr's ATmega328P at 16 MHz runs the firmware cycle-exact, and between its runs (substeps of
:data:`SUBSTEP` simulated seconds) the program moves the robot: two steppers with a torque model
that loses steps, the body's longitudinal dynamics (the config's plant, generated to C here by
casadi, the rotors' inertia added through the wheels), the Sharp rangefinders on the ADC, the
MPU6050 on TWI, the UART to the host, the NRF24L01 radio on the SPI, and the faults of
:data:`FAULT_KINDS`.  With a bridge ELF a second ATmega328P runs the radio bridge in lockstep, its
NRF24L01 joined to the robot's through a lossy air (``radio_loss``, ``radio_delay_us``,
``radio_seed``), its UART on a pseudo-terminal whose path :func:`run` hands to ``on_pty`` as soon
as it exists (so ``it3gen monitor --port PATH`` can follow the run).

This module generates the plant's C (:func:`plant_source`), builds the program (:func:`build`,
cached by the hash of its sources like the compiled simulation engine, :mod:`codegen.engine`),
writes the numbers it needs (:func:`robot_params`, from ``config.robot`` and the plant) and the
scenario's disturbance d(k), runs it (:func:`run`) and reads its trace back (:class:`VirtualRun`).

The program's command line (:func:`command` builds it)::

    vrobot ELF --params FILE --duration S [--disturbance FILE] [--trace FILE] [--status-addr ADDR]
           [--hang-addr ADDR] [--fault KIND@S]... [--uart-out FILE] [--uart-port PORT]
           [--uart-wait S] [--quiet] [--bridge ELF [--bridge-pty FILE] [--bridge-uart-out FILE]]
           [--radio-loss P] [--radio-delay-us D] [--radio-seed S]

Units of ``[robot.virtual]`` as this module reads them: holding_torque N m, rotor_inertia kg m^2,
pull_out_speed rad/s of the rotor, motor_damping N m s/rad, slope degrees, range_noise V,
imu_accel_noise and imu_accel_bias m/s^2, imu_gyro_noise rad/s.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import casadi as ca
import numpy as np

import hil

from .compiler import CFLAGS, CompileError
from .engine import PLANT_CFLAGS, cache_dir as engine_cache_dir
from .errors import ConfigError, RunFailed
from .plants import PLANT_MODELS, Plant
from .progress import Progress

#: What ``--fault KIND@SECONDS`` can inject (hil/vrobot/vrobot_faults.h says what each does).
FAULT_KINDS = ("imu", "range", "steps", "obstacle", "watchdog", "radio")

#: The trace's columns, in order (hil/vrobot/vrobot_main.c writes them).
TRACE_COLUMNS = ("t", "period", "position_true", "velocity_true", "position_commanded", "lost_microsteps",
                 "r_um", "y_um", "u_mN", "rate", "faults", "state", "misses", "work_cycles_max", "motor_enabled",
                 "telemetry_sent")

SUBSTEP = 25e-6                 # s of simulated time between the physics steps (400 AVR cycles)
SOURCES = Path(hil.__file__).resolve().parent / "vrobot"
SIMAVR_INCLUDE = Path("/usr/include/simavr")        # libsimavr-dev's headers
VROBOT_CFLAGS = [*CFLAGS, "-O2", "-isystem", str(SIMAVR_INCLUDE)]
VROBOT_LIBS = ["-lsimavr", "-lm"]                   # libsimavr.so brings libelf
AVR_DATA_OFFSET = 0x800000      # avr-nm's addresses of the data space
STATUS_SYMBOL = "robot_status"
HANG_SYMBOL = "__stop_program"
STACK_SYMBOL = "_end"             # avr-libc: the end of .bss and .noinit, the lowest address the stack may reach
PLANT_FUNCTIONS = ("vrobot_plant_rhs", "vrobot_plant_input_gain")
PTY_MESSAGE = "vrobot: bridge uart on "             # stderr, once the bridge's pty is open
BRIDGE_PTY_FILE, BRIDGE_UART_FILE = "bridge_pty.txt", "bridge_uart.bin"     # in out_dir


@dataclass(frozen=True)
class Fault:
    kind: str                   # one of FAULT_KINDS
    time: float                 # s of simulated time; 0: from boot


def parse_fault(text: str) -> Fault:
    """``kind@seconds`` (``--fault``); ConfigError naming ``--fault`` on one line if it is not one."""
    kind, at, seconds = str(text).partition("@")
    if not at or kind not in FAULT_KINDS:
        raise ConfigError("--fault", f"expected KIND@SECONDS with KIND one of {', '.join(FAULT_KINDS)}, "
                                     f"got {text!r}")
    try:
        time = float(seconds)
    except ValueError:
        time = math.nan
    if not (math.isfinite(time) and time >= 0):
        raise ConfigError("--fault", f"{text!r}: the time after @ must be seconds >= 0")
    if kind == "watchdog" and time == 0:
        raise ConfigError("--fault", f"{text!r}: the firmware starts its watchdog after boot, so a hang at 0 s "
                                     f"is never reset; give a time after the start")
    return Fault(kind, time)


@dataclass
class VirtualRun:
    """A finished run: the trace's columns (:data:`TRACE_COLUMNS`, one row per firmware period),
    the files it wrote, and the program's summary (``simulated_s``, ``cycles``, ``lost_microsteps``,
    ``slip_microsteps`` per motor, ``watchdog_resets``, ``ended``: "duration", "crashed", "halted"
    or "interrupted", ``speed``: simulated seconds per wall second, ``radio``: the radio link's counters,
    ...).  With a bridge: what its UART sent (``bridge_uart_path``) and its pty's path."""
    trace: dict[str, np.ndarray]
    trace_path: Path
    uart_path: Path
    summary: dict
    bridge_uart_path: Path | None = None
    pty_path: str | None = None


# ---------------------------------------------------------------- the plant's C

def plant_of(config) -> Plant:
    """The config's plant at the config's ts, as the rest of it3gen simulates it; ConfigError unless it is a
    body with [position, velocity] driven by one force."""
    pc = config.plant
    if pc is None:
        raise ConfigError("plant", "the virtual robot moves the config's plant and the config has none")
    model = pc.dynamics
    if len(model.states) != 2 or len(model.inputs) != 1:
        raise ConfigError("plant.model", f"the virtual robot needs a body with states [position, velocity] and one "
                                         f"force input, the plant has states {model.states} and inputs {model.inputs}")
    return Plant(pc.model, model, list(pc.channels), pc.params, pc.initial_state, config.ts, pc.substeps,
                 pc.disturbance, pc.noise)


def plant_functions(plant: Plant) -> dict[str, ca.Function]:
    """The casadi Functions the program calls: x' = f(x, u, t) and df/du at (x, u, t)."""
    m = plant.model
    x, u, t = m.x_vector, m.u_vector, m.t
    rhs = m.f()
    return {"vrobot_plant_rhs": ca.Function("vrobot_plant_rhs", [x, u, t], [ca.densify(rhs)]),
            "vrobot_plant_input_gain": ca.Function("vrobot_plant_input_gain", [x, u, t],
                                                   [ca.densify(ca.jacobian(rhs, u))])}


def plant_source(plant: Plant) -> str:
    """vrobot_plant.c: the plant's functions in casadi's C (declared in hil/vrobot/vrobot_plant.h)."""
    gen = ca.CodeGenerator("vrobot_plant.c", {"with_header": False})
    for fn in plant_functions(plant).values():
        gen.add(fn)
    try:
        return gen.dump()
    except RuntimeError as err:
        raise ConfigError("plant", f"casadi cannot generate C for the plant "
                                   f"({str(err).strip().splitlines()[-1]})") from None


# ---------------------------------------------------------------- the program

def cache_dir() -> Path:
    """Where built virtual robots are kept: beside the compiled engines ($XDG_CACHE_HOME/it3gen/vrobot)."""
    return engine_cache_dir().parent / "vrobot"


def build(plant_c: str) -> Path:
    """The vrobot executable for this plant: from the cache, else compiled into it."""
    if not (SIMAVR_INCLUDE / "sim_avr.h").exists():
        raise RunFailed(f"libsimavr-dev is not installed ({SIMAVR_INCLUDE}/sim_avr.h is missing): the virtual robot "
                        f"is built on libsimavr")
    if shutil.which("gcc") is None:
        raise RunFailed("gcc is not installed: the virtual robot is compiled with the host gcc")
    sources = sorted(SOURCES.glob("*.[ch]"))
    digest = hashlib.sha256()
    for path in sources:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    digest.update(plant_c.encode() + b"\0" + repr((PLANT_CFLAGS, VROBOT_CFLAGS, VROBOT_LIBS)).encode())
    target = cache_dir() / digest.hexdigest()[:24] / "vrobot"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="it3gen-vrobot-", dir=target.parent) as tmp:
        work = Path(tmp)
        (work / "vrobot_plant.c").write_text(plant_c, encoding="utf-8")
        _gcc(["gcc", *PLANT_CFLAGS, str(work / "vrobot_plant.c"), "-o", str(work / "vrobot_plant.o")],
             "casadi's C of the plant")
        _gcc(["gcc", *VROBOT_CFLAGS, f"-I{SOURCES}", *[str(p) for p in sources if p.suffix == ".c"],
              str(work / "vrobot_plant.o"), *VROBOT_LIBS, "-o", str(work / "vrobot")], "the virtual robot")
        os.replace(work / "vrobot", target)        # atomic: a concurrent build leaves one whole program
    return target


def _gcc(args: list[str], what: str) -> None:
    proc = subprocess.run(args, capture_output=True, text=True)
    if proc.returncode != 0:
        lines = [f"  {line}" for line in (proc.stderr + proc.stdout).strip().splitlines()[:40]]
        raise CompileError(f"gcc refused {what}:\n" + "\n".join(lines or ["  (no message)"]))


# ---------------------------------------------------------------- its inputs

def robot_params(config, plant: Plant) -> dict[str, list[float]]:
    """Every number the program reads (hil/vrobot/vrobot_params.h), SI units, angles in radians."""
    robot = getattr(config, "robot", None)
    if robot is None:
        raise ConfigError("robot", "the virtual robot needs the config's [robot] section")
    virtual = robot.virtual
    if robot.steps_per_rev % 4:
        raise ConfigError("robot.steps_per_rev", f"a stepper has 4 full steps an electrical cycle: a multiple of 4, "
                                                 f"got {robot.steps_per_rev}")
    points = sorted((float(m), float(v)) for v, m in robot.rangefinder.calibration)
    metres, volts = [m for m, _ in points], [v for _, v in points]
    if len(points) < 2 or any(b[0] <= a[0] or b[1] >= a[1] for a, b in zip(points, points[1:])):
        raise ConfigError("robot.rangefinder.calibration", "the virtual rangefinder needs at least 2 points whose "
                                                           "volts fall as the metres grow")
    return {
        "substep": [SUBSTEP],
        "disturbance_ts": [plant.ts],
        "wheel_radius": [robot.wheel_diameter / 2],
        "steps_per_rev": [robot.steps_per_rev],
        "microsteps": [robot.microsteps],
        "mass": [_plant_mass(config, robot.mass)],
        "holding_torque": [virtual.holding_torque],
        "rotor_inertia": [virtual.rotor_inertia],
        "pull_out_speed": [virtual.pull_out_speed],
        "motor_damping": [virtual.motor_damping],
        "slope": [math.radians(virtual.slope)],
        "wall_distance": [robot.rangefinder.wall_distance],
        "calibration_volts": volts,
        "calibration_metres": metres,
        "range_noise": [virtual.range_noise],
        "imu_accel_noise": [virtual.imu_accel_noise],
        "imu_accel_bias": [virtual.imu_accel_bias],
        "imu_gyro_noise": [virtual.imu_gyro_noise],
        "seed": [virtual.seed],
        "initial_position": [float(plant.x0[0])],
        "initial_velocity": [float(plant.x0[1])],
    }


def _plant_mass(config, robot_mass: float) -> float:
    """The body's mass for the slope's gravity: the plant's parameter m (a built-in's default when not given)
    when the plant has one, else robot.mass."""
    pc = config.plant
    params = (PLANT_MODELS[pc.model].defaults() if pc.model in PLANT_MODELS else {}) | pc.params
    return float(params.get("m", robot_mass))


def _write_params(params: dict[str, list[float]], path: Path) -> None:
    """The params file: a name and its values a line, each value exact (an int as written, a float's repr)."""
    def text(v) -> str:
        return str(v) if isinstance(v, int) else repr(float(v))
    lines = ["# the virtual robot's numbers (codegen/virtual_robot.py)"]
    lines += [f"{name} {' '.join(text(v) for v in values)}" for name, values in params.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def firmware_symbols(elf: Path) -> dict[str, int]:
    """The ELF's symbols (avr-nm): name -> address, data symbols as data-space addresses."""
    if shutil.which("avr-nm") is None:
        raise RunFailed("avr-nm is not installed (Debian package binutils-avr): the virtual robot reads the "
                        "firmware's symbols with it")
    proc = subprocess.run(["avr-nm", "--defined-only", str(elf)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RunFailed(f"avr-nm cannot read {elf}: {proc.stderr.strip() or 'no message'}")
    symbols = {}
    for line in proc.stdout.splitlines():
        match = re.fullmatch(r"([0-9a-fA-F]+) (\w) (\S+)", line.strip())
        if match:
            address, name = int(match[1], 16), match[3]
            # the data space is at 0x800000 in avr-nm's addresses (the EEPROM at 0x810000), whatever the kind
            in_data = AVR_DATA_OFFSET <= address < AVR_DATA_OFFSET + 0x10000
            symbols[name] = address - AVR_DATA_OFFSET if in_data else address
    return symbols


def _radio_args(bridge_elf, radio_loss: float, radio_delay_us: float, radio_seed: int, out_dir: Path) -> list[str]:
    """--bridge ... and --radio-...; ConfigError naming the option for a value out of range."""
    checks = (("--radio-loss", radio_loss, 0.0, 1.0), ("--radio-delay-us", radio_delay_us, 0.0, 1e6))
    for option, value, lo, hi in checks:
        if not (isinstance(value, (int, float)) and lo <= value <= hi):
            raise ConfigError(option, f"expected a number {lo:g} .. {hi:g}, got {value!r}")
    if isinstance(radio_seed, bool) or not isinstance(radio_seed, int) or not 0 <= radio_seed < 2 ** 53:
        raise ConfigError("--radio-seed", f"expected an integer >= 0, got {radio_seed!r}")
    args = ["--radio-loss", repr(float(radio_loss)), "--radio-delay-us", repr(float(radio_delay_us)),
            "--radio-seed", str(radio_seed)]
    if bridge_elf is not None:
        bridge_elf = Path(bridge_elf)
        if not bridge_elf.is_file():
            raise RunFailed(f"{bridge_elf}: no such bridge firmware image")
        args += ["--bridge", str(bridge_elf), "--bridge-pty", str(out_dir / BRIDGE_PTY_FILE),
                 "--bridge-uart-out", str(out_dir / BRIDGE_UART_FILE)]
    return args


def command(config, elf: str | os.PathLike, duration: float, faults: Iterable[Fault | str], out_dir: Path,
            uart_port: int | None = None, uart_wait: float = 0.0, progress: bool = True,
            bridge_elf: str | os.PathLike | None = None, radio_loss: float = 0.0, radio_delay_us: float = 0.0,
            radio_seed: int = 1) -> tuple[list[str], Path, Path]:
    """The program's command line for this run, with its inputs written into out_dir: (argv, trace, uart).
    With bridge_elf the bridge runs too: its UART's bytes go to out_dir/BRIDGE_UART_FILE, its pty's path to
    out_dir/BRIDGE_PTY_FILE (and to stderr, PTY_MESSAGE)."""
    elf = Path(elf)
    if not elf.is_file():
        raise RunFailed(f"{elf}: no such firmware image")
    radio = _radio_args(bridge_elf, radio_loss, radio_delay_us, radio_seed, Path(out_dir))
    faults = [f if isinstance(f, Fault) else parse_fault(f) for f in faults]
    plant = plant_of(config)
    params = robot_params(config, plant)
    exe = build(plant_source(plant))
    symbols = firmware_symbols(elf)
    if STATUS_SYMBOL not in symbols:
        raise RunFailed(f"{elf} has no {STATUS_SYMBOL}: not a patrol-robot image (robot_app.c defines it)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    params_path, disturbance_path = out_dir / "vrobot_params.txt", out_dir / "vrobot_disturbance.bin"
    trace_path, uart_path = out_dir / "trace.csv", out_dir / "uart.bin"
    _write_params(params, params_path)
    rows = int(math.ceil(duration / plant.ts)) + 1
    np.ascontiguousarray(plant.disturbance_rows(rows)[:, 0], dtype=np.float64).tofile(disturbance_path)
    argv = [str(exe), str(elf), "--params", str(params_path), "--duration", repr(float(duration)),
            "--disturbance", str(disturbance_path), "--trace", str(trace_path), "--uart-out", str(uart_path),
            "--status-addr", hex(symbols[STATUS_SYMBOL])]
    if STACK_SYMBOL in symbols:                   # the RAM above it is painted: the stack's high-water mark
        argv += ["--stack-from", hex(symbols[STACK_SYMBOL])]
    if any(f.kind == "watchdog" for f in faults):
        if HANG_SYMBOL not in symbols:
            raise RunFailed(f"{elf} has no {HANG_SYMBOL} (avr-libc's end of program): the watchdog fault parks the "
                            f"CPU there")
        argv += ["--hang-addr", hex(symbols[HANG_SYMBOL])]
    for f in faults:
        argv += ["--fault", f"{f.kind}@{f.time!r}"]
    if uart_port is not None:
        argv += ["--uart-port", str(uart_port), "--uart-wait", repr(float(uart_wait))]
    if not progress:
        argv.append("--quiet")
    return argv + radio, trace_path, uart_path


# ---------------------------------------------------------------- running it

def run(config, elf: str | os.PathLike, duration: float, faults: Iterable[Fault | str], out_dir: str | os.PathLike,
        progress: bool = True, bridge_elf: str | os.PathLike | None = None, radio_loss: float = 0.0,
        radio_delay_us: float = 0.0, radio_seed: int = 1, on_pty: Callable[[str], None] | None = None) -> VirtualRun:
    """Run the firmware ``elf`` on the virtual robot for ``duration`` simulated seconds with these faults;
    the trace, the UART's bytes and the program's inputs go to out_dir.  With ``bridge_elf`` the bridge runs
    beside it, and ``on_pty(path)`` is called (from this thread, while the run goes on) once the bridge's
    pseudo-terminal is open: a reader the caller starts there sees its bytes live; ``radio_loss`` (0 .. 1),
    ``radio_delay_us`` and ``radio_seed`` set the air between the two radios."""
    argv, trace_path, uart_path = command(config, elf, duration, faults, Path(out_dir), progress=progress,
                                          bridge_elf=bridge_elf, radio_loss=radio_loss, radio_delay_us=radio_delay_us,
                                          radio_seed=radio_seed)
    bar = Progress(max(1, int(round(duration * 1000))), "robot-sim", unit="ms simulated", enabled=progress)
    other: list[str] = []
    pty_path = None
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:
            fields = line.split()
            if len(fields) == 3 and fields[0] == "progress":
                bar.update(int(float(fields[1]) * 1000))
            elif line.startswith(PTY_MESSAGE) and pty_path is None:
                pty_path = line[len(PTY_MESSAGE):].strip()
                if on_pty is not None:
                    on_pty(pty_path)
            else:
                other.append(line.rstrip())
        stdout = proc.stdout.read()
        proc.wait()
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    finally:
        proc.stdout.close()
        proc.stderr.close()
    if proc.returncode != 0:
        message = other[-1] if other else f"exit status {proc.returncode}"
        raise RunFailed(f"the virtual robot failed: {message}")
    try:
        summary = json.loads(stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        raise RunFailed(f"the virtual robot printed no summary: {stdout[-300:]!r}") from None
    bar.update(bar.total)
    bar.close()
    summary["messages"] = other
    bridge_uart = Path(out_dir) / BRIDGE_UART_FILE if bridge_elf is not None else None
    return VirtualRun(read_trace(trace_path), trace_path, uart_path, summary, bridge_uart, pty_path)


def read_trace(path: Path) -> dict[str, np.ndarray]:
    """The trace's columns (TRACE_COLUMNS) as float arrays, empty when no period was seen."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.size == 0:
        data = np.zeros((0, len(TRACE_COLUMNS)))
    return {name: data[:, i] for i, name in enumerate(TRACE_COLUMNS)}
