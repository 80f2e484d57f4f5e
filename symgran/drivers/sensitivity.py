"""Forward sensitivities of a strain path: d(trajectory)/d(parameters), from CVODES itself.

The building block of fitting constants to data (issue 18): the residuals' Jacobian from the
integrator's forward sensitivities, not from finite differences.  Each step's integrator is
CVODES on the generated CasADi SX graph (``StrainSegments(graph="sx")``), whose derivative CasADi
computes with CVODES' forward sensitivity equations; the steps are chained,

    S_{k+1}(t_j) = d x(t_j)/d x_k  S_k  +  d x(t_j)/d P,

with S_0 = 0 (the initial state does not depend on the parameters); CasADi differentiates each
step along the fitted directions only, its start moved along S_k, so CVODES carries as many
sensitivities as there are fitted constants.  A column of the trajectory
(a stress component, p, a model output) is a function c(x, L, P) of the state, the prescribed L
and the parameters, so dc/dP = (dc/dx) S + dc/dP, both from the generated CasADi graph.
Strain-rate steps only: held stresses (IDAS) and couplings are not covered yet.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..runtime.model import Model, load_generated_module
from .strain_path import PathError, StrainSegments, partial_trajectory, step_grid
from .sundials import said

__all__ = ["Sensitivities", "strain_path_sensitivities"]


class Sensitivities:
    """A trajectory and its derivatives with respect to the parameters ``wrt``.

    ``states[j]``: d(full state at output j)/d(wrt), shape (n_rows, n_x + 2, len(wrt)) (the model's
    states, J, gamma).  ``column(name)``: d(column)/d(wrt) at every output, (n_rows, len(wrt))."""

    def __init__(self, model, P, trajectory, states, wrt):
        self.model, self.P, self.trajectory, self.states, self.wrt = model, P, trajectory, states, tuple(wrt)
        self._columns = None

    def column(self, name):
        if self._columns is None:
            self._columns = _column_derivatives(self.model, self.P, self.trajectory, self.states, self.wrt)
        if name not in self._columns:
            raise KeyError(f"no sensitivity of column {name!r}; columns: {', '.join(self._columns)}")
        return self._columns[name]


def _step_sensitivity(built, columns):
    """A Function (x0, p_full, S) -> (xf (n_x, n_out), d vec(xf)/d theta) for a built step: the start
    x0 + S theta and the parameters p_full + E theta (E selects ``columns`` of p_full) moved along
    the k fitted directions theta only, so CVODES integrates k sensitivities, not n_x + n_p."""
    F = built.integrator
    n_x, n_p, k = F.size1_in("x0"), F.size1_in("p"), len(columns)
    x0, p, S, theta = ca.MX.sym("x0", n_x), ca.MX.sym("p", n_p), ca.MX.sym("S", n_x, k), ca.MX.sym("theta", k)
    E = np.zeros((n_p, k))
    E[columns, np.arange(k)] = 1.0
    xf = F(x0=x0 + ca.mtimes(S, theta), p=p + ca.mtimes(ca.DM(E), theta))["xf"]
    J = ca.substitute(ca.jacobian(ca.vec(xf), theta), theta, ca.DM.zeros(k))
    return ca.Function("sensitivity", [x0, p, S], [ca.substitute(xf, theta, ca.DM.zeros(k)), J])


def strain_path_sensitivities(model: Model, x0, steps, wrt, p=None, rtol=1e-10, atol=1e-12, samples=200,
                              t0=0.0) -> Sensitivities:
    """Run the strain-rate ``steps`` from ``x0`` and return the trajectory with d/d(``wrt``) of it."""
    P = model.parameters() if p is None else model.check_parameters(p)
    wrt = tuple(wrt)
    unknown = [w for w in wrt if w not in model.parameter_names]
    if unknown:
        raise ValueError(f"wrt names {unknown}, which are not parameters of {model.name!r}: "
                         f"{', '.join(model.parameter_names)}")
    columns = [model.parameter_names.index(w) for w in wrt]
    run = StrainSegments(model, P, rtol, atol, graph="sx")
    x0 = model.check_state(x0, P)
    state = run.initial(x0)
    n_full = state.size
    S = np.zeros((n_full, len(wrt)))
    total = sum(s.duration for s in steps)
    T_out, X_out, L_out, Sg_out, D_out = [np.array([t0])], [state[None]], [], [np.array([0])], [S[None]]
    t_start = t0
    for k, step in enumerate(steps):
        grid = step_grid(step, total, samples, t_start)
        built = run.build(step, len(grid))
        if k == 0:
            L_out.append(run.L_at_start(state, step, t_start, len(grid)))
        P_full = built.parameters(P, t_start, step.duration)
        try:
            xf, J = (np.array(v) for v in _step_sensitivity(built, columns)(state - built.offset, P_full, S))
        except RuntimeError as exc:
            raise PathError(f"the sensitivities of step {k + 1} ({step.label or 'unnamed'}) failed after t = "
                            f"{float(t_start)!r}: {said(exc)}",
                            partial_trajectory(model, P, T_out, X_out, L_out, Sg_out)) from exc
        X = xf.T + built.offset
        D = J.reshape(len(grid), n_full, len(wrt))                           # (n_out, n_full, n_wrt)
        T_out.append(grid), X_out.append(X), Sg_out.append(np.full(len(grid), k)), D_out.append(D)
        L_out.append(built.L_values_on_grid(X, P_full))
        state, S, t_start = X[-1], D[-1], grid[-1]
    traj = partial_trajectory(model, P, T_out, X_out, L_out, Sg_out)
    return Sensitivities(model, P, traj, np.concatenate(D_out), wrt)


def _column_derivatives(model, P, traj, states, wrt):
    """d(column)/d(wrt) for the states, J, gamma, the stress, p and the model's outputs."""
    module = load_generated_module(model.name, "casadi", model.directory)
    n, rows = model.n_x, len(traj.t)
    x, L, p = ca.SX.sym("x", n), ca.SX.sym("L", 9), ca.SX.sym("p", len(model.parameter_names))
    T = module.stress_expr(x, p)
    names = [*model.stress_names, "p", *model.output_names]
    c = ca.vertcat(*ca.vertsplit(T), -(T[0] + T[1] + T[2]) / 3, *ca.vertsplit(module.outputs_expr(x, L, p)))
    fn = ca.Function("columns", [x, L, p], [ca.vec(ca.jacobian(c, x)), ca.vec(ca.jacobian(c, p))]).map(rows)
    jac_x, jac_p = fn(traj.x[:, :n].T, traj.L.T, np.tile(P[:, None], (1, rows)))

    def blocks(jac, width):
        """A mapped vec(Jacobian) (n_columns * width, rows) as (rows, n_columns, width)."""
        return np.array(jac).T.reshape(rows, width, len(names)).transpose(0, 2, 1)
    dx, dp = blocks(jac_x, n), blocks(jac_p, len(P))
    index = [model.parameter_names.index(w) for w in wrt]
    d = dx @ states[:, :n, :] + dp[:, :, index]                            # (rows, n_columns, n_wrt)
    out = {name: d[:, i, :] for i, name in enumerate(names)}
    for i, name in enumerate(model.state_names):
        out[name] = states[:, i, :]
    out["J"], out["gamma"] = states[:, n, :], states[:, n + 1, :]
    return out
