"""Implicit material-point update: objectivity, unimodularity, tangents, convergence order, status."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from symgran.integrate import material_point_update, newton
from symgran.runtime.tensors import sym_matrix
from tests.conftest import random_states, simple_shear_L, table5_state


@pytest.fixture(params=["numpy", "fused C"])
def kernels(request, model):
    """The numpy algorithm on the generated numpy module, or the fused C step on the generated C."""
    return model.numpy if request.param == "numpy" else model.c_library()


def B_of(x):
    return sym_matrix(np.asarray(x)[..., 1:7])


@pytest.mark.parametrize("seed", range(3))
def test_pure_rotation_gives_R_B_RT_exactly(kernels, model, P, seed):
    rng = np.random.default_rng(seed)
    x = random_states(rng, 1, expanded_fraction=0.0)[0]
    w = rng.normal(size=3)
    W = np.array([[0, w[0], w[1]], [-w[0], 0, w[2]], [-w[1], -w[2], 0]])
    h = 0.7
    r = material_point_update(kernels, x, W.ravel(), h, P)
    R = expm(h * W)
    expected = R @ B_of(x) @ R.T
    assert r.success and r.iterations[0] == 0
    np.testing.assert_allclose(B_of(r.x[0]), expected, rtol=0, atol=1e-14)
    assert r.x[0, 0] == x[0] and r.x[0, 7] == x[7]


def test_det_B_is_exactly_one_after_a_step(kernels, model, P):
    rng = np.random.default_rng(5)
    # steady-shear-like states, distorted, and general velocity gradients
    X = np.tile(table5_state(mirror=True), (50, 1))
    A = np.eye(3) + 0.01 * rng.normal(size=(50, 3, 3))
    S = A @ np.transpose(A, (0, 2, 1))
    S /= np.cbrt(np.linalg.det(S))[:, None, None]
    X[:, 1:7] = np.column_stack([S[:, 0, 0], S[:, 1, 1], S[:, 2, 2], S[:, 0, 1], S[:, 0, 2], S[:, 1, 2]])
    L = rng.normal(scale=0.5, size=(50, 9))
    L[:, [0, 4, 8]] -= np.sum(L[:, [0, 4, 8]], axis=1, keepdims=True) / 3 + 0.05   # compressive: stays in contact
    r = material_point_update(kernels, X, L, 1e-2, P)
    assert r.success
    dets = np.linalg.det(np.array([B_of(x) for x in r.x]))
    # exact to round-off: the projection's det and cbrt, six divisions, and this det itself (numpy's LU
    # det gives <= 4 eps here, the fused C step's cofactor det <= 6 eps)
    assert np.max(np.abs(dets - 1)) <= 8 * np.finfo(float).eps


def test_batch_equals_single_points(kernels, model, P):
    rng = np.random.default_rng(6)
    X = random_states(rng, 5, expanded_fraction=0.0)
    L = rng.normal(scale=0.5, size=(5, 9))
    r = material_point_update(kernels, X, L, 1e-2, P)
    for k in range(5):
        s = material_point_update(kernels, X[k], L[k], 1e-2, P)
        np.testing.assert_allclose(s.x[0], r.x[k], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(s.dx_dL[0], r.dx_dL[k], rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("h", [1e-3, 1e-2, 0.1])
def test_tangent_matches_finite_differences_of_the_whole_step(kernels, model, P, h):
    rng = np.random.default_rng(7)
    x = table5_state(mirror=True)
    L = simple_shear_L(0.758618) + 0.05 * rng.normal(size=9)
    r = material_point_update(kernels, x, L, h, P)
    fd = np.zeros((8, 9))
    fdT = np.zeros((6, 9))
    for j in range(9):
        e = np.zeros(9)
        e[j] = 1e-6
        up = material_point_update(kernels, x, L + e, h, P, tangent=False)
        dn = material_point_update(kernels, x, L - e, h, P, tangent=False)
        fd[:, j] = (up.x[0] - dn.x[0]) / 2e-6
        fdT[:, j] = (up.stress[0] - dn.stress[0]) / 2e-6
    np.testing.assert_allclose(r.dx_dL[0], fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))
    np.testing.assert_allclose(r.dT_dL[0], fdT, rtol=1e-5, atol=1e-6 * np.max(np.abs(fdT)))


@pytest.mark.slow
def test_first_order_convergence_under_step_refinement(kernels, model, P):
    """Shear reversal from the mirrored steady state (the Fig. 3 start): error ~ h."""
    x0 = table5_state(mirror=True)
    L = simple_shear_L(0.758618)
    t_end = 0.5
    ref = solve_ivp(lambda t, y: model.numpy.rhs(y, L, P), (0, t_end), x0, method="Radau", rtol=1e-12,
                    atol=1e-14, jac=lambda t, y: model.numpy.rhs_jac(y, L, P)[1]).y[:, -1]
    errors = []
    for n in (50, 100, 200, 400, 800):
        x = x0.copy()
        for _ in range(n):
            r = material_point_update(kernels, x, L, t_end / n, P, tangent=False)
            assert r.success
            x = r.x[0]
        errors.append(np.max(np.abs(x - ref) / (np.abs(ref) + 1e-6)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # pre-asymptotic orders approach 1 from above; the finest pair is first order
    assert np.all(np.diff(errors) < 0) and np.all(orders > 0.9), (errors, orders)
    assert 0.9 < orders[-1] < 1.15, (errors, orders)


def test_failed_points_are_reported_not_raised(kernels, model, P):
    x = np.tile(table5_state(mirror=True), (3, 1))
    L = np.tile(simple_shear_L(0.758618), (3, 1))
    L[1] *= 1e7   # an absurd rate in one point
    r = material_point_update(kernels, x, L, 1.0, P, max_iterations=30)
    assert r.converged[0] and r.converged[2] and not r.converged[1]
    assert "1 of 3 points did not converge" in r.message and "index 1" in r.message
    assert not r.success


def test_a_diverging_point_does_not_raise(kernels, model, P):
    x = np.tile(table5_state(mirror=True), (2, 1))
    L = np.tile(simple_shear_L(0.758618), (2, 1))
    L[1] *= 1e9
    r = material_point_update(kernels, x, L, 1.0, P)
    assert r.converged[0] and not r.converged[1]


def test_bad_step_size_is_rejected(kernels, model, P):
    with pytest.raises(ValueError, match="step size h = 0.0 must be finite and > 0"):
        material_point_update(kernels, table5_state(), simple_shear_L(1.0), 0.0, P)


def test_newton_solves_a_closed_form_problem_and_counts_work():
    # R(y) = y^2 - a, root sqrt(a), quadratic convergence from y0 = a
    a = np.array([[2.0], [9.0], [0.25]])

    def rj(y, rows):
        return y ** 2 - a[rows], (2 * y)[..., None]

    conv, its, y, res, calls = newton(rj, a.copy(), np.ones((3, 1)), tol=1e-14)
    assert np.all(conv)
    np.testing.assert_allclose(y[:, 0], np.sqrt(a[:, 0]), rtol=4e-15)
    assert np.all(its <= 7) and calls == its.max() + 1


def test_line_search_converges_where_plain_newton_diverges():
    # R(y) = arctan(y): plain Newton diverges from |y0| > 1.3917, the damped one converges to 0
    def rj(y, rows):
        return np.arctan(y), (1 / (1 + y ** 2))[..., None]

    def r(y, rows):
        return np.arctan(y)

    y0 = np.array([[2.0], [-5.0], [0.5]])
    with np.errstate(over="ignore"):   # the plain iteration is meant to blow up
        plain, _, _, _, _ = newton(rj, y0.copy(), np.ones((3, 1)), tol=1e-12, max_iterations=40)
    damped, its, y, _, _ = newton(rj, y0.copy(), np.ones((3, 1)), tol=1e-12, max_iterations=40, residual=r)
    assert list(plain) == [False, False, True]
    assert np.all(damped) and np.max(np.abs(y)) < 1e-12


@pytest.mark.parametrize("seed", range(3))
def test_exact_predictor_is_the_flow_of_the_generated_elastic_rates(model, P, seed):
    """The predictor solves the elastic kinematics by hand (exp(hL')); tie it to the derivation:
    (x_pred(h) - x_n)/h -> the generated elastic rate as h -> 0, at first order."""
    from symgran.integrate.material_point import _predictor
    rng = np.random.default_rng(20 + seed)
    x = random_states(rng, 1, expanded_fraction=0.0)
    L = rng.normal(size=(1, 9))
    elastic = model.numpy.rate_parts(x, L, P)[0][0]
    errors = []
    for h in (1e-4, 5e-5):
        xp, _ = _predictor(model.layout, x, L, h)
        errors.append(np.max(np.abs((xp[0] - x[0]) / h - elastic)))
    assert errors[0] < 1e-3 * np.max(np.abs(elastic))
    assert 1.8 < errors[0] / errors[1] < 2.2          # the difference quotient converges at first order


def test_batched_expm_matches_scipy():
    from scipy.linalg import expm
    from symgran.integrate.material_point import expm_batched
    rng = np.random.default_rng(4)
    for scale in (1e-6, 1e-2, 0.3, 3.0):
        M = rng.normal(size=(50, 6, 6)) * scale
        ref = np.array([expm(m) for m in M])
        err = np.max(np.abs(expm_batched(M) - ref)) / np.max(np.abs(ref))
        assert err < 1e-12, scale
    # and it is not vacuous: a truncated series is visibly wrong at the same scales
    M = rng.normal(size=(5, 6, 6)) * 0.3
    assert np.max(np.abs(expm_batched(M, degree=3) - np.array([expm(m) for m in M]))) > 1e-6


def test_frechet_derivative_is_the_block_exponential():
    from symgran.integrate.material_point import _expm_and_frechet, expm_batched
    rng = np.random.default_rng(5)
    for scale in (1e-4, 0.2, 2.0):
        A = rng.normal(size=(7, 3, 3)) * scale
        D = rng.normal(size=(4, 3, 3))
        big = np.zeros((7, 4, 6, 6))
        big[:, :, :3, :3] = A[:, None]
        big[:, :, 3:, 3:] = A[:, None]
        big[:, :, :3, 3:] = D[None]
        ref = expm_batched(big)
        X, dX = _expm_and_frechet(A, D)
        np.testing.assert_allclose(X, ref[:, 0, :3, :3], rtol=1e-12, atol=1e-14 * np.max(np.abs(ref)))
        np.testing.assert_allclose(dX, ref[:, :, :3, 3:], rtol=1e-10, atol=1e-13 * np.max(np.abs(ref)))


@pytest.mark.parametrize("backend", ["numpy", "casadi", "fused C"])
def test_every_backend_keeps_per_point_statuses_and_checks_its_inputs(model, P, backend):
    """One bad point fails alone, with its reason; the others are what they are in a batch of their own."""
    from symgran.runtime.validate import InvalidInputError
    from symgran.integrate.material_point import material_point_update
    kernels = {"numpy": model.numpy, "casadi": model.casadi_backend(), "fused C": model.c_library()}[backend]
    x = np.tile(table5_state(), (5, 1))
    L = np.tile(simple_shear_L(0.7), (5, 1))
    L[1, 1] = np.nan                               # a NaN in one point's L
    x[2, 7] = 0.9                                  # phi_s > phi_J
    x[3, 0] = -0.5                                 # J_se < 0
    r = material_point_update(kernels, x, L, 1e-3, P)
    assert list(r.converged) == [True, False, False, False, True]
    alone = material_point_update(kernels, x[[0, 4]], L[[0, 4]], 1e-3, P)
    np.testing.assert_array_equal(r.x[[0, 4]], alone.x)
    assert np.all(np.isnan(r.x[[1, 2, 3]]))
    assert "3 of 5 points have inputs that cannot be stepped; first: index 1, a non-finite entry" in r.message
    bad_P = P.copy()
    bad_P[model.parameter_names.index("G_s")] = -1.0
    with pytest.raises(InvalidInputError, match=r"parameter G_s = -1.0 is outside its allowed range"):
        material_point_update(kernels, x, L, 1e-3, bad_P)
