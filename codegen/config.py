"""The controller design file (TOML): reading, defaults and validation.

One file describes a controller and its test scenario (see README, "Config
format"). Every key is checked once, here, when the file is read, with the
readers of :mod:`codegen.validate`; the owners of a concept read its table:
:meth:`codegen.fls.IT3FLS.from_spec` the FLS memberships,
:func:`codegen.reference.read_reference` a reference,
:func:`codegen.plants.read_disturbance` the disturbance,
:func:`codegen.plants.read_noise` the measurement noise, a built-in model's
``param_schema`` its parameters, :mod:`codegen.plant_sources` a plant given as
equations or Python; :func:`read_robot` the optional ``[robot]`` of the patrol
robot firmware (:class:`RobotConfig`, used by :mod:`codegen.robot`). With a
plant, each channel's order is the relative degree of its output
(:func:`codegen.plant_model.channel_dynamics`). An unknown or invalid key raises
:class:`ConfigError` with the dotted key path from the root; :func:`load_config`
adds the file, and the CLI prints both on one line and exits with status 2.
"""

from __future__ import annotations

import copy
import math
import re
import sys
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable

import casadi as ca

from . import plant_sources
from .errors import ConfigError, config_file, counted
from .fls import DEFAULT_SIGMA, IT3FLS
from .plant_model import ChannelDynamics, PlantModel, PlantModelError, channel_dynamics
from .plants import PLANT_MODELS, Disturbance, Noise, read_disturbance, read_noise
from .profile import signal_names
from .radio import RadioConfig, read_radio
from .reference import ConstantReference, Reference, read_reference
from .validate import (Table, as_given, at_least, boolean, c_name, choice, integer, is_real, key_field,
                       non_negative, number, positive, range_pair, read_fields, square_matrix, string, vector)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

# Limits on every size and count of a design file, so that reading and checking it takes seconds
# whatever it holds (issue 11); each is far beyond what a microcontroller's controller can use.
MAX_CONFIG_BYTES = 1 << 20    # of the file itself
MAX_CHANNELS = 16
MAX_ORDER = 8                 # of a channel (without a plant; with one, the model's relative degree)
MAX_FLS_INPUTS = 12
MAX_SETS = 32                 # per FLS input
MAX_RULES = 4096              # per FLS: the product of its sets
MAX_SLICES = 16               # sigma levels of a type-3 FLS
MAX_SUBSTEPS = 1000           # RK4 steps of the plant per period

BOUND_METHODS = ("projection", "leakage")
ADAPTIVE_LAWS = ("robust", "paper")     # docs/design.md, "Robust adaptive laws"
THETA_LIMIT = 1e3             # default far end of a consequent box
U_LIMIT = 1e6                 # the control limits +-U_LIMIT of a channel that gives no u_limit


# --------------------------------------------------------------------------
# The parsed design
# --------------------------------------------------------------------------

@dataclass
class FLSInput:
    """One normalised FLS input: an estimated state or another channel's control."""
    source: str            # "state" or "control"
    channel: int           # index of the channel the signal belongs to
    state: int             # state index for "state" inputs (0 = output), else -1
    scale: float           # the input is signal / scale, then clamped to [-1, 1]
    label: str             # e.g. "xhat[joint1][1]" or "u[joint2]"


@dataclass
class FLSConfig:
    """An IT3FLS approximating a(x) or b(x) of one channel."""
    function: str          # "a" or "b"
    inputs: list[FLSInput]
    fls: IT3FLS            # the memberships, validated by IT3FLS.from_spec
    theta0: float
    theta_range: tuple[float, float]
    key: str               # key path, for messages

    @property
    def kind(self) -> str:
        return self.fls.kind

    def spec(self, kind: str | None = None) -> dict:
        """The :meth:`codegen.fls.IT3FLS.from_spec` dictionary (of another ``kind`` if given)."""
        return {**self.fls.spec, "kind": kind or self.kind}


@dataclass
class AdaptationConfig:
    """Rates of (36), (38) and how every adaptive quantity is kept bounded.

    A rate of None is the design's (``codegen.design.adaptation_rates``, "auto" in the config).
    """
    gamma_theta_a: float | None
    gamma_theta_b: float | None
    gamma_Ja: float | None
    gamma_Jb: float | None
    gamma_delta: float | None
    law: str               # "robust" ((38) takes |s| through a dead zone) or "paper" ((36), (38) as printed)
    dead_zone: float | None   # of the robust law, in units of the output; None: from [plant.noise]
    bound: str             # "projection" (box) or "leakage" (sigma-modification)
    leakage: float         # sigma of the leakage term, 1/s
    Ja0: float
    Jb0: float
    delta0: float
    J_max: float           # projection box [0, J_max] for Ja and Jb
    delta_max: float       # projection box [0, delta_max] for delta


@dataclass
class CompensatorConfig:
    """The adaptive compensator u_s of (40)/(56)."""
    width: float           # tanh boundary layer: tanh(s / width)
    epsilon: float         # denominator guard |s| + epsilon of the cross term
    cross_term: bool       # include  e^T Pc Lo e~_1 / (|s| + eps)
    surrogate_gain: float | None   # kappa in s = kappa * e~_1; None = DC-matched


@dataclass
class ChannelConfig:
    name: str
    order: int
    output: str
    input: str
    controller_poles: list[complex] | None
    observer_poles: list[complex] | None
    Kc: list[float] | None
    Lo: list[float] | None
    Qc: list[list[float]]
    Qo: list[list[float]]
    epsilon: float
    b: float | None        # known input gain, or None when fls_b estimates it
    b_min: float           # |b̂| >= b_min (errata (24))
    b_sign: int            # the known sign of b (+1 or -1): of b, or of fls_b's box
    u_range: tuple[float, float]
    fls_a: FLSConfig
    fls_b: FLSConfig | None
    adaptation: AdaptationConfig
    compensator: CompensatorConfig
    reference: Reference
    key: str
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)   # [channel.ranges], by signal


