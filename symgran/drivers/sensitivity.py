"""Forward sensitivities of a path: d(trajectory)/d(parameters), from CVODES and IDAS themselves.

The building block of fitting constants to data (issue 18): the residuals' Jacobian from the
integrators' forward sensitivities, not from finite differences.  Each step runs on the
generated CasADi SX graph, whose derivative CasADi computes with the integrator's forward
sensitivity equations; the steps are chained,

    S_{k+1}(t_j) = d x(t_j)/d x_k  S_k  +  d x(t_j)/d P,

with S_0 = 0 (the initial state does not depend on the parameters); CasADi differentiates each
step along the fitted directions only, its start moved along S_k, so the integrator carries as
many sensitivities as there are fitted constants.

* A strain-rate step is CVODES on the step's ODE (``step_ode``), with a coupling's states (the
  block of (82)) among its states; an L the coupling sets from them has dL = L_x S.
* A step with held quantities is IDAS on the DAE of ``mixed``.  Its branches (compaction,
  dilation, at the kink D.I = 0 of the model's rates) are those of a run of ``mixed`` itself:
  each branch's stretch is integrated again with sensitivities, from where that run switched.
  The rates are continuous across a switch (both branches' conditions are exact at D.I = 0), so
  a switch that moves with the parameters adds nothing to first order, and the sensitivities
  carry through it unchanged.  The held targets depend on the held values v0 at the step's
  start, whose derivative W (dT/dx S + dT/dP) enters IDAS with the parameters.  The freed rates'
  derivatives come from IDAS too (the algebraic states' sensitivities), so L's do; at the path's
  first row they come from the algebraic condition, dz = -g_z^-1 g_p dp (S = 0 there).
  A step followed in arc length near a fold (``fold.follow``) is refused.

A column of the trajectory (a stress component, p, a model output, an L component) is a
function c(x, L, P), so dc/dP = (dc/dx) S + (dc/dL) dL/dP + dc/dP, all from the generated
CasADi graph.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..runtime.captured import CapturedStderr
from ..runtime.model import Model, load_generated_module
from ..runtime.tensors import mean_pressure
from .mixed import mixed_run
from .step_ode import remember
from .strain_path import L_INDEX, PathError, StrainSegments, StrainStep, partial_trajectory, step_grid
from .sundials import said

__all__ = ["HeldStep", "Sensitivities", "path_sensitivities"]


@dataclass(frozen=True, eq=False)
class HeldStep:
    """A step with held quantities, as ``run_mixed_path`` takes it: ``step`` prescribes L (the freed
    components 0), ``held`` names the held quantities, ``directions`` their freed directions
    (None: the defaults), ``targets`` maps a held name to a function (t, v0).  ``new_start``:
    v0 is taken at this step's start (else carried from the step before: the later pieces of a
    path's step that is run in pieces)."""

    step: StrainStep
    held: tuple
    directions: object = None
    targets: dict | None = None
    new_start: bool = True

    @property
    def duration(self):
        return self.step.duration

    @property
    def label(self):
        return self.step.label


class Sensitivities:
    """A trajectory and its derivatives with respect to the parameters ``wrt``.

    ``states``: d(full state)/d(wrt) at every output, (n_rows, n_x + 2, len(wrt)) (the model's
    states, J, gamma); ``L``: d(L)/d(wrt), (n_rows, 9, len(wrt)), zero where L is prescribed.
    ``column(name)``: d(column)/d(wrt) at every output, (n_rows, len(wrt))."""

    def __init__(self, model, P, trajectory, states, L, wrt, extra_names=()):
        self.model, self.P, self.trajectory, self.states, self.L = model, P, trajectory, states, L
        self.wrt, self.extra_names = tuple(wrt), tuple(extra_names)
        self._columns = {}

    def column(self, name):
        if name not in self._columns:
            d = _column_derivative(self.model, self.P, self.trajectory, self.states, self.L, self.wrt, name,
                                   self.extra_names)
            if d is None:
                raise KeyError(f"no sensitivity of column {name!r}; columns: "
                               f"{', '.join(column_names(self.model, self.extra_names))}")
            self._columns[name] = d
        return self._columns[name]


