"""Mixed stress/strain-rate control as an index-1 DAE on CasADi IDAS.

A held stress component T_ij (i <= j) frees the symmetric rate D_ij (the spin
stays prescribed): L = L_prescribed(t) + sum_k u_k E_k with E_k = sym(e_i (x) e_j).
The unknown rates u are algebraic, defined by the stress-rate condition

    (dT/dx)(x) f(x, L(u)) + alpha (T(x) - T_target) = 0     (held rows)

which is index 1 (T(x) - T_target = 0 alone would be index 2); the alpha
term is Baumgarte drift correction.  This generalises (76)-(81) of the paper
to any pairing; nothing of (77) is typed here: dT/dx and f are generated.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..runtime.model import Model, load_generated_module
from .strain_path import _failure, _post, _step_grid

__all__ = ["run_mixed_path", "solve_rates", "STRESS_INDEX"]

STRESS_INDEX = {"T11": (0, 0), "T22": (1, 1), "T33": (2, 2), "T12": (0, 1), "T13": (0, 2), "T23": (1, 2)}


def _direction(i, j):
    """E = sym(e_i (x) e_j), row-major: the symmetric rate D_ij freed by holding T_ij."""
    E = np.zeros((3, 3))
    E[i, j] += 0.5
    E[j, i] += 0.5
    return E.reshape(9)


def run_mixed_path(model: Model, x0, steps, held=("T11", "T22", "T33"), p=None, rtol=1e-10, atol=1e-12,
                   samples=2000, alpha=10.0, max_num_steps=200_000):
    """Integrate steps whose L is prescribed except for the rates freed by the held stresses."""
    P = model.parameters() if p is None else model.check_parameters(p)
    x0 = model.check_state(x0, P)
    unknown = [h for h in held if h not in STRESS_INDEX]
    if unknown:
        raise ValueError(f"held quantity {unknown[0]!r} is not one of {', '.join(STRESS_INDEX)}")
    rows = [model.stress_names.index(h) for h in held]
    E = np.array([_direction(*STRESS_INDEX[h]) for h in held])       # (k, 9)
    cas = load_generated_module(model.name, "casadi", model.directory)
    xs, ps, ts = ca.SX.sym("x", 10), ca.SX.sym("p", len(P)), ca.SX.sym("t")
    us = ca.SX.sym("u", len(held))
    T = cas.stress_expr(xs[:8], ps)
    dT = ca.jacobian(T, xs[:8])
    target = np.array(model.numpy.stress(x0, P))[rows]
    total = sum(s.duration for s in steps)
    state = np.concatenate([x0, [1.0, 0.0]])
    z = np.zeros(len(held))
    T_out, X_out, L_out, S_out = [np.array([0.0])], [state[None]], [], [np.array([0])]
    t_start = 0.0
    for k, step in enumerate(steps):
        Lp = ca.vertcat(*[ca.SX(v) if isinstance(v, (int, float)) else v for v in step.L(ts)])
        L = Lp + ca.mtimes(ca.DM(E.T), us)
        f = cas.rhs_expr(xs[:8], L, ps)
        alg = ca.mtimes(dT[rows, :], f) + alpha * (T[rows] - ca.DM(target))
        ode = ca.vertcat(f, xs[8] * (L[0] + L[4] + L[8]), L[1])
        grid = _step_grid(step, total, samples, t_start)
        integ = ca.integrator(f"mixed{k}", "idas", {"x": xs, "z": us, "p": ps, "t": ts, "ode": ode, "alg": alg},
                              t_start, grid, {"abstol": atol, "reltol": rtol, "max_num_steps": int(max_num_steps)})
        Lfun = ca.Function("L", [ts, us], [L])
        try:
            sol = integ(x0=state, z0=z, p=P)
        except RuntimeError as exc:
            raise _failure(model, P, k, step, t_start, state, exc, T_out, X_out, L_out, S_out) from exc
        X = np.array(sol["xf"]).T
        U = np.array(sol["zf"]).T
        if k == 0:
            L_out.append(np.array(Lfun(t_start, np.array(sol["zf"])[:, 0])).reshape(1, 9))
        L_out.append(np.array([np.array(Lfun(tg, u)).ravel() for tg, u in zip(grid, U)]))
        T_out.append(grid)
        X_out.append(X)
        S_out.append(np.full(len(grid), k))
        state, z = X[-1], U[-1]
        t_start = grid[-1]
    X = np.concatenate(X_out)
    return _post(model, P, np.concatenate(T_out), X[:, :8], np.concatenate(L_out), X[:, 8], X[:, 9],
                 np.concatenate(S_out))


def solve_rates(model: Model, x, L_prescribed, held=("T11", "T22", "T33"), p=None, tol=1e-13):
    """The freed rates u at one state: (dT/dx) f(x, L_prescribed + sum u_k E_k) = 0 on the held rows.

    Newton on generated code (dT/dx from ``stress_jac``, the L-Jacobian of f from
    ``rhs_jac``).  Returns (u, converged, residual); never raises on a failed solve.
    """
    from scipy import optimize
    P = model.parameters() if p is None else model.check_parameters(p)
    rows = [model.stress_names.index(h) for h in held]
    E = np.array([_direction(*STRESS_INDEX[h]) for h in held])
    _, dT = model.numpy.stress_jac(x, P)
    dT = dT[rows]

    def residual(u):
        return dT @ model.numpy.rhs(x, L_prescribed + E.T @ u, P)

    def jac(u):
        return dT @ model.numpy.rhs_jac(x, L_prescribed + E.T @ u, P)[2] @ E.T

    sol = optimize.root(residual, np.zeros(len(held)), jac=jac, method="hybr", options={"xtol": tol})
    r = residual(sol.x)
    return sol.x, bool(sol.success), float(np.max(np.abs(r)))