@dataclass
class PlantConfig:
    model: str                          # a key of PLANT_MODELS, "equations" or "file.py:function"
    params: dict[str, float]            # built in: checked overrides of the model's param_schema
    initial_state: list[float] | None   # None: the model's default
    substeps: int
    disturbance: Disturbance
    noise: Noise = Noise()              # added to the measured outputs only
    dynamics: PlantModel = field(repr=False, default=None)
    channels: tuple[ChannelDynamics, ...] = ()   # per config channel, from the model (parse_config)
    fingerprint: str = ""               # SHA-256 of a Python model's file (the profile cache's key)

    @property
    def seed(self) -> int:
        return self.disturbance.seed


@dataclass
class Config:
    source: str
    ts: float
    duration: float
    channels: list[ChannelConfig]
    plant: PlantConfig | None          # None: no model (check, generate with --profile-from)
    raw: dict = field(repr=False, default_factory=dict)
    robot: RobotConfig | None = None   # [robot]: the patrol robot firmware (codegen/robot.py); None: no robot
    radio: RadioConfig | None = None   # [radio]: the NRF24L01 link (codegen/radio.py); None: no radio


# --------------------------------------------------------------------------
# Readers for the sections
# --------------------------------------------------------------------------

def _poles(n: int) -> Callable[[Any, str], list[complex]]:
    """n poles: numbers, or [re, im] pairs standing for re +- j im."""
    def read(value: Any, key: str) -> list[complex]:
        if not isinstance(value, list):
            raise ConfigError(key, "expected a list of poles")
        poles: list[complex] = []
        for i, p in enumerate(value):
            if is_real(p):
                poles.append(complex(float(p)))
            else:
                re, im = vector(2)(p, f"{key}[{i}]")
                poles += [complex(re, im), complex(re, -im)]
        if len(poles) != n:
            raise ConfigError(key, f"expected {counted(n, 'pole')} for order {n}, got {len(poles)}")
        for p in poles:
            if p.real >= 0:
                raise ConfigError(key, f"pole {p:g} is not in the open left half-plane (not Hurwitz)")
        return poles
    return read


def _read_fls(table: Table, function: str, channel_index: int, channel_names: list[str],
              orders: list[int], b_min: float | None = None) -> FLSConfig:
    """An FLS table: its inputs here, its memberships by IT3FLS.from_spec (the spec's validator);
    fls_b's consequent box by :func:`_b_box` with the channel's ``b_min``."""
    raw_inputs = table.get("inputs", as_given)
    if not isinstance(raw_inputs, list) or not raw_inputs:
        raise ConfigError(table.key("inputs"), "expected a non-empty list of input tables")
    if len(raw_inputs) > MAX_FLS_INPUTS:
        raise ConfigError(table.key("inputs"), f"{len(raw_inputs)} inputs, more than {MAX_FLS_INPUTS}")
    inputs = [_read_fls_input(Table(item, f"{table.key('inputs')}[{i}]"), channel_index, channel_names, orders)
              for i, item in enumerate(raw_inputs)]
    n = len(inputs)

    if table.has("centers"):
        centers = table.get("centers", as_given)
        if isinstance(centers, list) and centers and all(is_real(c) for c in centers):
            centers = [centers] * n
        if not isinstance(centers, list) or len(centers) != n:
            raise ConfigError(table.key("centers"),
                              f"expected one list of centers, or {counted(n, 'list')} (one per input)")
        sets = table.get("sets", _set_counts(n), None)       # centers give the sets; a given one must agree
        if sets is not None and sets != [len(c) if isinstance(c, list) else 1 for c in centers]:
            raise ConfigError(table.key("sets"), f"{sets} disagrees with the number of centers per input; "
                                                 "give one of sets and centers")
    else:
        sets = table.get("sets", _set_counts(n), [3] * n)
        centers = [[-1.0 + 2.0 * j / (p - 1) for j in range(p)] for p in sets]
    # Paper, Examples 3-4: centers -1, 0, 1 with upper/lower widths 0.8/0.4,
    # i.e. 0.8 and 0.4 times the spacing of the centers (one width per input).
    n_sets = [len(c) if isinstance(c, list) else 1 for c in centers]
    _check_rule_count(n_sets, table.key("centers" if table.has("centers") else "sets"))
    spacing = [2.0 / (p - 1) if p > 1 else 1.0 for p in n_sets]
    spec = {
        "kind": table.get("kind", as_given, "type3"),
        "centers": centers,
        "lower_width": table.get("lower_width", as_given, [0.4 * d for d in spacing]),
        "upper_width": table.get("upper_width", as_given, [0.8 * d for d in spacing]),
        "sigma": table.get("sigma", as_given, DEFAULT_SIGMA),
    }
    if isinstance(spec["sigma"], list) and len(spec["sigma"]) > MAX_SLICES:
        raise ConfigError(table.key("sigma"), f"{len(spec['sigma'])} slices, more than {MAX_SLICES}")
    try:
        fls = IT3FLS.from_spec(spec)
    except ConfigError as err:
        raise err.with_prefix(table.path) from None
    if function == "a":
        theta0 = table.get("theta0", number, 0.0)
        theta_range = table.get("theta_range", range_pair, (-THETA_LIMIT, THETA_LIMIT))
        if not theta_range[0] <= theta0 <= theta_range[1]:
            raise ConfigError(table.key("theta0"), f"{theta0:g} is outside theta_range {list(theta_range)}")
    else:
        theta0, theta_range = _b_box(table, b_min)
    table.finish()
    return FLSConfig(function, inputs, fls, theta0, theta_range, table.path)


def _b_box(table: Table, b_min: float) -> tuple[float, tuple[float, float]]:
    """theta0 and the box of fls_b's consequents: on the side of 0 of b's known sign, |θb| >= b_min.

    The side is theta_range's (a range across 0 is refused), else theta0's, else positive; the part
    of the range nearer 0 than b_min is cut off (errata (24)). theta0 defaults to the box's value
    nearest sign(b) 1.
    """
    theta0 = table.get("theta0", number, None)
    if table.has("theta_range"):
        low, high = table.get("theta_range", range_pair)
        if low < 0.0 < high:
            raise ConfigError(table.key("theta_range"), f"[{low:g}, {high:g}] contains 0: "
                              "the sign of b must be known: give a range on one side of 0")
        sign = 1 if low >= 0.0 else -1
    elif theta0 == 0.0:
        raise ConfigError(table.key("theta0"), "0 gives no sign of b: give a nonzero theta0 or a theta_range")
    else:
        sign = -1 if theta0 is not None and theta0 < 0.0 else 1
        low, high = (0.0, THETA_LIMIT) if sign > 0 else (-THETA_LIMIT, 0.0)
    box = (max(low, b_min), high) if sign > 0 else (low, min(high, -b_min))
    if not box[0] < box[1]:
        raise ConfigError(table.key("theta_range"), f"[{low:g}, {high:g}] has no part beyond b_min = {b_min:g}")
    if theta0 is None:
        theta0 = min(max(float(sign), box[0]), box[1])
    elif not box[0] <= theta0 <= box[1]:
        raise ConfigError(table.key("theta0"), f"{theta0:g} is outside [{box[0]:g}, {box[1]:g}] (b_min applies)")
    return theta0, box


