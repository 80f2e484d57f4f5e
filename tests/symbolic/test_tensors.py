"""symgran.symbolic.tensors against numpy, on seeded random non-diagonal matrices."""
from functools import lru_cache

import numpy as np
import pytest
import sympy as sp

from symgran.symbolic import tensors as t

SEEDS = [0, 1, 2, 3, 7]

# Symbols of a general 3x3 A and B, row-major, and of a symmetric S in SYM_INDEX order.
A_SYMS = sp.symbols("a0:9", real=True)
B_SYMS = sp.symbols("b0:9", real=True)
S_SYMS = sp.symbols("s11 s22 s33 s12 s13 s23", real=True)
A = sp.Matrix(3, 3, A_SYMS)
B = sp.Matrix(3, 3, B_SYMS)
S = t.symmetric_from_components(S_SYMS)


def random_general(rng):
    """A general (non-symmetric, non-diagonal) 3x3 matrix, kept well conditioned."""
    m = rng.normal(size=(3, 3)) + 2.0 * np.eye(3)
    assert np.min(np.abs(m - m.T)[~np.eye(3, dtype=bool)]) > 0  # genuinely non-symmetric
    return m


def random_symmetric(rng):
    m = rng.normal(size=(3, 3))
    m = (m + m.T) / 2 + 2.0 * np.eye(3)
    assert np.min(np.abs(m[~np.eye(3, dtype=bool)])) > 0  # genuinely non-diagonal
    return m


def components(m):
    return np.array([m[i, j] for i, j in t.SYM_INDEX])


@lru_cache(maxsize=None)
def lam(name):
    """Lambdified sympy results, built once per helper."""
    table = {
        "trace": ((A_SYMS,), t.trace(A)),
        "sym": ((A_SYMS,), t.sym(A)),
        "skew": ((A_SYMS,), t.skew(A)),
        "dev": ((A_SYMS,), t.dev(A)),
        "dot": ((A_SYMS, B_SYMS), t.dot(A, B)),
        "matmul": ((A_SYMS, B_SYMS), t.matmul(A, B)),
        "inverse": ((A_SYMS,), t.inverse_via_adjugate(A)),
        "velocity_gradient": ((A_SYMS,), t.velocity_gradient(A_SYMS)),
        "symmetric_from_components": ((S_SYMS,), S),
    }
    args, expr = table[name]
    f = sp.lambdify(args, expr, modules="numpy")
    return lambda *xs: np.asarray(f(*[np.ravel(x) for x in xs]), dtype=float)


# -- storage ------------------------------------------------------------------------------


def test_sym_index_order():
    assert t.SYM_INDEX == ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def test_identity():
    assert t.identity() == sp.eye(3)


@pytest.mark.parametrize("seed", SEEDS)
def test_symmetric_from_components_matches_numpy(seed):
    m = random_symmetric(np.random.default_rng(seed))
    got = lam("symmetric_from_components")(components(m))
    np.testing.assert_allclose(got, m, rtol=0, atol=0)


def test_symmetric_round_trip_symbolic():
    m = t.symmetric_from_components(S_SYMS)
    assert m == m.T
    assert t.symmetric_components(m) == list(S_SYMS)
    # and the other way: matrix -> components -> matrix
    sym_m = sp.Matrix(3, 3, lambda i, j: sp.Symbol(f"m{min(i, j)}{max(i, j)}"))
    assert t.symmetric_from_components(t.symmetric_components(sym_m)) == sym_m


@pytest.mark.parametrize("seed", SEEDS)
def test_symmetric_round_trip_numeric(seed):
    m = random_symmetric(np.random.default_rng(seed))
    c = components(m)
    back = t.symmetric_components(t.symmetric_from_components([sp.Float(v, 17) for v in c]))
    np.testing.assert_array_equal(np.array(back, dtype=float), c)


@pytest.mark.parametrize("bad", [5, 7, 9])
def test_symmetric_from_components_rejects_wrong_length(bad):
    with pytest.raises(ValueError, match="6 components"):
        t.symmetric_from_components(list(range(bad)))


# -- velocity gradient ------------------------------------------------------------------


