"""symgran.symbolic.guards: PosPow and its named uses, and ratio_law."""
import math

import numpy as np
import pytest
import sympy as sp

from symgran.symbolic import tensors as t
from symgran.symbolic.guards import (PosPow, floor, frobenius_norm, guarded_sqrt, macaulay, ratio_law, step,
                                     step_complement)

u, x = sp.symbols("u x", real=True)
k = sp.Symbol("k", real=True)
b = sp.Symbol("b", positive=True)

EXPONENTS = [sp.Integer(0), sp.Integer(1), sp.Integer(2), sp.Rational(1, 2), sp.Rational(3, 2), sp.Rational(-1, 2),
             sp.Integer(-1), sp.Float(0.7)]


def num(e):
    return complex(sp.N(e, 30))


# -- PosPow: values ------------------------------------------------------------------------


@pytest.mark.parametrize("kk", EXPONENTS)
@pytest.mark.parametrize("uu", [sp.Integer(3), sp.Rational(1, 4), sp.Float(2.5)])
def test_pospow_positive_argument_is_the_power(uu, kk):
    got = PosPow(uu, kk)
    assert not got.has(PosPow)
    assert float(got) == pytest.approx(float(uu) ** float(kk), rel=1e-14)


@pytest.mark.parametrize("kk", EXPONENTS)
@pytest.mark.parametrize("uu", [sp.Integer(0), sp.Float(0.0), sp.Integer(-2), sp.Rational(-1, 3), sp.Float(-0.5)])
def test_pospow_nonpositive_argument_is_zero(uu, kk):
    # including 0**0, 0**-1 and (-2)**(1/2): all 0, never nan / zoo / complex
    assert PosPow(uu, kk) == 0


def test_pospow_symbolic_exponent_evaluates_on_numbers():
    assert PosPow(sp.Integer(2), k) == 2 ** k
    assert PosPow(sp.Integer(0), k) == 0
    assert PosPow(sp.Integer(-5), k) == 0


def test_pospow_symbolic_argument_stays_unevaluated():
    e = PosPow(u, k)
    assert isinstance(e, PosPow)
    assert e.args == (u, k)


@pytest.mark.parametrize("value, expected", [(2.0, 2.0 ** 1.5), (0.0, 0.0), (-2.0, 0.0)])
def test_pospow_subs_numeric(value, expected):
    assert float(PosPow(u, sp.Rational(3, 2)).subs(u, value)) == pytest.approx(expected, rel=1e-14)


def test_pospow_is_nonnegative_and_real():
    e = PosPow(u, k)
    assert e.is_nonnegative is True
    assert e.is_real is True


# -- PosPow: derivative and the kink convention ----------------------------------------------


def test_pospow_derivative_rule_symbolic_exponent():
    assert sp.diff(PosPow(u, k), u) == k * PosPow(u, k - 1)


@pytest.mark.parametrize("kk", [sp.Integer(1), sp.Integer(2), sp.Integer(3), sp.Rational(1, 2), sp.Rational(5, 2)])
def test_pospow_derivative_rule_numeric_exponent(kk):
    assert sp.simplify(sp.diff(PosPow(u, kk), u) - kk * PosPow(u, kk - 1)) == 0


@pytest.mark.parametrize("kk", [sp.Integer(2), sp.Rational(1, 2), sp.Rational(3, 2)])
@pytest.mark.parametrize("u0", [0.3, 1.7])
def test_pospow_derivative_matches_finite_difference(kk, u0):
    h = 1e-6
    fd = (float(PosPow(sp.Float(u0 + h, 30), kk)) - float(PosPow(sp.Float(u0 - h, 30), kk))) / (2 * h)
    assert float(sp.diff(PosPow(u, kk), u).subs(u, u0)) == pytest.approx(fd, rel=1e-7)


def test_pospow_derivative_in_the_exponent():
    d = sp.diff(PosPow(u, k), k)
    assert float(d.subs({u: 2, k: 3})) == pytest.approx(8 * math.log(2), rel=1e-14)
    # off the support: 0, and the log stays finite (no zoo/nan)
    for value in (0, -1):
        v = d.subs({u: value, k: 3})
        assert v == 0


def test_step_complement():
    assert step_complement(sp.Integer(2)) == 0
    assert step_complement(sp.Integer(0)) == 1
    assert step_complement(sp.Integer(-2)) == 1


def test_macaulay_values_and_derivative_at_kink():
    assert [macaulay(sp.Integer(v)) for v in (-2, 0, 3)] == [0, 0, 3]
    dm = sp.diff(macaulay(x), x)
    assert dm.subs(x, 0) == 0          # the stated convention at the kink
    assert dm.subs(x, 1) == 1
    assert dm.subs(x, -1) == 0


def test_step_values():
    assert [step(sp.Integer(v)) for v in (-1, 0, 1)] == [0, 0, 1]
    assert step(sp.Rational(1, 10)) == 1


