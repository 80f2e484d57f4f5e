"""The paper's calibration numbers (Section 5.3, Tables 4 and 5) from generated code.

Every number is obtained by solving on generated functions: the inverse
relations (64), (65), (69) and (63) are root solves of the generated laws and
outputs, the steady state is a root of the generated rhs.  Nothing here is a
typed copy of (45), (49), (64) or (65).  The data of (66) and the printed p/G_s
of (68) are inputs (see ERRATA for (68)).
"""
from __future__ import annotations

import numpy as np

from .runtime.model import Model

__all__ = ["DEM_DATA", "calibrate", "table5_state", "simple_shear_L"]

#: (66): steady simple shear in the DEM simulation, and (68) as printed.
DEM_DATA = {"phi_c": 0.60, "I": 0.0003, "mu": 0.40, "p_over_Gs": 9.8437e-3}

#: Table 5 as printed (steady state at L = +gamma_dot0).
TABLE5 = {"gamma_dot0": 0.758618, "b11_minus_1": 7.09029e-5, "b22_minus_1": -1.41803e-5, "b12": 6.52235e-3}
EPS_V0_PRINTED = 6.1147e-3  # Table 4, initial condition


def simple_shear_L(rate):
    L = np.zeros(9)
    L[1] = rate  # L = rate e1 (x) e2, row-major L12
    return L


def _state(eps_v, phi_s, b11=1.0, b22=1.0, b12=0.0):
    b33 = 1.0 / (b11 * b22 - b12 ** 2)
    return np.array([1.0 - eps_v, b11, b22, b33, b12, 0.0, 0.0, phi_s])


def table5_state(mirror=False, eps_v=EPS_V0_PRINTED, phi_s=0.6):
    """Table 5 state, J_se = 1 - eps_v(0), b33 = 1/(b11 b22 - b12^2); ``mirror``: b12 < 0."""
    b12 = -TABLE5["b12"] if mirror else TABLE5["b12"]
    return _state(eps_v, phi_s, 1 + TABLE5["b11_minus_1"], 1 + TABLE5["b22_minus_1"], b12)


