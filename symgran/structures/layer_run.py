"""Running a layer: its integration in chunks, its series and profiles, and its failures.

The run is cut into ``profile_samples`` chunks of equal duration, each ``per_chunk`` outputs of
one integrator built once (``layer_ode``: CVODES, or IDAS for a DAE); a profile is written at
every chunk's end.  A held chunk that IDAS fails is run again output by output, restarted where
it fails (``_Chunks``).  A chunk that fails all the same, or whose rows break a cell's invariants,
raises ``LayerRunError`` naming the time, the cell and its state, with every output before it in
``.partial``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..drivers.coupling import L_INDEX
from ..drivers.strain_path import externals_for, state_violation
from ..drivers.sundials import said
from ..runtime.csv_table import write_table
from .layer import Layer, LayerError, top_velocity
from .layer_ode import LayerGeometry, layer_ode
from .profile_start import profile_start

__all__ = ["LayerResult", "LayerRunError", "SERIES", "profile_columns", "run_layer", "folds", "stretch", "until_keys"]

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
    time (rows), per cell: ``y`` (centre height), ``v`` (centre velocity), ``dy`` (height), ``L12``,
    ``L22`` and every state, stress and output column of the model; ``profile_times``: their times."""

    layer: Layer
    series: dict
    profile_times: np.ndarray
    profiles: dict
    notes: list = field(default_factory=list)

    def write_series(self, path):
        """NAME.csv: one row per output time, the columns of ``SERIES`` that this layer has."""
        names = [c for c in SERIES if c in self.series]
        write_table(path, names, np.column_stack([self.series[c] for c in names]))

    def write_profiles(self, path):
        """NAME_profiles.csv, long format: one row per profile time and cell (1 at the bottom)."""
        times, n = len(self.profile_times), self.layer.cells
        names = list(self.profiles)                      # in the order of ``profile_columns``
        table = np.column_stack([np.repeat(self.profile_times, n), np.tile(np.arange(1.0, n + 1), times)]
                                + [np.asarray(self.profiles[c]).reshape(-1) for c in names])
        write_table(path, ["t", "cell"] + names, table)


