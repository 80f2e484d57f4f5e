"""Decide the sign of an expression: SymPy's assumptions first, then factor by factor with lemmas."""
from __future__ import annotations

import sympy as sp

__all__ = ["nonnegative", "SignResult"]


class SignResult:
    def __init__(self, proved: bool, used=(), unproved=None):
        self.proved = proved
        self.used = tuple(used)
        self.unproved = unproved

    def __bool__(self):
        return self.proved


def _factor_sign(f, lemmas, want_positive):
    """True if f >= 0 (> 0 when want_positive) by assumptions or a lemma; lemma name or None."""
    ok = f.is_positive if want_positive else f.is_nonnegative
    if ok:
        return True, None
    for lem, poly in lemmas:
        if want_positive and not lem.strict:
            continue
        ratio = sp.cancel(f / poly)
        if ratio.free_symbols & poly.free_symbols:
            continue
        if ratio.is_positive:
            return True, lem.name
    return False, None


def _atom_sign(f, lemmas, strict):
    """+1 if f >= 0 (> 0 if strict), -1 if f <= 0 (< 0 if strict), 0 if undecided; and the lemma used."""
    if f.is_number:
        if f > 0 or (not strict and f == 0):
            return 1, None
        if f < 0:
            return -1, None
        return 0, None
    ok, name = _factor_sign(f, lemmas, strict)
    if ok:
        return 1, name
    ok, name = _factor_sign(-f, lemmas, strict)
    if ok:
        return -1, name
    return 0, None


def nonnegative(expr, lemmas) -> SignResult:
    """Prove expr >= 0 from the signs of its factors.

    expr is written as num/den; every product factor (a polynomial one split
    into irreducible factors) gets a sign from assumptions or a named lemma,
    denominator factors strictly; even powers are signed by parity.  The
    product is >= 0 when the number of negative factors is even.
    """
    expr = sp.sympify(expr)
    # exp(arg) is positive for real arg; cancelling arg lets SymPy see it is real
    expr = expr.replace(lambda e: isinstance(e, sp.exp), lambda e: sp.exp(sp.cancel(e.args[0])))
    if expr == 0 or expr.is_nonnegative:
        return SignResult(True)
    num, den = sp.fraction(sp.together(expr))
    used, negatives = [], 0
    for part, strict in ((num, False), (den, True)):
        for arg in sp.Mul.make_args(part):
            base, power = arg.as_base_exp()
            if not (power.is_integer and power.is_positive):
                sign, name = _atom_sign(arg, lemmas, strict)
                items = [(sign, name, 1)]
            elif base.is_polynomial() and not base.is_number:
                coeff, factors = sp.factor_list(sp.expand(base))
                items = [(_atom_sign(sp.Integer(1) * coeff, lemmas, strict) + (power,))]
                items += [_atom_sign(f, lemmas, strict) + (k * power,) for f, k in factors]
            else:
                items = [_atom_sign(base, lemmas, strict) + (power,)]
            for sign, name, mult in items:
                if mult % 2 == 0 and not strict:
                    continue
                if sign == 0:
                    return SignResult(False, used, base if len(items) == 1 else arg)
                if sign < 0 and mult % 2 == 1:
                    negatives += 1
                if name:
                    used.append(name)
    if negatives % 2:
        return SignResult(False, used, "the product has an odd number of negative factors")
    return SignResult(True, sorted(set(used)))
