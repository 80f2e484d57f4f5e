"""The model written by hand, the way a user without symgran would: the benchmark's comparator.

3x3 numpy matrices and the tensor laws of the paper -- (4), (6), (7), (9), (13)/(20),
(14), (18), (19), (23), (26), (28), (31)-(33), (40)-(42), (48)-(51) -- with D_d from
(14) (the ERRATA's correction of (30)), integrated by scipy's ``solve_ivp`` Radau
with its finite-difference Jacobian.  Constant normal stresses (Fig. 5) are held
by a Newton solve (scipy ``fsolve``) for D11, D22, D33 inside the right-hand
side.  Nothing here is imported by symgran; it exists to be timed against it,
and its agreement with the generated code is itself a check of the derivation.
"""
from __future__ import annotations

import csv
import math
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

TABLE4 = dict(rho_sz=2550.0, G_s=1.0e4, nu_s=1 / 3, C=0.9, d=1.0e-4, I0=0.01285, zeta1_deg=18.9, zeta2_deg=29.0,
              phi_J=0.64, a_c=0.2161, b_c=0.20, kappa_c=1.0e-5, a1=0.02, a2=60.0, a3=40.0, a4=300.0,
              eps_v_floor=1.0e-8)
I3 = np.eye(3)


class Counter:
    """Counts rhs calls; raises once a wall-time budget (s) is spent, so a stalled solve is reported."""

    def __init__(self, budget=None):
        self.calls = 0
        self.deadline = None if budget is None else time.perf_counter() + budget
        self.budget = budget

    def tick(self):
        self.calls += 1
        if self.deadline is not None and time.perf_counter() > self.deadline:
            raise RuntimeError(f"did not finish within {self.budget:g} s ({self.calls} rhs calls)")


def unpack(y):
    J_se, b11, b22, b33, b12, b13, b23, phi = y[:8]
    B = np.array([[b11, b12, b13], [b12, b22, b23], [b13, b23, b33]])
    return J_se, B, phi


def stress(y, P):
    """(13)/(20) with rho = rho_sz phi_s / J_se in both branches (ERRATA)."""
    J_se, B, phi = unpack(y)
    k_s = 2 * (1 + P["nu_s"]) / (3 * (1 - 2 * P["nu_s"]))
    eps = max(1.0 - J_se, 0.0)
    p = P["G_s"] * k_s * phi * eps / (1 - eps)
    Bdev = B - np.trace(B) / 3 * I3
    return -p * I3 + phi / J_se * P["G_s"] * Bdev, p


def rates(y, L, P):
    """dy/dt for y = [J_se, b11, b22, b33, b12, b13, b23, phi_s] under the velocity gradient L (3x3)."""
    J_se, B, phi = unpack(y)
    G, phi_J = P["G_s"], P["phi_J"]
    k_s = 2 * (1 + P["nu_s"]) / (3 * (1 - 2 * P["nu_s"]))
    D = 0.5 * (L + L.T)
    trD = np.trace(D)
    Dp = D - trD / 3 * I3
    Lp = L - np.trace(L) / 3 * I3
    eps = max(1.0 - J_se, 0.0)
    T, p = stress(y, P)
    rho = P["rho_sz"] * phi / J_se
    # inertial number (23), mu (40)-(42), phi_c (26)
    nDp = math.sqrt(np.sum(Dp * Dp))
    q = math.sqrt(2) * nDp * P["d"]
    s = math.sqrt(p / rho) if p > 0 else 0.0
    I = 0.0 if q == 0 else (math.inf if s == 0 else q / s)
    mu1, mu2 = math.tan(math.radians(P["zeta1_deg"])), math.tan(math.radians(P["zeta2_deg"]))
    I_star = phi_J / (phi_J - phi) * I
    mu = mu1 if I_star == 0 else (mu2 if math.isinf(I_star) else mu1 + (mu2 - mu1) / (1 + P["I0"] / I_star))
    phi_c = phi_J if I == 0 else (0.0 if math.isinf(I) else phi_J / (1 + P["a_c"] / phi_J * I ** P["b_c"]))
    # kappa (48)-(51)
    m = (mu * k_s * eps) ** 3
    if m > 0:
        root = (108 * m + 8 * m ** 3 + 12 * m * math.sqrt(81 + 12 * m ** 2)) ** (1 / 3)
        gamma_m = m / 3 + root / 6 + 2 * m ** 2 / (3 * root)
    else:
        gamma_m = 0.0
    kappa = max(math.sqrt(3) * gamma_m / 2, P["kappa_c"])
    # Gamma (31)-(33)
    eps_dot = math.sqrt(2 / 3) * nDp
    Bdev = B - np.trace(B) / 3 * I3
    gamma_e = math.sqrt(1.5) * math.sqrt(np.sum(Bdev * Bdev)) / 2
    Gamma = 0.0 if gamma_e == 0 else 3 * eps_dot / (2 * P["C"] * kappa) * max(gamma_e - (1 - P["C"]) * kappa, 0) / gamma_e
    # (9)
    A_p = B - 3 / np.trace(np.linalg.inv(B)) * I3
    Bdot = Lp @ B + B @ Lp.T - Gamma * A_p
    # (14): D_d = -rho dSigma/dB . Bdot_inelastic
    D_d = phi / J_se * G / 2 * Gamma * np.trace(A_p)
    # (28)
    X = P["a2"] / math.sqrt(max(eps, P["eps_v_floor"])) * max(phi - phi_c, 0.0)
    comp = max(-trD, 0.0)
    phi_rate = (math.exp(-P["a1"] * phi / (phi_J - phi)) * comp - X / (G * k_s + X * p) * D_d
                + Gamma * (P["a3"] + P["a4"] * comp) * eps * max(phi_c - phi, 0.0))
    dJ = J_se * (trD + phi_rate)                                                  # (6)
    return np.array([dJ, Bdot[0, 0], Bdot[1, 1], Bdot[2, 2], Bdot[0, 1], Bdot[0, 2], Bdot[1, 2], phi * phi_rate])


