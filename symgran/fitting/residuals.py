"""The weighted residuals of a fit and their exact Jacobian, from the paths' forward sensitivities.

For a measured curve, the model's column is interpolated (linearly) to the data's times on an
output grid at least four times as dense as the data, and so are its sensitivities: the Jacobian
is the derivative of exactly what is compared.  Normalised ("initial") columns compare c/c(0),
with d(c/c0) = dc/c0 - c dc0/c0^2.  A target reduces a column (min, max, first, last) and
compares it with its value; its derivative is the column's at the output picked.  A "time"
target is the first time t* after the start, minimum or maximum at which the column reaches its
level, interpolated linearly between the outputs k, k+1 that bracket it:
t* = t_k + h (level - c_k) / (c_{k+1} - c_k), so
dt* = h [(level - c_{k+1}) dc_k - (level - c_k) dc_{k+1}] / (c_{k+1} - c_k)^2.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..drivers.sensitivity import column_names, path_sensitivities
from ..drivers.strain_path import PathError
from ..paths import read_path
from ..paths.runner import initial_state
from ..paths.sensitivity_steps import path_coupling, sensitivity_steps
from ..runtime.model import Model
from ..runtime.validate import InvalidInputError
from .spec import Fit, FitSpecError

__all__ = ["FitError", "Problem", "normalised"]

_PICK = {"min": np.argmin, "max": np.argmax, "first": lambda v: 0, "last": lambda v: len(v) - 1}


class FitError(RuntimeError):
    """A fit that cannot go on at the constants it reached (a target the path no longer reaches)."""


@dataclass
class _Prepared:
    name: str
    path: object
    steps: list
    x0: np.ndarray
    samples: int
    curves: list
    targets: list
    coupling: object = None


class Problem:
    """The fit's residual vector r(theta) and Jacobian dr/dtheta, evaluated together and kept for the
    last theta (least squares asks for both at the same point)."""

    def __init__(self, fit: Fit):
        self.fit = fit
        self.names = fit.names
        self.evaluations = 0
        self.models, self.prepared = {}, []
        for ds in fit.datasets:
            path = read_path(ds.path_file)
            model = self.models.setdefault(path.model, Model(path.model))
            steps = sensitivity_steps(path)
            P = model.parameters(path.parameters)
            for name, lo, hi in zip(self.names, fit.lower, fit.upper):
                if name not in model.parameter_names:
                    raise FitSpecError(f"{fit.source}: fit.parameters.{name}: not a parameter of model "
                                       f"{model.name!r}; its parameters: {', '.join(model.parameter_names)}")
                for bound in (lo, hi):
                    try:
                        model.parameters({name: bound})
                    except InvalidInputError as exc:
                        raise FitSpecError(f"{fit.source}: fit.parameters.{name}: the bound {float(bound)!r}: "
                                           f"{exc}") from exc
            coupling = path_coupling(path)
            columns = set(column_names(model, () if coupling is None else coupling.names))
            for c in [*(c.column for c in ds.curves), *(t.column for t in ds.targets)]:
                if c not in columns:
                    raise FitSpecError(f"{fit.source}: data {ds.name!r}: column {c!r} has no sensitivity; columns: "
                                       f"{', '.join(sorted(columns))}")
            x0 = initial_state(model, P, path.initial, path.source)
            samples = max(path.samples, *(4 * len(c.t) for c in ds.curves), 2)
            self.prepared.append(_Prepared(ds.name, path, steps, x0, samples, ds.curves, ds.targets, coupling))
        self._last = None

    def start(self):
        """The start: fit.start, else the first path's value, else the model's, clipped into the bounds."""
        first = self.prepared[0]
        model = self.models[first.path.model]
        P = model.parameters(first.path.parameters)
        theta = np.array([self.fit.start.get(n, P[model.parameter_names.index(n)]) for n in self.names])
        return np.clip(theta, self.fit.lower, self.fit.upper)

    def evaluate(self, theta):
        """(r, J, trajectories by data set name) at theta; a run that fails there raises FitError,
        naming the constants."""
        theta = np.asarray(theta, dtype=float)
        if self._last is not None and np.array_equal(self._last[0], theta):
            return self._last[1]
        self.evaluations += 1
        try:
            out = self._evaluate(theta)
        except (PathError, FitError) as exc:
            at = ", ".join(f"{n} = {float(v)!r}" for n, v in zip(self.names, theta))
            raise FitError(f"at {at} (evaluation {self.evaluations}): {exc}") from exc
        self._last = (theta.copy(), out)
        return out

    def _evaluate(self, theta):
        rs, Js, trajs = [], [], {}
        for prep in self.prepared:
            model = self.models[prep.path.model]
            P = model.parameters({**prep.path.parameters, **dict(zip(self.names, theta))})
            sens = path_sensitivities(model, prep.x0, prep.steps, self.names, p=P, samples=prep.samples,
                                      rtol=prep.path.rtol, atol=prep.path.atol, coupling=prep.coupling)
            traj = sens.trajectory
            trajs[prep.name] = traj
            for curve in prep.curves:
                r, J = _curve(curve, traj.t, traj.column(curve.column), _finite(sens, curve.column, prep.name))
                rs.append(r)
                Js.append(J)
            for target in prep.targets:
                value, dvalue = _target(target, traj.t, traj.column(target.column),
                                        _finite(sens, target.column, prep.name), prep.name)
                rs.append(np.array([target.weight * (value - target.value)]))
                Js.append(target.weight * dvalue[None, :])
        return np.concatenate(rs), np.concatenate(Js), trajs


def _finite(sens, column, data):
    """The column's sensitivities, refused where they are not finite (the model's derivatives are not)."""
    d = sens.column(column)
    bad = np.flatnonzero(~np.all(np.isfinite(d), axis=1))
    if len(bad):
        raise FitError(f"data {data!r}: the sensitivity of column {column!r} is not finite at t = "
                       f"{float(sens.trajectory.t[bad[0]])!r} s (the model's derivatives are not finite in the state "
                       f"there: {sens.trajectory.x[bad[0]].tolist()})")
    return d


def normalised(values, dvalues):
    """c / c0 and its derivative dc/c0 - c dc0/c0^2."""
    c0, dc0 = values[0], dvalues[0]
    return values / c0, dvalues / c0 - np.outer(values, dc0) / c0 ** 2


def _target(target, t, values, dvalues, data):
    """A target's value on the trajectory and its derivative."""
    if target.normalise:
        if values[0] == 0:
            raise FitError(f"data {data!r}: target {target.name!r}: {target.column} is 0 at the path's start, so it "
                           f"cannot be normalised by its first value")
        values, dvalues = normalised(values, dvalues)
    if target.reduce != "time":
        k = int(_PICK[target.reduce](values))
        return values[k], dvalues[k]
    start = 0 if target.after == "start" else int(_PICK[target.after](values))
    gap = values - target.level
    hits = np.flatnonzero((gap[start:-1] * gap[start + 1:] <= 0) & (gap[start + 1:] != gap[start:-1]))
    if not len(hits):
        what = f"{target.column}/{target.column}(0)" if target.normalise else target.column
        raise FitError(f"data {data!r}: target {target.name!r}: {what} does not reach {target.level!r} after its "
                       f"{target.after} (t = {float(t[start])!r} s; its range from there "
                       f"{float(np.min(values[start:]))!r} ... {float(np.max(values[start:]))!r})")
    k = start + int(hits[0])
    h, c0, c1 = t[k + 1] - t[k], values[k], values[k + 1]
    level = target.level
    return (t[k] + h * (level - c0) / (c1 - c0),
            h * ((level - c1) * dvalues[k] - (level - c0) * dvalues[k + 1]) / (c1 - c0) ** 2)


def _curve(curve, t, values, dvalues):
    """Weighted residuals of one curve at its data times, and their Jacobian."""
    if curve.t[0] < t[0] - 1e-12 or curve.t[-1] > t[-1] + 1e-12:
        raise FitSpecError(f"the data of column {curve.column!r} span t = {curve.t[0]!r} ... {curve.t[-1]!r} s, "
                           f"beyond the path's {t[0]!r} ... {t[-1]!r} s")
    if curve.normalise:         # c/c0 on the outputs, then interpolated: linear, so the same as after
        values, dvalues = normalised(values, dvalues)
    m = np.interp(curve.t, t, values)
    dm = np.column_stack([np.interp(curve.t, t, dvalues[:, j]) for j in range(dvalues.shape[1])])
    return curve.weights * (m - curve.values), curve.weights[:, None] * dm
