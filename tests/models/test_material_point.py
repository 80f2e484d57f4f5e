"""The implicit material-point update, its fused C step and the implicit engine on the two example models.

The update reads the state's layout from the metadata alone; here it is checked against what
these models make exact: the elastic predictor of a simple shear below yield (B = F F^T, F = I + hL
for the nilpotent L = gd e1 (x) e2), and the backward-Euler relaxation of (9) at L = 0, whose
deviatoric part is dev B_{n+1} ∝ dev B_n (the corrector is y = (B_n + h Gamma a(y) I)/(1 + h Gamma)).
"""
import numpy as np
import pytest

from symgran.integrate import material_point_update
from symgran.paths import read_path, run_path
from symgran.runtime import Model

from .helpers import EXAMPLES, L_row_major, components, dev, matrix, relaxed_B, simple_shear_B, steady_shear_B

MODELS = ("maxwell_neo_hookean", "overstress_hardening")


@pytest.fixture(scope="module", params=MODELS)
def m(request):
    return Model(request.param)


def _rel(a, b, axes):
    scale = np.maximum(np.max(np.abs(a), axis=axes, keepdims=True), 1e-300)
    return float(np.max(np.abs(a - b) / scale))


@pytest.mark.parametrize("h", [1e-3, 1e-1])
def test_the_fused_C_step_is_the_numpy_step(m, h):
    """On states near the paths' (the smooth sampling domain) and over the whole domain.  There a
    strongly overstressed predictor (h Gamma ~ 1e2 and more) sends Newton to a root whose B is not
    positive definite on some points, which both report as not converged; the flags must agree."""
    P = m.parameters()
    rng = np.random.default_rng(4)
    near, far = m.layout.sample(rng, 300, P, smooth=True), m.layout.sample(rng, 100, P)
    x = np.vstack([near, far])
    L = rng.normal(scale=0.5, size=(400, 9))
    a = material_point_update(m.numpy, x, L, h, P)
    b = material_point_update(m.c_library(), x, L, h, P)
    assert np.mean(a.converged[:300]) > 0.9
    assert np.mean(a.converged == b.converged) >= 0.95
    ok = a.converged & b.converged
    assert _rel(a.x[ok], b.x[ok], 0) < 1e-12
    assert _rel(a.stress[ok], b.stress[ok], 0) < 1e-11
    assert _rel(a.dx_dL[ok], b.dx_dL[ok], (0, 2)) < 1e-9
    assert _rel(a.dT_dL[ok], b.dT_dL[ok], (0, 2)) < 1e-9


def test_below_yield_one_step_is_the_exact_simple_shear():
    m = Model("overstress_hardening")
    P = m.parameters()
    x0 = m.layout.named_states["rest"]
    h = 0.005                                             # gamma_e = 0.0043 < kappa = 0.01
    for kernels in (m.numpy, m.c_library()):
        r = material_point_update(kernels, x0, L_row_major(L12=1.0), h, P)
        assert r.converged[0]
        assert np.max(np.abs(r.x[0, 1:7] - components(simple_shear_B(h)))) < 1e-15
        assert r.x[0, 7] == x0[7] and r.x[0, 0] == 1.0


def test_the_implicit_relaxation_step_keeps_the_direction_and_is_first_order():
    m = Model("maxwell_neo_hookean")
    P = m.parameters()
    tau = m.defaults["tau"]
    B0 = simple_shear_B(2.0)
    x0 = np.concatenate([[1.0], components(B0)])
    errors = []
    for h in (1e-2, 1e-3):
        r = material_point_update(m.c_library(), x0, np.zeros(9), h, P)
        B1 = matrix(r.x[0, 1:7])
        d0, d1 = dev(B0), dev(B1)
        assert np.max(np.abs(d1 - np.sum(d1 * d0) / np.sum(d0 * d0) * d0)) < 1e-15   # parallel
        errors.append(np.max(np.abs(B1 - relaxed_B(B0, h / tau)[0])))
    assert 50 < errors[0] / errors[1] < 200                  # local error O(h^2)


@pytest.mark.parametrize("kind", ["simple_shear", "relaxation", "uniaxial"])
def test_the_implicit_engine_runs_the_example_paths(m, kind):
    path = read_path(EXAMPLES / f"{m.name}_{kind}.toml")
    path.samples = 500                                              # 5000 substeps over the path
    tr = run_path(path, engine="implicit", model=m).trajectory
    w = tr.worst()
    assert w["min_dissipation"] >= -1e-9
    assert w["max_abs_det_Be_bar_minus_1"] < 1e-12                 # projected every substep
    reference = run_path(path, model=m).trajectory
    assert np.max(np.abs(tr.x - reference.x)) < 3e-3                # first order: h = 1e-4 .. 4e-3 s


def test_the_implicit_engine_approaches_the_closed_steady_shear():
    m = Model("maxwell_neo_hookean")
    path = read_path(EXAMPLES / "maxwell_neo_hookean_simple_shear.toml")
    path.samples = 500
    W = 1.0 * m.defaults["tau"]
    exact = components(steady_shear_B(W))
    errors = []
    for substeps in (5, 20):
        path.substeps = substeps
        errors.append(np.max(np.abs(run_path(path, engine="implicit", model=m).trajectory.x[-1, 1:7] - exact)))
    assert errors[1] < 1e-3 and 3 < errors[0] / errors[1] < 5      # first order in the substep
