"""A sweep read from TOML: one load path, the constants varied over a grid, the values reported.

```toml
path = "fig4_like.toml"                 # relative to this file's folder
[vary]                                  # the grid: every combination, in the order written
G = {range = [1e4, 5e4], n = 5}        # n values from start to end (log = true: geometric)
tau = {values = [0.1, 1.0, 10.0]}
[report]
min_p = {column = "p", reduce = "min"}  # min, max, first, last, t_at_min, t_at_max
```

Every error names the file, the line and the key, and is an ``InvalidInputError`` (exit 2).
What depends on the model -- that the varied names are its parameters, that the reported
columns are its trajectory's -- is checked by ``Sweep.check`` once the model is loaded.
"""
from __future__ import annotations

import inspect
import itertools
import math
from dataclasses import dataclass
from pathlib import Path as FsPath

import numpy as np

from ..paths.positions import Positions
from ..paths.toml_reader import bounds_table, finite_number, load_toml, read_input
from ..runtime.validate import InvalidInputError

__all__ = ["REDUCTIONS", "Report", "Sweep", "SweepSpecError", "read_sweep", "parse_sweep"]

TOP_KEYS = {"path", "engine", "vary", "sample", "report"}
SAMPLE_KEYS = {"method", "n", "seed", "bounds"}
MAX_POINTS = 1_000_000


class SweepSpecError(InvalidInputError):
    """A sweep that cannot run as written; the message names the file, the line and the key."""


def _t_at(pick):
    return lambda t, v: float(t[pick(v)])


#: what a report does with a column of the trajectory (t, values) -> one number
REDUCTIONS = {
    "min": lambda t, v: float(np.min(v)),
    "max": lambda t, v: float(np.max(v)),
    "first": lambda t, v: float(v[0]),
    "last": lambda t, v: float(v[-1]),
    "t_at_min": _t_at(np.argmin),
    "t_at_max": _t_at(np.argmax),
}


@dataclass(frozen=True)
class Report:
    """One reported value: ``reduce`` of the trajectory's ``column``."""

    name: str
    column: str
    reduce: str

    def of(self, trajectory) -> float:
        return REDUCTIONS[self.reduce](np.asarray(trajectory.t), np.asarray(trajectory.column(self.column)))


@dataclass(frozen=True)
class Sweep:
    source: str
    path_file: FsPath            # the load path, resolved against the sweep file's folder
    path_name: str               # ... as the sweep file writes it (what messages call it)
    engine: str | None
    names: tuple                 # the varied constants, in the order written
    axes: tuple                  # their values, one tuple per name
    reports: tuple               # Report, in the order written
    positions: Positions
    sobol: tuple | None = None   # (n, seed) of a [sample] method = "sobol" design, else None (a grid)

    def at(self, section, key=None):
        line = self.positions.section_line(section, key)
        return f"{self.source}:{line}" if line else self.source

    def points(self):
        """[{name: value}]: a grid's every combination, the last name varying fastest; a Sobol design's
        matrices A and B (n points each), then AB_i (A with B's column i) for each name in turn."""
        if self.sobol is None:
            return [dict(zip(self.names, combo)) for combo in itertools.product(*self.axes)]
        A, B = saltelli_matrices(self.sobol[0], self.sobol[1], self.axes)
        d = len(self.names)
        blocks = [A, B]
        for i in range(d):
            AB = A.copy()
            AB[:, i] = B[:, i]
            blocks.append(AB)
        return [dict(zip(self.names, (float(v) for v in row))) for block in blocks for row in block]

    def check(self, parameter_names, columns):
        """Names that are the model's parameters and columns that its trajectory has, else the error."""
        for name in self.names:
            if name not in parameter_names:
                raise SweepSpecError(f"{self.at('vary', name)}: vary.{name}: not a parameter of the model; its "
                                     f"parameters: {', '.join(parameter_names)}")
        for report in self.reports:
            if report.column not in columns:
                raise SweepSpecError(f"{self.at('report', report.name)}: report.{report.name}: column "
                                     f"{report.column!r} is not one of the trajectory's: {', '.join(columns)}")


def saltelli_matrices(n, seed, bounds):
    """A and B (n x d each) of Saltelli's design: one scrambled Sobol' sequence of 2d columns, the
    first d for A and the rest for B, scaled to the bounds (as ``scipy.stats.sobol_indices`` does)."""
    from scipy.stats import qmc
    d = len(bounds)
    seeding = "rng" if "rng" in inspect.signature(qmc.Sobol).parameters else "seed"   # scipy >= 1.15: rng
    unit = qmc.Sobol(d=2 * d, scramble=True, bits=64, **{seeding: seed}).random(n)
    lo, hi = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
    return lo + unit[:, :d] * (hi - lo), lo + unit[:, d:] * (hi - lo)


def read_sweep(filename) -> Sweep:
    """The sweep in ``filename``, its relative path resolved against the file's folder."""
    return read_input(filename, parse_sweep, SweepSpecError, "a sweep")


def _number(value, what):
    return finite_number(value, what, SweepSpecError)


