"""The check "finite at singular points": the shipped models pass; a non-finite entry is named."""
import types

import numpy as np
import pytest

from symgran.verify import FAIL, NOT_RUN, PASS
from symgran.verify.singular import check_singular_points, entry_name


class Broken:
    """A numpy module or C library whose ``fn`` output ``k`` holds ``value`` at (point, entry)."""

    def __init__(self, backend, fn, k, point, entry, value=np.nan):
        self.backend, self.fn, self.k, self.point, self.entry, self.value = backend, fn, k, point, entry, value

    def __getattr__(self, name):
        got = getattr(self.backend, name)
        if name != self.fn:
            return got

        def broken(*args):
            out = got(*args)
            parts = [np.array(o, dtype=float) for o in (out if isinstance(out, tuple) else (out,))]
            block = parts[self.k].reshape(parts[self.k].shape[0], -1)
            block[self.point, self.entry] = self.value
            return tuple(parts) if isinstance(out, tuple) else parts[0]
        return broken


@pytest.mark.parametrize("name", ["granular", "granular_as_printed"])
def test_the_shipped_models_are_finite_at_their_singular_points(name, model, printed_model):
    m = model if name == "granular" else printed_model
    r = check_singular_points(m.numpy, m.parameters(), m.c_library())
    assert r.status == PASS, r.where
    assert r.data["backends"] == ["numpy", "C"]
    assert {"rest", "zero pressure", "Table 5 at L = 0"} <= set(r.data["points"])


def test_the_declared_points_reach_the_generated_module(model):
    points = {q["label"]: q for q in model.numpy.SINGULAR_POINTS}
    rest = points["rest"]
    assert rest["x"] == (1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.6) and rest["L"] == (0.0,) * 9
    assert points["zero pressure"]["x"][0] == 1.0 and points["zero pressure"]["L"][1] > 0


@pytest.mark.parametrize("fn, k, flat, expected", [
    ("rhs_jac", 2, 7 * 9 + 1, "d f[phi_s] / d L12"),
    ("rhs_jac", 1, 0, "d f[J_se] / d J_se"),
    ("rhs", 0, 4, "f[b12]"),
    ("rate_parts", 1, 7, "inelastic[phi_s]"),
    ("stress_jac_p", 1, 3 * 17 + 1, "d T[T12] / d G_s"),
    ("stress_rate_jac", 2, 0, "d Tdot[T11] / d L11"),
    ("energetics_jac", 3, 2 * 17 + 10, "d energetics[dissipation] / d b_c"),
    ("energy", 0, 0, "energy"),
    ("outputs", 0, 2, "outputs[I]"),
])
def test_entries_are_named_by_state_input_and_parameter(model, fn, k, flat, expected):
    assert entry_name(model.numpy, fn, k, flat) == expected


@pytest.mark.parametrize("backend", ["numpy", "C"])
def test_a_non_finite_entry_is_named_with_its_function_point_and_backend(model, backend):
    P = model.parameters()
    labels = [q["label"] for q in model.numpy.SINGULAR_POINTS]
    i = labels.index("Table 5 at L = 0")
    numpy_module, lib = model.numpy, model.c_library()
    if backend == "numpy":
        numpy_module = Broken(numpy_module, "rhs_jac", 2, i, 7 * 9 + 1)
    else:
        lib = Broken(lib, "rhs_jac", 2, i, 7 * 9 + 1)
    r = check_singular_points(numpy_module, P, lib)
    assert r.status == FAIL
    assert r.where.startswith(f"rhs_jac: d f[phi_s] / d L12 = nan ({backend}) at 'Table 5 at L = 0': x=[")
    assert r.worst == 1 and r.data["non_finite_entries"] == {f"rhs_jac ({backend})": 1}


def test_outputs_may_be_infinite_but_never_nan(model):
    P = model.parameters()
    inf = Broken(model.numpy, "outputs", 0, 0, 0, np.inf)
    assert check_singular_points(inf, P).status == PASS
    nan = Broken(model.numpy, "outputs", 0, 0, 0, np.nan)
    r = check_singular_points(nan, P)
    assert r.status == FAIL and "outputs: outputs[p] = nan (numpy) at 'rest'" in r.where
    assert check_singular_points(Broken(model.numpy, "stress", 0, 0, 0, np.inf), P).status == FAIL


def test_without_a_c_library_numpy_alone_is_checked(model):
    r = check_singular_points(model.numpy, model.parameters(), RuntimeError("cannot run the C compiler"))
    assert r.status == PASS and r.data["backends"] == ["numpy"]


def test_a_model_without_declared_points_is_not_run_and_says_why(model):
    bare = types.SimpleNamespace(**{k: getattr(model.numpy, k) for k in ("C_SIGNATURES", "BLOCK_ENTRIES")})
    r = check_singular_points(bare, model.parameters())
    assert r.status == NOT_RUN and "declares no singular points" in r.where