def _set_counts(n: int) -> Callable[[Any, str], list[int]]:
    """Sets per input of an FLS with n inputs: one count for all, or a list of one per input; each in
    2 .. MAX_SETS."""
    count = at_least(2, MAX_SETS)

    def read(value: Any, key: str) -> list[int]:
        if not isinstance(value, list):
            return [count(value, key)] * n
        if len(value) != n:
            raise ConfigError(key, f"expected one count per input ({n}), got {len(value)}")
        return [count(v, f"{key}[{i}]") for i, v in enumerate(value)]
    return read


def _check_rule_count(n_sets: list[int], key: str) -> None:
    """At most MAX_SETS sets per input and MAX_RULES rules (their product) in one FLS."""
    for i, p in enumerate(n_sets):
        if p > MAX_SETS:
            raise ConfigError(key, f"input {i} has {p} sets, more than {MAX_SETS}")
    rules = math.prod(n_sets)
    if rules > MAX_RULES:
        raise ConfigError(key, f"sets {n_sets} make {rules:,} rules, more than {MAX_RULES:,}")


def _read_fls_input(table: Table, own: int, names: list[str], orders: list[int]) -> FLSInput:
    scale = table.get("scale", positive)
    if table.has("control"):
        name = table.get("control", string)
        if name not in names:
            raise ConfigError(table.key("control"), f"no channel named {name!r}")
        index = names.index(name)
        if index == own:
            raise ConfigError(table.key("control"),
                              "a channel's own control is not an FLS input (algebraic loop)")
        if table.has("state") or table.has("channel"):
            raise ConfigError(table.path, "give either control or channel/state, not both")
        table.finish()
        return FLSInput("control", index, -1, scale, f"u[{name}]")
    channel = own
    if table.has("channel"):
        name = table.get("channel", string)
        if name not in names:
            raise ConfigError(table.key("channel"), f"no channel named {name!r}")
        channel = names.index(name)
    state = table.get("state", at_least(0))
    if state >= orders[channel]:
        raise ConfigError(table.key("state"),
                          f"channel {names[channel]!r} has states 0..{orders[channel] - 1}, got {state}")
    table.finish()
    return FLSInput("state", channel, state, scale, f"xhat[{names[channel]}][{state}]")


def _rate(value: Any, key: str) -> float | None:
    """A rate of (36), (38): a number >= 0, or "auto", the design's (None)."""
    return None if value == "auto" else non_negative(value, key)


def _read_adaptation(table: Table, has_b_fls: bool) -> AdaptationConfig:
    cfg = AdaptationConfig(
        gamma_theta_a=table.get("gamma_theta_a", _rate, None),
        gamma_theta_b=table.get("gamma_theta_b", _rate, None),
        gamma_Ja=table.get("gamma_Ja", _rate, None),
        gamma_Jb=table.get("gamma_Jb", _rate, None),
        gamma_delta=table.get("gamma_delta", _rate, None),
        law=table.get("law", choice(ADAPTIVE_LAWS), "robust"),
        dead_zone=table.get("dead_zone", non_negative, None),
        bound=table.get("bound", choice(BOUND_METHODS), "projection"),
        leakage=table.get("leakage", non_negative, 0.0),
        Ja0=table.get("Ja0", non_negative, 0.0),
        Jb0=table.get("Jb0", non_negative, 0.0),
        delta0=table.get("delta0", non_negative, 0.0),
        J_max=table.get("J_max", positive, 100.0),
        delta_max=table.get("delta_max", positive, 100.0),
    )
    if cfg.bound == "leakage" and cfg.leakage <= 0:
        raise ConfigError(table.key("leakage"), "bound = \"leakage\" needs leakage > 0")
    if not has_b_fls and (cfg.gamma_theta_b or cfg.gamma_Jb) and (
            table.has("gamma_theta_b") or table.has("gamma_Jb")):
        raise ConfigError(table.key("gamma_theta_b"), "b is known (no fls_b): b rates do not apply")
    if not has_b_fls:
        cfg = replace(cfg, gamma_theta_b=0.0, gamma_Jb=0.0)
    if cfg.law == "paper" and cfg.dead_zone is not None:
        raise ConfigError(table.key("dead_zone"), 'the dead zone is part of law = "robust"')
    for name, value, limit in (("Ja0", cfg.Ja0, cfg.J_max), ("Jb0", cfg.Jb0, cfg.J_max),
                               ("delta0", cfg.delta0, cfg.delta_max)):
        if value > limit:
            raise ConfigError(table.key(name), f"{value:g} exceeds its bound {limit:g}")
    table.finish()
    return cfg


def _read_compensator(table: Table) -> CompensatorConfig:
    def gain(value: Any, key: str) -> float | None:
        if value == "dc":
            return None
        return positive(value, key)

    cfg = CompensatorConfig(
        width=table.get("width", positive, 1.0),
        epsilon=table.get("epsilon", positive, 1e-3),
        cross_term=table.get("cross_term", boolean, True),
        surrogate_gain=table.get("surrogate_gain", gain, None),
    )
    table.finish()
    return cfg