def test_velocity_gradient_is_row_major_symbolic():
    names = [f"L{i}{j}" for i in range(1, 4) for j in range(1, 4)]
    syms = sp.symbols(names)
    L = t.velocity_gradient(syms)
    for i in range(3):
        for j in range(3):
            assert L[i, j] == sp.Symbol(f"L{i + 1}{j + 1}")


@pytest.mark.parametrize("seed", SEEDS)
def test_velocity_gradient_matches_numpy_reshape(seed):
    m = random_general(np.random.default_rng(seed))
    flat = m.reshape(9)  # numpy's default, C order, is row-major
    np.testing.assert_array_equal(lam("velocity_gradient")(flat), m)


@pytest.mark.parametrize("bad", [6, 8, 10])
def test_velocity_gradient_rejects_wrong_length(bad):
    with pytest.raises(ValueError, match="9 components"):
        t.velocity_gradient(list(range(bad)))


# -- algebra ----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_trace(seed):
    a = random_general(np.random.default_rng(seed))
    assert lam("trace")(a) == pytest.approx(np.trace(a), rel=1e-15)


@pytest.mark.parametrize("seed", SEEDS)
def test_sym_and_skew(seed):
    a = random_general(np.random.default_rng(seed))
    s, w = lam("sym")(a), lam("skew")(a)
    np.testing.assert_allclose(s, (a + a.T) / 2, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(w, (a - a.T) / 2, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(s, s.T, atol=0)
    np.testing.assert_allclose(w, -w.T, atol=0)
    np.testing.assert_allclose(s + w, a, rtol=1e-15, atol=1e-15)
    assert np.abs(w).max() > 0.1  # a is genuinely non-symmetric


@pytest.mark.parametrize("seed", SEEDS)
def test_dev(seed):
    a = random_general(np.random.default_rng(seed))
    d = lam("dev")(a)
    np.testing.assert_allclose(d, a - np.trace(a) / 3 * np.eye(3), rtol=1e-14, atol=1e-14)
    assert np.trace(d) == pytest.approx(0.0, abs=1e-14)
    # off-diagonal entries are untouched
    off = ~np.eye(3, dtype=bool)
    np.testing.assert_array_equal(d[off], a[off])


@pytest.mark.parametrize("seed", SEEDS)
def test_dot_is_trace_of_a_times_b_transpose(seed):
    rng = np.random.default_rng(seed)
    a, b = random_general(rng), random_general(rng)
    got = float(lam("dot")(a, b))
    assert got == pytest.approx(np.trace(a @ b.T), rel=1e-13)
    assert got == pytest.approx(np.sum(a * b), rel=1e-13)
    # it is not tr(A B) for non-symmetric arguments: the transpose matters
    assert abs(got - np.trace(a @ b)) > 1e-3


@pytest.mark.parametrize("seed", SEEDS)
def test_matmul(seed):
    rng = np.random.default_rng(seed)
    a, b = random_general(rng), random_general(rng)
    np.testing.assert_allclose(lam("matmul")(a, b), a @ b, rtol=1e-13, atol=1e-13)
    # a matrix product, not the element-wise one, and not B A
    assert np.abs(a @ b - a * b).max() > 1e-3
    assert np.abs(lam("matmul")(a, b) - b @ a).max() > 1e-3


@pytest.mark.parametrize("seed", SEEDS)
def test_inverse_via_adjugate(seed):
    a = random_general(np.random.default_rng(seed))
    inv = lam("inverse")(a)
    np.testing.assert_allclose(inv, np.linalg.inv(a), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(inv @ a, np.eye(3), atol=1e-12)


def test_inverse_via_adjugate_for_non_unimodular_symbolic():
    m = sp.Matrix([[2, 1, 0], [0, 3, 1], [1, 0, 4]])
    assert m.det() != 1
    assert sp.simplify(t.inverse_via_adjugate(m) - m.inv()) == sp.zeros(3, 3)


# -- tensor derivative of a scalar of a symmetric tensor --------------------------------

# F(A) = tr(A A) + det(A), written in the six components of a symmetric A.
F = t.trace(t.matmul(S, S)) + S.det(method="berkowitz")


def _unhalved_gradient(f, comps):
    """The wrong rule: every off-diagonal entry gets the full partial derivative."""
    out = sp.zeros(3, 3)
    for c, (i, j) in zip(comps, t.SYM_INDEX):
        g = sp.diff(f, c)
        out[i, j] = g
        out[j, i] = g
    return out


@lru_cache(maxsize=None)
def _F_and_gradients():
    f = sp.lambdify([S_SYMS], F, modules="numpy")
    g = sp.lambdify([S_SYMS], t.d_scalar_d_symmetric(F, S_SYMS), modules="numpy")
    g_wrong = sp.lambdify([S_SYMS], _unhalved_gradient(F, S_SYMS), modules="numpy")
    return f, g, g_wrong


def _directional_fd(f, a, da, h=1e-5):
    return (f(components(a + h * da)) - f(components(a - h * da))) / (2 * h)


def test_d_scalar_d_symmetric_halves_off_diagonals_symbolically():
    x = sp.symbols("x0:6")
    f = sum((k + 1) * xi for k, xi in enumerate(x))  # linear: partials 1..6
    g = t.d_scalar_d_symmetric(f, x)
    assert g == g.T
    assert [g[i, i] for i in range(3)] == [1, 2, 3]
    assert (g[0, 1], g[0, 2], g[1, 2]) == (sp.Rational(4, 2), sp.Rational(5, 2), sp.Rational(6, 2))


@pytest.mark.parametrize("seed", SEEDS)
def test_d_scalar_d_symmetric_contracts_to_directional_derivative(seed):
    rng = np.random.default_rng(seed)
    a, da = random_symmetric(rng), random_symmetric(rng) - 2.0 * np.eye(3)
    f, g, _ = _F_and_gradients()
    grad = np.asarray(g(components(a)), dtype=float)
    np.testing.assert_allclose(grad, grad.T, atol=0)
    fd = _directional_fd(f, a, da)
    assert np.sum(grad * da) == pytest.approx(fd, rel=1e-8, abs=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_d_scalar_d_symmetric_matches_closed_form(seed):
    # d tr(A A)/dA = 2 A and d det(A)/dA = det(A) A^-T for symmetric A.
    a = random_symmetric(np.random.default_rng(seed))
    _, g, _ = _F_and_gradients()
    expected = 2 * a + np.linalg.det(a) * np.linalg.inv(a).T
    np.testing.assert_allclose(np.asarray(g(components(a)), dtype=float), expected, rtol=1e-12, atol=1e-12)


def test_d_scalar_d_symmetric_exact_directional_derivative():
    # exact (not finite-difference) version: d/dt F(A + t dA) at t = 0
    tt = sp.Symbol("t")
    dA = sp.symbols("e0:6")
    shifted = {c: c + tt * e for c, e in zip(S_SYMS, dA)}
    exact = sp.diff(F.subs(shifted, simultaneous=True), tt).subs(tt, 0)
    contracted = t.dot(t.d_scalar_d_symmetric(F, S_SYMS), t.symmetric_from_components(dA))
    assert sp.expand(exact - contracted) == 0


@pytest.mark.parametrize("seed", SEEDS)
def test_unhalved_gradient_gives_wrong_directional_derivative(seed):
    """Control: without the factor 1/2 on off-diagonals the check above fails."""
    rng = np.random.default_rng(seed)
    a, da = random_symmetric(rng), random_symmetric(rng) - 2.0 * np.eye(3)
    f, _, g_wrong = _F_and_gradients()
    wrong = np.sum(np.asarray(g_wrong(components(a)), dtype=float) * da)
    fd = _directional_fd(f, a, da)
    assert wrong != pytest.approx(fd, rel=1e-3, abs=1e-3)
    # and it is wrong by exactly the doubled off-diagonal contribution
    _, g, _ = _F_and_gradients()
    grad = np.asarray(g(components(a)), dtype=float)
    off = ~np.eye(3, dtype=bool)
    assert wrong - fd == pytest.approx(np.sum((grad * da)[off]), rel=1e-6, abs=1e-8)