def test_guarded_sqrt_values_and_derivative_at_zero():
    assert guarded_sqrt(sp.Integer(4)) == 2
    assert guarded_sqrt(sp.Integer(0)) == 0
    assert guarded_sqrt(sp.Integer(-4)) == 0
    ds = sp.diff(guarded_sqrt(x), x)
    at0 = ds.subs(x, 0)
    assert at0 == 0
    assert at0.is_finite
    assert not at0.has(sp.zoo, sp.nan, sp.oo)
    assert float(ds.subs(x, 4)) == pytest.approx(0.25)


def test_frobenius_norm_value_and_zero_subgradient():
    syms = sp.symbols("a0:9", real=True)
    A = sp.Matrix(3, 3, syms)
    n = frobenius_norm(A)
    rng = np.random.default_rng(0)
    vals = rng.normal(size=9)
    assert float(n.subs(dict(zip(syms, vals)))) == pytest.approx(np.linalg.norm(vals), rel=1e-14)
    zero = {s: 0 for s in syms}
    assert n.subs(zero) == 0
    for s in syms:
        g = sp.diff(n, s).subs(zero)
        assert g == 0


def test_frobenius_norm_of_deviator_is_zero_for_identity():
    assert frobenius_norm(t.dev(sp.eye(3))) == 0


# -- PosPow: powers fold ---------------------------------------------------------------------


def test_pospow_power_with_positive_symbol_folds():
    e = PosPow(u, sp.Rational(1, 2)) ** b
    assert e == PosPow(u, b / 2)
    assert isinstance(e, PosPow)


def test_pospow_power_with_positive_number_folds():
    assert PosPow(u, sp.Rational(1, 2)) ** 4 == PosPow(u, 2)
    assert PosPow(u, 3) ** sp.Rational(1, 3) == PosPow(u, 1)


def test_guarded_sqrt_power_folds():
    assert guarded_sqrt(u) ** b == PosPow(u, b / 2)


@pytest.mark.parametrize("e", [sp.Integer(-1), sp.Rational(-1, 2), sp.Symbol("c", real=True)])
def test_pospow_power_does_not_fold_for_nonpositive_or_unknown_exponent(e):
    # 0**e is not 0 for e <= 0, so folding would be wrong off the support
    p = PosPow(u, 2) ** e
    assert not isinstance(p, PosPow)
    assert isinstance(p, sp.Pow)


# -- floor -------------------------------------------------------------------------------------


def test_floor_values_and_continuity_at_lower():
    lo = sp.Rational(3, 10)
    assert floor(lo, lo) == lo
    for h in (sp.Rational(1, 10 ** 6), sp.Rational(1, 10 ** 12)):
        assert floor(lo - h, lo) == lo
        assert floor(lo + h, lo) == lo + h
        assert abs(floor(lo + h, lo) - floor(lo, lo)) <= h
    assert floor(sp.Integer(2), lo) == 2
    assert floor(sp.Integer(-2), lo) == lo


def test_floor_is_max_symbolic_lower():
    lo = sp.Symbol("lo", real=True)
    f = floor(x, lo)
    rng = np.random.default_rng(3)
    for xv, lv in rng.normal(size=(10, 2)):
        assert float(f.subs({x: xv, lo: lv})) == pytest.approx(max(xv, lv), rel=1e-14, abs=1e-15)
    # continuity at x = lo, for a symbolic lower bound too
    assert f.subs(x, lo) == lo
    df = sp.diff(f, x)
    assert df.subs(x, lo) == 0   # derivative 0 at the floor
    assert df.subs({x: 2, lo: 1}) == 1


# -- ratio_law ---------------------------------------------------------------------------------

n_s, d_s = sp.symbols("n d", nonnegative=True)
X = sp.Symbol("X", nonnegative=True)
mu1, mu2, I0 = sp.symbols("mu1 mu2 I0", positive=True)
phi_J, a_c = sp.symbols("phi_J a_c", positive=True)

MU_LAW = mu1 + (mu2 - mu1) / (1 + I0 / X)
PHI_LAW = phi_J / (1 + a_c / phi_J * X ** b)


@pytest.fixture(scope="module")
def mu_rewritten():
    return ratio_law(MU_LAW, X, n_s, d_s, at_zero_numerator=mu1)


@pytest.fixture(scope="module")
def phi_rewritten():
    return ratio_law(PHI_LAW, X, n_s, d_s, at_zero_numerator=phi_J)


def _mu_params(rng):
    m1, m2 = np.sort(rng.uniform(0.1, 1.0, 2))
    return {mu1: m1, mu2: m2, I0: rng.uniform(0.001, 0.1)}


def _phi_params(rng):
    return {phi_J: rng.uniform(0.5, 0.7), a_c: rng.uniform(0.05, 0.5), b: rng.uniform(0.1, 1.5)}


@pytest.mark.parametrize("seed", range(5))
def test_ratio_law_mu_equals_law_at_ratio(mu_rewritten, seed):
    rng = np.random.default_rng(seed)
    par = _mu_params(rng)
    nv, dv = rng.uniform(1e-3, 5.0, 2)
    got = float(mu_rewritten.subs({**par, n_s: nv, d_s: dv}))
    expected = float(MU_LAW.subs({**par, X: nv / dv}))
    assert got == pytest.approx(expected, rel=1e-13)


