"""The weighted residuals of a fit and their exact Jacobian, from the paths' forward sensitivities.

For a measured curve, the model's column is interpolated (linearly) to the data's times on an
output grid at least four times as dense as the data, and so are its sensitivities: the Jacobian
is the derivative of exactly what is compared.  Normalised ("initial") columns compare c/c(0),
with d(c/c0) = dc/c0 - c dc0/c0^2.  A target reduces a column (min, max, first, last) and
compares it with its value; its derivative is the column's at the output picked.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..drivers.sensitivity import strain_path_sensitivities
from ..paths import read_path
from ..paths.runner import initial_state
from ..paths.strain_steps import strain_steps
from ..runtime.model import Model
from ..runtime.validate import InvalidInputError
from .spec import Fit, FitSpecError

__all__ = ["Problem"]

_PICK = {"min": np.argmin, "max": np.argmax, "first": lambda v: 0, "last": lambda v: len(v) - 1}


@dataclass
class _Prepared:
    name: str
    path: object
    steps: list
    x0: np.ndarray
    samples: int
    curves: list
    targets: list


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
            steps = strain_steps(path)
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
            columns = set(_columns(model))
            for c in [*(c.column for c in ds.curves), *(t.column for t in ds.targets)]:
                if c not in columns:
                    raise FitSpecError(f"{fit.source}: data {ds.name!r}: column {c!r} has no sensitivity; columns: "
                                       f"{', '.join(sorted(columns))}")
            x0 = initial_state(model, P, path.initial, path.source)
            samples = max(path.samples, *(4 * len(c.t) for c in ds.curves), 2)
            self.prepared.append(_Prepared(ds.name, path, steps, x0, samples, ds.curves, ds.targets))
        self._last = None

    def start(self):
        """The start: fit.start, else the first path's value, else the model's, clipped into the bounds."""
        first = self.prepared[0]
        model = self.models[first.path.model]
        P = model.parameters(first.path.parameters)
        theta = np.array([self.fit.start.get(n, P[model.parameter_names.index(n)]) for n in self.names])
        return np.clip(theta, self.fit.lower, self.fit.upper)

    def evaluate(self, theta):
        """(r, J, trajectories by data set name) at theta."""
        theta = np.asarray(theta, dtype=float)
        if self._last is not None and np.array_equal(self._last[0], theta):
            return self._last[1]
        self.evaluations += 1
        rs, Js, trajs = [], [], {}
        for prep in self.prepared:
            model = self.models[prep.path.model]
            P = model.parameters({**prep.path.parameters, **dict(zip(self.names, theta))})
            sens = strain_path_sensitivities(model, prep.x0, prep.steps, self.names, p=P, samples=prep.samples,
                                             rtol=prep.path.rtol or 1e-10, atol=prep.path.atol)
            traj = sens.trajectory
            trajs[prep.name] = traj
            for curve in prep.curves:
                r, J = _curve(curve, traj.t, traj.column(curve.column), sens.column(curve.column))
                rs.append(r)
                Js.append(J)
            for target in prep.targets:
                values = traj.column(target.column)
                k = int(_PICK[target.reduce](values))
                rs.append(np.array([target.weight * (values[k] - target.value)]))
                Js.append(target.weight * sens.column(target.column)[k][None, :])
        out = (np.concatenate(rs), np.concatenate(Js), trajs)
        self._last = (theta.copy(), out)
        return out


def _columns(model):
    return [*model.stress_names, "p", *model.output_names, *model.state_names, "J", "gamma"]


def _curve(curve, t, values, dvalues):
    """Weighted residuals of one curve at its data times, and their Jacobian."""
    if curve.t[0] < t[0] - 1e-12 or curve.t[-1] > t[-1] + 1e-12:
        raise FitSpecError(f"the data of column {curve.column!r} span t = {curve.t[0]!r} ... {curve.t[-1]!r} s, "
                           f"beyond the path's {t[0]!r} ... {t[-1]!r} s")
    m = np.interp(curve.t, t, values)
    dm = np.column_stack([np.interp(curve.t, t, dvalues[:, j]) for j in range(dvalues.shape[1])])
    if curve.normalise:
        c0, dc0 = values[0], dvalues[0]
        dm = dm / c0 - np.outer(m, dc0) / c0 ** 2
        m = m / c0
    return curve.weights * (m - curve.values), curve.weights[:, None] * dm
