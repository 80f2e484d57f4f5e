"""The model in JAX with diffrax, the way a competent JAX user would write it: the peer in bench/vs_jax.py.

The same tensor laws as ``handwritten.py`` -- (4), (6), (7), (9), (13)/(20), (14), (18), (19), (23),
(26), (28), (31)-(33), (40)-(42), (48)-(51), with D_d from (14) (the ERRATA's correction of (30))
-- in jax.numpy, branch-free (``jnp.where``, with the square roots and powers guarded so that
forward-mode derivatives stay finite at zero rates), integrated by diffrax's implicit Kvaerno5 with
a PID step-size controller.  ``jit`` and ``vmap`` give batches of paths, ``jacfwd`` the derivatives
through the solve.  Nothing in symgran imports this file; JAX and diffrax are a benchmark-only extra
(``pip install -e ".[bench]"``).
"""
from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import diffrax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import handwritten as hw  # noqa: E402

FIXED = {k: v for k, v in hw.TABLE4.items() if k not in ("a2", "a3", "a4")}
I3 = jnp.eye(3)


def _sqrt0(x):
    """sqrt(x) for x >= 0, 0 at 0, with a finite (zero) derivative there."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def _pow0(x, b):
    positive = x > 0
    return jnp.where(positive, jnp.where(positive, x, 1.0) ** b, 0.0)


def _unpack(y):
    b = y[1:7]
    B = jnp.array([[b[0], b[3], b[4]], [b[3], b[1], b[5]], [b[4], b[5], b[2]]])
    return y[0], B, y[7]


def stress(y):
    """(13)/(20): T and p."""
    J_se, B, phi = _unpack(y)
    G, nu = FIXED["G_s"], FIXED["nu_s"]
    k_s = 2 * (1 + nu) / (3 * (1 - 2 * nu))
    eps = jnp.maximum(1.0 - J_se, 0.0)
    p = G * k_s * phi * eps / (1 - eps)
    Bdev = B - jnp.trace(B) / 3 * I3
    return -p * I3 + phi / J_se * G * Bdev, p


def rates(y, L, a):
    """dy/dt for y = [J_se, b11, b22, b33, b12, b13, b23, phi_s]; ``a`` = (a2, a3, a4)."""
    a2, a3, a4 = a[0], a[1], a[2]
    P = FIXED
    J_se, B, phi = _unpack(y)
    G, phi_J = P["G_s"], P["phi_J"]
    k_s = 2 * (1 + P["nu_s"]) / (3 * (1 - 2 * P["nu_s"]))
    D = 0.5 * (L + L.T)
    trD = jnp.trace(D)
    Dp = D - trD / 3 * I3
    Lp = L - jnp.trace(L) / 3 * I3
    eps = jnp.maximum(1.0 - J_se, 0.0)
    _, p = stress(y)
    rho = P["rho_sz"] * phi / J_se
    nDp = _sqrt0(jnp.sum(Dp * Dp))
    q = jnp.sqrt(2.0) * nDp * P["d"]
    s = _sqrt0(p / rho)
    I = jnp.where(s > 0, q / jnp.where(s > 0, s, 1.0), 0.0)                     # (23); p > 0 on these paths
    mu1, mu2 = jnp.tan(jnp.radians(P["zeta1_deg"])), jnp.tan(jnp.radians(P["zeta2_deg"]))
    I_star = phi_J / (phi_J - phi) * I
    mu = mu1 + (mu2 - mu1) * I_star / (I_star + P["I0"])                         # (40)-(42)
    phi_c = phi_J / (1 + P["a_c"] / phi_J * _pow0(I, P["b_c"]))                  # (26)
    m = (mu * k_s * eps) ** 3                                                     # (48)-(51)
    m_safe = jnp.where(m > 0, m, 1.0)
    root = (108 * m_safe + 8 * m_safe ** 3 + 12 * m_safe * jnp.sqrt(81 + 12 * m_safe ** 2)) ** (1 / 3)
    gamma_m = jnp.where(m > 0, m_safe / 3 + root / 6 + 2 * m_safe ** 2 / (3 * root), 0.0)
    kappa = jnp.maximum(jnp.sqrt(3.0) * gamma_m / 2, P["kappa_c"])
    eps_dot = jnp.sqrt(2 / 3) * nDp                                               # (31)-(33)
    Bdev = B - jnp.trace(B) / 3 * I3
    gamma_e = jnp.sqrt(1.5) * _sqrt0(jnp.sum(Bdev * Bdev)) / 2
    over = jnp.maximum(gamma_e - (1 - P["C"]) * kappa, 0.0)
    Gamma = jnp.where(gamma_e > 0, 3 * eps_dot / (2 * P["C"] * kappa) * over / jnp.where(gamma_e > 0, gamma_e, 1.0),
                      0.0)
    A_p = B - 3 / jnp.trace(jnp.linalg.inv(B)) * I3                               # (9)
    Bdot = Lp @ B + B @ Lp.T - Gamma * A_p
    D_d = phi / J_se * G / 2 * Gamma * jnp.trace(A_p)                             # (14)
    X = a2 / jnp.sqrt(jnp.maximum(eps, P["eps_v_floor"])) * jnp.maximum(phi - phi_c, 0.0)   # (28)
    comp = jnp.maximum(-trD, 0.0)
    phi_rate = (jnp.exp(-P["a1"] * phi / (phi_J - phi)) * comp - X / (G * k_s + X * p) * D_d
                + Gamma * (a3 + a4 * comp) * eps * jnp.maximum(phi_c - phi, 0.0))
    dJ = J_se * (trD + phi_rate)                                                  # (6)
    return jnp.array([dJ, Bdot[0, 0], Bdot[1, 1], Bdot[2, 2], Bdot[0, 1], Bdot[0, 2], Bdot[1, 2], phi * phi_rate])


def _shear(rate):
    return jnp.zeros((3, 3)).at[0, 1].set(rate)


def fig4_phases(phase=10.0, ramp_strain=0.5):
    """Fig. 4's steps as (duration, L(t)): -g0, 0, a linear ramp to g0, g0."""
    g0 = hw.G0
    dt = ramp_strain / g0
    return [(phase, lambda t: _shear(-g0)), (phase, lambda t: _shear(0.0)),
            (dt, lambda t: _shear(g0 * (t - 2 * phase) / dt)), (phase, lambda t: _shear(g0))]