@pytest.mark.parametrize("seed", range(5))
def test_ratio_law_mu_at_zero_denominator_is_limit(mu_rewritten, seed):
    rng = np.random.default_rng(seed)
    par = _mu_params(rng)
    nv = rng.uniform(1e-3, 5.0)
    assert float(mu_rewritten.subs({**par, n_s: nv, d_s: 0})) == pytest.approx(par[mu2], rel=1e-14)


def test_ratio_law_mu_limits_symbolic(mu_rewritten):
    npos = sp.Symbol("npos", positive=True)
    assert sp.simplify(mu_rewritten.subs({n_s: npos, d_s: 0}) - mu2) == 0
    assert sp.limit(MU_LAW, X, sp.oo) == mu2
    # at n = 0: the given value, whatever d is (including the 0/0 point n = d = 0)
    assert mu_rewritten.subs(n_s, 0) == mu1
    assert mu_rewritten.subs({n_s: 0, d_s: 0}) == mu1
    assert mu_rewritten.subs({n_s: 0, d_s: 3}) == mu1


def test_ratio_law_at_zero_numerator_is_the_given_value():
    r = ratio_law(MU_LAW, X, n_s, d_s, at_zero_numerator=sp.Integer(42))
    assert r.subs(n_s, 0) == 42


def test_ratio_law_result_has_no_division_by_denominator(mu_rewritten, phi_rewritten):
    for r in (mu_rewritten, phi_rewritten):
        expr = r.args[0].expr
        assert not expr.subs(d_s, 0).has(sp.zoo, sp.nan, sp.oo)


@pytest.mark.parametrize("seed", range(5))
def test_ratio_law_phi_equals_law_at_ratio(phi_rewritten, seed):
    rng = np.random.default_rng(seed)
    par = _phi_params(rng)
    nv, dv = rng.uniform(1e-3, 5.0, 2)
    got = float(phi_rewritten.subs({**par, n_s: nv, d_s: dv}))
    expected = float(PHI_LAW.subs({**par, X: nv / dv}))
    assert got == pytest.approx(expected, rel=1e-13)


@pytest.mark.parametrize("seed", range(5))
def test_ratio_law_phi_at_zero_denominator_is_limit(phi_rewritten, seed):
    rng = np.random.default_rng(seed)
    par = _phi_params(rng)
    nv = rng.uniform(1e-3, 5.0)
    # phi_J/(1 + a/phi_J X**b) -> 0 as X -> infinity for b > 0
    assert float(phi_rewritten.subs({**par, n_s: nv, d_s: 0})) == 0.0


def test_ratio_law_phi_limits_symbolic(phi_rewritten):
    npos = sp.Symbol("npos", positive=True)
    assert sp.simplify(phi_rewritten.subs({n_s: npos, d_s: 0})) == 0
    assert phi_rewritten.subs(n_s, 0) == phi_J
    assert phi_rewritten.subs({n_s: 0, d_s: 0}) == phi_J


@pytest.mark.parametrize("law", [X, 3 * X + 1, X ** 2 / (1 + X), sp.sqrt(X),
                                 X ** 2 / (1 + sp.sqrt(X))])
def test_ratio_law_rejects_law_without_finite_limit_at_infinity(law):
    with pytest.raises(ValueError, match="no finite limit"):
        ratio_law(law, X, n_s, d_s, at_zero_numerator=0)


@pytest.mark.parametrize("law", [X ** b, mu1 * X ** b, X ** b / (1 + X ** (b / 2))])
def test_ratio_law_rejects_unbounded_power_with_symbolic_exponent(law):
    with pytest.raises(ValueError, match="no finite limit"):
        ratio_law(law, X, n_s, d_s, at_zero_numerator=0)


def test_ratio_law_rejects_unbounded_power_in_a_sum():
    # the same power in a sum is caught, because together() leaves d**b in a denominator
    with pytest.raises(ValueError, match="no finite limit"):
        ratio_law(1 + X ** b, X, n_s, d_s, at_zero_numerator=1)


def test_ratio_law_rejects_law_independent_of_argument():
    with pytest.raises(ValueError, match="does not depend"):
        ratio_law(mu1 + 0 * X, X, n_s, d_s, at_zero_numerator=mu1)


def test_ratio_law_with_expression_arguments():
    # n and d may be expressions, as in the model (phi_J q, (phi_J - phi_s) s)
    q, s = sp.symbols("q s", nonnegative=True)
    r = ratio_law(MU_LAW, X, 2 * q, 3 * s, at_zero_numerator=mu1)
    par = {mu1: 0.3, mu2: 0.6, I0: 0.01}
    assert float(r.subs({**par, q: 0.5, s: 0.2})) == pytest.approx(float(MU_LAW.subs({**par, X: 1.0 / 0.6})),
                                                                   rel=1e-13)
    assert float(r.subs({**par, q: 0.5, s: 0})) == pytest.approx(0.6, rel=1e-14)
    assert r.subs({**par, q: 0, s: 0}) == pytest.approx(0.3)
