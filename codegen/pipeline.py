"""The it3gen library: every command as a function with typed options, called by the CLI and the tests.

A design goes from its TOML file (:func:`load`) to the derived gains
(:func:`describe`), a float closed loop (:func:`simulate`, :func:`table1`),
an ablation of its parts (:func:`ablate`), the generated C
(:func:`generate`), its host check (:func:`verify`), a
firmware image (:func:`build`), a closed loop through a board
(:func:`hil`), the step's cost on an emulated MCU (:func:`bench`), a
flashed board (:func:`flash_command`, :func:`flash`) and a grid of closed
loops on a cluster (:func:`sweep`). Each returns what it measured; the CLI
(:mod:`codegen.cli`) only parses arguments and prints.

Failures: :class:`~codegen.errors.ConfigError` (bad input, exit 2),
:class:`~codegen.errors.RunFailed`, ``hil.harness.BoardError`` and
``hil.emulators.EmulatorError`` (a run that failed, exit 1).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import shutil
import subprocess
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .ablation import VARIANTS as ABLATION_VARIANTS, failed_entry, variant_entry
from .compiler import check_compiles
from .config import Config, load_config, model_gains_at_x0
from .controller import CONTROLLERS, FLS_VARIANTS, Controller
from .design import design
from .engine import ENGINES, check_options as check_engine_options, run as run_engine
from .fls import KINDS as FLS_KINDS
from .errors import ConfigError, DoesNotFit, RunFailed, counted
from .fileio import write_directory, write_json
from .ir import Plan
from .logs import read_log
from .lower import DEFAULT_HEADROOM, build_plan
from .paper_table1 import PAPER, differences, paper_example
from .plants import Plant
from .ranges import signal_ranges
from .robot import design_config, is_robot_controller, robot_files
from .render import check_prefix, render
from .robot_sim import RobotSimOptions
from .simulate import (SimResult, build_scenario, config_fls, metrics, record_measurements, rms_rel_diff, run,
                       write_outputs)
from .sweep import SweepOptions, SweepResult, run_sweep

NUMERIC_MODES = ("fixed", "float")
FLS_EVALS = ("sparse", "dense")
HIL_TARGETS = {"qemu-stm32f1": "stm32f1", "qemu-atmega328p": "atmega328p", "host": "host"}
PORT_BAUD = 1_000_000            # a board on --port without --baud: the firmware's default (docs/firmware.md)
BENCH_VARIANTS = {"fixed_sparse": ("fixed", "sparse"), "float_sparse": ("float", "sparse"),
                  "fixed_dense": ("fixed", "dense")}

load = load_config


# ---------------------------------------------------------------- options


@dataclass(frozen=True)
class CodegenOptions:
    """How the C is generated (``--numeric``, ``--prefix``, ``--headroom``, ``--fls-eval``, ``--profile-from``)."""
    numeric: str = "fixed"
    prefix: str = "ctl"
    headroom: float = DEFAULT_HEADROOM
    fls_eval: str = "sparse"
    profile_from: Path | None = None        # a log (codegen.logs) the ranges come from, not the plant
    progress: bool = False

    def __post_init__(self):
        if self.numeric not in NUMERIC_MODES:
            raise ConfigError("--numeric", f"must be one of {', '.join(NUMERIC_MODES)}, got {self.numeric!r}")
        if self.fls_eval not in FLS_EVALS:
            raise ConfigError("--fls-eval", f"must be one of {', '.join(FLS_EVALS)}, got {self.fls_eval!r}")
        check_prefix(self.prefix)
        if not self.headroom > 1.0:
            raise ConfigError("--headroom", f"must be > 1, got {self.headroom:g}")


@dataclass(frozen=True)
class SimulateOptions:
    """A float closed loop (``it3gen simulate``)."""
    fls: str | None = None                  # every FLS of this kind (FLS_VARIANTS) instead of the config's
    duration: float | None = None           # the config's duration by default
    seed: int | None = None                 # the disturbance's and the noise's seed; the config's by default
    freeze_adaptation: bool = False
    literal_law: bool = False               # adapt with the paper's e~^T Po Pi from the true state
    controller: str = "adaptive"            # or "linear": Kc and the observer alone (the ablation)
    progress: bool = False
    engine: str = "python"                  # or "c": the compiled closed loop (codegen.engine)

    def __post_init__(self):
        if self.engine not in ENGINES:
            raise ConfigError("--engine", f"must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.engine == "c":
            check_engine_options(self.literal_law, self.freeze_adaptation, self.controller, self.fls)
        if self.fls is not None and self.fls not in FLS_VARIANTS:
            raise ConfigError("--fls", f"must be one of {', '.join(FLS_VARIANTS)}, got {self.fls!r}")
        if self.controller not in CONTROLLERS:
            raise ConfigError("--controller", f"must be one of {', '.join(CONTROLLERS)}, got {self.controller!r}")
        if self.controller == "linear" and self.fls is not None:
            raise ConfigError("--fls", "the linear controller has no FLS")
        if self.controller == "linear" and self.literal_law:
            raise ConfigError("--literal-law", "the linear controller does not adapt")


@dataclass(frozen=True)
class HilOptions:
    """A closed loop through a board (``it3gen hil``): an emulator started here, or a board on a port."""
    target: str | None = None               # qemu-stm32f1 | qemu-atmega328p | host
    port: str | None = None                 # pyserial URL of a board already flashed
    duration: float | None = None
    realtime: bool = False                  # the board steps on its own timer
    watchdog: float = 0.1                   # realtime: safe output after this long without measurements, s
    timeout: float = 2.0                    # seconds before a board counts as silent
    baud: int | None = None                 # the link: the port's baud, or what to assume for an emulator's

    def __post_init__(self):
        if (self.target is None) == (self.port is None):
            raise ConfigError("--target", "give exactly one of --target and --port")
        if self.target is not None and self.target not in HIL_TARGETS:
            raise ConfigError("--target", f"must be one of {', '.join(HIL_TARGETS)}, got {self.target!r}")


# ---------------------------------------------------------------- design and simulation


def describe(config: Config, fls_kind: str | None = None) -> dict:
    """The derived design (gains, Lyapunov matrices, discrete observer, FLS structure): ``it3gen check``."""
    designs = design(config)
    ctrl = Controller(config, designs, fls_kind)
    plant = None
    if config.plant is not None:
        pc = config.plant
        plant = Plant(pc.model, pc.dynamics, list(pc.channels), pc.params, pc.initial_state, config.ts,
                      pc.substeps, pc.disturbance, pc.noise).describe()
    gains_x0 = model_gains_at_x0(config.plant) if config.plant is not None else None
    channels = []
    for c, (ch, des) in enumerate(zip(config.channels, designs)):
        model_gains = {} if gains_x0 is None else {"model_a_x0": gains_x0[c][0], "model_b_x0": gains_x0[c][1]}
        channels.append({
            "name": ch.name, "order": ch.order, "output": ch.output, "input": ch.input,
            "Kc": _matrix(des.Kc), "Lo": _matrix(des.Lo), "Qc": _matrix(des.Qc), "Qo": _matrix(des.Qo),
            "Pc": _matrix(des.Pc), "Po": _matrix(des.Po),
            "controller_poles": _poles(des.controller_poles), "observer_poles": _poles(des.observer_poles),
            "observer_Ad": _matrix(des.Ad), "observer_Bd": _matrix(des.Bd),
            "surrogate_gain": des.surrogate_gain, "b": ch.b, "b_sign": ch.b_sign, "b_min": ch.b_min,
            "u_limit": list(ch.u_range), **model_gains,
            "adaptation": _adaptation(ch, des),
        })
    fls = []
    for ch, fa, fb in zip(config.channels, ctrl.fls_a, ctrl.fls_b):
        for approx in (a for a in (fa, fb) if a is not None):
            f = approx.fls
            fls.append({
                "channel": ch.name, "function": approx.cfg.function, "kind": f.kind,
                "inputs": [{"signal": i.label, "scale": i.scale} for i in approx.inputs],
                "sets": list(f.n_sets), "rules": f.n_rules, "parameters": f.n_params,
                "max_active_rules": min(2 ** f.n_inputs, f.n_rules),
                "centers": [list(map(float, c)) for c in f.centers],
                "lower_width": [list(map(float, w)) for w in f.lower_width],
                "upper_width": [list(map(float, w)) for w in f.upper_width],
                "theta0": approx.cfg.theta0, "theta_range": list(approx.cfg.theta_range),
            })
    return {"source": config.source, "ts": config.ts, "duration": config.duration,
            "plant": plant, "channels": channels, "fls": fls}


def _adaptation(ch, des) -> dict:
    """The law, the rates the controller uses (``auto``: the names of those from the design), the dead zone."""
    ad, rates = ch.adaptation, des.rates
    names = ("gamma_theta_a", "gamma_theta_b", "gamma_Ja", "gamma_Jb", "gamma_delta")
    return {"law": ad.law, **{name: getattr(rates, name) for name in names},
            "auto": [name for name in names if getattr(ad, name) is None],
            "crossover": rates.crossover, "Hp0": des.Hp0,
            "dead_zone": rates.dead_zone_s / des.surrogate_gain}


def _matrix(a: np.ndarray) -> list:
    return np.round(np.asarray(a, dtype=float), 10).tolist()


def _poles(values: list[complex]) -> list:
    """Poles as numbers, a conjugate pair once as [re, im] with im > 0 (design.py keeps repeated roots exact)."""
    out = []
    for v in values:
        if v.imag == 0:
            out.append(float(f"{v.real:.10g}"))
        elif v.imag > 0:
            out.append([float(f"{v.real:.10g}"), float(f"{v.imag:.10g}")])
    return out


def simulate(config: Config, out: Path | None = None, options: SimulateOptions = SimulateOptions(),
             plots: bool = True) -> SimResult:
    """A float closed loop against the plant; metrics.json, trace.csv and the plots in ``out``.

    ``options.engine`` "c" runs it compiled (:mod:`codegen.engine`): the same outputs, its figures
    equal to the Python engine's to rounding.

    A diverging run returns with ``result.diverged`` set and its partial trace written; a lost one
    (``metrics(result)["lost"]``, :func:`codegen.simulate.lost_channels`) with its whole trace.
    """
    scenario = build_scenario(config, options.fls, options.duration, options.seed, options.freeze_adaptation,
                              options.controller)
    if options.engine == "c":
        result = run_engine(scenario)
    else:
        result = run(scenario, progress=options.progress, literal_law=options.literal_law)
    if out is not None:
        write_outputs(result, Path(out), plots=plots)
    return result


def table1(config: Config, duration: float | None = None, seed: int | None = None,
           progress: bool = False) -> tuple[str, dict]:
    """Type-1, type-2 and type-3 side by side in the layout of the paper's Table 1 (markdown), and the metrics.

    For the paper's Examples 3 and 4 the printed figures stand beside ours, and a list below says how the
    setups differ (:mod:`codegen.paper_table1`).
    """
    runs = {kind: run(build_scenario(config, kind, duration, seed), progress=progress) for kind in FLS_KINDS}
    results = {kind: metrics(result) for kind, result in runs.items()}
    first = results["type3"]
    names = first["outputs"]
    channels = config.channels
    rows = [(f"sqrt(sum e_{ch.name}^2)", ("e", ch.output), lambda m, i=i: m["sqrt_sum_e2"][i])
            for i, ch in enumerate(channels)]
    for i, ch in enumerate(channels):
        rows += [(f"sqrt(sum (x_{ch.name},{j + 1} - x̂)^2)", ("xtilde", ch.output, j),
                  lambda m, i=i, j=j: m["sqrt_sum_xtilde2"][i][j]) for j in range(ch.order)]
    rows += [(f"sqrt(sum u_{ch.name}^2)", ("u", ch.input), lambda m, i=i: m["sqrt_sum_u2"][i])
             for i, ch in enumerate(channels)]
    paper = paper_example(config)
    columns = [k.replace("type", "Type-") for k in FLS_KINDS]
    if paper is not None:
        columns += [f"paper {c}" for c in columns]
    lines = [f"Table 1 for {config.source}: T = {first['T']:g} s, ts = {first['ts']:g} s", "",
             "| | " + " | ".join(columns) + " |", "|---|" + "---|" * len(columns)]
    for label, key, get in rows:
        cells = [f"{get(results[k]):.5g}" for k in FLS_KINDS]
        if paper is not None:
            cells += list(paper.figures[key][0]) if key in paper.figures else [""] * len(FLS_KINDS)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    approximators = runs["type3"].scenario.controller.fls_a + runs["type3"].scenario.controller.fls_b
    sets = ", ".join(str(p) for p in sorted({p for a in approximators if a is not None for p in a.fls.n_sets}))
    mfs = [sets for _ in FLS_KINDS] + ([str(n) for n in paper.mfs] if paper is not None else [])
    lines.append("| No. of MFs per input | " + " | ".join(mfs) + " |")
    if paper is None:
        lines += ["", "the paper's Table 1 has figures for its Examples 3 (two_link_manipulator) and 4 "
                      "(inverted_pendulums) only"]
    else:
        lines += ["", f"paper: {PAPER}, Table 1 (headed \"Example 5\"), its Example {paper.number} columns as "
                      "printed (lines 486-498). How the setups differ:"]
        lines += [f"- {line}" for line in differences(config, paper, first["T"], sets,
                                                      runs["type3"].scenario.plant.x0.tolist())]
    diverged = [k for k in FLS_KINDS if "diverged" in results[k]]
    if diverged:
        lines.append("")
        lines.append(f"diverged: {', '.join(diverged)} (figures cover the run up to divergence)")
    lost = [f"{k} ({', '.join(name for name, entry in zip(names, results[k]['lost']) if entry)})"
            for k in FLS_KINDS if k not in diverged and any(results[k]["lost"])]
    if lost:
        lines.append("")
        lines.append(f"lost: {', '.join(lost)} (tail error above the reference or growing, docs/design.md)")
    return "\n".join(lines), results


def ablate(config: Config, out: Path | None = None, duration: float | None = None, seed: int | None = None,
           progress: bool = False) -> dict:
    """Does the fuzzy part earn its place? The config run as every variant of :data:`codegen.ablation.VARIANTS`
    (the same plant, references and seed); ablate.json and ablate.png in ``out``.

    A diverging or lost variant is an entry saying so, with its figures; one that cannot be built or
    run (a type-1 rebuild that no longer covers its inputs, a failed run) an entry with status
    "failed" and the error. What the config itself gets wrong raises ConfigError.
    """
    from .plots import ablation_figure, save_png
    base = build_scenario(config, duration=duration, seed=seed)   # the config's own errors, before any variant's
    entries = {}
    for name, variant in ABLATION_VARIANTS.items():
        try:
            result = run(build_scenario(config, duration=duration, seed=seed, **variant.options),
                         progress=progress, label=f"ablate {name}")
        except (ConfigError, RunFailed) as err:
            entries[name] = failed_entry(variant, err)
        else:
            entries[name] = variant_entry(variant, result)
    summary = {"source": config.source, "fls": config_fls(config), "T": base.n_steps * config.ts, "ts": config.ts,
               "seed": base.seed, "outputs": [ch.name for ch in config.channels], "variants": entries}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "ablate.json", summary)
        save_png(ablation_figure(summary), out / "ablate.png")
    return summary


# ---------------------------------------------------------------- generated C


@dataclass(frozen=True)
class Generated:
    """What :func:`generate` wrote."""
    out: Path
    plan: Plan
    layout: dict                            # layout.json: the C's interface for host harnesses
    files: tuple[str, ...]
    robot: dict | None = None               # the on-board reference's report when robot files were written


def generate(config: Config, out: Path, options: CodegenOptions = CodegenOptions(),
             extra_files: Callable[[dict], dict[str, str]] | None = None, robot: bool = True) -> Generated:
    """Plan, render, compile-check and write the C of a design into ``out`` (replaced atomically).

    The formats come from the log ``options.profile_from`` replayed open loop,
    else from the design's own scenario against its plant (its full duration,
    never a shorter run, so the C does not depend on ``--duration``; that run
    is cached), with the config's ``[channel.ranges]`` over either
    (:mod:`codegen.ranges`). The controller's C must compile with the strict
    flags (:func:`codegen.compiler.check_compiles`), else RunFailed with gcc's
    message and ``out`` untouched. ``extra_files(layout)`` adds files (the
    firmware glue) to the same atomic write. A controller that is the robot's
    (the config has ``[robot]``, fixed point at its ts: :func:`codegen.robot.is_robot_controller`)
    comes with robot_config.h and robot_tables.c (:func:`codegen.robot.robot_files`) unless ``robot`` is
    False (a firmware image other than the robot application's).
    """
    controller = Controller(config, design(config))
    ranges = signal_ranges(config, controller, options.profile_from, options.progress)
    plan = build_plan(controller, ranges, options.prefix, options.numeric, options.headroom, options.fls_eval)
    files = render(plan)
    check_compiles(files, f"{plan.prefix}_controller.c")
    layout = json.loads(files["layout.json"])
    robot_report = None
    if robot and is_robot_controller(config, layout):
        robot, robot_report = robot_files(config, layout)
        files.update(robot)
    if extra_files is not None:
        files.update(extra_files(layout))
    write_directory(files, Path(out))
    return Generated(Path(out), plan, layout, tuple(files), robot_report)


def verify(config: Config, out: Path, options: CodegenOptions = CodegenOptions(),
           duration: float | None = None) -> dict:
    """Generate the C into ``out/generated``, compile it on the host and compare it with the float
    reference: open loop on the log ``options.profile_from`` (all of it), else on the float closed loop
    over ``duration``; closed loop against the plant over ``duration`` when the config has one (else
    skipped, and verify.json says so). verify.json and the plots in ``out``."""
    from .verify import verify as compare
    if config.plant is None and options.profile_from is None:
        raise ConfigError("plant", "verify compares the C with the float reference against the plant or on a "
                                   "log: the config has no [plant]; give --profile-from LOG.csv")
    generated = generate(config, Path(out) / "generated", options)
    log = None if options.profile_from is None else read_log(options.profile_from, config)
    scenario = None if config.plant is None else build_scenario(config, duration=duration)
    return compare(config, generated.out, Path(out), generated.layout, scenario, log, progress=options.progress)


# ---------------------------------------------------------------- firmware


def build(config: Config, out: Path, target: str, options: CodegenOptions = CodegenOptions(),
          bench: bool = False, recorded: list | None = None, drawn: list | None = None,
          bench_steps: int | None = None, small_code: bool | None = None, app: str | None = None) -> dict:
    """Generate and build a firmware image into ``out/gen`` and ``out/build``; build.json says what was built.

    ``app`` (a :data:`codegen.firmware.APPS` name) builds that application instead of the protocol
    server: for ``patrol-robot`` the controller designed at the robot's period ``[robot] ts``
    (:func:`codegen.robot.design_config`) with ``robot_config.h`` and ``robot_tables.c`` beside it
    (docs/robot.md); build.json then has the reference table's report.

    A bench image replays measurements: ``bench_steps`` (default
    :data:`codegen.firmware.BENCH_STEPS`) evenly spaced of ``recorded`` (per
    step ``(y, refs)``), else of :func:`bench_measurements`, then ``drawn``
    (:func:`codegen.firmware.random_measurements`) if given. An AVR image
    whose fast form overflows the flash is rebuilt with the products not
    inlined (``<P>_SMALL_CODE``; ``small_code`` True or False: that form
    only), and a protocol image (on any target) that then overflows the RAM
    without the PARAM_WRITE staging buffer (``IT3_NO_PARAM_WRITE``: the board
    takes no parameter image). Raises DoesNotFit when the image exceeds the
    target.
    """
    from .firmware import (APP_TARGETS, BENCH_STEPS, TARGETS, bench_inputs, check_fit, glue_files, input_values,
                           make, sizes, stack_reserve, step_stack)
    out = Path(out)
    if target not in TARGETS:
        raise ConfigError("--target", f"must be one of {', '.join(TARGETS)}, got {target!r}")
    spec = TARGETS[target]
    if app is not None:
        if app not in APP_TARGETS:
            raise ConfigError("--app", f"must be one of {', '.join(APP_TARGETS)}, got {app!r}")
        if target not in APP_TARGETS[app]:
            raise ConfigError("--target", f"--app {app} runs on {' or '.join(APP_TARGETS[app])}, not {target}")
        if bench:
            raise ConfigError("--bench", f"--app {app} has no bench image: bench the controller without --app")
        if app == "radio-bridge":
            return build_radio_bridge(config, out, target)
        if options.numeric != "fixed":
            raise ConfigError("--numeric", f"--app {app} runs the fixed-point controller (its drivers are integer)")
        if config.robot is None:
            raise ConfigError("robot", f"--app {app} needs the config's [robot] section (docs/robot.md)")
        config = design_config(config)
    if bench and recorded is None:
        recorded = bench_measurements(config, options)
    steps = {"recorded": min(BENCH_STEPS if bench_steps is None else bench_steps, len(recorded)),
             "random": len(drawn or ())} if bench else None
    def firmware_files(lay: dict) -> dict[str, str]:
        return glue_files(lay, bench_inputs(recorded, lay, steps["recorded"])
                          + [input_values(lay, *m) for m in drawn or ()] if bench else None)

    generated = generate(config, out / "gen", options, extra_files=firmware_files, robot=app is not None)
    layout = generated.layout
    reference = generated.robot                    # the app's robot_config.h and tables came with the C

    def build_with(defines: tuple[str, ...]) -> tuple[Path, dict]:
        elf = make(out / "gen", out / "build", spec, bench, defines, app)
        size = sizes(elf, spec)
        size["stack_bytes"] = stack_reserve(spec, step_stack(out / "build", layout["prefix"]))
        return elf, size

    small = f"{layout['prefix'].upper()}_SMALL_CODE"     # products not inlined (docs/fixed-point.md)
    candidates = {None: [()] + ([(small,)] if spec.small_code_fallback else []), False: [()],
                  True: [(small,)]}[small_code]
    if not bench and app is None:                  # on any target: no RAM for a second copy of the parameters
        candidates += [defines + ("IT3_NO_PARAM_WRITE",) for defines in candidates]
    for defines in candidates:                     # the first that fits; the last one's error else
        last = defines == candidates[-1]
        try:
            elf, size = build_with(defines)
        except DoesNotFit:
            if last:
                raise
            continue
        if last or (size["flash_bytes"] <= spec.flash_bytes
                    and size["ram_bytes"] + size["stack_bytes"] <= spec.ram_bytes):
            break
    param_write = "IT3_NO_PARAM_WRITE" not in defines
    image = {"target": target, "elf": str(elf), "flash_bytes": size["flash_bytes"], "ram_bytes": size["ram_bytes"],
             "flash_limit": spec.flash_bytes, "ram_limit": spec.ram_bytes, "stack_reserve": size["stack_bytes"],
             "numeric": layout["numeric"], "fls_eval": layout["fls_eval"], "prefix": layout["prefix"],
             "bench": bench, "bench_steps": steps, "small_code": small in defines,
             "param_write": param_write and app is None, "app": app, "ts": config.ts}
    if reference is not None:
        image["reference"] = reference
    write_json(out / "build.json", image)
    check_fit(spec, size)
    return {**image, "gen": str(out / "gen"), "layout": layout}


def build_radio_bridge(config: Config, out: Path, target: str) -> dict:
    """The radio bridge's image (firmware/apps/radio_bridge/, docs/protocol.md §10): no controller; ``out/gen``
    holds radio_config.h from the config's [radio], the UART runs at its bridge_baud. build.json as
    :func:`build`'s, with ``radio`` (the link's settings) instead of the controller's fields."""
    from .firmware import TARGETS, check_fit, make, sizes, stack_reserve
    from .radio import radio_config_h
    if config.radio is None:
        raise ConfigError("radio", "--app radio-bridge needs the config's [radio] table (the NRF24L01 link, "
                                   "docs/protocol.md §10)")
    spec, out = TARGETS[target], Path(out)
    radio = config.radio
    write_directory({"radio_config.h": radio_config_h(radio)}, out / "gen")
    elf = make(out / "gen", out / "build", spec, app="radio-bridge", baud=radio.bridge_baud)
    size = sizes(elf, spec)
    size["stack_bytes"] = stack_reserve(spec, 0)      # the loop's own frames: no controller step on top
    image = {"target": target, "elf": str(elf), "flash_bytes": size["flash_bytes"], "ram_bytes": size["ram_bytes"],
             "flash_limit": spec.flash_bytes, "ram_limit": spec.ram_bytes, "stack_reserve": size["stack_bytes"],
             "app": "radio-bridge", "bench": False,
             "radio": {"channel": radio.channel, "address": radio.address.hex().upper(), "data_rate": radio.data_rate,
                       "power": radio.power, "retransmits": radio.retransmits,
                       "retry_delay_us": radio.retry_delay_us, "irq": radio.irq, "bridge_baud": radio.bridge_baud}}
    write_json(out / "build.json", image)
    check_fit(spec, size)
    return {**image, "gen": str(out / "gen")}


