"""One step of a strain-rate path as a CVODES integrator, built once per structure.

A step runs in normalised time tau in [0, 1], t = t_a + tau * delta, so its
integrator depends only on what the step *is* -- its L(t, x), the coupling --
and on its number of outputs: t_a, delta and, when L is constant, the nine
values of L are parameters appended to the model's p.  Building the ODE, its
Jacobian and CVODES's memory costs about as much as integrating a short step,
so steps of one structure (the compression and expansion of Fig. 1, the
constant rates of Fig. 3, every cycle of a cyclic path) share one integrator,
kept in the Model's ``built_steps`` (the last 64).

The ODE is first written with placeholders for the model's functions
(``compiled_ode.Recorder``), which also makes its cache key small (and exact:
``exact_key``); it is then evaluated on the compiled externals
(``compiled_ode.oracle``) or on the model's SX graph, and integrated by
CasADi's CVODES.  The same structure is always integrated the same way: which
code computes a step depends on the install (is the generated C built?), never
on a counter or on what a cache holds.
"""
from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..runtime.casadi_calls import call_into
from ..runtime.tensors import mean_pressure
from .compiled_ode import Recorder, on_sx_graph, oracle
from .coupling import L_INDEX

__all__ = ["BuiltStep", "build_step", "exact_key", "remember", "step_dae"]

_CACHED_STEPS = 64
_L_BLOCK = 256                 # outputs per call of the mapped L


@dataclass(frozen=True)
class BuiltStep:
    integrator: object          # casadi.Function: x0 - offset and p_full -> xf - offset on tau = 1/n ... 1
    L: object                   # casadi.Function (tau, x, p_full) -> L
    L_values: np.ndarray | None  # the step's L when it is constant (then it is in p_full)
    n_out: int
    offset: np.ndarray          # the reference state that CVODES's states are taken from
    L_on_grid: object = None    # L mapped over blocks of outputs (when L is not constant)

    def run(self, state, P_full):
        """The states at the n_out outputs from ``state`` at tau = 0: (n_out, n_x)."""
        out = call_into(self.integrator, {"x0": state - self.offset, "p": P_full}, ["xf"])
        return out["xf"] + self.offset

    def L_values_on_grid(self, x, P_full):
        """L at the n_out outputs tau = 1/n ... 1 with states x (n_out, n_x): (n_out, 9)."""
        if self.L_values is not None:
            return np.tile(self.L_values, (self.n_out, 1))
        block = self.L_on_grid.size2_in(0)
        tau = np.arange(1, self.n_out + 1) / self.n_out
        p = np.tile(P_full, (block, 1))
        out = []
        for lo in range(0, self.n_out, block):
            hi = min(lo + block, self.n_out)
            t, xb = tau[lo:hi], x[lo:hi]
            if hi - lo < block:                          # the last block, padded with its last point
                t = np.concatenate([t, np.full(block - len(t), t[-1])])
                xb = np.concatenate([xb, np.repeat(xb[-1:], block - len(xb), axis=0)])
            out.append(call_into(self.L_on_grid, {"t": t, "x": xb, "p": p}, ["L"])["L"][:hi - lo])
        return np.concatenate(out)

    def parameters(self, P, t_start, duration):
        """p_full = [P, t_a, delta, L values (zeros unless L is constant)]."""
        Lc = np.zeros(9) if self.L_values is None else self.L_values
        return np.concatenate([P, [t_start, duration], Lc])


def reference_state(model, n_x):
    """CVODES integrates x - reference_state: the model's states less their declared references
    (``StateLayout.reference``: a scalar's reference, the identity for a tensor) and det F less 1.

    Its error test is relative to each state's size, and near the reference these are 1 plus
    elastic strains of 1e-3: taken as they are, rtol 1e-10 would hold a volume ratio's deviation
    from 1, on which the pressure hangs, to only 1e-7 of itself.  The deviations are held to rtol
    of their own size.
    """
    offset = np.zeros(n_x)
    offset[:model.n_x] = model.layout.reference()
    offset[model.n_x] = 1.0                           # J = det F
    return offset


def _symbols(n_x, n_p):
    return (ca.SX.sym("tau"), ca.SX.sym("x", n_x), ca.SX.sym("p", n_p), ca.SX.sym("t_a"), ca.SX.sym("delta"),
            ca.SX.sym("L_const", 9))


def _coupled_L(cas, step, t, s, xs, ps, coupling, model, depends, L_const):
    """The step's L with the coupling's components set from its states, and its extra rates.

    ``t`` is global time, ``s`` the time since the step started (what a step on the local
    clock reads).  An L that depends on none of ``depends`` is replaced by the symbols
    ``L_const``; its values are returned beside it (else None).  ``xs``: the model's states,
    J, gamma, then the coupling's.
    """
    n = model.n_x
    L = [ca.SX(v) if isinstance(v, (int, float)) else v for v in step.L(s if step.clock == "local" else t)]
    if coupling is not None:
        y = xs[n + 2:n + 2 + len(coupling.names)]
        for name, value in coupling.L(y, t).items():
            if name not in L_INDEX:
                raise ValueError(f"coupling sets {name!r}, which is not one of {', '.join(L_INDEX)}")
            L[L_INDEX[name]] = value
    Lv = ca.vertcat(*L)
    values = None
    if L_const is not None and not ca.depends_on(Lv, depends):
        values = np.array(ca.evalf(Lv), dtype=float).reshape(9)
        Lv = L_const
    if coupling is None:
        return Lv, values, []
    T = cas.stress_expr(xs[:n], ps)
    Td = {name: T[i] for i, name in enumerate(model.stress_names)}
    Td["p"] = mean_pressure(Td["T11"], Td["T22"], Td["T33"])
    dy = coupling.rhs(y, Td, t)
    dissipation = cas.energetics_expr(xs[:n], Lv, ps)[model.numpy.ENERGETICS_NAMES.index("dissipation")]
    return Lv, values, [ca.vertcat(*dy), dissipation]


