"""Bad input: clear errors naming the quantity and its allowed range; no silent NaN."""
import numpy as np
import pytest

from symgran.runtime import InvalidInputError
from tests.conftest import simple_shear_L, state, table5_state


def test_unknown_parameter_is_named(model):
    with pytest.raises(InvalidInputError, match="unknown parameter 'Gs'.*G_s"):
        model.parameters(Gs=1.0)


@pytest.mark.parametrize("name, value, allowed", [
    ("G_s", 0.0, r"\(0.0, inf\)"),
    ("G_s", -1.0, r"\(0.0, inf\)"),
    ("nu_s", 0.5, r"\(-1.0, 0.5\)"),
    ("nu_s", -1.0, r"\(-1.0, 0.5\)"),
    ("C", 0.0, r"\(0.0, 1.0\)"),
    ("C", 1.0, r"\(0.0, 1.0\)"),
    ("phi_J", 1.0, r"\(0.0, 1.0\)"),
    ("phi_J", 0.0, r"\(0.0, 1.0\)"),
    ("a1", -0.1, r"\[0.0, inf\)"),
    ("a2", -1.0, r"\[0.0, inf\)"),
    ("a3", -1.0, r"\[0.0, inf\)"),
    ("a4", -1.0, r"\[0.0, inf\)"),
    ("kappa_c", -1e-5, r"\(0.0, inf\)"),
    ("G_s", float("nan"), r"\(0.0, inf\)"),
])
def test_non_physical_parameters(model, name, value, allowed):
    with pytest.raises(InvalidInputError, match=rf"parameter {name} = .* outside its allowed range {allowed}"):
        model.parameters(**{name: value})


def test_parameter_batch_names_the_index(model, P):
    batch = np.tile(P, (3, 1))
    batch[2, model.parameter_names.index("C")] = 2.0
    with pytest.raises(InvalidInputError, match="parameter C = 2.0 \\(batch index 2\\)"):
        model.check_parameters(batch)


@pytest.mark.parametrize("x, message", [
    (state(b=(1.0, 1.0, 1.5, 0, 0)), "symmetric positive definite"),
    (np.array([0.99, 1.0, 1.0, 1.1, 0, 0, 0, 0.6]), r"\|det Be_bar - 1\| must be <= 1e-08"),
    # the interval the metadata declares, a parameter bound named with its value, and the value got
    (state(phi_s=0.0), r"phi_s must be in \(0.0, phi_J = 0.64\); got 0.0"),
    (state(phi_s=0.64), r"phi_s must be in \(0.0, phi_J = 0.64\); got 0.64"),
    (state(phi_s=0.7), r"phi_s must be in \(0.0, phi_J = 0.64\); got 0.7"),
    (state(J_se=0.0), r"J_se must be in \(0.0, inf\); got 0.0"),
    (state(J_se=-0.5), r"J_se must be in \(0.0, inf\); got -0.5"),
])
def test_inadmissible_states(model, P, x, message):
    with pytest.raises(InvalidInputError, match=message):
        model.rhs(x, simple_shear_L(0.7), P)


def test_state_batch_error_names_the_index(model, P):
    X = np.tile(table5_state(), (4, 1))
    X[3, 7] = 0.9
    with pytest.raises(InvalidInputError, match="batch index 3"):
        model.rhs(X, simple_shear_L(0.7), P)


@pytest.mark.parametrize("x, L, message", [
    (np.zeros(7), np.zeros(9), r"state x must have shape \(8,\) or \(N, 8\); got \(7,\)"),
    (np.zeros((2, 3, 8)), np.zeros(9), r"state x must have shape"),
    (table5_state(), np.zeros(8), r"velocity gradient L must have shape \(9,\) or \(N, 9\)"),
    (table5_state(), np.array([np.nan] + [0.0] * 8), "velocity gradient L has a non-finite entry"),
])
def test_wrong_shapes_and_non_finite_input(model, P, x, L, message):
    with pytest.raises(InvalidInputError, match=message):
        model.rhs(x, L, P)


def test_3x3_velocity_gradient_is_accepted(model, P):
    L = simple_shear_L(0.7)
    np.testing.assert_array_equal(model.rhs(table5_state(), L.reshape(3, 3), P), model.rhs(table5_state(), L, P))


def test_parameter_vector_of_wrong_length(model):
    with pytest.raises(InvalidInputError, match=r"parameters must have shape \(17,\)"):
        model.check_parameters(np.ones(5))


def test_nan_from_generated_code_is_not_silent(model, P, monkeypatch):
    def broken(x, L, p):
        return np.full(np.shape(x), np.nan)
    monkeypatch.setattr(model.numpy, "rhs", broken)
    with pytest.raises(FloatingPointError, match="rhs is not finite \\(batch index 0\\) at state"):
        model.rhs(table5_state(), simple_shear_L(0.7), P)


def test_unknown_model_is_named():
    from symgran.runtime import Model
    with pytest.raises(InvalidInputError, match="no generated model 'nosuch'"):
        Model("nosuch")
