"""The fused C implicit step (native/material_point.c) is the numpy algorithm to rounding, and fails as loudly."""
import shutil

import numpy as np
import pytest

from symgran.codegen.generate import default_generated_dir
from symgran.integrate import material_point_update
from symgran.runtime import Model
from symgran.runtime.c_library import CLibrary
from tests.conftest import random_states, simple_shear_L, table5_state


def _paths_inputs(n, seed=1):
    """States and rates of the paper's paths: near Table 5, |L| up to 0.1/s, some compaction."""
    rng = np.random.default_rng(seed)
    x = np.tile(table5_state(mirror=True), (n, 1))
    x[:, 7] = rng.uniform(0.58, 0.63, n)
    x[:, 0] = 1 - rng.uniform(1e-3, 1e-2, n)
    L = np.zeros((n, 9))
    L[:, 1] = rng.uniform(-0.1, 0.1, n)
    L[:, [0, 4, 8]] = rng.normal(scale=1e-3, size=(n, 3))
    return x, L


def _rel(a, b, axes):
    """max |a - b| / (max |a| over ``axes``), per output row."""
    scale = np.maximum(np.max(np.abs(a), axis=axes, keepdims=True), 1e-300)
    return float(np.max(np.abs(a - b) / scale))


@pytest.mark.parametrize("h", [1e-3, 1e-1])
def test_fused_step_is_the_numpy_step(model, P, h):
    x, L = _paths_inputs(300)
    rng = np.random.default_rng(2)
    x = np.vstack([x, random_states(rng, 100, expanded_fraction=0.0)])
    L = np.vstack([L, rng.normal(scale=0.5, size=(100, 9))])
    a = material_point_update(model.numpy, x, L, h, P)
    b = material_point_update(model.c_library(), x, L, h, P)
    assert a.converged[:300].all() and b.converged[:300].all()
    # The 100 far random states send Newton across the kinks, and on a few of them whether it ends
    # below tol is decided by rounding (with any generated kernels: a relative change of 1e-13 in a3
    # flips one), so there the flags agree in the mean and the results are compared where both converged.
    assert np.mean(a.converged[300:] == b.converged[300:]) >= 0.95
    ok = a.converged & b.converged
    assert _rel(a.x[ok], b.x[ok], 0) < 1e-12
    assert _rel(a.stress[ok], b.stress[ok], 0) < 1e-11
    assert _rel(a.dx_dL[ok], b.dx_dL[ok], (0, 2)) < 1e-9        # per state row, over all points and L_ij
    assert _rel(a.dT_dL[ok], b.dT_dL[ok], (0, 2)) < 1e-9
    assert np.mean(a.iterations == b.iterations) > 0.95
    # work counts, per point: one Jacobian at the start and one per Newton step at least
    assert b.njev >= b.iterations.max() + 1 and b.nfev >= b.njev


@pytest.mark.slow
def test_a_broken_kernel_makes_the_fused_step_differ(model, P, tmp_path):
    """Flip the sign of the inelastic J_se rate in the C kernel the step calls: the comparison must fail."""
    for suffix in ("_numpy.py", "_c.c"):
        shutil.copy(default_generated_dir() / f"granular{suffix}", tmp_path / f"granular{suffix}")
    c = tmp_path / "granular_c.c"
    text = c.read_text()
    start = text.index("void granular_inelastic_jac(")
    k = text.index("sg_inelastici[0] = ", start) + len("sg_inelastici[0] = ")
    end = text.index(";", k)
    c.write_text(text[:k] + "-(" + text[k:end] + ")" + text[end:])
    broken = CLibrary(Model("granular", directory=tmp_path))
    x, L = _paths_inputs(50)
    a = material_point_update(model.numpy, x, L, 0.1, P)
    b = material_point_update(broken, x, L, 0.1, P)
    assert _rel(a.x, np.where(np.isfinite(b.x), b.x, 0.0), 0) > 1e-6 or not b.success


def test_per_point_parameters_and_threads(model, P):
    x, L = _paths_inputs(6000)
    Ps = np.tile(P, (6000, 1))
    Ps[:, model.parameter_names.index("G_s")] *= np.linspace(0.5, 2.0, 6000)
    one = model.c_library()
    r = material_point_update(one, x, L, 1e-2, Ps)
    for k in (0, 2999, 5999):
        s = material_point_update(one, x[k], L[k], 1e-2, Ps[k])
        np.testing.assert_array_equal(s.x[0], r.x[k])
        np.testing.assert_array_equal(s.dT_dL[0], r.dT_dL[k])
    assert not np.allclose(r.stress, material_point_update(one, x, L, 1e-2, P).stress, rtol=1e-3, atol=0)
    two = material_point_update(model.c_library(threads=2), x, L, 1e-2, Ps)
    for field in ("x", "stress", "dx_dL", "dT_dL", "iterations", "converged", "residual"):
        np.testing.assert_array_equal(getattr(two, field), getattr(r, field))


def test_failures_are_per_point_and_keep_the_others(model, P):
    x = np.tile(table5_state(mirror=True), (4, 1))
    L = np.tile(simple_shear_L(0.758618), (4, 1))
    L[1] *= 1e9          # diverges
    x[2, 3] = np.nan     # a NaN state
    lib = model.c_library()
    r = material_point_update(lib, x, L, 1.0, P)
    assert list(r.converged) == [True, False, False, True]
    assert np.all(np.isnan(r.x[2])) and np.all(np.isfinite(r.x[[0, 3]]))
    assert ("1 of 4 points have inputs that cannot be stepped; first: index 2, the state is not finite" in r.message
            and "1 more did not converge, first index 1" in r.message)
    np.testing.assert_array_equal(r.x[0], material_point_update(lib, x[0], L[0], 1.0, P).x[0])
    # no tangent asked: NaN tangents, same state
    q = material_point_update(lib, x, L, 1.0, P, tangent=False)
    assert np.all(np.isnan(q.dx_dL)) and np.array_equal(q.x[0], r.x[0])
    # no iterations allowed: nothing converges that needs the corrector, and it says how many
    z = material_point_update(lib, x[[0]], L[[0]], 1.0, P, max_iterations=0)
    assert not z.converged[0] and z.iterations[0] == 0 and "in 0 Newton iterations" in z.message


def test_bad_shapes_are_named(model, P):
    with pytest.raises(ValueError, match="material_point_step: x \\(2, 8\\), L \\(3, 9\\)"):
        model.c_library().material_point_step(np.ones((2, 8)), np.zeros((3, 9)), 0.1, P, 1e-10, 5, True)
