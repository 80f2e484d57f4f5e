"""Named decisions at the model's non-smooth and singular places.

One opaque function carries every guard: ``PosPow(u, k)`` is u**k where
u > 0 and 0 elsewhere.  Its derivative is ``k*PosPow(u, k - 1)``, so the
convention at a kink is built in: the derivative of <x> at x = 0 is 0, and
of |A| at A = 0 is 0 (the zero subgradient).  Because it is a single function
and not a ``Piecewise``, SymPy never folds it into conditions, and the
printers emit one guarded power for it (numpy ``where``, CasADi ``if_else``,
both of which select a branch, so the unselected one may be non-finite).

Derivatives that code generation emits come from :func:`tangent` (forward mode,
for the cse'd programs) and :func:`derivative` (a whole expression), not from
``sympy.diff``, whose chain rule multiplies outside the branches: there a
Piecewise's derivative is the Piecewise of the derivatives times the tangent of
an intermediate, and 0 * NaN is NaN where that intermediate is only meaningful
inside the branch.  The rules, which keep a derivative finite wherever its
function is finite (the kink convention of docs/model.md):

* ``Piecewise``: each branch's full derivative (chain rule included), selected
  by the same conditions.  Conditions have no derivative.
* ``PosPow(u, k)`` and a real power ``u**k`` whose exponent is symbolic or not
  an integer (``u**k`` is then defined for u > 0 only): k u**(k-1) du +
  u**k log(u) dk where u > 0, else 0 (the inactive branch), selected, so that
  an infinite du where u <= 0 is never multiplied by 0.  Never k u**k / u.
  When du and dk are constants the same value is written with PosPow, as
  ``PosPow.fdiff`` gives it: k PosPow(u, k - 1) du.
* integer powers, a power of a positive base, sums, products and functions:
  the usual rules.
"""
from __future__ import annotations

import sympy as sp

__all__ = ["PosPow", "macaulay", "step", "floor", "guarded_sqrt", "frobenius_norm", "ratio_law", "tangent",
           "derivative"]


class PosPow(sp.Function):
    """u**k for u > 0, else 0.  Derivative in u: k*PosPow(u, k - 1)."""

    nargs = 2

    @classmethod
    def eval(cls, u, k):
        # Decided by SymPy's assumptions, so that a branch substitution (e.g.
        # J_el = 1 + delta with delta > 0) resolves the guard symbolically.
        if u.is_positive:
            return u ** k
        if u.is_nonpositive:
            return sp.Integer(0)
        return None

    def fdiff(self, argindex=1):
        u, k = self.args
        if argindex == 1:
            return k * PosPow(u, k - 1)
        if argindex == 2:
            # Only parameter sensitivities need this; log(u) is finite where u > 0.
            return PosPow(u, k) * sp.log(PosPow(u, 1) + step_complement(u))
        raise sp.ArgumentIndexError(self, argindex)

    def _eval_power(self, e):
        # (u^k)^e = u^(ke) for u > 0, and 0^e = 0 for e > 0: exact for e > 0.
        u, k = self.args
        if e.is_positive:
            return PosPow(u, k * e)
        return None

    def _eval_is_nonnegative(self):
        return True

    def _eval_is_real(self):
        return True


def step_complement(u):
    """1 where u <= 0, 0 where u > 0 (keeps log(.) finite off the support)."""
    return 1 - PosPow(u, 0)


def macaulay(x):
    """Macaulay bracket (8): <x> = max(x, 0); derivative 0 at x = 0."""
    return PosPow(x, 1)


def step(x):
    """1 for x > 0, else 0 (the derivative of <x>)."""
    return PosPow(x, 0)


def floor(x, lower):
    """max(x, lower), continuous; derivative 0 at and below ``lower``."""
    return lower + PosPow(x - lower, 1)


def guarded_sqrt(u):
    """sqrt(u) for u >= 0, with derivative 0 (not infinity) at u = 0."""
    return PosPow(u, sp.Rational(1, 2))


def frobenius_norm(a: sp.Matrix):
    """|A| = sqrt(A . A), derivative 0 at A = 0."""
    return guarded_sqrt(sum(a[i, j] ** 2 for i in range(a.rows) for j in range(a.cols)))


