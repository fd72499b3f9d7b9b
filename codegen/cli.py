"""The ``it3gen`` command line: arguments in, :mod:`codegen.pipeline` called, results printed.

Exit codes: 0 success, 1 a run failed (divergence, a tolerance exceeded, a
board or emulator that failed, C that gcc refuses), 2 usage or config error.
Errors are one line on stderr (gcc's diagnostics, indented, below it), never
a traceback.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

import numpy as np

from hil.emulators import EmulatorError
from hil.harness import BoardError
from hil import monitor as radio_monitor

from . import pipeline
from .ablation import markdown as ablation_markdown
from .controller import CONTROLLERS, FLS_VARIANTS
from .engine import ENGINES
from .fls import KINDS as FLS_KINDS
from .errors import ConfigError, RunFailed, config_file, counted
from .fileio import atomic_write, json_text, output_directory, write_json
from . import robot, robustness
from .firmware import APPS
from .pipeline import CodegenOptions, HilOptions, SimulateOptions
from .robot_sim import FAULT_OF_KIND, RobotSimOptions
from .sweep import DEFAULT_VARIANTS, VARIANTS, SweepOptions, SweepResult, parse_variants, parse_vary

EXIT_FAILED = 1
EXIT_USAGE = 2
SWEEP_FAILURES_SHOWN = 10       # failed runs named on stderr; all are in sweep.csv


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _fail(message: str) -> int:
    print(f"it3gen: error: {message}", file=sys.stderr)
    return EXIT_FAILED


def _codegen_options(args, **overrides) -> CodegenOptions:
    fields = {"numeric": args.numeric, "prefix": args.prefix, "headroom": args.headroom,
              "fls_eval": args.fls_eval, "profile_from": args.profile_from, "progress": not args.quiet}
    return CodegenOptions(**{**fields, **overrides})


def _load(args):
    """The config of ``args.config`` with the ``--set`` overrides."""
    return pipeline.load(args.config, args.set or [])


# ---------------------------------------------------------------- design and simulation


def _print_design(d: dict) -> None:
    np.set_printoptions(precision=5, suppress=True, linewidth=100)
    plant = d["plant"]
    print(f"design {d['source']}: ts = {d['ts']:g} s, duration = {d['duration']:g} s, "
          + (f"plant {plant['name']} (states {', '.join(plant['state_names'])}; "
             f"inputs {', '.join(plant['input_names'])})" if plant else "no plant"))
    if plant and plant["unobserved_states"]:
        print(f"  plant states no channel observes: {', '.join(plant['unobserved_states'])}")
    if plant and plant["noise"]["kind"] != "none":
        noise = plant["noise"]
        stds = ", ".join(f"{output} {std:g}" for output, std in noise["std"].items())
        print(f"  measurement noise: {noise['kind']}, std {stds}, seed {noise['seed']} "
              "(the controller measures y + n)")
    for ch in d["channels"]:
        print(f"\nchannel {ch['name']} (order {ch['order']}, output {ch['output']}, input {ch['input']})")
        print(f"  Kc = {np.array(ch['Kc'])}   controller poles {ch['controller_poles']}")
        print(f"  Lo = {np.array(ch['Lo'])}   observer poles {ch['observer_poles']}")
        for key, name in (("Pc", "Pc"), ("Po", "Po"), ("observer_Ad", "Ad"), ("observer_Bd", "Bd")):
            rows = str(np.array(ch[key])).replace("\n", "\n       ")
            note = f"   observer ê <- Ad ê + Bd e1 over ts = {d['ts']:g} s (exact ZOH)" if name == "Bd" else ""
            print(f"  {name} = {rows}{note}")
        b = f"b = {ch['b']:g} known" if ch["b"] is not None else f"b estimated, sign {'+' if ch['b_sign'] > 0 else '-'}"
        print(f"  surrogate s = {ch['surrogate_gain']:.6g} * e~1;  {b}, b_min = {ch['b_min']:g}, u in {ch['u_limit']}")
        if "model_b_x0" in ch:
            print(f"  model at x0: b(x0) = {ch['model_b_x0']:.6g}, a(x0) = {ch['model_a_x0']:.6g}")
        ad = ch["adaptation"]
        rates = ", ".join(f"{name[6:]} {ad[name]:.4g}{' (auto)' if name in ad['auto'] else ''}"
                          for name in ("gamma_theta_a", "gamma_theta_b", "gamma_Ja", "gamma_Jb", "gamma_delta"))
        zone = f"dead zone |e~1| <= {ad['dead_zone']:.3g}" if ad["dead_zone"] > 0 else "no dead zone (no noise given)"
        law = f"robust, {zone}" if ad["law"] == "robust" else "paper's (36), (38)"
        print(f"  adaptation ({law}): rates {rates}; crossover {ad['crossover']:.3g} rad/s (H_p(0) = {ad['Hp0']:.4g})")
    for f in d["fls"]:
        print(f"\nFLS {f['function']}[{f['channel']}]: {f['kind']}, {counted(len(f['inputs']), 'input')}, "
              f"sets {f['sets']}, {counted(f['rules'], 'rule')} (at most {f['max_active_rules']} fire), "
              f"{counted(f['parameters'], 'parameter')}")
        for inp in f["inputs"]:
            print(f"  input {inp['signal']} / {inp['scale']:g}")


def cmd_check(args) -> int:
    description = pipeline.describe(_load(args), args.fls)
    if args.json:
        print(json_text(description))
    else:
        _print_design(description)
    return 0


def _print_metrics(m: dict) -> None:
    if m["controller"] == "linear":
        variant = "linear controller (no FLS, nothing adapts)"
    else:
        variant = f"FLS {m['fls']}" + (", adaptation frozen" if m["freeze_adaptation"] else "")
    print(f"T = {m['T']:g} s, ts = {m['ts']:g} s, {variant}, {m['steps_per_second']:.0f} steps/s")
    print("| output | sqrt(sum e^2) | tail RMS e | RMS r | sqrt(sum u^2) |")
    print("|---|---|---|---|---|")
    for i, name in enumerate(m["outputs"]):
        print(f"| {name} | {m['sqrt_sum_e2'][i]:.5g} | {m['rms_e_tail'][i]:.4g} | {m['rms_r'][i]:.4g} "
              f"| {m['sqrt_sum_u2'][i]:.5g} |")


def _print_diagnostics(m: dict) -> None:
    """The tuning traps of every channel (simulate.tuning_diagnostics), as a table."""
    columns = [("u saturated", "u_saturated"), ("θa at box", "theta_a_at_box"), ("θb at box", "theta_b_at_box"),
               ("b̂ at b_min", "b_hat_at_b_min"), ("Ĵa at J_max", "Ja_at_J_max"), ("Ĵb at J_max", "Jb_at_J_max"),
               ("δ̂ at delta_max", "delta_at_delta_max")]
    print("tuning: share of the periods each bound holds ('-': none to hit)")
    print("| output | " + " | ".join(label for label, _ in columns) + " | u limit-to-limit switches/s |")
    print("|---|" + "---|" * (len(columns) + 1))
    for name, d in zip(m["outputs"], m["diagnostics"]):
        cells = ["-" if d[key] is None else f"{100 * d[key]:.1f}%" for _, key in columns]
        print(f"| {name} | " + " | ".join(cells) + f" | {d['u_limit_switches_per_s']:.3g} |")


def _warn(lines: list[str], prefix: str = "") -> None:
    for line in lines:
        print(f"it3gen: warning: {prefix}{line}", file=sys.stderr)


def _lost(m: dict) -> str | None:
    """One line naming every lost channel of a run's metrics, with its figures; None if none is lost."""
    lost = [entry["message"] for entry in m["lost"] if entry]
    return "; ".join(lost) if lost else None


