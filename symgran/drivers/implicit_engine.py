"""The `implicit` engine: a path step by fixed substeps of the material-point update.

Each substep of size h applies ``material_point_update`` (exact elastic
predictor, backward-Euler inelastic corrector, projection) with L at the
substep's midpoint.  With held quantities the freed rates u of the substep
solve W T(x_{n+1}(u)) = target(t_{n+1}) by Newton on the consistent tangent
dT/dL -- the discrete counterpart of the DAE of ``drivers.mixed``, and the
update a finite-element code would embed.  First order in h: ``substeps`` per
output interval sets the accuracy (docs/engines.md).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .rates import SOLVED, FreeDirections, solve_rates, verdict
from .strain_path import PathError, partial_trajectory, step_grid
from ..integrate.material_point import material_point_update

__all__ = ["run_implicit_step"]


def run_implicit_step(model, x0, step, P, held=(), directions=None, targets=None, samples=2000, total=None,
                      substeps=20, t0=0.0, J0=1.0, gamma0=0.0, tol=1e-10, max_iterations=30, step_number=1,
                      step_name=None, held_values=None):
    """One step (a ``StrainStep``) from (t0, x0); returns a Trajectory like the CasADi drivers.
    ``step_number``: the step's number in messages; ``step_name``: what they call it instead
    (a path runner that names the step itself passes "this step").  ``targets`` and
    ``held_values`` as for ``run_mixed_path``: targets are functions of (t, v0)."""
    named = step_name or f"step {step_number} ({step.label or 'unnamed'})"
    ts = ca.SX.sym("t")
    L_t = step.L(ts - t0) if step.clock == "local" else step.L(ts)     # local: time since the step started
    Lp_fun = ca.Function("Lp", [ts], [ca.vertcat(*[ca.SX(v) if isinstance(v, (int, float)) else v for v in L_t])])
    fd = FreeDirections.for_held(held, model.stress_names, directions) if held else None
    n = model.n_x
    x = np.asarray(x0, dtype=float).reshape(n)
    if fd is not None:
        v0 = fd.weights @ np.asarray(model.numpy.stress(x, P)) if held_values is None else \
            np.asarray(held_values, dtype=float).reshape(len(fd.names))
        tfns = [(targets or {}).get(h) for h in fd.names]
        target_fun = ca.Function("target", [ts], [ca.vertcat(*[ca.SX(0.0) + (float(v0[k]) if f is None else
                                                                             f(ts, float(v0[k])))
                                                               for k, f in enumerate(tfns)])])
    grid = step_grid(step, total or step.duration, samples, t0)
    state = np.concatenate([x, [J0, gamma0]])
    u = np.zeros(len(held)) if fd is not None else None
    T_out, X_out, L_out, S_out = [np.array([t0])], [state[None]], [], [np.array([0])]
    # every substep's times first, so that L(t) and the targets are one vectorised CasADi call each
    h_all, t_starts = [], []
    t = t0
    for t_out in grid:
        h = (t_out - t) / substeps
        for _ in range(substeps):
            h_all.append(h)
            t_starts.append(t)
            t = t + h
    h_all, t_starts = np.array(h_all), np.array(t_starts)
    t_mid = (t_starts + 0.5 * h_all).reshape(1, -1)
    Lp_all = np.array(Lp_fun(np.concatenate([[[t0]], t_mid], axis=1))).T         # row 0: t0, then midpoints
    # the held targets at each substep's start and end
    targets_all = (np.array(target_fun(np.concatenate([t_starts, t_starts[-1:] + h_all[-1:]]).reshape(1, -1))).T
                   if fd is not None else None)

    def L_at(k, u):
        L = Lp_all[k]
        return L if fd is None else L + fd.E.T @ u

    L_out.append(L_at(0, u)[None])
    t, k = t0, 0
    for t_out in grid:
        for _ in range(substeps):
            h = h_all[k]
            k += 1
            where = (lambda t=t, x=x: f"in {named} at t = {float(t)!r}, "
                                      f"state {x.tolist()}")       # formatted only for a report
            r, L, ok, msg = _substep(model, x, lambda u, k=k: L_at(k, u), h, u, fd, P,
                                     targets_all[k - 1:k + 1] if fd is not None else None, tol, max_iterations,
                                     where)
            if not ok:
                raise PathError(msg, partial_trajectory(model, P, T_out, X_out, L_out, S_out))
            if fd is not None:
                u = r[1]
            x = r[0]
            J, gamma = state[n], state[n + 1]
            state = np.concatenate([x, [J * np.exp(h * (L[0] + L[4] + L[8])), gamma + h * L[1]]])
            t = t + h
        T_out.append(np.array([t_out]))
        X_out.append(state[None])
        L_out.append(L[None])
        S_out.append(np.array([0]))
    return partial_trajectory(model, P, T_out, X_out, L_out, S_out)


def _substep(model, x, L_of_u, h, u, fd, P, targets, tol, max_iterations, where=lambda: ""):
    """((x_new, u), L, ok, message) for one substep; Newton on u when quantities are held.

    ``targets``: the held targets at the substep's start and end (2, k).  ``message``: the run's
    report of a failure, naming ``where()``."""
    kernels = model.kernels(fallback="casadi")
    def failed(why):
        return f"implicit step failed {where()} (h = {float(h)!r}): {why}"

    if fd is None:
        L = L_of_u(None)
        res = material_point_update(kernels, x, L, h, P, tangent=False)
        ok = bool(res.converged[0])
        return (res.x[0], None), L, ok, "" if ok else failed(res.message)
    out = _newton_on_u(model, kernels, x, L_of_u, h, u, fd, P, targets[1], tol, max_iterations)
    if out[2]:
        return out
    # decide as the casadi engine does: do freed rates of the rate problem exist at this state?
    Lp = L_of_u(np.zeros(len(fd.names)))
    sol = solve_rates(model, x, Lp, fd.names, P, u_guess=u, directions=fd.E,
                      target_rate=(targets[1] - targets[0]) / h)
    if sol.status != SOLVED:
        return out[0], out[1], False, verdict(sol, where())
    again = _newton_on_u(model, kernels, x, L_of_u, h, sol.u, fd, P, targets[1], tol, max_iterations)
    if again[2]:
        return again
    return again[0], again[1], False, failed(f"{again[3]}, also from the freed rates of the rate problem "
                                             f"(u = {sol.u.tolist()}, which exist here): the discrete step "
                                             f"fails; try more substeps")


def _newton_on_u(model, kernels, x, L_of_u, h, u, fd, P, target, tol, max_iterations):
    """Newton on the freed rates u: W T(x_{n+1}(u)) = target, on the consistent tangent."""
    for it in range(max_iterations):
        L = L_of_u(u)
        res = material_point_update(kernels, x, L, h, P)
        if not res.converged[0]:
            return (x, u), L, False, f"material-point update: {res.message}"
        R = fd.weights @ res.stress[0] - target
        # relative to the held targets, or to the stress itself where they are 0 (a stress-free start)
        scale = max(float(np.max(np.abs(target))), float(np.max(np.abs(res.stress[0]))), 1e-12)
        if np.max(np.abs(R)) <= tol * scale:
            return (res.x[0], u), L, True, ""
        Jac = fd.weights @ res.dT_dL[0] @ fd.E.T
        try:
            u = u - np.linalg.solve(Jac, R)
        except np.linalg.LinAlgError:
            return (x, u), L, False, "the held-stress tangent W dT/dL E is singular"
    return (x, u), L, False, (f"Newton on the freed rates did not converge in {max_iterations} iterations "
                              f"(residual {float(np.max(np.abs(R))):.3g} Pa)")