def run_layer(model, layer: Layer, x0, P, steps, samples=1000, rtol=1e-6, atol=1e-12, graph="auto",
              max_num_steps=200_000, start_profile=None) -> LayerResult:
    """The layer from every cell at state ``x0`` (the model's states) with parameters ``P``; with
    ``start = "rest"``, x0's unimodular tensor (an elastic distortion) is the identity.

    ``start_profile``: (X, v) or (X, v, dm) in place of ``layer.start``: each cell's state X (N, n_x),
    the N + 1 node velocities v (the bottom's 0) and the cells' masses per area dm (by default those
    of cells H / N high), e.g. a steady profile (``steady_profile``); with held heights each cell's
    volumetric scalar is solved again for its overburden, its mass kept.

    ``steps``: a duration in s, or a sequence of (duration, label) or (duration, label, until) run
    one after another (a path's [[step]] tables).  ``until``: {series column: value} ends the step at
    the first output where the column has crossed the value from where the step began, {"steady":
    tol} where no cell state changes faster than tol per s (``until_keys``).  The whole is cut into
    about ``profile_samples`` chunks of equal duration (at least one per step and per piece of a
    table of the top's velocity), each with ``ceil(samples / profile_samples)`` outputs of one
    integrator; a step that ``until`` ends also writes a profile where it ends.
    """
    columns = profile_columns(model)
    if layer.map not in columns:
        raise LayerError(f"{layer.source}: map = {layer.map!r} is not a profile column of model {model.name!r}; "
                         f"its columns: {', '.join(columns)}")
    steps = _steps(layer, steps)
    P = np.asarray(P, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    n = layer.cells
    X0 = np.tile(x0, (n, 1))
    if start_profile is None and isinstance(layer.start, dict) and "steady_slope_deg" in layer.start:
        from .steady_profile import steady_start
        try:
            start_profile = steady_start(model, P, layer, x0)
        except ValueError as exc:
            raise LayerError(f"{layer.source}: start = {layer.start!r}: from the start state: {exc}") from exc
    if start_profile is None and isinstance(layer.start, dict) and "profile" in layer.start:
        start_profile = profile_start(model, P, layer)
    dm = None
    if start_profile is not None:
        X0, v_given, *given = (np.array(a, dtype=float) for a in start_profile)
        if X0.shape != (n, model.n_x) or v_given.shape != (n + 1,) or v_given[0] != 0 or len(given) > 1:
            raise LayerError(f"{layer.source}: start_profile must be the cells' states ({n}, {model.n_x}) and "
                             f"the {n + 1} node velocities, the bottom's 0, then optionally the {n} cells' "
                             f"masses; got {X0.shape} and {v_given.shape}")
        if given:
            dm = given[0]
            if dm.shape != (n,) or not np.all(np.isfinite(dm) & (dm > 0)):
                raise LayerError(f"{layer.source}: start_profile's masses must be {n} finite numbers > 0 "
                                 f"kg/m^2; got {dm.tolist()}")
    elif layer.start == "rest" and model.layout.tensor is not None:      # at rest: no elastic distortion
        X0[:, model.layout.tensor_slice] = model.layout.reference()[model.layout.tensor_slice]
    X0, geometry = _start(model, layer, X0, P, dm)
    rho0 = np.asarray(model.numpy.density(X0, P), dtype=float).reshape(n)
    total = sum(d for d, _, _ in steps)
    per_chunk = max(1, math.ceil(samples / layer.profile_samples))
    # the sparse LU (csparse): the Jacobian is block-banded, and a dense one costs twice as much at 16 cells
    options = {"abstol": atol, "reltol": rtol, "max_num_steps": int(max_num_steps), "linear_solver": "csparse",
               "disable_internal_warnings": True, "show_eval_warnings": False}
    held = layer.vertical == "held"
    chunk = _Chunks(model, layer, geometry, externals_for(model, graph), per_chunk, options, P)
    system = chunk.system
    v0 = layer.start_rate() * geometry.node_heights() if start_profile is None else v_given
    if layer.top == "block" and layer.udot0 is not None:
        v0[-1] = layer.udot0
    if layer.top == "velocity":
        _, b, top, own = layer.top_pieces(steps[0][0])[0]
        v0[-1] = top_velocity(top, 0.0, 0.0, b if own else steps[0][0])
    z = system.state(X0, v0)
    if held:      # the freed rates of the start, for its row (IDAS solves them again at each call)
        try:
            z = _freed_rates(system, z, P)
        except RuntimeError as exc:
            raise LayerError(f"{layer.source}: at the start: {exc}") from exc
    run = _Rows(model, layer, geometry, system, P, z)
    for k, (duration, label, until) in enumerate(steps):
        named = f"step {k + 1}{f' ({label})' if label else ''}"
        t_step, begin = run.t, run.z                     # the step's start and its first row
        pieces = layer.top_pieces(duration) if layer.top == "velocity" else [(0.0, duration, None, False)]
        for a, b, top, own in pieces:
            # the top's clock: its start and duration, and a table's piece's values at its ends
            clock = (t_step + a, b - a, top.start, top.end) if own else (t_step, duration, 0.0, 0.0)
            if top is not None:         # the top at its prescribed velocity where each piece starts
                run.set_top(top_velocity(top, t_step + a, *clock[:2]), geometry.M_inertia[-1])
            chunks = max(1, round(layer.profile_samples * (b - a) / total))
            dt = (b - a) / chunks
            for c in range(chunks):
                start = run.t
                t = start + dt * np.arange(1, per_chunk + 1) / per_chunk
                try:
                    rows = chunk(run.z, dt, start, clock)
                except _ChunkFailure as exc:
                    run.add(t[:len(exc.rows)], exc.rows, k, profile=False)
                    raise LayerRunError(f"{layer.source}: {named}: the integration failed after t = {run.t!r} s: "
                                        f"{said(exc)}", run.result()) from exc
                bad = _violation(model, system, rows, rho0, P)
                if bad is not None:
                    j, cell, what = bad
                    run.add(t[:j], rows[:j], k, profile=False)
                    state = system.cells(rows[j])[cell].tolist()
                    raise LayerRunError(f"{layer.source}: {named}: cell {cell + 1}: {what} at t = "
                                        f"{float(t[j])!r} s, state {state}; the integrator no longer "
                                        f"holds the state (a tighter rtol may)", run.result())
                hit = _until_row(run, begin, rows, t, until)
                if hit is not None:
                    run.add(t[:hit], rows[:hit], k, profile=True)
                    break
                run.add(t, rows, k)
            else:
                continue
            break
        else:
            if until:
                run.notes.append(f"{layer.source}: {named}: until {until} was not reached within its duration "
                                 f"{duration!r} s")
    return run.result()


def until_keys(layer):
    """What a layer step's ``until`` may name: the series' columns of this layer, and steady."""
    return tuple(c for c in SERIES if c not in ("t", "step", "energy_residual")
                 and (c not in ("u", "udot") or layer.top == "block")) + ("steady",)


def _steps(layer, steps):
    """[(duration, label, until)] of a duration or of (duration, label[, until]) tuples, checked."""
    steps = [(steps, "", {})] if isinstance(steps, (int, float)) else [
        (s[0], str(s[1]), dict(s[2]) if len(s) > 2 else {}) for s in steps]
    keys = until_keys(layer)
    for k, (duration, label, until) in enumerate(steps):
        named = f"{layer.source}: step {k + 1}{f' ({label})' if label else ''}"
        if isinstance(duration, bool) or not (isinstance(duration, (int, float)) and math.isfinite(duration)
                                               and duration > 0):
            raise LayerError(f"{named}: duration = {duration!r} s must be a finite number > 0")
        for key, value in until.items():
            if key not in keys:
                raise LayerError(f"{named}: until.{key}: not a quantity of this layer; use one of {', '.join(keys)}")
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)) \
                    or (key == "steady" and not value > 0):
                raise LayerError(f"{named}: until.{key} = {value!r} must be a finite number"
                                 + (" > 0 (a rate, per s)" if key == "steady" else ""))
    return steps