def cmd_simulate(args) -> int:
    from .simulate import metrics
    config = _load(args)
    options = SimulateOptions(args.fls, args.duration, args.seed, args.freeze_adaptation, args.literal_law,
                              args.controller, progress=not args.quiet, engine=args.engine)
    out = Path(args.out)
    result = pipeline.simulate(config, out, options, plots=not args.no_plots)
    m = metrics(result)
    _print_metrics(m)
    _print_diagnostics(m)
    print(f"wrote {out}/: {', '.join(path.name for path in result.files)}")
    _warn(m["warnings"])
    if result.diverged:
        return _fail(f"{config.source}: {result.diverged}; partial trace kept in {out}/trace.csv")
    lost = _lost(m)
    if lost:
        return _fail(f"{config.source}: {lost}; trace and metrics kept in {out}/")
    return 0


def cmd_table1(args) -> int:
    config = _load(args)
    text, results = pipeline.table1(config, args.duration, args.seed, not args.quiet)
    for kind, m in results.items():
        _warn(m["warnings"], f"{kind}: ")
        if "diverged" in m:
            print(f"it3gen: warning: {kind}: simulation diverged at t = {m['diverged']['time']:.4f} s: "
                  f"{m['diverged']['signal']}", file=sys.stderr)
        elif _lost(m):
            print(f"it3gen: warning: {kind}: {_lost(m)}", file=sys.stderr)
    print(text)
    if args.out:
        out = Path(args.out)                  # made by main's output_directory
        atomic_write(out / "table1.md", lambda f: f.write(text + "\n"))
        write_json(out / "table1.json", results)
    return 0


def cmd_ablate(args) -> int:
    summary = pipeline.ablate(_load(args), Path(args.out), args.duration, args.seed, not args.quiet)
    for name, entry in summary["variants"].items():
        if entry["status"] in ("diverged", "lost"):
            print(f"it3gen: warning: {name}: {entry['message']}", file=sys.stderr)
    print(ablation_markdown(summary))
    print(f"wrote {args.out}/ablate.json, ablate.png")
    failed = [f"{name}: {e['message']}" for name, e in summary["variants"].items() if e["status"] == "failed"]
    if failed:
        return _fail("; ".join(failed))
    return 0


def _print_sweep(done: SweepResult) -> None:
    """The sweep's summary: per grid point and variant, the median tail RMS e and its ratio to frozen."""
    plan, options = done.plan, done.plan.options
    keys = [axis.key for axis in plan.axes]
    seeds = "the config's seed" if options.seeds is None else f"seeds 0..{options.seeds - 1}"
    duration = "the config's T" if options.duration is None else f"T = {options.duration:g} s"
    print(f"sweep {plan.source}: {counted(len(done.rows), 'run')} ({counted(len(plan.points), 'grid point')} "
          f"x {seeds} x {counted(len(plan.variants), 'variant')}), {duration}, on {done.where}, "
          f"{done.wall_time_s:.1f} s")
    ratios = "frozen" in plan.variants
    columns = [*keys, "variant", "runs", *(f"median tail RMS e[{name}]" for name in plan.outputs),
               *(f"/ frozen [{name}]" for name in (plan.outputs if ratios else []))]
    print("| " + " | ".join(columns) + " |")
    print("|---|" + "---|" * (len(columns) - 1))
    for entry in done.summary:
        others = [f"{entry[status]} {status}" for status in ("lost", "diverged", "failed") if entry[status]]
        runs = f"{entry['runs']}" + (f" ({', '.join(others)})" if others else "")
        cells = [*(entry["point"][key] for key in keys), entry["variant"], runs,
                 *("-" if m is None else f"{m:.4g}" for m in entry["median_rms_e_tail"]),
                 *("-" if r is None else f"{r:.3g}" for r in entry.get("ratio_to_frozen", []))]
        print("| " + " | ".join(cells) + " |")
    lost, diverged = done.count("lost"), done.count("diverged")
    if lost or diverged:
        print(f"{counted(lost, 'run')} lost, {diverged} diverged: results, not failures (status in sweep.csv); "
              "the medians cover the runs that reached the end (ok or lost)")


