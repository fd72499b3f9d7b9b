"""Plants: the paper's four built in, the user's from equations or Python, simulated with casadi.

Every plant is a :class:`codegen.plant_model.PlantModel` (states, inputs,
``x' = f(x, u, t)``, outputs). :class:`Plant` simulates one with fixed
parameters: the disturbance d (one value per input) always enters with the
input it acts on, ``x' = f(x, u + d, t)``; a control period [k ts, (k + 1) ts]
is ``substeps`` classical RK4 steps with u and d held (zero-order hold),
built once as ONE casadi Function (x, u, d, t) -> x_next, so
:meth:`Plant.step` is one call.

Each channel pairs an output with the input that drives it; its order (the
relative degree), its companion-form state ``[y, y', .., y^(n-1)]``
(:meth:`Plant.channel_state`) and ``y^(n) = a + b (u_i + d_i)``
(:meth:`Plant.true_functions`) come from Lie derivatives of the output
(:func:`codegen.plant_model.channel_dynamics`), never hand-copied.

Built-in models (``PLANT_MODELS``, each a :class:`BuiltinModel` with its
parameters declared once in ``param_schema``):

- ``stepper_robot`` (Example 1): longitudinal motion of the two-wheeled
  stepper robot, m v' = u - c_v v - F_c tanh(v / v_s) + d.
- ``flexible_joint`` (Example 2, (50)-(54)).
- ``two_link_manipulator`` (Example 3, (57)-(60)).
- ``inverted_pendulums`` (Example 4, (62)-(63)).

The disturbance (:class:`Disturbance`, read by :func:`read_disturbance`):
``kind`` = "none" | "gaussian" (``variance``, ``mean``; one draw per
control period and input) | "sine" (``amplitude``, ``frequency`` rad/s,
``phase``; sampled at k ts and held); ``inputs`` (names of the inputs it
acts on, default all); ``seed``. The gaussian draws come in blocks of
``_BLOCK`` periods, block i from ``numpy.random.default_rng([seed, i])``,
so d(k) depends only on (seed, k).

The measurement noise (:class:`Noise`, read by :func:`read_noise`): ``kind``
= "none" | "gaussian" (zero mean, ``std``: one number for every output, or a
table output name -> std, an output left out measured exactly); ``seed``.
n(k) is drawn once per control period and output by the same block
machinery, block i from ``default_rng([seed, i, 1])`` (the trailing 1 keeps
it independent of a disturbance of the same seed), every output drawn
whatever its std, so n(k) depends only on (seed, k) and one output's std
never changes another's draws. It is added to what the controller measures
(:meth:`Plant.noise`), never to the plant.

The config reader validates parameters, initial state, substeps,
disturbance and noise (:mod:`codegen.config`); a Plant takes them as checked.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Callable

import casadi as ca
import numpy as np

from .errors import ConfigError
from .plant_model import ChannelDynamics, PlantModel, channel_dynamics, unobserved_states
from .validate import Reader, Table, at_least, choice, is_real, key_field, non_negative, number, positive, read_fields

_BLOCK = 1024
_NOISE_STREAM = (1,)         # appended to (seed, block): the noise's draws, apart from the disturbance's

#: The rules a parameter value may have to follow.
PARAM_RULES: dict[str, Reader] = {"positive": positive, "non_negative": non_negative, "real": number}


@dataclass(frozen=True)
class Param:
    """One model parameter: its default, rule (a key of PARAM_RULES), unit, meaning, and whether a real
    plant's value may differ from the model's (False: a constant of nature or of the scenario, which the
    robustness classes, :mod:`codegen.robustness`, leave alone)."""
    default: float
    rule: str
    unit: str
    meaning: str
    uncertain: bool = True

    def read(self, value: Any, key: str) -> float:
        return PARAM_RULES[self.rule](value, key)


DISTURBANCE_KINDS = ("none", "gaussian", "sine")


@dataclass(frozen=True)
class Disturbance:
    """d added to the inputs: none, gaussian (variance, mean) or sine (amplitude, frequency rad/s, phase)."""
    kind: str = "none"
    variance: float = key_field(0.0, non_negative, kind="gaussian")
    mean: float = key_field(0.0, number, kind="gaussian")
    amplitude: float = key_field(0.0, number, kind="sine")
    frequency: float = key_field(1.0, non_negative, kind="sine")
    phase: float = key_field(0.0, number, kind="sine")
    inputs: tuple[str, ...] | None = None     # the inputs it acts on; None: all
    seed: int = 0

    def values(self) -> dict[str, float]:
        """The parameters of its kind, by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.metadata.get("kind") == self.kind}


