"""The steady flow down a slope, semi-analytically, from the generated functions (issue 17).

In steady flow every point of the layer is in steady simple shear: L = gamma_dot e1 (x) e2, the
model's rates f(x, L) = 0, with the stresses its depth sets.  At mass depth m (mass per area above
it), the weight above gives  -T22 = g cos(theta) m  and  T12 = g sin(theta) m.  Each depth's state
and shear rate are solved from the generated rhs and stress, then the heights follow from
dx2 = dm / rho and the velocity from dv = gamma_dot dx2, up from the bottom at rest.
"""
from __future__ import annotations

import numpy as np

from ..drivers.coupling import L_INDEX
from ..runtime.tensors import SYM_INDEX, adjugate, sym_components

__all__ = ["steady_centres", "steady_shear_residuals", "steady_shear_state", "steady_slope_profile", "steady_start"]

CONTINUATION = 8            # steps from the guess's stresses to the bottom's


def steady_shear_residuals(model, P, T22, T12):
    """(residuals, jacobian) of z = (x, log gamma_dot) for steady simple shear at stresses T22 and
    T12: the rates per unit of shear, the tensor's det - 1 and the stress misses (over the larger
    stress).  ``jacobian`` is from the generated rhs_jac and stress_jac: exact on either side of the
    kinks of (28) (phi_s = phi_c, D.I = 0) on which a steady state sits, which finite differences
    straddle."""
    k12, k22 = (list(model.stress_names).index(n) for n in ("T12", "T22"))
    scale = max(abs(T22), abs(T12), 1e-300)
    layout = model.layout

    def parts(z):
        x, rate = z[:-1], np.exp(np.clip(z[-1], -300.0, 300.0))     # log rate: LM may try far values
        L = np.zeros(9)
        L[L_INDEX["L12"]] = rate
        return x, rate, L

    def residuals(z):
        x, rate, L = parts(z)
        f = np.asarray(model.numpy.rhs(x, L, P)) / rate                  # per unit of shear
        T = np.asarray(model.numpy.stress(x, P))
        return np.concatenate([f, layout.det_defect(x), [(T[k22] - T22) / scale, (T[k12] - T12) / scale]])

    def jacobian(z):
        x, rate, L = parts(z)
        f, fx, fL = (np.asarray(a, dtype=float) for a in model.numpy.rhs_jac(x, L, P))
        Tx = np.asarray(model.numpy.stress_jac(x, P)[1], dtype=float)
        rows = np.zeros((len(f) + 3, len(z)))
        rows[:len(f), :-1] = fx / rate
        rows[:len(f), -1] = fL[:, L_INDEX["L12"]] - f / rate           # d(f / rate)/d(log rate)
        rows[len(f), :-1] = _det_gradient(layout, x)
        rows[len(f) + 1, :-1], rows[len(f) + 2, :-1] = Tx[k22] / scale, Tx[k12] / scale
        return rows
    return residuals, jacobian


def steady_shear_state(model, P, T22, T12, x_guess, rate_guess):
    """(x, gamma_dot): the model's state in steady simple shear at rate gamma_dot > 0 with stresses
    T22 and T12, by least squares on ``steady_shear_residuals``: Levenberg-Marquardt from the guess
    on finite differences, and where that stalls beside a kink (at G_s = 1e7 Pa, near 1e-8), from
    there on the generated Jacobians; every residual at the solution must be below 1e-8."""
    from scipy.optimize import least_squares
    residuals, jacobian = steady_shear_residuals(model, P, T22, T12)
    z0 = np.concatenate([np.asarray(x_guess, dtype=float), [np.log(rate_guess)]])
    z = least_squares(residuals, z0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000).x
    if not np.max(np.abs(residuals(z))) < 1e-8:
        z = least_squares(residuals, z, jac=jacobian, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                          max_nfev=20000).x
    worst = float(np.max(np.abs(residuals(z))))
    if not worst < 1e-8:
        raise ValueError(f"no steady simple shear found at T22 = {T22!r} Pa, T12 = {T12!r} Pa: the residuals "
                         f"stay at {worst:.3g}")
    return z[:-1], float(np.exp(z[-1]))


def _det_gradient(layout, x):
    """d(det - 1)/dx of the tensor state: det's derivative in B is cof(B) = adj(B)^T, and each
    off-diagonal component sits twice in B (zeros without a tensor)."""
    out = np.zeros(len(x))
    if layout.tensor_slice is not None:
        cof = adjugate(layout.tensor_matrices(x)).T
        out[layout.tensor_slice] = sym_components(cof) * [1.0 if i == j else 2.0 for i, j in SYM_INDEX]
    return out