def _rates(recorder, step, coupling, model, t, s, xs, ps, depends, L_const):
    """The ODE of a step: the model's rates, J' = J tr L, gamma' = L12, then the coupling's."""
    n = model.n_x
    Lv, values, extra = _coupled_L(recorder, step, t, s, xs, ps, coupling, model, depends, L_const)
    f = recorder.rhs_expr(xs[:n], Lv, ps)
    ode = ca.vertcat(f, xs[n] * (Lv[0] + Lv[4] + Lv[8]), Lv[1], *extra)
    return ode, Lv, values


def step_dae(model, externals, step, coupling, ts, xs, ps, name="ode"):
    """One step's ODE in real time t, for tests and for callers with their own integrator: a dae
    dict on the SX graph (externals None) or the compiled oracle Function; and its L(t, x).  A step
    on the local clock starts at t = 0 here."""
    rec = Recorder(externals, model.n_x)
    ode, Lv, _ = _rates(rec, step, coupling, model, ts, ts, xs, ps, None, None)
    if externals is None:
        return {"x": xs, "p": ps, "t": ts, "ode": on_sx_graph(model, rec, ode)}, Lv
    return oracle(name, rec, ts, xs, ps, ode), Lv


def build_step(model, externals, step, coupling, n_x, n_out, options) -> BuiltStep:
    """The step's integrator over tau in [0, 1] with ``n_out`` equally spaced outputs (built once
    per structure, output count, graph and options).

    The same step object with the same Model and coupling objects is found again without writing
    its ODE (``step.built``): a repeated path's cycles reuse their steps' objects, so each is built
    once.
    """
    by_object = (id(model), id(coupling), externals is None, n_x, n_out, tuple(sorted(options.items())))
    known = step.built.get(by_object)
    if known is not None and known[0] is model and known[1] is coupling:
        return known[2]
    tau, zs, ps, ta, dl, L_const = _symbols(n_x, len(model.parameter_names))
    offset = reference_state(model, n_x)
    xs = zs + ca.DM(offset)             # the model's states; CVODES's are zs (``reference_state``)
    ts = ca.SX.sym("t")                 # L(t) and the coupling see a symbol (they may differentiate in t)
    ss = ca.SX.sym("s")                 # the time since the step started, for a step on the local clock
    rec = Recorder(externals, model.n_x)
    ode, Lv, values = _rates(rec, step, coupling, model, ts, ss, xs, ps, ca.vertcat(ts, ss, zs), L_const)
    structure = _structure(rec, ode, Lv)
    key = ("sx" if externals is None else "compiled", tuple(kind for kind, _, _ in rec.calls), structure, n_x,
           n_out, tuple(sorted(options.items())))

    def make():
        in_tau, in_s = rec.substitute(ts, ta + tau * dl), rec.substitute(ss, tau * dl)
        ode_tau, L_tau = dl * in_s(in_tau(ode)), in_s(in_tau(Lv))
        p_full = ca.vertcat(ps, ta, dl, L_const)
        grid = np.arange(1, n_out + 1) / n_out
        if externals is None:
            dae = {"x": zs, "p": p_full, "t": tau, "ode": on_sx_graph(model, rec, ode_tau)}
        else:
            dae = oracle("step_ode", rec, tau, zs, p_full, ode_tau)
        integ = ca.integrator("step", "cvodes", dae, 0.0, grid, options)
        x_model = ca.SX.sym("x", n_x)
        L = ca.Function("L", [tau, x_model, p_full], [ca.substitute(L_tau, zs, x_model - ca.DM(offset))],
                        ["t", "x", "p"], ["L"])
        # a map's build grows with its length (23 ms for 20,000), so L on the grid goes in blocks
        return BuiltStep(integ, L, values, n_out, offset,
                         L_on_grid=None if values is not None else L.map(min(n_out, _L_BLOCK)))

    built = remember(model, key, make)
    built = built if values is None else dataclasses.replace(built, L_values=values)
    step.built[by_object] = (model, coupling, built)        # holds the model and coupling: their ids stay theirs
    return built


def _structure(recorder, ode, Lv):
    """The exact key of an ODE written through ``recorder``: it, its L and the recorded arguments."""
    return exact_key(ode, Lv, *(a for _, args, _ in recorder.calls for a in args))


def exact_key(*expressions):
    """A key that tells SX expressions apart by every bit of their constants: their serialised graph.

    ``str`` of an SX prints constants to 6 digits, so two couplings with H = 0.05 and
    0.05000004 would print alike and share a step built for the first.
    """
    exprs = [ca.SX(e) for e in expressions]
    free = ca.symvar(ca.vertcat(*[ca.vec(e) for e in exprs])) if exprs else []
    return hashlib.sha256(ca.Function("key", free, exprs).serialize().encode()).hexdigest()


def remember(model, key, make):
    """``model.built_steps[key]``, made by ``make()`` when absent; the last ``_CACHED_STEPS`` used are kept."""
    cache = model.built_steps
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    cache[key] = made = make()
    if len(cache) > _CACHED_STEPS:
        cache.popitem(last=False)
    return made