def ratio_law(law, argument, numerator, denominator, at_zero_numerator):
    """A law f(X) evaluated at X = numerator/denominator, free of the division.

    The law is written once, as the paper prints it, in its argument X (for
    example a friction law mu(I) of an inertial number I = n/d).  Here X = n/d with n, d >= 0,
    and d = 0 (no contact, p = 0) is a real state where X = +infinity.  The law
    is rewritten as one fraction in n and d, which is finite at d = 0 and
    equals the limit X -> +infinity there.  At n = 0 the value is the law's
    limit X -> 0, passed in explicitly because 0/0 (n = d = 0) has no value of
    its own; the derivative there is 0 by the same convention as PosPow.
    """
    n, d = sp.Dummy("n", positive=True), sp.Dummy("d", positive=True)
    rewritten = sp.together(sp.expand_power_base(law.subs(argument, n / d), force=True))
    rewritten = sp.powsimp(rewritten, force=True)
    if n not in rewritten.free_symbols:
        raise ValueError(f"law {law} does not depend on {argument}")
    # The rewritten law must be finite at d = 0 (X -> infinity) for n > 0.
    at_infinity = rewritten.subs(n, 1).subs(d, 0)
    if at_infinity.has(sp.zoo, sp.oo, -sp.oo, sp.nan) or at_infinity.is_finite is False:
        raise ValueError(f"law {law} has no finite limit as {argument} -> infinity")
    expr = rewritten.subs({n: numerator, d: denominator})
    return sp.Piecewise((expr, numerator > 0), (at_zero_numerator, True))


# -- kink-safe derivatives ---------------------------------------------------------------------

_CONDITIONS = (sp.core.relational.Relational, sp.logic.boolalg.BooleanFunction, sp.logic.boolalg.BooleanAtom)
_ZERO = sp.Integer(0)


def tangent(expr, seeds: dict, name=None) -> dict:
    """Forward-mode derivative of ``expr``: ``{column: d expr / d column}``, zero entries left out.

    ``seeds`` maps a symbol to its own tangent ``{column: expression}`` (an
    independent variable j: ``{j: 1}``; an intermediate w: its derivatives); a
    symbol without a seed is a constant.  The rules are those of the module
    docstring.  The derivative is built as local partial derivatives (computed
    once, whatever the number of columns) times the tangents of the symbols,
    and the terms of selecting nodes with the same conditions share one
    selection per column.  ``name(g)``, if given, returns a symbol standing for
    a partial that several columns use (a program names it as an assignment).
    """
    tangents = _Tangents(seeds, name)
    return tangents.columns(tangents.of(sp.sympify(expr)))


def derivative(expr, symbol):
    """d expr / d symbol by the rules of :func:`tangent`, for a whole expression."""
    return tangent(expr, {symbol: {0: sp.Integer(1)}}).get(0, _ZERO)


def _integer_exponent(k) -> bool:
    """An exponent for which u**k is defined for every real u (an integer, or a float of integer value)."""
    if k.is_Integer:
        return True
    return bool(k.is_Float) and float(k).is_integer()


class _Tangent:
    """sum_a linear[a] * (tangent of symbol a), plus selections: for each tuple of conditions
    (c_1, ..., c_n) a list of n tangents, the i-th of which holds where c_i is the first true one."""

    __slots__ = ("linear", "groups")

    def __init__(self, linear=None, groups=None):
        self.linear = dict(linear or {})
        self.groups = dict(groups or {})

    def __bool__(self):
        return bool(self.linear) or bool(self.groups)

    def scaled(self, c) -> "_Tangent":
        return _Tangent({a: c * v for a, v in self.linear.items()},
                        {conds: [b.scaled(c) for b in branches] for conds, branches in self.groups.items()})

    def add(self, other: "_Tangent") -> "_Tangent":
        for a, v in other.linear.items():
            self.linear[a] = self.linear.get(a, _ZERO) + v
        for conds, branches in other.groups.items():
            mine = self.groups.get(conds)
            self.groups[conds] = list(branches) if mine is None else [_Tangent(m.linear, m.groups).add(b)
                                                                       for m, b in zip(mine, branches)]
        return self


