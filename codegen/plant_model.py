"""A plant as casadi expressions, and each channel's dynamics derived from it.

:class:`PlantModel` is what every plant is, built in or the user's: named
states and inputs as casadi symbols, ``x' = f(x, u, t)`` and outputs
``y = h(x, t)``. A plant written in Python (``model = "my_robot.py:make_plant"``)
is a function that receives the config's ``params`` table (a dict of floats)
and returns one::

    from codegen.plant_model import PlantModel

    def make_plant(params):
        m = PlantModel(states=["theta", "omega"], inputs=["torque"])
        theta, omega, torque = m.x["theta"], m.x["omega"], m.u["torque"]
        m.rhs = {"theta": omega,
                 "omega": (torque - params["c"] * omega) / params["J"]}
        m.outputs = {"angle": theta}
        m.initial_state = [0.1, 0.0]          # optional, zeros by default
        return m

``m.t`` is time. Expressions are casadi SX (``import casadi as ca``:
``ca.sin``, ``ca.tanh``, ...) or numbers.

:func:`channel_dynamics` differentiates an output along the dynamics (Lie
derivatives) until the channel's input appears: that is the channel's order
n (its relative degree), ``z = [y, y', .., y^(n-1)]`` are functions of the
state, and ``y^(n) = a(x, t, u) + b(x, t) u_i``, where a holds the other
inputs that appear at the same order (the coupling the paper's MIMO
examples lump into a).
"""

from __future__ import annotations

import keyword
from dataclasses import dataclass

import casadi as ca


class PlantModelError(ValueError):
    """A plant description that is incomplete or inconsistent; the message says why."""


def _check_names(kind: str, names) -> list[str]:
    names = list(names)
    if not names:
        raise PlantModelError(f"{kind}: expected at least one name")
    for name in names:
        if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
            raise PlantModelError(f"{kind}: {name!r} is not a name (letters, digits, _; not a keyword)")
    if len(set(names)) != len(names):
        raise PlantModelError(f"{kind}: names repeat: {names}")
    return names


class PlantModel:
    """Named states and inputs (casadi symbols ``x[name]``, ``u[name]``, time ``t``), their
    derivatives ``rhs`` (a dict state -> expression, or a list in state order), the
    ``outputs`` (a dict name -> expression of the states and t) and ``initial_state``."""

    def __init__(self, states, inputs):
        self.states = _check_names("states", states)
        self.inputs = _check_names("inputs", inputs)
        if set(self.states) & set(self.inputs) or "t" in self.states + self.inputs:
            raise PlantModelError(f"states and inputs share a name, or use t: {self.states}, {self.inputs}")
        self.x = {name: ca.SX.sym(name) for name in self.states}
        self.u = {name: ca.SX.sym(name) for name in self.inputs}
        self.t = ca.SX.sym("t")
        self.rhs: dict | list = {}
        self.outputs: dict = {}
        self.initial_state: list[float] | None = None

    @property
    def x_vector(self) -> ca.SX:
        return ca.vertcat(*self.x.values())

    @property
    def u_vector(self) -> ca.SX:
        return ca.vertcat(*self.u.values())

    def f(self) -> ca.SX:
        """x' = f(x, u, t) as a column, in state order (checked)."""
        return ca.vertcat(*[self._rhs_of(name) for name in self.states])

    def h(self, output: str) -> ca.SX:
        return self._expression(self.outputs[output], f"outputs[{output!r}]")

    def _rhs_of(self, state: str) -> ca.SX:
        if isinstance(self.rhs, dict):
            return self._expression(self.rhs[state], f"rhs[{state!r}]")
        return self._expression(self.rhs[self.states.index(state)], f"rhs[{self.states.index(state)}]")

    def _expression(self, value, where: str) -> ca.SX:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return ca.SX(float(value))
        if not isinstance(value, ca.SX) or value.shape != (1, 1):
            raise PlantModelError(f"{where}: expected a scalar casadi SX expression or a number, got {value!r}")
        known = [self.t, *self.x.values(), *self.u.values()]
        for sym in ca.symvar(value):
            if not any(ca.is_equal(sym, k) for k in known):
                raise PlantModelError(f"{where}: uses the symbol {sym}, which is none of the states, inputs or t")
        return value

    def check(self) -> None:
        """Every state has one derivative, outputs are functions of the state, the initial state fits."""
        if isinstance(self.rhs, dict):
            missing = [s for s in self.states if s not in self.rhs]
            extra = [s for s in self.rhs if s not in self.states]
            if missing or extra:
                raise PlantModelError(f"rhs: needs one expression per state {self.states}"
                                      + (f"; missing {missing}" if missing else "")
                                      + (f"; not states: {extra}" if extra else ""))
        elif isinstance(self.rhs, (list, tuple)):
            if len(self.rhs) != len(self.states):
                raise PlantModelError(f"rhs: {len(self.rhs)} expressions for {len(self.states)} states {self.states}")
        else:
            raise PlantModelError(f"rhs: expected a dict state -> expression or a list, got {type(self.rhs).__name__}")
        for name in self.states:
            self._rhs_of(name)
        if not isinstance(self.outputs, dict) or not self.outputs:
            raise PlantModelError("outputs: expected a dict output name -> expression, with at least one output")
        _check_names("outputs", self.outputs)
        for name in self.outputs:
            if ca.depends_on(self.h(name), self.u_vector):
                raise PlantModelError(f"outputs[{name!r}]: depends on an input (direct feedthrough, relative "
                                      "degree 0); an output must be a function of the state and t")
        if self.initial_state is not None:
            values = list(self.initial_state)
            if len(values) != len(self.states) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and abs(v) != float("inf")
                    for v in values):
                raise PlantModelError(f"initial_state: expected {len(self.states)} finite numbers "
                                      f"[{', '.join(self.states)}], got {self.initial_state!r}")

    def default_initial_state(self) -> list[float]:
        return [float(v) for v in self.initial_state] if self.initial_state is not None else [0.0] * len(self.states)