def _print_classes(done) -> None:
    """The class table and its verdict."""
    print(f"robustness classes of {done.source}: {counted(len(done.table), 'scenario')} on {done.where}, "
          f"{done.wall_time_s:.1f} s")
    print(robustness.markdown(done), end="")


def cmd_sweep(args) -> int:
    if args.classes is not None:
        if args.vary or args.seeds is not None or args.variants is not None:
            raise ConfigError("--classes", "builds its own scenarios and variants: drop --vary, --seeds and --variants")
        return _sweep_classes(args)
    options = SweepOptions(vary=tuple(parse_vary(item) for item in args.vary or []), seeds=args.seeds,
                           variants=parse_variants(args.variants or ",".join(DEFAULT_VARIANTS)),
                           duration=args.duration,
                           overrides=tuple(args.set or []), scheduler=args.scheduler, workers=args.workers,
                           connect_timeout=args.connect_timeout, progress=not args.quiet)
    out = Path(args.out)
    done = pipeline.sweep(Path(args.config), out, options)
    _print_sweep(done)
    print(f"wrote {out}/: {', '.join(path.name for path in done.files)}")
    _warn(done.plan.warnings)
    failed = [row for row in done.rows if row["status"] == "failed"]
    for row in failed[:SWEEP_FAILURES_SHOWN]:
        point = "".join(f"{key}={value}, " for key, value in row["point"].items())
        print(f"it3gen: error: run {row['run']} ({point}{row['variant']}, seed {row['seed']}) failed: {row['error']}",
              file=sys.stderr)
    if failed:
        return _fail(f"{len(failed)} of {counted(len(done.rows), 'run')} failed; their rows are in {out}/sweep.csv")
    return 0


def _sweep_classes(args) -> int:
    """``sweep --classes``: the robustness classes (:mod:`codegen.robustness`) and their table; exit 1 when a
    scenario does not hold its class."""
    options = SweepOptions(duration=args.duration, overrides=tuple(args.set or []), scheduler=args.scheduler,
                           workers=args.workers, connect_timeout=args.connect_timeout, progress=not args.quiet)
    classes = robustness.CLASSES if args.classes == "all" else tuple(c for c in args.classes.split(",") if c)
    hold = tuple(p for p in (args.hold or "").split(",") if p)
    out = Path(args.out)
    done = robustness.run_classes(Path(args.config), out, options, classes, hold)
    _print_classes(done)
    print(f"wrote {out}/: {', '.join(path.name for path in done.files)}")
    failing = done.failing
    if failing:
        return _fail(f"{len(failing)} of {counted(len(done.table), 'scenario')} do not hold their class: "
                     + "; ".join(f"{e['class']} {e['scenario']} ({e['why']})" for e in failing[:SWEEP_FAILURES_SHOWN]))
    return 0


# ---------------------------------------------------------------- generated C


def _print_report(report: list[dict]) -> None:
    print("| signal | range | origin | format | resolution | worst-case error |")
    print("|---|---|---|---|---|---|")
    for r in report:
        print(f"| {r['signal']} | {r['range']:.4g} | {r['origin']} | {r['format']} | {r['resolution']:.3g} "
              f"| {r['worst_case_error']:.3g} |")


_RANGE_ORIGINS = {"profiled": "the closed loop against the plant", "log": "the log {log} (open loop)",
                  "config": "[channel.ranges]"}


def cmd_generate(args) -> int:
    options = _codegen_options(args)
    config = _load(args)
    if config.robot is not None:
        config = robot.design_config(config)     # the robot's controller: designed at [robot] ts
    generated = pipeline.generate(config, Path(args.out), options)
    plan, layout = generated.plan, generated.layout
    for ch in plan.channels:
        for f in ch.fls:
            print(f"FLS {f.label}: {counted(f.n_rules, 'rule')}, at most {f.max_active} evaluated per step "
                  f"({plan.fls_eval}), {counted(f.theta.count, 'consequent')}")
    robot_names = "".join(f", {name}" for name in robot.ROBOT_FILES) if generated.robot is not None else ""
    print(f"wrote {generated.out}/: {', '.join(layout['files'])}, layout.json, plan.json{robot_names} "
          f"({options.numeric} point, prefix {options.prefix}, learned-parameter image {layout['export_bytes']} bytes)")
    if generated.robot is not None:
        print(robot.report_line(generated.robot))
    origins = [o for o in _RANGE_ORIGINS if o in {row["origin"] for row in plan.report()}]
    if origins:
        sources = ", ".join(_RANGE_ORIGINS[o].format(log=plan.ranges.log) for o in origins)
        print(f"signal ranges from {sources}, times the headroom {plan.headroom:g}")
    if args.report:
        _print_report(plan.report())
    return 0