class _Tangents:
    def __init__(self, seeds, name=None):
        self.seeds = seeds                  # symbol -> {column: tangent}
        self.name = name
        self.shared = {}                    # partial -> the symbol naming it
        self.placeholders = {}              # selecting node -> the symbol standing for it in partials
        self.nodes = {}                     # that symbol -> its node
        self.node_tangents = {}             # that symbol -> the node's _Tangent (each branch's, selected)
        self.kept = set()                   # selecting nodes left to sympy.diff (constant tangents)

    # -- the tangent of an expression, as partials times tangents --------------------------------
    def of(self, e) -> _Tangent:
        if isinstance(e, _CONDITIONS):        # a branch condition: piecewise constant
            return _Tangent()
        smooth = self._replace(e)
        out = _Tangent()
        for a in sorted(smooth.free_symbols, key=sp.default_sort_key):
            if a not in self.seeds and a not in self.node_tangents:
                continue
            partial = sp.diff(smooth, a)
            if partial == 0:
                continue
            partial = partial.xreplace(self.nodes)
            out.add(self.node_tangents[a].scaled(partial) if a in self.node_tangents else _Tangent({a: partial}))
        return out

    def _replace(self, e):
        """``e`` with every selecting node that needs its own tangent replaced by a symbol, so that the
        partials of the rest are safe by sympy.diff.  A guard or branch whose tangent is constant stays:
        there sympy.diff's chain rule multiplies by constants only and gives the same value."""
        if e.is_Atom or isinstance(e, _CONDITIONS) or not any(s in self.seeds for s in e.free_symbols):
            return e
        if e in self.placeholders:
            return self.placeholders[e]
        power = e.is_Pow and not _integer_exponent(e.exp) and not e.base.is_positive
        if (power or isinstance(e, (sp.Piecewise, PosPow))) and e not in self.kept:
            if isinstance(e, sp.Piecewise):
                branches = [self.of(b) for b, _ in e.args]
                t = _Tangent(groups={tuple(c for _, c in e.args): branches}) if any(branches) else _Tangent()
                keep = all(self._constant(b) for b in branches)
            else:
                t, constant = self._guarded_power(*e.args)
                keep = constant and not power             # sympy.diff writes k u**k/u for a real power
            if keep:
                self.kept.add(e)
            else:
                s = sp.Dummy("node", real=True)
                self.placeholders[e], self.nodes[s], self.node_tangents[s] = s, e, t
                return s
        return e.func(*(self._replace(a) for a in e.args))

    def _constant(self, t: _Tangent) -> bool:
        """Whether every column of ``t`` is a finite constant (then no selection is needed)."""
        return not t.groups and all(v.is_number and all(g.is_number for g in self.seeds[a].values())
                                    for a, v in t.linear.items())

    def _guarded_power(self, u, k):
        """The tangent of u**k for u > 0 (PosPow(u, k), or a real power whose exponent is not an integer),
        selected where u > 0, and whether the tangents of u and k are constant."""
        tu, tk = self.of(u), self.of(k)
        if self._constant(tu) and self._constant(tk):      # as PosPow.fdiff gives it
            return tu.scaled(k * PosPow(u, k - 1)).add(tk.scaled(PosPow(u, k) * sp.log(PosPow(u, 1)
                                                                                       + step_complement(u)))), True
        inside = tu.scaled(k * u ** (k - 1)).add(tk.scaled(u ** k * sp.log(u)))
        return _Tangent(groups={(u > 0, sp.true): [inside, _Tangent()]}), False

    # -- columns -------------------------------------------------------------------------------
    def columns(self, t: _Tangent) -> dict:
        out = {}
        for a, v in t.linear.items():
            if v == 0:
                continue
            v = self._share(v, len(self.seeds[a]))
            for j, da in self.seeds[a].items():
                out[j] = out.get(j, _ZERO) + v * da
        for conds, branches in t.groups.items():
            cols = [self.columns(b) for b in branches]
            for j in sorted(set().union(*cols)):
                out[j] = out.get(j, _ZERO) + sp.Piecewise(*[(c.get(j, _ZERO), cond) for c, cond in zip(cols, conds)])
        return {j: g for j, g in sorted(out.items()) if g != 0}

    def _share(self, v, uses):
        if self.name is None or uses < 2 or v.is_Atom or (v.is_Mul and len(v.args) == 2 and v.args[0].is_number
                                                           and v.args[1].is_Atom):
            return v
        if v not in self.shared:
            self.shared[v] = self.name(v)
        return self.shared[v]
