"""Objectivity along a path: superposed rigid rotation Q(t), Q' != 0, gives T -> Q T Q^T."""
import casadi as ca
import numpy as np
from scipy.linalg import expm

from symgran.drivers import StrainStep, run_strain_path
from symgran.runtime.tensors import sym_matrix
from tests.conftest import simple_shear_L, table5_state

OMEGA = 1.3                                   # rad/s
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0
K = np.array([[0, -AXIS[2], AXIS[1]], [AXIS[2], 0, -AXIS[0]], [-AXIS[1], AXIS[0], 0]])
R0 = expm(0.7 * np.array([[0, 1, 0], [-1, 0, 0.5], [0, -0.5, 0]]))


def Q_num(t):
    return R0 @ expm(OMEGA * t * K)


def rotated_L(L0, spin=True):
    """L~(t) = Q L Q^T + Q' Q^T with Q = R0 exp(omega t K): Q' Q^T = omega R0 K R0^T (CasADi in t)."""
    Lm, W = L0.reshape(3, 3), (OMEGA * R0 @ K @ R0.T if spin else np.zeros((3, 3)))

    def L_of(t):
        K_ = ca.DM(K)
        E = ca.DM.eye(3) + ca.sin(OMEGA * t) * K_ + (1 - ca.cos(OMEGA * t)) * ca.mtimes(K_, K_)   # Rodrigues
        Q = ca.mtimes(ca.DM(R0), E)
        Lt = ca.mtimes(ca.mtimes(Q, ca.DM(Lm)), Q.T) + ca.DM(W)
        return [Lt[i, j] for i in range(3) for j in range(3)]
    return L_of


sym = sym_matrix


def test_stress_rotates_with_a_superposed_rigid_motion(model, P):
    x0 = table5_state(mirror=True)
    phases = [(2.0, simple_shear_L(-0.758618)), (2.0, simple_shear_L(0.758618))]
    plain = run_strain_path(model, x0, [StrainStep(d, (lambda L: (lambda t: list(L)))(L)) for d, L in phases],
                            samples=200)
    B0 = sym(x0[[1, 2, 3, 4, 5, 6]])
    Bt = R0 @ B0 @ R0.T
    xr = x0.copy()
    xr[1:7] = [Bt[0, 0], Bt[1, 1], Bt[2, 2], Bt[0, 1], Bt[0, 2], Bt[1, 2]]
    rotated = run_strain_path(model, xr, [StrainStep(d, rotated_L(L)) for d, L in phases], samples=200)
    no_spin = run_strain_path(model, xr, [StrainStep(d, rotated_L(L, spin=False)) for d, L in phases], samples=200)
    np.testing.assert_allclose(rotated.t, plain.t)
    T_plain = np.stack([plain.columns[n] for n in model.stress_names], axis=1)
    T_rot = np.stack([rotated.columns[n] for n in model.stress_names], axis=1)
    scale = np.max(np.abs(T_plain))
    worst = 0.0
    for k, t in enumerate(plain.t):
        Q = Q_num(t)
        worst = max(worst, np.max(np.abs(Q @ sym(T_plain[k]) @ Q.T - sym(T_rot[k]))) / scale)
    assert worst < 1e-7
    T_ns = np.stack([no_spin.columns[n] for n in model.stress_names], axis=1)
    wrong = max(np.max(np.abs(Q_num(t) @ sym(T_plain[k]) @ Q_num(t).T - sym(T_ns[k]))) / scale
                for k, t in enumerate(plain.t))
    # and the scalar state is unchanged
    np.testing.assert_allclose(rotated.x[:, [0, 7]], plain.x[:, [0, 7]], rtol=1e-8)
    # the check can fail: without the spin term Q'Q^T the stress is not the rotated one
    assert wrong > 1e-3   # observed 7e-3, against < 1e-7 with the spin
