"""Where a plant's equations come from: the ``[plant]`` table's equations, or a Python file.

``model = "equations"`` (:func:`equations_model`)::

    states = ["theta", "omega", "i"]
    inputs = ["volt"]
    outputs = { theta = "theta" }             # output name = expression
    params = { J = 0.01, K = 0.05 }
    rhs = ["omega", "(K*i - c*omega)/J", "(volt - R*i - K*omega)/L"]   # or { theta = "omega", ... }
    initial_state = [0, 0, 0]

Expressions are parsed by :mod:`codegen.expressions`, never evaluated.

``model = "my_robot.py:make_plant"`` (:func:`python_model`): the file,
relative to the config file, defines ``make_plant(params)`` returning a
:class:`codegen.plant_model.PlantModel`. An error raised in the user's file is
a ConfigError at ``plant.model`` naming the file and line.
"""

from __future__ import annotations

import hashlib
import importlib.util
import sys
import traceback
from pathlib import Path
from typing import Any

import casadi as ca

from .errors import ConfigError
from .expressions import FUNCTIONS, parse_expression
from .plant_model import PlantModel, PlantModelError
from .validate import Table, as_given, c_name, number


def _usable(name: str, key: str, what: str) -> str:
    """A plant's ``what`` name: a name as :func:`codegen.validate.c_name` takes it, not t, not a function."""
    if name in FUNCTIONS or name == "t":
        raise ConfigError(key, f"{name!r} is not a usable {what} name (t and the function names are taken)")
    return c_name(name, key)


def _names(table: Table, name: str) -> list[str]:
    value = table.get(name, as_given)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise ConfigError(table.key(name), f"expected a non-empty list of names, got {value!r}")
    for i, v in enumerate(value):
        _usable(v, f"{table.key(name)}[{i}]", name[:-1])
    if len(set(value)) != len(value):
        raise ConfigError(table.key(name), f"names repeat: {value}")
    return value


def read_params(table: Table) -> dict[str, float]:
    """A free ``params`` table: names to finite numbers."""
    params = {}
    for name in table.names():
        params[_usable(name, table.key(name), "parameter")] = table.get(name, number)
    return params


def equations_model(table: Table, params: dict[str, float]) -> PlantModel:
    """The PlantModel of a ``model = "equations"`` table (its states, inputs, outputs, rhs read here)."""
    states, inputs = _names(table, "states"), _names(table, "inputs")
    clash = set(states) & set(inputs) or (set(states) | set(inputs)) & set(params)
    if clash:
        raise ConfigError(table.path, f"a name is used twice among states, inputs and params: {sorted(clash)}")
    model = PlantModel(states, inputs)
    symbols: dict[str, Any] = {**model.x, **model.u, **params, "t": model.t}

    rhs = table.get("rhs", as_given)
    if isinstance(rhs, list):
        if len(rhs) != len(states):
            raise ConfigError(table.key("rhs"), f"expected {len(states)} expressions, one per state {states}, "
                                                f"got {len(rhs)}")
        model.rhs = [parse_expression(e, symbols, f"{table.key('rhs')}[{i}]") for i, e in enumerate(rhs)]
    elif isinstance(rhs, dict):
        rhs_table = Table(rhs, table.key("rhs"))
        model.rhs = {s: parse_expression(rhs_table.get(s, as_given), symbols, rhs_table.key(s)) for s in states}
        rhs_table.finish("state")
    else:
        raise ConfigError(table.key("rhs"), "expected a list of expressions (one per state) or a table state = expression")

    outputs = Table(table.get("outputs", as_given), table.key("outputs"))
    if not outputs.names():
        raise ConfigError(table.key("outputs"), "expected at least one output: { name = \"expression\" }")
    for name in outputs.names():
        _usable(name, outputs.key(name), "output")
        expression = parse_expression(outputs.get(name, as_given), symbols, outputs.key(name))
        if ca.depends_on(expression, model.u_vector):
            raise ConfigError(outputs.key(name), "an output is a function of the states and t, not of an input")
        model.outputs[name] = expression
    return model


def python_model(spec: str, params: dict[str, float], base_dir: Path, key: str) -> tuple[PlantModel, str]:
    """The PlantModel ``make_plant(params)`` of ``file.py:function`` and the file's SHA-256."""
    file_part, _, function = spec.rpartition(":")
    path = (base_dir / file_part).resolve()
    try:
        source = path.read_bytes()
    except OSError as err:
        raise ConfigError(key, f"cannot read the plant file {file_part}: {err.strerror}") from None
    if not function.isidentifier():
        raise ConfigError(key, f"{function!r} is not a function name (model = \"file.py:function\")")
    module_name = f"it3gen_plant_{hashlib.sha256(str(path).encode()).hexdigest()[:12]}"
    try:
        loader_spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(loader_spec)
        sys.modules[module_name] = module
        try:
            loader_spec.loader.exec_module(module)
        finally:
            sys.modules.pop(module_name, None)
        make = getattr(module, function, None)
        if not callable(make):
            raise ConfigError(key, f"{file_part} has no function {function!r}")
        model = make(dict(params))
    except ConfigError:
        raise
    except Exception as err:                          # the user's code: report its file and line
        raise ConfigError(key, _where(err, path, file_part)) from None
    if not isinstance(model, PlantModel):
        raise ConfigError(key, f"{file_part}:{function} returned {type(model).__name__}, "
                               "expected a codegen.plant_model.PlantModel")
    return model, hashlib.sha256(source).hexdigest()


def _where(err: BaseException, path: Path, shown: str) -> str:
    """``file:line: Type: message`` of an exception raised in the user's plant file."""
    if isinstance(err, SyntaxError) and err.filename and Path(err.filename).resolve() == path:
        return f"{shown}:{err.lineno}: SyntaxError: {err.msg}"
    frames = [f for f in traceback.extract_tb(err.__traceback__) if Path(f.filename).resolve() == path]
    line = f":{frames[-1].lineno}" if frames else ""
    return f"{shown}{line}: {type(err).__name__}: {err}"


def checked(model: PlantModel, key: str) -> PlantModel:
    """The model after PlantModel.check; its error is a ConfigError at ``key``."""
    try:
        model.check()
    except PlantModelError as err:
        raise ConfigError(key, str(err)) from None
    return model


def is_python_model(model: str) -> bool:
    return ":" in model and model.rpartition(":")[0].endswith(".py")

