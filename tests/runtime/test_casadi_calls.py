"""call_into: numpy buffers bound to a CasADi call give the plain call's numbers, laid out (cols, rows)."""
import casadi as ca
import numpy as np
import pytest

from symgran.runtime.casadi_calls import call_into


def _fn():
    x, p = ca.SX.sym("x", 3, 2), ca.SX.sym("p")
    return ca.Function("f", [x, p], [ca.sin(x) * p, ca.sum1(x)], ["x", "p"], ["y", "s"])


def test_equals_the_plain_call_column_major():
    f = _fn()
    X = np.arange(6.0).reshape(3, 2) / 7
    got = call_into(f, {"x": X.T, "p": 2.5}, ["y", "s"])   # (cols, rows) in, (cols, rows) out
    ref = f(X, 2.5)
    np.testing.assert_array_equal(got["y"], np.array(ref[0]).T)
    np.testing.assert_array_equal(got["s"], np.array(ref[1]).T)
    assert got["y"].shape == (2, 3) and got["s"].shape == (2, 1)


def test_an_input_left_out_is_zero():
    got = call_into(_fn(), {"x": np.ones((2, 3))}, ["y"])
    np.testing.assert_array_equal(got["y"], 0.0)


def test_wrong_input_size_is_named():
    with pytest.raises(ValueError, match="input 'x' has 5 values, expected 6"):
        call_into(_fn(), {"x": np.ones(5)}, ["y"])


def test_sparse_output_is_refused():
    x = ca.SX.sym("x", 2)
    f = ca.Function("g", [x], [ca.diag(x)], ["x"], ["D"])
    with pytest.raises(ValueError, match="output 'D' is sparse"):
        call_into(f, {"x": [1.0, 2.0]}, ["D"])


def test_a_failed_integration_raises_as_a_plain_call_does():
    x = ca.SX.sym("x")
    integ = ca.integrator("blowup", "cvodes", {"x": x, "ode": x ** 2}, 0.0, [0.5, 2.0],
                          {"max_num_steps": 500, "disable_internal_warnings": True})
    with pytest.raises(RuntimeError, match="CV_TOO_MUCH_WORK|CV_"):
        call_into(integ, {"x0": 1.0}, ["xf"])