def read_disturbance(value: Any, key: str, input_names: list[str]) -> Disturbance:
    """The disturbance table at ``key`` of a plant with these inputs; ConfigError names the key."""
    table = Table(value, key)
    kind = table.get("kind", choice(DISTURBANCE_KINDS), "none")

    def inputs(names: Any, names_key: str) -> tuple[str, ...]:
        if (not isinstance(names, list) or not names or any(n not in input_names for n in names)
                or len(set(names)) != len(names)):
            raise ConfigError(names_key, f"must be a non-empty list of distinct inputs from {input_names}, "
                              f"got {names!r}")
        return tuple(names)

    values = read_fields(table, [f for f in fields(Disturbance) if f.metadata.get("kind") == kind])
    disturbance = Disturbance(kind, **values, inputs=table.get("inputs", inputs, None),
                              seed=table.get("seed", at_least(0), 0))
    table.finish(f"key for a {kind} disturbance")
    return disturbance


NOISE_KINDS = ("none", "gaussian")


@dataclass(frozen=True)
class Noise:
    """Measurement noise n added to the measured outputs: none, or gaussian with zero mean and ``std``."""
    kind: str = "none"
    std: float | dict[str, float] = 0.0     # every output's, or output name -> std (an output left out: 0)
    seed: int = 0

    def std_of(self, output: str) -> float:
        """The standard deviation of the noise on ``output``."""
        if self.kind == "none":
            return 0.0
        return self.std.get(output, 0.0) if isinstance(self.std, dict) else self.std


def read_noise(value: Any, key: str, output_names: list[str]) -> Noise:
    """The noise table at ``key`` of a plant with these outputs; ConfigError names the key."""
    table = Table(value, key)
    kind = table.get("kind", choice(NOISE_KINDS), "none")

    def std(given: Any, std_key: str) -> float | dict[str, float]:
        if not isinstance(given, dict):
            if not is_real(given):
                raise ConfigError(std_key, f"expected a number (every output) or a table output name -> std, "
                                           f"got {given!r}")
            return non_negative(given, std_key)
        if not given:
            raise ConfigError(std_key, f"a table of outputs must name at least one of {', '.join(output_names)}")
        unknown = [name for name in given if name not in output_names]
        if unknown:
            raise ConfigError(f"{std_key}.{unknown[0]}", f"the plant has outputs {', '.join(output_names)}")
        return {name: non_negative(v, f"{std_key}.{name}") for name, v in given.items()}

    noise = Noise(kind, table.get("std", std) if kind == "gaussian" else 0.0, table.get("seed", at_least(0), 0))
    table.finish(f"key of {kind!r} noise")
    return noise


class _PeriodRows:
    """Row k of a per-period sequence built in blocks of _BLOCK periods by ``make(block)``; the last block is kept."""

    def __init__(self, make: Callable[[int], np.ndarray]):
        self._make = make
        self._index = -1
        self._block = None

    def __getitem__(self, k: int) -> np.ndarray:
        block, row = divmod(int(k), _BLOCK)
        if block != self._index:
            self._block = self._make(block)
            self._index = block
        return self._block[row]


