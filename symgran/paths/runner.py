"""Run a :class:`~symgran.paths.spec.Path` on the drivers, step by step, into one trajectory.

Each step (split at table breakpoints, so jumps and kinks restart the
integrator) runs as one driver call from where the previous ended: strain-rate
steps on CVODES (``run_strain_path``), steps with held quantities as the
index-1 DAE on IDAS (``run_mixed_path``).  ``until`` conditions are located on
the output grid: the step ends at the first output point where the quantity
has reached its value (or the state is steady), and the next step starts from
that computed point.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..calibrate import table5_state
from ..drivers import PathError, StrainStep, Trajectory, run_strain_path
from ..drivers.coupling import sliding_block
from ..drivers.mixed import run_mixed_path
from ..drivers.rates import FreeDirections
from ..drivers.implicit_engine import run_implicit_step
from ..runtime.model import Model
from ..runtime.validate import InvalidInputError
from .progress import Progress
from .spec import INITIAL_KEYS, L_NAMES, Path, PathSpecError, Table

__all__ = ["ENGINES", "DEFAULT_ENGINE", "PathResult", "run_path", "initial_state"]

#: casadi: CVODES (strain-rate steps) and the IDAS DAE (held quantities), adaptive, compiled graphs.
#: implicit: fixed substeps of the material-point update (first order; the update an FE code embeds).
ENGINES = ("casadi", "implicit")
DEFAULT_ENGINE = "casadi"


@dataclass
class PathResult:
    trajectory: Trajectory
    notes: list = field(default_factory=list)     # e.g. an `until` not reached within its duration


def initial_state(model: Model, P, initial: dict, source=""):
    """The [initial] table: a named state, or components (b33 from det Be = 1 when omitted)."""
    where = f"{source}: initial" if source else "initial"
    unknown = sorted(set(initial) - INITIAL_KEYS)
    if unknown:
        raise PathSpecError(f"{where}: unknown key {unknown[0]!r}; known: {', '.join(sorted(INITIAL_KEYS))}")
    if "state" in initial:
        others = set(initial) - {"state"}
        if others:
            raise PathSpecError(f"{where}: give either state = ... or components, not both ({', '.join(others)})")
        named = {"table5": lambda: table5_state(), "table5_mirrored": lambda: table5_state(mirror=True)}
        if initial["state"] not in named:
            raise PathSpecError(f"{where}.state: unknown state {initial['state']!r}; known: {', '.join(named)}")
        x = named[initial["state"]]()
    else:
        if "J_se" in initial and "eps_v" in initial:
            raise PathSpecError(f"{where}: give J_se or eps_v, not both")
        if "phi_s" not in initial:
            raise PathSpecError(f"{where}: needs phi_s (or state = \"table5\")")
        J_se = initial.get("J_se", 1.0 - initial.get("eps_v", 0.0))
        b = {k: float(initial.get(k, 1.0 if k in ("b11", "b22") else 0.0)) for k in ("b11", "b22", "b12", "b13", "b23")}
        B = np.array([[b["b11"], b["b12"], b["b13"]], [b["b12"], b["b22"], b["b23"]], [b["b13"], b["b23"], 0.0]])
        if "b33" in initial:
            b33 = float(initial["b33"])
        else:   # det B = b33 (b11 b22 - b12^2) + (terms without b33) = 1
            minor = b["b11"] * b["b22"] - b["b12"] ** 2
            rest = np.linalg.det(B)
            b33 = (1.0 - rest) / minor
        x = np.array([J_se, b["b11"], b["b22"], b33, b["b12"], b["b13"], b["b23"], initial["phi_s"]], dtype=float)
    try:
        return np.asarray(model.check_state(x, P), dtype=float).reshape(8)
    except InvalidInputError as exc:
        raise PathSpecError(f"{where}: {exc}") from exc


def _parameters(model, path):
    from .toml_reader import section_line
    for key, value in path.parameters.items():
        line = section_line(path.lines, "parameters", key) if path.lines else None
        at = f"{path.source}:{line}" if line else (path.source or "path")
        try:
            model.parameters({key: value})
        except (InvalidInputError, TypeError, ValueError) as exc:
            raise PathSpecError(f"{at}: parameters.{key}: {exc}") from exc
    return model.parameters(path.parameters)


def _L_function(step, pieces_L, t_step, t_a, t_b):
    """L(t) for one sub-step: prescribed components, J(t), spins; the rest 0 (or freed)."""
    def L_of(ts):
        L = [ca.SX(0.0) for _ in range(9)]
        for key, v in pieces_L.items():
            t_start, dur = (t_a, t_b - t_a) if isinstance(step.L[key], Table) else (t_step, step.duration)
            value = v.expr(ts, t_start, dur)
            if key in L_NAMES:
                L[L_NAMES.index(key)] = value
            elif key == "J":
                Jt = ca.SX(value) if isinstance(value, float) else value
                rate = ca.jacobian(Jt, ts) / Jt / 3
                for k in (0, 4, 8):
                    L[k] = rate
            else:       # spin W_ij: L_ij = W, L_ji = -W on top of the freed symmetric part
                i, j = int(key[1]) - 1, int(key[2]) - 1
                L[3 * i + j] = value
                L[3 * j + i] = -value
        return L
    return L_of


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


def _run_piece(model, P, path, step, sub, x, y, t_step, kw, engine):
    """One sub-step on the engine's driver: IDAS with held quantities, CVODES otherwise (or `implicit`)."""
    names = tuple(step.held)
    fd = FreeDirections.for_held(names, model.stress_names,
                                 [step.free[h] for h in names] if step.free else None) if names else None
    targets = None
    if names:
        values0 = fd.weights @ np.asarray(model.numpy.stress(x, P))
        targets = {h: (lambda tg, v0: (lambda ts: ca.SX(0.0) + tg.target(v0, ts, t_step, step.duration)))(
            step.held[h], float(values0[k])) for k, h in enumerate(names)}
    if engine == "implicit":
        if path.block is not None:
            raise PathSpecError(f"{path.source or 'path'}: the block coupling runs on engine casadi only")
        return run_implicit_step(model, x, sub, P, held=names, directions=fd.E if step.free else None,
                                 targets=targets, samples=kw["samples"], substeps=path.substeps, t0=kw["t0"],
                                 J0=kw["J0"], gamma0=kw["gamma0"])
    if names:
        return run_mixed_path(model, x, [sub], held=names, directions=fd.E if step.free else None,
                              targets=targets, **kw)
    if path.block is None:
        return run_strain_path(model, x, [sub], **kw)
    return run_strain_path(model, x, [sub], coupling=sliding_block(path.block.H, path.block.rho_b, y[1], y[0]),
                           dissipated0=y[2], **kw)