def cmd_verify(args) -> int:
    config = _load(args)
    out = Path(args.out)
    summary = pipeline.verify(config, out, _codegen_options(args), args.duration)
    tol = summary["tolerances"]
    mode = "fixed point" if summary["numeric"] == "fixed" else "single-precision float"
    print(f"verify {config.source}: {mode}, {summary['fls_eval']} FLS, open loop on {summary['open_loop_on']} "
          f"(T = {summary['T']:g} s), state {summary['state_bytes']} bytes")
    print("| check | measured | tolerance |")
    print("|---|---|---|")
    print(f"| u_max_err_rel (open loop) | {summary['u_max_err_rel']:.3g} | {tol['u_max_err_rel']:g} |")
    closed = summary["closed_loop"]
    skipped = "skipped" in closed
    measured = f"skipped: {closed['skipped']}" if skipped else f"{summary['closed_loop_rms_rel_diff']:.3g}"
    print(f"| closed_loop_rms_rel_diff | {measured} | {tol['closed_loop_rms_rel_diff']:g} |")
    print(f"| overflow_count | {summary['overflow_count']} | {tol['overflow_count']} |")
    t = summary["timing"]
    print(f"host time per step: C {t['c_us_per_step']:.3g} us, Python reference {t['python_us_per_step']:.3g} us "
          f"(ratio {t['python_over_c']:.0f})")
    print(f"wrote {out}/verify.json, verify_open_loop.png" + ("" if skipped else ", verify_closed_loop.png"))
    if not summary["passed"]:
        return _fail("verification failed: a tolerance is exceeded")
    return 0


# ---------------------------------------------------------------- boards


def cmd_build(args) -> int:
    image = pipeline.build(_load(args), Path(args.out), args.target, _codegen_options(args),
                           bench=args.bench, app=args.app)
    if args.app == "radio-bridge":
        radio = image["radio"]
        print(f"built {image['elf']} for {args.target} (the radio-bridge application: channel {radio['channel']}, "
              f"{radio['data_rate']}, address {radio['address']}, serial {radio['bridge_baud']} baud)")
        _print_size(image)
        return 0
    print(f"built {image['elf']} for {args.target} ({image['numeric']}, {image['fls_eval']} FLS"
          f"{', bench image' if args.bench else ''}"
          f"{', small code: the fast one does not fit' if image['small_code'] else ''}"
          + (f", the {args.app} application at ts = {image['ts'] * 1e3:g} ms" if args.app else
             f"{', no PARAM_WRITE: no RAM for its staging buffer' if not image['param_write'] else ''}") + ")")
    if "reference" in image:
        print(robot.report_line(image["reference"]))
    _print_size(image)
    return 0


def _print_size(image: dict) -> None:
    print(f"flash {image['flash_bytes']} of {image['flash_limit']} bytes, static RAM {image['ram_bytes']} "
          f"+ {image['stack_reserve']} stack of {image['ram_limit']} bytes")


def cmd_robot_sim(args) -> int:
    from .virtual_robot import parse_fault
    config = _load(args)
    out = Path(args.out)
    faults = tuple((f.kind, f.time) for f in map(parse_fault, args.fault or ()))
    options = RobotSimOptions(args.duration, faults, plots=not args.no_plot, progress=not args.quiet,
                              radio_loss=args.radio_loss, radio_delay_us=args.radio_delay_us,
                              commands=tuple(args.command or ()), monitor=not args.no_monitor)
    s = pipeline.robot_sim(config, out, options, _codegen_options(args))
    ratio = s["rms_e_tail"] / s["rms_r"] if s["rms_e_tail"] is not None and s["rms_r"] else float("nan")
    tracked = ("never ran" if s["rms_e_tail"] is None else
               f"rms_e_tail {s['rms_e_tail']:.4g} m ({ratio:.3g} of rms_r; float {s['float_rms_e_tail']:.4g})")
    print(f"robot-sim {config.source}: {s['steps']} periods of {s['ts'] * 1e3:g} ms, "
          f"{counted(s['deadline_misses'], 'deadline miss', 'deadline misses')}, longest period "
          f"{s['step_cycles_max']} cycles, {tracked}, {counted(s['lost_steps'], 'lost step')}, "
          f"faults: {', '.join(s['faults']) or 'none'}"
          + (f", stopped at {s['stopped_at']:.3f} s" if s["stopped_at"] is not None else ""))
    for entry in s["injected"]:
        print(f"  {entry['kind']}@{entry['at']:g}: detected at {entry['detected_at']} s, drivers off "
              f"{entry['stop_took']:.3f} s after the fault")
    if "radio" in s and s["radio"]["monitor"] is None:
        print(f"radio: {s['radio']['telemetry_frames_sent']} TELEM sent (no monitor of robot-sim's: --no-monitor)")
    elif "radio" in s:
        r = s["radio"]
        share = "n/a" if r["telemetry_received_share"] is None else f"{r['telemetry_received_share']:.1%}"
        print(f"radio: {r['telemetry_frames_received']} of {r['telemetry_frames_sent']} TELEM received ({share}), "
              f"{r['commands_acked']} of {r['commands_sent']} commands acknowledged, {r['retries']} retries; "
              f"the monitor's files in {out}/monitor/")
    print(f"wrote {out}/robot.json, trace.csv, telemetry.csv and plots")
    return 0


def cmd_flash(args) -> int:
    command = pipeline.flash_command(Path(args.build_dir), args.programmer, args.port)
    print(" ".join(command))
    if not args.dry_run:
        pipeline.flash(command)
    return 0