def path_function(phases, samples, rtol, atol, max_steps=200_000, forward=False):
    """A jit-able function a -> p/p0 at the outputs over ``phases`` from Table 5 mirrored, with
    ``samples`` output points shared by duration as symgran shares them; and the output times.
    ``forward``: differentiable by ``jacfwd`` (diffrax's ForwardMode), else by reverse mode."""
    total = sum(d for d, _ in phases)
    grids, t0 = [], 0.0
    for duration, _ in phases:
        n = max(2, int(round(samples * duration / total)))
        grids.append(t0 + duration * np.arange(1, n + 1) / n)
        t0 = float(grids[-1][-1])
    y0 = jnp.asarray(hw.TABLE5_MIRRORED)
    solver = diffrax.Kvaerno5()
    controller = diffrax.PIDController(rtol=rtol, atol=atol)
    adjoint = diffrax.ForwardMode() if forward else diffrax.RecursiveCheckpointAdjoint()

    def run(a):
        y, t_start = y0, 0.0
        outs = [y0[None]]
        for (duration, L_of), grid in zip(phases, grids):
            term = diffrax.ODETerm(lambda t, yy, args, L_of=L_of: rates(yy, L_of(t), args))
            sol = diffrax.diffeqsolve(term, solver, t0=t_start, t1=float(grid[-1]), dt0=1e-4, y0=y, args=a,
                                      saveat=diffrax.SaveAt(ts=jnp.asarray(grid)), stepsize_controller=controller,
                                      max_steps=max_steps, adjoint=adjoint)
            outs.append(sol.ys)
            y, t_start = sol.ys[-1], float(grid[-1])
        Y = jnp.concatenate(outs)
        p = jax.vmap(lambda yy: stress(yy)[1])(Y)
        return p / p[0]
    times = np.concatenate([np.zeros(1), *grids])
    return run, times


def min_p_ratio(run):
    """a -> min p/p0 (the discrete minimum over the outputs, as symgran's target takes it)."""
    return lambda a: jnp.min(run(a))
