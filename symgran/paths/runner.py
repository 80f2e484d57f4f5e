"""Run a :class:`~symgran.paths.spec.Path` on the drivers, step by step, into one trajectory.

Each step (split at table breakpoints, so jumps and kinks restart the
integrator) runs as one driver call from where the previous ended: strain-rate
steps on CVODES (``StrainSegments``), steps with held quantities as the
index-1 DAE on IDAS (``run_mixed_path``).  ``until`` conditions are located on
the output grid: the step ends at the first output point where the quantity
has reached its value (or the state is steady), and the next step starts from
that computed point.  A :class:`~symgran.paths.spec.Repeat` runs its steps
cycle after cycle; its ``until`` is checked at each cycle's end.

The cost is linear in the number of steps run: the rows of every step are
collected raw and their outputs computed once at the end; a strain-rate step
that does not read global time runs on the local clock, so its sub-steps are
the same objects in every cycle and their integrators are built once.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..drivers import PathError, StrainStep, Trajectory
from ..drivers.coupling import sliding_block
from ..drivers.mixed import run_mixed_path
from ..drivers.rates import FreeDirections
from ..drivers.implicit_engine import run_implicit_step
from ..drivers.strain_path import StrainSegments, mass_of, partial_trajectory, state_violation
from ..drivers.sundials import said
from ..runtime.model import Model
from ..runtime.validate import InvalidInputError
from .domain import attribute_failure, domain_violation
from .progress import Progress
from .spec import ENGINE_NAMES, L_NAMES, Expression, Path, PathSpecError, Repeat, Table

__all__ = ["ENGINES", "DEFAULT_ENGINE", "PathResult", "ExpressionDomainError", "run_path", "initial_state"]

#: casadi: CVODES (strain-rate steps) and the IDAS DAE (held quantities), adaptive, compiled graphs.
#: implicit: fixed substeps of the material-point update (first order; the update an FE code embeds).
ENGINES = ENGINE_NAMES
DEFAULT_ENGINE = "casadi"


@dataclass
class PathResult:
    trajectory: Trajectory
    notes: list = field(default_factory=list)     # e.g. an `until` not reached within its duration


def initial_state(model: Model, P, initial: dict | None, source=""):
    """The [initial] table, read by the model's layout (``StateLayout.initial_state``): a named
    state, or components (a tensor's 33 component from det = 1 when omitted); None: the model's
    first named state, else each state's declared initial value.  Checked admissible at P."""
    where = f"{source}: initial" if source else "initial"
    layout = model.layout
    if initial is None:
        initial = {"state": next(iter(layout.named_states))} if layout.named_states else {}
    try:
        x = layout.initial_state(initial)
    except (ValueError, TypeError) as exc:
        key = ".state" if "state" in initial and len(initial) == 1 else ""
        raise PathSpecError(f"{where}{key}: {exc}") from exc
    try:
        return np.asarray(model.check_state(x, P), dtype=float).reshape(model.n_x)
    except InvalidInputError as exc:
        raise PathSpecError(f"{where}: {exc}") from exc


def _parameters(model, path):
    for key, value in path.parameters.items():
        at = path.at("parameters", key)
        try:
            model.parameters({key: value})
        except (InvalidInputError, TypeError, ValueError) as exc:
            raise PathSpecError(f"{at}: parameters.{key}: {exc}") from exc
    return model.parameters(path.parameters)


def _local(pieces_L):
    """Whether a sub-step's prescriptions read only the time since the step started (no `t`)."""
    return not any(isinstance(v, Expression) for v in pieces_L.values())


def _L_function(step, pieces_L, t_step, t_a, t_b, local):
    """L for one sub-step [t_a, t_b] of a step that started at t_step: prescribed components, J, spins;
    the rest 0 (or freed).  ``local``: a function of the time s since the sub-step started (the
    same for every cycle), else of global time t."""
    a = t_a - t_step

    def L_of(clock):
        L = [ca.SX(0.0) for _ in range(9)]
        for key, v in pieces_L.items():
            if local:     # s since the sub-step start; a table's piece spans the sub-step, the rest the step
                value = v.expr(clock, 0.0, t_b - t_a) if isinstance(step.L[key], Table) else \
                    v.expr(clock + a, 0.0, step.duration)
            else:
                t_start, dur = (t_a, t_b - t_a) if isinstance(step.L[key], Table) else (t_step, step.duration)
                value = v.expr(clock, t_start, dur)
            if key in L_NAMES:
                L[L_NAMES.index(key)] = value
            elif key == "J":
                Jt = ca.SX(value) if isinstance(value, float) else value
                rate = ca.jacobian(Jt, clock) / Jt / 3
                for k in (0, 4, 8):
                    L[k] = rate
            else:       # spin W_ij: L_ij = W, L_ji = -W on top of the freed symmetric part
                i, j = int(key[1]) - 1, int(key[2]) - 1
                L[3 * i + j] = value
                L[3 * j + i] = -value
        return L
    return L_of


def path_coupling(path):
    """The coupling of the path's [block] (the sliding block of (82)-(84)), or None."""
    block = path.block
    return None if block is None else sliding_block(block.H, block.rho_b, block.udot0, block.u0)


def held_targets(step, t_step):
    """The held targets of a step that started at t_step, as functions (t, v0) of the time and of the
    held value v0 at the step's start (the drivers' ``targets``)."""
    return {h: (lambda tg: (lambda ts, v0: tg.target(v0, ts, t_step, step.duration)))(step.held[h])
            for h in step.held}


def _check_J(step, pieces_L, t_step, t_a, t_b, J_now, label):
    if "J" not in pieces_L:
        return
    ts = ca.SX.sym("t")
    t_start, dur = (t_a, t_b - t_a) if isinstance(step.L["J"], Table) else (t_step, step.duration)
    value = pieces_L["J"].expr(ts, t_start, dur)
    J_start = float(ca.Function("J", [ts], [ca.SX(value) if isinstance(value, float) else value])(t_a))
    if not abs(J_start - J_now) <= 1e-9 * abs(J_now):
        raise PathSpecError(f"{label}: J(t) = {J_start!r} at the step start (t = {t_a!r}), but the path's J "
                            f"there is {J_now!r}; a prescribed J(t) must continue the path")


class ExpressionDomainError(PathError):
    """A prescribed expression that leaves its domain at a time its step reaches (``sqrt(1 - t)``
    past t = 1, a J(t) that reaches 0): a failed run, found before the sub-step is integrated.
    ``key`` names the prescribed component."""

    def __init__(self, message, partial, key):
        super().__init__(message, partial)
        self.key = key


CHECK_ROWS = 512            # rows appended between the vectorised checks of the states' invariants
THIS_STEP = "this step"     # what a driver's message calls the step the runner's prefix has named
SUB_STEPS_KEPT = 16         # sub-steps kept per path step (a repeat's global-clock step makes one per cycle)


def _output_grid(t_a, width, n_out):
    """The n_out output times of a sub-step [t_a, t_a + width], its start excluded."""
    return t_a + width * np.arange(1, n_out + 1) / n_out


def _until_index(traj: Trajectory, until: dict):
    """First output index where an `until` condition holds (None: never)."""
    best = None
    for key, value in until.items():
        if key == "steady":
            dt = np.diff(traj.t)
            rate = np.max(np.abs(np.diff(traj.x, axis=0)), axis=1) / np.where(dt > 0, dt, np.inf)
            hits = np.flatnonzero(rate < value) + 1
        else:
            v = traj.columns[key] if key in traj.columns else getattr(traj, key)
            s0 = np.sign(v[0] - value)
            hits = np.flatnonzero(np.sign(v - value) != s0) if s0 != 0 else np.array([0])
        if len(hits):
            best = int(hits[0]) if best is None else min(best, int(hits[0]))
    return best


def _windows(step, n_windows=10):
    """The step's sub-steps; a step with `until` also in windows, so it stops soon after the condition."""
    out = []
    for a, b, L in step.split():
        if not step.until:
            out.append((a, b, L, 0))
            continue
        edges = np.linspace(a, b, n_windows + 1)
        out.extend((lo, hi, L, 0) for lo, hi in zip(edges[:-1], edges[1:]))
    return out


class _Run:
    """One path's run: the state carried from step to step and the raw rows computed so far."""

    def __init__(self, path, model, P, engine, x0, bar):
        self.path, self.model, self.P, self.engine, self.bar = path, model, P, engine, bar
        self.total = sum(s.duration for s in path.steps)
        self.coupling = path_coupling(path)
        kw = {"atol": path.atol, "coupling": self.coupling}
        if path.rtol is not None:
            kw["rtol"] = path.rtol
        self.strain = StrainSegments(model, P, **kw)
        self._layout = model.layout
        self.state = self.strain.initial(np.asarray(x0, dtype=float))          # x, J, gamma (, u, u', dissipated)
        self.t = 0.0
        self.T, self.X, self.L, self.S, self.C = [np.array([0.0])], [self.state[None]], [], [np.array([0])], []
        n = model.n_x
        self.mass0 = float(mass_of(model, self.state[:n], self.state[n], P))      # rho J at the start
        self.cycles = ()              # the cycle numbers of the repeats being run, outermost first
        self.number = -1              # the number of the step being run, in the order the steps run
        self.notes = []
        self._held_start = (None, None)   # (step, its held values at its start): for the step's later pieces
        self._prescribed = {}         # (key, Expression) -> its CasADi function of t, for the domain check
        self.nested = _nested(path.steps)
        self._unchecked = []          # (index in self.T, label) of the pieces appended since the last check
        self._unchecked_rows = 0

    # -- rows -----------------------------------------------------------------------------------------
    def _cycle_row(self):
        return np.asarray(self.cycles + (0,) * (2 - len(self.cycles)), dtype=float)

    def _append(self, t, X, L, label):
        if not self.L:        # the path's first row: L at its start, from the first piece
            self.L.append(np.asarray(self._L_start, dtype=float).reshape(1, 9))
        self.T.append(t)
        self.X.append(X)
        self.L.append(L)
        self.S.append(np.full(len(t), self.number))
        self.C.append(np.tile(self._cycle_row(), (len(t), 1)))
        # the next step starts from the last row with the tensor's det = 1 restored (``StateLayout.unimodular``):
        # the defects of many steps would add up; the rows keep what the integrator gave, so the check
        # below still sees each step's own defect
        self.state, self.t = self._layout.unimodular(X[-1]), float(t[-1])
        self._unchecked.append((len(self.T) - 1, label))
        self._unchecked_rows += len(t)
        if self._unchecked_rows >= CHECK_ROWS:
            self.check()

    def check(self):
        """Check the rows appended since the last check against the state's invariants
        (``state_violation``), in one vectorised call; the first row that breaks them raises the
        PathError, with every row before it and none after (so the check's batching changes no
        result: ``run_path`` also checks before it reports any other failure, and at the end)."""
        pending, self._unchecked, self._unchecked_rows = self._unchecked, [], 0
        if not pending:
            return
        first = pending[0][0]
        bad = state_violation(self.model, np.concatenate(self.X[first:]), self.mass0, self.P)
        if bad is None:
            return
        k, what = bad
        ends = np.cumsum([len(x) for x in self.X[first:]])
        block = first + int(np.searchsorted(ends, k, side="right"))
        j = k - (int(ends[block - first - 1]) if block > first else 0)
        label = dict(pending)[block]
        t, X, L, step, cycle = self.T[block], self.X[block], self.L[block], self.S[block][0], self.C[block - 1][0]
        del self.T[block:], self.X[block:], self.L[block:], self.S[block:], self.C[block - 1:]
        self.bar.close()
        state = X[j, :self.model.n_x].tolist()
        raise PathError(f"{label}: {what} at t = {float(t[j])!r} s, state {state}; the integrator "
                        f"no longer holds the state (a tighter rtol may)",
                        self.trajectory((t[:j], X[:j], L[:j]), step, cycle))

    def trajectory(self, extra_rows=None, step=None, cycle=None):
        """Everything computed so far (and ``extra_rows`` = (t, X, L) of a failed piece, of the step
        running unless ``step`` and ``cycle`` say otherwise) as a Trajectory."""
        T, X, L, S, C = list(self.T), list(self.X), list(self.L), list(self.S), list(self.C)
        if not L:
            L = [np.zeros((1, 9))]
        if extra_rows is not None and len(extra_rows[0]):
            t, x, l = extra_rows
            T.append(t), X.append(x), L.append(l)
            S.append(np.full(len(t), self.number if step is None else step))
            C.append(np.tile(self._cycle_row() if cycle is None else cycle, (len(t), 1)))
        traj = partial_trajectory(self.model, self.P, T, X, L, S, self.strain.extra_names)
        cyc = np.concatenate([np.zeros((1, 2))] + C)
        traj.columns["step"] = traj.step_index + 1.0
        traj.columns["cycle"] = cyc[:, 0]
        extra = traj.extra_columns + ("step", "cycle")
        if self.nested:
            traj.columns["inner_cycle"] = cyc[:, 1]
            extra += ("inner_cycle",)
        traj.extra_columns = extra
        return traj

    # -- steps and repeats -------------------------------------------------------------------------------
    def run(self, node, index, chain, samples_per_s=None):
        if isinstance(node, Repeat):
            self.repeat(node, index, chain, samples_per_s)
        else:
            self.step(node, index, chain, samples_per_s)

    def repeat(self, rep, index, chain, samples_per_s=None):
        """``samples_per_s``: the output density of an enclosing repeat, which this one keeps unless it
        has ``samples`` of its own."""
        per_s = samples_per_s if rep.samples is None else rep.samples / rep.cycle_duration
        tols = rep.until.get("steady_cycle")
        unknown = sorted(set(tols) - set(self.model.state_names)) if isinstance(tols, dict) else []
        if unknown:
            raise PathSpecError(f"{self.path.where_of(index, chain)('until')}: until.steady_cycle.{unknown[0]}: not "
                                f"a state of model {self.model.name!r}; its states: {', '.join(self.model.state_names)}")
        n = self.model.n_x
        previous = self.state[:n].copy()
        start = self.state.copy()
        for cycle in range(1, rep.count + 1):
            self.cycles = self.cycles + (cycle,)
            try:
                for k, node in enumerate(rep.steps):
                    self.run(node, index + (k,), chain + (node,), per_s)
            finally:
                self.cycles = self.cycles[:-1]
            if rep.until and self._cycle_ends_repeat(rep, previous, start):
                return
            previous = self.state[:n].copy()
        if rep.until:
            self.notes.append(f"{self.path.where_of(index, chain, self.cycles)(None)}: until {rep.until} was not "
                              f"reached in {rep.count} cycles")

    def _cycle_ends_repeat(self, rep, previous, start):
        for key, value in rep.until.items():
            if key == "steady_cycle":
                tols = value if isinstance(value, dict) else {n: value for n in self.model.state_names}
                change = {n: abs(self.state[self.model.state_names.index(n)] - previous[
                    self.model.state_names.index(n)]) for n in tols}
                if all(change[n] <= tols[n] for n in tols):
                    return True
            else:
                first, last = self._value(key, start), self._value(key, self.state)
                if first != value and np.sign(last - value) != np.sign(first - value):
                    return True
        return False

    def _value(self, column, state):
        """A CSV column at one full state (at the L of the last row)."""
        n = self.model.n_x
        names = {"J": n, "gamma": n + 1, **{name: k for k, name in enumerate(self.model.state_names)}}
        if column in names:
            return float(state[names[column]])
        if column == "t":
            return self.t
        one = partial_trajectory(self.model, self.P, [np.array([self.t])], [state[None]], [self.L[-1][-1:]],
                                 [np.array([0])], self.strain.extra_names)
        return float(one.columns[column][0])

    def step(self, step, index, chain, samples_per_s=None):
        self.number += 1
        where = self.path.where_of(index, chain, self.cycles)
        label = where(None)
        t_step, reached = self.t, False
        todo = _windows(step)
        while todo:
            a, b, pieces_L, depth = todo.pop(0)
            t_a, t_b = t_step + a, t_step + b
            if step.samples is not None:
                n_out = max(1, int(round(step.samples * (b - a) / step.duration)))
            elif samples_per_s is not None:
                n_out = max(1, int(round(samples_per_s * (b - a))))
            else:
                n_out = max(2, int(round(self.path.samples * (b - a) / self.total)))
            # the sub-step's start and outputs: where its expressions must be finite reals
            times = np.concatenate([[t_a], _output_grid(t_a, b - a, n_out)])
            try:
                bad = domain_violation(pieces_L, t_step, times, self._prescribed)
                if bad is not None:       # nothing of the sub-step is integrated
                    raise ExpressionDomainError(bad[1], None, bad[0])
                _check_J(step, pieces_L, t_step, t_a, t_b, float(self.state[self.model.n_x]), label)
                rows = self._piece(step, a, b, pieces_L, t_step, n_out, label, lambda: self.path.where_of(index, chain)(None))
            except PathError as exc:
                rows = getattr(exc, "rows", None)
                # `until` met in the rows before the failure: the step ends there (below), as unfailed
                if not (step.until and rows is not None and len(rows[0])
                        and _until_index(self._piece_trajectory(rows), step.until) is not None):
                    self._failed(exc, step, depth, todo, (a, b, pieces_L), where, label, t_step, times)
                    continue
            if step.until:
                k = _until_index(self._piece_trajectory(rows), step.until)     # 0: the piece's start
                if k is not None:
                    reached = True
                    if k == 0:            # reached where the piece starts: that row is already the last one
                        break
                    rows = tuple(r[:k] for r in rows)
            self._append(*rows, label)
            self.bar.update(self.t, label)
            if reached:
                break
        if step.until and not reached:
            self.notes.append(f"{label}: until {step.until} was not reached within its duration {step.duration!r} s")

    def _failed(self, exc, step, depth, todo, window, where, label, t_step, times):
        """A window that failed: with `until`, to be retried in halves (the condition may be met before
        the failure), else raised in words, with the rows computed before it."""
        a, b, pieces_L = window
        if step.until and depth < 8:
            mid = 0.5 * (a + b)
            todo[:0] = [(a, mid, pieces_L, depth + 1), (mid, b, pieces_L, depth + 1)]
            return
        self.bar.close()
        rows = getattr(exc, "rows", None)
        if isinstance(exc, ExpressionDomainError):
            # named at the expression's line, as a bad value read from the file would be
            raise ExpressionDomainError(f"{where(exc.key)}: {exc}", self.trajectory(rows), exc.key) from exc
        found = self._attribute(pieces_L, t_step, times, rows)
        if found is not None:
            raise ExpressionDomainError(f"{where(found[0])}: {found[1]}, between two outputs, where the "
                                        f"integration failed: {exc}", self.trajectory(rows), found[0]) from exc
        raise PathError(f"{label}: {exc}", self.trajectory(rows)) from exc

    def _attribute(self, pieces_L, t_step, times, rows):
        """(key, message) of the expression behind a failed integration, between the last output it
        reached and the next (``domain.attribute_failure``), else None."""
        t_last = float(rows[0][-1]) if rows is not None and len(rows[0]) else float(times[0])
        later = times[times > t_last]
        if not len(later):
            return None
        return attribute_failure(pieces_L, t_step, t_last, float(later[0]), self._prescribed)

    def _piece_trajectory(self, rows):
        """The piece's rows with its start point first, with every column (for `until`)."""
        t, X, L = rows
        return partial_trajectory(self.model, self.P, [np.array([self.t]), t], [self.state[None], X],
                                  [L[:1], L], [np.zeros(1 + len(t))], self.strain.extra_names)

    def _piece(self, step, a, b, pieces_L, t_step, n_out, label, place):
        """(t, X, L) rows of one sub-step, its start excluded; a failure raises PathError with ``.rows``.

        ``label`` names the step where it runs (with its cycle); ``place()`` names it without the cycle,
        for what every cycle shares."""
        path, model, P = self.path, self.model, self.P
        names = tuple(step.held)
        t_a = t_step + a
        grid = _output_grid(t_a, b - a, n_out)
        if not names and self.engine != "implicit":
            local = _local(pieces_L)
            # the sub-step's StrainStep, kept on the path's step: a repeat's next cycle, or the same path
            # run again with other constants (a sweep's points), finds its integrator without writing its
            # ODE again (StrainStep.built); keyed by what the ODE is made of, so a changed step is new.
            # Not by ``label``, which names the cycle: a failure is reported under ``label`` below
            key = (a, b, "local" if local else t_step, step.duration, repr(pieces_L))
            sub = step.sub_steps.get(key)
            if sub is None:
                sub = StrainStep(b - a, _L_function(step, pieces_L, t_step, t_a, t_step + b, local),
                                 step.label or place(), clock="local" if local else "global")
                if len(step.sub_steps) >= SUB_STEPS_KEPT:       # a global-clock step in a repeat: one per cycle
                    del step.sub_steps[next(iter(step.sub_steps))]
                step.sub_steps[key] = sub
            if not self.L:
                self._L_start = self.strain.L_at_start(self.state, sub, t_a, n_out)
            def met(X, L):      # `until` met: a failure past that point is not integrated again
                return _until_index(self._piece_trajectory((grid[:len(X)], X, L)), step.until) is not None
            X, L, exc = self.strain.advance_keeping(self.state, sub, t_a, n_out, enough=met if step.until else None)
            if exc is not None:       # the outputs reached before the failure are kept
                last_t, last = (float(grid[len(X) - 1]), X[-1]) if len(X) else (t_a, self.state)
                err = PathError(f"integration failed after t = {last_t!r}, state {last[:model.n_x].tolist()}: "
                                f"{said(exc)}", None)
                err.rows = (grid[:len(X)], X, L)
                raise err from exc
            return grid, X, L
        sub = StrainStep(b - a, _L_function(step, pieces_L, t_step, t_a, t_step + b, False), step.label or label)
        fd = FreeDirections.for_held(names, model.stress_names,
                                     [step.free[h] for h in names] if step.free else None) if names else None
        targets = None
        n = model.n_x
        x = self.state[:n]
        if names:       # the held values at the step's start, also for its later pieces
            if a == 0 or self._held_start[0] is not step:
                self._held_start = (step, fd.weights @ np.asarray(model.numpy.stress(x, P)))
            targets = held_targets(step, t_step)
        kw = dict(p=P, atol=path.atol, samples=n_out, t0=t_a, J0=float(self.state[n]), gamma0=float(self.state[n + 1]))
        if path.rtol is not None:
            kw["rtol"] = path.rtol
        try:
            if self.engine == "implicit":
                if path.block is not None:
                    raise PathSpecError(f"{path.source or 'path'}: the block coupling runs on engine casadi only")
                traj = run_implicit_step(model, x, sub, P, held=names, directions=fd.E if fd is not None and
                                         step.free else None, targets=targets, samples=n_out,
                                         substeps=path.substeps, t0=t_a, J0=kw["J0"], gamma0=kw["gamma0"],
                                         step_name=THIS_STEP, held_values=self._held_start[1] if names else None)
            else:
                traj = run_mixed_path(model, x, [sub], held=names, directions=fd.E if step.free else None,
                                      targets=targets, step_names=[THIS_STEP], held_values=self._held_start[1],
                                      **kw)
        except PathError as exc:
            if exc.partial is not None and len(exc.partial.t) > 1:
                p = exc.partial
                exc.rows = (p.t[1:], np.column_stack([p.x, p.J, p.gamma])[1:], p.L[1:])
            raise
        if not self.L:
            self._L_start = traj.L[0]
        return traj.t[1:], np.column_stack([traj.x, traj.J, traj.gamma])[1:], traj.L[1:]


def _nested(steps):
    return any(isinstance(s, Repeat) and any(isinstance(r, Repeat) for r in s.steps) for s in steps)


def run_path(path: Path, engine: str | None = None, model: Model | None = None, progress=None) -> PathResult:
    """Run the path; a failure raises PathError with the whole history so far in ``.partial``.

    ``progress``: a :class:`Progress`, or None for one on stderr that shows only on a terminal.
    """
    engine = engine or path.engine or DEFAULT_ENGINE
    if engine not in ENGINES:
        raise PathSpecError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
    path.validate()
    if path.layer is not None:
        raise PathSpecError(f"{path.source or 'path'}: a path with [layer] runs with run_layer_path")
    if model is None:
        try:
            model = Model(path.model)
        except InvalidInputError as exc:
            raise PathSpecError(f"{path.at(None, 'model')}: model {path.model!r}: {exc}") from exc
    path.validate(model=model)            # what depends on the model: [initial] keys, `until` quantities
    P = _parameters(model, path)
    x = initial_state(model, P, path.initial, path.source)
    bar = progress if progress is not None else Progress(sum(s.duration for s in path.steps))
    run = _Run(path, model, P, engine, x, bar)
    try:
        for n, node in enumerate(path.steps):
            run.run(node, (n,), (node,))
    except PathError as exc:
        run.check()           # a state that broke the invariants before the failure is what is reported
        raise exc
    run.check()
    bar.close()
    traj = run.trajectory()
    bad = traj.first_violation()
    if bad is not None:                   # the stress or dissipation of a state that held
        k, what = bad
        raise PathError(f"{path.source or 'path'}: step {int(traj.step_index[k]) + 1}: {what} at t = "
                        f"{float(traj.t[k])!r} s, state {traj.x[k].tolist()}", traj.head(k))
    return PathResult(traj, run.notes)
