"""Finite at singular points: every generated function and Jacobian at the inputs a model declares.

A derivation declares, with ``ModelBuilder.singular_point``, the states and
velocity gradients where its laws are singular or not smooth (a 0/0, an
infinite limit, a kink), and the rest state.  The generated modules carry them
as ``SINGULAR_POINTS``.  There every function that the numpy module exports
for the C library (``C_SIGNATURES``: the rates, stress, energetics, outputs
and all their Jacobians) is evaluated, on the numpy module and, when it could
be built, on the C library, and each entry must be finite: where no derivative
exists the kink convention gives the inactive branch's value (docs/model.md),
never NaN.  Only the diagnostics of ``outputs`` may be infinite (the limits
their docs state), never NaN.  A failure names the backend, the
function, the entry by the names of its row and column
(``rhs_jac: d f[<state>] / d <input>``) and the point.  Finite-difference and
sampled checks keep away from these places, so nothing else looks there.
"""
from __future__ import annotations

import time

import numpy as np

from .result import FAIL, NOT_RUN, PASS, CheckResult

__all__ = ["check_singular_points", "entry_name", "MAY_BE_INFINITE"]

NAME = "finite at singular points"

#: failures kept in the result's data for each output block of a function on a backend (all are counted)
FIRST = 20

#: functions whose values may be +-inf (diagnostics, as Model.outputs allows); NaN is never allowed
MAY_BE_INFINITE = ("outputs",)


def entry_name(numpy_module, fn: str, k: int, flat: int) -> str:
    """The name of entry ``flat`` (row-major) of output block ``k`` of ``fn``: 'd f[<state>] / d <input>'."""
    shape = numpy_module.C_SIGNATURES[fn][1][k]
    index = tuple(int(i) for i in np.unravel_index(flat, shape)) if shape else ()
    entries = getattr(numpy_module, "BLOCK_ENTRIES", {}).get(fn)
    if entries is None:                   # a module generated before BLOCK_ENTRIES
        return f"output {k}, entry {index}"
    label, rows, cols = entries[k]
    names = [getattr(numpy_module, n) if isinstance(n, str) else n for n in (rows, cols) if n != ""]
    parts = [names[axis][i] for axis, i in enumerate(index)]
    value = label + (f"[{parts[0]}]" if rows != "" else "")
    return f"d {value} / d {parts[-1]}" if cols != "" else value


def _call(backend, fn, args, X, L, P):
    out = getattr(backend, fn)(*((X, L, P) if "L" in args else (X, P)))
    return out if isinstance(out, tuple) else (out,)


def check_singular_points(numpy_module, P, c_library=None) -> CheckResult:
    """Every C_SIGNATURES function of the numpy module (and of ``c_library``, a CLibrary, when it is
    not None or an exception) at every declared singular point; see the module docstring."""
    t0 = time.perf_counter()
    points = getattr(numpy_module, "SINGULAR_POINTS", ())
    if not points:
        return CheckResult(NAME, "numerical", NOT_RUN, where="the derivation declares no singular points "
                           "(ModelBuilder.singular_point)", seconds=time.perf_counter() - t0)
    X = np.array([q["x"] for q in points], dtype=float)
    L = np.array([q["L"] for q in points], dtype=float)
    backends = [("numpy", numpy_module)]
    if c_library is not None and not isinstance(c_library, Exception):
        backends.append(("C", c_library))
    failures, counts, kept = [], {}, {}   # all counted by function; the first FIRST of each block kept
    n_entries = 0
    with np.errstate(all="ignore"):
        for backend_name, backend in backends:
            for fn, (args, shapes) in numpy_module.C_SIGNATURES.items():
                for k, block in enumerate(_call(backend, fn, args, X, L, P)):
                    block = np.asarray(block, dtype=float).reshape(len(points), -1)
                    n_entries += block.size
                    bad = np.isnan(block) if fn in MAY_BE_INFINITE else ~np.isfinite(block)
                    for i, flat in zip(*np.nonzero(bad)):
                        key = f"{fn} ({backend_name})"
                        counts[key] = counts.get(key, 0) + 1
                        kept[key, k] = kept.get((key, k), 0) + 1
                        if kept[key, k] <= FIRST:
                            failures.append({"backend": backend_name, "function": fn,
                                             "entry": entry_name(numpy_module, fn, k, int(flat)),
                                             "value": float(block[i, flat]), "point": points[i]["label"],
                                             "x": list(points[i]["x"]), "L": list(points[i]["L"])})
    labels = "; ".join(q["label"] for q in points)
    detail = (f"{len(points)} points ({labels}); every function and Jacobian on {' and '.join(b for b, _ in backends)}"
              f", {n_entries} entries, each finite (outputs may be +-inf, never NaN)")
    total = sum(counts.values())
    data = {"points": [q["label"] for q in points], "backends": [b for b, _ in backends], "failures": failures,
            "non_finite_entries": counts}
    if not failures:
        return CheckResult(NAME, "numerical", PASS, 0.0, "", detail, time.perf_counter() - t0, data)
    first = failures[0]
    where = (f"{first['function']}: {first['entry']} = {first['value']} ({first['backend']}) at {first['point']!r}: "
             f"x={first['x']}, L={first['L']}")
    if total > 1:
        where += f"; {total} non-finite entries in all: " + ", ".join(f"{k} {v}" for k, v in counts.items())
    return CheckResult(NAME, "numerical", FAIL, float(total), where, detail, time.perf_counter() - t0, data)
