"""Forward sensitivities of a strain path (drivers.sensitivity): d(columns)/d(parameters) from CVODES'
sensitivity equations on the SX graph, checked against central differences (issue 18)."""
import numpy as np
import pytest

import symgran.drivers.sensitivity as sensitivity
from symgran.drivers import StrainStep, constant, run_strain_path
from symgran.drivers.sensitivity import strain_path_sensitivities
from tests.conftest import simple_shear_L, table5_state

G0 = 0.758618
WRT = ("a2", "G_s", "phi_J")
COLUMNS = ("p", "T12", "phi_s", "J_se", "I")
TIGHT = dict(samples=40, rtol=1e-12, atol=1e-14)


def _start():
    """Table 5 bulked to phi_s = 0.61 > phi_c: a2 acts, and the path stays off the kink phi_s = phi_c
    of (28), where the trajectory is not differentiable in the constants that move phi_c (phi_J)."""
    x = table5_state().copy()
    x[7] = 0.61
    return x


def _steps():
    """A shear-rate jump: the second step's sensitivities need the first's carried through."""
    return [StrainStep(0.1, constant(simple_shear_L(G0)), "fast"),
            StrainStep(0.1, constant(simple_shear_L(2 * G0)), "faster")]


def _central(model, P, name, column):
    """d(column)/d(name) by central differences, Richardson-extrapolated (O(h^4)) at h = 2e-3, 1e-3."""
    i = model.parameter_names.index(name)

    def diff(h):
        up, down = P.copy(), P.copy()
        up[i] += h
        down[i] -= h
        return (run_strain_path(model, _start(), _steps(), p=up, **TIGHT).column(column)
                - run_strain_path(model, _start(), _steps(), p=down, **TIGHT).column(column)) / (2 * h)
    h = 2e-3 * P[i]
    return (4 * diff(h / 2) - diff(h)) / 3


@pytest.fixture(scope="module")
def sens(model):
    return strain_path_sensitivities(model, _start(), _steps(), WRT, **TIGHT)


@pytest.mark.parametrize("name", WRT)
def test_sensitivities_agree_with_central_differences(model, P, sens, name):
    j = WRT.index(name)
    grad = np.concatenate([_central(model, P, name, c) for c in COLUMNS])
    ours = np.concatenate([sens.column(c)[:, j] for c in COLUMNS])
    assert np.linalg.norm(grad) > 0
    assert np.max(np.abs(ours - grad)) <= 1e-6 * np.linalg.norm(grad), np.max(np.abs(ours - grad))
    # the trajectory itself is the strain path's (on the SX graph instead of the compiled one)
    ref = run_strain_path(model, _start(), _steps(), **TIGHT).column("T12")
    np.testing.assert_allclose(sens.trajectory.column("T12"), ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))


def test_without_the_chain_through_steps_the_check_fails(model, P, monkeypatch):
    """d x(t_j)/d x_k dropped (each step as if its start did not depend on the parameters): the
    second step's sensitivities are wrong, and the comparison above catches it."""
    real = sensitivity._step_sensitivity

    def unchained(built, columns):
        fn = real(built, columns)
        return lambda x0, p, S: fn(x0, p, 0 * S)
    monkeypatch.setattr(sensitivity, "_step_sensitivity", unchained)
    broken = strain_path_sensitivities(model, _start(), _steps(), ("a2",), **TIGHT)
    grad = _central(model, P, "a2", "T12")
    assert np.max(np.abs(broken.column("T12")[:, 0] - grad)) > 1e-3 * np.linalg.norm(grad)


def test_bad_names_are_refused(model):
    with pytest.raises(ValueError, match="not parameters of 'granular'"):
        strain_path_sensitivities(model, _start(), _steps(), ("a9",))
    sens = strain_path_sensitivities(model, _start(), _steps()[:1], ("a2",), samples=4)
    with pytest.raises(KeyError, match="no sensitivity of column 'nope'"):
        sens.column("nope")