def shear(rate):
    L = np.zeros((3, 3))
    L[0, 1] = rate
    return L


def _integrate(fun, t_span, y0, t_eval, rtol, atol, counter):
    def wrapped(t, y):
        counter.tick()
        return fun(t, y)
    sol = solve_ivp(wrapped, t_span, y0, method="Radau", t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"Radau failed at t = {sol.t[-1] if len(sol.t) else t_span[0]}: {sol.message}")
    return sol.y.T


def run_phases(y0, phases, P, samples, rtol, atol, counter, extra=None):
    """phases: list of (duration, L(t) -> 3x3); ``samples`` output points shared by duration, as symgran does."""
    t0, y = 0.0, np.asarray(y0, dtype=float)
    T_all, Y_all = [np.array([0.0])], [y[None]]
    total = sum(d for d, _ in phases)
    for duration, L_of in phases:
        n = max(2, int(round(samples * duration / total)))
        grid = t0 + duration * np.arange(1, n + 1) / n
        fun = (lambda t, yy, L_of=L_of: rates(yy, L_of(t), P)) if extra is None else \
            (lambda t, yy, L_of=L_of: extra(t, yy, L_of, P))
        Y = _integrate(fun, (t0, grid[-1]), y, grid, rtol, atol, counter)
        T_all.append(grid)
        Y_all.append(Y)
        t0, y = grid[-1], Y[-1]
    return np.concatenate(T_all), np.concatenate(Y_all)


def held_normal_rates(t, y, L_of, P, state={"u": np.zeros(3)}):
    """Fig. 5: D11, D22, D33 such that the normal stresses do not change (Newton inside the rhs)."""
    Lp = L_of(t)
    T0 = stress(y, P)[0]
    delta = 1e-7

    def residual(u):
        L = Lp + np.diag(u)
        f = rates(y, L, P)
        T1 = stress(y + delta * f, P)[0]
        return np.diag(T1 - T0) / delta / max(abs(T0[0, 0]), 1e-30)

    u, info, ier, msg = fsolve(residual, state["u"], full_output=True, xtol=1e-12)
    state["u"] = u
    return rates(y, Lp + np.diag(u), P)


def write_csv(path, t, Y, P):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "J_se", "b11", "b22", "b33", "b12", "b13", "b23", "phi_s", "p", "T12"])
        for tk, yk in zip(t, Y):
            T, p = stress(yk, P)
            w.writerow([repr(float(v)) for v in (tk, *yk[:8], p, T[0, 1])])


# -- the paper's examples, written out as a user would ----------------------------------------------

G0 = 0.758618
TABLE5_MIRRORED = np.array([1 - 6.1147e-3, 1 + 7.09029e-5, 1 - 1.41803e-5, 0.0, -6.52235e-3, 0.0, 0.0, 0.6])
TABLE5_MIRRORED[3] = 1 / (TABLE5_MIRRORED[1] * TABLE5_MIRRORED[2] - TABLE5_MIRRORED[4] ** 2)
TABLE5 = TABLE5_MIRRORED.copy()
TABLE5[4] = -TABLE5[4]


def fig1(P, n, rtol, atol, counter, a1=0.02):
    P = dict(P, a1=a1)

    def L_of(t):
        J = 1 + 0.1 * (math.cos(math.pi * t) - 1)
        return (-0.1 * math.pi * math.sin(math.pi * t) / J / 3) * I3

    return run_phases([1.0, 1, 1, 1, 0, 0, 0, 0.6], [(1.0, L_of), (1.0, L_of)], P, n, rtol, atol, counter)


def fig3(P, n, rtol, atol, counter):
    phases = [(10.0, lambda t, r=r: shear(r)) for r in (-G0, 0.0, G0, G0 / 2, G0)]
    return run_phases(TABLE5_MIRRORED, phases, P, n, rtol, atol, counter)


def _reversal(ramp_strain):
    dt = ramp_strain / G0
    return [(10.0, lambda t: shear(-G0)), (10.0, lambda t: shear(0.0)),
            (dt, lambda t: shear(G0 * (t - 20.0) / dt)), (10.0, lambda t: shear(G0))]


def fig4(P, n, rtol, atol, counter):
    return run_phases(TABLE5_MIRRORED, _reversal(0.5), P, n, rtol, atol, counter)


def fig5(P, n, rtol, atol, counter):
    return run_phases(TABLE5_MIRRORED, _reversal(0.75), P, n, rtol, atol, counter, extra=held_normal_rates)


def fig6(P, n, rtol, atol, counter, H=0.05, rho_b_over_G=0.8e-4):
    P = dict(P, kappa_c=0.002)
    rho_b = rho_b_over_G * P["G_s"]

    def block(t, y):
        f = rates(y[:8], shear(y[9] / H), P)
        T, _ = stress(y[:8], P)
        return np.concatenate([f, [y[9], -T[0, 1] / rho_b]])

    y0 = np.concatenate([TABLE5, [0.0, G0 * H]])
    grid = np.arange(1, n + 1) / n
    Y = _integrate(block, (0.0, 1.0), y0, grid, rtol, atol, counter)
    return np.concatenate([[0.0], grid]), np.concatenate([y0[None], Y])


CASES = {"fig1": fig1, "fig3": fig3, "fig4": fig4, "fig5": fig5, "fig6": fig6}