@dataclass(frozen=True)
class ChannelDynamics:
    """One output driven by one input: y^(n) = a(x, t, u) + b(x, t) u_input."""
    output: str
    input: str
    order: int              # the relative degree n
    z: tuple                # [y, y', .., y^(n-1)], SX of x and t
    a: ca.SX                # SX of x, t and the inputs other than ``input``
    b: ca.SX                # SX of x and t


def lie_derivative(expr: ca.SX, model: PlantModel, f: ca.SX) -> ca.SX:
    """d/dt expr(x, t) along x' = f: (d expr / dx) f + d expr / dt."""
    return ca.jtimes(expr, model.x_vector, f) + ca.jacobian(expr, model.t)


def channel_dynamics(model: PlantModel, output: str, input_name: str) -> ChannelDynamics:
    """The relative degree of ``output`` with respect to ``input_name``, its state and (a, b).

    Raises PlantModelError when the input never appears within as many
    derivatives as the plant has states, when another input appears first
    (the channel is not decoupled: its state would hold that input), or when
    y^(n) is not affine in the input.
    """
    f = model.f()
    own = model.u[input_name]
    z = [model.h(output)]
    for order in range(1, len(model.states) + 1):
        derivative = lie_derivative(z[-1], model, f)
        if ca.depends_on(derivative, own):
            b = ca.jacobian(derivative, own)
            if ca.depends_on(b, model.u_vector):
                raise PlantModelError(f"y^({order}) of output {output!r} is not affine in input {input_name!r} "
                                      f"(its gain b = {b} depends on the inputs)")
            return ChannelDynamics(output, input_name, order, tuple(z), ca.simplify(derivative - b * own), b)
        others = [name for name, sym in model.u.items() if ca.depends_on(derivative, sym)]
        if others:
            raise PlantModelError(f"output {output!r}: input {others[0]!r} appears in its derivative {order} "
                                  f"before input {input_name!r} does (not a square, decoupled channel: pair "
                                  f"the output with {others[0]!r}, or choose another output)")
        z.append(derivative)
    raise PlantModelError(f"input {input_name!r} does not appear in the first {len(model.states)} derivatives "
                          f"of output {output!r}: it does not drive this output")


def unobserved_states(model: PlantModel, channels: list[ChannelDynamics]) -> list[str]:
    """The plant states that no channel's state z depends on (the controller does not see them)."""
    zs = ca.vertcat(*[zj for ch in channels for zj in ch.z])
    return [name for name, sym in model.x.items() if not ca.depends_on(zs, sym)]
