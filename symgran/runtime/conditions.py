"""Conditions and parameter expressions written in a derivation's metadata, evaluated on arrays.

A derivation states, as short texts, where its branches lie (``"rate > 0 and
q < q_max"``), where it is smooth, and bounds or sampling ranges that depend
on parameters (``"0.999*q_max"``).  They are parsed with ``ast`` (never
``eval``) and evaluated with numpy over named arrays: state, input, output and
parameter names.  Allowed: numbers, names, + - * / **, comparisons (chained),
``and``/``or``/``not``, and the functions in ``FUNCTIONS``.
"""
from __future__ import annotations

import ast
import functools

import numpy as np

__all__ = ["ConditionError", "names_in", "evaluate", "FUNCTIONS"]

FUNCTIONS = {"abs": np.abs, "sqrt": np.sqrt, "exp": np.exp, "log": np.log, "min": np.minimum, "max": np.maximum}
_BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide, ast.Pow: np.power}
_COMPARE = {ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater, ast.GtE: np.greater_equal,
            ast.Eq: np.equal, ast.NotEq: np.not_equal}


class ConditionError(ValueError):
    """A condition or expression that cannot be read."""


@functools.lru_cache(maxsize=256)
def _parse(text: str):
    try:
        tree = ast.parse(str(text).strip(), mode="eval").body
    except SyntaxError as exc:
        raise ConditionError(f"cannot read {text!r}: {exc.msg}") from None
    names = set()

    def check(node):
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ConditionError(f"{text!r}: only numbers are allowed as constants, not {node.value!r}")
        elif isinstance(node, ast.Name):
            names.add(node.id)
        elif isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            check(node.left), check(node.right)
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd, ast.Not)):
            check(node.operand)
        elif isinstance(node, ast.Compare) and all(type(op) in _COMPARE for op in node.ops):
            check(node.left)
            for c in node.comparators:
                check(c)
        elif isinstance(node, ast.BoolOp):
            for v in node.values:
                check(v)
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS
              and not node.keywords):
            for a in node.args:
                check(a)
        else:
            raise ConditionError(f"{text!r}: {ast.dump(node)[:40]}... is not allowed (numbers, names, + - * / **, "
                                 f"comparisons, and/or/not, {', '.join(FUNCTIONS)})")

    check(tree)
    return tree, frozenset(names)


def names_in(text) -> set:
    """The names a condition or expression reads (raises ConditionError if it cannot be read)."""
    if isinstance(text, (int, float)) or text is None:
        return set()
    return set(_parse(text)[1])


def evaluate(text, values: dict):
    """The value of ``text`` (a number passes through) with ``values`` giving each name (arrays
    broadcast); a missing name raises ConditionError naming it."""
    if text is None or isinstance(text, (int, float)):
        return text
    tree, names = _parse(text)
    missing = sorted(names - set(values))
    if missing:
        raise ConditionError(f"{text!r}: no value for {', '.join(missing)}")

    def ev(node):
        if isinstance(node, ast.Constant):
            return float(node.value)
        if isinstance(node, ast.Name):
            return values[node.id]
        if isinstance(node, ast.BinOp):
            return _BINARY[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp):
            v = ev(node.operand)
            return np.logical_not(v) if isinstance(node.op, ast.Not) else (np.negative(v) if isinstance(
                node.op, ast.USub) else v)
        if isinstance(node, ast.Compare):
            left, out = ev(node.left), True
            for op, c in zip(node.ops, node.comparators):
                right = ev(c)
                out = np.logical_and(out, _COMPARE[type(op)](left, right))
                left = right
            return out
        if isinstance(node, ast.BoolOp):
            combine = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
            return functools.reduce(combine, (ev(v) for v in node.values))
        return FUNCTIONS[node.func.id](*(ev(a) for a in node.args))

    with np.errstate(all="ignore"):
        return ev(tree)