def _read_channel(table: Table, index: int, names: list[str], orders: list[int]) -> ChannelConfig:
    name = names[index]
    table.get("name", string)       # read (and checked as a name) by parse_config
    n = orders[index]
    table.get("order", at_least(1), None)
    output = table.get("output", string)
    input_name = table.get("input", string)
    gains = {}
    for poles_key, gain_key in (("controller_poles", "Kc"), ("observer_poles", "Lo")):
        if table.has(poles_key) == table.has(gain_key):
            raise ConfigError(table.key(gain_key), f"give exactly one of {poles_key} and {gain_key}")
        gains[poles_key] = table.get(poles_key, _poles(n), None)
        gains[gain_key] = table.get(gain_key, vector(n), None)
    b = table.get("b", number, None)
    if b == 0.0:
        raise ConfigError(table.key("b"), "b = 0: the input does not act on the output")
    b_min = table.get("b_min", positive, 1e-2)
    fls_a = _read_fls(table.table("fls_a", required=True), "a", index, names, orders)
    fls_b_table = table.table("fls_b")
    if (b is None) == (fls_b_table is None):
        raise ConfigError(table.key("b"), "give either a known input gain b or an fls_b to estimate it")
    fls_b = _read_fls(fls_b_table, "b", index, names, orders, b_min) if fls_b_table else None
    b_sign = (1 if b > 0 else -1) if fls_b is None else (1 if fls_b.theta_range[0] > 0 else -1)
    reference = table.get("reference", lambda v, k: read_reference(v, k, n), ConstantReference())
    channel = ChannelConfig(
        name=name, order=n, output=output, input=input_name,
        controller_poles=gains["controller_poles"], observer_poles=gains["observer_poles"],
        Kc=gains["Kc"], Lo=gains["Lo"],
        Qc=table.get("Qc", square_matrix(n), square_matrix(n)(1.0, "Qc")),
        Qo=table.get("Qo", square_matrix(n), square_matrix(n)(1.0, "Qo")),
        epsilon=table.get("epsilon", positive, 1e-3),
        b=b, b_min=b_min, b_sign=b_sign,
        u_range=table.get("u_limit", range_pair, (-U_LIMIT, U_LIMIT)),
        fls_a=fls_a, fls_b=fls_b,
        adaptation=_read_adaptation(table.section("adaptation"), fls_b is not None),
        compensator=_read_compensator(table.section("compensator")),
        reference=reference,
        key=table.path,
        ranges=_read_ranges(table.section("ranges"), n),
    )
    table.finish()
    return channel


def _read_ranges(table: Table, order: int) -> dict[str, tuple[float, float]]:
    """``[channel.ranges]``: a ``[low, high]`` (or ``L`` for ``[-L, L]``) per signal of the step, by its
    name in :func:`codegen.profile.signal_names` (docs/fixed-point.md, "Ranges")."""
    known = signal_names(order)
    for name in table.names():
        if name not in known:
            raise ConfigError(table.key(name), f"unknown signal; the signals are {', '.join(known)}")
    return {name: table.get(name, range_pair) for name in table.names()}


def _state_vector(names: list[str]) -> Callable[[Any, str], list[float]]:
    """One finite number per state of ``names``."""
    def read(value: Any, key: str) -> list[float]:
        if not isinstance(value, list) or len(value) != len(names) or not all(map(is_real, value)):
            raise ConfigError(key, f"must be {len(names)} finite numbers [{', '.join(names)}], got {value!r}")
        return [float(v) for v in value]
    return read


def read_plant(value: Any, key: str, base_dir: Path = Path(".")) -> PlantConfig:
    """The plant table at ``key``: a built-in model checked against its schema, equations, or a
    Python file (relative to ``base_dir``); its channels are derived later (:func:`parse_config`)."""
    table = Table(value, key)
    model = table.get("model", string)
    fingerprint = ""
    if model in PLANT_MODELS:
        builtin = PLANT_MODELS[model]
        params_table = table.section("params")
        given = {name: params_table.get(name, p.read, None) for name, p in builtin.param_schema.items()}
        params_table.finish(f"parameter of {model}")
        params = {name: value for name, value in given.items() if value is not None}
        dynamics = builtin.model(params)
    elif model == "equations":
        params = plant_sources.read_params(table.section("params"))
        dynamics = plant_sources.equations_model(table, params)
    elif plant_sources.is_python_model(model):
        params = plant_sources.read_params(table.section("params"))
        dynamics, fingerprint = plant_sources.python_model(model, params, base_dir, table.key("model"))
    else:
        raise ConfigError(table.key("model"), f"must be one of {', '.join(PLANT_MODELS)}, \"equations\" or "
                                              f"\"file.py:function\", got {model!r}")
    plant_sources.checked(dynamics, table.key("model"))
    cfg = PlantConfig(
        model=model, params=params,
        initial_state=table.get("initial_state", _state_vector(dynamics.states), None),
        substeps=table.get("substeps", at_least(1, MAX_SUBSTEPS), 4),
        disturbance=table.get("disturbance", lambda v, k: read_disturbance(v, k, dynamics.inputs), Disturbance()),
        noise=table.get("noise", lambda v, k: read_noise(v, k, list(dynamics.outputs)), Noise()),
        dynamics=dynamics, fingerprint=fingerprint,
    )
    table.finish()
    return cfg


def _channel_dynamics(plant: PlantConfig, tables: list[Table]) -> tuple[ChannelDynamics, ...]:
    """Each channel's (output, input) checked against the plant, and its dynamics from the model.

    The controller is square: one channel per plant input, every input driven.
    """
    model = plant.dynamics
    driven: dict[str, str] = {}
    channels = []
    for t in tables:
        output, input_name = t.get("output", string), t.get("input", string)
        if output not in model.outputs:
            raise ConfigError(t.key("output"), f"the plant has outputs {', '.join(model.outputs)}, got {output!r}")
        if input_name not in model.inputs:
            raise ConfigError(t.key("input"), f"the plant has inputs {', '.join(model.inputs)}, got {input_name!r}")
        if input_name in driven:
            raise ConfigError(t.key("input"), f"input {input_name!r} is driven by two channels "
                                              f"({driven[input_name]} and {t.path}): one channel per input")
        driven[input_name] = t.path
        try:
            channels.append(channel_dynamics(model, output, input_name))
        except PlantModelError as err:
            raise ConfigError(t.path, str(err)) from None
    idle = [name for name in model.inputs if name not in driven]
    if idle:
        raise ConfigError("channel", f"the plant has {len(model.inputs)} inputs and {len(tables)} "
                                     f"channel{'s' if len(tables) != 1 else ''}; no channel drives "
                                     f"{', '.join(idle)} (one channel per input)")
    return tuple(channels)


