"""Strain-rate-controlled paths: L(t) prescribed, integrated by CVODES on the generated code.

A path is a list of :class:`StrainStep`; each step prescribes all nine L
components as functions of global time (constants, ramps, or any CasADi
expression such as Fig. 1's L = (J'/J)/3 I).  Each step is a fresh CVODES
integration, so jumps and kinks between steps restart it cleanly; the
right-hand side is the generated C (or the generated CasADi SX graph,
``graph=``; ``step_ode``, ``compiled_ode``), so no Python runs inside the
time loop.  The total dilatation J = det F and the shear gamma = ∫L12 dt are
integrated alongside.  Output is on a grid that includes every step boundary.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import numpy as np

from ..runtime.c_library import CLibrary
from ..runtime.casadi_calls import call_into
from ..runtime.csv_table import csv_field, write_table
from ..runtime.model import Model
from ..runtime.tensors import mean_pressure
from ..runtime.validate import state_problems
from .coupling import L_INDEX, Coupling
from .step_ode import build_step, step_dae
from .sundials import said

__all__ = ["StrainStep", "StrainSegments", "constant", "ramp", "Trajectory", "PathError", "run_strain_path", "step_dae",
           "csv_columns", "state_violation"]

DRIFT_TOLERANCE = 1e-8      # |det - 1| of a tensor state and the mass balance's relative drift a run may reach
RECOVERY_DEPTH = 6          # halvings of a failed step to keep the outputs before the failure


def csv_columns(model: Model) -> list:
    """The normative CSV columns of a path on ``model``: time, L, the stress, the mean pressure p,
    J = det F and gamma = int L12 dt, the model's states, then the columns its derivation declares
    (``COLUMNS``: outputs and ``dissipation``)."""
    return (["t", *L_INDEX, *model.stress_names, "p", "J", "gamma", *model.state_names,
             *model.numpy.COLUMNS])


@dataclass(frozen=True, eq=False)
class StrainStep:
    """``L(t)`` returns the 9 components (row-major) for global time t (a CasADi SX).

    With ``clock = "local"``, ``L(s)`` takes the time since the step started instead: such a step
    does not depend on when it runs, so one object serves every cycle of a repeated path, and
    its integrator is built once: ``built`` holds what ``step_ode.build_step`` built for it.
    """

    duration: float
    L: object
    label: str = ""
    clock: str = "global"
    built: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"step {self.label!r}: duration = {self.duration!r} must be finite and > 0")
        if self.clock not in ("global", "local"):
            raise ValueError(f"step {self.label!r}: clock = {self.clock!r} must be 'global' or 'local'")


def constant(L9):
    L9 = [float(v) for v in np.asarray(L9, dtype=float).reshape(9)]
    return lambda t: L9


def ramp(L_start, L_end, t_start, duration):
    a, b = np.asarray(L_start, float).reshape(9), np.asarray(L_end, float).reshape(9)
    return lambda t: [a[k] + (b[k] - a[k]) * (t - t_start) / duration for k in range(9)]


@dataclass
class Trajectory:
    t: np.ndarray
    x: np.ndarray            # (n, n_x): the model's states
    L: np.ndarray            # (n, 9)
    J: np.ndarray
    gamma: np.ndarray
    step_index: np.ndarray
    columns: dict = field(default_factory=dict)
    extra_columns: tuple = ()      # written after column_names, e.g. a coupling's u, udot
    column_names: tuple = ()       # the normative CSV columns (``csv_columns`` of the model)
    model: Model | None = field(default=None, repr=False)
    P: np.ndarray | None = field(default=None, repr=False)     # the parameters of the run

    def column(self, name):
        return self.columns[name]

    def head(self, n):
        """The first n output points."""
        return Trajectory(self.t[:n], self.x[:n], self.L[:n], self.J[:n], self.gamma[:n], self.step_index[:n],
                          {k: v[:n] for k, v in self.columns.items()}, self.extra_columns, self.column_names,
                          self.model, self.P)

    def mass(self):
        """rho J per row (the model's density times det F): constant on every path."""
        return mass_of(self.model, self.x, self.J, self.P)

    def worst(self):
        """Worst values of the run checks: D >= 0, |det - 1| of the tensor state, the mass balance
        rho J, and the range of each state (admissibility: ``first_violation``)."""
        layout = self.model.layout
        out = {}
        if "dissipation" in self.columns:
            out["min_dissipation"] = float(np.min(self.columns["dissipation"]))
        tensor = layout.tensor["name"] if layout.tensor else None
        if tensor:
            out[f"max_abs_det_{tensor}_minus_1"] = float(np.max(np.abs(layout.det_defect(self.x))))
        mass = self.mass()
        out["mass_balance_rel_drift"] = float(np.max(np.abs(mass / mass[0] - 1)))
        for g in layout.groups:
            name = g["name"]
            if g["kind"] == "scalar":
                v = self.x[:, g["index"]]
                out[f"min_{name}"], out[f"max_{name}"] = float(np.min(v)), float(np.max(v))
            else:
                lam = np.linalg.eigvalsh(layout.tensor_matrices(self.x))[:, 0]
                out[f"min_eigenvalue_{name}"] = float(np.min(lam))
        return out

    def first_violation(self, drift_tol=DRIFT_TOLERANCE):
        """(row, what) of the first row whose stress or dissipation is not finite, else whatever
        ``state_violation`` finds; None when every row holds."""
        mass0 = float(self.mass()[0])
        found = state_violation(self.model, np.column_stack([self.x, self.J]), mass0, self.P, drift_tol)
        watched = (*self.model.stress_names, "p", "dissipation")
        cols = [c for c in self.columns if c in watched]
        bad = ~np.all(np.isfinite(np.column_stack([self.columns[c] for c in cols])), axis=1) if cols else None
        if bad is not None and bad.any():
            k = int(np.flatnonzero(bad)[0])
            if found is None or k < found[0]:
                names = [c for c in cols if not np.isfinite(self.columns[c][k])]
                found = (k, f"{', '.join(names)} not finite")
        return found

    def write_csv(self, path, curve=None, curve_name="curve", mode="w", header=True):
        """The normative columns (then any extra ones), each value as repr(float): shortest exact round trip.

        The values are formatted by the compiled formatter (``runtime.fast_csv``, the same bytes
        as repr, about ten times faster, on every core), or in Python without a C compiler.  With
        ``mode="w"`` the file appears whole or not at all (``runtime.atomic``); ``mode="a"`` appends.
        """
        names = list(self.column_names) + list(self.extra_columns)
        fields = ([curve_name] if curve is not None else []) + names
        table = np.column_stack([np.asarray(self.columns[c], dtype=float) for c in names])
        write_table(path, fields, table, "" if curve is None else csv_field(curve) + ",", mode, header)


def mass_of(model, x, J, P):
    """rho J: the model's density (a generated function of state and parameters) times det F."""
    with np.errstate(all="ignore"):
        return np.asarray(model.numpy.density(np.asarray(x)[..., :model.n_x], P), dtype=float) * J


def state_violation(model, X, mass0, P, drift_tol=DRIFT_TOLERANCE):
    """(row, what) of the first row of full states X ([model states, J, ...]) that is not admissible
    (``state_problems``: the domain the model declares, at parameters P, with |det - 1| of a tensor
    state held to ``drift_tol``) or lets the relative drift of the mass balance rho J pass
    ``drift_tol``; None when all hold.  The integrator must hold the invariants: a run past them
    is no result."""
    if len(X) == 0:
        return None
    n = model.n_x
    why = state_problems(model.layout, X[:, :n], P, drift_tol)
    with np.errstate(all="ignore"):
        drift = np.abs(mass_of(model, X[:, :n], X[:, n], P) / mass0 - 1)
    for k in np.flatnonzero((why == "") & ~(drift <= drift_tol)):
        why[k] = f"the mass balance rho J drifted by {drift[k]:.4g} (more than {drift_tol:g})"
    bad = np.flatnonzero(why != "")
    return None if not bad.size else (int(bad[0]), why[bad[0]])


class PathError(RuntimeError):
    """A failed integration: says when and in which state, and keeps what was computed."""

    def __init__(self, message, partial: Trajectory | None):
        super().__init__(message)
        self.partial = partial


def _post(model: Model, P, t, X, L, J, gamma, steps, extra=None):
    """The trajectory's columns: the model's outputs and energetics first, then the toolkit's (t, L,
    stress, the mean pressure p, J, gamma, the states), so that a model output named like one of
    these does not replace it."""
    n = model.kernels()          # the generated C library, or numpy without a compiler
    T = n.stress(X, P)
    out = n.outputs(X, L, P)
    en = n.energetics(X, L, P)
    cols = {}
    for k, name in enumerate(model.output_names):
        cols[name] = out[:, k]
    for k, name in enumerate(model.numpy.ENERGETICS_NAMES):
        cols[name] = en[:, k]
    cols["t"] = t
    for name, k in L_INDEX.items():
        cols[name] = L[:, k]
    for k, name in enumerate(model.stress_names):
        cols[name] = T[:, k]
    cols["p"] = mean_pressure(cols["T11"], cols["T22"], cols["T33"])
    cols["J"], cols["gamma"] = J, gamma
    for k, name in enumerate(model.state_names):
        cols[name] = X[:, k]
    cols.update(extra or {})
    return Trajectory(t, X, L, J, gamma, steps, cols, tuple(extra or ()), tuple(csv_columns(model)), model, P)


def step_grid(step, total, samples, t_start):
    """Output times of one step: its share of ``samples``, ending exactly at the step boundary."""
    n_k = max(2, int(round(samples * step.duration / total)))
    return t_start + step.duration * np.arange(1, n_k + 1) / n_k


def partial_trajectory(model, P, T_out, X_out, L_out, S_out, extra_names=()):
    """The trajectory computed so far, from the per-segment output lists (full states: the model's,
    J, gamma, then the extras)."""
    X = np.concatenate(X_out)
    L = np.concatenate(L_out) if L_out else np.zeros((len(X), 9))
    n = model.n_x
    extra = {name: X[:, n + 2 + i] for i, name in enumerate(extra_names)}
    return _post(model, P, np.concatenate(T_out), X[:, :n], L, X[:, n], X[:, n + 1], np.concatenate(S_out), extra)


def _failure(model, P, k, step, t_start, state, exc, T_out, X_out, L_out, S_out, extra_names=()):
    """PathError naming step, time and state, carrying the history computed so far."""
    return PathError(f"integration failed in step {k + 1} ({step.label or 'unnamed'}) after t = {float(t_start)!r}, "
                     f"state {state[:model.n_x].tolist()}: {said(exc)}",
                     partial_trajectory(model, P, T_out, X_out, L_out, S_out, extra_names))


def externals_for(model, graph):
    """The compiled externals for ``graph``, or None for the SX graph."""
    if graph not in ("auto", "compiled", "sx"):
        raise ValueError(f"graph = {graph!r}: must be 'auto', 'compiled' or 'sx'")
    if graph == "sx":
        return None
    if graph == "auto" and not isinstance(model.kernels(), CLibrary):   # no compiler: said once by kernels()
        return None
    return model.casadi_externals()


class StrainSegments:
    """Strain-rate steps run one after another from a state: the rows of each, raw.

    What does not change between steps -- the checked parameters, the externals, the
    integrator options, the coupling -- is set up once; ``advance`` integrates one step and
    returns its states and L on the step's output grid.  The outputs (stress, diagnostics) of
    all rows are computed once, at the end (``partial_trajectory``), so a path of many steps
    costs its integrations and no more.  States: the model's, then J, gamma, the coupling's
    and ``dissipated``.
    """

    def __init__(self, model: Model, P, rtol=1e-10, atol=1e-12, max_num_steps=200_000,
                 coupling: Coupling | None = None, graph="auto"):
        self.model, self.P, self.coupling = model, P, coupling
        self.externals = externals_for(model, graph)
        self.extra_names = () if coupling is None else tuple(coupling.names) + ("dissipated",)
        self.n_x = model.n_x + 2 + len(self.extra_names)
        # SUNDIALS' own warnings would go to stderr raw; a failure is reported with its flag instead
        self.options = {"abstol": atol, "reltol": rtol, "max_num_steps": int(max_num_steps),
                        "disable_internal_warnings": True, "show_eval_warnings": False}

    def initial(self, x0, J0=1.0, gamma0=0.0, dissipated0=0.0):
        """The full state vector at a path's start."""
        extra = [] if self.coupling is None else [*self.coupling.y0, dissipated0]
        return np.concatenate([x0, [J0, gamma0], extra])

    def build(self, step, n_out):
        return build_step(self.model, self.externals, step, self.coupling, self.n_x, n_out, self.options)

    def advance(self, state, step, t_start, n_out):
        """(states (n_out, n_x), L (n_out, 9)) at the n_out outputs of ``step`` from ``state`` at
        ``t_start``; a failed integration raises RuntimeError."""
        built = self.build(step, n_out)
        P_full = built.parameters(self.P, t_start, step.duration)
        sol = built.run(state, P_full)
        return sol, built.L_values_on_grid(sol, P_full)

    def advance_keeping(self, state, step, t_start, n_out, depth=RECOVERY_DEPTH, enough=None):
        """``advance``, and on a failure the outputs reached before it: (X, L, exc or None).

        CVODES gives nothing of a call that fails, so the step's outputs are integrated again in
        halves, down to ``depth`` levels (1/64 of the step): the error then carries every output
        before the one the integrator could not reach.  The rows are those halves' (each a fresh
        integration), so they agree with an unfailed run to the tolerance, not to the bit.
        ``enough(X, L)``: whether the rows of a first half already hold what the caller needs (a
        step's `until` met); then the second half, where the failure lies, is not integrated again.
        """
        try:
            X, L = self.advance(state, step, t_start, n_out)
            return X, L, None
        except RuntimeError as exc:
            if n_out < 2 or depth == 0:
                return np.zeros((0, self.n_x)), np.zeros((0, 9)), exc
            n1 = n_out // 2
            d1 = step.duration * n1 / n_out
            X1, L1, e1 = self.advance_keeping(state, _part(step, 0.0, d1), t_start, n1, depth - 1, enough)
            if e1 is not None or not len(X1) or (enough is not None and enough(X1, L1)):
                return X1, L1, e1 or exc
            X2, L2, e2 = self.advance_keeping(X1[-1], _part(step, d1, step.duration - d1), t_start + d1,
                                              n_out - n1, depth - 1,
                                              None if enough is None else
                                              lambda X, L: enough(np.concatenate([X1, X]), np.concatenate([L1, L])))
            return np.concatenate([X1, X2]), np.concatenate([L1, L2]), e2 or exc

    def L_at_start(self, state, step, t_start, n_out):
        built = self.build(step, n_out)
        return call_into(built.L, {"t": 0.0, "x": state, "p": built.parameters(self.P, t_start, step.duration)},
                         ["L"])["L"]


def _part(step, offset, duration):
    """The part of ``step`` from ``offset`` (s after its start) lasting ``duration``."""
    if step.clock == "local":
        return StrainStep(duration, lambda s, L=step.L, a=offset: L(s + a), step.label, clock="local")
    return StrainStep(duration, step.L, step.label)


def run_strain_path(model: Model, x0, steps, p=None, rtol=1e-10, atol=1e-12, samples=2000, t0=0.0,
                    max_num_steps=200_000, coupling: Coupling | None = None, J0=1.0, gamma0=0.0,
                    dissipated0=0.0, graph="auto") -> Trajectory:
    """Integrate the steps in turn; ``samples`` output points spread over the whole path.

    With a :class:`Coupling`, its states are integrated alongside and set the
    L components it names (overriding the steps'); the columns add its states
    and ``dissipated`` = ∫D dt [J/m^3].  A failed integration raises
    :class:`PathError` naming the step, the time and the state, with the
    trajectory computed so far in ``.partial``.  ``t0``, ``J0``, ``gamma0`` and
    ``dissipated0`` continue a path: its start time, total dilatation det F,
    shear ∫L12 dt and (with a coupling) dissipated energy.

    ``graph`` chooses what CVODES evaluates: "compiled" (the generated C as
    CasADi externals, with the Jacobian assembled from its compiled blocks;
    ``drivers.compiled_ode``), "sx" (the generated CasADi SX graph, which also
    gives integrator sensitivities), or "auto" (compiled, or SX without a C
    compiler, said once per Model).
    """
    P = model.parameters() if p is None else model.check_parameters(p)
    x0 = model.check_state(x0, P)[0] if np.ndim(x0) == 2 else model.check_state(x0, P)
    run = StrainSegments(model, P, rtol, atol, max_num_steps, coupling, graph)
    extra_names = run.extra_names
    total = sum(s.duration for s in steps)
    state = run.initial(x0, J0, gamma0, dissipated0)
    T_out, X_out, L_out, S_out = [np.array([t0])], [state[None]], [], [np.array([0])]
    t_start = t0
    for k, step in enumerate(steps):
        grid = step_grid(step, total, samples, t_start)
        if k == 0:
            L_out.append(run.L_at_start(state, step, t_start, len(grid)))
        sol, L, exc = run.advance_keeping(state, step, t_start, len(grid))
        if exc is not None:
            reached = len(sol)
            T_out.append(grid[:reached]), X_out.append(sol), L_out.append(L), S_out.append(np.full(reached, k))
            last = sol[-1] if reached else state
            raise _failure(model, P, k, step, float(grid[reached - 1]) if reached else t_start, last, exc, T_out,
                           X_out, L_out, S_out, extra_names) from exc
        T_out.append(grid)
        X_out.append(sol)
        L_out.append(L)
        S_out.append(np.full(len(grid), k))
        state = sol[-1]
        t_start = grid[-1]
    traj = partial_trajectory(model, P, T_out, X_out, L_out, S_out, extra_names)
    bad = ~np.all(np.isfinite(traj.x), axis=1)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise PathError(f"non-finite state at t = {float(traj.t[k])!r}", traj)
    return traj
