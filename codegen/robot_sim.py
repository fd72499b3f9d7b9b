"""``it3gen robot-sim``: the robot firmware on the virtual robot, its figures and its outputs.

The firmware (``build --app patrol-robot`` for the ATmega328P) runs unchanged
on the virtual robot (:mod:`codegen.virtual_robot`: libsimavr, the config's
plant as casadi C, steppers, rangefinders, the MPU6050); what it did is read
back from its trace (the firmware's ``robot_status`` each period and the true
body) and its UART (TELEM frames). The figures of ``robot.json``:

- ``rms_e_tail``, ``rms_r``, ``sqrt_sum_e2``: e = the TRUE position - r over the
  periods the robot was running (not READY, nor stopping), the tail being their
  last quarter (as ``simulate``'s metrics);
  ``rms_e_tail_measured`` the same of y - r (the controller's own error: no
  sensor's absolute error in it) and ``offset_at_start`` y - the true position
  at the first period (odometry's origin is a rangefinder reading at boot);
- ``float_rms_e_tail``: ``simulate`` of the same design (at the robot's period),
  physics and seed over the same duration;
- ``deadline_misses`` and ``step_cycles_max`` (the longest period's work: sensors,
  step, drive and telemetry, interrupts included) as the firmware counted them;
- ``stack_used`` and ``stack_free``: the stack's high-water mark, measured (the
  RAM above the static data painted before the run), and what it left;
- ``lost_steps`` (full steps the motors slipped), ``faults`` (names),
  ``stopped_at`` (when the drivers went off; null if they never did), and per
  injected fault when it was injected, detected and stopped.

With ``[radio]`` (docs/radio.md) the radio bridge's firmware runs beside the
robot's on a second virtual AVR, the air between their NRF24L01s loses
``radio_loss`` of the packets and acknowledgements, and the monitor
(:mod:`hil.monitor`) follows the bridge's pseudo-terminal in a thread while
the run goes on, sending ``commands``; its files go to ``out/monitor`` and
robot.json gains ``radio``: ``telemetry_frames_sent`` (TELEMs the robot's
radio took), ``telemetry_frames_received`` (TELEMs the monitor decoded),
``telemetry_received_share``, ``commands_sent``, ``commands_acked``,
``retries``, the monitor's summary and the air's counters.

A run fails (:class:`RunFailed`, exit 1) when a period overran, a fault came
that was not injected, an injected fault did not end in a stop, the robot
lost the reference (``rms_e_tail_measured`` above 5 % of ``rms_r`` with no fault injected),
or, with the radio, the monitor failed (no telemetry, a command not acknowledged).
"""

from __future__ import annotations

import csv
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.protocol import Decoder, MsgType, TELEM_FIELDS, unpack_telem

from .config import Config
from .errors import RunFailed
from .fileio import atomic_write, write_json

#: robot_status.faults bits (firmware/apps/patrol_robot/safety.h), by name
FAULT_BITS = {"imu": 0x01, "range": 0x02, "lost_steps": 0x04, "obstacle": 0x08, "watchdog": 0x10,
              "selftest": 0x20, "overflow": 0x40, "deadline": 0x80, "radio": 0x100}
#: the fault that each --fault kind must raise
FAULT_OF_KIND = {"imu": "imu", "range": "range", "steps": "lost_steps", "obstacle": "obstacle",
                 "watchdog": "watchdog", "radio": "radio"}
STATES = {0: "boot", 1: "running", 2: "stopping", 3: "stopped", 4: "done", 5: "ready"}
RUNNING, STOPPED, DONE, READY = 1, 3, 4, 5
LOST_RATIO = 0.05            # rms_e_tail_measured / rms_r beyond which a run without faults counts as lost


@dataclass(frozen=True)
class RobotSimOptions:
    duration: float | None = None          # simulated seconds (default: the config's duration)
    faults: tuple[tuple[str, float], ...] = ()   # (kind, seconds) to inject
    plots: bool = True
    progress: bool = True
    radio_loss: float = 0.0                # with [radio]: the air's loss of each packet and acknowledgement
    radio_delay_us: float = 0.0            # ... and its delay beyond the air time
    commands: tuple[str, ...] = ()         # the monitor's --commands (hil.monitor.parse_command)
    monitor: bool = True                   # False: no monitor of ours; the bridge's pty is for `it3gen monitor`


