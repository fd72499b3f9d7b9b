"""Plant equations as text: a whitelist over Python's ``ast`` turned into casadi expressions.

An expression (``plant.rhs[1] = "(K*i - c*omega)/J"``) may hold numbers,
the names it is given (states, inputs, params, ``t``), ``+ - * / **``,
unary minus and plus, parentheses, and calls of :data:`FUNCTIONS`.
Anything else (an unknown name, another function, attribute access, a
comparison, a lambda, a string that is not an expression) is a
:class:`~codegen.errors.ConfigError` naming the key and the token. The text
is parsed, never evaluated: no Python runs.
"""

from __future__ import annotations

import ast
import math
from typing import Callable

import casadi as ca

from .errors import ConfigError


def _fold(fn: Callable) -> Callable:
    """A two-argument casadi function applied left to right over two or more arguments."""
    def apply(*args):
        out = args[0]
        for arg in args[1:]:
            out = fn(out, arg)
        return out
    return apply


#: name -> (casadi function, least number of arguments, most number of arguments or None).
FUNCTIONS: dict[str, tuple[Callable, int, int | None]] = {
    "sin": (ca.sin, 1, 1), "cos": (ca.cos, 1, 1), "tan": (ca.tan, 1, 1),
    "asin": (ca.asin, 1, 1), "acos": (ca.acos, 1, 1), "atan": (ca.atan, 1, 1),
    "atan2": (ca.atan2, 2, 2),
    "sinh": (ca.sinh, 1, 1), "cosh": (ca.cosh, 1, 1), "tanh": (ca.tanh, 1, 1),
    "exp": (ca.exp, 1, 1), "log": (ca.log, 1, 1), "sqrt": (ca.sqrt, 1, 1),
    "abs": (ca.fabs, 1, 1), "sign": (ca.sign, 1, 1),
    "min": (_fold(ca.fmin), 2, None), "max": (_fold(ca.fmax), 2, None),
}

_BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b, ast.Pow: lambda a, b: a ** b}
_UNARY = {ast.USub: lambda a: -a, ast.UAdd: lambda a: a}


def parse_expression(text, names: dict[str, ca.SX | float], key: str) -> ca.SX:
    """The casadi expression of ``text`` over ``names``; ConfigError at ``key`` naming the token."""
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(key, f"expected an expression (a string), got {text!r}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as err:
        raise ConfigError(key, f"not an expression: {text!r} ({err.msg} at column {err.offset})") from None

    def token(node: ast.AST) -> str:
        return ast.get_source_segment(text.strip(), node) or ast.dump(node)

    def build(node: ast.AST):
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(key, f"{token(node)!r} is not a finite real number")
            return float(value)
        if isinstance(node, ast.Name):
            if node.id not in names:
                what = "a function, called without arguments" if node.id in FUNCTIONS else "an unknown name"
                raise ConfigError(key, f"{node.id!r} is {what}; known names: {', '.join(names)}")
            return names[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            return _BINARY[type(node.op)](build(node.left), build(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return _UNARY[type(node.op)](build(node.operand))
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                raise ConfigError(key, f"{token(node.func)!r} is not a known function "
                                       f"({', '.join(FUNCTIONS)})")
            fn, least, most = FUNCTIONS[node.func.id]
            if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
                raise ConfigError(key, f"{token(node)!r}: only positional arguments")
            if len(node.args) < least or (most is not None and len(node.args) > most):
                count = str(least) if least == most else f"{least} or more"
                raise ConfigError(key, f"{token(node)!r}: {node.func.id} takes {count} arguments")
            return fn(*[build(a) for a in node.args])
        raise ConfigError(key, f"{token(node)!r} is not allowed in an expression "
                               "(numbers, names, + - * / **, parentheses and the listed functions)")

    result = build(tree.body)
    return ca.SX(result) if isinstance(result, float) else result
