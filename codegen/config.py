"""The controller design file (TOML): reading, defaults and validation.

One file describes a controller and its test scenario (see README, "Config
format"). Every key is checked once, here, when the file is read, with the
readers of :mod:`codegen.validate`; the owners of a concept read its table:
:meth:`codegen.fls.IT3FLS.from_spec` the FLS memberships,
:func:`codegen.reference.read_reference` a reference,
:func:`codegen.plants.read_disturbance` the disturbance, and a model's
``param_schema`` its parameters. An unknown or invalid key raises
:class:`ConfigError` with the dotted key path from the root; :func:`load_config`
adds the file, and the CLI prints both on one line and exits with status 2.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .errors import ConfigError, config_file, counted
from .fls import DEFAULT_SIGMA, IT3FLS
from .plants import PLANT_MODELS, Disturbance, read_disturbance
from .reference import ConstantReference, Reference, read_reference
from .validate import (Table, as_given, at_least, boolean, choice, is_real, non_negative, number,
                       positive, range_pair, square_matrix, string, vector)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

BOUND_METHODS = ("projection", "leakage")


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
    """Rates of (36), (38) and how every adaptive quantity is kept bounded."""
    gamma_theta_a: float
    gamma_theta_b: float
    gamma_Ja: float
    gamma_Jb: float
    gamma_delta: float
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
    b_min: float
    u_range: tuple[float, float]
    fls_a: FLSConfig
    fls_b: FLSConfig | None
    adaptation: AdaptationConfig
    compensator: CompensatorConfig
    reference: Reference
    key: str


@dataclass
class PlantConfig:
    model: str                          # a key of PLANT_MODELS
    params: dict[str, float]            # checked overrides of the model's param_schema
    initial_state: list[float] | None   # None: the model's default
    substeps: int
    disturbance: Disturbance

    @property
    def seed(self) -> int:
        return self.disturbance.seed


@dataclass
class Config:
    source: str
    ts: float
    duration: float
    channels: list[ChannelConfig]
    plant: PlantConfig
    raw: dict = field(repr=False, default_factory=dict)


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
              orders: list[int]) -> FLSConfig:
    """An FLS table: its inputs here, its memberships by IT3FLS.from_spec (the spec's validator)."""
    raw_inputs = table.get("inputs", as_given)
    if not isinstance(raw_inputs, list) or not raw_inputs:
        raise ConfigError(table.key("inputs"), "expected a non-empty list of input tables")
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
        table.get("sets", as_given, None)            # centers give the sets
    else:
        sets = table.get("sets", _set_counts(n), [3] * n)
        centers = [[-1.0 + 2.0 * j / (p - 1) for j in range(p)] for p in sets]
    # Paper, Examples 3-4: centers -1, 0, 1 with upper/lower widths 0.8/0.4,
    # i.e. 0.8 and 0.4 times the spacing of the centers (one width per input).
    n_sets = [len(c) if isinstance(c, list) else 1 for c in centers]
    spacing = [2.0 / (p - 1) if p > 1 else 1.0 for p in n_sets]
    spec = {
        "kind": table.get("kind", as_given, "type3"),
        "centers": centers,
        "lower_width": table.get("lower_width", as_given, [0.4 * d for d in spacing]),
        "upper_width": table.get("upper_width", as_given, [0.8 * d for d in spacing]),
        "sigma": table.get("sigma", as_given, DEFAULT_SIGMA),
    }
    try:
        fls = IT3FLS.from_spec(spec)
    except ConfigError as err:
        raise err.with_prefix(table.path) from None
    if function == "a":
        theta0 = table.get("theta0", number, 0.0)
        theta_range = table.get("theta_range", range_pair, (-1e3, 1e3))
    else:
        theta0 = table.get("theta0", positive, 1.0)
        theta_range = table.get("theta_range", range_pair, (0.0, 1e3))
    if not theta_range[0] <= theta0 <= theta_range[1]:
        raise ConfigError(table.key("theta0"), f"{theta0:g} is outside theta_range {list(theta_range)}")
    table.finish()
    return FLSConfig(function, inputs, fls, theta0, theta_range, table.path)


def _set_counts(n: int) -> Callable[[Any, str], list[int]]:
    """Sets per input of an FLS with n inputs: one count for all, or a list of one per input; each >= 2."""
    def read(value: Any, key: str) -> list[int]:
        if not isinstance(value, list):
            return [at_least(2)(value, key)] * n
        if len(value) != n:
            raise ConfigError(key, f"expected one count per input ({n}), got {len(value)}")
        return [at_least(2)(v, f"{key}[{i}]") for i, v in enumerate(value)]
    return read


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


def _read_adaptation(table: Table, has_b_fls: bool) -> AdaptationConfig:
    cfg = AdaptationConfig(
        gamma_theta_a=table.get("gamma_theta_a", non_negative, 1.0),
        gamma_theta_b=table.get("gamma_theta_b", non_negative, 1.0 if has_b_fls else 0.0),
        gamma_Ja=table.get("gamma_Ja", non_negative, 0.1),
        gamma_Jb=table.get("gamma_Jb", non_negative, 0.1 if has_b_fls else 0.0),
        gamma_delta=table.get("gamma_delta", non_negative, 0.1),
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
    table.get("name", string)
    n = table.get("order", at_least(1))
    output = table.get("output", string)
    input_name = table.get("input", string)
    gains = {}
    for poles_key, gain_key in (("controller_poles", "Kc"), ("observer_poles", "Lo")):
        if table.has(poles_key) == table.has(gain_key):
            raise ConfigError(table.key(gain_key), f"give exactly one of {poles_key} and {gain_key}")
        gains[poles_key] = table.get(poles_key, _poles(n), None)
        gains[gain_key] = table.get(gain_key, vector(n), None)
    b = table.get("b", positive, None)
    b_min = table.get("b_min", positive, 1e-2)
    fls_a = _read_fls(table.table("fls_a", required=True), "a", index, names, orders)
    fls_b_table = table.table("fls_b")
    if (b is None) == (fls_b_table is None):
        raise ConfigError(table.key("b"), "give either a known input gain b or an fls_b to estimate it")
    fls_b = _read_fls(fls_b_table, "b", index, names, orders) if fls_b_table else None
    if fls_b is not None:
        if fls_b.theta_range[0] < b_min:
            fls_b.theta_range = (b_min, fls_b.theta_range[1])
        if not fls_b.theta_range[0] <= fls_b.theta0 <= fls_b.theta_range[1]:
            raise ConfigError(f"{fls_b.key}.theta0",
                              f"{fls_b.theta0:g} is outside [{fls_b.theta_range[0]:g}, {fls_b.theta_range[1]:g}] (b_min applies)")
    reference = table.get("reference", lambda v, k: read_reference(v, k, n), ConstantReference())
    channel = ChannelConfig(
        name=name, order=n, output=output, input=input_name,
        controller_poles=gains["controller_poles"], observer_poles=gains["observer_poles"],
        Kc=gains["Kc"], Lo=gains["Lo"],
        Qc=table.get("Qc", square_matrix(n), square_matrix(n)(1.0, "Qc")),
        Qo=table.get("Qo", square_matrix(n), square_matrix(n)(1.0, "Qo")),
        epsilon=table.get("epsilon", positive, 1e-3),
        b=b, b_min=b_min,
        u_range=table.get("u_limit", range_pair, (-1e6, 1e6)),
        fls_a=fls_a, fls_b=fls_b,
        adaptation=_read_adaptation(table.section("adaptation"), fls_b is not None),
        compensator=_read_compensator(table.section("compensator")),
        reference=reference,
        key=table.path,
    )
    table.finish()
    return channel


def _state_vector(names: list[str]) -> Callable[[Any, str], list[float]]:
    """One finite number per state of ``names``."""
    def read(value: Any, key: str) -> list[float]:
        if not isinstance(value, list) or len(value) != len(names) or not all(map(is_real, value)):
            raise ConfigError(key, f"must be {len(names)} finite numbers [{', '.join(names)}], got {value!r}")
        return [float(v) for v in value]
    return read


def read_plant(value: Any, key: str) -> PlantConfig:
    """The plant table at ``key``, checked against the model's schema (parameters, states, inputs)."""
    table = Table(value, key)
    model = table.get("model", choice(tuple(PLANT_MODELS)))
    plant = PLANT_MODELS[model]
    params_table = table.section("params")
    given = {name: params_table.get(name, p.read, None) for name, p in plant.param_schema.items()}
    params_table.finish(f"parameter of {model}")
    cfg = PlantConfig(
        model=model,
        params={name: value for name, value in given.items() if value is not None},
        initial_state=table.get("initial_state", _state_vector(plant.state_names), None),
        substeps=table.get("substeps", at_least(1), 4),
        disturbance=table.get("disturbance", lambda v, k: read_disturbance(v, k, plant.input_names),
                              Disturbance()),
    )
    table.finish()
    return cfg


def parse_config(data: dict, source: str = "<config>") -> Config:
    """Validate a parsed TOML document; ConfigError keys are relative to its root."""
    top = Table(data, "")
    ts = top.get("ts", positive, 1e-3)
    duration = top.get("duration", positive, 10.0)
    if duration < ts:
        raise ConfigError("duration", f"{duration:g} s is shorter than one period ts = {ts:g} s")
    raw_channels = top.get("channel", as_given)
    if not isinstance(raw_channels, list) or not raw_channels:
        raise ConfigError("channel", "expected one or more [[channel]] tables")
    tables = [Table(c, f"channel[{i}]") for i, c in enumerate(raw_channels)]
    names = [t.get("name", string) for t in tables]
    for i, nm in enumerate(names):
        if names.index(nm) != i:
            raise ConfigError(f"channel[{i}].name", f"duplicate channel name {nm!r}")
    orders = [t.get("order", at_least(1)) for t in tables]
    channels = [_read_channel(t, i, names, orders) for i, t in enumerate(tables)]
    plant = top.get("plant", read_plant)
    top.finish()
    return Config(source=source, ts=ts, duration=duration, channels=channels, plant=plant, raw=data)


def load_config(path: str | Path) -> Config:
    """Read and validate a design file; a ConfigError names the file."""
    path = Path(path)
    with config_file(str(path)):
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            raise ConfigError("", f"cannot read: {err.strerror}") from None
        except UnicodeDecodeError:
            raise ConfigError("", "not UTF-8 text") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ConfigError("", f"not valid TOML: {err}") from None
        return parse_config(data, str(path))