def steady_slope_profile(model, P, slope_deg, gravity, mass, depths, x_guess, rate_guess, points=400):
    """The steady profile of a layer of ``mass`` per area on a slope, at the mass depths ``depths``
    (from the top): a dict of ``y`` (height above the bottom), ``v``, ``gamma_dot`` and each state.
    ``x_guess`` and ``rate_guess``: a state in steady simple shear and its rate (at any pressure).

    The states are solved on ``points`` depths from the shallowest of ``depths`` to the bottom,
    graded towards the top, where the pressure vanishes; the heights and velocities are integrated by the trapezoidal rule
    in m, up from the bottom, where v = 0."""
    theta = np.radians(slope_deg)
    top = float(np.min(depths))             # above it the pressure goes to 0; no height below it needs it
    grid = top + (mass - top) * np.linspace(0.0, 1.0, points + 1) ** 2   # finer near the top
    grid = np.unique(np.concatenate([grid, np.asarray(depths, dtype=float)]))
    X, rates = [], []
    x, rate = np.asarray(x_guess, dtype=float), float(rate_guess)
    # to the bottom's T22 from the guess's own, in steps, at the slope's stress ratio: a guess at another
    # pressure is outside Levenberg-Marquardt's reach (the guess: a state in steady shear)
    T22_guess = float(np.asarray(model.numpy.stress(x, P))[list(model.stress_names).index("T22")])
    for s in np.linspace(0.0, 1.0, CONTINUATION + 1)[1:]:
        T22 = (1 - s) * T22_guess - s * gravity * np.cos(theta) * mass
        x, rate = steady_shear_state(model, P, T22, -np.tan(theta) * T22, x, rate)
    x_guess, rate_guess = x, rate
    for m in grid[::-1]:          # from the bottom up, each from the state below it, else from the guess
        T22, T12 = -gravity * np.cos(theta) * m, gravity * np.sin(theta) * m
        try:
            x, rate = steady_shear_state(model, P, T22, T12, x, rate)
        except ValueError:
            x, rate = steady_shear_state(model, P, T22, T12, x_guess, rate_guess)
        X.append(x)
        rates.append(rate)
    X, rates, m = np.array(X[::-1]), np.array(rates[::-1]), grid
    rho = np.asarray(model.numpy.density(X, P), dtype=float)
    # up from the bottom (m = mass): y(m) = integral of dm' / rho, v(m) = integral of gamma_dot dm' / rho
    # over m' from m to the bottom
    seg_y = np.diff(m) * 0.5 * (1 / rho[1:] + 1 / rho[:-1])
    seg_v = np.diff(m) * 0.5 * (rates[1:] / rho[1:] + rates[:-1] / rho[:-1])
    y = np.concatenate([np.cumsum(seg_y[::-1])[::-1], [0.0]])
    v = np.concatenate([np.cumsum(seg_v[::-1])[::-1], [0.0]])
    out = {"m": m, "y": y, "v": v, "gamma_dot": rates}
    out.update({name: X[:, k] for k, name in enumerate(model.state_names)})
    at = np.searchsorted(m, depths)
    return {k: np.asarray(a)[at] for k, a in out.items()}


def steady_start(model, P, layer, x_guess, rate_guess=1.0):
    """(X, v, dm): the layer's cells in the steady profile of a slope of
    ``layer.start["steady_slope_deg"]``, its node velocities and the cells' masses per area, for
    ``run_layer``'s ``start_profile``: each cell's state at its centre, the nodes at their own mass
    depths, the top node half the top cell's steady shear above its centre.  The cells' masses are
    equal, those of a layer of x_guess's density, and the layer is run with them (with the masses
    of its cells' own densities it would start off the profile: they differ by up to 3 % at Table
    4's constants).  ``x_guess``: a state in steady simple shear (at any pressure), e.g. the
    model's, its rate found from ``rate_guess``."""
    x_guess, rate = _at_its_own_stresses(model, P, x_guess, rate_guess)
    n = layer.cells
    dm = float(model.numpy.density(x_guess, P)) * layer.height / n
    centres, nodes = (np.arange(n)[::-1] + 0.5) * dm, np.arange(1, n)[::-1] * dm
    prof = steady_slope_profile(model, P, layer.start["steady_slope_deg"], layer.gravity, n * dm,
                                np.concatenate([centres, nodes]), x_guess, rate, points=max(150, 4 * n))
    X = np.column_stack([prof[name][:n] for name in model.state_names])
    rho_top = float(model.numpy.density(X[-1], P))
    top = prof["v"][n - 1] + prof["gamma_dot"][n - 1] * 0.5 * dm / rho_top
    return X, np.concatenate([[0.0], prof["v"][n:], [top]]), np.full(n, dm)


def steady_centres(model, P, result, x_guess, rate_guess=1.0):
    """The steady flow of ``result``'s layer on its own slope, at its cells' centres: {"y", "v", ...}
    (``steady_slope_profile``), the cells' masses read from the result's first profile (rho dy).
    ``x_guess``: a state in steady simple shear (at any pressure), e.g. the model's; ValueError
    where no steady shear is found (e.g. a slope below the material's least stress ratio)."""
    layer = result.layer
    x_guess, rate = _at_its_own_stresses(model, P, x_guess, rate_guess)
    X = np.column_stack([result.profiles[name][0] for name in model.state_names])
    dm = np.asarray(model.numpy.density(X, P), dtype=float).reshape(-1) * result.profiles["dy"][0]
    depth = dm / 2 + np.concatenate([np.cumsum(dm[::-1])[::-1][1:], [0.0]])
    return steady_slope_profile(model, P, layer.slope_deg, layer.gravity, dm.sum(), depth, x_guess, rate,
                                points=max(150, 4 * layer.cells))


def _at_its_own_stresses(model, P, x_guess, rate_guess):
    """(x, gamma_dot): the steady simple shear at x_guess's own T22 and T12, from x_guess and rate_guess."""
    k12, k22 = (list(model.stress_names).index(n) for n in ("T12", "T22"))
    T = np.asarray(model.numpy.stress(x_guess, P))
    return steady_shear_state(model, P, T[k22], T[k12], x_guess, rate_guess)