def fault_names(bits: int) -> list[str]:
    return [name for name, bit in FAULT_BITS.items() if bits & bit]


def _first(mask: np.ndarray, t: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def figures(trace: dict[str, np.ndarray], ts: float, microsteps: int, faults: tuple[tuple[str, float], ...]) -> dict:
    """robot.json's figures from the virtual robot's trace (one row per firmware period)."""
    t = trace["t"]
    running = trace["state"] == RUNNING      # the periods that ran the controller: from boot or START to the stop
    r = trace["r_um"] * 1e-6
    e = (trace["position_true"] - r)[running]
    measured = (trace["y_um"] * 1e-6 - r)[running]
    measured_offset = (trace["y_um"] * 1e-6 - trace["position_true"])[running]
    n = e.size
    tail = e[n - max(1, n // 4):] if n else e
    measured_tail = measured[n - max(1, n // 4):] if n else measured
    bits = int(np.bitwise_or.reduce(trace["faults"].astype(np.int64))) if t.size else 0
    stopped = (trace["state"] == STOPPED) | (trace["state"] == DONE)
    out = {
        "steps": int(trace["period"].max()) if t.size else 0,
        "deadline_misses": int(trace["misses"].max()) if t.size else 0,
        "step_cycles_max": int(trace["work_cycles_max"].max()) if t.size else 0,
        "rms_e_tail": float(np.sqrt(np.mean(tail ** 2))) if n else None,
        # in the robot's own frame: y - r, what the controller tracks (without the sensors' absolute error)
        "rms_e_tail_measured": float(np.sqrt(np.mean(measured_tail ** 2))) if n else None,
        # y - the true position at the first period: how well the robot knew where it stood
        "offset_at_start": float(measured_offset[0]) if measured_offset.size else None,
        "rms_r": float(np.sqrt(np.mean(r[running] ** 2))) if n else None,
        "sqrt_sum_e2": float(np.sqrt(np.sum(e ** 2))) if n else None,
        "lost_steps": int(trace["lost_microsteps"].max() // microsteps) if t.size else 0,
        "faults": fault_names(bits),
        "stopped_at": _first(stopped, t),
    }
    out["injected"] = []
    for kind, at in faults:
        bit = FAULT_BITS[FAULT_OF_KIND[kind]]
        seen = _first((trace["faults"].astype(np.int64) & bit) != 0, t)
        stop = _first(stopped & (t >= at), t)
        out["injected"].append({"kind": kind, "at": at, "detected_at": seen, "stopped_at": stop,
                                "stop_took": None if stop is None else stop - at})
    return out


def telemetry(uart: bytes) -> tuple[list[dict], dict]:
    """The TELEM frames in the UART bytes, and the decoder's counters."""
    decoder = Decoder()
    frames = [dict(seq=f.seq, **unpack_telem(f.payload)) for f in decoder.feed(uart)
              if f.type == MsgType.TELEM]
    return frames, decoder.counters()


def failure(summary: dict, faults: tuple[tuple[str, float], ...]) -> str | None:
    """Why the run failed, or None."""
    if summary.get("stack_free") == 0:
        return (f"the stack reached the static data ({summary['stack_used']} bytes above "
                f"{summary['image']['ram_bytes']} static): RAM was overwritten")
    if summary["deadline_misses"]:
        return f"{summary['deadline_misses']} deadline misses (longest period {summary['step_cycles_max']} cycles)"
    expected = {FAULT_OF_KIND[kind] for kind, at in faults if kind != "radio" or at == 0}
    if any(kind in ("imu", "range", "obstacle", "radio") and at == 0 for kind, at in faults):
        expected.add("selftest")
    unexpected = [f for f in summary["faults"] if f not in expected and f != "overflow"]
    if unexpected:
        return f"faults that were not injected: {', '.join(unexpected)}"
    for entry in summary["injected"]:
        if entry["kind"] == "radio" and entry["at"] > 0:
            continue                     # a radio lost mid-run stops nothing: the run goes on without it
        if entry["stopped_at"] is None:
            return f"the {entry['kind']} fault injected at {entry['at']:g} s did not stop the robot"
    if not faults and summary["rms_e_tail_measured"] is not None and summary["rms_r"]:
        # the controller's own error (y - r): the true position's adds the sensors' absolute error (odometry's
        # origin, a rangefinder reading at boot), which no controller removes; lost steps are a fault
        ratio = summary["rms_e_tail_measured"] / summary["rms_r"]
        if ratio > LOST_RATIO:
            return f"the robot lost the reference: rms_e_tail_measured / rms_r = {ratio:.3g} > {LOST_RATIO}"
    return None


def _write_csv(path: Path, names: list[str], rows) -> Path:
    def write(f):
        writer = csv.writer(f)
        writer.writerow(names)
        writer.writerows(rows)
    return atomic_write(path, write)


class RadioSession:
    """The laptop's side of a run with [radio]: the monitor on the virtual bridge's pseudo-terminal, in a
    thread from the moment the terminal exists (:meth:`start`, virtual_robot.run's on_pty) to the end
    of the run (:meth:`finish`); ``external``: none, the terminal's path is printed for `it3gen monitor`."""

    def __init__(self, config: Config, out: Path, commands: tuple[str, ...], external: bool = False):
        from hil.monitor import parse_command
        self.external = external
        self.config, self.out = config, Path(out) / "monitor"
        self.commands = [parse_command(c) for c in commands]     # a bad one: ValueError before the run
        self.stop = threading.Event()
        self.monitor = None
        self.summary: dict | None = None
        self._thread: threading.Thread | None = None

    def start(self, pty_path: str) -> None:
        from hil.monitor import BridgeLink, Monitor
        if self.external:
            print(f"robot-sim: the radio bridge is on {pty_path}: it3gen monitor --port {pty_path} "
                  f"--ts {self.config.robot.ts:g}", file=sys.stderr, flush=True)
            return
        self.out.mkdir(parents=True, exist_ok=True)
        link = BridgeLink(pty_path, baudrate=self.config.radio.bridge_baud)
        self.monitor = Monitor(link, ts=self.config.robot.ts, out_dir=self.out, fault_bits=FAULT_BITS, status=None)
        self._thread = threading.Thread(target=self._run, name="monitor", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self.summary = self.monitor.run(None, self.commands, self.stop, end_on_close=True)

    def finish(self) -> dict | None:
        """The monitor stopped, its files written; its summary (a monitor that never started: failed; None:
        external)."""
        if self.external:
            return None
        if self._thread is None:
            return {"failed": "the virtual bridge's pseudo-terminal never opened", "frames": 0,
                    "telemetry_frames": 0, "commands_sent": 0, "commands_acked": 0, "retries": 0}
        self.stop.set()
        self._thread.join(30)
        self.monitor.link.close()
        return self.summary


def _radio_failure(monitor: dict | None, faults: tuple[tuple[str, float], ...]) -> str | None:
    """Why the monitor's session failed, or None; a robot whose radio was unplugged at boot (--fault radio@0)
    sends nothing, and the monitor's "nothing arrived" is then what was asked for."""
    if monitor is None or not monitor["failed"]:
        return None
    if monitor["frames"] == 0 and any(kind == "radio" and at == 0 for kind, at in faults):
        return None
    return monitor["failed"]


def _telemetry_sent(trace: dict[str, np.ndarray]) -> int | None:
    """TELEMs the robot's radio took (robot_status.telemetry_sent, u16: its wraps unfolded)."""
    sent = trace["telemetry_sent"].astype(np.int64)
    if not sent.size:
        return None
    return int(sent[-1] + 65536 * np.count_nonzero(np.diff(sent) < 0))


def radio_figures(monitor: dict | None, virtual: dict, telemetry_sent: int | None) -> dict:
    """robot.json's ``radio``: what the robot sent, what the laptop got (None: no monitor of ours), the
    commands, the air."""
    got = (lambda key: None) if monitor is None else (lambda key: monitor.get(key, 0))
    received = got("telemetry_frames")
    return {
        "telemetry_frames_sent": telemetry_sent,
        "telemetry_frames_received": received,
        "telemetry_received_share": received / telemetry_sent if telemetry_sent and received is not None else None,
        "commands_sent": got("commands_sent"),
        "commands_acked": got("commands_acked"),
        "retries": got("retries"),
        "air": virtual.get("radio"),
        "monitor": monitor,
    }


def float_rms_e_tail(config: Config, duration: float) -> float:
    """simulate's rms_e_tail of the same design, physics and seed over ``duration``."""
    from .simulate import build_scenario, metrics, run
    return float(metrics(run(build_scenario(config, duration=duration)))["rms_e_tail"][0])


def robot_sim(config: Config, out: Path, build_image: dict, options: RobotSimOptions,
              bridge_image: dict | None = None) -> dict:
    """Run the built image (``build_image``: :func:`codegen.pipeline.build` with ``--app patrol-robot`` for
    the ATmega328P, its config the design config at the robot's period) on the virtual robot; writes
    robot.json, telemetry.csv and the plots into ``out`` (the virtual robot writes trace.csv and uart.bin). Raises RunFailed (with robot.json
    written) when the run failed."""
    from .virtual_robot import run as run_virtual
    out = Path(out)
    duration = options.duration if options.duration is not None else config.duration
    session = (RadioSession(config, out, options.commands, external=not options.monitor)
               if bridge_image is not None else None)
    radio = {} if session is None else dict(bridge_elf=bridge_image["elf"], radio_loss=options.radio_loss,
                                            radio_delay_us=options.radio_delay_us, radio_seed=config.robot.virtual.seed,
                                            on_pty=session.start)
    try:
        virtual = run_virtual(config, Path(build_image["elf"]), duration,
                              [f"{kind}@{at!r}" for kind, at in options.faults], out, progress=options.progress,
                              **radio)
    finally:
        monitor = session.finish() if session is not None else None
    trace = virtual.trace
    summary = {"T": duration, "ts": config.ts, **figures(trace, config.ts, config.robot.microsteps, options.faults)}
    summary["float_rms_e_tail"] = float_rms_e_tail(config, duration)
    frames, counters = telemetry(virtual.uart_path.read_bytes())
    summary["telemetry_frames"] = len(frames)
    summary["telemetry_errors"] = counters
    summary["virtual_robot"] = virtual.summary
    summary["image"] = {k: build_image[k] for k in ("target", "flash_bytes", "ram_bytes", "stack_reserve")}
    # the stack's high-water mark, measured: the RAM above _end painted before the run (hil/vrobot)
    summary["stack_used"] = virtual.summary.get("stack_used")
    summary["stack_free"] = virtual.summary.get("stack_free")
    if session is not None:
        summary["radio"] = radio_figures(monitor, virtual.summary, _telemetry_sent(trace))

    _write_csv(out / "telemetry.csv", ["seq", *TELEM_FIELDS], ([f["seq"], *(f[n] for n in TELEM_FIELDS)]
                                                                 for f in frames))
    if options.plots:
        from .plots import monitor_figure, robot_figures, save_png
        for name, fig in robot_figures(trace, summary).items():
            save_png(fig, out / f"{name}.png")
        if session is not None and session.monitor is not None:
            loss = f"{options.radio_loss:.0%} loss on the air"
            save_png(monitor_figure(session.monitor.columns(), f"it3gen monitor on the virtual bridge ({loss})",
                                    FAULT_BITS), session.out / "monitor.png")
    why = failure(summary, options.faults) or _radio_failure(monitor, options.faults)
    summary["failed"] = why
    write_json(out / "robot.json", summary)
    if why:
        raise RunFailed(f"robot-sim: {why}; robot.json and trace.csv in {out}/")
    return summary