def _first_rows(make: Callable[[int], np.ndarray], n: int) -> np.ndarray:
    """Rows 0 .. n - 1 of a per-period sequence made in blocks of _BLOCK periods by ``make(block)``."""
    blocks = [make(block) for block in range(-(-n // _BLOCK))]
    return np.concatenate(blocks)[:n] if blocks else make(0)[:0]


def _standard_normal(seed: int, block: int, width: int, stream: tuple[int, ...] = ()) -> np.ndarray:
    """Block ``block`` (_BLOCK rows, ``width`` columns) of standard normal draws: a function of (seed, block,
    stream) alone."""
    return np.random.default_rng([seed, block, *stream]).standard_normal((_BLOCK, width))


class _Fast:
    """Low-overhead numeric calls of a casadi Function through its buffer interface.

    A plain call converts every numpy argument (~40 us per step); the buffer
    evaluates in place on preallocated arrays (~2 us).
    """

    def __init__(self, fn: ca.Function):
        self._buf, self._eval = fn.buffer()
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args) -> list[np.ndarray]:
        for a, v in zip(self._args, args):
            a[:] = v
        self._eval()
        return [r.copy() for r in self._res]


class Plant:
    """A plant model with fixed parameters, channels, sample time, integrator, disturbance and measurement noise."""

    def __init__(self, name: str, model: PlantModel, channels: list[ChannelDynamics], params: dict[str, float],
                 initial_state: list[float] | None, ts: float, substeps: int, disturbance: Disturbance,
                 noise: Noise = Noise()):
        """A plant from checked values (:mod:`codegen.config` reads them); ``initial_state``
        None is the model's own."""
        model.check()
        self.name = name
        self.model = model
        self.channels = list(channels)
        self.params = dict(params)
        self.state_names = list(model.states)
        self.input_names = list(model.inputs)
        self.output_names = [ch.output for ch in self.channels]
        self.relative_degree = {ch.output: ch.order for ch in self.channels}
        self.unobserved_states = unobserved_states(model, self.channels)
        self.x0 = np.array(model.default_initial_state() if initial_state is None else initial_state, dtype=float)
        self.ts = float(ts)
        self.substeps = int(substeps)
        self.disturbance_config = disturbance
        self.seed = disturbance.seed
        self.noise_config = noise
        self.noise_std = np.array([noise.std_of(output) for output in self.output_names])
        self._build()
        self._disturbance_rows = _PeriodRows(self._make_disturbance_block)
        self._noise_rows = _PeriodRows(self._make_noise_block)

    def _build(self) -> None:
        m = self.model
        nu = len(self.input_names)
        x, w, t = m.x_vector, m.u_vector, m.t
        f = ca.Function("f", [x, w, t], [m.f()])
        u, d = ca.SX.sym("u", nu), ca.SX.sym("d", nu)

        # RK4, substeps per period, u and d held (ZOH).
        h = self.ts / self.substeps
        xk = x
        for i in range(self.substeps):
            ti = t + i * h
            k1 = f(xk, u + d, ti)
            k2 = f(xk + h / 2 * k1, u + d, ti + h / 2)
            k3 = f(xk + h / 2 * k2, u + d, ti + h / 2)
            k4 = f(xk + h * k3, u + d, ti + h)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        # the casadi Functions by name, which the compiled simulation engine generates to C (codegen/engine.py)
        self.functions = {"step": ca.Function("step", [x, u, d, t], [ca.densify(xk)])}
        self._step_fast = _Fast(self.functions["step"])

        self._chan_slices, start = {}, 0
        for ch in self.channels:
            self._chan_slices[ch.output] = slice(start, start + ch.order)
            start += ch.order
        zs = [zj for ch in self.channels for zj in ch.z]
        self.functions["channels"] = ca.Function("channels", [x, t], [ca.densify(ca.vertcat(*zs))])
        self.functions["true"] = ca.Function("true", [x, t, w], [ca.densify(ca.vertcat(*[ch.a for ch in self.channels])),
                                                                 ca.densify(ca.vertcat(*[ch.b for ch in self.channels]))])
        self._chan_fn = _Fast(self.functions["channels"])
        self._true_fn = _Fast(self.functions["true"])

    # --- simulation --------------------------------------------------------------------

    def step(self, x: np.ndarray, u: np.ndarray, k: int) -> np.ndarray:
        """State at (k + 1) ts from x at k ts, with u and the disturbance of period k held."""
        return self._step_fast(x, u, self._disturbance_rows[k], k * self.ts)[0]

    def disturbance(self, k: int) -> np.ndarray:
        """d per input (indexed like input_names) for control period k."""
        return self._disturbance_rows[k].copy()

    def noise(self, k: int) -> np.ndarray:
        """n per output (indexed like output_names) for control period k: the controller measures y + n."""
        return self._noise_rows[k].copy()

    def disturbance_rows(self, n: int) -> np.ndarray:
        """(n, inputs): d of periods 0 .. n - 1, the values of :meth:`disturbance`."""
        return _first_rows(self._make_disturbance_block, n)

    def noise_rows(self, n: int) -> np.ndarray:
        """(n, outputs): n of periods 0 .. n - 1, the values of :meth:`noise`."""
        return _first_rows(self._make_noise_block, n)

    def _make_noise_block(self, block: int) -> np.ndarray:
        if self.noise_config.kind == "none":
            return np.zeros((_BLOCK, len(self.output_names)))
        return self.noise_std * _standard_normal(self.noise_config.seed, block, len(self.output_names), _NOISE_STREAM)

    def _make_disturbance_block(self, block: int) -> np.ndarray:
        d = self.disturbance_config
        out = np.zeros((_BLOCK, len(self.input_names)))
        cols = [self.input_names.index(i) for i in d.inputs or self.input_names]
        if d.kind == "gaussian":
            out[:, cols] = d.mean + math.sqrt(d.variance) * _standard_normal(self.seed, block, len(cols))
        elif d.kind == "sine":
            t = (block * _BLOCK + np.arange(_BLOCK)) * self.ts
            out[:, cols] = (d.amplitude * np.sin(d.frequency * t + d.phase))[:, None]
        return out

    def channel_states(self, x: np.ndarray, t: float) -> list[np.ndarray]:
        """Every channel's true companion-form state [y, .., y^(n-1)] at state x, time t (one call)."""
        z = self._chan_fn(x, t)[0]
        return [z[self._chan_slices[ch.output]] for ch in self.channels]

    def outputs(self, x: np.ndarray, t: float = 0.0) -> np.ndarray:
        """The channels' outputs (indexed like output_names) at state x, time t."""
        return np.array([z[0] for z in self.channel_states(x, t)])

    def channel_state(self, x: np.ndarray, output: str, t: float) -> np.ndarray:
        """True companion-form state [y, .., y^(n-1)] of ``output`` at state x, time t."""
        return self._chan_fn(x, t)[0][self._chan_slices[output]]

    def true_gains(self, x: np.ndarray, t: float, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a, b) of every channel, in channel order, with the inputs plus disturbance ``w``."""
        a, b = self._true_fn(x, t, w)
        return a, b

    def true_functions(self, x: np.ndarray, t: float, u=None, d=None) -> dict[str, tuple[float, float]]:
        """output -> (a, b) with y^(n) = a + b (u_i + d_i) for the output's input i.

        For coupled models (two_link_manipulator) a_i contains the other
        inputs' u_j + d_j; pass ``u`` and ``d`` (like input_names, default
        zeros) to include them. The other models ignore them.
        """
        w = np.zeros(len(self.input_names))
        if u is not None:
            w = w + np.asarray(u, dtype=float)
        if d is not None:
            w = w + np.asarray(d, dtype=float)
        a, b = self.true_gains(x, t, w)
        return {o: (float(a[i]), float(b[i])) for i, o in enumerate(self.output_names)}

    def describe(self) -> dict:
        """Summary for ``it3gen check``: the model, its parameters, its channels, its set-up."""
        d = self.disturbance_config
        builtin = PLANT_MODELS.get(self.name)
        return {
            "name": self.name,
            "params": dict(self.params),
            "param_schema": {name: asdict(p) for name, p in builtin.param_schema.items()} if builtin else {},
            "state_names": list(self.state_names),
            "input_names": list(self.input_names),
            "output_names": list(self.output_names),
            "relative_degree": dict(self.relative_degree),
            "channels": [{"output": ch.output, "input": ch.input, "order": ch.order} for ch in self.channels],
            "unobserved_states": list(self.unobserved_states),
            "initial_state": self.x0.tolist(),
            "ts": self.ts,
            "substeps": self.substeps,
            "disturbance": {"kind": d.kind, **d.values(), "inputs": list(d.inputs or self.input_names)},
            "seed": self.seed,
            "noise": self.describe_noise(),
        }

    def describe_noise(self) -> dict:
        """The measurement noise: its kind, seed and, when gaussian, the std of every output."""
        n = self.noise_config
        std = {"std": dict(zip(self.output_names, self.noise_std.tolist()))} if n.kind == "gaussian" else {}
        return {"kind": n.kind, **std, "seed": n.seed}


@dataclass(frozen=True)
class BuiltinModel:
    """One of the paper's plants: its parameters, its channels (output, input) and its equations."""
    name: str
    param_schema: dict[str, Param]
    pairs: tuple[tuple[str, str], ...]          # (output, input) of each of the paper's channels
    build: Callable[[dict[str, float]], PlantModel]

    def defaults(self) -> dict[str, float]:
        return {name: p.default for name, p in self.param_schema.items()}

    def model(self, params: dict[str, float] | None = None) -> PlantModel:
        """The equations with ``params`` over the defaults."""
        return self.build(self.defaults() | (params or {}))

    @property
    def state_names(self) -> list[str]:
        return self.model().states

    @property
    def input_names(self) -> list[str]:
        return self.model().inputs


def stepper_robot(p: dict) -> PlantModel:
    """Example 1: longitudinal motion of the two-wheeled stepper robot (errata: model not in the paper).

    m v' = u - c_v v - F_c tanh(v / v_s) + d, p' = v; u is the drive force (N)
    at the 7 cm wheels, y = p. Defaults: a 1.5 kg robot; viscous c_v = 0.5
    N s/m (drivetrain and motor damping), Coulomb F_c = 0.3 N (rolling
    resistance ~0.02 m g), smoothed over v_s = 0.01 m/s so the model stays
    smooth (Coulomb friction is the robot's "unknown friction").
    """
    m = PlantModel(["position", "velocity"], ["force"])
    v, force = m.x["velocity"], m.u["force"]
    m.rhs = [v, (force - p["c_v"] * v - p["F_c"] * ca.tanh(v / p["v_s"])) / p["m"]]
    m.outputs = {"position": m.x["position"]}
    return m


def flexible_joint(p: dict) -> PlantModel:
    """Example 2: single-link flexible-joint robot, (50)-(51); y = x1 (link angle).

    x1' = x2, x2' = -(varrho g aleph / I) sin x1 - (rho / I)(x1 - x3),
    x3' = x4, x4' = (rho / mu)(x1 - x3) + (u + d) / mu.
    The channel state derived from (51) is z of (53). The disturbance d
    (delta of (54)) enters with u, so z4' = a(z) + (rho / (I mu)) (u + d);
    with the errata's mu = 1 the gain rho / (I mu) = 1 as in (54). a(z)
    agrees with (52) as printed when the paper's J is read as mu (checked in
    the tests), so (52) is consistent.
    """
    m = PlantModel(["x1", "x2", "x3", "x4"], ["torque"])
    x1, x2, x3, x4 = m.x.values()
    kg = p["varrho"] * p["g"] * p["aleph"] / p["I"]
    m.rhs = [x2,                                                          # (51)
             -kg * ca.sin(x1) - p["rho"] / p["I"] * (x1 - x3),
             x4,
             p["rho"] / p["mu"] * (x1 - x3) + m.u["torque"] / p["mu"]]
    m.outputs = {"link": x1}
    return m


def two_link_manipulator(p: dict) -> PlantModel:
    """Example 3: two-link manipulator (57)-(58) (Slotine and Li), errata applied.

    H11 q1'' + H12 q2'' - h q2' q1' - h (q2' + q1') q2' = tau1 + d1,
    H21 q1'' + H22 q2'' + h q1'^2 = tau2 + d2, H11 without the stray phi;
    outputs q1, q2 (positions). y_i'' = a_i + b_i (tau_i + d_i) with
    b1 = H22 / det H, b2 = H11 / det H as (60); a_i is q_i'' minus that term,
    so it contains the other joint's torque (-H12 (tau_j + d_j) / det H).
    Discrepancy: (60) as printed has the opposite sign of the velocity terms
    of (57); (57) is followed here (it conserves the kinetic energy
    1/2 q'^T H q' with zero torque, checked in the tests), (60) does not.
    delta_e is in degrees.
    """
    m = PlantModel(["q1", "dq1", "q2", "dq2"], ["tau1", "tau2"])
    q1, dq1, q2, dq2 = m.x.values()
    de = math.radians(p["delta_e"])                                       # (58)
    a1 = p["I1"] + p["m1"] * p["lc1"] ** 2 + p["Ie"] + p["me"] * p["lce"] ** 2 + p["me"] * p["l1"] ** 2
    a2 = p["Ie"] + p["me"] * p["lce"] ** 2
    a3 = p["me"] * p["l1"] * p["lce"] * math.cos(de)
    a4 = p["me"] * p["l1"] * p["lce"] * math.sin(de)
    h11 = a1 + 2 * a3 * ca.cos(q2) + 2 * a4 * ca.sin(q2)
    h12 = a2 + a3 * ca.cos(q2) + a4 * ca.sin(q2)
    h22 = a2
    h = a3 * ca.sin(q2) - a4 * ca.cos(q2)
    r1 = m.u["tau1"] + h * dq2 * dq1 + h * (dq2 + dq1) * dq2              # (57)
    r2 = m.u["tau2"] - h * dq1 ** 2
    det = h11 * h22 - h12 * h12
    m.rhs = [dq1, (h22 * r1 - h12 * r2) / det, dq2, (h11 * r2 - h12 * r1) / det]
    m.outputs = {"q1": q1, "q2": q2}
    m.initial_state = [0.5, 0.0, -0.5, 0.0]
    return m


def inverted_pendulums(p: dict) -> PlantModel:
    """Example 4: two inverted pendulums coupled by a spring, (62)-(63), errata applied.

    x12' = a1 + b (u1 + d1), x22' = a2 + b (u2 + d2), outputs x11, x21;
    a_i per (62) with phi(t) = sin(w t), anchors x_1 = sin(w1 t),
    x_2 = sin(w2 t) + L.
    Decision, input gain: b = 1 / (c m l^2), the pendulum's inertia, the
    denominator of the spring torque in (62); the printed 1 / (c m^2) is
    read as a dropped l (torque over inertia, dimensionally consistent).
    Decision, spring constant: the paper gives no k; k = 1 N/m keeps the
    coupling a bounded disturbance that still matters: the gain
    |k (phi - c l) / (c m l^2)| <= 2.6 1/s^2 times the anchor offset
    |x_2 - x_1| <= L + 2 gives at most ~11 rad/s^2 (~7 N m of input),
    against the unstable g / (c l) = 17.8 1/s^2.
    """
    m = PlantModel(["x11", "x12", "x21", "x22"], ["u1", "u2"])
    x11, x12, x21, x22 = m.x.values()
    t = m.t
    cl, cml2 = p["c"] * p["l"], p["c"] * p["m"] * p["l"] ** 2
    phi = ca.sin(p["w"] * t)                                              # (63)
    xa, xb = ca.sin(p["w1"] * t), ca.sin(p["w2"] * t) + p["L"]
    spring = p["k"] * (phi - cl) / cml2
    a1 = (p["g"] / cl * x11 - p["m"] / p["M"] * x12 ** 2 * ca.sin(x11)       # (62)
          + spring * (-phi * x11 + phi * x21 - xa + xb))
    a2 = (p["g"] / cl * x21 - p["m"] / p["M"] * x22 ** 2 * ca.sin(x21)
          + spring * (-phi * x21 + phi * x11 + xa - xb))
    m.rhs = [x12, a1 + m.u["u1"] / cml2, x22, a2 + m.u["u2"] / cml2]
    m.outputs = {"x11": x11, "x21": x21}
    m.initial_state = [0.2, 0.0, -0.2, 0.0]
    return m


PLANT_MODELS: dict[str, BuiltinModel] = {model.name: model for model in (
    BuiltinModel("stepper_robot", {
        "m": Param(1.5, "positive", "kg", "robot mass"),
        "c_v": Param(0.5, "non_negative", "N s/m", "viscous friction (drivetrain and motor damping)"),
        "F_c": Param(0.3, "non_negative", "N", "Coulomb friction (rolling resistance)"),
        "v_s": Param(0.01, "positive", "m/s", "velocity over which the Coulomb friction is smoothed",
                     uncertain=False),
    }, (("position", "force"),), stepper_robot),
    BuiltinModel("flexible_joint", {                  # (50), the paper's values; mu per the errata
        "g": Param(9.8, "non_negative", "m/s^2", "gravity", uncertain=False),
        "varrho": Param(2.0, "positive", "kg", "link mass"),
        "rho": Param(2.0, "positive", "N/m", "joint stiffness"),
        "I": Param(2.0, "positive", "kg m^2", "link inertia"),
        "aleph": Param(1.0, "positive", "m", "distance of the link's centre of mass from the joint"),
        "mu": Param(1.0, "positive", "kg m^2", "motor inertia (the J of (52))"),
    }, (("link", "torque"),), flexible_joint),
    BuiltinModel("two_link_manipulator", {            # (58), the paper's values
        "m1": Param(1.0, "positive", "kg", "mass of link 1"),
        "l1": Param(1.0, "positive", "m", "length of link 1"),
        "me": Param(2.0, "positive", "kg", "mass of link 2 with the end effector"),
        "delta_e": Param(30.0, "real", "deg", "angle of the end effector's centre of mass"),
        "I1": Param(0.12, "positive", "kg m^2", "inertia of link 1"),
        "lc1": Param(0.5, "positive", "m", "distance of link 1's centre of mass from joint 1"),
        "Ie": Param(0.25, "positive", "kg m^2", "inertia of the end effector"),
        "lce": Param(0.6, "positive", "m", "distance of the end effector's centre of mass from joint 2"),
    }, (("q1", "tau1"), ("q2", "tau2")), two_link_manipulator),
    BuiltinModel("inverted_pendulums", {              # (62)-(63), the paper's values; k a decision
        "M": Param(0.98, "positive", "kg", "mass M of (62), m / M scales the centripetal term"),
        "m": Param(0.98, "positive", "kg", "pendulum mass"),
        "l": Param(1.1, "positive", "m", "pendulum length"),
        "c": Param(0.5, "positive", "1", "fraction of l at which the spring is attached (c l)"),
        "w": Param(4.0, "real", "rad/s", "frequency of phi(t) = sin(w t), (63)", uncertain=False),
        "w1": Param(2.0, "real", "rad/s", "frequency of the anchor x_1 = sin(w1 t)", uncertain=False),
        "w2": Param(3.0, "real", "rad/s", "frequency of the anchor x_2 = sin(w2 t) + L", uncertain=False),
        "L": Param(2.0, "real", "m", "offset of the anchor x_2", uncertain=False),
        "g": Param(9.81, "non_negative", "m/s^2", "gravity", uncertain=False),
        "k": Param(1.0, "non_negative", "N/m", "spring constant"),
    }, (("x11", "u1"), ("x21", "u2")), inverted_pendulums),
)}


def make_plant(name: str, params: dict[str, float], initial_state: list[float] | None, ts: float,
               substeps: int, disturbance: Disturbance, noise: Noise = Noise()) -> Plant:
    """The built-in plant ``name`` (a key of PLANT_MODELS) with the paper's channels, from checked
    values; ``params`` only overrides the defaults, ``initial_state`` None is the model's."""
    builtin = PLANT_MODELS[name]
    model = builtin.model(params)
    channels = [channel_dynamics(model, output, input_name) for output, input_name in builtin.pairs]
    return Plant(name, model, channels, builtin.defaults() | params, initial_state, ts, substeps, disturbance, noise)
