"""df/dp, the parameter sensitivities (calibration): against CasADi AD and finite differences."""
import casadi as ca
import numpy as np
import pytest

from tests.conftest import table5_state, unimodular


def _states(n=12, seed=8):
    rng = np.random.default_rng(seed)
    X = np.tile(table5_state(), (n, 1))
    X[:, 1:7] += 1e-3 * rng.normal(size=(n, 6))
    X[:, 3] = unimodular(X[:, 1], X[:, 2], X[:, 4], X[:, 5], X[:, 6])     # det Be_bar = 1
    X[:, 0] = 1 - rng.uniform(1e-3, 2e-2, n)
    X[:, 7] = rng.uniform(0.56, 0.63, n)
    return X, rng.uniform(-1, 1, size=(n, 9))


def _ad_jacobian_p(model):
    g = model.casadi_graphs()
    x, L, p = ca.SX.sym("x", 8), ca.SX.sym("L", 9), ca.SX.sym("p", len(model.parameter_names))
    return ca.Function("jp", [x, L, p], [ca.jacobian(g.rhs_expr(x, L, p), p)])


def _columnwise(a, b):
    """max over parameters j of |a - b| in column j over the largest |b| in that column (all points):
    the parameters have different units, so each column has its own scale."""
    scale = np.max(np.abs(b), axis=(0, 1)) + 1e-300
    return float(np.max(np.max(np.abs(a - b), axis=(0, 1)) / scale))


def test_df_dp_is_casadi_ad_and_a_wrong_column_is_not(model, P):
    jp = _ad_jacobian_p(model)
    X, L = _states()
    f, J = model.rhs_jac_p(X, L, P)
    assert J.shape == (len(X), 8, len(P))
    np.testing.assert_allclose(f, model.rhs(X, L, P), rtol=1e-13)
    ad = np.stack([np.array(jp(x, l, P)) for x, l in zip(X, L)])
    bad = J.copy()
    bad[:, :, model.parameter_names.index("a2")] *= 1.01
    assert _columnwise(J, ad) < 1e-8
    assert _columnwise(bad, ad) > 1e-3


def test_df_dp_matches_central_differences(model, P):
    X, L = _states(n=4, seed=9)
    f, J = model.numpy.rhs_jac_p(X, L, P)
    for j, name in enumerate(model.parameter_names):
        h = 1e-6 * max(abs(P[j]), 1e-8)
        up, dn = P.copy(), P.copy()
        up[j] += h
        dn[j] -= h
        fd = (model.numpy.rhs(X, L, up) - model.numpy.rhs(X, L, dn)) / (2 * h)
        # each column on its own scale, floored at the difference quotient's round-off (eps |f| / h)
        scale = max(np.max(np.abs(fd)), 1e-9 * np.max(np.abs(f)) / h * 1e-6)
        assert np.max(np.abs(J[:, :, j] - fd)) <= 1e-5 * scale, name


@pytest.mark.slow
def test_c_df_dp_is_numpy(model, P):
    X, L = _states()
    a = model.numpy.rhs_jac_p(X, L, P)
    b = model.c_library().rhs_jac_p(X, L, P)
    for u, v in zip(a, b):
        np.testing.assert_allclose(v, u, rtol=1e-11, atol=1e-11 * np.max(np.abs(u)))


def _ad(model, kind, wrt):
    """d g / d (x, L or p) of the model's CasADi SX graph: CasADi AD, an independent route."""
    g = model.casadi_graphs()
    x, L, p = ca.SX.sym("x", 8), ca.SX.sym("L", 9), ca.SX.sym("p", len(model.parameter_names))
    args = (x, p) if kind == "stress" else (x, L, p)
    expr = getattr(g, f"{kind}_expr")(*args)
    return ca.Function("d", [x, L, p], [ca.jacobian(expr, {"x": x, "L": L, "p": p}[wrt])])


def _columnwise_floored(a, b, g, P):
    """_columnwise, with each column's scale floored at max|g| / |p_j|, the natural size of dg/dp_j
    (the change of g for a relative change of p_j), so that a derivative that is zero but for AD
    round-off (T does not depend on rho_sz) is measured on that size, not on the round-off."""
    floor = np.max(np.abs(g)) / np.where(P != 0, np.abs(P), 1.0)
    scale = np.maximum(np.max(np.abs(b), axis=(0, 1)), floor)
    return float(np.max(np.max(np.abs(a - b), axis=(0, 1)) / scale))


def _rowwise(a, b):
    """max over rows r of |a - b| in row r over the largest |b| in that row (all points, all columns)."""
    scale = np.max(np.abs(b), axis=(0, 2)) + 1e-300
    return float(np.max(np.max(np.abs(a - b), axis=(0, 2)) / scale))


def test_stress_and_energetics_jacobians_are_casadi_ad_and_a_wrong_block_is_not(model, P):
    """stress_jac_p and energetics_jac (the blocks the compiled CVODES graphs use) against CasADi AD."""
    X, L = _states()
    T, T_p = model.numpy.stress_jac_p(X, P)
    e, e_x, e_L, e_p = model.numpy.energetics_jac(X, L, P)
    np.testing.assert_allclose(T, model.numpy.stress(X, P), rtol=1e-13)
    np.testing.assert_allclose(e, model.numpy.energetics(X, L, P), rtol=1e-12, atol=1e-12)
    for kind, wrt, got in (("stress", "p", T_p), ("energetics", "x", e_x), ("energetics", "L", e_L),
                           ("energetics", "p", e_p)):
        d = _ad(model, kind, wrt)
        ad = np.stack([np.array(d(x, l, P)) for x, l in zip(X, L)])
        assert got.shape == ad.shape
        value = T if kind == "stress" else e

        def compare(a, b):
            return _columnwise_floored(a, b, value, P) if wrt == "p" else _rowwise(a, b)
        assert compare(got, ad) < 1e-8, (kind, wrt)
        bad = got.copy()
        bad[:, :, np.argmax(np.max(np.abs(ad), axis=(0, 1)))] *= 1.01      # the largest column off by 1 %
        assert compare(bad, ad) > 1e-3, (kind, wrt)


def test_c_stress_and_energetics_jacobians_are_numpy(model, P):
    X, L = _states()
    lib = model.c_library()
    for a, b in ((model.numpy.stress_jac_p(X, P), lib.stress_jac_p(X, P)),
                 (model.numpy.energetics_jac(X, L, P), lib.energetics_jac(X, L, P))):
        for u, v in zip(a, b):
            np.testing.assert_allclose(v, u, rtol=1e-11, atol=1e-11 * np.max(np.abs(u)))
