"""The CasADi backend gives the generated numpy module's results, batched and single, compiled or on SX."""
import numpy as np
import pytest

from symgran.integrate.material_point import material_point_update
from symgran.runtime.backend import CasadiBackend
from tests.conftest import random_states


@pytest.fixture(scope="module")
def inputs(model):
    rng = np.random.default_rng(7)
    x = random_states(rng, 12)
    L = rng.normal(scale=0.2, size=(len(x), 9))
    return x, L


def _close(a, b):
    scale = max(float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale


@pytest.mark.parametrize("name", ["inelastic_jac", "rate_parts", "rhs", "rhs_jac"])
def test_backend_matches_numpy_batched_and_single(model, P, inputs, name):
    be = model.casadi_backend()
    x, L = inputs
    got, ref = getattr(be, name)(x, L, P), getattr(model.numpy, name)(x, L, P)
    got, ref = (got, ref) if isinstance(ref, tuple) else ((got,), (ref,))
    for g, r in zip(got, ref):
        assert g.shape == r.shape and _close(g, r) < 1e-11
    single = getattr(be, name)(x[0], L[0], P)
    single = single if isinstance(single, tuple) else (single,)
    for g, r in zip(single, ref):
        assert g.shape == r.shape[1:] and _close(g, r[0]) < 1e-11


def test_stress_jac_and_a_whole_update_match(model, P, inputs):
    be = model.casadi_backend()
    x, L = inputs
    for g, r in zip(be.stress_jac(x, P), model.numpy.stress_jac(x, P)):
        assert _close(g, r) < 1e-11
    a = material_point_update(be, x, 0.05 * L, 1e-3, P)
    b = material_point_update(model.numpy, x, 0.05 * L, 1e-3, P)
    assert np.array_equal(a.converged, b.converged)
    assert _close(a.x[a.converged], b.x[b.converged]) < 1e-12


def test_a_wrong_backend_result_would_be_seen(model, P, inputs):
    x, L = inputs
    assert _close(model.casadi_backend().rhs(x, L, P * 1.01), model.numpy.rhs(x, L, P)) > 1e-6


def test_compiled_backend_and_its_fallback(model, P, inputs, tmp_path, monkeypatch):
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path / "cache"))
    x, L = inputs
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    with pytest.warns(RuntimeWarning, match="cannot run the C compiler .*using the CasADi SX virtual machine"):
        fallback = CasadiBackend(model, compiled=True)
    assert fallback.kind == "CasADi SX"
    assert _close(fallback.rhs(x, L, P), model.numpy.rhs(x, L, P)) < 1e-11
