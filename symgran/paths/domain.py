"""Where a path's expressions of t leave their domain, found before or after an integration.

Constants, ramps and tables are checked finite when a path is read.  An expression of t can
leave its domain only where it is evaluated, so it is checked twice:

- ``domain_violation``: before a sub-step runs, on the times it will output (one vectorised
  CasADi call per expression).  A value that is not a finite real number (J: also not > 0, or
  without a finite rate) stops the run naming the expression, instead of NaN or inf inside the
  integrator, which fails without saying why.
- ``attribute_failure``: after an integration failed, between the last output it reached and
  the next.  There an expression may be finite at every output yet have a pole between two,
  ``0.01/(t - 1.3)``: finite wherever it is evaluated, but unbounded, so the integrator runs
  out of steps.  It is found by zooming in on the largest |value| and asking whether the peak
  keeps growing as the bracket shrinks (a pole) or settles (a smooth peak).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .expressions import _short
from .spec import Expression

__all__ = ["DENSE_POINTS", "attribute_failure", "domain_violation", "expression_function"]

DENSE_POINTS = 1024     # points between two outputs scanned for the expression behind a failed integration
ZOOM_POINTS = 33        # points of each zoom on a peak; the bracket narrows 16-fold per zoom
ZOOMS = 14              # 16**-14 ~ 1e-17: the bracket reaches the spacing of doubles near t
UNBOUNDED = 1e3         # a peak that grows this much from the dense scan to the last zoom is a pole


def expression_function(v, key, cache):
    """(t, t_start) -> [value (, the rate J'/(3J) for J)] of one Expression, built once per run."""
    f = cache.get((key, v))
    if f is None:
        ts, t0 = ca.SX.sym("t"), ca.SX.sym("t_start")
        value = v.expr(ts, t0, None)
        value = ca.SX(value) if isinstance(value, float) else value
        out = [value, ca.jacobian(value, ts) / value / 3] if key == "J" else [value]   # as the runner's L
        f = cache[(key, v)] = ca.Function("prescribed", [ts, t0], [ca.vertcat(*out)])
    return f


def _values(f, times, t_step):
    """Rows [value (, J's rate)] of an expression function at ``times``."""
    return np.array(f(ca.DM(np.asarray(times, dtype=float)).T, t_step), dtype=float).reshape(-1, len(times))


def domain_violation(pieces_L, t_step, times, cache):
    """(key, message) for the first of ``times`` (ascending) where an expression of the sub-step is
    not a finite real number (J: also not > 0, or without a finite rate), else None."""
    found = None
    for key, v in pieces_L.items():
        if not isinstance(v, Expression):
            continue
        out = _values(expression_function(v, key, cache), times, t_step)
        value = out[0]
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(value) if key != "J" else ~(np.isfinite(value) & (value > 0) & np.isfinite(out[1]))
        if not bad.any():
            continue
        k = int(np.flatnonzero(bad)[0])
        if found is not None and k >= found[0]:
            continue
        at = f"at t = {float(times[k])!r} s"
        if not np.isfinite(value[k]):
            why = f"is not a finite real number {at} (gives {float(value[k])!r})"
        elif not value[k] > 0:
            why = f"is not > 0 {at} (gives {float(value[k])!r}); J = det F must stay > 0"
        else:
            why = f"has no finite rate J'/(3J) {at} (gives {float(out[1][k])!r})"
        found = (k, key, f"{key} = {_short(v.text)!r} {why}")
    return None if found is None else found[1:]


def _peak(f, row, times, t_step):
    """(t, |value|) of the largest |value| near the largest on ``times``, zoomed in ZOOMS times,
    and that largest on ``times`` itself: a pole's peak grows without bound, a smooth one settles."""
    scan = np.abs(_values(f, times, t_step)[row])
    k = int(np.argmax(scan))
    lo, hi = times[max(k - 1, 0)], times[min(k + 1, len(times) - 1)]
    t_best, best = float(times[k]), float(scan[k])
    for _ in range(ZOOMS):
        grid = np.linspace(lo, hi, ZOOM_POINTS)
        values = np.abs(_values(f, grid, t_step)[row])
        if not np.all(np.isfinite(values)):
            j = int(np.flatnonzero(~np.isfinite(values))[0])
            return float(grid[j]), np.inf, float(scan[k])
        j = int(np.argmax(values))
        if values[j] > best:
            t_best, best = float(grid[j]), float(values[j])
        lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, ZOOM_POINTS - 1)]
        if hi - lo <= 4 * np.spacing(max(abs(lo), abs(hi))):
            break
    return t_best, best, float(scan[k])


def attribute_failure(pieces_L, t_step, t_last, t_next, cache):
    """(key, message) of the expression behind an integration that failed after ``t_last`` and
    before the output ``t_next``: one that is not a finite real number there, or one with a pole
    there (``UNBOUNDED``); else None."""
    times = np.linspace(t_last, t_next, DENSE_POINTS + 1)
    bad = domain_violation(pieces_L, t_step, times, cache)
    if bad is not None:
        return bad
    for key, v in pieces_L.items():
        if not isinstance(v, Expression):
            continue
        row = 1 if key == "J" else 0          # for J, what enters L is its rate
        t_peak, peak, scanned = _peak(expression_function(v, key, cache), row, times, t_step)
        if peak > UNBOUNDED * max(scanned, np.finfo(float).tiny):
            what = f"|{key}'s rate J'/(3J)|" if key == "J" else f"|{key}|"
            reached = "reaches inf" if np.isinf(peak) else f"reaches {peak:.3g}"
            return key, (f"{key} = {_short(v.text)!r} is unbounded near t = {t_peak!r} s ({what} {reached} there, "
                         f"{scanned:.3g} at most on a scan of {DENSE_POINTS + 1} points from t = {t_last!r} s)")
    return None