def column_names(model, extra_names=()):
    """The columns whose sensitivities ``Sensitivities.column`` gives (``extra_names``: a coupling's)."""
    return [*model.stress_names, "p", *model.output_names, *L_INDEX, *model.state_names, "J", "gamma",
            *extra_names]


def _directional_of(model, F, k):
    """``_directional(F, k)``, built once per integrator and kept with the model's built steps (the
    entry holds F, so its id names it while the entry lives)."""
    return remember(model, ("directional", id(F), k), lambda: (F, _directional(F, k)))[1]


def _directional(F, k):
    """A Function (x0, z0, p, Sx, Sp) -> (xf, zf, d[vec(xf); vec(zf)]/d theta) for an integrator F: its
    start x0 + Sx theta and parameters p + Sp theta moved along the k fitted directions theta only,
    so that the integrator carries k sensitivities, not n_x + n_p.  (z0: the freed rates' guess,
    for a DAE; the integrator makes them consistent, so they carry no sensitivity.)"""
    n_x, n_z, n_p = F.size1_in("x0"), F.size1_in("z0"), F.size1_in("p")
    x0, z0, p = ca.MX.sym("x0", n_x), ca.MX.sym("z0", n_z), ca.MX.sym("p", n_p)
    Sx, Sp, theta = ca.MX.sym("Sx", n_x, k), ca.MX.sym("Sp", n_p, k), ca.MX.sym("theta", k)
    args = {"x0": x0 + ca.mtimes(Sx, theta), "p": p + ca.mtimes(Sp, theta)}
    if n_z:
        args["z0"] = z0
    out = F(**args)
    xf, zf = out["xf"], out["zf"] if n_z else ca.MX(0, out["xf"].size2())
    J = ca.jacobian(ca.vertcat(ca.vec(xf), ca.vec(zf)), theta)
    at0 = [ca.substitute(e, theta, ca.DM.zeros(k)) for e in (xf, zf, J)]
    return ca.Function("directional", [x0, z0, p, Sx, Sp], at0)


class _Chain:
    """The rows computed so far and the state and sensitivities at the last one."""

    def __init__(self, model, P, state, t0, k, extra_names=()):
        self.model, self.P, self.extra_names = model, P, extra_names
        self.T, self.X, self.L, self.steps = [np.array([t0])], [state[None]], [], [np.array([0])]
        self.D, self.dL = [np.zeros((1, state.size, k))], [np.zeros((1, 9, k))]   # dL[0]: a held first step's
        self.state, self.S, self.t = state, np.zeros((state.size, k)), float(t0)
        self.captured = CapturedStderr()

    def add(self, k, t, X, L, D, dL):
        self.T.append(t), self.X.append(X), self.L.append(L), self.steps.append(np.full(len(t), k))
        self.D.append(D), self.dL.append(dL)
        self.state, self.S, self.t = X[-1], D[-1], float(t[-1])

    def partial(self):
        return partial_trajectory(self.model, self.P, self.T, self.X, self.L, self.steps, self.extra_names)

    def fail(self, k, step, exc):
        return PathError(f"the sensitivities of step {k + 1} ({step.label or 'unnamed'}) failed after t = "
                         f"{self.t!r}: {said(exc) if isinstance(exc, RuntimeError) else exc}", self.partial())


