"""The material-point update reads the state's layout from the model's metadata, not the granular model's.

Two small models, generated in a temporary folder as a user would:

* ``shuffled``: nine states, an internal scalar first, then a volumetric scalar, the unimodular
  tensor at indices 2..7 and a second volumetric scalar last;
* ``seven``: seven states, the tensor first (indices 0..5) and one volumetric scalar after it,
  no internal scalar.

On both, the numpy update keeps det B = 1, applies a rigid rotation exactly (R B Rᵀ, the
volumetric scalars and the internal one unchanged, as tr W = 0), its tangent is the finite
difference of the whole step, and the fused C step (native/material_point.c, shaped by the
library's defines) is the numpy step to rounding.
"""
import textwrap

import numpy as np
import pytest

from symgran.codegen.generate import write_models
from symgran.integrate import material_point_update
from symgran.runtime import Model

COMPONENTS = '("b11", "b22", "b33", "b12", "b13", "b23")'

# Neo-Hookean distortion with Maxwell relaxation of B (the rate (9) with Gamma = q/tau, tangent to
# det B = 1), a bulk energy in J, and an internal scalar q relaxing towards q_inf, which also
# relaxes J towards 1; the second volumetric scalar V (a total volume ratio) has no inelastic rate.
SHUFFLED = textwrap.dedent(f'''
    import sympy as sp
    from symgran.symbolic import ModelBuilder, tensors as t
    from symgran.symbolic.states import uniform

    def model():
        m = ModelBuilder("shuffled", "internal scalar first, tensor in the middle, two volumetric scalars")
        G = m.parameter("G", 1e4, "Pa", lower=0.0, positive=True)
        K = m.parameter("K", 3e4, "Pa", lower=0.0, positive=True)
        rho0 = m.parameter("rho0", 1000.0, "kg/m^3", lower=0.0, positive=True)
        tau = m.parameter("tau", 0.5, "s", lower=0.0, positive=True)
        q_inf = m.parameter("q_inf", 0.5, "1", lower=0.0, positive=True)
        q = m.scalar_state("q", kinematics="internal", lower=0.0, initial=1.0, sample=[uniform(0.2, 2.0)])
        J = m.scalar_state("J_e", kinematics="volumetric", lower=0.0, reference=1.0, initial=1.0,
                           sample=[uniform(0.95, 1.05)])
        B = m.tensor_state("Be", {COMPONENTS})
        V = m.scalar_state("V", kinematics="volumetric", lower=0.0, reference=1.0, initial=1.0,
                           sample=[uniform(0.9, 1.1)])
        L = m.L
        Lp, trD = t.dev(L), t.trace(t.sym(L))
        m.set_energy((G * (t.trace(B) - 3) / 2 + K * (J - 1) ** 2 / 2) / rho0)
        m.set_density(rho0 / V)
        rate = t.matmul(Lp, B) + t.matmul(B, Lp.T)
        m.set_elastic_rates(J_e=J * trD, V=V * trD, **dict(zip({COMPONENTS}, t.symmetric_components(rate))))
        A_p = B - 3 / t.trace(t.inverse_via_adjugate(B)) * t.identity()
        inel_B = dict(zip({COMPONENTS}, t.symmetric_components(-q / tau * A_p)))
        m.set_inelastic_rates(q=-(q - q_inf) / tau, J_e=-q * (J - 1) / tau, **inel_B)
        m.output("p", -t.trace(m.stress()) / 3, "Pa", "pressure")
        return m.build()
''')

SEVEN = textwrap.dedent(f'''
    import sympy as sp
    from symgran.symbolic import ModelBuilder, tensors as t
    from symgran.symbolic.states import uniform

    def model():
        m = ModelBuilder("seven", "the tensor first, one volumetric scalar, no internal scalar")
        G = m.parameter("G", 1e4, "Pa", lower=0.0, positive=True)
        K = m.parameter("K", 3e4, "Pa", lower=0.0, positive=True)
        rho0 = m.parameter("rho0", 1000.0, "kg/m^3", lower=0.0, positive=True)
        tau = m.parameter("tau", 0.5, "s", lower=0.0, positive=True)
        B = m.tensor_state("Be", {COMPONENTS})
        J = m.scalar_state("J_e", kinematics="volumetric", lower=0.0, reference=1.0, initial=1.0,
                           sample=[uniform(0.95, 1.05)])
        L = m.L
        Lp, trD = t.dev(L), t.trace(t.sym(L))
        m.set_energy((G * (t.trace(B) - 3) / 2 + K * (J - 1) ** 2 / 2) / rho0)
        m.set_density(rho0 / J)
        rate = t.matmul(Lp, B) + t.matmul(B, Lp.T)
        m.set_elastic_rates(J_e=J * trD, **dict(zip({COMPONENTS}, t.symmetric_components(rate))))
        A_p = B - 3 / t.trace(t.inverse_via_adjugate(B)) * t.identity()
        m.set_inelastic_rates(J_e=-(J - 1) * t.trace(B) / tau,
                              **dict(zip({COMPONENTS}, t.symmetric_components(-A_p / tau))))
        m.output("p", -t.trace(m.stress()) / 3, "Pa", "pressure")
        return m.build()
''')


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("layouts")
    src, out = root / "derivations", root / "generated"
    src.mkdir()
    (src / "shuffled.py").write_text(SHUFFLED)
    (src / "seven.py").write_text(SEVEN)
    write_models(src, out, ["shuffled", "seven"])
    return {name: Model(name, directory=out) for name in ("shuffled", "seven")}


