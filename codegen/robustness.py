"""The robustness classes of a config (``it3gen sweep CONFIG --classes``): scenarios, criteria, the class table.

Every scenario is built only from config keys (``[plant] params``, ``[plant.noise]``,
``[plant.disturbance]``, the controller poles, the reference), as ``KEY=VALUE``
overrides of the config, and runs through the sweep's machinery
(:func:`codegen.sweep.execute`: a local dask cluster or ``--scheduler``). The sizes come
from the nominal closed loop (one frozen run here, before the sweep):

* ``mismatch``: each uncertain parameter of the plant x0.5 and x1.5, one at a time, the
  known b left at its nominal value. Holds when the adaptive run is not lost and its tail
  RMS e is at most 1.25x frozen's.
* ``noise``: gaussian output noise of 1 % of each output's range (of its reference).
  Holds at most 1.25x frozen.
* ``disturbance``: a constant input disturbance of half the RMS of the nominal u, on every
  input. Holds at least 3x better than frozen.
* ``soft_poles``: the controller poles at a third of their value. At least 3x better.
* ``sine3``, ``sine6``: sine references at 3x and 6x the nominal reference's mean frequency
  ``RMS(r') / RMS(r - mean r)``, about its mean, amplitude half its range capped so that the
  peak of r^(n) is no more than the nominal reference's (where the plant can follow); for a
  reference that does not move, a tenth of the slowest controller pole and half the output's
  range. Type-3 at least 2x better than frozen; bias and type-1 run beside it for the table.

A parameter is uncertain unless the plant model marks it as a constant of nature or of the
scenario (:attr:`codegen.plants.Param.uncertain`) or ``--hold`` names it.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .ablation import cells
from .config import Config
from .errors import ConfigError
from .fileio import atomic_write, write_json
from .plants import PLANT_MODELS
from .sweep import VARIANTS, Run, SweepOptions, execute, point_config, read_text

MISMATCH_FACTORS = (0.5, 1.5)
NOISE_SHARE = 0.01               # noise std as a share of the output's range
DISTURBANCE_SHARE = 0.5          # constant input disturbance as a share of RMS(u) nominal
POLE_FACTOR = 1.0 / 3.0
SINE_FACTORS = (3, 6)
NOISE_SEED = 11


@dataclass(frozen=True)
class Criterion:
    """What a class must show: adaptive (type-3) tail RMS e against frozen's, per channel."""
    text: str                    # as the table prints it
    max_ratio: float             # adaptive / frozen at most this
    no_loss: bool = False        # the adaptive run may not be lost


CRITERIA = {
    "mismatch": Criterion("<= 1.25x frozen, not lost", 1.25, no_loss=True),
    "noise": Criterion("<= 1.25x frozen", 1.25),
    "disturbance": Criterion(">= 3x better", 1.0 / 3.0),
    "soft_poles": Criterion(">= 3x better", 1.0 / 3.0),
    "sine3": Criterion(">= 2x better", 0.5),
    "sine6": Criterion(">= 2x better", 0.5),
}
CLASSES = tuple(CRITERIA)
VARIANTS_OF = {name: ("type3", "frozen") for name in CLASSES} | {
    "sine3": ("type3", "frozen", "bias", "type1"), "sine6": ("type3", "frozen", "bias", "type1")}


@dataclass(frozen=True)
class ClassScenario:
    """One scenario of a class: its label and the overrides that build it."""
    cls: str
    label: str
    overrides: tuple[tuple[str, str], ...]     # (key, TOML text)


@dataclass(frozen=True)
class Nominal:
    """What the scenarios are sized from: the nominal frozen closed loop."""
    y_range: list[float]         # max - min of each channel's reference
    y_mean: list[float]          # mean of each channel's reference
    u_rms: list[float]           # RMS of each channel's control
    mean_frequency: list[float]  # RMS(r') / RMS(r - mean r), rad/s
    peak_rn: list[float]         # max |r^(n)| of each channel's reference


def nominal_sizes(config: Config) -> Nominal:
    """The nominal frozen run's sizes (:class:`Nominal`). A channel whose reference does not move (a
    regulator) takes the range of its output instead, a tenth of its slowest controller pole as its
    frequency, and no cap on r^(n)."""
    from .pipeline import SimulateOptions, simulate
    result = simulate(config, None, SimulateOptions(freeze_adaptation=True), plots=False)
    refs = result.scenario.references
    u, y = result.valid(result.u), result.valid(result.y_true)
    y_range, y_mean, freq, peak = [], [], [], []
    for c, (R, des) in enumerate(zip(refs, result.scenario.designs)):
        r, dr = R[:, 0], R[:, 1]
        spread = float(np.sqrt(np.mean((r - r.mean()) ** 2)))
        y_mean.append(float(r.mean()))
        if spread > 0:
            y_range.append(float(np.ptp(r)))
            freq.append(float(np.sqrt(np.mean(dr ** 2))) / spread)
            peak.append(float(np.max(np.abs(R[:, -1]))))
        else:
            y_range.append(float(np.ptp(y[:, c])) or 1.0)
            freq.append(0.1 * min(abs(p) for p in des.controller_poles))
            peak.append(math.inf)
    return Nominal(y_range, y_mean, [float(np.sqrt(np.mean(u[:, c] ** 2))) for c in range(u.shape[1])], freq, peak)


