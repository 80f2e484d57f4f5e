"""Following a held pressure through a near-fold in arc length, and locating a fold.

With one freed rate along I/3 (a held pressure, or any one held quantity whose free direction is
isotropic), the held condition on a branch is affine in c = -D.I (``rates.py``):

    a(t, x) + b(t, x) c = 0,   a = g.f0 - target',   b = g.f1,

with g = d(held)/dx, f0 = f(x, L at c = 0) and f1 the branch's slope of f in c.  So c = -a/b,
and dx/dt = f0 + c f1.  Where the margin b goes to zero the freed rate diverges and IDAS's steps
shrink until it gives up, whether or not the state gets through.  In the parameter tau with
dt/dtau = b,

    dt/dtau = b,   dx/dtau = b f0 - a f1,

the system is regular through b = 0: t(tau) reaches its largest value where b crosses zero (a
fold: beyond that t no velocity gradient satisfies the held quantity), or b turns back up and
the state gets through (IDAS then takes over again).  The fold time is located by the ODE
solver's event location, to the integration tolerance.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .rates import I3, branch_slope

__all__ = ["FoldOutcome", "applies", "follow"]


def applies(fd, sigma) -> bool:
    """True for one held quantity freeing an isotropic rate, on a branch: the affine case above."""
    if sigma is None or len(fd.names) != 1:
        return False
    E = fd.E[0]
    return bool(np.allclose(E - (E[0] + E[4] + E[8]) / 3.0 * I3, 0.0) and abs(E[0] + E[4] + E[8]) > 0)


@dataclass
class FoldOutcome:
    """What the arc-length follower reached: rows at the output times it passed (``t``, ``x`` full
    states, ``L``), and why it stopped: ``end`` (the last output time), ``branch`` (c = 0: the
    run goes on on the other branch), ``fold`` (the margin crossed zero at ``t_stop``) or
    ``failed`` (the follower itself failed: ``message``)."""

    t: np.ndarray
    x: np.ndarray
    L: np.ndarray
    reason: str
    t_stop: float
    x_stop: np.ndarray
    c_stop: float
    u_stop: float
    message: str = ""


def follow(model, P, fd, Lp_fun, target_fun, sigma, t0, x0, outputs, rtol=1e-10, atol=1e-13):
    """Integrate the affine held condition in tau from (t0, x0) over the output times ``outputs``.

    ``x0``: the model's states, J, gamma.  ``Lp_fun(t)``: the prescribed L (9); ``target_fun(t)``:
    (target, its rate).  Returns a :class:`FoldOutcome`."""
    kern = model.kernels()
    n = model.n_x
    w = fd.weights[0]

    def parts(t, y):
        x = y[:n]
        L0, f0, f1 = branch_slope(kern, x, np.asarray(Lp_fun(t), dtype=float).ravel(), P, sigma)
        f0, f1 = f0.ravel(), f1.ravel()
        g = w @ np.asarray(kern.stress_jac(x, P)[1], dtype=float).reshape(-1, n)
        rate = float(np.asarray(target_fun(t)[1], dtype=float).ravel()[0])
        return L0, f0, f1, float(g @ f0) - rate, float(g @ f1)

    t_last = float(outputs[-1])
    _, _, _, _, b0 = parts(t0, x0)
    orient = 1.0 if b0 >= 0 else -1.0

    def rhs(tau, y):
        t, x = y[0], y[1:]
        L0, f0, f1, a, b = parts(t, x)
        b, a = orient * b, orient * a
        # J' = J tr L = -J c and gamma' = L12 (an isotropic freed rate leaves L12), times dt/dtau = b
        return np.concatenate([[b], b * f0 - a * f1, [x[n] * a, b * L0[1]]])

    def fold(tau, y):
        return parts(y[0], y[1:])[4]

    def branch(tau, y):
        return parts(y[0], y[1:])[3]

    def end(tau, y):
        return y[0] - t_last

    for e in (fold, branch, end):
        e.terminal = True
    # tau's scale: dt/dtau = |b| at the start, so the span below covers the outputs many times over
    span = 1e3 * (t_last - t0) / max(abs(b0), 1e-300)
    sol = solve_ivp(rhs, (0.0, span), np.concatenate([[t0], x0]), method="LSODA", rtol=rtol, atol=atol,
                    events=(fold, branch, end), dense_output=True)
    if sol.status < 0:
        return FoldOutcome(np.zeros(0), np.zeros((0, x0.size)), np.zeros((0, 9)), "failed", t0, x0, np.nan,
                           np.nan, sol.message)
    t_path = sol.y[0]
    reached = [t for t in outputs if t <= t_path[-1] + 1e-12 * max(1.0, abs(t_last))]
    rows, Ls = [], []
    for t in reached:
        j = int(np.searchsorted(t_path, t))          # t increases with tau up to the fold
        lo, hi = sol.t[max(j - 1, 0)], sol.t[min(j, len(sol.t) - 1)]
        tau = hi if abs(t_path[min(j, len(sol.t) - 1)] - t) == 0 or lo == hi else \
            brentq(lambda s: sol.sol(s)[0] - t, lo, hi, xtol=1e-16, rtol=4 * np.finfo(float).eps)
        y = sol.sol(tau)
        L0, _, _, a, b = parts(t, y[1:])
        rows.append(y[1:])
        Ls.append(L0 + a / b / 3.0 * I3)                # L at c = -a/b
    y_stop = sol.y[:, -1]
    L0, _, _, a, b = parts(y_stop[0], y_stop[1:])
    reason = "fold" if len(sol.t_events[0]) else "branch" if len(sol.t_events[1]) else "end"
    c_stop = -a / b if b != 0 else np.inf
    Lp = np.asarray(Lp_fun(y_stop[0]), dtype=float).ravel()
    u_stop = (-c_stop - (Lp[0] + Lp[4] + Lp[8])) / float(fd.E[0][0] + fd.E[0][4] + fd.E[0][8])
    return FoldOutcome(np.array(reached), np.array(rows).reshape(-1, x0.size), np.array(Ls).reshape(-1, 9),
                       reason, float(y_stop[0]), y_stop[1:], float(c_stop), float(u_stop))