def bench_measurements(config: Config, options: CodegenOptions) -> list:
    """What a bench image replays: the log ``options.profile_from``, else the float closed loop against the plant."""
    if options.profile_from is not None:
        return read_log(options.profile_from, config).measurements()
    if config.plant is None:
        raise ConfigError("plant", "a bench image replays the measurements of the plant or of a log: the config "
                                   "has no [plant]; give --profile-from LOG.csv")
    return record_measurements(build_scenario(config))[1]


def flash_command(build_dir: Path, programmer: str | None = None, port: str | None = None) -> list[str]:
    """The command that writes the image of ``it3gen build --out build_dir`` to a board."""
    from .firmware import flash_command as command
    build_json = Path(build_dir) / "build.json"
    try:
        image = json.loads(build_json.read_text())
    except (OSError, ValueError):
        raise ConfigError("", f"no build here: run it3gen build --out {build_dir} first", str(build_json)) from None
    return command(image["target"], Path(image["elf"]).parent, programmer, port)


def flash(command: list[str]) -> None:
    """Run a flash command (:func:`flash_command`)."""
    if shutil.which(command[0]) is None:
        raise RunFailed(f"{command[0]} is not installed")
    if subprocess.run(command).returncode:
        raise RunFailed(f"{command[0]} failed")