def _until_row(run, begin, rows, t, until):
    """The number of ``rows`` (at times t) to keep: up to and with the first at which the step's
    ``until`` holds, judged from the step's first row ``begin`` (None: not reached); 0 where it
    holds at the step's start.  The rows before ``rows`` were checked, and did not reach it, so
    only the step's first row and the last row kept (``run.z``, at ``run.t``) are needed."""
    if not until:
        return None
    series = _series(run.model, run.layer, run.geometry, run.system, run.P, np.concatenate([begin[None], rows]))
    first = None
    for key, value in until.items():
        if key == "steady":
            Z = np.concatenate([run.z[None], rows])
            X = np.concatenate([run.system.cells(Z).reshape(len(Z), -1), run.system.J(Z)], axis=1)
            rate = np.max(np.abs(np.diff(X, axis=0)), axis=1) / np.diff(np.concatenate([[run.t], t]))
            hits = np.flatnonzero(rate < value) + 1
        else:
            q = series[key]
            s0 = np.sign(q[0] - value)
            hits = np.flatnonzero(np.sign(q[1:] - value) != s0) + 1 if s0 != 0 else np.array([0])
        if len(hits):
            first = int(hits[0]) if first is None else min(first, int(hits[0]))
    return first


class _Rows:
    """The rows integrated so far: times, states, the step of each, and which rows are profiles."""

    def __init__(self, model, layer, geometry, system, P, z0):
        self.model, self.layer, self.geometry, self.system, self.P = model, layer, geometry, system, P
        self.T, self.Z, self.S, self.profile_rows, self.z = [np.array([0.0])], [z0[None]], [np.array([0])], [0], z0
        self.count, self.t, self.notes = 1, 0.0, []

    def add(self, t, rows, step, profile=True):
        """Rows at times t, of step number ``step``; the last one a profile (``profile``) if not yet."""
        if len(t):
            self.T.append(t), self.Z.append(rows), self.S.append(np.full(len(t), step))
            self.count += len(t)
            self.z, self.t = rows[-1], float(t[-1])
        if profile and self.profile_rows[-1] != self.count - 1:
            self.profile_rows.append(self.count - 1)

    def set_top(self, value, mass):
        """The current row with a prescribed top moving at ``value``; a jump of its velocity is an
        impulse, whose work is the jump of its kinetic energy."""
        z, slot = self.z.copy(), self.system.slots[-1]
        _, _, work = self.system.tail(z)
        z[self.system.n_diff - 1] = work + 0.5 * mass * (value ** 2 - z[slot] ** 2)
        z[slot] = value
        self.z = z

    def result(self):
        out = _result(self.model, self.layer, self.geometry, self.system, self.P, np.concatenate(self.T),
                      np.concatenate(self.Z), np.concatenate(self.S), np.array(self.profile_rows))
        out.notes.extend(self.notes)
        return out


RESTARTS = 12             # halvings of an output interval, at each of which a failed IDAS restarts
STRETCH_STEP = 1e-6        # 1/s: the one-sided differences in c = -L22 that measure a hold's slopes
STRETCH_RANGE = (1e-2, 1e2)  # where a stretch is kept: it conditions IDAS's Newton iteration only
FOLD_POINTS = 41           # where a hold's slope is sampled, on either side of a failed freed rate


