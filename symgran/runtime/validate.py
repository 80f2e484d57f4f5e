"""Input checks shared by every runtime entry point.

Each error names the quantity, the offending value (and batch index), and the
allowed range.  Nothing here imports SymPy.
"""
from __future__ import annotations

import numpy as np


__all__ = ["InvalidInputError", "check_parameters", "check_state", "state_problems", "as_batch", "check_finite"]


class InvalidInputError(ValueError):
    """Bad input to a symgran function; the message says what and the allowed range."""


def _in_range(value, lower, upper, lower_open, upper_open):
    ok = True
    if lower is not None:
        ok &= value > lower if lower_open else value >= lower
    if upper is not None:
        ok &= value < upper if upper_open else value <= upper
    return ok


def _range_text(lower, upper, lower_open, upper_open):
    lo = "-inf" if lower is None else repr(lower)
    hi = "inf" if upper is None else repr(upper)
    return f"{'(' if lower is None or lower_open else '['}{lo}, {hi}{')' if upper is None or upper_open else ']'}"


def check_parameters(p, names, bounds):
    p = np.asarray(p, dtype=float)
    if p.ndim not in (1, 2) or p.shape[-1] != len(names):
        raise InvalidInputError(f"parameters must have shape ({len(names)},) or (N, {len(names)}); got {p.shape}")
    for j, (name, (lo, hi, lo_open, hi_open)) in enumerate(zip(names, bounds)):
        col = p[..., j]
        bad = ~np.isfinite(col) | ~_in_range(col, lo, hi, lo_open, hi_open)
        if np.any(bad):
            k = int(np.flatnonzero(np.atleast_1d(bad))[0])
            value = float(np.atleast_1d(col)[k])
            where = f" (batch index {k})" if p.ndim == 2 else ""
            raise InvalidInputError(f"parameter {name} = {value!r}{where} is outside its allowed range "
                                    f"{_range_text(lo, hi, lo_open, hi_open)}")
    return p


def as_batch(a, width, name):
    """Array of shape (width,) or (N, width); a (3, 3) velocity gradient is accepted as L."""
    a = np.asarray(a, dtype=float)
    if width == 9 and a.shape[-2:] == (3, 3):
        a = a.reshape(a.shape[:-2] + (9,))
    if a.ndim not in (1, 2) or a.shape[-1] != width:
        raise InvalidInputError(f"{name} must have shape ({width},) or (N, {width}); got {a.shape}")
    if not np.all(np.isfinite(a)):
        k = int(np.flatnonzero(~np.isfinite(a).reshape(-1, width).all(axis=1))[0])
        raise InvalidInputError(f"{name} has a non-finite entry (batch index {k})")
    return a


def state_problems(layout, x, p=None, det_tol=1e-8):
    """Per point of x (N, >= n_x): why it is not an admissible state ('' where it is), by the
    domain the model's metadata declares (``runtime.layout.StateLayout.problems``).  Never raises:
    the one admissibility rule that ``check_state``, the material-point update and the run checks
    of a path all apply."""
    return layout.problems(x, p, det_tol)


def check_state(layout, x, p=None, det_tol=1e-8):
    """Admissible states (``state_problems``), or InvalidInputError naming the first that is not."""
    why = state_problems(layout, x, p, det_tol)
    bad = np.flatnonzero(why != "")
    if bad.size:
        k = int(bad[0])
        raise InvalidInputError(f"state outside the admissible set: {why[k]} at batch index {k}")
    return x


def check_finite(name, value, x=None, allow_inf=False):
    bad = np.isnan(value) if allow_inf else ~np.isfinite(value)
    if np.any(bad):
        flat = np.atleast_1d(bad)
        flat = flat.reshape(flat.shape[0], -1).any(axis=1) if flat.ndim > 1 else flat
        k = int(np.flatnonzero(flat)[0])
        state = "" if x is None else f" at state {np.atleast_2d(x)[min(k, np.atleast_2d(x).shape[0] - 1)].tolist()}"
        raise FloatingPointError(f"{name} is not finite (batch index {k}){state}")
    return value