def run_path(path: Path, engine: str | None = None, model: Model | None = None, progress=None) -> PathResult:
    """Run the path; a failure raises PathError with the whole history so far in ``.partial``.

    ``progress``: a :class:`Progress`, or None for one on stderr that shows only on a terminal.
    """
    engine = engine or path.engine or DEFAULT_ENGINE
    if engine not in ENGINES:
        raise PathSpecError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
    path.validate()
    model = model or Model(path.model)
    P = _parameters(model, path)
    x = initial_state(model, P, path.initial, path.source)
    total = sum(s.duration for s in path.steps)
    t, J, gamma = 0.0, 1.0, 0.0
    y = None if path.block is None else (path.block.u0, path.block.udot0, 0.0)    # u, u', dissipated
    pieces, numbers, notes = [], [], []
    bar = progress if progress is not None else Progress(total)
    for n, step in enumerate(path.steps):
        label = f"{path.source + ': ' if path.source else ''}step {n + 1}" + (f" ({step.label})" if step.label else "")
        t_step = t
        reached = False
        todo = _windows(step)
        while todo:
            a, b, pieces_L, depth = todo.pop(0)
            t_a, t_b = t_step + a, t_step + b
            _check_J(step, pieces_L, t_step, t_a, t_b, J, label)
            sub = StrainStep(b - a, _L_function(step, pieces_L, t_step, t_a, t_b), step.label or f"step {n + 1}")
            kw = dict(p=P, atol=path.atol, samples=max(2, int(round(path.samples * (b - a) / total))),
                      t0=t_a, J0=J, gamma0=gamma)
            if path.rtol is not None:
                kw["rtol"] = path.rtol
            try:
                traj = _run_piece(model, P, path, step, sub, x, y, t_step, kw, engine)
            except PathError as exc:
                if step.until and depth < 8:
                    # the condition may be met before the failure: retry the window in halves
                    mid = 0.5 * (a + b)
                    todo[:0] = [(a, mid, pieces_L, depth + 1), (mid, b, pieces_L, depth + 1)]
                    continue
                bar.close()
                got = [exc.partial] if exc.partial is not None else []
                raise PathError(f"{label}: {exc}",
                                Trajectory.concatenate(pieces + got, numbers + [n] * len(got))) from exc
            k = _until_index(traj, step.until) if step.until else None
            if k is not None:
                traj, reached = traj.head(k + 1), True
            pieces.append(traj)
            numbers.append(n)
            bar.update(float(traj.t[-1]), label)
            x, t, J, gamma = traj.x[-1], float(traj.t[-1]), float(traj.J[-1]), float(traj.gamma[-1])
            if path.block is not None:
                y = tuple(float(traj.columns[c][-1]) for c in ("u", "udot", "dissipated"))
            if reached:
                break
        if step.until and not reached:
            notes.append(f"{label}: until {step.until} was not reached within its duration {step.duration!r} s")
    bar.close()
    return PathResult(Trajectory.concatenate(pieces, numbers), notes)
