"""Closed-loop simulation of the float reference against a plant, and its metrics.

:func:`build_scenario` checks the config against the plant (names, relative
degrees, references) and assembles plant, controller and references;
:func:`run` steps them at ts and records the loop, the adaptive quantities
and the plant's true a, b (the controller measures y + n, n the plant's
measurement noise, :meth:`codegen.plants.Plant.noise`; everything scored is
of the true y); :func:`metrics` gives the paper's Table 1 figures, the
tuning diagnostics (:func:`tuning_diagnostics`,
:func:`tuning_warnings`) and the lost channels (:func:`lost_channels`);
docs/design.md, "Simulation output", gives the criteria. A diverging run
stops at the first non-finite or out-of-range signal and keeps its partial
trace.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .config import Config, check_periods
from .controller import Controller, LinearController
from .design import ChannelDesign, design
from .errors import ConfigError, SimulationDiverged
from .fileio import atomic_write, write_json
from .plants import Plant
from .progress import Progress
from .reference import make_reference
from .validate import integer

# A signal beyond this magnitude is taken as divergence.
DIVERGENCE_LIMIT = 1e6

# Tuning traps (tuning_diagnostics): warned about when they hold in more than this fraction of the periods.
TRAP_FRACTION = 0.05
# u saturated in more than TRAP_FRACTION of the periods and going from one limit to the other more often
# than this (per second of the run) is bang-bang.
BANG_BANG_SWITCHES_PER_S = 5.0
# A board's u (fixed point) is at a limit within this fraction of the width of u_limit.
U_LIMIT_TOLERANCE = 1e-4

# A channel is lost (lost_channels) when its tail RMS error (last quarter) exceeds its scale
# max(RMS of r, |e(0)|, LOST_FLOOR), or grows: more than LOST_GROWTH times the RMS of the quarter
# before while above LOST_GROWTH_FLOOR times the scale. A quarter that starts within the
# channel's transient, LOST_TIME_CONSTANTS / min |Re p| over its controller and observer poles,
# is not judged (a tracking error rises while the loop settles), except a tail beyond
# LOST_FAR times the scale.
LOST_FLOOR = 1e-3
LOST_GROWTH = 2.0
LOST_GROWTH_FLOOR = 0.05
LOST_TIME_CONSTANTS = 10.0
LOST_FAR = 10.0
# An unobserved plant state drifts when it moves by this share of its excursion over the last quarter
# and ends at least DRIFT_END of its excursion from its start (unobserved_drift).
DRIFT_SHARE = 0.2
DRIFT_END = 0.9


@dataclass
class Scenario:
    config: Config
    designs: list[ChannelDesign]
    plant: Plant
    controller: Controller
    references: list[np.ndarray]    # per channel, (n_steps + 1, n + 1)
    n_steps: int
    input_index: list[int]          # plant input driven by each channel
    fls_kind: str | None
    seed: int


def build_scenario(config: Config, fls_kind: str | None = None, duration: float | None = None,
                   seed: int | None = None, freeze_adaptation: bool = False,
                   controller_kind: str = "adaptive") -> Scenario:
    """Plant, controller and references of a config; ConfigError names the key.

    ``seed`` overrides the disturbance's and the measurement noise's seeds (both take it; their
    draws stay independent, :mod:`codegen.plants`); ``controller_kind`` "linear" is the
    :class:`~codegen.controller.LinearController` (``fls_kind`` and
    ``freeze_adaptation`` do not apply).
    """
    designs = design(config)
    duration = config.duration if duration is None else duration
    n_steps = check_periods(duration, config.ts, "--duration")
    pc = config.plant
    if pc is None:
        raise ConfigError("plant", "a closed loop needs a plant model and the config has no [plant] table "
                                   "(equations, a Python file or a built-in model: README, \"Your own plant\")")
    disturbance, noise = pc.disturbance, pc.noise
    if seed is not None:
        seed = integer(seed, "--seed", 0)
        disturbance, noise = replace(disturbance, seed=seed), replace(noise, seed=seed)
    plant = Plant(pc.model, pc.dynamics, list(pc.channels), pc.params, pc.initial_state, config.ts, pc.substeps,
                  disturbance, noise)
    input_index = [plant.input_names.index(ch.input) for ch in config.channels]
    references = []
    design_steps = max(1, int(round(config.duration / config.ts)))   # the chaotic path's scale (reference.py)
    for ch in config.channels:
        try:
            references.append(make_reference(ch.reference, ch.order, config.ts, n_steps, design_steps))
        except ConfigError as err:                    # the chaotic system diverged
            raise err.with_prefix(f"{ch.key}.reference") from None
    controller = (LinearController(config, designs) if controller_kind == "linear"
                  else Controller(config, designs, fls_kind, freeze_adaptation))
    return Scenario(config, designs, plant, controller, references, n_steps, input_index,
                    fls_kind, plant.seed)


@dataclass
class SimResult:
    """Time series of one closed-loop run (the first ``steps`` rows are valid).

    Row k holds the signals of period k: plant state and outputs at k ts (``y``
    as the controller measured it, with the noise; ``y_true`` the plant's), the
    control applied over the period, the adaptive quantities after the step.
    The adaptive ones (Ja .. theta_b_at_box) are NaN when the controller does
    not show its state (``reports_adaptation`` False: the generated C, a board).
    """
    scenario: Scenario
    t: np.ndarray
    r: np.ndarray          # (N, C)
    y: np.ndarray          # (N, C) measured: y_true + the measurement noise
    y_true: np.ndarray     # (N, C) the plant's outputs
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
    u_unsat: np.ndarray | None = None           # (N, C) control law (23) before the limits, NaN if not shown
    Ja: np.ndarray | None = None                # (N, C) Ĵa of (38) after the step
    Jb: np.ndarray | None = None                # (N, C) Ĵb of (38)
    delta: np.ndarray | None = None             # (N, C) δ̂ of (38)
    theta_a_max_abs: np.ndarray | None = None   # (N, C) max |θa|
    theta_b_max_abs: np.ndarray | None = None   # (N, C) max |θb|, NaN without fls_b
    theta_a_at_box: np.ndarray | None = None    # (N, C) 1 when a θa is at a bound of theta_range, NaN with leakage
    theta_b_at_box: np.ndarray | None = None    # (N, C) the same for θb
    a_true: np.ndarray | None = None            # (N, C) the plant's a of y^(n) = a + b (u + d)
    b_true: np.ndarray | None = None            # (N, C) the plant's b
    plant_state: np.ndarray | None = None       # (N, number of plant states) x at k ts
    reports_adaptation: bool = True             # the controller showed θ, Ĵa, Ĵb, δ̂ and its diagnostics
    files: list[Path] = field(default_factory=list)   # what write_outputs wrote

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
    called after every controller step (profiling, recording), with the
    measured y the controller was given.
    """
    sc = scenario
    cfg = sc.config
    n, channels = sc.n_steps, cfg.channels
    c_count = len(channels)
    t = np.arange(n) * cfg.ts
    shape = (n, c_count)
    rec = {name: np.full(shape, np.nan) for name in RECORDED}
    xhat = [np.full((n, ch.order), np.nan) for ch in channels]
    xtrue = [np.full((n, ch.order), np.nan) for ch in channels]
    plant, ctrl = sc.plant, sc.controller
    plant_state = np.full((n, len(plant.state_names)), np.nan)
    x = plant.x0.copy()
    state = ctrl.initial_state()
    reports_adaptation = bool(ctrl.reports_estimates) and all(hasattr(st, "theta_a") for st in state)
    boxes = [_boxes(ch) for ch in channels]
    u_plant = np.zeros(len(plant.input_names))
    bar = Progress(n, f"{label} {Path(cfg.source).name}", enabled=progress)
    diverged = None
    start = time.perf_counter()
    k = 0
    for k in range(n):
        true_states = plant.channel_states(x, t[k])
        y_true = np.array([z[0] for z in true_states])   # the channels' outputs, in channel order
        y = y_true + plant.noise(k)                # what the controller measures
        refs = [ref[k] for ref in sc.references]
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
        rec["y_true"][k] = y_true
        rec["u"][k] = u
        plant_state[k] = x
        for c, d in enumerate(diags):
            rec["a_hat"][k, c], rec["b_hat"][k, c] = d.a_hat, d.b_hat
            rec["s"][k, c], rec["u_s"][k, c] = d.s, d.u_s
            rec["u_unsat"][k, c] = getattr(d, "u_unsat", math.nan)
        if reports_adaptation:
            _record_adaptation(rec, k, state, boxes)
        u_plant[sc.input_index] = u
        rec["a_true"][k], rec["b_true"][k] = plant.true_gains(x, t[k], u_plant + plant.disturbance(k))
        diverged = _check(t[k], x, plant.state_names, u, state if ctrl.reports_estimates else [], channels)
        if diverged:
            break
        x = plant.step(x, u_plant, k)
        if k % 200 == 0:
            bar.update(k)
    else:
        k = n
    wall = time.perf_counter() - start
    bar.update(n if diverged is None else k)
    bar.close()
    steps = k if diverged is None else k + 1
    return SimResult(sc, t, xhat=xhat, x=xtrue, steps=steps, wall_time=wall, diverged=diverged, final_state=state,
                     plant_state=plant_state, reports_adaptation=reports_adaptation, **rec)


# The (N, C) series of SimResult that run() records.
RECORDED = ("r", "y", "y_true", "u", "a_hat", "b_hat", "s", "u_s", "u_unsat", "Ja", "Jb", "delta",
            "theta_a_max_abs", "theta_b_max_abs", "theta_a_at_box", "theta_b_at_box", "a_true", "b_true")


def _boxes(ch) -> tuple:
    """(theta_range, theta0) of fls_a and of fls_b of a channel; None where there is no box (leakage, no fls_b)."""
    if ch.adaptation.bound != "projection":
        return None, None
    return (ch.fls_a.theta_range, ch.fls_a.theta0), (ch.fls_b.theta_range, ch.fls_b.theta0) if ch.fls_b else None


def _record_adaptation(rec: dict, k: int, state: list, boxes: list) -> None:
    """Row k of the adaptive quantities of every channel (state after the step)."""
    for c, (st, (box_a, box_b)) in enumerate(zip(state, boxes)):
        rec["Ja"][k, c], rec["Jb"][k, c], rec["delta"][k, c] = st.Ja, st.Jb, st.delta
        rec["theta_a_max_abs"][k, c], rec["theta_a_at_box"][k, c] = _theta_extent(st.theta_a, box_a)
        if st.theta_b is not None:
            rec["theta_b_max_abs"][k, c], rec["theta_b_at_box"][k, c] = _theta_extent(st.theta_b, box_b)


def _theta_extent(theta: np.ndarray, box: tuple | None) -> tuple[float, float]:
    """max |θ|, and 1.0 when the adaptation has driven a consequent onto a bound of its projection box
    (np.clip puts it exactly there; one still at theta0, which may be a bound, has not moved), NaN
    without a box."""
    low, high = theta.min(), theta.max()
    if box is None:
        return max(high, -low), math.nan
    (box_low, box_high), theta0 = box
    if low > box_low and high < box_high:
        return max(high, -low), 0.0
    on_box = ((theta <= box_low) | (theta >= box_high)) & (theta != theta0)
    return max(high, -low), float(on_box.any())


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
    """Table 1 figures, convergence measures, tuning diagnostics and the lost channels of a run."""
    sc = result.scenario
    cfg = sc.config
    n = result.steps
    quarters = _quarters(result)
    e = tracking_error(result)
    u = result.valid(result.u)
    r = result.valid(result.r)
    out = {
        "T": n * cfg.ts,
        "ts": cfg.ts,
        "controller": "linear" if isinstance(sc.controller, LinearController) else "adaptive",
        "fls": "none" if isinstance(sc.controller, LinearController) else sc.fls_kind or config_fls(cfg),
        "freeze_adaptation": sc.controller.freeze_adaptation,
        "seed": sc.seed,
        "noise": sc.plant.describe_noise(),
        "outputs": result.channel_names,
        # Table 1: sqrt(sum_k e(k)^2) over T / ts samples
        "sqrt_sum_e2": [float(np.sqrt(np.sum(e[:, c] ** 2))) for c in range(e.shape[1])],
        "rms_e_tail": [q["rms_e_tail"] for q in quarters],
        "rms_e_previous_quarter": [q["rms_e_previous_quarter"] for q in quarters],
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
    out["lost"] = lost_channels(result, quarters)
    out["diagnostics"] = tuning_diagnostics(result)
    out["warnings"] = tuning_warnings(result, out["diagnostics"])
    out["unobserved_states"] = unobserved_drift(result)
    out["warnings"] += [f"plant: state {name}, which no channel observes, drifts: {d['tail_rate']:.3g} per s over "
                        f"the last quarter, from {d['initial']:.4g} to {d['final']:.4g}"
                        for name, d in out["unobserved_states"].items() if d["drifting"]]
    if result.diverged:
        out["diverged"] = {"time": result.diverged.time, "signal": result.diverged.signal}
    return out


def _quarters(result: SimResult) -> list[dict]:
    """Per channel: RMS of e = y - r (the true y) over the last quarter of the run and over the quarter
    before (None when the run is too short for two), their start times, the scale max(RMS r, |e(0)|,
    LOST_FLOOR) and the transient time (LOST_TIME_CONSTANTS over the slowest pole)."""
    n = result.steps
    q = max(1, n // 4)
    e = tracking_error(result)
    r = result.valid(result.r)
    out = []
    for c, des in enumerate(result.scenario.designs):
        previous = e[n - 2 * q: n - q, c] if n >= 2 * q else e[:0, c]
        slowest = min(abs(p.real) for p in (*des.controller_poles, *des.observer_poles))
        out.append({
            "rms_e_tail": float(np.sqrt(np.mean(e[n - q:, c] ** 2))),
            "rms_e_previous_quarter": float(np.sqrt(np.mean(previous ** 2))) if previous.size else None,
            "scale": max(float(np.sqrt(np.mean(r[:, c] ** 2))), abs(float(e[0, c])), LOST_FLOOR),
            "tail_start": float(result.t[n - q]),
            "previous_start": float(result.t[n - 2 * q]) if previous.size else None,
            "transient": LOST_TIME_CONSTANTS / slowest,
        })
    return out


def lost_channels(result: SimResult, quarters: list[dict] | None = None) -> list[dict | None]:
    """Per channel None, or why it is lost (the criterion at LOST_FLOOR above): its tail RMS error
    (last quarter) above its scale (the reference's RMS, the initial error), or growing."""
    out = []
    end = result.steps * result.scenario.config.ts
    for name, q in zip(result.channel_names, quarters or _quarters(result)):
        tail, previous, scale = q["rms_e_tail"], q["rms_e_previous_quarter"], q["scale"]
        figures = {"rms_e_tail": tail, "rms_e_previous_quarter": previous, "scale": scale}
        window = f"t in [{q['tail_start']:.4g}, {end:.4g}] s"
        settled = q["tail_start"] >= q["transient"]
        if tail > scale * (1.0 if settled else LOST_FAR):
            out.append({"reason": "above_reference", **figures,
                        "message": f"channel {name} is lost: tail RMS error {tail:.4g} ({window}) exceeds "
                                   f"max(RMS of r, |e(0)|) = {scale:.4g}"
                                   + ("" if settled else f" {LOST_FAR:g} times over")})
        elif (previous is not None and q["previous_start"] >= q["transient"] and tail > LOST_GROWTH * previous
              and tail > LOST_GROWTH_FLOOR * scale):
            out.append({"reason": "growing", **figures,
                        "message": f"channel {name} is lost: its error grows, tail RMS error {tail:.4g} ({window}) "
                                   f"is {tail / previous:.3g} times the quarter before's {previous:.4g}"})
        else:
            out.append(None)
    return out


def _share(values: np.ndarray, holds) -> float | None:
    """Fraction of the periods where ``holds(values)``; None when the values are not known (NaN)."""
    if values.size == 0 or not np.isfinite(values).all():
        return None
    return float(np.mean(holds(values)))


def _limit_sides(result: SimResult, c: int, u_range: tuple[float, float]) -> np.ndarray:
    """Per period +1 / -1 when u is at its upper / lower limit, else 0: from the unsaturated law (23)
    where the controller shows it, else from u within U_LIMIT_TOLERANCE of a limit."""
    low, high = u_range
    u_unsat = result.valid(result.u_unsat)[:, c]
    if np.isfinite(u_unsat).all():
        return np.where(u_unsat > high, 1, np.where(u_unsat < low, -1, 0))
    u = result.valid(result.u)[:, c]
    tol = U_LIMIT_TOLERANCE * (high - low)
    return np.where(u >= high - tol, 1, np.where(u <= low + tol, -1, 0))


def tuning_diagnostics(result: SimResult) -> list[dict]:
    """Per channel, the fraction of the periods each tuning trap holds (None where not known or not
    applicable): u at a limit of u_limit, a θa (θb) consequent on its projection box theta_range,
    b̂ floored at b_min, Ĵa, Ĵb at J_max, δ̂ at delta_max; and the switches of u from one limit to the
    other per second (bang-bang)."""
    out = []
    seconds = result.steps * result.scenario.config.ts
    for c, ch in enumerate(result.scenario.config.channels):
        ad = ch.adaptation
        sides = _limit_sides(result, c, ch.u_range)
        at_limit = sides[sides != 0]
        switches = int(np.count_nonzero(at_limit[1:] != at_limit[:-1]))
        projection = ad.bound == "projection"

        def share(series: np.ndarray, holds, applies: bool = True) -> float | None:
            return _share(result.valid(series)[:, c], holds) if applies else None

        out.append({
            "u_saturated": float(np.mean(sides != 0)),
            "u_limit_switches_per_s": switches / seconds,
            "theta_a_at_box": share(result.theta_a_at_box, lambda v: v > 0, projection),
            "theta_b_at_box": share(result.theta_b_at_box, lambda v: v > 0, projection and ch.fls_b is not None),
            # |b̂|: a negative input gain has b̂ capped at -b_min
            "b_hat_at_b_min": share(result.b_hat, lambda v: np.abs(v) <= ch.b_min * (1 + 1e-9),
                                    ch.fls_b is not None),
            "Ja_at_J_max": share(result.Ja, lambda v: v >= ad.J_max, projection),
            "Jb_at_J_max": share(result.Jb, lambda v: v >= ad.J_max, projection),
            "delta_at_delta_max": share(result.delta, lambda v: v >= ad.delta_max, projection),
        })
    return out


def tuning_warnings(result: SimResult, diagnostics: list[dict]) -> list[str]:
    """One line per tuning trap that holds in more than TRAP_FRACTION of the periods, naming the config
    key to change. The adaptive ones are not warned about with the adaptation frozen."""
    lines = []
    adapting = not result.scenario.controller.freeze_adaptation
    for ch, d in zip(result.scenario.config.channels, diagnostics):
        ad, key = ch.adaptation, ch.key

        def over(name: str) -> bool:
            return d[name] is not None and d[name] > TRAP_FRACTION

        def pct(name: str) -> str:
            return f"{100 * d[name]:.0f}% of periods"

        if over("u_saturated"):
            if d["u_limit_switches_per_s"] > BANG_BANG_SWITCHES_PER_S:
                lines.append(f"{key}: u of channel {ch.name} saturated in {pct('u_saturated')}, switching between "
                             f"its limits {d['u_limit_switches_per_s']:.0f} times per second (bang-bang): lower the "
                             f"adaptation rates ({key}.adaptation.gamma_*) or raise {key}.u_limit")
            else:
                lines.append(f"{key}: u of channel {ch.name} saturated in {pct('u_saturated')}: raise "
                             f"{key}.u_limit, or ask less of it (slower {key}.controller_poles, a gentler reference)")
        if not adapting:
            continue
        if over("theta_a_at_box"):
            low, high = ch.fls_a.theta_range
            lines.append(f"{ch.fls_a.key}: θa of channel {ch.name} at its box [{low:g}, {high:g}] in "
                         f"{pct('theta_a_at_box')}: widen {ch.fls_a.key}.theta_range or lower "
                         f"{key}.adaptation.gamma_theta_a")
        if over("theta_b_at_box"):
            low, high = ch.fls_b.theta_range
            lines.append(f"{ch.fls_b.key}: θb of channel {ch.name} at its box [{low:g}, {high:g}] in "
                         f"{pct('theta_b_at_box')}: widen {ch.fls_b.key}.theta_range or lower "
                         f"{key}.adaptation.gamma_theta_b")
        if over("b_hat_at_b_min"):
            lines.append(f"{key}: b̂ of channel {ch.name} at b_min = {ch.b_min:g} in {pct('b_hat_at_b_min')}: "
                         f"lower {key}.b_min if the input gain is smaller, raise {ch.fls_b.key}.theta0, or lower "
                         f"{key}.adaptation.gamma_theta_b")
        for name, label, limit_key, rate in (("Ja_at_J_max", "Ĵa", "J_max", "gamma_Ja"),
                                             ("Jb_at_J_max", "Ĵb", "J_max", "gamma_Jb"),
                                             ("delta_at_delta_max", "δ̂", "delta_max", "gamma_delta")):
            if over(name):
                lines.append(f"{key}.adaptation: {label} of channel {ch.name} at {limit_key} = "
                             f"{getattr(ad, limit_key):g} in {pct(name)}: raise {key}.adaptation.{limit_key} "
                             f"or lower {key}.adaptation.{rate}")
    return lines


def unobserved_drift(result: SimResult) -> dict[str, dict]:
    """Per plant state that no channel observes (Plant.unobserved_states): its rate over the last
    quarter (least squares) and whether it drifts: it moves by at least DRIFT_SHARE of its whole
    excursion over the last quarter, and ends at least DRIFT_END of that excursion from its start
    (a state that settles or oscillates does neither)."""
    plant = result.scenario.plant
    n, ts = result.steps, result.scenario.config.ts
    q = max(2, n // 4)
    out = {}
    for name in plant.unobserved_states:
        x = result.plant_state[:n, plant.state_names.index(name)]
        excursion = float(np.max(np.abs(x - x[0])))
        tail = x[-q:]
        rate = float(np.polyfit(np.arange(len(tail)) * ts, tail, 1)[0]) if len(tail) >= 2 else 0.0
        drifting = bool(excursion > 1e-9 and abs(rate) * len(tail) * ts >= DRIFT_SHARE * excursion
                        and abs(x[-1] - x[0]) >= DRIFT_END * excursion)
        out[name] = {"tail_rate": rate, "initial": float(x[0]), "final": float(x[-1]), "drifting": drifting}
    return out


def tracking_error(result: SimResult) -> np.ndarray:
    """(steps, C) tracking error y - r of the true y (not the measured one) over the valid part of a run."""
    return result.valid(result.y_true) - result.valid(result.r)


def tracking_rms(result: SimResult) -> np.ndarray:
    """RMS of the tracking error y - r (true y) of every output over the valid part of a run."""
    return np.sqrt(np.mean(tracking_error(result) ** 2, axis=0))


def rms_rel_diff(reference: SimResult, other: SimResult) -> float:
    """Max over outputs of |RMS(e_other) - RMS(e_ref)| / RMS(e_ref); inf if other diverged."""
    if other.diverged is not None or other.steps < reference.steps:
        return math.inf
    ref, oth = tracking_rms(reference), tracking_rms(other)
    return float(np.max(np.abs(oth - ref) / np.where(ref > 0, ref, 1.0)))


def config_fls(cfg: Config) -> str:
    """The kind of every FLS of a config, or "mixed"."""
    kinds = {ch.fls_a.kind for ch in cfg.channels} | {ch.fls_b.kind for ch in cfg.channels if ch.fls_b}
    return kinds.pop() if len(kinds) == 1 else "mixed"


def trace_columns(result: SimResult) -> tuple[list[str], np.ndarray]:
    """Column names and rows of trace.csv.

    Per channel: r, y (measured, with the noise), y_true, x̂ and the true
    companion state, u, â, b̂; then, when the controller shows them
    (``reports_adaptation``), s, u_s, Ĵa, Ĵb, δ̂ after the step and max |θa|
    (max |θb| with an fls_b); then the plant's true a and b.
    Last, every plant state as ``plant[<state name>]``.
    """
    names = ["t"]
    cols = [result.t]
    for c, ch in enumerate(result.scenario.config.channels):
        names += [f"r[{ch.name}]", f"y[{ch.name}]", f"y_true[{ch.name}]"]
        cols += [result.r[:, c], result.y[:, c], result.y_true[:, c]]
        names += [f"xhat[{ch.name}][{j}]" for j in range(ch.order)]
        cols += list(result.xhat[c].T)
        names += [f"x[{ch.name}][{j}]" for j in range(ch.order)]
        cols += list(result.x[c].T)
        names += [f"u[{ch.name}]", f"a_hat[{ch.name}]", f"b_hat[{ch.name}]"]
        cols += [result.u[:, c], result.a_hat[:, c], result.b_hat[:, c]]
        if result.reports_adaptation:
            series = ["s", "u_s", "Ja", "Jb", "delta", "theta_a_max_abs"] + (["theta_b_max_abs"] if ch.fls_b else [])
            names += [f"{name}[{ch.name}]" for name in series]
            cols += [getattr(result, name)[:, c] for name in series]
        names += [f"a[{ch.name}]", f"b[{ch.name}]"]
        cols += [result.a_true[:, c], result.b_true[:, c]]
    names += [f"plant[{name}]" for name in result.scenario.plant.state_names]
    cols += list(result.plant_state.T)
    return names, np.column_stack(cols)[: result.steps]


def write_outputs(result: SimResult, out_dir: Path, plots: bool = True) -> list[Path]:
    """metrics.json, trace.csv and the PNG plots; each file written atomically. Also kept in ``result.files``."""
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
    result.files = written
    return written