def path_sensitivities(model: Model, x0, steps, wrt, p=None, rtol=None, atol=1e-12, samples=200,
                       t0=0.0, coupling=None) -> Sensitivities:
    """Run ``steps`` (``StrainStep`` or ``HeldStep``) from ``x0`` and return the trajectory with
    d/d(``wrt``) of it.  ``rtol``: None for the drivers' defaults (1e-10 for strain-rate steps,
    1e-12 with held quantities).  ``coupling``: as for ``run_strain_path`` (strain-rate steps only)."""
    P = model.parameters() if p is None else model.check_parameters(p)
    wrt = tuple(wrt)
    unknown = [w for w in wrt if w not in model.parameter_names]
    if unknown:
        raise ValueError(f"wrt names {unknown}, which are not parameters of {model.name!r}: "
                         f"{', '.join(model.parameter_names)}")
    columns = [model.parameter_names.index(w) for w in wrt]
    E = np.zeros((len(P), len(wrt)))
    E[columns, np.arange(len(wrt))] = 1.0
    if coupling is not None and any(isinstance(s, HeldStep) for s in steps):
        raise ValueError("a coupling runs with strain-rate steps only, not with held quantities")
    strain = StrainSegments(model, P, 1e-10 if rtol is None else rtol, atol, coupling=coupling, graph="sx")
    x0 = model.check_state(x0, P)
    chain = _Chain(model, P, strain.initial(x0), t0, len(wrt), strain.extra_names)
    total = sum(s.duration for s in steps)
    held_start = None
    for k, step in enumerate(steps):
        grid = step_grid(step, total, samples, chain.t)
        if isinstance(step, HeldStep):
            if step.new_start or held_start is None:
                held_start = _held_values(model, P, step, chain.state, chain.S, E)
            _held_piece(model, P, chain, k, step, grid, held_start, E, 1e-12 if rtol is None else rtol, atol)
        else:
            _strain_piece(strain, chain, k, step, grid, E)
    return Sensitivities(model, P, chain.partial(), np.concatenate(chain.D), np.concatenate(chain.dL), wrt,
                         strain.extra_names)


def _strain_piece(strain, chain, k, step, grid, E):
    """One strain-rate step on CVODES, with its sensitivities."""
    built = strain.build(step, len(grid))
    if k == 0:
        chain.L.append(strain.L_at_start(chain.state, step, chain.t, len(grid)))
    P_full = built.parameters(strain.P, chain.t, step.duration)
    Sp = np.zeros((len(P_full), E.shape[1]))
    Sp[:E.shape[0]] = E
    try:
        with chain.captured:
            xf, _, J = (np.array(v) for v in _directional_of(strain.model, built.integrator, E.shape[1])(
                chain.state - built.offset, [], P_full, chain.S, Sp))
    except RuntimeError as exc:
        raise chain.fail(k, step, exc) from exc
    X = xf.T + built.offset
    D = J.reshape(len(grid), chain.state.size, E.shape[1])
    dL = np.zeros((len(grid), 9, E.shape[1])) if strain.coupling is None else \
        _coupled_L_sensitivity(strain.model, built, grid, chain.t, step.duration, X, P_full, D, Sp)
    if k == 0 and strain.coupling is not None:        # the first row's L, set by the coupling's start
        chain.dL[0] = _coupled_L_sensitivity(strain.model, built, np.array([chain.t]), chain.t, step.duration,
                                             chain.state[None], P_full, chain.S[None], Sp)
    chain.add(k, grid, X, built.L_values_on_grid(X, P_full), D, dL)


def _coupled_L_sensitivity(model, built, times, t_start, duration, X, P_full, D, Sp):
    """dL/dtheta = L_x S + L_p dp at the rows (times, X) of a step whose L a coupling sets from its states."""
    tau, x, p = ca.SX.sym("tau"), ca.SX.sym("x", X.shape[1]), ca.SX.sym("p", len(P_full))
    L = built.L(tau, x, p)
    fn = remember(model, ("coupled L", id(built.L)),
                  lambda: (built.L, ca.Function("dL", [tau, x, p], [ca.jacobian(L, x), ca.jacobian(L, p)])))[1]
    taus = (np.asarray(times) - t_start) / duration
    Lx, Lp = (np.array(v).T.reshape(len(taus), -1, 9).transpose(0, 2, 1) for v in
              fn.map(len(taus))(taus.reshape(1, -1), X.T, np.tile(P_full[:, None], (1, len(taus)))))
    return np.einsum("rix,rxk->rik", Lx, D) + np.einsum("rip,pk->rik", Lp, Sp)


