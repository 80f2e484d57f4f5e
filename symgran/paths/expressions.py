"""Expression-defined histories, e.g. Fig. 1's J(t) = 1 + 0.1 (cos(pi t) - 1), compiled to CasADi.

Only arithmetic, numbers, the names ``t`` (global time, s) and ``tau`` (time
since the step started, s), the constants ``pi`` and ``e``, and the functions
below are allowed: the text is parsed with ``ast``, never ``eval``'d, so a path
file cannot run code.
"""
from __future__ import annotations

import ast
import math

import casadi as ca

from ..runtime.validate import InvalidInputError

__all__ = ["ExpressionError", "compile_expression"]

FUNCTIONS = {"sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "log": ca.log, "sqrt": ca.sqrt,
             "tanh": ca.tanh, "sinh": ca.sinh, "cosh": ca.cosh, "atan": ca.atan, "fabs": ca.fabs}
CONSTANTS = {"pi": math.pi, "e": math.e}
_BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b, ast.Pow: lambda a, b: a ** b}


MAX_LENGTH = 10_000        # characters of one expression
MAX_NODES = 2_000          # operations and operands of one expression


class ExpressionError(InvalidInputError):
    """An expression that cannot be read or would not be a real number."""


def _short(text, n=60):
    return text if len(text) <= n else text[:n] + "..."


def _constant(value, what, text, op):
    """A constant subexpression's value: a finite real, else the error that names it."""
    if isinstance(value, complex) or not math.isfinite(value):
        raise ExpressionError(f"{what}: {op} gives {value!r}, not a finite real number, in {_short(text)!r}")
    return float(value)


def compile_expression(text: str, what: str):
    """A function (t, tau) -> CasADi expression for ``text``; ``what`` names it in errors.

    Checked when read: its size, and every constant subexpression's value (``1/0``, ``10.0**1000``,
    ``(-1)**0.5``, ``log(-1)`` are errors here, not NaN at run time)."""
    if not isinstance(text, str):
        raise ExpressionError(f"{what}: an expression is a string; got {text!r}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"{what}: expression of {len(text)} characters; at most {MAX_LENGTH}")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"{what}: cannot parse expression {_short(text)!r}: {exc.msg}") from exc
    except (RecursionError, MemoryError) as exc:
        raise ExpressionError(f"{what}: expression nested too deeply to read") from exc
    nodes = sum(1 for _ in ast.walk(tree))
    if nodes > MAX_NODES:
        raise ExpressionError(f"{what}: expression of {nodes} terms; at most {MAX_NODES}")

    def build(node, t, tau):
        if isinstance(node, ast.Expression):
            return build(node.body, t, tau)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id == "t":
                return t
            if node.id == "tau":
                return tau
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            raise ExpressionError(f"{what}: unknown name {node.id!r} in {_short(text)!r}; allowed: t, tau, "
                                  f"{', '.join(CONSTANTS)} and the functions {', '.join(FUNCTIONS)}")
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            a, b = build(node.left, t, tau), build(node.right, t, tau)
            if isinstance(a, float) and isinstance(b, float):
                op = ast.unparse(node)
                try:
                    return _constant(_BINARY[type(node.op)](a, b), what, text, op)
                except ZeroDivisionError as exc:
                    raise ExpressionError(f"{what}: {op} divides by zero in {_short(text)!r}") from exc
                except OverflowError as exc:
                    raise ExpressionError(f"{what}: {op} overflows in {_short(text)!r}") from exc
            return _BINARY[type(node.op)](a, b)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = build(node.operand, t, tau)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            if node.func.id not in FUNCTIONS:
                raise ExpressionError(f"{what}: unknown function {node.func.id!r} in {_short(text)!r}; "
                                      f"allowed: {', '.join(FUNCTIONS)}")
            if len(node.args) != 1:
                raise ExpressionError(f"{what}: {node.func.id} takes one argument in {_short(text)!r}")
            arg = build(node.args[0], t, tau)
            if isinstance(arg, float):
                return _constant(float(FUNCTIONS[node.func.id](arg)), what, text, ast.unparse(node))
            return FUNCTIONS[node.func.id](arg)
        raise ExpressionError(f"{what}: {type(node).__name__} is not allowed in {_short(text)!r} "
                              "(only numbers, t, tau, pi, e, + - * / ** and the listed functions)")

    # validate once with symbols, so errors surface when the path is read, not when it runs
    try:
        build(tree, ca.SX.sym("t"), ca.SX.sym("tau"))
    except RecursionError as exc:
        raise ExpressionError(f"{what}: expression nested too deeply to build") from exc
    return lambda t, tau: build(tree, t, tau)