def _check_noise_outputs(plant: PlantConfig) -> None:
    """Every output named in ``[plant.noise] std`` is measured by a channel."""
    std = plant.noise.std
    measured = [ch.output for ch in plant.channels]
    for name in std if isinstance(std, dict) else ():
        if name not in measured:
            raise ConfigError(f"plant.noise.std.{name}", f"no channel measures output {name!r} "
                                                         f"(the channels measure {', '.join(measured)})")


def _orders(tables: list[Table], plant: PlantConfig | None) -> list[int]:
    """Each channel's order: the model's relative degree (a given ``order`` must agree), else ``order``."""
    orders = []
    for i, t in enumerate(tables):
        if plant is None:
            if not t.has("order"):
                raise ConfigError(t.key("order"), "is required without a [plant] (with one, it is the "
                                                  "relative degree of the model)")
            orders.append(t.get("order", at_least(1, MAX_ORDER)))
            continue
        ch = plant.channels[i]
        given = t.get("order", at_least(1), None)
        if given is not None and given != ch.order:
            raise ConfigError(t.key("order"), f"the model gives order {ch.order}: input {ch.input!r} first appears in "
                                              f"derivative {ch.order} of output {ch.output!r} (its relative degree); "
                                              f"got {given} (leave order out to take the model's)")
        orders.append(ch.order)
    return orders


def model_gains_at_x0(plant: PlantConfig) -> list[tuple[float, float]]:
    """(a(x0), b(x0)) of each channel at the initial state, t = 0, zero inputs."""
    model = plant.dynamics
    x0 = plant.initial_state if plant.initial_state is not None else model.default_initial_state()
    fn = ca.Function("ab", [model.x_vector, model.t, model.u_vector],
                     [ca.vertcat(*[ch.a for ch in plant.channels]), ca.vertcat(*[ch.b for ch in plant.channels])])
    a, b = fn(x0, 0.0, [0.0] * len(model.inputs))
    return [(float(a[i]) + 0.0, float(b[i]) + 0.0) for i in range(len(plant.channels))]    # + 0.0: no -0


def _check_gain_signs(plant: PlantConfig, channels: list[ChannelConfig]) -> None:
    """A known b, or the box of fls_b, has the sign of the model's b(x0)."""
    for ch, (_, b_x0) in zip(channels, model_gains_at_x0(plant)):
        if b_x0 != 0.0 and ch.b_sign != (1 if b_x0 > 0 else -1):
            key, given = ((f"{ch.key}.b", f"b = {ch.b:g}") if ch.b is not None else
                          (f"{ch.fls_b.key}.theta_range", f"the box of fls_b is {list(ch.fls_b.theta_range)}"))
            raise ConfigError(key, f"the sign of b is wrong: the model's b(x0) = {b_x0:.6g} for output "
                                   f"{ch.output!r} and input {ch.input!r}, {given}")


# --------------------------------------------------------------------------
# The robot ([robot]): the patrol robot firmware's constants (codegen/robot.py) and the virtual robot's
# physics (codegen/virtual_robot.py)
# --------------------------------------------------------------------------

GRAVITY = 9.80665                         # m/s^2: the MPU6050's g
MEASUREMENTS = ("range", "odometry", "fused")     # the order of measure.h's MEASURE_* values
ON_FAULT = ("stop", "disable")                    # ROBOT_ON_FAULT_STOP 0, ROBOT_ON_FAULT_DISABLE 1
MICROSTEPS = (1, 2, 4, 8, 16, 32, 64, 128, 256)
ACCEL_RANGES_G = (2, 4, 8, 16)                    # MPU6050 ACCEL_CONFIG.AFS_SEL 0..3
GYRO_RANGES_DPS = (250, 500, 1000, 2000)          # MPU6050 GYRO_CONFIG.FS_SEL 0..3
IMU_AXES = ("x", "y", "z")
MAX_CALIBRATION_POINTS = 32
MAX_VOLTS = 5.0                                   # the AVR's ADC reference; the STM32's (3.3 V) is lower
ROBOT_TS_RANGE = (1e-4, 1.0)                      # s: 100 us .. 1 s

# The default rangefinder curve, (volts, metres): datasheet-like, not a calibration of any unit.
# V = a / (L + c) + b through the typical values of Sharp's GP2Y0A02YK0F datasheet ("Electro-optical
# characteristics": Vo = 0.4 V at L = 150 cm, a change of 2.05 V from 150 cm to 20 cm, so 2.45 V at
# 20 cm) and an assumed 1.25 V at 50 cm for the middle of the curve's 1/L-like shape (a = 0.9132 V m,
# c = 0.1508 m, b = -0.1532 V). Calibrate your own sensor and give its curve.
SHARP_GP2Y0A02_CURVE = ((2.883, 0.15), (2.450, 0.20), (2.125, 0.25), (1.873, 0.30), (1.505, 0.40),
                        (1.250, 0.50), (1.063, 0.60), (0.920, 0.70), (0.807, 0.80), (0.716, 0.90),
                        (0.640, 1.00), (0.523, 1.20), (0.400, 1.50))


def _int_choice(options: tuple[int, ...]) -> Callable[[Any, str], int]:
    """An integer among ``options`` (a bool or a float is refused, even 2.0)."""
    def read(value: Any, key: str) -> int:
        value = integer(value, key)
        if value not in options:
            raise ConfigError(key, f"must be one of {', '.join(map(str, options))}, got {value}")
        return value
    return read


def _robot_ts(value: Any, key: str) -> float:
    """The robot's period: a whole number of microseconds (ROBOT_TS_US) in ROBOT_TS_RANGE."""
    ts = positive(value, key)
    low, high = ROBOT_TS_RANGE
    if not low <= ts <= high:
        raise ConfigError(key, f"must be in [{low:g}, {high:g}] s, got {ts:g}")
    if abs(ts * 1e6 - round(ts * 1e6)) > 1e-6:
        raise ConfigError(key, f"must be a whole number of microseconds (the firmware's period), got {ts:g} s")
    return ts