def cmd_hil(args) -> int:
    config = _load(args)
    options = HilOptions(args.target, args.port, args.duration, args.realtime, args.watchdog, args.timeout, args.baud)
    out = Path(args.out)
    done = pipeline.hil(config, out, options, _codegen_options(args))
    s = done.summary
    print(f"hil {config.source} on {s['target']} ({s['mode']}): {counted(s['frames'], 'frame')}, "
          f"{counted(s['crc_errors'], 'CRC error')}, {counted(s['timeouts'], 'timeout')}, "
          f"max latency {s['max_latency_ms']:.2f} ms, closed_loop_rms_rel_diff "
          f"{s['closed_loop_rms_rel_diff']:.3g}"
          + (f", {counted(s['deadline_misses'], 'deadline miss', 'deadline misses')}" if args.realtime else ""))
    print(f"wrote {out}/hil.json, trace.csv, serial.log and plots")
    _warn(s["metrics"]["warnings"])
    if done.result.diverged:
        return _fail(str(done.result.diverged))
    lost = _lost(s["metrics"])
    if lost:
        return _fail(f"the board's run is lost: {lost}; trace and hil.json kept in {out}/")
    missed = pipeline.hil_misses(s)
    if missed and not args.allow_misses:
        return _fail(f"the board's run {missed} (--allow-misses to accept); trace and hil.json kept in {out}/")
    if missed:
        print(f"it3gen: warning: the board's run {missed}", file=sys.stderr)
    return 0



def cmd_monitor(args) -> int:
    """The laptop side of the radio link (hil/monitor.py, docs/monitor.md): exit 0, 1 when a command was not
    acknowledged or was refused or no radio payload came, 2 for a bad port or command. Ctrl-C ends the run
    (exit 0 with what was seen; every file is written whole)."""
    import threading
    from .robot_sim import FAULT_BITS
    try:
        commands = [radio_monitor.parse_command(text) for text in args.command or []]
    except ValueError as err:
        raise ConfigError("--command", str(err)) from None
    plots = None
    if not args.no_plot:
        from . import plots                       # matplotlib only when there is a figure
    window = plots.monitor_window() if plots else None
    out = Path(args.out)

    def title(m) -> str:
        return f"it3gen monitor on {args.port}: {m.frames} frames, {m.lost} lost"

    stop = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda signum, frame: stop.set())
    try:
        try:
            link = radio_monitor.BridgeLink(args.port, args.baud)
        except radio_monitor.LinkError as err:
            raise ConfigError("--port", str(err)) from None
        try:
            monitor = radio_monitor.Monitor(link, args.ts, out, FAULT_BITS, None if args.quiet else sys.stderr,
                                            command_timeout_s=args.command_timeout)
            redraw = None if window is None else lambda m: window(m.columns(), title(m), FAULT_BITS)
            s = monitor.run(args.duration, commands, stop, on_tick=redraw)
        finally:
            link.close()
        if plots:
            plots.save_png(plots.monitor_figure(monitor.columns(), title(monitor), FAULT_BITS), out / "monitor.png")
    finally:
        signal.signal(signal.SIGINT, previous)
    quality = "-" if s["link_quality_overall"] is None else f"{100 * s['link_quality_overall']:.1f} %"
    print(f"monitor {args.port}: {s['duration']:.1f} s, {counted(s['frames'], 'frame')}, {s['lost']} lost "
          f"(link quality {quality}), {counted(s['crc_errors'], 'CRC error')}, {s['commands_acked']} of "
          f"{counted(s['commands_sent'], 'command')} acknowledged, {counted(s['retries'], 'retry', 'retries')}; "
          f"t = period x ts = {args.ts:g} s (--ts)")
    print(f"wrote {out}/: telemetry.csv, monitor.json" + (", params.bin" if s["param_read"] else "")
          + (", monitor.png" if plots else ""))
    if s["failed"]:
        return _fail(s["failed"] + (f"; not run: {', '.join(s['skipped'])}" if s["skipped"] else ""))
    return 0


def cmd_bench(args) -> int:
    config = _load(args)
    out = Path(args.out)

    def progress(name: str, entry: dict) -> None:
        if not args.quiet:
            print(f"bench {name}: " + (f"{entry['form']}, max {entry['cycles_per_step_max']}" if entry["fits"]
                                        else entry.get('reason', entry.get('error'))),
                  file=sys.stderr)

    summary = pipeline.bench(config, out, args.target, _codegen_options(args), on_variant=progress,
                             stages=args.stages)
    ts_cycles = summary["period_budget"]
    m3 = args.target == "stm32f1"
    print(f"bench {config.source} on {args.target}: {summary['unit']} per step; one period "
          f"(ts = {config.ts:g} s) is {ts_cycles:.0f} CPU cycles")
    if summary["fits"]:
        print(f"firmware image (fixed, sparse): flash {summary['flash_bytes']} bytes, static RAM "
              f"{summary['ram_bytes']} bytes + {summary['stack_bytes']} stack")
    _print_bench_table(summary["variants"], m3)
    irq = summary["interrupts"]
    if irq:
        print(f"interrupts in one period, at most: {irq['uart_rx_per_period']} UART receive x "
              f"{irq['uart_rx_cycles']} cycles (one MEAS frame) + {irq['counter_wrap_per_period']} counter wrap x "
              f"{irq['counter_wrap_cycles']} = {irq['cycles_per_period']} cycles (estimated from the disassembly)")
    if "stages" in summary:
        _print_stages(summary["stages"], m3)
    worst, load = summary["step_worst"], summary["period_load"]
    if worst:
        note = " (instructions against cycles: a lower bound)" if m3 else ""
        print(f"the fixed sparse step's worst case ({worst}, the max over both tables) and the interrupts take "
              f"{100.0 * load:.1f}% of a period{note}"
              + ("" if load <= 1.0 else
                 f"; it does not fit ts = {config.ts:g} s: the shortest period is "
                 f"{1e3 * load * config.ts:.2f} ms"))
    if summary.get("period_load_model"):
        model = summary["period_load_model"]
        print(f"with the cycle model ({summary['cycles_model_worst']} cycles): {100.0 * model:.1f}% of a period "
              f"(model: TRM timings, 2 flash wait states at 72 MHz)"
              + ("" if model <= 1.0 else f"; it does not fit ts = {config.ts:g} s (model)"))
    print(f"wrote {out}/bench.json")
    failed = [name for name, e in summary["variants"].items() if "error" in e]
    if failed:
        _fail(f"bench failed for {', '.join(failed)}")
    return 0 if summary["fits"] and not failed else EXIT_FAILED


