"""Strain-rate-controlled paths: L(t) prescribed, integrated by CVODES on generated CasADi code.

A path is a list of :class:`StrainStep`; each step prescribes all nine L
components as functions of global time (constants, ramps, or any CasADi
expression such as Fig. 1's L = (J'/J)/3 I).  Each step is a fresh CVODES
integration, so jumps and kinks between steps restart it cleanly; the
right-hand side is the generated CasADi graph, so no Python runs inside the
time loop.  The total dilatation J = det F and the shear gamma = ∫L12 dt are
integrated alongside.  Output is on a grid that includes every step boundary.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
import casadi as ca
import numpy as np

from ..runtime.model import Model, load_generated_module

__all__ = ["StrainStep", "constant", "ramp", "Trajectory", "PathError", "run_strain_path", "CSV_COLUMNS"]

CSV_COLUMNS = (["t"] + [f"L{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
               + ["T11", "T22", "T33", "T12", "T13", "T23", "p", "J", "gamma",
                  "J_se", "b11", "b22", "b33", "b12", "b13", "b23", "phi_s",
                  "phi_c", "eps_v", "I", "kappa", "Gamma", "dissipation", "det_B_minus_1"])


@dataclass(frozen=True)
class StrainStep:
    """``L(t)`` returns the 9 components (row-major) for global time t (a CasADi SX)."""

    duration: float
    L: object
    label: str = ""

    def __post_init__(self):
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"step {self.label!r}: duration = {self.duration!r} must be finite and > 0")


def constant(L9):
    L9 = [float(v) for v in np.asarray(L9, dtype=float).reshape(9)]
    return lambda t: L9


def ramp(L_start, L_end, t_start, duration):
    a, b = np.asarray(L_start, float).reshape(9), np.asarray(L_end, float).reshape(9)
    return lambda t: [a[k] + (b[k] - a[k]) * (t - t_start) / duration for k in range(9)]


@dataclass
class Trajectory:
    t: np.ndarray
    x: np.ndarray            # (n, 8)
    L: np.ndarray            # (n, 9)
    J: np.ndarray
    gamma: np.ndarray
    step_index: np.ndarray
    columns: dict = field(default_factory=dict)

    def column(self, name):
        return self.columns[name]

    def worst(self):
        """Worst values of the run checks: D >= 0, |det Be - 1|, mass balance phi_s J / J_se."""
        mass = self.x[:, 7] * self.J / self.x[:, 0]
        return {"min_dissipation": float(np.min(self.columns["dissipation"])),
                "max_abs_det_B_minus_1": float(np.max(np.abs(self.columns["det_B_minus_1"]))),
                "mass_balance_rel_drift": float(np.max(np.abs(mass / mass[0] - 1)))}

    def write_csv(self, path, curve=None, curve_name="curve", mode="w", header=True):
        cols = ([curve_name] if curve is not None else []) + list(CSV_COLUMNS)
        with open(path, mode, newline="") as fh:
            w = csv.writer(fh)
            if header:
                w.writerow(cols)
            for k in range(len(self.t)):
                row = ([curve] if curve is not None else []) + [repr(float(self.columns[c][k])) for c in CSV_COLUMNS]
                w.writerow(row)


class PathError(RuntimeError):
    """A failed integration: says when and in which state, and keeps what was computed."""

    def __init__(self, message, partial: Trajectory | None):
        super().__init__(message)
        self.partial = partial


def _post(model: Model, P, t, X, L, J, gamma, steps):
    n = model.numpy
    T = n.stress(X, P)
    out = n.outputs(X, L, P)
    en = n.energetics(X, L, P)
    cols = {"t": t}
    for k, name in enumerate(model.input_names):
        cols[name] = L[:, k]
    for k, name in enumerate(model.stress_names):
        cols[name] = T[:, k]
    for k, name in enumerate(model.state_names):
        cols[name] = X[:, k]
    for k, name in enumerate(model.output_names):
        cols[name] = out[:, k]
    cols["J"], cols["gamma"] = J, gamma
    cols["dissipation"] = en[:, 2]
    return Trajectory(t, X, L, J, gamma, steps, cols)


def _step_grid(step, total, samples, t_start):
    """Output times of one step: its share of ``samples``, ending exactly at the step boundary."""
    n_k = max(2, int(round(samples * step.duration / total)))
    return t_start + step.duration * np.arange(1, n_k + 1) / n_k


def _partial(model, P, T_out, X_out, L_out, S_out):
    """The trajectory computed so far, from the per-segment output lists."""
    X = np.concatenate(X_out)
    L = np.concatenate(L_out) if L_out else np.zeros((len(X), 9))
    return _post(model, P, np.concatenate(T_out), X[:, :8], L, X[:, 8], X[:, 9], np.concatenate(S_out))


def _failure(model, P, k, step, t_start, state, exc, T_out, X_out, L_out, S_out):
    """PathError naming step, time and state, carrying the history computed so far."""
    return PathError(f"integration failed in step {k} ({step.label or 'unnamed'}) after t = {float(t_start)!r}, "
                     f"state {state[:8].tolist()}: {str(exc).splitlines()[0]}",
                     _partial(model, P, T_out, X_out, L_out, S_out))


def run_strain_path(model: Model, x0, steps, p=None, rtol=1e-10, atol=1e-12, samples=2000, t0=0.0,
                    max_num_steps=200_000) -> Trajectory:
    """Integrate the steps in turn; ``samples`` output points spread over the whole path.

    A failed integration raises :class:`PathError` naming the step, the time and
    the state, with the trajectory computed so far in ``.partial``.
    """
    P = model.parameters() if p is None else model.check_parameters(p)
    x0 = model.check_state(x0, P)[0] if np.ndim(x0) == 2 else model.check_state(x0, P)
    cas = load_generated_module(model.name, "casadi", model.directory)
    total = sum(s.duration for s in steps)
    xs = ca.SX.sym("x", 10)
    ps = ca.SX.sym("p", len(P))
    ts = ca.SX.sym("t")
    T_out, X_out, L_out, S_out = [np.array([t0])], [np.concatenate([x0, [1.0, 0.0]])[None]], [], [np.array([0])]
    t_start = t0
    state = np.concatenate([x0, [1.0, 0.0]])
    for k, step in enumerate(steps):
        Lexpr = ca.vertcat(*[ca.SX(v) if isinstance(v, (int, float)) else v for v in step.L(ts)])
        f = cas.rhs_expr(xs[:8], Lexpr, ps)
        ode = ca.vertcat(f, xs[8] * (Lexpr[0] + Lexpr[4] + Lexpr[8]), Lexpr[1])
        grid = _step_grid(step, total, samples, t_start)
        integ = ca.integrator(f"step{k}", "cvodes", {"x": xs, "p": ps, "t": ts, "ode": ode}, t_start, grid,
                              {"abstol": atol, "reltol": rtol, "max_num_steps": int(max_num_steps)})
        Lfun = ca.Function("Lt", [ts], [Lexpr])
        if k == 0:
            L_out.append(np.array(Lfun(t_start)).reshape(1, 9))
        try:
            sol = np.array(integ(x0=state, p=P)["xf"]).T
        except RuntimeError as exc:
            raise _failure(model, P, k, step, t_start, state, exc, T_out, X_out, L_out, S_out) from exc
        T_out.append(grid)
        X_out.append(sol)
        L_out.append(np.array(Lfun(grid.reshape(1, -1))).T.reshape(-1, 9))
        S_out.append(np.full(len(grid), k))
        state = sol[-1]
        t_start = grid[-1]
    X = np.concatenate(X_out)
    traj = _post(model, P, np.concatenate(T_out), X[:, :8], np.concatenate(L_out), X[:, 8], X[:, 9],
                 np.concatenate(S_out))
    bad = ~np.all(np.isfinite(traj.x), axis=1)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise PathError(f"non-finite state at t = {traj.t[k]!r}", traj)
    return traj
