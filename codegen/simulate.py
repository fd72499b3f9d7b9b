"""Closed-loop simulation of the float reference against a plant, and its metrics.

:func:`build_scenario` checks the config against the plant (names, relative
degrees, references) and assembles plant, controller and references;
:func:`run` steps them at ts; :func:`metrics` gives the paper's Table 1
figures. A diverging run stops at the first non-finite or out-of-range
signal and keeps its partial trace.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .config import Config
from .controller import Controller
from .design import ChannelDesign, design
from .errors import ConfigError, SimulationDiverged
from .fileio import atomic_write, write_json
from .plants import Plant, make_plant
from .progress import Progress
from .reference import make_reference
from .validate import integer

# A signal beyond this magnitude is taken as divergence.
DIVERGENCE_LIMIT = 1e6


@dataclass
class Scenario:
    config: Config
    designs: list[ChannelDesign]
    plant: Plant
    controller: Controller
    references: list[np.ndarray]    # per channel, (n_steps + 1, n + 1)
    n_steps: int
    input_index: list[int]          # plant input driven by each channel
    output_index: list[int]         # plant output tracked by each channel
    fls_kind: str | None
    seed: int


def build_scenario(config: Config, fls_kind: str | None = None, duration: float | None = None,
                   seed: int | None = None, freeze_adaptation: bool = False) -> Scenario:
    """Plant, controller and references of a config; ConfigError names the key.

    ``seed`` overrides the disturbance's.
    """
    designs = design(config)
    duration = config.duration if duration is None else duration
    n_steps = max(1, int(round(duration / config.ts)))
    pc = config.plant
    disturbance = pc.disturbance if seed is None else replace(pc.disturbance, seed=integer(seed, "--seed", 0))
    plant = make_plant(pc.model, pc.params, pc.initial_state, config.ts, pc.substeps, disturbance)
    input_index, output_index = [], []
    for ch in config.channels:
        if ch.output not in plant.output_names:
            raise ConfigError(f"{ch.key}.output", f"plant {pc.model!r} has outputs {', '.join(plant.output_names)}")
        if ch.input not in plant.input_names:
            raise ConfigError(f"{ch.key}.input", f"plant {pc.model!r} has inputs {', '.join(plant.input_names)}")
        if plant.input_names.index(ch.input) in input_index:
            raise ConfigError(f"{ch.key}.input", f"input {ch.input!r} is driven by two channels")
        degree = plant.relative_degree[ch.output]
        if ch.order != degree:
            raise ConfigError(f"{ch.key}.order", f"output {ch.output!r} has relative degree {degree}, got {ch.order}")
        input_index.append(plant.input_names.index(ch.input))
        output_index.append(plant.output_names.index(ch.output))
    references = []
    design_steps = max(1, int(round(config.duration / config.ts)))   # the chaotic path's scale (reference.py)
    for ch in config.channels:
        try:
            references.append(make_reference(ch.reference, ch.order, config.ts, n_steps, design_steps))
        except ConfigError as err:                    # the chaotic system diverged
            raise err.with_prefix(f"{ch.key}.reference") from None
    controller = Controller(config, designs, fls_kind, freeze_adaptation)
    return Scenario(config, designs, plant, controller, references, n_steps, input_index,
                    output_index, fls_kind, plant.seed)


@dataclass
class SimResult:
    """Time series of one closed-loop run (the first ``steps`` rows are valid)."""
    scenario: Scenario
    t: np.ndarray
    r: np.ndarray          # (N, C)
    y: np.ndarray          # (N, C)
    u: np.ndarray          # (N, C)
    xhat: list[np.ndarray]  # per channel (N, n)
    x: list[np.ndarray]     # per channel true companion state (N, n)
    a_hat: np.ndarray       # (N, C)
    b_hat: np.ndarray
    s: np.ndarray
    u_s: np.ndarray
    steps: int
    wall_time: float
    diverged: SimulationDiverged | None = None
    final_state: list = field(default_factory=list)

    @property
    def channel_names(self) -> list[str]:
        return [ch.name for ch in self.scenario.config.channels]

    def valid(self, array: np.ndarray) -> np.ndarray:
        return array[: self.steps]


def record_measurements(scenario: Scenario, progress: bool = False) -> tuple["SimResult", list]:
    """The float closed loop, and per step the measurements (y, refs) its controller was given."""
    recorded = []
    result = run(scenario, progress=progress,
                 on_step=lambda k, y, refs, *rest: recorded.append((y.copy(), [r.copy() for r in refs])))
    return result, recorded


def run(scenario: Scenario, progress: bool = False, literal_law: bool = False,
        on_step=None, label: str = "simulate") -> SimResult:
    """Step plant and controller for ``n_steps`` periods.

    ``literal_law`` drives the adaptive laws with the paper's e~^T Po Pi from
    the true state (which only a simulation knows), for comparison.
    ``on_step(k, y, refs, state_before, state_after, u, diags)``, if given, is
    called after every controller step (profiling, recording).
    """
    sc = scenario
    cfg = sc.config
    n, channels = sc.n_steps, cfg.channels
    c_count = len(channels)
    t = np.arange(n) * cfg.ts
    shape = (n, c_count)
    rec = {name: np.full(shape, np.nan) for name in ("r", "y", "u", "a_hat", "b_hat", "s", "u_s")}
    xhat = [np.full((n, ch.order), np.nan) for ch in channels]
    xtrue = [np.full((n, ch.order), np.nan) for ch in channels]
    plant, ctrl = sc.plant, sc.controller
    x = plant.x0.copy()
    state = ctrl.initial_state()
    u_plant = np.zeros(len(plant.input_names))
    bar = Progress(n, f"{label} {Path(cfg.source).name}", enabled=progress)
    diverged = None
    start = time.perf_counter()
    k = 0
    for k in range(n):
        y_all = plant.outputs(x)
        y = y_all[sc.output_index]
        refs = [ref[k] for ref in sc.references]
        true_states = [plant.channel_state(x, ch.output, t[k]) for ch in channels]
        s_override = None
        if literal_law:
            s_override = [float(des.Po[:, -1] @ ((xt - ref[:-1]) - st.ehat))
                          for des, xt, ref, st in zip(sc.designs, true_states, refs, state)]
        for c in range(c_count):
            xhat[c][k] = state[c].ehat + refs[c][:-1]
            xtrue[c][k] = true_states[c]
        state_before = state
        u, state, diags = ctrl.step(state, y, refs, s_override)
        if on_step is not None:
            on_step(k, y, refs, state_before, state, u, diags)
        rec["r"][k] = [ref[0] for ref in refs]
        rec["y"][k] = y
        rec["u"][k] = u
        for c, d in enumerate(diags):
            rec["a_hat"][k, c], rec["b_hat"][k, c] = d.a_hat, d.b_hat
            rec["s"][k, c], rec["u_s"][k, c] = d.s, d.u_s
        diverged = _check(t[k], x, plant.state_names, u, state if ctrl.reports_estimates else [], channels)
        if diverged:
            break
        u_plant[sc.input_index] = u
        x = plant.step(x, u_plant, k)
        if k % 200 == 0:
            bar.update(k)
    else:
        k = n
    wall = time.perf_counter() - start
    bar.update(n if diverged is None else k)
    bar.close()
    steps = k if diverged is None else k + 1
    return SimResult(sc, t, rec["r"], rec["y"], rec["u"], xhat, xtrue, rec["a_hat"], rec["b_hat"],
                     rec["s"], rec["u_s"], steps, wall, diverged, state)


def _check(t: float, x: np.ndarray, state_names: list[str], u: np.ndarray, state, channels
           ) -> SimulationDiverged | None:
    """The first signal (plant state, control, estimate ê where known) that is not finite or
    beyond DIVERGENCE_LIMIT, if any."""
    signals = [(f"plant state {name}", v) for name, v in zip(state_names, x)]
    signals += [(f"u[{ch.name}]", v) for ch, v in zip(channels, u)]
    for ch, st in zip(channels, state):
        signals += [(f"ehat[{ch.name}][{j}]", v) for j, v in enumerate(st.ehat)]
    for name, value in signals:
        if not math.isfinite(value) or abs(value) > DIVERGENCE_LIMIT:
            return SimulationDiverged(t, name, float(value))
    return None


def metrics(result: SimResult) -> dict:
    """Table 1 figures and convergence measures of a run."""
    sc = result.scenario
    cfg = sc.config
    n = result.steps
    tail = slice(n - max(1, n // 4), n)
    e = result.valid(result.y) - result.valid(result.r)
    u = result.valid(result.u)
    r = result.valid(result.r)
    out = {
        "T": n * cfg.ts,
        "ts": cfg.ts,
        "fls": sc.fls_kind or _kinds(cfg),
        "freeze_adaptation": sc.controller.freeze_adaptation,
        "seed": sc.seed,
        "outputs": result.channel_names,
        # Table 1: sqrt(sum_k e(k)^2) over T / ts samples
        "sqrt_sum_e2": [float(np.sqrt(np.sum(e[:, c] ** 2))) for c in range(e.shape[1])],
        "rms_e_tail": [float(np.sqrt(np.mean(e[tail, c] ** 2))) for c in range(e.shape[1])],
        "rms_r": [float(np.sqrt(np.mean(r[:, c] ** 2))) for c in range(r.shape[1])],
        "sqrt_sum_u2": [float(np.sqrt(np.sum(u[:, c] ** 2))) for c in range(u.shape[1])],
        # Table 1: sqrt(sum_k (x_ij - x̂_ij)^2), per channel and state
        "sqrt_sum_xtilde2": [[float(v) for v in np.sqrt(np.sum((result.valid(x) - result.valid(xh)) ** 2, axis=0))]
                             for x, xh in zip(result.x, result.xhat)],
        "steps": n,
        "steps_per_second": n / result.wall_time if result.wall_time > 0 else float("inf"),
    }
    out["converged"] = [bool(tail_rms <= 0.05 * max(rms_r, 1.0))
                        for tail_rms, rms_r in zip(out["rms_e_tail"], out["rms_r"])]
    if result.diverged:
        out["diverged"] = {"time": result.diverged.time, "signal": result.diverged.signal}
    return out


def tracking_rms(result: SimResult) -> np.ndarray:
    """RMS of the tracking error y - r of every output over the valid part of a run."""
    e = result.valid(result.y) - result.valid(result.r)
    return np.sqrt(np.mean(e ** 2, axis=0))


def rms_rel_diff(reference: SimResult, other: SimResult) -> float:
    """Max over outputs of |RMS(e_other) - RMS(e_ref)| / RMS(e_ref); inf if other diverged."""
    if other.diverged is not None or other.steps < reference.steps:
        return math.inf
    ref, oth = tracking_rms(reference), tracking_rms(other)
    return float(np.max(np.abs(oth - ref) / np.where(ref > 0, ref, 1.0)))


def _kinds(cfg: Config) -> str:
    kinds = {ch.fls_a.kind for ch in cfg.channels} | {ch.fls_b.kind for ch in cfg.channels if ch.fls_b}
    return kinds.pop() if len(kinds) == 1 else "mixed"


def trace_columns(result: SimResult) -> tuple[list[str], np.ndarray]:
    """Column names and rows of trace.csv."""
    names = ["t"]
    cols = [result.t]
    for c, ch in enumerate(result.scenario.config.channels):
        names += [f"r[{ch.name}]", f"y[{ch.name}]"]
        cols += [result.r[:, c], result.y[:, c]]
        names += [f"xhat[{ch.name}][{j}]" for j in range(ch.order)]
        cols += list(result.xhat[c].T)
        names += [f"x[{ch.name}][{j}]" for j in range(ch.order)]
        cols += list(result.x[c].T)
        names += [f"u[{ch.name}]", f"a_hat[{ch.name}]", f"b_hat[{ch.name}]"]
        cols += [result.u[:, c], result.a_hat[:, c], result.b_hat[:, c]]
    return names, np.column_stack(cols)[: result.steps]


def write_outputs(result: SimResult, out_dir: Path, plots: bool = True) -> list[Path]:
    """metrics.json, trace.csv and the PNG plots; each file written atomically."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    names, rows = trace_columns(result)

    def write_trace(f):
        writer = csv.writer(f)
        writer.writerow(names)
        writer.writerows([f"{v:.9g}" for v in row] for row in rows)

    written.append(atomic_write(out_dir / "trace.csv", write_trace))
    written.append(write_json(out_dir / "metrics.json", metrics(result)))
    if plots:
        from .plots import plot_run
        written += plot_run(result, out_dir)
    return written
