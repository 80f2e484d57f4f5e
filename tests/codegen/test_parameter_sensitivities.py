"""df/dp, the parameter sensitivities (calibration): against CasADi AD and finite differences."""
import casadi as ca
import numpy as np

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


def test_c_df_dp_is_numpy(model, P):
    X, L = _states()
    a = model.numpy.rhs_jac_p(X, L, P)
    b = model.c_library().rhs_jac_p(X, L, P)
    for u, v in zip(a, b):
        np.testing.assert_allclose(v, u, rtol=1e-11, atol=1e-11 * np.max(np.abs(u)))