def _states(m, rng, n):
    """Admissible states of m's declared domain with a strongly distorted tensor."""
    x = m.layout.sample(rng, n, m.parameters())
    A = np.eye(3) + 0.2 * rng.normal(size=(n, 3, 3))
    S = A @ np.transpose(A, (0, 2, 1))
    S /= np.cbrt(np.linalg.det(S))[:, None, None]
    x[:, m.layout.tensor_slice] = np.stack([S[:, 0, 0], S[:, 1, 1], S[:, 2, 2], S[:, 0, 1], S[:, 0, 2],
                                            S[:, 1, 2]], axis=1)
    assert np.all(m.layout.problems(x, m.parameters()) == "")
    return x


def _assert_unimodular(layout, x):
    """|det B - 1| within the rounding of det itself: a few ulps of its terms' size, lambda_max^3."""
    lam_max = np.linalg.eigvalsh(layout.tensor_matrices(x))[:, -1]
    assert np.all(np.abs(layout.det_defect(x)) <= 8 * np.finfo(float).eps * lam_max ** 3)


def _rotation_rate(rng):
    w = rng.normal(size=3)
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


NAMES = ("shuffled", "seven")


def test_the_layouts_are_the_declared_ones(models):
    s, v = models["shuffled"].layout, models["seven"].layout
    assert (s.n, s.tensor_slice, s.volumetric) == (9, slice(2, 8), (1, 8))
    assert (v.n, v.tensor_slice, v.volumetric) == (7, slice(0, 6), (6,))


@pytest.mark.parametrize("name", NAMES)
def test_the_predictor_is_the_flow_of_each_group_s_elastic_rate(models, name):
    """x exp(h tr L) for the volumetric scalars, the internal ones as they were, F̄ B F̄ᵀ (det 1) for the
    tensor; and (x_pred - x_n)/h -> the generated elastic rate at first order."""
    from symgran.integrate.material_point import _predictor, expm_batched
    m = models[name]
    rng = np.random.default_rng(6)
    x, L, p = _states(m, rng, 5), rng.normal(size=(5, 9)), m.parameters()
    h = 0.1
    xp, _ = _predictor(m.layout, x, L, h)
    trL = L[:, 0] + L[:, 4] + L[:, 8]
    vol = list(m.layout.volumetric)
    internal = [g["index"] for g in m.layout.scalars if g["kinematics"] == "internal"]
    np.testing.assert_array_equal(xp[:, internal], x[:, internal])
    np.testing.assert_allclose(xp[:, vol], x[:, vol] * np.exp(h * trL)[:, None], rtol=1e-15)
    Lm = L.reshape(5, 3, 3)
    F = expm_batched(h * (Lm - np.trace(Lm, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)))
    FBFt = F @ m.layout.tensor_matrices(x) @ np.transpose(F, (0, 2, 1))
    np.testing.assert_allclose(m.layout.tensor_matrices(xp), FBFt, rtol=1e-13, atol=1e-13)
    elastic = m.numpy.rate_parts(x, L, p)[0]
    errors = [np.max(np.abs((_predictor(m.layout, x, L, k)[0] - x) / k - elastic)) for k in (1e-4, 5e-5)]
    assert errors[0] < 1e-3 * np.max(np.abs(elastic)) and 1.8 < errors[0] / errors[1] < 2.2


@pytest.mark.parametrize("name", NAMES)
def test_det_B_stays_one(models, name):
    m = models[name]
    rng = np.random.default_rng(1)
    x = _states(m, rng, 40)
    L = 0.5 * rng.normal(size=(40, 9))
    r = material_point_update(m.numpy, x, L, 0.05, m.parameters())
    assert r.success and r.x.shape == x.shape and r.dx_dL.shape == (40, m.n_x, 9)
    _assert_unimodular(m.layout, r.x)
    assert np.all(m.layout.problems(r.x, m.parameters()) == "")
    # the step did something to every group: the inelastic corrector moved the tensor off F B F^T
    assert np.min(np.max(np.abs(r.x - x), axis=0)) > 1e-4