class _ChunkFailure(RuntimeError):
    """A chunk that failed: ``rows``, its outputs computed before the failure."""

    def __init__(self, message, rows):
        super().__init__(message)
        self.rows = rows


class _Chunks:
    """One chunk of ``per_chunk`` outputs of the layer's integrator, called as
    ``chunk(z, duration, t0, clock)`` -> rows (per_chunk, size).

    With held heights each call is given each cell's stretch (``stretch``) at its start.  Where
    IDAS fails on a chunk (its Newton iteration near a cell at rest: there |D'| of (31), and with
    it Gamma (32) and I (23), has its kink in the velocities and in c), the chunk is run again output
    by output on an integrator of one output, built then, each output restarted in halves where it
    fails, down to 2**-RESTARTS of it, each restart with every freed rate solved afresh
    (``_freed_rates``) and the stretches measured again.  The same input restarts at the same
    places: the result depends on the input only."""

    def __init__(self, model, layer, geometry, externals, per_chunk, options, P):
        self.build = lambda n_out: layer_ode(model, layer, geometry, externals, n_out, options)
        self.system, self.P, self.single = self.build(per_chunk), P, None

    def __call__(self, z, dt, t0, clock):
        system = self.system
        if not system.held:
            try:
                return system.run(z, system.parameters(self.P, dt, t0, clock))
            except RuntimeError as exc:
                raise _ChunkFailure(said(exc), np.zeros((0, system.size))) from exc
        try:
            return system.run(z, system.parameters(self.P, dt, t0, clock, stretch(system, z, self.P)))
        except RuntimeError:
            pass
        if self.single is None:
            self.single = self.build(1)
        rows, step = [], dt / system.n_out
        for j in range(system.n_out):
            try:
                z = self._restarting(z, step, t0 + j * step, clock, 0)
            except RuntimeError as exc:
                raise _ChunkFailure(said(exc), np.array(rows).reshape(len(rows), system.size)) from exc
            rows.append(z)
        return np.array(rows)

    def _restarting(self, z, dt, t0, clock, halvings):
        """The row dt after z on the one-output integrator; where IDAS fails, in two halves."""
        one = self.single
        try:
            return one.run(z, one.parameters(self.P, dt, t0, clock, stretch(one, z, self.P)))[-1]
        except RuntimeError as exc:
            if halvings >= RESTARTS:
                raise RuntimeError(f"{said(exc)} (and again from each restart down to {dt!r} s)"
                                   f"{_said_folds(one, z, self.P)}") from exc
        z = self._restarting(_freed_rates(one, z, self.P), dt / 2, t0, clock, halvings + 1)
        return self._restarting(z, dt / 2, t0 + dt / 2, clock, halvings + 1)


def _hold(system, row, P):
    """Each held cell's hold at ``row`` as a function of its c = -L22: d/dt T22 + alpha (T22 - target),
    from the generated stress rate at the cell's L12 and L22 = -c; ``of(c)`` for all cells (c: N
    values), ``of(c, i)`` for cell i alone (c: a number)."""
    model, n = system.model, system.n_cells
    k22 = list(model.stress_names).index("T22")
    X, v, h = system.cells(row), system.velocities(row), system.heights(row)
    L = np.zeros((n, 9))
    L[:, L_INDEX["L12"]] = (v[1:] - v[:-1]) / h
    drift = system.alpha * (np.asarray(model.numpy.stress(X, P))[:, k22] - system.targets)

    def of(c, i=None):
        cells = slice(None) if i is None else slice(i, i + 1)
        M = L[cells].copy()
        M[:, L_INDEX["L22"]] = -np.asarray(c, dtype=float)
        value = np.asarray(model.numpy.stress_rate(X[cells], M, P))[:, k22] + drift[cells]
        return value if i is None else float(value[0])
    return of


def folds(system, row, P, points=FOLD_POINTS):
    """[(cell, L22, L22 at the fold)] of the held cells whose hold (``_hold``) is not monotone in
    their freed rate within twice its size (at least 1e-3 /s) on either side of it at ``row``: the
    fold nearest to it, where two freed rates merge and the hold's slope vanishes (index 1 of the
    DAE breaks down, so IDAS's Newton iteration fails at any step size)."""
    hold, c0 = _hold(system, row, P), -row[list(system.w_slots)]
    c = c0 + np.linspace(-2.0, 2.0, points)[:, None] * np.maximum(np.abs(c0), 1e-3)     # (points, N)
    slope = np.sign(np.diff(np.array([hold(ck) for ck in c]), axis=0))
    found = []
    for i in range(system.n_cells):
        turns = c[1:-1, i][slope[1:, i] * slope[:-1, i] < 0]
        if len(turns):
            found.append((i + 1, -float(c0[i]), -float(turns[np.argmin(np.abs(turns - c0[i]))])))
    return found


