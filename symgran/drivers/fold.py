"""Following held quantities through a near-fold in arc length, and locating a fold.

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

Several freed rates, one of them isotropic (held T11, T22, T33).  The k held rows are
A(v) + c B(v) = 0 in c and the other rates v (``rates._projected_root``).  With a fixed unit
vector n, a = n.A and b = n.B, a root has c = -a/b and R = Q^T (b A - a B) = 0 (Q spans n's
complement: k - 1 rows in the k - 1 rates v).  Besides b -> 0, the roots can now also end at a
finite c, where two of them merge: there R_v is singular.  Carrying v as a state,

    dt/dtau = b det R_v,   dx/dtau = det R_v (b f0 - a f1),
    dv/dtau = -adj(R_v) (b R_t + R_x (b f0 - a f1)) - decay det R_v adj(R_v) R,

(the last term holds R at zero; adj(R_v) R_v = det R_v I) is regular through both, and the margin
is b det R_v.  For k = 1 there is no v, det R_v = 1, and this is the system above.  R_t, R_x and
R_v are central differences of R, which is evaluated from the generated code.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..runtime.tensors import adjugate
from .rates import I3, _isotropic_split, branch_slope

__all__ = ["FoldOutcome", "applies", "follow"]

_DIFF = np.finfo(float).eps ** (1.0 / 5.0)     # fourth-order central differences' relative step
DRIFT_RATE = 100.0                              # R's decay, per duration of the followed outputs


def _split(fd):
    """(e, N): e moves L along I with tr(E^T e) = 1, N spans the other freed rates; None if none."""
    if len(fd.names) == 1:
        E = fd.E[0]
        w = E[0] + E[4] + E[8]
        if not (np.allclose(E - w / 3.0 * I3, 0.0) and abs(w) > 0):
            return None
        return np.array([1.0 / w]), np.zeros((1, 0))
    return _isotropic_split(fd)


def applies(fd, sigma) -> bool:
    """True on a branch when the freed rates include an isotropic one: the affine case above."""
    return sigma is not None and _split(fd) is not None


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
    u_stop: np.ndarray          # the freed rates where it stopped (k; nan at a fold where c diverges)
    message: str = ""
    merge: bool = False         # a fold where two roots merge (det R_v -> 0), not where c diverges (b -> 0)


def follow(model, P, fd, Lp_fun, target_fun, sigma, t0, x0, outputs, rtol=1e-10, atol=1e-13, u0=None):
    """Integrate the affine held condition in tau from (t0, x0) over the output times ``outputs``.

    ``x0``: the model's states, J, gamma.  ``Lp_fun(t)``: the prescribed L (9); ``target_fun(t)``:
    (targets, their rates).  ``u0``: the freed rates at the start (with several freed rates, the
    non-isotropic ones start there).  Returns a :class:`FoldOutcome`."""
    from scipy.integrate import solve_ivp      # here: importing scipy.integrate costs 0.6 s, rarely needed
    from scipy.optimize import brentq
    kern = model.kernels()
    n = model.n_x
    k = len(fd.names)
    e, N = _split(fd)
    m = k - 1
    base = np.zeros(k) if u0 is None else np.asarray(u0, dtype=float).reshape(k)
    duration = float(outputs[-1]) - float(t0)

    def rows(t, x, v):
        """(L0, f0, f1, A, B) at (t, x) with the other freed rates v."""
        Lp = np.asarray(Lp_fun(t), dtype=float).ravel()
        L0, f0, f1 = branch_slope(kern, x, Lp + fd.E.T @ (base + N @ v), P, sigma)
        f0, f1 = f0.ravel(), f1.ravel()
        g = fd.weights @ np.asarray(kern.stress_jac(x, P)[1], dtype=float).reshape(-1, n)
        rate = np.asarray(target_fun(t)[1], dtype=float).ravel()
        return L0, f0, f1, g @ f0 - rate, g @ f1

    _, _, _, A0, B0 = rows(t0, x0[:n], np.zeros(m))
    nv = np.ones(1) if k == 1 else (A0 if np.linalg.norm(A0) > 0 else B0) / np.linalg.norm(
        A0 if np.linalg.norm(A0) > 0 else B0)
    Q = np.linalg.qr(np.column_stack([nv, np.eye(k)]))[0][:, 1:k]            # n's complement (k, k - 1)

    def residual(t, x, v):
        L0, f0, f1, A, B = rows(t, x, v)
        a, b = float(nv @ A), float(nv @ B)
        return Q.T @ (b * A - a * B), a, b, L0, f0, f1

    def central(fun, z, scale):
        """Fourth-order central differences of fun (vector-valued) in each entry of z: truncation
        and round-off both near eps^(4/5), so that the noise in the rates stays below rtol."""
        cols = []
        for j in range(len(z)):
            h = _DIFF * max(abs(z[j]), scale[j])
            at = []
            for step in (2 * h, h, -h, -2 * h):
                zs = z.copy()
                zs[j] += step
                at.append(fun(zs))
            cols.append((-at[0] + 8 * at[1] - 8 * at[2] + at[3]) / (12 * h))
        return np.column_stack(cols) if cols else np.zeros((m, 0))

    # the differences' scales: the rates in L (prescribed and freed), the states, the duration
    rate_scale = max(float(np.max(np.abs(np.asarray(Lp_fun(t0), dtype=float)))), float(np.max(np.abs(base))), 1e-12)
    x_scale = np.maximum(np.abs(x0[:n]), 1e-8)

    def parts(t, y):
        """(L0, f0, f1, a, b, det R_v, (dv/dtau along the flow, the drift term)) at (t, y)."""
        x, v = y[:n + 2], y[n + 2:]
        R, a, b, L0, f0, f1 = residual(t, x[:n], v)
        if m == 0:
            return L0, f0, f1, a, b, 1.0, (np.zeros(0), np.zeros(0))
        R_v = central(lambda vv: residual(t, x[:n], vv)[0], v.copy(), np.full(m, rate_scale))
        R_x = central(lambda xx: residual(t, xx, v)[0], x[:n].copy(), x_scale)
        R_t = central(lambda tt: residual(tt[0], x[:n], v)[0], np.array([t]), np.array([max(duration, 1e-300)]))[:, 0]
        adj = adjugate(R_v)
        det = float(np.linalg.det(R_v))
        flow = b * f0 - a * f1
        return L0, f0, f1, a, b, det, (-adj @ (b * R_t + R_x @ flow), -decay * det * (adj @ R))

    decay = 0.0
    L0_0, _, _, a0, b0, det0, _ = parts(t0, np.concatenate([x0, np.zeros(m)]))
    margin0 = b0 * det0
    # tau in seconds at the start: dt/dtau = 1 there (the margin's size, 1e16 with three freed rates,
    # would otherwise set tau's scale), increasing
    orient = (1.0 if margin0 >= 0 else -1.0) / max(abs(margin0), 1e-300)
    if m:     # R decays at DRIFT_RATE per duration: dR/dt = -decay det^2 R / (b det) = -decay det / b R
        decay = DRIFT_RATE / max(duration, 1e-300) * abs(b0 / det0) * abs(orient) if det0 != 0 else 0.0

    def rhs(tau, y):
        t, xs = y[0], y[1:]
        L0, f0, f1, a, b, det, (dv, drift) = parts(t, xs)
        x = xs[:n + 2]
        flow = det * (b * f0 - a * f1)
        # J' = J tr L = -J c and gamma' = L12 (an isotropic freed rate leaves L12), times dt/dtau = b det;
        # tau runs so that t increases at the start (orient), and R decays along tau whatever its sense
        dy = orient * np.concatenate([[b * det], flow, [x[n] * a * det, b * det * L0[1]], dv])
        dy[n + 3:] += drift
        return dy

    def fold(tau, y):
        _, _, _, _, b, det, _ = parts(y[0], y[1:])
        return b * det

    def branch(tau, y):
        return parts(y[0], y[1:])[3]

    t_last = float(outputs[-1])

    def end(tau, y):
        return y[0] - t_last

    for ev in (fold, branch, end):
        ev.terminal = True
    span = 1e3 * (t_last - t0)          # dt/dtau = 1 at the start: many times the outputs' span
    y0 = np.concatenate([[t0], x0, np.zeros(m)])
    try:
        sol = solve_ivp(rhs, (0.0, span), y0, method="LSODA", rtol=rtol, atol=atol, events=(fold, branch, end),
                        dense_output=True)
    except (np.linalg.LinAlgError, ValueError) as exc:
        sol, failure = None, str(exc)
    else:
        failure = None if sol.status >= 0 else sol.message
    if failure is not None:
        return FoldOutcome(np.zeros(0), np.zeros((0, x0.size)), np.zeros((0, 9)), "failed", t0, x0, np.nan,
                           np.full(k, np.nan), failure)
    t_path = sol.y[0]
    reached = [t for t in outputs if t <= t_path[-1] + 1e-12 * max(1.0, abs(t_last))]
    out_rows, Ls = [], []
    for t in reached:
        j = int(np.searchsorted(t_path, t))          # t increases with tau up to the fold
        lo, hi = sol.t[max(j - 1, 0)], sol.t[min(j, len(sol.t) - 1)]
        tau = hi if abs(t_path[min(j, len(sol.t) - 1)] - t) == 0 or lo == hi else \
            brentq(lambda s: sol.sol(s)[0] - t, lo, hi, xtol=4 * np.finfo(float).eps * abs(hi),
                   rtol=4 * np.finfo(float).eps)
        y = sol.sol(tau)
        _, a, b, L0, _, _ = residual(t, y[1:n + 1], y[n + 3:])
        out_rows.append(y[1:n + 3])
        Ls.append(L0 + a / b / 3.0 * I3)                # L at c = -a/b
    y_stop = sol.y[:, -1]
    v = y_stop[n + 3:]
    _, a, b, L0, _, _ = residual(y_stop[0], y_stop[1:n + 1], v)
    reason = "fold" if len(sol.t_events[0]) else "branch" if len(sol.t_events[1]) else "end"
    det_stop = parts(y_stop[0], y_stop[1:])[5]
    merge = bool(m and abs(det_stop * b0) < abs(b * det0))     # which factor of the margin went to zero
    c_stop = -a / b if b != 0 else np.inf
    u_dev = base + N @ v
    Lp = np.asarray(Lp_fun(y_stop[0]), dtype=float).ravel()
    c_dev = -float(np.sum((Lp + fd.E.T @ u_dev)[[0, 4, 8]]))
    # tr(E^T e) = 1: c drops by one per unit along e (no finite rates where c diverges)
    u_stop = u_dev + e * (c_dev - c_stop) if np.isfinite(c_stop) else np.full(k, np.nan)
    return FoldOutcome(np.array(reached), np.array(out_rows).reshape(-1, x0.size), np.array(Ls).reshape(-1, 9),
                       reason, float(y_stop[0]), y_stop[1:n + 3], float(c_stop), u_stop, merge=merge)