def _median(value: Any, key: str) -> int:
    n = integer(value, key, 1, 7)                 # SHARP_MEDIAN_MAX (sharp.h)
    if n % 2 == 0:
        raise ConfigError(key, f"must be odd (a median of an odd count), got {n}")
    return n


def _calibration(value: Any, key: str) -> tuple[tuple[float, float], ...]:
    """[volts, metres] pairs, metres increasing and volts decreasing (the Sharp's curve), whole millivolts
    and micrometres apart, volts in (0, MAX_VOLTS]."""
    if not isinstance(value, list) or not 2 <= len(value) <= MAX_CALIBRATION_POINTS:
        raise ConfigError(key, f"expected 2 to {MAX_CALIBRATION_POINTS} [volts, metres] pairs, got {value!r}")
    points = []
    for i, pair in enumerate(value):
        volts, metres = vector(2)(pair, f"{key}[{i}]")
        if not 0.0 < volts <= MAX_VOLTS or metres <= 0.0:
            raise ConfigError(f"{key}[{i}]", f"volts must be in (0, {MAX_VOLTS:g}] and metres > 0, got {pair!r}")
        if points and not (round(metres * 1e6) > round(points[-1][1] * 1e6)
                           and round(volts * 1e3) < round(points[-1][0] * 1e3)):
            raise ConfigError(f"{key}[{i}]", "the curve must be monotonic: metres increasing and volts decreasing "
                                             f"(by at least 1 um and 1 mV) from point to point, got {pair!r} after "
                                             f"{list(points[-1])!r}")
        points.append((volts, metres))
    return tuple(points)


@dataclass(frozen=True)
class RangefinderConfig:
    """[robot.rangefinder]: the Sharp facing the wall; y = wall_distance - distance."""
    wall_distance: float = key_field(0.8, positive)      # m, rangefinder to the wall at y = 0
    min_distance: float = key_field(0.2, positive)       # m, the valid window of a reading
    max_distance: float = key_field(1.5, positive)
    median: int = key_field(5, _median)                   # samples in the median filter
    calibration: tuple[tuple[float, float], ...] = key_field(SHARP_GP2Y0A02_CURVE, _calibration)


@dataclass(frozen=True)
class ObstacleConfig:
    """[robot.obstacle]: the second Sharp (same curve), looking ahead."""
    distance: float = key_field(0.25, non_negative)      # m: closer is a fault; 0: no obstacle sensor


@dataclass(frozen=True)
class LostStepsConfig:
    """[robot.lost_steps]"""
    threshold: float = key_field(0.04, positive)         # m: |odometry y - rangefinder y| beyond it: a fault


@dataclass(frozen=True)
class ImuConfig:
    """[robot.imu]: the MPU6050's configuration and how it is mounted."""
    dlpf: int = key_field(3, at_least(0, 6))              # CONFIG.DLPF_CFG
    accel_range_g: int = key_field(2, _int_choice(ACCEL_RANGES_G))
    gyro_range_dps: int = key_field(250, _int_choice(GYRO_RANGES_DPS))
    axis: str = key_field("x", choice(IMU_AXES))          # the sensor axis along the drive
    sign: int = key_field(1, _int_choice((1, -1)))        # +1: that axis points forwards


@dataclass(frozen=True)
class FusedConfig:
    """[robot.fused]: the complementary filter of measurement = "fused" (measure.h)."""
    crossover: float = key_field(2.0, positive)           # rad/s: the rangefinder below, the IMU above
    damping: float = key_field(0.7, positive)


@dataclass(frozen=True)
class VirtualRobotConfig:
    """[robot.virtual]: the virtual robot's physics (codegen/virtual_robot.py); not in the firmware."""
    holding_torque: float = key_field(0.45, positive)     # N m per motor
    rotor_inertia: float = key_field(5.7e-6, positive)    # kg m^2
    pull_out_speed: float = key_field(60.0, positive)     # rad/s at which the torque halves
    motor_damping: float = key_field(0.002, non_negative)  # N m s/rad
    slope: float = key_field(0.0, number)                 # deg, of the floor (checked in read_robot)
    range_noise: float = key_field(0.01, non_negative)    # V rms on the rangefinder output
    imu_accel_noise: float = key_field(0.05, non_negative)    # m/s^2 rms
    imu_accel_bias: float = key_field(0.1, number)            # m/s^2
    imu_gyro_noise: float = key_field(0.01, non_negative)     # rad/s rms
    seed: int = key_field(0, at_least(0))                 # default: the config's disturbance seed


@dataclass(frozen=True)
class RobotConfig:
    """[robot]: the patrol robot (docs/robot.md). Lengths in m, the period in s."""
    ts: float                  # the robot's control period: its controller is designed at it (design_config)
    measurement: str           # what y is: "odometry", "range" or "fused" (measure.h)
    wheel_diameter: float      # m
    steps_per_rev: int         # full steps per wheel revolution
    microsteps: int            # per full step
    mass: float                # kg: u (N) -> acceleration
    max_step_rate: int         # microsteps/s
    max_acceleration: float    # m/s^2 (also the controlled stop's deceleration)
    telemetry_rate: float      # Hz: a frame every telemetry_every periods
    on_fault: str              # "stop" (controlled stop, then drivers off) or "disable" (drivers off at once)
    fault_periods: int         # consecutive bad periods of a sensor before its fault
    reference_bytes: int       # flash budget of the on-board reference's table
    reference_tolerance: float     # a coarser table is taken when its error is below this (relative)
    rangefinder: RangefinderConfig
    obstacle: ObstacleConfig
    lost_steps: LostStepsConfig
    imu: ImuConfig
    fused: FusedConfig
    virtual: VirtualRobotConfig

    @property
    def metres_per_microstep(self) -> float:
        return math.pi * self.wheel_diameter / (self.steps_per_rev * self.microsteps)

    @property
    def telemetry_every(self) -> int:
        """Periods between telemetry frames."""
        return round(1.0 / (self.telemetry_rate * self.ts))

    @property
    def fused_gains(self) -> tuple[float, float]:
        """(K1, K2) of the complementary filter per period: K1 = 2 zeta w ts, K2 = w^2 ts (1/s)."""
        w = self.fused.crossover
        return 2.0 * self.fused.damping * w * self.ts, w * w * self.ts