@pytest.mark.parametrize("name", NAMES)
def test_a_rigid_rotation_is_applied_exactly(models, name):
    """With the inelastic rates off (tau huge), L = W gives B R B Rᵀ and leaves every scalar as it was
    (tr W = 0: x exp(h tr W) = x for the volumetric ones, the internal one unchanged by the predictor)."""
    from symgran.integrate.material_point import expm_batched
    m = models[name]
    rng = np.random.default_rng(2)
    p = m.parameters(tau=1e300)
    x = _states(m, rng, 10)
    t = m.layout.tensor_slice
    for k in range(10):
        W, h = _rotation_rate(rng), 0.3
        r = material_point_update(m.numpy, x[k], W.reshape(9), h, p)
        R = expm_batched(h * W[None])[0]
        expected = R @ m.layout.tensor_matrices(x[k]) @ R.T
        assert r.success
        np.testing.assert_allclose(m.layout.tensor_matrices(r.x[0]), expected, rtol=0, atol=1e-14)
        scalars = [i for i in range(m.n_x) if not t.start <= i < t.stop]
        np.testing.assert_allclose(r.x[0, scalars], x[k, scalars], rtol=1e-15, atol=0)


@pytest.mark.parametrize("name", NAMES)
def test_the_tangent_is_the_derivative_of_the_step(models, name):
    m = models[name]
    rng = np.random.default_rng(3)
    x, L, h, p = _states(m, rng, 1)[0], 0.5 * rng.normal(size=9), 0.05, m.parameters()
    r = material_point_update(m.numpy, x, L, h, p, tol=1e-14)
    fd = np.zeros((m.n_x, 9))
    for j in range(9):
        e = np.zeros(9)
        e[j] = 1e-6
        plus = material_point_update(m.numpy, x, L + e, h, p, tol=1e-14).x[0]
        minus = material_point_update(m.numpy, x, L - e, h, p, tol=1e-14).x[0]
        fd[:, j] = (plus - minus) / 2e-6
    np.testing.assert_allclose(r.dx_dL[0], fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd)))


@pytest.mark.parametrize("name", NAMES)
def test_the_fused_c_step_is_the_numpy_step(models, name):
    m = models[name]
    rng = np.random.default_rng(4)
    x = _states(m, rng, 200)
    L = 0.5 * rng.normal(size=(200, 9))
    p = m.parameters()
    a = material_point_update(m.numpy, x, L, 0.05, p)
    b = material_point_update(m.c_library(), x, L, 0.05, p)
    assert a.success and b.success
    np.testing.assert_allclose(b.x, a.x, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b.stress, a.stress, rtol=1e-10, atol=1e-9)
    scale = np.max(np.abs(a.dx_dL))
    np.testing.assert_allclose(b.dx_dL, a.dx_dL, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(b.dT_dL, a.dT_dL, rtol=0, atol=1e-10 * np.max(np.abs(a.dT_dL)))
    _assert_unimodular(m.layout, b.x)
    # and a wrongly shaped state is refused by the library, naming the width it expects
    with pytest.raises(ValueError, match=rf"expected \(n, {m.n_x}\)"):
        m.c_library().material_point_step(np.ones((2, 8 if m.n_x != 8 else 7)), L[:2], 0.05, p, 1e-10, 50, True)


@pytest.mark.parametrize("name", NAMES)
def test_the_casadi_externals_have_the_model_s_widths(models, name):
    import casadi as ca
    m = models[name]
    ext = m.casadi_externals()
    assert ext.sizes["rhs"] == m.n_x
    rng = np.random.default_rng(5)
    x, L, p = _states(m, rng, 1)[0], rng.normal(size=9), m.parameters()
    f = np.array(ext.functions["ext_rhs"](x, L, p)).ravel()
    np.testing.assert_allclose(f, m.numpy.rhs(x, L, p), rtol=1e-12, atol=1e-12)
    fx, fL = (np.array(a) for a in ext.functions["ext_rhs_jac"](x, L, p))
    _, Jx, JL = m.numpy.rhs_jac(x, L, p)
    assert fx.shape == (m.n_x, m.n_x) and fL.shape == (m.n_x, 9)
    np.testing.assert_allclose(fx, Jx, rtol=1e-12, atol=1e-12 * np.max(np.abs(Jx)))
    np.testing.assert_allclose(fL, JL, rtol=1e-12, atol=1e-12 * np.max(np.abs(JL)))
    Tx = np.array(ext.functions["ext_stress_jac"](x, p))
    assert Tx.shape == (6, m.n_x)
    assert isinstance(ext.functions["ext_parts_jac"], ca.Function)
