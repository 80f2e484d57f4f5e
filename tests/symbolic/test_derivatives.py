"""symgran.symbolic.guards.derivative and tangent: finite wherever the function is, the kink convention."""
import math

import numpy as np
import pytest
import sympy as sp

from symgran.symbolic.guards import PosPow, derivative, macaulay, tangent

u = sp.Symbol("u", real=True)
a = sp.Symbol("a", positive=True)
v = sp.Symbol("v", real=True)
c = sp.Symbol("c", positive=True)


def value(expr, **at):
    return complex(sp.N(expr.subs({sp.Symbol(k, **({"positive": True} if k in "ac" else {"real": True})): x
                                   for k, x in at.items()}), 30))


# -- powers with a symbolic or non-integer exponent ---------------------------------------------


def test_a_symbolic_power_is_differentiated_as_a_guarded_power_not_as_a_u_power_over_u():
    d = derivative(u ** a, u)
    assert not d.has(1 / u) and not d.has(u ** a / u)
    assert value(d, u=0, a=0.5) == 0                                         # the inactive branch, not 0/0
    assert value(d, u=0.3, a=0.5) == pytest.approx(0.5 * 0.3 ** -0.5, rel=1e-14)
    assert value(d, u=2.0, a=3.5) == pytest.approx(3.5 * 2.0 ** 2.5, rel=1e-14)


@pytest.mark.parametrize("k", [sp.Rational(1, 2), sp.Rational(1, 3), sp.Float(0.7), sp.Rational(5, 2)])
def test_a_non_integer_power_has_derivative_zero_at_zero(k):
    d = derivative(u ** k, u)
    assert value(d, u=0) == 0
    assert value(d, u=0.4) == pytest.approx(float(k) * 0.4 ** (float(k) - 1), rel=1e-13)


@pytest.mark.parametrize("k", [2, 3, -1, -2, sp.Float(2.0)])
def test_an_integer_power_keeps_its_derivative_for_a_negative_base(k):
    assert value(derivative(u ** k, u), u=-2.0) == pytest.approx(float(k) * (-2.0) ** (float(k) - 1), rel=1e-14)


def test_a_power_of_a_positive_base_needs_no_guard():
    assert derivative(c ** a, a) == c ** a * sp.log(c)
    assert not derivative(c ** a, c).has(sp.Piecewise, PosPow)


def test_the_exponent_derivative_is_finite_at_zero():
    d = derivative((u * v) ** a, a)
    assert value(d, u=0, v=1.0, a=0.5) == 0                                  # not 0 * log 0
    assert value(d, u=2.0, v=1.5, a=0.5) == pytest.approx(3.0 ** 0.5 * math.log(3.0), rel=1e-14)


def test_pospow_with_a_constant_tangent_keeps_the_fdiff_form():
    k = sp.Symbol("k", real=True)
    assert derivative(PosPow(u, k), u) == k * PosPow(u, k - 1)
    assert derivative(macaulay(1 - u), u) == -PosPow(1 - u, 0)


# -- branches: the derivative is selected, never a derivative times an indicator ---------------------


def test_an_infinite_tangent_outside_the_guard_is_not_multiplied_by_its_zero():
    # PosPow(log v, 2) is 0 for v <= 1, and at v = 0 d(log v)/dv is infinite
    w = sp.Symbol("w", real=True)
    t = tangent(PosPow(w, 2), {v: {0: sp.Integer(1)}, w: {0: 1 / v}})[0]
    assert value(t.subs(w, sp.log(v)), v=2.0) == pytest.approx(2 * math.log(2.0) / 2.0, rel=1e-14)
    assert t.subs({w: -sp.oo, v: 0}) == 0                                  # not 0 * oo


def test_a_branch_derivative_keeps_the_chain_rule_inside_the_branch():
    w = sp.Symbol("w", real=True)                                          # w = 1/v: infinite at v = 0
    e = sp.Piecewise((w ** 2, v > 0), (0, True))
    t = tangent(e, {v: {0: sp.Integer(1)}, w: {0: -1 / v ** 2}})[0]
    assert isinstance(t, sp.Piecewise)
    assert t.subs({v: 0, w: sp.zoo}) == 0
    assert value(t.subs(w, 1 / v), v=0.5) == pytest.approx(-2 * 2.0 ** 3, rel=1e-14)


def test_conditions_have_no_derivative():
    assert tangent(u > 0, {u: {0: sp.Integer(1)}}) == {}


def test_selections_with_the_same_conditions_share_one_per_column():
    p1 = sp.Piecewise((u ** 2, v > 0), (1, True))
    p2 = sp.Piecewise((u ** 3, v > 0), (2, True))
    w = sp.Symbol("w", real=True)
    t = tangent(p1 * w + p2, {u: {0: sp.Integer(1)}, w: {0: sp.Integer(1), 1: sp.Integer(1)}})
    assert sum(1 for n in sp.preorder_traversal(t[0]) if isinstance(n, sp.Piecewise)) <= 2   # one selection + p1
    assert value(t[0], u=0.5, v=1.0, w=3.0) == pytest.approx(2 * 0.5 * 3.0 + 3 * 0.25 + 0.25, rel=1e-14)


# -- the rules agree with sympy.diff wherever everything is smooth --------------------------------------------


EXPRESSIONS = [
    sp.exp(-u * v) * PosPow(u, sp.Rational(3, 2)),
    sp.Piecewise((u ** a / (c ** a + u ** a), u > 0), (0, True)) * sp.tan(v),
    sp.log(1 + PosPow(u - v, 2)) / (1 + v ** 2),
    sp.sqrt(u * v + 3) * macaulay(v - u) + (u * v) ** sp.Rational(1, 3),
    sp.Piecewise((0, v <= 0), (u / v, True)) + PosPow(u, -1) * v ** 3,
]


@pytest.mark.parametrize("i", range(len(EXPRESSIONS)))
@pytest.mark.parametrize("wrt", ["u", "v", "a"])
def test_the_rules_agree_with_sympy_where_smooth(i, wrt):
    e, s = EXPRESSIONS[i], {"u": u, "v": v, "a": a}[wrt]
    rng = np.random.default_rng(i)
    for _ in range(3):
        at = {"u": rng.uniform(0.2, 2.0), "v": rng.uniform(0.2, 2.0) * rng.choice([-1, 1]) if i != 3 else
              rng.uniform(0.2, 2.0), "a": rng.uniform(0.3, 2.0), "c": rng.uniform(0.01, 1.0)}
        if i in (2, 3) and abs(at["u"] - at["v"]) < 0.05:
            continue
        got, want = value(derivative(e, s), **at), value(sp.diff(e, s), **at)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-14)