def _said_folds(system, row, P):
    """Words for ``folds`` at the last row IDAS could not leave ("" where there is none)."""
    found = folds(system, row, P)
    if not found:
        return ""
    cells = "; ".join(f"cell {i}: L22 = {L22:.6g} /s, a fold at {at:.6g} /s" for i, L22, at in found[:3])
    return (f"; the hold of T22 at the overburden is not monotone in the freed rate beside it ({cells}"
            f"{'; ...' if len(found) > 3 else ''}): there two freed rates merge, and the layer has no fold "
            f"follower")


def stretch(system, row, P):
    """Each held cell's stretch k_i at ``row``: the ratio of its hold's slopes in c = -L22 on the
    dilation and the compaction side of c = 0 (the kink of <-D.I> in (28)), from one-sided
    differences of the generated stress rate, kept in STRETCH_RANGE; 1 where the slopes differ in
    sign.  Written in w, c = k w on the compaction side, the hold has one slope on both sides
    (``layer_ode``)."""
    hold, e = _hold(system, row, P), STRETCH_STEP
    at0 = hold(np.zeros(system.n_cells))
    d_plus, d_minus = (hold(np.full(system.n_cells, e)) - at0) / e, (at0 - hold(np.full(system.n_cells, -e))) / e
    same = d_plus * d_minus > 0
    ratio = np.where(same, d_minus / np.where(same, d_plus, 1.0), 1.0)
    return np.clip(ratio, *STRETCH_RANGE)


def _freed_rates(system, row, P):
    """``row`` with each held cell's freed rate L22 solved: the root c = -L22 of its hold (``_hold``),
    by Brent's method between c = 0 and the first of +-1e-12, +-1e-11, ... +-100 that brackets it."""
    from scipy.optimize import brentq
    hold, n = _hold(system, row, P), system.n_cells
    r0 = hold(np.zeros(n))
    ends = [s * 10.0 ** e for e in range(-12, 3) for s in (1.0, -1.0)]
    brackets = np.array([np.sign(hold(np.full(n, end))) != np.sign(r0) for end in ends])     # (ends, N)
    row = row.copy()
    for i in range(n):
        if r0[i] == 0:
            c = 0.0
        elif not brackets[:, i].any():
            raise RuntimeError(f"cell {i + 1}: no freed rate L22 within 100 /s holds T22 at its overburden")
        else:
            end = ends[int(np.argmax(brackets[:, i]))]
            c = brentq(lambda c: hold(c, i), 0.0, end, xtol=1e-300, rtol=4 * np.finfo(float).eps)
        row[system.w_slots[i]] = -c
    return row


def _start(model, layer, X0, P, dm=None):
    """The cells' start and the layer's masses (``dm``, or those of cells H / N high).  With
    ``vertical = "held"`` each cell's volumetric scalar is solved for T22 at its overburden, which
    depends on the masses above: repeated until the masses no longer change (to 1e-14)."""
    rho0 = np.asarray(model.numpy.density(X0, P), dtype=float).reshape(layer.cells)
    geometry = LayerGeometry.of(layer, rho0, dm)
    if layer.vertical != "held":
        return X0, geometry
    volumetric = model.layout.volumetric
    if len(volumetric) != 1:
        raise LayerError(f"{layer.source}: vertical = 'held' solves each cell's volumetric scalar for its "
                         f"overburden; model {model.name!r} declares {len(volumetric)} volumetric scalars, not 1")
    X = X0.copy()
    k22 = list(model.stress_names).index("T22")
    for _ in range(50):
        for i, target in enumerate(geometry.overburden()):
            X[i, volumetric[0]] = _solve_for(model, X[i], volumetric[0], k22, target, P, layer.source, i)
        rho = np.asarray(model.numpy.density(X, P), dtype=float).reshape(layer.cells)
        again = LayerGeometry.of(layer, rho, dm)
        if np.max(np.abs(again.dm - geometry.dm)) <= 1e-14 * np.max(again.dm):
            return X, again
        geometry = again
    raise LayerError(f"{layer.source}: the cells' masses and their overburden did not settle in 50 rounds")