Q16 = 1 << 16


def _plant_mass(plant: PlantConfig | None) -> float | None:
    """The plant's parameter m (a built-in model's default unless given), if it has one."""
    if plant is None:
        return None
    params = (PLANT_MODELS[plant.model].defaults() if plant.model in PLANT_MODELS else {}) | plant.params
    return params.get("m")


def _section(table: Table, name: str, cls: type) -> Any:
    """A [robot.<name>] dataclass of key_fields, every key checked, unknown ones refused."""
    sub = table.section(name)
    value = cls(**read_fields(sub, fields(cls)))
    sub.finish(f"key of [robot.{name}]")
    return value


def read_robot(value: Any, key: str, plant: PlantConfig | None) -> RobotConfig:
    """The [robot] table at ``key``; every key checked here, ConfigError naming it (docs/robot.md)."""
    table = Table(value, key)
    mass_default = _plant_mass(plant)
    ts = table.get("ts", _robot_ts, 0.0025)
    robot = RobotConfig(
        ts=ts,
        measurement=table.get("measurement", choice(MEASUREMENTS), "odometry"),
        wheel_diameter=table.get("wheel_diameter", positive, 0.07),
        steps_per_rev=table.get("steps_per_rev", at_least(1, 10_000), 200),
        microsteps=table.get("microsteps", _int_choice(MICROSTEPS), 4),
        mass=(table.get("mass", positive) if mass_default is None else
              table.get("mass", positive, mass_default)),
        max_step_rate=table.get("max_step_rate", at_least(1, 65_535), 4400),
        max_acceleration=table.get("max_acceleration", positive, 4.0),
        telemetry_rate=table.get("telemetry_rate", positive, 50.0),
        on_fault=table.get("on_fault", choice(ON_FAULT), "stop"),
        fault_periods=table.get("fault_periods", at_least(1, 255), 5),
        reference_bytes=table.get("reference_bytes", at_least(64, 32_768), 2048),
        reference_tolerance=table.get("reference_tolerance", positive, 1e-3),
        rangefinder=_section(table, "rangefinder", RangefinderConfig),
        obstacle=_section(table, "obstacle", ObstacleConfig),
        lost_steps=_section(table, "lost_steps", LostStepsConfig),
        imu=_section(table, "imu", ImuConfig),
        fused=_section(table, "fused", FusedConfig),
        virtual=_section(table, "virtual", VirtualRobotConfig),
    )
    table.finish("key of [robot]")
    if "seed" not in table.section("virtual").data:
        robot = replace(robot, virtual=replace(robot.virtual, seed=plant.seed if plant is not None else 0))
    _check_robot(robot, table)
    return robot


def _check_robot(robot: RobotConfig, table: Table) -> None:
    """The checks across keys of [robot]: each integer the firmware takes fits its C type, the
    rangefinder's window lies on its curve, the complementary filter is stable at ts."""
    key = table.key
    if robot.reference_tolerance >= 1.0:
        raise ConfigError(key("reference_tolerance"), f"must be < 1 (relative), got {robot.reference_tolerance:g}")
    frames = 1.0 / (robot.telemetry_rate * robot.ts)
    if frames < 2.0 - 1e-9 or abs(frames - round(frames)) > 1e-6 or round(frames) % 2:
        raise ConfigError(key("telemetry_rate"), f"must give an even number of periods ts = {robot.ts:g} s between "
                                                 f"frames (the obstacle rangefinder has the odd ones), got "
                                                 f"{robot.telemetry_rate:g} Hz ({frames:.4g})")
    um_per_step_q16 = robot.metres_per_microstep * 1e6 * Q16
    if not 1.0 <= um_per_step_q16 < 2.0 ** 32:
        raise ConfigError(key("wheel_diameter"), f"gives {robot.metres_per_microstep * 1e6:.4g} um per microstep: "
                                                 "must be in [2^-16, 65536) um (ROBOT_UM_PER_STEP_Q16)")
    accel_per_newton = 1.0 / (robot.mass * robot.metres_per_microstep)      # microsteps/s^2 per N
    if not 1.0 <= accel_per_newton * Q16 < 2.0 ** 32:
        raise ConfigError(key("mass"), f"gives {accel_per_newton:.4g} microsteps/s^2 per N: must be in "
                                       "[2^-16, 65536) (ROBOT_ACCEL_PER_U_Q16)")
    max_accel = robot.max_acceleration / robot.metres_per_microstep
    if not 1.0 <= max_accel < 2.0 ** 31:
        raise ConfigError(key("max_acceleration"), f"is {max_accel:.4g} microsteps/s^2: must be in [1, 2^31)")

    rf = robot.rangefinder

    def rf_key(name: str) -> str:
        return key(f"rangefinder.{name}")

    curve_low, curve_high = rf.calibration[0][1], rf.calibration[-1][1]
    if not rf.min_distance < rf.max_distance:
        raise ConfigError(rf_key("max_distance"), f"must be > min_distance = {rf.min_distance:g} m, "
                                                  f"got {rf.max_distance:g}")
    for name, distance in (("min_distance", rf.min_distance), ("max_distance", rf.max_distance)):
        if not curve_low <= distance <= curve_high:
            raise ConfigError(rf_key(name), f"{distance:g} m is off the calibration curve "
                                            f"({curve_low:g} .. {curve_high:g} m)")
    if not rf.min_distance <= rf.wall_distance <= rf.max_distance:
        raise ConfigError(rf_key("wall_distance"), f"{rf.wall_distance:g} m is outside the valid window "
                                                   f"[{rf.min_distance:g}, {rf.max_distance:g}] m: y = 0 "
                                                   "would be out of range")
    obstacle = robot.obstacle.distance
    if obstacle != 0.0 and not curve_low <= obstacle <= curve_high:
        raise ConfigError(key("obstacle.distance"), f"{obstacle:g} m is off the calibration curve "
                                                    f"({curve_low:g} .. {curve_high:g} m); 0: no obstacle sensor")
    k1, k2 = robot.fused_gains          # K1 = 2 damping crossover ts, K2 = crossover^2 ts
    for name, gain, culprit in (("K2", k2, "crossover"), ("K1", k1, "damping")):
        if not 1.0 <= gain * Q16 < Q16:
            raise ConfigError(key(f"fused.{culprit}"), f"gives the per-period gain {name} = {gain:.3g} at ts = "
                                                       f"{robot.ts:g} s: must be in [2^-16, 1) (Q16)")
    if robot.fused.crossover * robot.ts >= 2.0 * robot.fused.damping:
        raise ConfigError(key("fused.crossover"), f"{robot.fused.crossover:g} rad/s at ts = {robot.ts:g} s: the "
                                                  "filter's update is unstable unless crossover ts < 2 damping")
    if not abs(robot.virtual.slope) < 90.0:
        raise ConfigError(key("virtual.slope"), f"must be in (-90, 90) degrees, got {robot.virtual.slope:g}")


