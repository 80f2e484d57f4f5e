"""A fit read from TOML: load paths with measured curves or scalar targets, and the constants to fit.

```toml
[[data]]
path = "shear.toml"               # a load path, as for `symgran run`
csv = "measured.csv"              # columns: t, the fitted columns, optional sigma_<column>
columns = ["p", "T12"]
weights = {p = 1.0}               # optional: default 1/sigma where given, else 1/(range of the column)
normalise = {p = "initial"}       # optional: compare p/p(0), data and model each by its own first value
[[data]]
path = "shear.toml"
targets = {T12 = {reduce = "max", value = 0.28}}      # optional weight (default 1/|value|)
[[data]]
path = "shear.toml"
name = "recovery"                 # a target named apart from its column, normalised by its first value,
targets = {back = {column = "p", reduce = "time", level = 0.9, after = "min", value = 2.5, normalise = "initial"}}
[fit]
parameters = {G = [1e3, 1e5], tau = [0.01, 10.0]}   # bounds
start = {tau = 1.0}                 # optional; default: the model's value (or the path's)
```

Relative paths are resolved against the fit file's folder.  Every error names the file, the line
and the key, and is an ``InvalidInputError`` (exit 2).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np

from ..paths.toml_reader import bounds_table, finite_number, load_toml, read_input
from ..runtime.validate import InvalidInputError

__all__ = ["Curve", "DataSet", "Fit", "FitSpecError", "Target", "parse_fit", "read_fit"]

TOP_KEYS = {"data", "fit"}
DATA_KEYS = {"path", "csv", "columns", "weights", "normalise", "targets", "name"}
FIT_KEYS = {"parameters", "start"}
TARGET_REDUCTIONS = ("min", "max", "first", "last", "time")
TARGET_KEYS = {"reduce", "value", "weight", "column", "normalise", "level", "after"}
TIME_AFTER = ("start", "min", "max")


class FitSpecError(InvalidInputError):
    """A fit that cannot run as written; the message names the file, the line and the key."""


@dataclass(frozen=True)
class Curve:
    """One measured column: data (t, values), its weights per point, normalised or not."""

    column: str
    t: np.ndarray
    values: np.ndarray
    weights: np.ndarray
    normalise: bool


@dataclass(frozen=True)
class Target:
    """A scalar target: ``reduce`` of a column (min, max, first, last), or the first time at which it
    reaches ``level`` after its start, minimum or maximum (``after``), compared with ``value``."""

    name: str
    column: str
    reduce: str
    value: float
    weight: float
    normalise: bool = False
    level: float | None = None
    after: str = "start"


@dataclass
class DataSet:
    name: str
    path_file: FsPath
    curves: list = field(default_factory=list)
    targets: list = field(default_factory=list)


@dataclass(frozen=True)
class Fit:
    source: str
    datasets: tuple
    names: tuple            # the fitted constants
    lower: np.ndarray
    upper: np.ndarray
    start: dict             # name -> value given (others: the model's)


def read_fit(filename) -> Fit:
    """The fit in ``filename``, its relative paths resolved against the file's folder."""
    return read_input(filename, parse_fit, FitSpecError, "a fit")


def _number(value, what):
    return finite_number(value, what, FitSpecError)


