"""CasADi printer: SymPy expressions to Python source that builds CasADi SX.

Shaped like SymPy's backends: one dispatch rule (``_print_<ClassName>`` along
the MRO), an explicit mapping table for plain functions, a few hand-written
methods (Piecewise, PosPow, Pow, relationals), and an unsupported node raises at
once, naming its type.  Every operand is parenthesised: the output is for a
machine to run and a human to audit, not to be pretty.
"""
from __future__ import annotations

import sympy as sp
from sympy.printing.printer import Printer

__all__ = ["CasadiPrinter", "FUNCTION_TABLE", "UnsupportedNode"]

#: SymPy function class name -> CasADi callable.
FUNCTION_TABLE = {
    "exp": "ca.exp",
    "log": "ca.log",
    "sin": "ca.sin",
    "cos": "ca.cos",
    "tan": "ca.tan",
    "atan": "ca.atan",
    "tanh": "ca.tanh",
    "Abs": "ca.fabs",
}

_RELATIONS = {"StrictGreaterThan": ">", "StrictLessThan": "<", "GreaterThan": ">=", "LessThan": "<=",
              "Equality": "==", "Unequality": "!="}


class UnsupportedNode(NotImplementedError):
    pass


class CasadiPrinter(Printer):
    printmethod = "_casadi"

    def emptyPrinter(self, expr):
        raise UnsupportedNode(f"the CasADi printer has no rule for {type(expr).__name__}: {expr}")

    # atoms
    def _print_Symbol(self, expr):
        return expr.name

    _print_Dummy = _print_Symbol

    def _print_Integer(self, expr):
        return f"{int(expr)}.0" if abs(int(expr)) < 2 ** 53 else repr(float(expr))

    _print_Zero = _print_One = _print_NegativeOne = _print_Integer

    def _print_Rational(self, expr):
        return f"({expr.p}/{expr.q})"

    _print_Half = _print_Rational

    def _print_Float(self, expr):
        return repr(float(expr))

    def _print_Pi(self, expr):
        return "ca.pi"

    def _print_Exp1(self, expr):
        return "ca.exp(1.0)"

    def _print_Infinity(self, expr):
        return "ca.inf"

    def _print_NegativeInfinity(self, expr):
        return "(-ca.inf)"

    def _print_BooleanTrue(self, expr):
        return "1.0"

    def _print_BooleanFalse(self, expr):
        return "0.0"

    # arithmetic
    def _print_Add(self, expr):
        return "(" + " + ".join(self._print(a) for a in sp.Add.make_args(expr)) + ")"

    def _print_Mul(self, expr):
        return "(" + "*".join(self._print(a) for a in sp.Mul.make_args(expr)) + ")"

    def _print_Pow(self, expr):
        b, e = expr.args
        if e == -1:
            return f"(1.0/{self._print(b)})"
        if e == sp.Rational(1, 2):
            return f"ca.sqrt({self._print(b)})"
        if e == sp.Rational(-1, 2):
            return f"(1.0/ca.sqrt({self._print(b)}))"
        if e.is_Integer and 1 < int(e) <= 4:
            return f"({self._print(b)})**{int(e)}"
        if b == sp.E:
            return f"ca.exp({self._print(e)})"
        return f"ca.power({self._print(b)}, {self._print(e)})"

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name not in FUNCTION_TABLE:
            return self.emptyPrinter(expr)
        return f"{FUNCTION_TABLE[name]}(" + ", ".join(self._print(a) for a in expr.args) + ")"

    def _print_PosPow(self, expr):
        u, k = expr.args
        return f"_pospow({self._print(u)}, {self._print(k)})"

    # branches
    def _print_Relational(self, expr):
        op = _RELATIONS.get(type(expr).__name__)
        if op is None:
            return self.emptyPrinter(expr)
        return f"({self._print(expr.lhs)} {op} {self._print(expr.rhs)})"

    def _fold(self, fn, args):
        # fold n-ary logic into nested binary calls (SymPy would re-flatten And(a, And(b, c)))
        out = self._print(args[0])
        for a in args[1:]:
            out = f"{fn}({out}, {self._print(a)})"
        return out

    def _print_And(self, expr):
        return self._fold("ca.logic_and", expr.args)

    def _print_Or(self, expr):
        return self._fold("ca.logic_or", expr.args)

    def _print_Not(self, expr):
        return f"ca.logic_not({self._print(expr.args[0])})"

    def _print_Piecewise(self, expr):
        *pairs, (last_e, last_c) = expr.args
        if last_c != sp.true:
            raise UnsupportedNode("Piecewise without a final True branch")
        out = self._print(last_e)
        for e, c in reversed(pairs):
            out = f"ca.if_else({self._print(c)}, {self._print(e)}, {out})"
        return out

    @classmethod
    def supported_node_names(cls):
        names = {n[len("_print_"):] for n in dir(cls) if n.startswith("_print_")}
        return names | set(FUNCTION_TABLE)
