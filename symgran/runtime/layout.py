"""A model's state as its generated metadata declares it (``STATE_GROUPS``): the one reader.

Admissibility, the offsets the integrators subtract, the sampling domain of
``symgran verify``, initial tables of a path, and where the volumetric scalar
and the unimodular tensor sit (the material-point update's exact elastic
predictor) are all read here, so that no other module names a state.
"""
from __future__ import annotations

import numpy as np

from .conditions import evaluate
from .tensors import sym_matrix

__all__ = ["StateLayout"]


class StateLayout:
    """The state groups of one generated module, with the operations the toolkit needs on them."""

    def __init__(self, module):
        self.module = module
        self.names = tuple(module.STATE_NAMES)
        self.n = len(self.names)
        self.groups = tuple(module.STATE_GROUPS)
        self.scalars = tuple(g for g in self.groups if g["kind"] == "scalar")
        tensors = [g for g in self.groups if g["kind"] == "unimodular_tensor"]
        self.tensor = tensors[0] if tensors else None
        #: slice of the tensor's six components in the state vector (None without a tensor)
        self.tensor_slice = slice(self.tensor["index"], self.tensor["index"] + 6) if self.tensor else None
        volumetric = [g["index"] for g in self.scalars if g["kinematics"] == "volumetric"]
        #: indices of the scalars with elastic rate x tr L
        self.volumetric = tuple(volumetric)
        self.parameter_names = tuple(module.PARAMETER_NAMES)
        self.named_states = {k: np.array(v["x"], dtype=float) for k, v in module.NAMED_STATES.items()}

    # -- values that may depend on parameters ---------------------------------------
    def _parameters(self, p):
        p = np.asarray(p, dtype=float)
        return {n: p[..., k] for k, n in enumerate(self.parameter_names)}

    def value(self, text, p):
        """A number, or an expression of parameters, at parameters p (broadcasts over a batch of p)."""
        if text is None or isinstance(text, (int, float)):
            return text
        return evaluate(text, self._parameters(p))

    # -- offsets ------------------------------------------------------------------
    def reference(self) -> np.ndarray:
        """The state integrators subtract (each scalar's reference, the identity tensor)."""
        ref = np.zeros(self.n)
        for g in self.scalars:
            ref[g["index"]] = g["reference"]
        if self.tensor:
            ref[self.tensor["index"]:self.tensor["index"] + 3] = 1.0
        return ref

    def tensor_matrices(self, X):
        """(..., 3, 3) matrices of the tensor state of states or state-shaped rates X (..., n)."""
        return sym_matrix(np.asarray(X)[..., self.tensor_slice])

    # -- admissibility ----------------------------------------------------------------
    def problems(self, x, p=None, det_tol=1e-8):
        """Per point of x (N, >= n): why it is not an admissible state ('' where it is): not finite, a
        scalar outside its interval, the tensor not symmetric positive definite or |det - 1| >
        det_tol.  Bounds that are expressions of parameters are skipped when p is None.  Never raises."""
        x2 = np.atleast_2d(np.asarray(x, dtype=float))[:, :self.n]
        m = x2.shape[0]
        why = np.full(m, "", dtype=object)
        finite = np.all(np.isfinite(x2), axis=1)
        why[~finite] = "the state is not finite"
        xs = np.where(finite[:, None], x2, 1.0)
        checks = []
        for g in self.scalars:
            v = xs[:, g["index"]]
            lo, hi = g["lower"], g["upper"]
            if (isinstance(lo, str) or isinstance(hi, str)) and p is None:
                lo, hi = (None if isinstance(lo, str) else lo), (None if isinstance(hi, str) else hi)
            lo_v, hi_v = self.value(lo, p), self.value(hi, p)
            bad = np.zeros(m, dtype=bool)
            if lo_v is not None:
                bad |= (v <= lo_v) if g["lower_open"] else (v < lo_v)
            if hi_v is not None:
                bad |= (v >= hi_v) if g["upper_open"] else (v > hi_v)
            checks.append((bad, _interval_text(g, lo_v, hi_v, v)))
        if self.tensor:
            B = sym_matrix(xs[:, self.tensor_slice])
            with np.errstate(all="ignore"):
                det = _det3(B)
                # Sylvester's criterion: positive definite iff the leading principal minors are > 0
                definite = (B[:, 0, 0] > 0) & (B[:, 0, 0] * B[:, 1, 1] - B[:, 0, 1] ** 2 > 0) & (det > 0)
            name = self.tensor["name"]
            checks.append((~definite, lambda k: f"{name} must be symmetric positive definite; smallest "
                                                f"eigenvalue {float(np.linalg.eigvalsh(B[k])[0])!r}"))
            checks.append((np.abs(det - 1) > det_tol,
                           lambda k: f"|det {name} - 1| must be <= {det_tol!r}; got {float(abs(det[k] - 1))!r}"))
        for bad, text in checks:
            for k in np.flatnonzero(bad & (why == "")):
                why[k] = text(k)
        return why

    def det_defect(self, X):
        """det - 1 of the tensor state per row (zeros without a tensor)."""
        X = np.atleast_2d(X)
        if not self.tensor:
            return np.zeros(len(X))
        return _det3(self.tensor_matrices(X)) - 1

    def unimodular(self, x):
        """The state ``x`` (n + anything after) with its tensor scaled to det 1.

        A unimodular tensor's rates keep det = 1 exactly, but an integrator's error does not: a step
        leaves a defect of its tolerance's order, and a path of 10 000 steps adds them up
        past what ``state_violation`` allows.  Paths take each step's end state through here."""
        x = np.array(x, dtype=float)
        if self.tensor:
            det = float(_det3(self.tensor_matrices(x[:self.n])))
            x[self.tensor_slice] *= det ** (-1.0 / 3.0)
        return x

    # -- sampling (symgran verify) ------------------------------------------------------
    def sample(self, rng, n, p, smooth=False):
        """n states drawn from the declared domain (``smooth``: the pieces away from kinks)."""
        X = np.empty((n, self.n))
        for g in self.groups:
            if g["kind"] == "scalar":
                X[:, g["index"]] = self._draw(rng, n, g["smooth" if smooth else "sample"], p)
            else:
                if smooth:
                    A = np.eye(3) + g["smooth_spread"] * rng.normal(size=(n, 3, 3))
                    S = A @ np.transpose(A, (0, 2, 1))
                else:
                    lo, hi = np.log10(g["spread"][0]), np.log10(g["spread"][1])
                    spread = 10 ** rng.uniform(lo, hi, size=(n, 1, 1))
                    A = np.eye(3) + spread * rng.normal(size=(n, 3, 3))
                    S = A @ np.transpose(A, (0, 2, 1)) + 1e-9 * np.eye(3)
                S /= np.cbrt(np.linalg.det(S))[:, None, None]
                i = g["index"]
                X[:, i:i + 6] = np.stack([S[:, 0, 0], S[:, 1, 1], S[:, 2, 2], S[:, 0, 1], S[:, 0, 2], S[:, 1, 2]],
                                         axis=1)
        return X

    def _draw(self, rng, n, pieces, p):
        weights = np.array([piece[-1] for piece in pieces], dtype=float)
        choice = rng.choice(len(pieces), size=n, p=weights / weights.sum()) if len(pieces) > 1 else np.zeros(n, int)
        out = np.empty(n)
        for k, piece in enumerate(pieces):
            rows = choice == k
            m = int(rows.sum())
            if piece[0] == "uniform":
                lo, hi = float(self.value(piece[1], p)), float(self.value(piece[2], p))
                out[rows] = rng.uniform(lo, hi, m)
            else:
                ref, a, b = (float(self.value(v, p)) for v in piece[1:4])
                gap = 10 ** rng.uniform(np.log10(a), np.log10(b), m)
                out[rows] = ref - gap if piece[4] == "below" else ref + gap
        return out

    # -- initial tables of a path ----------------------------------------------------------
    def initial_keys(self):
        keys = {"state"} | set(self.names)
        for g in self.scalars:
            keys |= set(g["aliases"])
        return keys

    def initial_state(self, table: dict):
        """The state an [initial] table gives: ``state = "<named state>"``, or components by name
        (aliases allowed), scalars defaulting to their declared initial value, the tensor to the
        identity, and its 33 component completing det = 1 when omitted.  Raises ValueError naming
        the key."""
        unknown = sorted(set(table) - self.initial_keys())
        if unknown:
            raise ValueError(f"unknown key {unknown[0]!r}; known: {', '.join(sorted(self.initial_keys()))}")
        if "state" in table:
            others = sorted(set(table) - {"state"})
            if others:
                raise ValueError(f"give either state = ... or components, not both ({', '.join(others)})")
            if table["state"] not in self.named_states:
                raise ValueError(f"unknown state {table['state']!r}; known: {', '.join(self.named_states) or 'none'}")
            return self.named_states[table["state"]].copy()
        x = np.zeros(self.n)
        for g in self.scalars:
            given = [k for k in (g["name"], *g["aliases"]) if k in table]
            if len(given) > 1:
                raise ValueError(f"give {' or '.join(given)}, not both")
            if given and given[0] != g["name"]:
                alias = given[0]
                x[g["index"]] = float(evaluate(g["aliases"][alias], {alias: float(table[alias])}))
            elif given:
                x[g["index"]] = float(table[g["name"]])
            elif g["initial"] is not None:
                x[g["index"]] = g["initial"]
            else:
                named = f" (or state = \"{next(iter(self.named_states))}\")" if self.named_states else ""
                raise ValueError(f"needs {g['name']}{named}")
        if self.tensor:
            c = self.tensor["components"]
            i = self.tensor["index"]
            b = {k: float(table.get(k, 1.0 if k in c[:3] else 0.0)) for k in c}
            if c[2] not in table:   # det B = B33 (B11 B22 - B12^2) + (terms without B33) = 1
                B = np.array([[b[c[0]], b[c[3]], b[c[4]]], [b[c[3]], b[c[1]], b[c[5]]], [b[c[4]], b[c[5]], 0.0]])
                minor = b[c[0]] * b[c[1]] - b[c[3]] ** 2
                b[c[2]] = (1.0 - np.linalg.det(B)) / minor
            x[i:i + 6] = [b[k] for k in c]
        return x


def _interval_text(g, lo, hi, v):
    """The message for point k: the interval, with a parameter bound's name and value."""
    def bound(text, value, k):
        value = float(np.broadcast_to(value, v.shape)[k])
        return f"{text} = {value!r}" if isinstance(text, str) else repr(value)
    left = "(" if lo is None or g["lower_open"] else "["
    right = ")" if hi is None or g["upper_open"] else "]"
    return lambda k: (f"{g['name']} must be in {left}{'-inf' if lo is None else bound(g['lower'], lo, k)}, "
                      f"{'inf' if hi is None else bound(g['upper'], hi, k)}{right}; got {float(v[k])!r}")


def _det3(B):
    """det of (..., 3, 3) matrices, written out (a tenth of ``np.linalg.det``'s time on a path's rows)."""
    return (B[..., 0, 0] * (B[..., 1, 1] * B[..., 2, 2] - B[..., 1, 2] * B[..., 2, 1])
            - B[..., 0, 1] * (B[..., 1, 0] * B[..., 2, 2] - B[..., 1, 2] * B[..., 2, 0])
            + B[..., 0, 2] * (B[..., 1, 0] * B[..., 2, 1] - B[..., 1, 1] * B[..., 2, 0]))
