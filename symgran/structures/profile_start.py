"""A layer's start from an earlier run's profile file (``NAME_profiles.csv``, ``LayerResult``).

The file holds, per profile time and cell, the cell's centre height ``y``, its height ``dy``, its
shear rate ``L12`` and the model's states.  A start at one of its times takes each cell's state,
each cell's mass per area rho(x) dy (so that the run goes on with the mass it had), and the node
velocities v_0 = 0, v_{j+1} = v_j + L12_j dy_j (the differences the file's L12 was made of).
"""
from __future__ import annotations

import csv
import math

import numpy as np

from .layer import LayerError

__all__ = ["HEIGHT_TOLERANCE", "profile_at", "profile_start"]

HEIGHT_TOLERANCE = 1e-6     # relative: a layer's written height against its profile file's


def profile_at(file, t=None, source="layer") -> tuple[float, dict]:
    """(t, {column: values of the cells 1..N}) of profile ``file`` at its time ``t`` (its last by
    default); a file that is not such a table, or a time it does not hold, raises ``LayerError``."""
    at = f"{source}: start.profile = {str(file)!r}"
    try:
        with open(file, newline="", encoding="utf-8") as fh:
            rows = [row for row in csv.reader(fh) if row]
    except OSError as exc:
        raise LayerError(f"{at}: cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise LayerError(f"{at}: not UTF-8 text") from exc
    header = [h.strip() for h in rows[0]] if rows else []
    missing = [c for c in ("t", "cell", "dy", "L12") if c not in header]
    if missing or len(rows) < 2:
        raise LayerError(f"{at}: not a layer's profile file: it needs a header with t, cell, dy, L12 and "
                         f"the model's states, and rows under it" + (f" (no {', '.join(missing)})" if missing else ""))
    try:
        table = np.array([[float(v) for v in row] for row in rows[1:]], dtype=float)
    except ValueError as exc:
        raise LayerError(f"{at}: not numbers: {exc}") from exc
    if table.shape[1] != len(header):
        raise LayerError(f"{at}: rows of {table.shape[1]} values under a header of {len(header)}")
    times = np.unique(table[:, header.index("t")]).tolist()
    if t is None:
        chosen = times[-1]
    else:
        near = min(times, key=lambda s: abs(s - t))
        if abs(near - t) > 1e-9 * max(1.0, abs(t)):
            raise LayerError(f"{at}: holds no profile at t = {t!r} s; its times run from {times[0]!r} to "
                             f"{times[-1]!r} s, the nearest {near!r} s")
        chosen = near
    rows_at = table[table[:, header.index("t")] == chosen]
    cells = rows_at[:, header.index("cell")]
    if not np.array_equal(cells, np.arange(1.0, len(cells) + 1)):
        raise LayerError(f"{at}: at t = {chosen!r} s its cells are not 1..N in order")
    values = {name: rows_at[:, k] for k, name in enumerate(header)}
    if not (np.all(np.isfinite(values["dy"]) & (values["dy"] > 0)) and np.all(np.isfinite(values["L12"]))):
        raise LayerError(f"{at}: at t = {chosen!r} s it holds cells whose dy is not a finite number > 0 m, "
                         f"or whose L12 is not finite")
    return chosen, values


def profile_start(model, P, layer):
    """(X, v, dm): the cells' states (N, n_x), the N + 1 node velocities and the cells' masses per
    area of ``layer.start = {"profile": file, "t": t}``; the file's cells must be the layer's, and
    their heights must add up to its height (to ``HEIGHT_TOLERANCE``)."""
    t, values = profile_at(layer.start["profile"], layer.start.get("t"), layer.source)
    at = f"{layer.source}: start.profile = {layer.start['profile']!r} at t = {t!r} s"
    missing = [name for name in model.state_names if name not in values]
    if missing:
        raise LayerError(f"{at}: has no column of model {model.name!r}'s states {', '.join(missing)}")
    n = len(values["dy"])
    if n != layer.cells:
        raise LayerError(f"{at}: holds {n} cells, the layer has cells = {layer.cells}")
    height = float(np.sum(values["dy"]))
    if not math.isclose(height, layer.height, rel_tol=HEIGHT_TOLERANCE):
        raise LayerError(f"{at}: its cells are {height!r} m high, the layer's height is {layer.height!r} m")
    X = np.column_stack([values[name] for name in model.state_names])
    if not np.all(np.isfinite(X)):
        raise LayerError(f"{at}: holds cell states that are not finite numbers")
    dm = np.asarray(model.numpy.density(X, P), dtype=float).reshape(n) * values["dy"]
    v = np.concatenate([[0.0], np.cumsum(values["L12"] * values["dy"])])
    return X, v, dm
