"""The forward mode as it was before the kink-safe rules, for tests that show what they prevent.

``sympy.diff`` of each assignment in each symbol, times that symbol's tangent:
the product is formed outside every branch (a Piecewise's derivative times the
tangent of an intermediate that is only meaningful inside it), and a power with
a symbolic exponent is differentiated as a*u**a/u.  Monkeypatched over
``symgran.codegen.program.tangent`` it makes a deliberately broken program.
"""
import sympy as sp

_CONDITIONS = (sp.core.relational.Relational, sp.logic.boolalg.BooleanFunction, sp.logic.boolalg.BooleanAtom)


def sympy_chain_rule(expr, seeds, name=None):
    if isinstance(expr, _CONDITIONS):
        return {}
    out = {}
    for a in sorted(expr.free_symbols, key=sp.default_sort_key):
        if a in seeds:
            da = sp.diff(expr, a)
            for j, g in seeds[a].items():
                out[j] = out.get(j, sp.Integer(0)) + da * g
    return {j: g for j, g in out.items() if g != 0}