# ---------------------------------------------------------------- the robot application


def robot_sim(config: Config, out: Path, options: RobotSimOptions, codegen: CodegenOptions = CodegenOptions()) -> dict:
    """Build the patrol robot's firmware for the ATmega328P into ``out/firmware`` and run it on the virtual
    robot (:mod:`codegen.robot_sim`); robot.json, trace.csv, telemetry.csv and plots in ``out``."""
    from .robot_sim import robot_sim as run_robot
    if config.robot is None:
        raise ConfigError("robot", "robot-sim runs the robot application: the config has no [robot] section "
                                   "(docs/robot.md)")
    if config.plant is None:
        raise ConfigError("plant", "robot-sim simulates the robot's body with the config's plant: the config has none")
    if codegen.numeric != "fixed":
        raise ConfigError("--numeric", "robot-sim runs the robot's fixed-point firmware")
    if config.radio is None and (options.radio_loss or options.radio_delay_us or options.commands):
        option = "--command" if options.commands else "--radio-loss" if options.radio_loss else "--radio-delay-us"
        raise ConfigError(option, "the config has no [radio] table: the robot runs without its radio (docs/radio.md)")
    from hil.monitor import parse_command
    if options.commands and not options.monitor:
        raise ConfigError("--command", "robot-sim's monitor sends the commands: not with --no-monitor")
    for text in options.commands:
        try:
            parse_command(text)
        except ValueError as err:
            raise ConfigError("--command", str(err)) from None
    image = build(config, Path(out) / "firmware", "atmega328p", codegen, app="patrol-robot")
    bridge = None if config.radio is None else build(config, Path(out) / "bridge", "atmega328p", codegen,
                                                     app="radio-bridge")
    return run_robot(design_config(config), Path(out), image, options, bridge)