def _axis(spec, what):
    """The values of one varied constant: {values = [...]} or {range = [a, b], n = k, log = false}."""
    if not isinstance(spec, dict):
        raise SweepSpecError(f"{what}: give {{values = [...]}} or {{range = [start, end], n = ...}}; got {spec!r}")
    if set(spec) == {"values"}:
        values = spec["values"]
        if not isinstance(values, list) or not values:
            raise SweepSpecError(f"{what}: values must be a non-empty list of numbers; got {values!r}")
        return tuple(_number(v, f"{what}: values") for v in values)
    if "range" in spec and set(spec) <= {"range", "n", "log"}:
        bounds = spec["range"]
        if not isinstance(bounds, list) or len(bounds) != 2:
            raise SweepSpecError(f"{what}: range = [start, end]; got {bounds!r}")
        a, b = (_number(v, f"{what}: range") for v in bounds)
        n = spec.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise SweepSpecError(f"{what}: n must be an integer >= 2 with a range; got {n!r}")
        log = spec.get("log", False)
        if not isinstance(log, bool):
            raise SweepSpecError(f"{what}: log must be true or false; got {log!r}")
        if log and not (a > 0 and b > 0):
            raise SweepSpecError(f"{what}: a log range needs start and end > 0; got [{a!r}, {b!r}]")
        grid = np.geomspace(a, b, n) if log else np.linspace(a, b, n)
        return tuple(float(v) for v in grid)
    raise SweepSpecError(f"{what}: give {{values = [...]}} or {{range = [start, end], n = ..., log = ...}}; "
                         f"got keys {sorted(spec)}")


def parse_sweep(text: str, source: str = "<sweep>", folder=None) -> Sweep:
    """The sweep in ``text``; ``folder``: where its relative path is resolved (default: here)."""
    data, at, positions = load_toml(text, source, SweepSpecError, TOP_KEYS)
    path = data.get("path")
    if not isinstance(path, str) or not path:
        raise SweepSpecError(f"{at(None, 'path')}: path = \"...\" names the load path to sweep")
    engine = data.get("engine")
    if engine is not None and not isinstance(engine, str):
        raise SweepSpecError(f"{at(None, 'engine')}: engine must be a string; got {engine!r}")
    if ("vary" in data) == ("sample" in data):
        raise SweepSpecError(f"{source}: a sweep has either [vary] (a grid) or [sample] (a Sobol' design)")
    sobol = None
    if "vary" in data:
        vary = data["vary"]
        if not isinstance(vary, dict) or not vary:
            raise SweepSpecError(f"{at('vary')}: [vary] names at least one constant and its values")
        names = tuple(vary)
        axes = tuple(_axis(vary[name], f"{at('vary', name)}: vary.{name}") for name in names)
        count = math.prod(len(a) for a in axes)
    else:
        names, axes, sobol, count = _sample(data["sample"], at)
    if count > MAX_POINTS:
        raise SweepSpecError(f"{at('vary' if sobol is None else 'sample')}: the sweep makes {count} points; at "
                             f"most {MAX_POINTS}")
    report = data.get("report")
    if not isinstance(report, dict) or not report:
        raise SweepSpecError(f"{at('report')}: [report] names at least one value, e.g. "
                             f"min_p = {{column = \"p\", reduce = \"min\"}}")
    reports = []
    for name, spec in report.items():
        what = f"{at('report', name)}: report.{name}"
        if name in names or name in ("point", "status", "message"):
            raise SweepSpecError(f"{what}: the name is taken (by a varied constant or a sweep column)")
        if not isinstance(spec, dict) or set(spec) != {"column", "reduce"}:
            raise SweepSpecError(f"{what}: give {{column = \"...\", reduce = \"...\"}}; got {spec!r}")
        if not isinstance(spec["column"], str):
            raise SweepSpecError(f"{what}: column must be a string; got {spec['column']!r}")
        if spec["reduce"] not in REDUCTIONS:
            raise SweepSpecError(f"{what}: reduce = {spec['reduce']!r}; allowed: {', '.join(REDUCTIONS)}")
        reports.append(Report(name, spec["column"], spec["reduce"]))
    base = FsPath(folder) if folder is not None else FsPath.cwd()
    return Sweep(source, base / path, path, engine, names, axes, tuple(reports), positions, sobol)


def _sample(sample, at):
    """(names, bounds, (n, seed), points) of [sample] method = "sobol": n (a power of 2) points in
    each of A and B, so n (d + 2) runs."""
    if not isinstance(sample, dict):
        raise SweepSpecError(f"{at('sample')}: [sample] must be a table")
    for key in sample:
        if key not in SAMPLE_KEYS:
            raise SweepSpecError(f"{at('sample', key)}: unknown key sample.{key}; known: {', '.join(sorted(SAMPLE_KEYS))}")
    if sample.get("method") != "sobol":
        raise SweepSpecError(f"{at('sample', 'method')}: sample.method = {sample.get('method')!r}; allowed: 'sobol'")
    n = sample.get("n")
    if isinstance(n, bool) or not isinstance(n, int) or n < 2 or n & (n - 1):
        raise SweepSpecError(f"{at('sample', 'n')}: sample.n must be a power of 2, at least 2; got {n!r}")
    seed = sample.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepSpecError(f"{at('sample', 'seed')}: sample.seed must be an integer >= 0; got {seed!r}")
    names, axes = bounds_table(sample.get("bounds"), f"{at('sample', 'bounds')}: sample.bounds", SweepSpecError)
    return names, axes, (n, seed), n * (len(names) + 2)