def _print_bench_table(variants: dict, m3: bool) -> None:
    """Per variant: the form measured, the steps, the counts (on the M3 the traced instructions and the cycle
    model), flash and RAM of the bench image; then the notes on the forms."""
    counts = (("instructions_median", "instructions_max", "random_instructions_max", "cycles_model_median",
               "cycles_model_max", "random_cycles_model_max") if m3
              else ("cycles_per_step_median", "cycles_per_step_max", "random_max"))
    heads = ("instructions median | max | random max | cycles (model) median | max | random max" if m3
             else "cycles median | max | random max")
    print(f"| variant (bench image) | form | steps (recorded + random) | {heads} | flash bytes | static RAM bytes |")
    print("|---" * (len(counts) + 5) + "|")
    notes = []
    for name, e in variants.items():
        if not e["fits"]:
            what = f"does not fit: {e['reason']}" if "reason" in e else f"failed: {e['error']}"
            print(f"| {name} | {what} |" + " |" * (len(counts) + 3))
            continue
        steps = f"{e['steps']} + {e.get('random_steps', 0)}" + (" (two images)" if e["images"] == 2 else "")
        cells = [str(e.get(k, "")) for k in counts]
        if m3 and "trace_note" in e:                       # QEMU's SysTick figures, within ~42 instructions
            cells[:3] = [f"≈{e[k]}" for k in ("cycles_per_step_median", "cycles_per_step_max", "random_max")]
            notes.append(f"{name}: {e['trace_note']}; ≈: QEMU's SysTick count, within 42 instructions")
        print(f"| {name} | {e['form']} | {steps} | " + " | ".join(cells)
              + f" | {e['flash_bytes']} | {e['ram_bytes']} |")
        if "form_note" in e:
            notes.append(f"{name}: {e['form_note']}")
        if e.get("protocol_form") is None and "protocol_error" in e:
            notes.append(f"{name}: its protocol image does not fit ({e['protocol_error']}): measured the "
                         f"{e['form']} form")
    for line in notes:
        print(f"note: {line}")


def _print_stages(st: dict, m3: bool) -> None:
    """The product's step by stage, then by stage and FLS (``bench --stages``)."""
    total = sum(r["cycles"] for r in st["stages"])
    print(f"stages of the fixed sparse step (QEMU trace, mean of the first {st['steps']} recorded steps, by "
          f"{st['attributed_by']}; cycles: {st['cycles_are']}; total {total}):")
    for rows, first in ((st["stages"], ("stage",)), (st["by_fls"], ("stage", "FLS"))):
        if not rows:
            continue
        heads = [*first, *(("instructions", "cycles (model)") if m3 else ("cycles",)), "share"]
        print("\n| " + " | ".join(heads) + " |")
        print("|---" * len(heads) + "|")
        for r in rows:
            cells = [r["stage"], *([r["fls"]] if "fls" in r else []),
                     *((r["instructions"], r["cycles"]) if m3 else (r["cycles"],)), f"{100.0 * r['share']:.1f}%"]
            print("| " + " | ".join(str(c) for c in cells) + " |")


# ---------------------------------------------------------------- arguments


