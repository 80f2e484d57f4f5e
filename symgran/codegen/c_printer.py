"""C printer: SymPy's C99 printer with symgran's guard, branch and power rules.

Like the numpy printer it changes only what symgran needs: ``PosPow`` prints
as a guarded power (the unselected branch is never evaluated: C's ``?:``
short-circuits, so no NaN can leak from it), ``Piecewise`` as nested ``?:``
with a mandatory final True branch, and small integer or half-integer powers as
products and ``sqrt`` (exact rewrites; ``-ffast-math`` is never needed to get
them).  Everything else is SymPy's C99 printing.
"""
from __future__ import annotations

import sympy as sp
from sympy.printing.c import C99CodePrinter

__all__ = ["SymgranCPrinter"]

_MAX_PRODUCT = 8  # u**n as a product up to this |n|; pow() beyond (gcc keeps pow(u, 6.0) without fast-math)


#: math.h names a model's symbol must not shadow (a local ``exp`` would hide exp()), and the
#: emitter's own ``sg_`` names are prefixed so that no model name can meet them.
_MATH_NAMES = {"exp", "log", "pow", "sqrt", "cbrt", "sin", "cos", "tan", "atan", "atan2", "tanh", "fabs", "floor",
               "ceil", "fmax", "fmin", "log2", "ldexp", "isfinite", "isnan", "INFINITY", "NAN", "HUGE_VAL",
               "tgamma", "lgamma", "erf", "erfc", "hypot", "j0", "j1", "jn", "y0", "y1", "yn", "expm1", "log1p",
               "asin", "acos", "sinh", "cosh", "asinh", "acosh", "atanh", "round", "trunc", "fmod", "math_errhandling"}


class SymgranCPrinter(C99CodePrinter):
    def __init__(self):
        super().__init__({"allow_unknown_functions": False, "strict": True})
        self.reserved_words = set(self.reserved_words) | _MATH_NAMES

    def _power(self, base: str, k) -> str:
        """base**k for a numeric k, as a product or sqrt where that is exact, else pow()."""
        if k.is_Integer and 0 < abs(int(k)) <= _MAX_PRODUCT:
            prod = "*".join([f"({base})"] * abs(int(k)))
            return f"({prod})" if k > 0 else f"(1.0/({prod}))"
        if k == sp.Rational(1, 2):
            return f"sqrt({base})"
        if k == sp.Rational(-1, 2):
            return f"(1.0/sqrt({base}))"
        return f"pow({base}, {self._print(sp.Float(k) if k.is_Rational else k)})"

    def _print_Pow(self, expr):
        b, e = expr.args
        if e.is_number and e.is_real:
            return self._power(self._print(b), e)
        return f"pow({self._print(b)}, {self._print(e)})"

    def _print_PosPow(self, expr):
        u, k = expr.args
        cu = self._print(u)
        if k == 0:
            return f"(({cu}) > 0 ? 1.0 : 0.0)"
        if k == 1:
            return f"(({cu}) > 0 ? ({cu}) : 0.0)"
        value = self._power(cu, k) if k.is_number else f"pow({cu}, {self._print(k)})"
        return f"(({cu}) > 0 ? {value} : 0.0)"

    def _print_Piecewise(self, expr):
        *pairs, (last_e, last_c) = expr.args
        if last_c != sp.true:
            raise NotImplementedError("Piecewise without a final True branch")
        out = self._print(last_e)
        for e, c in reversed(pairs):
            out = f"(({self._print(c)}) ? ({self._print(e)}) : ({out}))"
        return out

    def _print_Rational(self, expr):
        return f"({expr.p}.0/{expr.q}.0)"

    def _print_Integer(self, expr):
        return f"{int(expr)}.0" if abs(int(expr)) < 2 ** 53 else repr(float(expr))

    _print_Zero = _print_One = _print_NegativeOne = _print_Integer

    def _print_Float(self, expr):
        return repr(float(expr))

    def _print_Pi(self, expr):
        return repr(float(sp.pi))      # not M_PI: that is POSIX, not C99

    def _print_Exp1(self, expr):
        return repr(float(sp.E))       # not M_E, for the same reason

    def _print_Infinity(self, expr):
        return "INFINITY"

    def _print_NegativeInfinity(self, expr):
        return "(-INFINITY)"

    def _print_BooleanTrue(self, expr):
        return "1"

    def _print_BooleanFalse(self, expr):
        return "0"