def _stress_derivatives(model):
    """A Function (x, p) -> (T, dT/dx, dT/dp) from the generated CasADi graph."""
    module = load_generated_module(model.name, "casadi", model.directory)
    x, p = ca.SX.sym("x", model.n_x), ca.SX.sym("p", len(model.parameter_names))
    T = module.stress_expr(x, p)
    return ca.Function("stress", [x, p], [T, ca.jacobian(T, x), ca.jacobian(T, p)])


def _held_values(model, P, step, state, S, E):
    """(v0, dv0/dtheta): the held quantities W T at ``state`` and their sensitivities."""
    from .rates import FreeDirections
    fd = FreeDirections.for_held(step.held, model.stress_names, step.directions)
    T, Tx, Tp = (np.array(v) for v in _stress_derivatives(model)(state[:model.n_x], P))
    return fd.weights @ T.ravel(), fd.weights @ (Tx @ S[:model.n_x] + Tp @ E)


def _held_piece(model, P, chain, k, step, grid, held_start, E, rtol, atol):
    """One step with held quantities: the branches of a ``mixed`` run, each again on IDAS with its
    sensitivities."""
    n = model.n_x
    v0, dv0 = held_start
    x = chain.state
    try:
        run = mixed_run(model, x[:n], [step.step], held=step.held, p=P, directions=step.directions,
                        targets=step.targets, rtol=rtol, atol=atol, samples=len(grid), t0=chain.t, J0=x[n],
                        gamma0=x[n + 1], held_values=v0, step_names=[f"step {k + 1} ({step.label or 'unnamed'})"])
    except PathError as exc:
        raise PathError(str(exc), chain.partial()) from exc
    if run.followed:
        raise chain.fail(k, step, "it was followed in arc length near a fold of the held condition, whose "
                                  "sensitivities are not derived")
    bound = run.bound_step(step.step, None)             # the same DAE on the SX graph
    fd = run.fd
    n_p = len(bound.p_full(P, 0.0, 1.0))
    Sp = np.zeros((n_p, E.shape[1]))
    Sp[:E.shape[0]] = E
    Sp[n_p - len(v0):] = dv0
    starts = [s[2] for s in run.segments] + [float(grid[-1])]
    for i, (_, sigma, t_a, _, z_run) in enumerate(run.segments):
        t_b = starts[i + 1]
        delta = t_b - t_a
        if delta <= 0:
            continue
        inside = grid[(grid > t_a) & (grid <= t_b)]          # the segments partition the outputs
        times = inside if len(inside) and inside[-1] == t_b else np.append(inside, t_b)
        p_full = bound.p_full(P, t_a, delta)
        if not chain.L:                                 # the path's first row: L and dL from its freed rates
            chain.L.append(np.array(bound.L_fun(t_a, z_run)).reshape(1, 9))
            dz = _rate_sensitivity(bound.form.dae(sigma), chain.state, z_run, p_full, Sp)
            chain.dL[0] = _freed_L(fd, dz[None])
        integ = ca.integrator("sensitivity", "idas", bound.form.dae(sigma), 0.0, (times - t_a) / delta,
                              run.integrator_options)
        try:
            with chain.captured:           # CasADi writes a failed call's inputs to stderr: not raw
                xf, zf, J = (np.array(v) for v in _directional(integ, E.shape[1])(chain.state, z_run, p_full,
                                                                                  chain.S, Sp))
        except RuntimeError as exc:
            raise chain.fail(k, step, exc) from exc
        m, n_full, n_z = len(times), chain.state.size, len(z_run)
        X = xf.T
        D = J[:m * n_full].reshape(m, n_full, E.shape[1])
        dZ = J[m * n_full:].reshape(m, n_z, E.shape[1])
        L = np.array(bound.L_fun(times.reshape(1, -1), zf)).T.reshape(-1, 9)
        dL = _freed_L(fd, dZ)
        keep = len(inside)
        if keep:
            chain.add(k, inside, X[:keep], L[:keep], D[:keep], dL[:keep])
        # a branch switch between outputs: the next branch starts from the state there
        chain.state, chain.S, chain.t = X[-1], D[-1], float(t_b)