def plant_params(config: Config) -> dict[str, float]:
    """Every parameter of the config's plant with its value: a built-in model's defaults under the config's."""
    builtin = PLANT_MODELS.get(config.plant.model)
    return (builtin.defaults() if builtin else {}) | config.plant.params


def uncertain_params(config: Config, hold: tuple[str, ...] = ()) -> dict[str, float]:
    """The plant's parameters a mismatch scenario scales, with their nominal values: all but the model's
    constants, ``hold`` and those at 0."""
    builtin = PLANT_MODELS.get(config.plant.model)
    constant = {name for name, p in builtin.param_schema.items() if not p.uncertain} if builtin else set()
    return {name: value for name, value in plant_params(config).items()
            if name not in constant and name not in hold and value}


def _toml(value) -> str:
    """A number, string, list or table (inline) as TOML text, for an override."""
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{key} = {_toml(v)}" for key, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def _pole_overrides(config: Config) -> tuple[tuple[str, str], ...]:
    """The controller poles at a third: the poles (a complex pair as [re, im], as the config gives it), or
    the gains Kc of the slower polynomial."""
    overrides = []
    for i, ch in enumerate(config.channels):
        if ch.controller_poles is not None:     # a real pole as a number, a complex pair once as [re, im]
            poles = [p.real * POLE_FACTOR if p.imag == 0 else [p.real * POLE_FACTOR, p.imag * POLE_FACTOR]
                     for p in ch.controller_poles if p.imag >= 0]
            overrides.append((f"channel[{i}].controller_poles", _toml(poles)))
        else:
            # k_j multiplies e_j: s^n + k_n s^(n-1) + .. + k_1 with roots p / 3 has k_j / 3^(n - j + 1)
            kc = [float(k) * POLE_FACTOR ** (ch.order - j) for j, k in enumerate(ch.Kc)]
            overrides.append((f"channel[{i}].Kc", _toml(kc)))
    return tuple(overrides)


def _sine_overrides(config: Config, nominal: Nominal, factor: float) -> tuple[tuple[str, str], ...]:
    overrides = []
    for i, ch in enumerate(config.channels):
        w = factor * nominal.mean_frequency[i]
        amplitude = min(nominal.y_range[i] / 2, nominal.peak_rn[i] / w ** ch.order)
        overrides.append((f"channel[{i}].reference", _toml({"kind": "sine", "amplitude": amplitude, "frequency": w,
                                                            "offset": nominal.y_mean[i]})))
    return tuple(overrides)


def scenarios(config: Config, nominal: Nominal, classes: tuple[str, ...] = CLASSES,
              hold: tuple[str, ...] = ()) -> list[ClassScenario]:
    """The scenarios of ``classes`` for ``config``, sized by ``nominal``."""
    out = []
    if "mismatch" in classes:
        for name, value in uncertain_params(config, hold).items():
            for factor in MISMATCH_FACTORS:
                out.append(ClassScenario("mismatch", f"{name} x{factor:g}",
                                         ((f"plant.params.{name}", repr(value * factor)),)))
    if "noise" in classes:
        std = {ch.output: NOISE_SHARE * r for ch, r in zip(config.channels, nominal.y_range)}
        noise = {"kind": "gaussian", "std": std, "seed": NOISE_SEED}
        out.append(ClassScenario("noise", f"std {', '.join(f'{v:.3g}' for v in std.values())}",
                                 (("plant.noise", _toml(noise)),)))
    if "disturbance" in classes:
        # constant: gaussian with variance 0, of DISTURBANCE_SHARE x RMS(u) of the smallest channel
        mean = DISTURBANCE_SHARE * min(nominal.u_rms)
        disturbance = {"kind": "gaussian", "variance": 0.0, "mean": mean}
        out.append(ClassScenario("disturbance", f"d = {mean:.3g}", (("plant.disturbance", _toml(disturbance)),)))
    if "soft_poles" in classes:
        out.append(ClassScenario("soft_poles", "controller poles / 3", _pole_overrides(config)))
    for factor in SINE_FACTORS:
        if f"sine{factor}" in classes:
            overrides = _sine_overrides(config, nominal, factor)
            out.append(ClassScenario(f"sine{factor}", ", ".join(
                f"{factor * w:.3g} rad/s" for w in nominal.mean_frequency), overrides))
    return out


def class_runs(config_text: str, source: str, overrides: tuple[str, ...], duration: float | None,
               cases: list[ClassScenario]) -> list[Run]:
    """The sweep runs of the scenarios: each with the variants its class compares."""
    runs = []
    for case in cases:
        for variant in VARIANTS_OF[case.cls]:
            runs.append(Run(len(runs), case.overrides, variant, None, config_text, source, overrides, duration,
                            dict(VARIANTS[variant])))
    return runs