def _brentq(fn, lo, hi, what):
    from scipy import optimize  # here, not at module level: scipy.optimize costs 0.3 s of import
    try:
        return optimize.brentq(fn, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
    except ValueError as exc:
        raise RuntimeError(f"calibration of {what} failed: no sign change in [{lo}, {hi}]") from exc


def calibrate(model: Model | None = None, data=DEM_DATA) -> dict:
    m = model or Model("granular")
    P = m.parameters()
    idx = {n: i for i, n in enumerate(m.parameter_names)}
    phi_J = P[idx["phi_J"]]
    phi_c, I_dem, mu_dem = data["phi_c"], data["I"], data["mu"]

    # mu1 = mu(I* = 0), mu2 = mu(I* -> infinity) of the generated law (42)
    mu1 = float(m.law("mu_of_I_star", 0.0, p=P))
    mu2 = float(m.law("mu_of_I_star", np.inf, p=P))

    # (64): the I0 for which the generated mu(I*) equals the DEM mu, I* by (40)
    I_star = I_dem * phi_J / (phi_J - phi_c)

    def mu_minus(I0):
        q = P.copy()
        q[idx["I0"]] = I0
        return float(m.law("mu_of_I_star", I_star, p=q)) - mu_dem

    I0 = _brentq(mu_minus, 1e-12, 1e3, "I0 (64)")

    # (65): the a_c for which the generated phi_c(I) equals the DEM phi_c
    def phic_minus(a_c):
        q = P.copy()
        q[idx["a_c"]] = a_c
        return float(m.law("phi_c_of_I", I_dem, p=q)) - phi_c

    a_c = _brentq(phic_minus, 0.0, 1e6, "a_c (65)")

    # (69): the eps_v at which the generated pressure equals the printed p of (68)
    p_target = data["p_over_Gs"] * P[idx["G_s"]]

    def p_minus(eps):
        x = _state(eps, phi_c)
        return float(m.outputs(x, np.zeros(9), P)["p"]) - p_target

    eps_v0 = _brentq(p_minus, 0.0, 0.5, "eps_v (69)")
    # The paper uses eps_v(0) as printed, to 5 significant digits, in every later
    # step; Table 5 is reproduced to its digits only with that value (ERRATA).
    eps_used = float(f"{eps_v0:.4e}")

    # (63): the shear rate at which the generated inertial number equals the DEM I
    def I_minus(rate):
        return float(m.outputs(_state(eps_used, phi_c), simple_shear_L(rate), P)["I"]) - I_dem

    gamma_dot0 = _brentq(I_minus, 1e-9, 1e6, "gamma_dot0 (63)")

    # gamma_m of (48)-(49) from the generated law, at the DEM mu
    gamma_m = float(m.law("gamma_m_of", mu_dem, eps_used, p=P))

    # Steady state of (9) under simple shear with T12 = mu p at mu = 0.40 (47),
    # (66): the paper's Table 5.  Gamma is the unknown rate of that steady
    # state (46), so the generated inelastic B-rate is rescaled to Gamma_free:
    # f_el + (Gamma_free/Gamma) f_inel = 0, with T12 - mu p = 0 from the
    # generated stress.  (The model's own Gamma (32) gives a steady state off by
    # a relative 1e-5 through kappa_m's small-strain form (51); see ERRATA.)
    L0 = simple_shear_L(gamma_dot0)
    iT12 = m.stress_names.index("T12")
    iGamma = m.output_names.index("Gamma")
    ip = m.output_names.index("p")

    def b_residual(z):
        x = _state(eps_used, phi_c, 1 + z[0], 1 + z[1], z[2])
        el, inel = m.numpy.rate_parts(x, L0, P)
        out = m.numpy.outputs(x, L0, P)
        scale = np.exp(z[3]) / out[iGamma]
        f = el + scale * inel
        T = m.numpy.stress(x, P)
        return np.array([f[1], f[2], f[4], (T[iT12] - mu_dem * out[ip]) / out[ip]]) / gamma_dot0 * [1, 1, 1, 1e-2]

    from scipy import optimize
    z0 = np.array([1e-4, -1e-5, 5e-3, np.log(gamma_dot0 / 5e-3)])
    sol = optimize.root(b_residual, z0, method="hybr", options={"xtol": 1e-13})
    if not sol.success:
        raise RuntimeError(f"calibration of the steady Be_bar failed: {sol.message}")
    b11m1, b22m1, b12 = (float(v) for v in sol.x[:3])

    out = {
        "mu1": mu1, "mu2": mu2, "I0": I0, "a_c": a_c, "p_over_Gs": data["p_over_Gs"], "eps_v0": eps_v0,
        "gamma_dot0": gamma_dot0, "gamma_m": gamma_m, "b11_minus_1": b11m1, "b22_minus_1": b22m1, "b12": b12,
    }
    out["table5_residual"] = table5_residual(m, P)
    out["exact_steady_state"] = exact_steady_state(m, P)
    return out


def table5_residual(m: Model, P) -> dict:
    """Generated rhs at the printed Table-5 state under L = gamma_dot0 e1(x)e2 (Table 4 params)."""
    f = m.rhs(table5_state(), simple_shear_L(TABLE5["gamma_dot0"]), P)
    return dict(zip(m.state_names, (float(v) for v in f)))


def exact_steady_state(m: Model, P) -> dict:
    """Exact steady state of the full model under L = gamma_dot0 e1(x)e2.

    Isochoric shear keeps phi_s/J_se and the rate keeps det Be_bar, so f = 0 is
    singular as posed: the J_se and b33 equations are replaced by
    det Be_bar = 1 and phi_s/J_se = its Table-5 value.  The phi_s equation
    (28) has its kink exactly at the root (phi_s = phi_c, where both Macaulay
    brackets switch); with Gamma > 0 it vanishes iff phi_s = phi_c, so the
    smooth equivalent phi_s - phi_c(x) = 0 is solved, phi_c from the generated
    outputs.  The full generated rhs at the root is reported as the residual.
    """
    x0 = table5_state()
    ratio = x0[7] / x0[0]
    L0 = simple_shear_L(TABLE5["gamma_dot0"])
    scale = np.array([1.0, 1e-2, 1e-2, 1e-2, 1e-2, 1e-2, 1e-2, 1.0])

    def residual(z):
        x = x0 + z * scale
        f = m.numpy.rhs(x, L0, P)
        B = np.array([[x[1], x[4], x[5]], [x[4], x[2], x[6]], [x[5], x[6], x[3]]])
        r = f / TABLE5["gamma_dot0"]
        r[0] = x[7] / x[0] - ratio
        r[3] = np.linalg.det(B) - 1
        r[7] = x[7] - m.numpy.outputs(x, L0, P)[m.output_names.index("phi_c")]
        return r

    from scipy import optimize
    sol = optimize.root(residual, np.zeros(8), method="hybr", options={"xtol": 1e-12})
    if not sol.success:
        raise RuntimeError(f"exact steady state: root solve failed: {sol.message}")
    x = x0 + sol.x * scale
    outs = m.outputs(x, L0, P)
    res = {n: float(v) for n, v in zip(m.state_names, x)}
    res.update({"b11_minus_1": res["b11"] - 1, "b22_minus_1": res["b22"] - 1, "eps_v": float(outs["eps_v"]),
                "phi_c": float(outs["phi_c"]), "mu": float(outs["mu"]),
                "max_abs_rhs": float(np.max(np.abs(m.rhs(x, L0, P))))})
    return res