def _add_codegen_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--numeric", choices=pipeline.NUMERIC_MODES, default="fixed",
                   help="fixed point (default) or single-precision float")
    p.add_argument("--prefix", default="ctl", help="symbol and file prefix (default ctl)")
    p.add_argument("--headroom", type=float, default=CodegenOptions.headroom,
                   help="factor over the profiled, logged or given range of each signal (default 4)")
    p.add_argument("--profile-from", type=Path, metavar="LOG.csv",
                   help="signal ranges from this log (columns t, y[<channel>], optional r[<channel>]; any "
                        "trace.csv) replayed open loop, not from the plant")
    p.add_argument("--fls-eval", choices=pipeline.FLS_EVALS, default="sparse",
                   help="evaluate only the firing rules (default) or every rule")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_out(p: argparse.ArgumentParser, help: str, **kwargs) -> None:
    """``--out`` and its ``--force`` (:func:`codegen.fileio.output_directory` has the rules)."""
    p.add_argument("--out", help=help, **kwargs)
    p.add_argument("--force", action="store_true",
                   help="write into an --out directory that holds files it3gen did not write (they are kept; "
                        "those of the names it writes are replaced)")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="the design file (TOML)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a config value, e.g. --set plant.params.J=0.02 (TOML value; repeatable)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="it3gen", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("check", help="print the derived design (gains, poles, Pc, Po, the discrete observer, FLS)")
    _add_config(p)
    p.add_argument("--json", action="store_true", help="print the design as JSON")
    p.add_argument("--fls", choices=FLS_KINDS, help="override the kind of every FLS")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("simulate", help="closed-loop float simulation with metrics and plots")
    _add_config(p)
    p.add_argument("--fls", choices=FLS_VARIANTS,
                   help="override the kind of every FLS; bias: one adaptive constant per FLS (ablation)")
    p.add_argument("--controller", choices=CONTROLLERS, default="adaptive",
                   help="linear: Kc and the observer alone, no FLS, compensator or adaptation (ablation)")
    p.add_argument("--duration", type=_positive_float, help="simulated time T in seconds")
    p.add_argument("--seed", type=int, help="seed of the disturbance and of the measurement noise")
    p.add_argument("--freeze-adaptation", action="store_true",
                   help="keep every adaptive quantity at its initial value")
    p.add_argument("--literal-law", action="store_true",
                   help="adapt with the paper's e~^T Po Pi from the true state (simulation only)")
    p.add_argument("--engine", choices=ENGINES, default="python",
                   help="python: the float reference (default); c: the generated step (double) and the plant's "
                        "casadi C in one compiled loop, the same outputs (README, \"Simulation engines\")")
    _add_out(p, "output directory (default out/simulate)", default="out/simulate")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("table1", help="type-1/2/3 comparison in the layout of the paper's Table 1")
    _add_config(p)
    p.add_argument("--duration", type=_positive_float, help="simulated time T in seconds")
    p.add_argument("--seed", type=int, help="seed of the disturbance and of the measurement noise")
    _add_out(p, "also write table1.md and table1.json into this directory")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_table1)

    p = sub.add_parser("ablate", help="the design run as type3, type2, type1, bias, frozen and linear, side by side")
    _add_config(p)
    p.add_argument("--duration", type=_positive_float, help="simulated time T in seconds")
    p.add_argument("--seed", type=int, help="disturbance seed")
    _add_out(p, "output directory (default out/ablate)", default="out/ablate")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_ablate)

    p = sub.add_parser("sweep", help="a grid of float closed loops (--vary x seeds x variants) on dask.distributed")
    _add_config(p)
    p.add_argument("--vary", action="append", metavar="KEY=V1,V2,...",
                   help="a config key and its values, TOML values split on the commas outside brackets and "
                        "quotes, e.g. --vary plant.params.m=1.2,1.5 (repeatable: the grid is the product)")
    p.add_argument("--seeds", type=_positive_int, metavar="N",
                   help="disturbance seeds 0..N-1 per grid point and variant (default: the config's seed)")
    p.add_argument("--variants", metavar="V1,V2,...",
                   help=f"of {', '.join(VARIANTS)} (default {','.join(DEFAULT_VARIANTS)})")
    p.add_argument("--duration", type=_positive_float, help="simulated time T of every run, in seconds")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="a running dask scheduler, e.g. tcp://host:8786 (its workers need it3gen installed)")
    where.add_argument("--workers", type=_positive_int, metavar="N",
                       help="processes of the local cluster (default: this machine's cores)")
    p.add_argument("--connect-timeout", type=_positive_float, default=SweepOptions.connect_timeout, metavar="S",
                   help=f"seconds to reach the scheduler and see a worker (default {SweepOptions.connect_timeout:g})")
    p.add_argument("--classes", nargs="?", const="all", metavar="C1,C2,...",
                   help=f"instead of a grid, the robustness classes ({', '.join(robustness.CLASSES)}; default all) "
                        "built from the config, each scenario against its criterion: classes.md, classes.json")
    p.add_argument("--hold", metavar="P1,P2,...",
                   help="with --classes: plant parameters the mismatch class leaves alone (e.g. a forcing)")
    _add_out(p, "output directory (default out/sweep)", default="out/sweep")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("generate", help="generate the C step function")
    _add_config(p)
    _add_out(p, "output directory (replaced atomically)", required=True)
    p.add_argument("--report", action="store_true", help="print the numeric plan")
    _add_codegen_options(p)
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("verify", help="compile the C on the host and compare it with the float reference")
    _add_config(p)
    p.add_argument("--duration", type=_positive_float, help="simulated time T of the comparison")
    _add_out(p, "output directory (default out/verify)", default="out/verify")
    _add_codegen_options(p)
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("build", help="generate and build the firmware for a target")
    _add_config(p)
    p.add_argument("--target", required=True, choices=("stm32f1", "atmega328p", "host"))
    _add_out(p, "output directory (gen/, build/, build.json)", required=True)
    p.add_argument("--bench", action="store_true", help="build the bench image instead of the protocol image")
    p.add_argument("--app", choices=tuple(APPS), help="build this application instead of the protocol server: "
                                                       "patrol-robot (docs/robot.md), radio-bridge (docs/protocol.md "
                                                       "§10, needs [radio])")
    _add_codegen_options(p)
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("flash", help="write a built image to a board")
    p.add_argument("build_dir", help="the --out directory of it3gen build")
    p.add_argument("--programmer", choices=("st-flash", "openocd", "avrdude"))
    p.add_argument("--port", help="serial port of the AVR bootloader (default /dev/ttyACM0)")
    p.add_argument("--dry-run", action="store_true", help="print the command only")
    p.set_defaults(func=cmd_flash)

    p = sub.add_parser("hil", help="hardware-in-the-loop run: the board controls, the host simulates the plant")
    _add_config(p)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="pyserial URL of a board already flashed (e.g. /dev/ttyUSB0)")
    where.add_argument("--target", choices=tuple(pipeline.HIL_TARGETS), help="start this emulator with a fresh build")
    p.add_argument("--duration", type=_positive_float, help="plant time T in seconds")
    p.add_argument("--realtime", action="store_true", help="the board steps on its own timer")
    p.add_argument("--watchdog", type=_positive_float, default=HilOptions.watchdog,
                   help="realtime: safe output after this many seconds without measurements (default 0.1)")
    p.add_argument("--timeout", type=_positive_float, default=HilOptions.timeout,
                   help="seconds before a board counts as silent")
    p.add_argument("--baud", type=_positive_int,
                   help="the link's baud: the port's (default 1000000), or what to assume for an emulator's")
    p.add_argument("--allow-misses", action="store_true",
                   help="deadline misses, watchdog safe outputs and dropped frames are a warning, not a failure")
    _add_out(p, "output directory (default out/hil)", default="out/hil")
    _add_codegen_options(p)
    p.set_defaults(func=cmd_hil)

    p = sub.add_parser("robot-sim", help="the robot firmware (--app patrol-robot) on the virtual robot (libsimavr)")
    _add_config(p)
    p.add_argument("--duration", type=_positive_float, help="simulated seconds (default: the config's duration)")
    p.add_argument("--fault", action="append", metavar="KIND@SECONDS",
                   help=f"inject a fault ({', '.join(FAULT_OF_KIND)}) at that time; repeatable")
    p.add_argument("--no-plot", action="store_true", help="no PNG plots")
    p.add_argument("--radio-loss", type=float, default=0.0, metavar="P",
                   help="with [radio]: the share of packets and acknowledgements the virtual air loses (0 .. 1)")
    p.add_argument("--radio-delay-us", type=float, default=0.0, metavar="D",
                   help="with [radio]: the air's delay beyond the air time, microseconds")
    p.add_argument("--command", action="append", metavar="CMD",
                   help="with [radio]: a command the monitor sends during the run (it3gen monitor's); repeatable")
    p.add_argument("--no-monitor", action="store_true",
                   help="with [radio]: no monitor of robot-sim's; the bridge's pseudo-terminal is printed for "
                        "`it3gen monitor --port PATH`")
    _add_out(p, "output directory (default out/robot-sim)", default="out/robot-sim")
    _add_codegen_options(p)
    p.set_defaults(func=cmd_robot_sim)

    p = sub.add_parser("monitor", help="the robot's radio link through the radio bridge: telemetry, commands "
                                       "(docs/monitor.md)")
    p.add_argument("--port", required=True, help="pyserial URL of the radio bridge (/dev/ttyUSB0, /dev/pts/N, "
                                                 "socket://host:port)")
    p.add_argument("--baud", type=_positive_int, default=radio_monitor.DEFAULT_BAUD,
                   help=f"the bridge's baud ([radio] bridge_baud, default {radio_monitor.DEFAULT_BAUD})")
    p.add_argument("--duration", type=_positive_float, help="seconds to log (default: until Ctrl-C)")
    p.add_argument("--command", action="append", metavar="CMD",
                   help="start, stop, amplitude=X, param-read, param-write=FILE or commit, sent in the order given "
                        "(repeatable)")
    p.add_argument("--ts", type=_positive_float, default=radio_monitor.DEFAULT_TS,
                   help=f"the robot's period ([robot] ts, default {radio_monitor.DEFAULT_TS:g} s): telemetry.csv's "
                        "t = period x ts")
    p.add_argument("--command-timeout", type=_positive_float, default=radio_monitor.COMMAND_TIMEOUT_S, metavar="S",
                   help=f"seconds a command is repeated (every {radio_monitor.RETRY_S * 1e3:g} ms) before it counts "
                        f"as not acknowledged (default {radio_monitor.COMMAND_TIMEOUT_S:g})")
    p.add_argument("--no-plot", action="store_true", help="no figure: no live window, no monitor.png")
    p.add_argument("--quiet", action="store_true", help="no status line")
    _add_out(p, "output directory (default out/monitor)", default="out/monitor")
    p.set_defaults(func=cmd_monitor)

    p = sub.add_parser("bench", help="step cost on the emulated MCU (fixed, float, dense)")
    _add_config(p)
    p.add_argument("--target", required=True, choices=("stm32f1", "atmega328p"))
    _add_out(p, "output directory (default out/bench)", default="out/bench")
    p.add_argument("--stages", action="store_true",
                   help="also trace the fixed sparse step and break it down by stage (the generated C's stage markers)")
    _add_codegen_options(p)
    p.set_defaults(func=cmd_bench)
    return parser


class _Terminated(Exception):
    """SIGTERM or SIGHUP: unwind like ctrl-C, so that emulators and half-written outputs are cleaned up."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _terminate(signum, frame) -> None:
    raise _Terminated(signum)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    previous = {sig: signal.signal(sig, _terminate) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        with config_file(getattr(args, "config", None)), \
                output_directory(getattr(args, "out", None), args.command, getattr(args, "force", False)):
            return args.func(args)
    except _Terminated as stop:
        print(f"it3gen: stopped by {stop}", file=sys.stderr)
        return 128 + stop.signum
    except ConfigError as err:
        print(f"it3gen: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except (RunFailed, BoardError, EmulatorError) as err:
        return _fail(str(err))
    except KeyboardInterrupt:
        print("it3gen: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:              # the reader went away (`it3gen ... | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