def verdicts(cases: list[ClassScenario], rows: list[dict]) -> list[dict]:
    """Per scenario: the tail RMS e of each variant, adaptive / frozen per channel, and whether it holds."""
    by_case = {}
    for row in rows:
        by_case.setdefault(tuple(row["point"].items()), {})[row["variant"]] = row
    table = []
    for case in cases:
        runs = by_case.get(case.overrides, {})
        crit = CRITERIA[case.cls]
        adaptive, frozen = runs.get("type3"), runs.get("frozen")
        entry = {"class": case.cls, "scenario": case.label, "overrides": dict(case.overrides),
                 "criterion": crit.text,
                 "rms_e_tail": {v: r["rms_e_tail"] for v, r in runs.items()},
                 "status": {v: r["status"] for v, r in runs.items()}}
        if adaptive is None or frozen is None or adaptive["rms_e_tail"] is None or frozen["rms_e_tail"] is None:
            entry.update(ratio=None, holds=False, why="a run failed: " + "; ".join(
                str(r["error"]) for r in runs.values() if r["error"]))
        else:
            ratio = [a / f if f > 0 else math.inf for a, f in zip(adaptive["rms_e_tail"], frozen["rms_e_tail"])]
            lost = adaptive["status"] in ("lost", "diverged")
            holds = all(q <= crit.max_ratio for q in ratio) and not (crit.no_loss and lost)
            entry.update(ratio=ratio, holds=holds, why="" if holds else (
                "adaptive run lost" if crit.no_loss and lost else f"ratio {max(ratio):.3g}"))
        table.append(entry)
    return table


@dataclass
class ClassResult:
    """A finished class sweep: the scenarios' verdicts, where it ran, what was written."""
    source: str
    outputs: list[str]
    nominal: Nominal
    table: list[dict]
    where: str
    wall_time_s: float
    files: list[Path]

    @property
    def failing(self) -> list[dict]:
        return [entry for entry in self.table if not entry["holds"]]


def run_classes(path: Path, out: Path, options: SweepOptions, classes: tuple[str, ...] = CLASSES,
                hold: tuple[str, ...] = ()) -> ClassResult:
    """The class scenarios of the config at ``path`` (with ``options.overrides``) on the sweep's cluster;
    classes.json and classes.md in ``out``. ConfigError (exit 2) for a bad config, class or parameter."""
    unknown = [name for name in classes if name not in CRITERIA]
    if unknown:
        raise ConfigError("--classes", f"{unknown[0]!r} is not a class: {', '.join(CLASSES)}")
    text, source = read_text(path), str(Path(path).resolve())
    config = point_config(text, source, options.overrides, ())
    if config.plant is None:
        raise ConfigError("plant", "the robustness classes simulate the closed loop: the config has no [plant] table")
    missing = [name for name in hold if name not in plant_params(config)]
    if missing:
        raise ConfigError("--hold", f"the plant has no parameter {missing[0]!r}")
    nominal = nominal_sizes(config)
    cases = scenarios(config, nominal, classes, hold)
    for case in cases:                     # every scenario's config checked before anything runs
        point_config(text, source, options.overrides, case.overrides)
    runs = class_runs(text, source, options.overrides, options.duration, cases)
    start = time.perf_counter()
    rows, where = execute(runs, options, f"classes {Path(path).name}")
    table = verdicts(cases, rows)
    result = ClassResult(source, [ch.name for ch in config.channels], nominal, table, where,
                         time.perf_counter() - start, [])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    document = {"config": source, "overrides": list(options.overrides), "duration": options.duration,
                "cluster": where, "wall_time_s": result.wall_time_s, "outputs": result.outputs,
                "nominal": asdict(nominal), "criteria": {k: asdict(v) for k, v in CRITERIA.items()},
                "scenarios": table, "runs": rows}
    result.files = [write_json(out / "classes.json", document),
                    atomic_write(out / "classes.md", lambda f: f.write(markdown(result)))]
    return result


def _cells(values: list | None) -> str:
    return cells(values, lambda v: f"{v:.3g}")


def markdown(result: ClassResult) -> str:
    """The class table: every scenario, the tail RMS e of each variant, adaptive / frozen, the verdict."""
    lines = ["| class | scenario | criterion | type-3 | frozen | type-3 / frozen | bias | type-1 | holds |",
             "|---|---|---|---|---|---|---|---|---|"]
    for e in result.table:
        rms = e["rms_e_tail"]
        lines.append(f"| {e['class']} | {e['scenario']} | {e['criterion']} | {_cells(rms.get('type3'))} | "
                     f"{_cells(rms.get('frozen'))} | {_cells(e['ratio'])} | {_cells(rms.get('bias'))} | "
                     f"{_cells(rms.get('type1'))} | {'yes' if e['holds'] else 'no: ' + e['why']} |")
    return "\n".join(lines) + "\n"