MAX_PERIODS = 2_000_000        # of one closed loop: its trace stays within a few hundred MB


def check_periods(duration: float, ts: float, key: str) -> int:
    """The periods of a run of ``duration`` at ``ts``; ConfigError at ``key`` beyond MAX_PERIODS."""
    periods = duration / ts
    if not periods <= MAX_PERIODS:
        raise ConfigError(key, f"{duration:g} s at ts = {ts:g} s is {periods:.3g} periods, more than "
                               f"{MAX_PERIODS:,} (a longer ts or a shorter run)")
    return max(1, int(round(periods)))


def parse_toml(text: str, key: str = "") -> dict:
    """TOML text as data; ConfigError at ``key`` when it is not TOML or nests deeper than the parser can go."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(key, f"not valid TOML: {err}") from None
    except RecursionError:
        raise ConfigError(key, "not valid TOML here: arrays or tables nested too deeply") from None


def toml_value(text: str, option: str, key: str) -> Any:
    """The TOML value of ``text`` (``0.02``, ``[-5, 5]``, ``"type2"``); a ConfigError at ``option``
    naming ``key`` if it is none."""
    try:
        return parse_toml(f"v = {text}")["v"]
    except ConfigError:
        raise ConfigError(option, f"{key}: {text!r} is not a TOML value (a string needs quotes)") from None


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """The document with each ``KEY=VALUE`` of ``--set`` applied (a copy): KEY a dotted path
    (``plant.params.J``, ``channel[0].u_limit``), VALUE a TOML value (``0.02``, ``[-5, 5]``,
    ``"type2"``). Missing tables on the path are created."""
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError("--set", f"expected KEY=VALUE, got {item!r}")
        value = toml_value(text.strip(), "--set", key)
        node: Any = data
        parts = key.split(".")
        for depth, part in enumerate(parts):
            match = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?", part)
            if match is None:
                raise ConfigError("--set", f"{key}: {part!r} is not a key (name or name[index])")
            name, index = match.group(1), match.group(2)
            last = depth == len(parts) - 1
            if not isinstance(node, dict):
                raise ConfigError("--set", f"{key}: {'.'.join(parts[:depth])} is not a table")
            if index is None:
                if last:
                    node[name] = value
                else:
                    node = node.setdefault(name, {})
                continue
            items = node.get(name)
            if not isinstance(items, list) or int(index) >= len(items):
                raise ConfigError("--set", f"{key}: {name} has no element {index}")
            if last:
                items[int(index)] = value
            else:
                node = items[int(index)]
    return data


def parse_config(data: dict, source: str = "<config>") -> Config:
    """Validate a parsed TOML document; ConfigError keys are relative to its root.

    A Python plant file is found relative to the directory of ``source``.
    """
    top = Table(data, "")
    ts = top.get("ts", positive, 1e-3)
    duration = top.get("duration", positive, 10.0)
    if duration < ts:
        raise ConfigError("duration", f"{duration:g} s is shorter than one period ts = {ts:g} s")
    check_periods(duration, ts, "duration")
    raw_channels = top.get("channel", as_given)
    if not isinstance(raw_channels, list) or not raw_channels:
        raise ConfigError("channel", "expected one or more [[channel]] tables")
    if len(raw_channels) > MAX_CHANNELS:
        raise ConfigError("channel", f"{len(raw_channels)} channels, more than {MAX_CHANNELS}")
    tables = [Table(c, f"channel[{i}]") for i, c in enumerate(raw_channels)]
    names = [t.get("name", c_name) for t in tables]
    for i, nm in enumerate(names):
        if names.index(nm) != i:
            raise ConfigError(f"channel[{i}].name", f"duplicate channel name {nm!r}")
    base_dir = Path(source).parent if source != "<config>" else Path(".")
    plant = top.get("plant", lambda v, k: read_plant(v, k, base_dir), None)
    if plant is not None:
        plant.channels = _channel_dynamics(plant, tables)
        _check_noise_outputs(plant)
    orders = _orders(tables, plant)
    channels = [_read_channel(t, i, names, orders) for i, t in enumerate(tables)]
    if plant is not None:
        _check_gain_signs(plant, channels)
    robot = top.get("robot", lambda v, k: read_robot(v, k, plant), None)
    if robot is not None:
        check_periods(duration, robot.ts, "robot.ts")
    radio = top.get("radio", read_radio, None)
    top.finish()
    return Config(source=source, ts=ts, duration=duration, channels=channels, plant=plant, raw=data, robot=robot,
                  radio=radio)


def load_config(path: str | Path, overrides: list[str] = ()) -> Config:
    """Read and validate a design file, with ``--set`` overrides; a ConfigError names the file."""
    path = Path(path)
    with config_file(str(path)):
        try:
            with path.open("rb") as f:
                data = f.read(MAX_CONFIG_BYTES + 1)      # at most: the path may be a device or a pipe
        except OSError as err:
            raise ConfigError("", f"cannot read: {err.strerror}") from None
        if len(data) > MAX_CONFIG_BYTES:
            raise ConfigError("", f"more than {MAX_CONFIG_BYTES:,} bytes, beyond any design file")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as err:
            raise ConfigError("", f"not UTF-8 text (byte {err.start:,} is 0x{data[err.start]:02x})") from None
        return parse_config(apply_overrides(parse_toml(text), list(overrides)), str(path))
