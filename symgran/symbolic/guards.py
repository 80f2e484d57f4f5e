"""Named decisions at the model's non-smooth and singular places.

One opaque function carries every guard: ``PosPow(u, k)`` is u**k where
u > 0 and 0 elsewhere.  Its derivative is ``k*PosPow(u, k - 1)``, so the
convention at a kink is built in: the derivative of <x> at x = 0 is 0, and
of |A| at A = 0 is 0 (the zero subgradient).  Because it is a single function
and not a ``Piecewise``, SymPy never folds it into conditions, and the
printers emit one guarded power for it (numpy ``where``, CasADi ``if_else``,
both of which select a branch, so the unselected one may be non-finite).
"""
from __future__ import annotations

import sympy as sp

__all__ = ["PosPow", "macaulay", "step", "floor", "guarded_sqrt", "frobenius_norm", "ratio_law"]


class PosPow(sp.Function):
    """u**k for u > 0, else 0.  Derivative in u: k*PosPow(u, k - 1)."""

    nargs = 2

    @classmethod
    def eval(cls, u, k):
        # Decided by SymPy's assumptions, so that a branch substitution (e.g.
        # J_se = 1 + delta with delta > 0) resolves the guard symbolically.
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
    example mu(I*) of (42) or phi_c(I) of (26)).  Here X = n/d with n, d >= 0,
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