def _read_csv(file, what):
    try:
        with open(file, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise FitSpecError(f"{what}: {file}: cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise FitSpecError(f"{what}: {file}: not UTF-8 text") from exc
    if len(rows) < 2:
        raise FitSpecError(f"{what}: {file}: needs a header and at least one row")
    header = [h.strip() for h in rows[0]]
    try:
        data = np.array([[float(v) for v in row] for row in rows[1:] if row], dtype=float)
    except ValueError as exc:
        raise FitSpecError(f"{what}: {file}: not numbers: {exc}") from exc
    if data.shape[1] != len(header):
        raise FitSpecError(f"{what}: {file}: rows of {data.shape[1]} values under a header of {len(header)}")
    if not np.all(np.isfinite(data)):
        raise FitSpecError(f"{what}: {file}: values that are not finite")
    return {h: data[:, k] for k, h in enumerate(header)}


def _curves(entry, table, where):
    columns = entry.get("columns")
    if not isinstance(columns, list) or not columns or not all(isinstance(c, str) for c in columns):
        raise FitSpecError(f"{where('columns')}: columns = [\"...\", ...] names the fitted columns of the csv")
    if "t" not in table:
        raise FitSpecError(f"{where('csv')}: the csv needs a column t")
    t = table["t"]
    if np.any(np.diff(t) <= 0):
        raise FitSpecError(f"{where('csv')}: the csv's t must increase")
    weights, normalise = entry.get("weights", {}), entry.get("normalise", {})
    for key, mapping in (("weights", weights), ("normalise", normalise)):
        if not isinstance(mapping, dict) or set(mapping) - set(columns):
            raise FitSpecError(f"{where(key)}: {key} = {{column = ...}} for fitted columns only; got {mapping!r}")
    curves = []
    for c in columns:
        if c not in table:
            raise FitSpecError(f"{where('columns')}: column {c!r} is not in the csv (its columns: {', '.join(table)})")
        norm = normalise.get(c)
        if norm not in (None, "initial"):
            raise FitSpecError(f"{where('normalise')}: normalise.{c} = {norm!r}; allowed: \"initial\"")
        values = table[c] / table[c][0] if norm else table[c]
        if norm and table[c][0] == 0:
            raise FitSpecError(f"{where('normalise')}: normalise.{c}: the csv's first {c} is 0")
        if c in weights:
            w = np.full(len(t), _number(weights[c], f"{where('weights')}: weights.{c}"))
        elif f"sigma_{c}" in table:
            sigma = table[f"sigma_{c}"] / (abs(table[c][0]) if norm else 1.0)
            if np.any(sigma <= 0):
                raise FitSpecError(f"{where('csv')}: sigma_{c} must be > 0")
            w = 1.0 / sigma
        else:
            span = float(np.ptp(values))
            if span == 0:
                raise FitSpecError(f"{where('columns')}: column {c!r} is constant in the csv: give weights.{c}")
            w = np.full(len(t), 1.0 / span)
        curves.append(Curve(c, t, values, w, bool(norm)))
    return curves


def _targets(spec, where):
    if not isinstance(spec, dict) or not spec:
        raise FitSpecError(f"{where('targets')}: targets = {{column = {{reduce = \"max\", value = ...}}}}")
    out = []
    for name, t in spec.items():
        what = f"{where('targets')}: targets.{name}"
        if not isinstance(t, dict) or not {"reduce", "value"} <= set(t) or set(t) - TARGET_KEYS:
            raise FitSpecError(f"{what}: give {{reduce = \"...\", value = ...}} (and optionally "
                               f"{', '.join(sorted(TARGET_KEYS - {'reduce', 'value'}))}); got {t!r}")
        if t["reduce"] not in TARGET_REDUCTIONS:
            raise FitSpecError(f"{what}: reduce = {t['reduce']!r}; allowed: {', '.join(TARGET_REDUCTIONS)}")
        column = t.get("column", name)
        if not isinstance(column, str):
            raise FitSpecError(f"{what}: column = \"...\" names the column; got {column!r}")
        if t.get("normalise", None) not in (None, "initial"):
            raise FitSpecError(f"{what}: normalise = {t['normalise']!r}; allowed: \"initial\"")
        timed = t["reduce"] == "time"
        if timed != ("level" in t):
            raise FitSpecError(f"{what}: " + ("reduce = \"time\" needs level = ... (the value reached)" if timed
                                              else "level goes with reduce = \"time\""))
        if "after" in t and (not timed or t["after"] not in TIME_AFTER):
            raise FitSpecError(f"{what}: after = {t['after']!r} goes with reduce = \"time\" and is one of "
                               f"{', '.join(TIME_AFTER)}")
        value = _number(t["value"], f"{what}: value")
        weight = _number(t["weight"], f"{what}: weight") if "weight" in t else 1.0 / (abs(value) if value else 1.0)
        out.append(Target(name, column, t["reduce"], value, weight, t.get("normalise") == "initial",
                          _number(t["level"], f"{what}: level") if timed else None, t.get("after", "start")))
    return out


def parse_fit(text: str, source: str = "<fit>", folder=None) -> Fit:
    data, at, _ = load_toml(text, source, FitSpecError, TOP_KEYS)
    base = FsPath(folder) if folder is not None else FsPath.cwd()
    entries = data.get("data")
    if not isinstance(entries, list) or not entries:
        raise FitSpecError(f"{source}: a fit needs at least one [[data]]")
    datasets = []
    for k, entry in enumerate(entries):
        def where(key, k=k):
            return f"{source}: data {k + 1}: {key}"
        for key in entry:
            if key not in DATA_KEYS:
                raise FitSpecError(f"{where(key)}: unknown key; known: {', '.join(sorted(DATA_KEYS))}")
        if not isinstance(entry.get("path"), str):
            raise FitSpecError(f"{where('path')}: path = \"...\" names the load path")
        ds = DataSet(str(entry.get("name", FsPath(entry["path"]).stem if "csv" not in entry else
                                  FsPath(str(entry["csv"])).stem)), base / entry["path"])
        if "csv" in entry:
            if not isinstance(entry["csv"], str):
                raise FitSpecError(f"{where('csv')}: csv = \"...\" names the measured curves")
            ds.curves = _curves(entry, _read_csv(base / entry["csv"], where("csv")), where)
        elif any(k in entry for k in ("columns", "weights", "normalise")):
            raise FitSpecError(f"{where('columns')}: columns, weights and normalise go with a csv")
        if "targets" in entry:
            ds.targets = _targets(entry["targets"], where)
        if not ds.curves and not ds.targets:
            raise FitSpecError(f"{where('csv')}: a [[data]] gives a csv, targets, or both")
        datasets.append(ds)
    names_seen = [d.name for d in datasets]
    for name in names_seen:
        if names_seen.count(name) > 1:
            raise FitSpecError(f"{source}: two [[data]] are named {name!r}: give each a name = \"...\"")
    fit = data.get("fit")
    if not isinstance(fit, dict):
        raise FitSpecError(f"{at('fit')}: [fit] gives the constants to fit: parameters = {{name = [low, high]}}")
    for key in fit:
        if key not in FIT_KEYS:
            raise FitSpecError(f"{at('fit', key)}: unknown key fit.{key}; known: {', '.join(sorted(FIT_KEYS))}")
    names, bounds = bounds_table(fit.get("parameters"), f"{at('fit', 'parameters')}: fit.parameters", FitSpecError)
    lower, upper = [b[0] for b in bounds], [b[1] for b in bounds]
    start = fit.get("start", {})
    if not isinstance(start, dict) or set(start) - set(names):
        raise FitSpecError(f"{at('fit', 'start')}: fit.start gives start values of fitted constants only; got {start!r}")
    start = {k: _number(v, f"{at('fit', 'start')}: fit.start.{k}") for k, v in start.items()}
    for k, v in start.items():
        i = names.index(k)
        if not lower[i] <= v <= upper[i]:
            raise FitSpecError(f"{at('fit', 'start')}: fit.start.{k} = {v!r} is outside its bounds "
                               f"[{lower[i]!r}, {upper[i]!r}]")
    return Fit(source, tuple(datasets), names, np.array(lower), np.array(upper), start)

