"""Generated code: backends agree, Jacobians match finite differences, edge states are finite."""
import numpy as np
import pytest

from tests.conftest import random_states, simple_shear_L, state, table5_state

# Mixed tolerance |a - b| <= ATOL_REL * max|b| + RTOL * |b|: the two backends
# evaluate the same formulas in a different operation order (CasADi AD vs the
# SymPy forward-mode program for Jacobians), so agreement is to a few hundred
# ulps of the block's largest entry, not of each entry (entries that cancel
# to ~0 carry the block's absolute round-off).
RTOL, ATOL_REL = 1e-10, 1e-11


def close(a, b):
    a, b = np.asarray(a), np.asarray(b)
    scale = max(np.max(np.abs(b)), 1e-300)
    return np.all(np.abs(a - b) <= ATOL_REL * scale + RTOL * np.abs(b))


def sample(n=40, seed=0):
    rng = np.random.default_rng(seed)
    X = random_states(rng, n)
    L = rng.normal(scale=0.8, size=(n, 9))
    return X, L


def test_batch_and_single_point_agree(model, P):
    X, L = sample(7)
    F = model.numpy.rhs(X, L, P)
    for k in range(7):
        np.testing.assert_array_equal(F[k], model.numpy.rhs(X[k], L[k], P))
    assert F.shape == (7, 8)
    f, jx, jl = model.numpy.rhs_jac(X, L, P)
    assert jx.shape == (7, 8, 8) and jl.shape == (7, 8, 9)
    # the same rhs from a different elimination: equal to round-off
    np.testing.assert_allclose(f, F, rtol=1e-13, atol=1e-13 * np.max(np.abs(F)))


@pytest.mark.parametrize("name", ["granular", "granular_as_printed"])
def test_numpy_and_casadi_agree(name, model, printed_model, P):
    m = model if name == "granular" else printed_model
    F = m.casadi_functions()
    X, L = sample(40, seed=1)
    for k in range(len(X)):
        x, l = X[k], L[k]
        f, jx, jl = m.numpy.rhs_jac(x, l, P)
        assert close(f, np.array(F["rhs"](x, l, P)).ravel())
        assert close(jx, np.array(F["jac_x"](x, l, P)))
        assert close(jl, np.array(F["jac_L"](x, l, P)))
        T, jT = m.numpy.stress_jac(x, P)
        assert close(T, np.array(F["stress"](x, P)).ravel())
        assert close(jT, np.array(F["jac_stress_x"](x, P)))
        e = m.numpy.energetics(x, l, P)
        assert close(e[2], float(F["dissipation"](x, l, P)))
        out = m.numpy.outputs(x, l, P)
        cout = np.array(F["outputs"](x, l, P)).ravel()
        fin = np.isfinite(out)
        assert np.array_equal(fin, np.isfinite(cout))
        assert close(out[fin], cout[fin])


def test_agreement_check_fails_on_a_perturbed_backend(model, P):
    X, L = sample(5, seed=2)
    F = model.casadi_functions()
    f = model.numpy.rhs(X[0], L[0], P)
    bad = f * (1 + 1e-8)
    assert not close(bad, np.array(F["rhs"](X[0], L[0], P)).ravel())


def central_fd(fun, z, h):
    cols = []
    for j in range(len(z)):
        e = np.zeros_like(z)
        e[j] = h[j]
        cols.append((fun(z + e) - fun(z - e)) / (2 * h[j]))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("seed", range(6))
def test_jacobians_match_finite_differences_at_smooth_points(model, P, seed):
    rng = np.random.default_rng(100 + seed)
    # compressed, sheared, away from phi_s = phi_c and from the yield kink
    x = state(J_se=1 - rng.uniform(2e-3, 2e-2), b=(1.01, 0.995, 0.02 * rng.uniform(0.5, 1), 0.003, -0.002),
              phi_s=rng.uniform(0.3, 0.62))
    L = rng.normal(scale=0.5, size=9)
    L[1] += 2.0
    f, jx, jl = model.numpy.rhs_jac(x, L, P)
    out = model.outputs(x, L, P)
    assert out["Gamma"] > 0 and abs(x[7] - out["phi_c"]) > 1e-3
    hx = 1e-7 * np.maximum(np.abs(x), 1e-2)
    fdx = central_fd(lambda z: model.numpy.rhs(z, L, P), x, hx)
    fdl = central_fd(lambda z: model.numpy.rhs(x, z, P), L, np.full(9, 1e-7))
    scale = np.max(np.abs(jx))
    np.testing.assert_allclose(jx, fdx, rtol=1e-5, atol=1e-6 * scale)
    np.testing.assert_allclose(jl, fdl, rtol=1e-5, atol=1e-6 * np.max(np.abs(jl)))
    T, jT = model.numpy.stress_jac(x, P)
    fdT = central_fd(lambda z: model.numpy.stress(z, P), x, hx)
    np.testing.assert_allclose(jT, fdT, rtol=1e-6, atol=1e-7 * np.max(np.abs(jT)))


def test_stress_is_20_in_compression_and_rho_form_in_expansion(model, P):
    idx = {n: i for i, n in enumerate(model.parameter_names)}
    G, nu = P[idx["G_s"]], P[idx["nu_s"]]
    k_s = 2 * (1 + nu) / (3 * (1 - 2 * nu))
    b = (1.02, 0.99, 0.015, -0.004, 0.006)
    for J in (0.99, 1.0, 1.03):
        x = state(J_se=J, b=b, phi_s=0.55)
        eps = max(1 - J, 0.0)
        T = model.stress(x, P)
        B = np.array([[x[1], x[4], x[5]], [x[4], x[2], x[6]], [x[5], x[6], x[3]]])
        Bp = B - np.trace(B) / 3 * np.eye(3)
        pressure = 0.55 * G * k_s * eps / (1 - eps)                    # (20)
        factor = 0.55 * G / J                                         # 2 rho dSigma/dalpha1 = rho/rho_sz G_s
        expected = factor * Bp - pressure * np.eye(3)
        got = np.array([[T[0], T[3], T[4]], [T[3], T[1], T[5]], [T[4], T[5], T[2]]])
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * G)
        if J >= 1:
            assert model.outputs(x, np.zeros(9), P)["p"] == 0.0


