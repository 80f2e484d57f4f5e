"""Numpy printer: SymPy's NumPyPrinter with symgran's guard and a branch rule.

Only two rules differ from SymPy's: ``PosPow`` prints as the module helper
``_pospow`` and ``Piecewise`` as nested ``numpy.where`` (always defined: no
``nan`` default).  Everything else is SymPy's own numpy printing, which shares
no code with the CasADi printer, so their agreement is a real check.
"""
from __future__ import annotations

import sympy as sp
from sympy.printing.numpy import NumPyPrinter

__all__ = ["SymgranNumPyPrinter"]


class SymgranNumPyPrinter(NumPyPrinter):
    def __init__(self):
        super().__init__({"fully_qualified_modules": True, "inline": True, "allow_unknown_functions": False})

    def _print_PosPow(self, expr):
        u, k = expr.args
        return f"_pospow({self._print(u)}, {self._print(k)})"

    def _print_Piecewise(self, expr):
        *pairs, (last_e, last_c) = expr.args
        if last_c != sp.true:
            raise NotImplementedError("Piecewise without a final True branch")
        out = self._print(last_e)
        for e, c in reversed(pairs):
            out = f"numpy.where({self._print(c)}, {self._print(e)}, {out})"
        return out

    def _print_Infinity(self, expr):
        return "numpy.inf"

    def _print_NegativeInfinity(self, expr):
        return "(-numpy.inf)"

    def _print_Rational(self, expr):
        return f"({expr.p}/{expr.q})"

    def _print_Half(self, expr):
        return "(1/2)"

    def _print_Float(self, expr):
        return repr(float(expr))