def _solve_for(model, x, k, k22, target, P, source, cell):
    """The value of state ``k`` at which the cell's T22 is ``target`` (the rest of x kept): bracketed
    from the state's reference value outwards, then Brent's method."""
    from scipy.optimize import brentq
    group = next(g for g in model.layout.scalars if g["index"] == k)

    def excess(value):
        y = x.copy()
        y[k] = value
        return float(np.asarray(model.numpy.stress(y, P))[k22]) - target
    lo = hi = float(group["reference"]) or 1.0
    for _ in range(60):
        if excess(hi) >= 0:
            break
        hi *= 1.5
    for _ in range(60):
        if excess(lo) <= 0:
            break
        lo *= 0.5
    if not excess(lo) <= 0 <= excess(hi):
        raise LayerError(f"{source}: cell {cell + 1}: no {group['name']} gives T22 = {target!r} Pa (its overburden)")
    return brentq(excess, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)


def profile_columns(model):
    """The profile file's columns after t and cell, in order: y, v, dy, L12, L22, then the model's states,
    stresses, outputs and energetics (a name met twice kept where it is first)."""
    names = ["y", "v", "dy", "L12", "L22", *model.state_names, *model.stress_names, *model.output_names,
             *model.numpy.ENERGETICS_NAMES]
    return list(dict.fromkeys(names))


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
    full = np.column_stack([X, system.J(rows).reshape(-1)])
    bad = state_violation(model, full, np.tile(rho0, len(rows)), P)
    if bad is None:
        return None
    k, what = bad
    return k // n, k % n, what


def _series(model, layer, geometry, system, P, Z):
    """The series' columns but t and step at rows Z, the energy residual from Z's first row."""
    X, v, h = system.cells(Z), system.velocities(Z), system.heights(Z)
    u, dissipated, work = system.tail(Z)
    kinetic = 0.5 * np.sum(geometry.M_inertia * v ** 2, axis=1)
    energy = np.asarray(model.numpy.energy(X.reshape(-1, system.n_x), P), dtype=float).reshape(h.shape)
    stored = np.sum(energy * h, axis=1)
    series = {"h": np.sum(h, axis=1), "v_top": v[:, -1]}
    if layer.top == "block":
        series.update(u=u, udot=v[:, -1])
    series.update(kinetic_energy=kinetic, stored_energy=stored, dissipated=dissipated, work=work,
                  energy_residual=kinetic + stored + dissipated - work - (kinetic[0] + stored[0]))
    return series


def _result(model, layer, geometry, system, P, t, Z, steps, at):
    """The series at every row and the profiles at rows ``at``."""
    X = system.cells(Z)                                  # (rows, N, n_x)
    v = system.velocities(Z)                             # (rows, N + 1)
    rows, n = X.shape[0], system.n_cells
    h = system.heights(Z)
    L = np.zeros((rows, n, 9))
    L[:, :, L_INDEX["L12"]] = (v[:, 1:] - v[:, :-1]) / h
    L[:, :, L_INDEX["L22"]] = system.L22(Z)
    series = {"t": t, "step": steps + 1.0, **_series(model, layer, geometry, system, P, Z)}
    kernels = model.kernels()
    Xp, Lp = X[at].reshape(-1, system.n_x), L[at].reshape(-1, 9)
    ha = h[at]
    profiles = {"y": np.cumsum(ha, axis=1) - 0.5 * ha, "v": 0.5 * (v[at, 1:] + v[at, :-1]), "dy": ha,
                "L12": L[at][:, :, L_INDEX["L12"]], "L22": L[at][:, :, L_INDEX["L22"]]}
    shape = (len(at), n)
    for k, name in enumerate(model.state_names):
        profiles[name] = X[at][:, :, k]
    stress = np.asarray(kernels.stress(Xp, P))
    for k, name in enumerate(model.stress_names):
        profiles[name] = stress[:, k].reshape(shape)
    outputs = np.asarray(kernels.outputs(Xp, Lp, P))
    for k, name in enumerate(model.output_names):
        profiles.setdefault(name, outputs[:, k].reshape(shape))
    energetics = np.asarray(kernels.energetics(Xp, Lp, P))
    for k, name in enumerate(model.numpy.ENERGETICS_NAMES):
        profiles.setdefault(name, energetics[:, k].reshape(shape))
    return LayerResult(layer, series, t[at], profiles)