# ---------------------------------------------------------------- boards in the loop


@dataclass
class HilRun:
    """A closed loop through a board: the run, its summary (hil.json) and the float loop it is held to."""
    result: SimResult
    summary: dict
    reference: SimResult = field(repr=False)


def hil(config: Config, out: Path, hil_options: HilOptions, options: CodegenOptions = CodegenOptions()) -> HilRun:
    """The board controls, the host simulates the plant; hil.json, trace, plots and serial.log in ``out``.

    With ``target``, the firmware is built and started in its emulator here;
    with ``port``, the board there must already run this design.
    """
    from hil import emulators
    from hil.harness import Board, BoardError, realtime_baud
    from hil.protocol import REVISION, Mode

    from .board import BoardController
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = build_scenario(config, duration=hil_options.duration)
    if hil_options.target:
        image = build(config, out / "firmware", HIL_TARGETS[hil_options.target], options)
        layout, elf = image["layout"], image["elf"]
    else:
        layout, elf = generate(config, out / "firmware" / "gen", options).layout, None
    n_ch = len(layout["channels"])
    expected = 4 * (n_ch + layout["n_ref"])
    link_baud = hil_options.baud or (emulators.LINK_BAUD[hil_options.target] if hil_options.target else PORT_BAUD)
    needed_baud = realtime_baud(expected, 4 * n_ch, config.ts) if hil_options.realtime else 0
    if needed_baud > link_baud:
        where = f"the link of {hil_options.target}" if hil_options.target and not hil_options.baud else "the link"
        raise ConfigError("--realtime", f"ts = {1e3 * config.ts:g} ms needs a link of at least {needed_baud} baud "
                                        f"(one MEAS and one CTRL a period, 10 bits a byte); {where} carries "
                                        f"{link_baud} baud: run lockstep, or use a board at {needed_baud} baud "
                                        f"or more (--port, --baud)")
    reference = run(scenario, progress=False)
    if hil_options.target == "qemu-stm32f1":
        link = emulators.qemu_stm32f1(elf, icount=not hil_options.realtime, log_dir=out)
    elif hil_options.target == "qemu-atmega328p":
        link = emulators.qemu_atmega328p(elf, log_dir=out)
    elif hil_options.target == "host":
        link = emulators.host_pty(elf, log_dir=out)
    else:
        link = contextlib.nullcontext(types.SimpleNamespace(url=hil_options.port))
    with link as emu, Board(emu.url, timeout_s=hil_options.timeout, log_path=out / "serial.log",
                            baudrate=link_baud) as board:
        info = board.connect()
        if info.protocol_version != REVISION:
            raise BoardError(f"the board speaks protocol revision {info.protocol_version}, this host "
                             f"revision {REVISION}: build and flash the firmware again")
        if info.input_bytes != expected or info.prefix != layout["prefix"]:
            raise BoardError(f"the board runs {info.prefix!r} with {info.input_bytes}-byte inputs, "
                             f"this design is {layout['prefix']!r} with {expected}")
        board.stop()             # a board left running refuses START
        board.reset()
        timeout_periods = max(1, int(round(hil_options.watchdog / config.ts))) if hil_options.realtime else 0
        board.start(Mode.REALTIME if hil_options.realtime else Mode.LOCKSTEP, timeout_periods)
        ctrl = BoardController(board, layout, realtime=hil_options.realtime)
        result = run(dataclasses.replace(scenario, controller=ctrl), progress=options.progress, label="hil")
        with contextlib.suppress(BoardError):
            board.stop()
        stats, decoder = board.stats, board.decoder
    write_outputs(result, out)
    diags = ctrl.diagnostics
    cycles = sorted(d.step_cycles for d in diags) or [0]
    summary = {
        "target": hil_options.target or hil_options.port, "mode": "realtime" if hil_options.realtime else "lockstep",
        "numeric": layout["numeric"], "T": result.steps * config.ts, "ts": config.ts,
        "frames": stats.frames_received, "frames_sent": stats.frames_sent,
        "crc_errors": decoder.crc_errors, "framing_errors": decoder.framing_errors,
        "board_rx_errors": diags[-1].rx_errors if diags else 0,
        "timeouts": stats.timeouts, "retries": stats.retries,
        "max_latency_ms": 1e3 * max(stats.latencies_s, default=0.0),
        "median_latency_ms": 1e3 * float(np.median(stats.latencies_s)) if stats.latencies_s else 0.0,
        "closed_loop_rms_rel_diff": rms_rel_diff(reference, result),
        "deadline_misses": ctrl.deadline_misses, "stale_frames": ctrl.stale_frames, "stale_meas": ctrl.stale_meas,
        "watchdog_safe_outputs": ctrl.watchdog_safe_outputs, "link_baud": link_baud, "needed_baud": needed_baud,
        "overflow_count": diags[-1].overflow_count if diags else 0,
        "faults": functools.reduce(lambda acc, d: acc | d.faults, diags, 0),
        "step_cycles_median": cycles[len(cycles) // 2], "step_cycles_max": cycles[-1],
        "metrics": metrics(result), "reference_metrics": metrics(reference),
    }
    write_json(out / "hil.json", summary)
    return HilRun(result, summary, reference)


def hil_misses(s: dict) -> str | None:
    """What of a HIL run's timing and link went wrong, as one phrase; None if nothing did."""
    counts = [(s["deadline_misses"], "deadline miss", "deadline misses"),
              (s["watchdog_safe_outputs"], "watchdog safe output"),
              (s["stale_meas"], "stale measurement frame dropped by the board",
               "stale measurement frames dropped by the board"),
              (s["stale_frames"], "late control frame dropped by the host",
               "late control frames dropped by the host"),
              (s["board_rx_errors"], "bad frame dropped by the board", "bad frames dropped by the board"),
              (s["crc_errors"] + s["framing_errors"], "bad frame dropped by the host",
               "bad frames dropped by the host")]
    named = [counted(*c) for c in counts if c[0]]
    return f"had {', '.join(named)}" if named else None


def bench(config: Config, out: Path, target: str, options: CodegenOptions = CodegenOptions(),
          on_variant: Callable[[str, dict], None] | None = None, stages: bool = False) -> dict:
    """Cost of one step on the emulated MCU, fixed beside float and sparse beside dense; bench.json in ``out``.

    Each variant's bench images replay the same measurements (:func:`bench_measurements`), then
    the same inputs drawn over the plan's ranges (:func:`codegen.firmware.random_measurements`,
    their own median and max: ``random_*``), in the form (fast or small code) the variant's
    protocol image is built in (:func:`bench_images`; ``form``, ``steps``, ``random_steps`` per
    variant); ``on_variant(name, entry)`` is called as each finishes. The product (the
    fixed-point sparse protocol image) gives flash, RAM and stack; the period load is its worst
    step (the max over both tables) plus what the interrupts take in a period
    (:func:`hil.cost.interrupt_load`). On the stm32f1 every variant's bench images are also
    traced (:func:`hil.cost.trace_m3_steps`): exact instructions and a cycle model per step
    (up to :data:`M3_TRACE_LIMIT` instructions in all; beyond, ``trace_note`` says so).
    ``stages``: where the product's first :data:`STAGE_STEPS` recorded steps go, by stage
    (:func:`hil.cost.trace_stages`).
    """
    from hil.bench import UNITS, run_bench_image, summarize
    from hil.cost import interrupt_load, isr_cycles, trace_m3_steps, trace_stages
    from hil.emulators import EmulatorError

    from .firmware import TARGETS, random_measurements
    if target not in UNITS:
        raise ConfigError("--target", f"must be one of {', '.join(UNITS)}, got {target!r}")
    out = Path(out)
    spec = TARGETS[target]
    recorded = bench_measurements(config, options)
    drawn = random_measurements(fixed_plan(config, options))
    results, product = {}, None
    for name, (numeric, fls_eval) in BENCH_VARIANTS.items():
        entry: dict = {"numeric": numeric, "fls_eval": fls_eval}
        opts = dataclasses.replace(options, numeric=numeric, fls_eval=fls_eval)
        small = False
        if name == "fixed_sparse" or spec.small_code_fallback:       # the form the protocol image runs
            try:
                protocol = build(config, out / ("firmware" if name == "fixed_sparse" else f"{name}/firmware"),
                                 target, opts)
                small = protocol["small_code"]
                entry["protocol_form"] = FORMS[small]
                if name == "fixed_sparse":
                    product = protocol
            except (DoesNotFit, RunFailed) as err:
                entry.update(protocol_form=None, protocol_error=getattr(err, "message", str(err)))
        try:
            images, note = bench_images(config, out / name, target, opts, recorded, drawn, small)
            n_recorded = sum(im["bench_steps"]["recorded"] for im in images)
            elfs = [Path(im["elf"]) for im in images]
            counts = [c for elf in elfs for c in run_bench_image(elf, target)]
            entry.update(summarize(counts, n_recorded))
            entry.update(form=FORMS[images[0]["small_code"]], images=len(images), flash_bytes=images[0]["flash_bytes"],
                         ram_bytes=images[0]["ram_bytes"], fits=True, **({"form_note": note} if note else {}))
            if target == "stm32f1" and sum(counts) > M3_TRACE_LIMIT:
                entry["trace_note"] = (f"not traced: {sum(counts):,} instructions in all, over the trace's limit of "
                                       f"{M3_TRACE_LIMIT:,} (QEMU -singlestep: ~7 us an instruction)")
            elif target == "stm32f1":
                timeout = max(300.0, 2e-5 * sum(counts))
                traced = [trace_m3_steps(elf, f"{images[0]['prefix']}_step", timeout) for elf in elfs]
                entry.update(summarize([n for exact, _ in traced for n in exact], n_recorded, "instructions"))
                entry.update(summarize([c for _, model in traced for c in model], n_recorded, "cycles_model"))
            if stages and name == "fixed_sparse":
                entry["stages"] = trace_stages(elfs[0], target, images[0]["prefix"], STAGE_STEPS,
                                               Path(images[0]["gen"]) / f"{images[0]['prefix']}_controller.c")
        except DoesNotFit as err:            # say so, measure the rest
            entry.update(fits=False, reason=err.message)
        except (RunFailed, EmulatorError) as err:
            entry.update(fits=False, error=str(err))
        results[name] = entry
        if on_variant is not None:
            on_variant(name, entry)
    main = results["fixed_sparse"]
    if product is not None:
        main.update(image_flash_bytes=product["flash_bytes"], image_ram_bytes=product["ram_bytes"],
                    image_stack_bytes=product["stack_reserve"])
    else:
        main.update(fits=False, reason=main["protocol_error"])
    ts_cycles = spec.clock_hz * config.ts
    interrupts = None
    if product is not None:
        meas_bytes = meas_wire_bytes(4 * (len(product["layout"]["channels"]) + product["layout"]["n_ref"]))
        interrupts = interrupt_load(isr_cycles(Path(product["elf"]), target), target, ts_cycles, meas_bytes)
    summary = {"target": target, "unit": UNITS[target], "ts": config.ts, "clock_hz": spec.clock_hz,
               "ram_bytes": main.get("image_ram_bytes"), "flash_bytes": main.get("image_flash_bytes"),
               "stack_bytes": main.get("image_stack_bytes"), "fits": main["fits"], "form": main.get("form"),
               **load_summary(main, interrupts, ts_cycles), "variants": results}
    if "stages" in main:
        summary["stages"] = main["stages"]
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "bench.json", summary)
    return summary