def _freed_L(fd, dZ):
    """dL/dtheta (m, 9, k) from the freed rates' dZ (m, n_z, k): L = L_prescribed + E^T u."""
    return np.einsum("iu,muk->mik", fd.E.T, dZ)


def _rate_sensitivity(dae, x, z, p, Sp):
    """d(freed rates)/d theta at the path's start, where the algebraic condition g(x, z, p) = 0 holds
    and the state does not depend on theta: -g_z^-1 g_p Sp (not finite where g's derivatives are not)."""
    g = ca.Function("g", [dae["x"], dae["z"], dae["p"], dae["t"]],
                    [ca.jacobian(dae["alg"], dae["z"]), ca.jacobian(dae["alg"], dae["p"])])
    gz, gp = (np.array(v) for v in g(x, z, p, 0.0))
    used = np.any(Sp != 0.0, axis=1)                  # the parameters theta moves
    if not (np.all(np.isfinite(gz)) and np.all(np.isfinite(gp[:, used]))):
        return np.full((len(z), Sp.shape[1]), np.nan)
    return -np.linalg.solve(gz, gp[:, used] @ Sp[used])


def _column_derivative(model, P, traj, states, dL, wrt, name, extra_names=()):
    """d(column)/d(wrt) of one column: a state, J, gamma, a coupling's state or an L component directly;
    the stress, p or a model output c(x, L, P) through its Jacobians from the generated graph."""
    n, rows = model.n_x, len(traj.t)
    if name in model.state_names:
        return states[:, model.state_names.index(name), :]
    if name in extra_names:
        return states[:, n + 2 + extra_names.index(name), :]
    if name in ("J", "gamma"):
        return states[:, n + ("J", "gamma").index(name), :]
    if name in L_INDEX:
        return dL[:, L_INDEX[name], :]
    names = [*model.stress_names, "p", *model.output_names]
    if name not in names:
        return None
    module = load_generated_module(model.name, "casadi", model.directory)
    x, L, p = ca.SX.sym("x", n), ca.SX.sym("L", 9), ca.SX.sym("p", len(model.parameter_names))
    T = module.stress_expr(x, p)
    if name in model.stress_names:
        c = T[model.stress_names.index(name)]
    elif name == "p":
        c = mean_pressure(*(T[model.stress_names.index(n)] for n in ("T11", "T22", "T33")))
    else:
        c = module.outputs_expr(x, L, p)[model.output_names.index(name)]
    index = [model.parameter_names.index(w) for w in wrt]
    fn = ca.Function("column", [x, L, p], [ca.jacobian(c, x), ca.jacobian(c, L), ca.jacobian(c, p)[:, index]])
    jac_x, jac_L, jac_p = (np.array(v).reshape(rows, -1) for v in fn.map(rows)(
        traj.x[:, :n].T, traj.L.T, np.tile(P[:, None], (1, rows))))
    # dL is not finite where the model's derivatives are not (its first row, on a state where the
    # generated graph's derivatives are 0/0): only a column that depends on L takes that on
    by_L = np.where(jac_L[..., None] == 0.0, 0.0, jac_L[..., None] * dL).sum(axis=1)
    return np.einsum("ri,rik->rk", jac_x, states[:, :n, :]) + by_L + jac_p
