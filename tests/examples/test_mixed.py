"""Mixed stress/strain-rate control (DAE on IDAS): held stresses, and the paper's (77)."""
import numpy as np
import pytest

from symgran.drivers import StrainStep, constant
from symgran.drivers.mixed import run_mixed_path, solve_rates
from tests.conftest import simple_shear_L, state, table5_state


def paper_77(x, L, Gamma, DI):
    """(77) for D'11 and D'33, typed here only as an independent reference for the test."""
    b11, b22, b33, b12 = x[1], x[2], x[3], x[4]
    den = 2 * (b11 * b22 + b11 * b33 + b22 * b33)
    D11 = ((DI + Gamma) * (b11 * b22 + b11 * b33 - 2 * b22 * b33) - 2 * L * (b22 + b33) * b12) / den
    D33 = -((DI + Gamma) * (2 * b11 * b22 - b11 * b33 - b22 * b33) - 2 * L * b22 * b12) / den
    return D11, D33


# Not at the exact steady state: there u = 0 sits on the kinks of <-D.I> and <phi_s - phi_c>.
@pytest.mark.parametrize("case", ["dense", "reversed", "sheared more"])
def test_freed_rates_agree_with_77(model, P, case):
    rate = 0.758618
    x = {"dense": state(b=(1.0001, 0.99995, 0.005, 0, 0), phi_s=0.615), "reversed": table5_state(mirror=True),
         "sheared more": state(b=(1.0003, 0.99985, 0.012, 0, 0), phi_s=0.62)}[case]
    Lp = simple_shear_L(rate)
    sol = solve_rates(model, x, Lp, p=P)
    assert sol.ok and sol.residual < 1e-9 * 1e4
    u = sol.u
    DI = u.sum()
    L = Lp + np.diag(u).ravel()
    out = model.outputs(x, L, P)
    f = model.rhs(x, L, P)
    eps = out["eps_v"]
    assert DI == pytest.approx(-(1 - eps) * f[7] / x[7], rel=1e-8, abs=1e-14)   # (77) first line
    D11, D33 = paper_77(x, rate, out["Gamma"], DI)
    np.testing.assert_allclose([u[0] - DI / 3, u[2] - DI / 3], [D11, D33], rtol=1e-8, atol=1e-12)


def test_77_check_fails_for_a_wrong_pairing(model, P):
    x = table5_state(mirror=True)
    u = solve_rates(model, x, simple_shear_L(0.758618), held=("T11", "T22"), p=P).u   # T33 not held
    out = model.outputs(x, simple_shear_L(0.758618) + np.diag([u[0], u[1], 0]).ravel(), P)
    D11, _ = paper_77(x, 0.758618, out["Gamma"], u.sum())
    assert abs((u[0] - u.sum() / 3) - D11) > 1e-6


def test_triaxial_lateral_stresses_held(model, P):
    x0 = state(J_se=1 - 6.1147e-3, b=(1, 1, 0, 0, 0), phi_s=0.6)
    L = np.zeros(9)
    L[0] = -0.01
    tr = run_mixed_path(model, x0, [StrainStep(20.0, constant(L), "axial")], held=("T22", "T33"), samples=600)
    for name in ("T22", "T33"):
        T = tr.columns[name]
        assert np.max(np.abs(T / T[0] - 1)) < 1e-8
    assert tr.columns["T11"][-1] / tr.columns["T22"][-1] > 1.5      # deviatoric load builds up
    assert tr.worst()["min_dissipation"] >= -1e-9
    np.testing.assert_allclose(tr.L[:, 0], -0.01)                   # the prescribed component stays prescribed


def test_constant_normal_stress_shear_from_steady_state(model, P):
    tr = run_mixed_path(model, table5_state(mirror=True),
                        [StrainStep(5.0, constant(simple_shear_L(-0.758618)), "-g0"),
                         StrainStep(5.0, constant(np.zeros(9)), "hold")], samples=400)
    for name in ("T11", "T22", "T33"):
        T = tr.columns[name]
        assert np.max(np.abs(T / T[0] - 1)) < 1e-8


def test_unknown_held_quantity_is_named(model):
    with pytest.raises(ValueError, match="held quantity 'sigma' is not one of T11.*or 'p'"):
        run_mixed_path(model, table5_state(), [StrainStep(1.0, constant(np.zeros(9)))], held=("sigma",))