def test_rate_preserves_det_B(model, P):
    X, L = sample(50, seed=5)
    F = model.numpy.rhs(X, L, P)
    for x, f in zip(X, F):
        B = np.array([[x[1], x[4], x[5]], [x[4], x[2], x[6]], [x[5], x[6], x[3]]])
        Bd = np.array([[f[1], f[4], f[5]], [f[4], f[2], f[6]], [f[5], f[6], f[3]]])
        ddet = np.linalg.det(B) * np.trace(np.linalg.solve(B, Bd))
        assert abs(ddet) <= 1e-12 * max(1.0, np.max(np.abs(Bd)))


def test_dissipation_nonnegative_for_granular_and_negative_somewhere_as_printed(model, printed_model, P):
    rng = np.random.default_rng(11)
    X = random_states(rng, 20000, expanded_fraction=0.1)
    # rates log-uniform over 8 decades: I from ~0 to >> 1, so phi_c spans (0, phi_J)
    L = rng.normal(size=(20000, 9)) * 10 ** rng.uniform(-2, 6, size=(20000, 1))
    D = model.numpy.energetics(X, L, P)[:, 2]
    scale = np.abs(model.numpy.energetics(X, L, P)[:, 0]) + 1.0
    assert np.all(D >= -1e-9 * scale)
    Dp = printed_model.numpy.energetics(X, L, P)[:, 2]
    assert np.min(Dp / scale) < -1e-3
    assert np.sum(Dp < -1e-9 * scale) > 10


EDGE_STATES = {
    "B=I, L=0": (state(b=(1, 1, 0, 0, 0)), np.zeros(9)),
    "B=I, shear": (state(b=(1, 1, 0, 0, 0)), simple_shear_L(0.7)),
    "L=0, Table 5": (table5_state(), np.zeros(9)),
    "J_se=1": (state(J_se=1.0, b=(1.001, 0.9995, 0.004, 0, 0)), simple_shear_L(0.7)),
    "J_se>1": (state(J_se=1.02, b=(1.001, 0.9995, 0.004, 0, 0)), simple_shear_L(0.7)),
    "J_se>1, compaction": (state(J_se=1.02, b=(1.001, 0.9995, 0.004, 0, 0)), -0.1 * np.eye(3).ravel()),
    "phi_s->phi_J": (state(b=(1.001, 0.9995, 0.004, 0, 0), phi_s=0.64 * (1 - 1e-12)), simple_shear_L(0.7)),
    "I->0": (table5_state(), simple_shear_L(1e-14)),
    "I->inf": (state(J_se=1 - 1e-15, b=(1.001, 0.9995, 0.004, 0, 0)), simple_shear_L(1e6)),
}


@pytest.mark.parametrize("case", list(EDGE_STATES))
def test_edge_states_finite_and_continuous(model, P, case):
    x, L = EDGE_STATES[case]
    f, jx, jl = model.numpy.rhs_jac(x, L, P)
    for a in (f, jx, jl, model.numpy.stress_jac(x, P)[1], model.numpy.energetics(x, L, P)):
        assert np.all(np.isfinite(a)), case
    out = model.outputs(x, L, P)
    assert not any(np.isnan(v) for v in out.values())
    # continuity: approach the edge from inside the admissible region
    for t in (1e-6, 1e-8):
        xn = x + t * np.array([0, 1e-3, -1e-3, 0, 1e-3, 0, 0, 0])
        xn[3] = 1 / (xn[1] * xn[2] - xn[4] ** 2)
        fn = model.numpy.rhs(xn, L * (1 + t), P)
        assert np.all(np.abs(fn - f) <= 1e-3 * np.max(np.abs(f)) + 1e-9)


def test_limits_of_I(model, P):
    out0 = model.outputs(*EDGE_STATES["L=0, Table 5"], P)
    assert out0["I"] == 0 and out0["phi_c"] == pytest.approx(0.64, rel=1e-15)
    assert out0["mu"] == pytest.approx(np.tan(np.radians(18.9)), rel=1e-14)
    expanded = model.outputs(*EDGE_STATES["J_se>1"], P)
    assert expanded["I"] == np.inf and expanded["phi_c"] == 0.0
    assert expanded["mu"] == pytest.approx(np.tan(np.radians(29.0)), rel=1e-14)
    big = model.outputs(*EDGE_STATES["I->inf"], P)
    assert big["I"] > 1e6 and big["phi_c"] < 0.1


def test_gamma_vanishes_in_the_elastic_range_and_at_B_identity(model, P):
    out = model.outputs(*EDGE_STATES["B=I, shear"], P)
    assert out["Gamma"] == 0.0 and out["g"] == -np.inf and out["gamma_e"] == 0.0


def test_gamma_m_solves_48(model, P):
    mu = np.linspace(0.3, 0.6, 7)[:, None]
    eps = np.logspace(-10, -1, 10)[None, :]
    g = model.law("gamma_m_of", mu, eps, p=P)
    k_s = float(model.law("k_s", p=P))
    m = (mu * k_s * eps) ** 3
    residual = g ** 3 - m * g ** 2 - m
    assert np.all(np.abs(residual) <= 1e-13 * m)
    assert np.all(g > 0)