STAGE_STEPS = 50                 # recorded steps ``bench --stages`` traces (QEMU, one instruction per block)
M3_TRACE_LIMIT = 40_000_000      # instructions (all steps of a variant) bench traces on the stm32f1: ~5 min
FORMS = {False: "fast", True: "small code"}


def bench_images(config: Config, out: Path, target: str, options: CodegenOptions, recorded: list, drawn: list,
                 small_code: bool) -> tuple[list[dict], str | None]:
    """The bench images of one variant in the form ``small_code`` (:func:`build`), and a note when they had to
    be of the other form: both tables in one image in ``out``; else the recorded table and the drawn one as
    two images (``out/recorded``, ``out/random``), each halved until the form fits, down to
    :data:`codegen.firmware.MIN_BENCH_STEPS` steps; else, on a target with the small-code fallback, the
    same in the small-code form. Raises DoesNotFit when no image fits."""
    from .firmware import BENCH_STEPS, MIN_BENCH_STEPS, TARGETS

    def image(where: Path, steps: int, n_drawn: int, small: bool) -> dict:
        return build(config, where, target, options, bench=True, recorded=recorded, drawn=drawn[:n_drawn],
                     bench_steps=steps, small_code=small)

    def ladder(small: bool) -> list[dict]:
        try:
            return [image(out, BENCH_STEPS, len(drawn), small)]
        except DoesNotFit:
            image(out, MIN_BENCH_STEPS, 0, small)        # the smallest table: else the tables are not the cause
        steps = BENCH_STEPS
        while True:
            try:
                images = [image(out / "recorded", steps, 0, small), image(out / "random", 0, steps, small)]
                for stale in ("gen", "build"):            # of the one image that did not fit
                    shutil.rmtree(out / stale, ignore_errors=True)
                (out / "build.json").unlink(missing_ok=True)
                return images
            except DoesNotFit:
                if steps // 2 < MIN_BENCH_STEPS:
                    raise
                steps //= 2

    try:
        return ladder(small_code), None
    except DoesNotFit:
        if small_code or not TARGETS[target].small_code_fallback:
            raise
    return ladder(True), (f"the fast form does not fit even with {MIN_BENCH_STEPS}-step tables: "
                          f"measured the small-code form")


