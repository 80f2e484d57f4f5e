"""Running a layer: its integration in chunks, its series and profiles, and its failures.

The run is cut into ``profile_samples`` chunks of equal duration, each ``per_chunk`` outputs of
one CVODES integrator built once (``layer_ode``); a profile is written at every chunk's end.
A chunk that fails, or whose rows break a cell's invariants, raises ``LayerRunError`` naming the
time, the cell and its state, with every chunk before it in ``.partial``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..drivers.coupling import L_INDEX
from ..drivers.strain_path import externals_for, state_violation
from ..drivers.sundials import said
from ..runtime.csv_table import write_table
from .layer import Layer, LayerError
from .layer_ode import LayerGeometry, layer_ode

__all__ = ["LayerResult", "LayerRunError", "SERIES", "run_layer"]

#: the series' columns, in order (``u`` and ``udot`` only with a block on top)
SERIES = ("t", "step", "h", "v_top", "u", "udot", "kinetic_energy", "stored_energy", "dissipated", "work",
          "energy_residual")


class LayerRunError(RuntimeError):
    """A failed layer run: says when, where and in which state, and keeps what was computed."""

    def __init__(self, message, partial):
        super().__init__(message)
        self.partial = partial


@dataclass
class LayerResult:
    """``series``: one value per output time per column of ``SERIES``; ``profiles``: per profile
    time (rows), per cell: ``y`` (centre height), ``v`` (centre velocity), ``L12`` and every state,
    stress and output column of the model; ``times``: the profile times."""

    layer: Layer
    series: dict
    profile_times: np.ndarray
    profiles: dict
    notes: list = field(default_factory=list)

    def profile_columns(self):
        """The profile file's columns after t and cell: y, v, L12, then the model's."""
        return list(self.profiles)

    def write_series(self, path):
        """NAME.csv: one row per output time, the columns of ``SERIES`` that this layer has."""
        names = [c for c in SERIES if c in self.series]
        write_table(path, names, np.column_stack([self.series[c] for c in names]))

    def write_profiles(self, path):
        """NAME_profiles.csv, long format: one row per profile time and cell (1 at the bottom)."""
        times, n = len(self.profile_times), self.layer.cells
        names = self.profile_columns()
        table = np.column_stack([np.repeat(self.profile_times, n), np.tile(np.arange(1.0, n + 1), times)]
                                + [np.asarray(self.profiles[c]).reshape(-1) for c in names])
        write_table(path, ["t", "cell"] + names, table)


def run_layer(model, layer: Layer, x0, P, steps, samples=1000, rtol=1e-6, atol=1e-12, graph="auto",
              max_num_steps=200_000) -> LayerResult:
    """The layer from every cell at state ``x0`` (the model's states) with parameters ``P``; with
``start = "rest"``, x0's unimodular tensor (an elastic distortion) is the identity.

    ``steps``: a duration in s, or a sequence of (duration, label) run one after another (a path's
    [[step]] tables).  The whole is cut into about ``profile_samples`` chunks of equal duration (at
    least one per step), each with ``ceil(samples / profile_samples)`` outputs of one integrator.
    """
    why = layer.unavailable()
    if why is not None:
        raise LayerError(f"{layer.source}: {why}")
    steps = [(steps, "")] if isinstance(steps, (int, float)) else [(d, str(label)) for d, label in steps]
    for k, (duration, label) in enumerate(steps):
        if isinstance(duration, bool) or not (isinstance(duration, (int, float)) and math.isfinite(duration)
                                               and duration > 0):
            raise LayerError(f"{layer.source}: step {k + 1}{f' ({label})' if label else ''}: duration = "
                             f"{duration!r} s must be a finite number > 0")
    P = np.asarray(P, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    n = layer.cells
    X0 = np.tile(x0, (n, 1))
    if layer.start == "rest" and model.layout.tensor is not None:      # at rest: no elastic distortion
        X0[:, model.layout.tensor_slice] = model.layout.reference()[model.layout.tensor_slice]
    rho0 = np.asarray(model.numpy.density(X0, P), dtype=float).reshape(n)
    geometry = LayerGeometry.of(layer, rho0)
    total = sum(d for d, _ in steps)
    per_chunk = max(1, math.ceil(samples / layer.profile_samples))
    # the sparse LU (csparse): the Jacobian is block-banded, and a dense one costs twice as much at 16 cells
    options = {"abstol": atol, "reltol": rtol, "max_num_steps": int(max_num_steps), "linear_solver": "csparse",
               "disable_internal_warnings": True, "show_eval_warnings": False}
    system = layer_ode(model, layer, geometry, externals_for(model, graph), per_chunk, options)
    v0 = layer.start_rate() * geometry.node_heights()
    if layer.top == "block" and layer.udot0 is not None:
        v0[-1] = layer.udot0
    if layer.top == "velocity":
        v0[-1] = layer.v
    z = system.state(X0, v0)
    run = _Rows(model, layer, geometry, system, P, z)
    t_a = 0.0
    for k, (duration, label) in enumerate(steps):
        chunks = max(1, round(layer.profile_samples * duration / total))
        dt = duration / chunks
        named = f"step {k + 1}{f' ({label})' if label else ''}"
        for c in range(chunks):
            start = t_a + c * dt
            try:
                rows = system.run(run.z, np.concatenate([P, [dt]]))
            except RuntimeError as exc:
                raise LayerRunError(f"{layer.source}: {named}: the integration failed after t = {start!r} s: "
                                    f"{said(exc)}", run.result()) from exc
            t = start + dt * np.arange(1, per_chunk + 1) / per_chunk
            bad = _violation(model, system, rows, rho0, P)
            if bad is not None:
                j, cell, what = bad
                run.add(t[:j], rows[:j], k, profile=False)
                state = system.cells(rows[j])[cell].tolist()
                raise LayerRunError(f"{layer.source}: {named}: cell {cell + 1}: {what} at t = {float(t[j])!r} s, "
                                    f"state {state}; the integrator no longer holds the state (a tighter rtol may)",
                                    run.result())
            run.add(t, rows, k)
        t_a += duration
    return run.result()


class _Rows:
    """The rows integrated so far: times, states, the step of each, and which rows are profiles."""

    def __init__(self, model, layer, geometry, system, P, z0):
        self.model, self.layer, self.geometry, self.system, self.P = model, layer, geometry, system, P
        self.T, self.Z, self.S, self.profile_rows, self.z = [np.array([0.0])], [z0[None]], [np.array([0])], [0], z0
        self.count = 1

    def add(self, t, rows, step, profile=True):
        if not len(t):
            return
        self.T.append(t), self.Z.append(rows), self.S.append(np.full(len(t), step))
        self.count += len(t)
        if profile:
            self.profile_rows.append(self.count - 1)
        self.z = rows[-1]

    def result(self):
        return _result(self.model, self.layer, self.geometry, self.system, self.P, np.concatenate(self.T),
                       np.concatenate(self.Z), np.concatenate(self.S), np.array(self.profile_rows))


def _violation(model, system, rows, rho0, P):
    """(row, cell, what) of the first cell state in ``rows`` that breaks the model's invariants
    (the cells keep their height, so each keeps its density), else None."""
    n = system.n_cells
    X = system.cells(rows).reshape(-1, system.n_x)
    finite = np.isfinite(rows)
    if not np.all(finite):
        k = int(np.flatnonzero(~np.all(finite, axis=1))[0])
        j = int(np.flatnonzero(~finite[k])[0])
        if j >= n * system.n_x:
            return k, n - 1, "a node velocity or the energy account that is not a finite real number"
        return k, j // system.n_x, "a state that is not a finite real number"
    full = np.column_stack([X, np.ones(len(X))])
    bad = state_violation(model, full, np.tile(rho0, len(rows)), P)
    if bad is None:
        return None
    k, what = bad
    return k // n, k % n, what


def _result(model, layer, geometry, system, P, t, Z, steps, at):
    """The series at every row and the profiles at rows ``at``."""
    X = system.cells(Z)                                  # (rows, N, n_x)
    v = system.velocities(Z)                             # (rows, N + 1)
    u, dissipated, work = system.tail(Z)
    rows, n = X.shape[0], system.n_cells
    L = np.zeros((rows, n, 9))
    L[:, :, L_INDEX["L12"]] = (v[:, 1:] - v[:, :-1]) / geometry.h
    kinetic = 0.5 * np.sum(geometry.M_inertia * v ** 2, axis=1)
    energy = np.asarray(model.numpy.energy(X, P), dtype=float).reshape(rows, n)
    stored = np.sum(energy * geometry.h, axis=1)
    residual = kinetic + stored + dissipated - work - (kinetic[0] + stored[0])
    series = {"t": t, "step": steps + 1.0, "h": np.full(rows, float(np.sum(geometry.h))), "v_top": v[:, -1]}
    if layer.top == "block":
        series.update(u=u, udot=v[:, -1])
    series.update(kinetic_energy=kinetic, stored_energy=stored, dissipated=dissipated, work=work,
                  energy_residual=residual)
    kernels = model.kernels()
    Xp, Lp = X[at].reshape(-1, system.n_x), L[at].reshape(-1, 9)
    profiles = {"y": np.tile(geometry.node_heights()[:-1] + 0.5 * geometry.h, (len(at), 1)),
                "v": 0.5 * (v[at, 1:] + v[at, :-1]), "L12": L[at][:, :, L_INDEX["L12"]]}
    shape = (len(at), n)
    for k, name in enumerate(model.state_names):
        profiles[name] = X[at][:, :, k]
    stress = np.asarray(kernels.stress(Xp, P))
    for k, name in enumerate(model.stress_names):
        profiles[name] = stress[:, k].reshape(shape)
    outputs = np.asarray(kernels.outputs(Xp, Lp, P))
    for k, name in enumerate(model.output_names):
        profiles.setdefault(name, outputs[:, k].reshape(shape))
    return LayerResult(layer, series, t[at], profiles)
