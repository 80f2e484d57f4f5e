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

__all__ = ["ExpressionError", "compile_expression"]

FUNCTIONS = {"sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "log": ca.log, "sqrt": ca.sqrt,
             "tanh": ca.tanh, "sinh": ca.sinh, "cosh": ca.cosh, "atan": ca.atan, "fabs": ca.fabs}
CONSTANTS = {"pi": math.pi, "e": math.e}
_BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b, ast.Pow: lambda a, b: a ** b}


class ExpressionError(ValueError):
    pass


def compile_expression(text: str, what: str):
    """A function (t, tau) -> CasADi expression for ``text``; ``what`` names it in errors."""
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"{what}: cannot parse expression {text!r}: {exc.msg}") from exc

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
            raise ExpressionError(f"{what}: unknown name {node.id!r} in {text!r}; allowed: t, tau, "
                                  f"{', '.join(CONSTANTS)} and the functions {', '.join(FUNCTIONS)}")
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            return _BINARY[type(node.op)](build(node.left, t, tau), build(node.right, t, tau))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = build(node.operand, t, tau)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            if node.func.id not in FUNCTIONS:
                raise ExpressionError(f"{what}: unknown function {node.func.id!r} in {text!r}; "
                                      f"allowed: {', '.join(FUNCTIONS)}")
            if len(node.args) != 1:
                raise ExpressionError(f"{what}: {node.func.id} takes one argument in {text!r}")
            return FUNCTIONS[node.func.id](build(node.args[0], t, tau))
        raise ExpressionError(f"{what}: {type(node).__name__} is not allowed in {text!r} "
                              "(only numbers, t, tau, pi, e, + - * / ** and the listed functions)")

    # validate once with symbols, so errors surface when the path is read, not when it runs
    build(tree, ca.SX.sym("t"), ca.SX.sym("tau"))
    return lambda t, tau: build(tree, t, tau)