_MODEL_KEYS = ("instructions_median", "instructions_max", "random_instructions_max", "cycles_model_median",
               "cycles_model_max", "random_cycles_model_max")


def load_summary(main: dict, interrupts: dict | None, period_cycles: float) -> dict:
    """The product's figures in bench.json and its period load: the worst step (the max over the recorded and
    the drawn inputs) plus the interrupts of one period (``interrupts["cycles_per_period"]``), over the period
    in CPU cycles; with the traced cycle model too when ``main`` has one (``period_load_model``)."""
    irq = interrupts["cycles_per_period"] if interrupts else 0

    def load(*keys):
        worst = max((main.get(k) or 0 for k in keys), default=0)
        return (worst or None), ((worst + irq) / period_cycles if worst else None)

    worst, share = load("cycles_per_step_max", "random_max")
    out = {**{k: main.get(k) for k in ("cycles_per_step_median", "cycles_per_step_max", "random_median",
                                       "random_max")},
           "period_budget": period_cycles, "step_worst": worst, "interrupts": interrupts, "period_load": share}
    if main.get("cycles_model_max"):
        out.update({k: main.get(k) for k in _MODEL_KEYS})
        out["cycles_model_note"] = ("model: Cortex-M3 TRM timings of the traced instructions, 2 flash wait "
                                    "states at 72 MHz (docs/firmware.md)")
        out["cycles_model_worst"], out["period_load_model"] = load("cycles_model_max", "random_cycles_model_max")
    return out


def meas_wire_bytes(input_bytes: int) -> int:
    """Bytes of one MEAS frame on the wire: COBS(header 4 + inputs + CRC 2) and its 0x00 delimiter."""
    raw = 4 + input_bytes + 2
    return raw + 1 + raw // 254 + 1


def fixed_plan(config: Config, options: CodegenOptions) -> Plan:
    """The fixed-point plan of the design (the ranges the bench's drawn inputs come from)."""
    controller = Controller(config, design(config))
    ranges = signal_ranges(config, controller, options.profile_from, options.progress)
    return build_plan(controller, ranges, options.prefix, "fixed", options.headroom, options.fls_eval)


# ---------------------------------------------------------------- sweeps


def sweep(path: Path, out: Path, options: SweepOptions = SweepOptions()) -> SweepResult:
    """A grid of float closed loops (``--vary`` values × seeds × variants) on dask.distributed, every grid
    point checked first (:mod:`codegen.sweep`); sweep.csv and sweep.json in ``out``."""
    return run_sweep(path, out, options)
