"""Numerical checks through the generated code (what users actually run).

Everything model-specific is read from the generated module's metadata: the
states and their sampling domain (``STATE_GROUPS``, through
:class:`~symgran.runtime.layout.StateLayout`), the branches the falsification
must sample (``BRANCHES``) and where the model is smooth (``SMOOTH_WHERE``),
both conditions over state, input (L11 ... L33), output and parameter names.

* falsification of D >= 0 on >= 1e5 admissible samples over the whole domain,
  with D = T·D − ρ∂Σ/∂x·f from separately generated pieces (stress, energy
  rate), never from a certificate such as (29); each declared branch must be
  hit; a counterexample is re-evaluated at 50 digits from the SymPy expressions;
* d(det B)/dt = 0 to round-off for the unimodular tensor state (B̄e of (9));
* Jacobians against central finite differences at smooth points;
* numpy and CasADi backends agree;
* the generated C agrees with the generated numpy (when a C compiler runs).
"""
from __future__ import annotations

import time

import numpy as np

from ..runtime.conditions import evaluate
from ..runtime.layout import StateLayout
from ..runtime.tensors import sym_matrix
from .result import FAIL, NOT_RUN, PASS, CheckResult

__all__ = ["sample_domain", "velocity_gradients", "condition_values", "smooth_points", "SmoothPointsError",
           "check_falsification", "check_determinant_rate", "check_jacobians", "check_backends",
           "check_c_library"]

#: the Jacobian check draws at most this many candidate points per smooth point it needs
SMOOTH_DRAWS_PER_POINT = 1000


def velocity_gradients(rng, n):
    """|L| log-uniform over 10 decades (I from ~0 to >> 1 in the granular model), 1 % exactly 0."""
    L = rng.normal(size=(n, 9)) * 10 ** rng.uniform(-4, 6, size=(n, 1))
    L[rng.random(n) < 0.01] = 0.0
    return L


def sample_domain(numpy_module, rng, n, P, layout=None):
    """n admissible states over the whole declared domain (``StateLayout.sample``) and n velocity
    gradients (:func:`velocity_gradients`)."""
    layout = layout or StateLayout(numpy_module)
    X = layout.sample(rng, n, P)
    return X, velocity_gradients(rng, n)


def condition_values(numpy_module, X, L, P, outputs=None):
    """Every name a ``BRANCHES`` or ``SMOOTH_WHERE`` text may read, by name: parameters, states,
    inputs and outputs (arrays over the points; ``outputs`` computed unless given)."""
    if outputs is None:
        with np.errstate(all="ignore"):
            outputs = numpy_module.outputs(X, L, P)
    values = {name: P[k] for k, name in enumerate(numpy_module.PARAMETER_NAMES)}
    for names, block in ((numpy_module.STATE_NAMES, X), (numpy_module.INPUT_NAMES, L),
                         (numpy_module.OUTPUT_NAMES, outputs)):
        values.update({name: block[..., k] for k, name in enumerate(names)})
    return values


def _holds(text, values, n):
    """The condition ``text`` at each of n points (a boolean array)."""
    return np.broadcast_to(np.asarray(evaluate(text, values), dtype=bool), (n,))


def _dissipation_from_pieces(numpy_module, X, L, P):
    T = sym_matrix(numpy_module.stress(X, P))
    Lm = L.reshape(-1, 3, 3)
    D = 0.5 * (Lm + np.transpose(Lm, (0, 2, 1)))
    power = np.einsum("nij,nij->n", T, D)
    rate = numpy_module.energetics(X, L, P)[:, numpy_module.ENERGETICS_NAMES.index("energy_rate")]
    return power - rate, np.abs(power) + np.abs(rate)


def check_falsification(numpy_module, P, n=100_000, seed=0, high_precision=None) -> CheckResult:
    """D >= 0 on n samples of the whole domain; every branch of ``BRANCHES`` must be hit."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    X, L = sample_domain(numpy_module, rng, n, P)
    with np.errstate(all="ignore"):
        D, scale = _dissipation_from_pieces(numpy_module, X, L, P)
        values = condition_values(numpy_module, X, L, P)
        fractions = {label: float(np.mean(_holds(condition, values, n)))
                     for label, condition in numpy_module.BRANCHES}
    data = {"samples": n, "branch_fractions": fractions}
    if not np.all(np.isfinite(D)):
        k = int(np.flatnonzero(~np.isfinite(D))[0])
        return CheckResult("falsification D >= 0", "numerical", FAIL, where=f"non-finite D at x={X[k].tolist()}, "
                           f"L={L[k].tolist()}", seconds=time.perf_counter() - t0, data=data)
    rel = D / (scale + 1e-300)
    k = int(np.argmin(rel))
    worst = float(rel[k])
    missing = [b for b, f in fractions.items() if f == 0]
    if worst < -1e-9:
        where = f"D = {D[k]:.6g} W/m^3 at x={X[k].tolist()}, L={L[k].tolist()}"
        if high_precision is not None:
            hp = high_precision(X[k], L[k], P)
            data["high_precision_D"] = hp
            if hp < 0:
                where += f"; confirmed at 50 digits: D = {hp:.6g}"
            else:
                where += f"; NOT confirmed at 50 digits (D = {hp:.6g}): round-off"
                return CheckResult("falsification D >= 0", "numerical", PASS, worst, where,
                                   seconds=time.perf_counter() - t0, data=data)
        return CheckResult("falsification D >= 0", "numerical", FAIL, worst, where, seconds=time.perf_counter() - t0,
                           data=data)
    if missing:
        conditions = dict(numpy_module.BRANCHES)
        return CheckResult("falsification D >= 0", "numerical", FAIL, worst, "branches never hit: " + "; ".join(
            f"{b!r} ({conditions[b]})" for b in missing), seconds=time.perf_counter() - t0, data=data)
    detail = ", ".join(f"{k} {100 * v:.1f}%" for k, v in fractions.items()) or "none declared"
    return CheckResult("falsification D >= 0", "numerical", PASS, worst, "", f"{n} samples; worst D/(|T.D|+|rho "
                       f"dSigma/dt|) = {worst:.2e}; branches: {detail}", time.perf_counter() - t0, data)


DET_CHECK = "det of the tensor state preserved"


def check_determinant_rate(numpy_module, P, n=20_000, seed=1) -> CheckResult:
    """d(det B)/dt = det B tr(B^-1 dB/dt) = 0 for the unimodular tensor state B (as B̄e of (9))."""
    t0 = time.perf_counter()
    layout = StateLayout(numpy_module)
    if layout.tensor is None:
        return CheckResult(DET_CHECK, "numerical", NOT_RUN, where="no unimodular tensor state",
                           seconds=time.perf_counter() - t0)
    rng = np.random.default_rng(seed)
    X, L = sample_domain(numpy_module, rng, n, P, layout)
    with np.errstate(all="ignore"):
        F = numpy_module.rhs(X, L, P)
        el, inel = numpy_module.rate_parts(X, L, P)
    B, Bd = layout.tensor_matrices(X), layout.tensor_matrices(F)
    rate = np.linalg.det(B) * np.einsum("nii->n", np.linalg.solve(B, Bd))
    # the elastic and inelastic parts cancel when the inelastic rate is large: scale by their sizes
    parts = (np.max(np.abs(layout.tensor_matrices(el)), axis=(1, 2))
             + np.max(np.abs(layout.tensor_matrices(inel)), axis=(1, 2)))
    scale = parts * np.linalg.cond(B) + 1e-300
    rel = np.abs(rate) / scale
    k = int(np.argmax(rel))
    # an inelastic direction such as A_p = B - 3/tr(B^-1) I of (9) is a difference of O(1) terms
    # ~ |B'|: relative round-off eps/|B'|
    status = PASS if rel[k] <= 1e-9 else FAIL
    name = layout.tensor["name"]
    return CheckResult(DET_CHECK, "numerical", status, float(rel[k]),
                       "" if status == PASS else f"d(det {name})/dt = {rate[k]:.3g} at x={X[k].tolist()}",
                       f"{n} samples of {name}; |d(det B)/dt| / ((|dB_el/dt| + |dB_inel/dt|) cond B)",
                       time.perf_counter() - t0)


class SmoothPointsError(ValueError):
    """Too few sampled points satisfy the model's ``SMOOTH_WHERE``."""


def _smooth_velocity_gradients(rng, n):
    """|L| of order 0.1 to 3; half with compaction (tr L < 0) added on the diagonal."""
    L = rng.normal(size=(n, 9)) * rng.uniform(0.1, 3, size=(n, 1))
    compacted = np.flatnonzero(rng.random(n) < 0.5)
    L[np.ix_(compacted, [0, 4, 8])] -= np.abs(rng.normal(size=(len(compacted), 1))) * 0.2
    return L


def smooth_points(numpy_module, P, rng, n, layout=None):
    """n points with margins from every kink: states from the declared smooth sampling pieces, kept
    where ``SMOOTH_WHERE`` holds (every point when the model declares no condition).  Draws at most
    ``SMOOTH_DRAWS_PER_POINT`` candidates per point, then raises SmoothPointsError naming the condition."""
    layout = layout or StateLayout(numpy_module)
    where = numpy_module.SMOOTH_WHERE
    batch, limit = max(2 * n, 64), SMOOTH_DRAWS_PER_POINT * n
    X, L, drawn, kept = [], [], 0, 0
    while kept < n:
        if drawn >= limit:
            raise SmoothPointsError(f"only {kept} of {drawn} sampled points satisfy SMOOTH_WHERE = {where!r}; "
                                    f"{n} needed: the condition or the states' smooth sampling pieces are too narrow")
        x = layout.sample(rng, batch, P, smooth=True)
        l = _smooth_velocity_gradients(rng, batch)
        drawn += batch
        if where:
            with np.errstate(all="ignore"):
                ok = _holds(where, condition_values(numpy_module, x, l, P), batch)
            x, l = x[ok], l[ok]
        X.append(x)
        L.append(l)
        kept += len(x)
    return np.concatenate(X)[:n], np.concatenate(L)[:n]


def check_jacobians(numpy_module, P, n=40, seed=2) -> CheckResult:
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    try:
        X, L = smooth_points(numpy_module, P, rng, n)
    except SmoothPointsError as exc:
        return CheckResult("Jacobians vs finite differences", "numerical", FAIL, where=str(exc),
                           seconds=time.perf_counter() - t0)
    worst, where = 0.0, ""
    for x, l in zip(X, L):
        f, jx, jl = numpy_module.rhs_jac(x, l, P)
        T, jT = numpy_module.stress_jac(x, P)
        for label, J, fun, z in (("df/dx", jx, lambda z: numpy_module.rhs(z, l, P), x),
                                 ("df/dL", jl, lambda z: numpy_module.rhs(x, z, P), l),
                                 ("dT/dx", jT, lambda z: numpy_module.stress(z, P), x)):
            h = 1e-6 * np.maximum(np.abs(z), 1e-2)
            fd = np.stack([(fun(z + h[j] * e) - fun(z - h[j] * e)) / (2 * h[j])
                           for j, e in enumerate(np.eye(len(z)))], axis=-1)
            err = np.max(np.abs(J - fd)) / (np.max(np.abs(J)) + 1e-300)
            if err > worst:
                worst, where = float(err), f"{label} at x={x.tolist()}, L={l.tolist()}"
    status = PASS if worst <= 1e-5 else FAIL
    return CheckResult("Jacobians vs finite differences", "numerical", status, worst, "" if status == PASS else where,
                       f"{n} smooth points; max |J - FD| / max |J| (central, h = 1e-6 relative)",
                       time.perf_counter() - t0)


def check_backends(numpy_module, casadi_functions, P, n=200, seed=3) -> CheckResult:
    """Normwise mixed tolerance ||a - b||_inf <= 1e-6 ||b||_inf per function and point.

    The backends evaluate the same formulas in a different order (and the
    Jacobians by different routes), so they differ by round-off amplified by
    the conditioning of the formulas.  In the granular model the worst is the
    distortional dissipation in (28): A_p.I = tr B - 9/tr B^-1 is second
    order in |B'| but computed from first-order terms, so its relative error
    is ~ eps/|B'|; with |B'| down to 1e-4 in the samples this reaches ~1e-8
    (median 1e-14).  1e-6 covers that, while a wrong term is an O(1) relative
    difference.
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    X, L = sample_domain(numpy_module, rng, n, P)
    F = casadi_functions
    worst, where = 0.0, ""
    with np.errstate(all="ignore"):
        for x, l in zip(X, L):
            f, jx, jl = numpy_module.rhs_jac(x, l, P)
            T, jT = numpy_module.stress_jac(x, P)
            energetics = np.array([float(F[k](x, l, P)) for k in ("stress_power", "energy_rate", "dissipation")])
            # D is a cancellation of T.D and rho dSigma/dt: compared in the block of all three
            pairs = (("rhs", f, F["rhs"](x, l, P)), ("jac_x", jx, F["jac_x"](x, l, P)),
                     ("jac_L", jl, F["jac_L"](x, l, P)), ("stress", T, F["stress"](x, P)),
                     ("jac_stress_x", jT, F["jac_stress_x"](x, P)),
                     ("energetics", numpy_module.energetics(x, l, P), energetics))
            for label, a, b in pairs:
                b = np.array(b).reshape(np.shape(a))
                if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
                    return CheckResult("numpy and CasADi agree", "numerical", FAIL, np.inf,
                                       f"{label} not finite at x={x.tolist()}", seconds=time.perf_counter() - t0)
                err = np.max(np.abs(a - b)) / (np.max(np.abs(b)) + 1e-300)
                if err > worst:
                    worst, where = float(err), f"{label} at x={x.tolist()}"
    status = PASS if worst <= 1e-6 else FAIL
    return CheckResult("numpy and CasADi agree", "numerical", status, worst, "" if status == PASS else where,
                       f"{n} samples; normwise mixed tolerance 1e-6 (see docstring)", time.perf_counter() - t0)



# The C check measures each side's rounding error against the same program evaluated in 80-bit long
# double (numpy's longdouble on x86: the same operations and double constants, a 64-bit mantissa).
# Entry by entry, C passes within C_ROUNDING_FACTOR times numpy's largest error on that entry over
# the samples, or within C_FLOOR of the entry's scale.  The factor is wide because at an
# ill-conditioned entry rounding is luck: at one far state of the domain (B̄e entries of 250, rates
# of 1e10) numpy is 5e-9 off an entry of d(Tdot)/dx, whose second derivatives of T cancel, and C
# 9e-7, only because C writes small integer powers as products (printed with pow() the two agree
# to the bit).  Where entries round to 1e-13 the floor decides.  Without an extended long double
# (e.g. on arm64 macOS, where it is double) C is compared with numpy directly, at C_FLOOR or at
# C_AGREEMENT for the stress rate and its Jacobian.
C_FLOOR = 1e-9
C_ROUNDING_FACTOR = 1000.0
C_AGREEMENT = {"stress_rate": 1e-5, "stress_rate_jac": 1e-5}


def extended_long_double() -> bool:
    """Whether numpy's longdouble carries more precision than double here."""
    return bool(np.finfo(np.longdouble).eps < 1e-18)


def entry_scale(block, value, P, shape):
    """Each entry's scale over the samples (n, entries): its largest finite magnitude.

    A parameter-derivative block (per point (rows, n_p)) is floored column by column at
    max|value| / |p_j|, the natural size of d value / d p_j (the change for a relative change of
    p_j): a derivative that is zero but for round-off (the granular T does not depend on ρsz, yet its
    printed derivative is a difference of equal terms) is measured on that size, not on its
    own round-off.
    """
    scale = np.max(np.abs(np.where(np.isfinite(block), block, 0.0)), axis=0)
    if len(shape) == 2 and shape[-1] == len(P):
        size = np.max(np.abs(np.where(np.isfinite(value), value, 0.0)))
        natural = size / np.where(P != 0, np.abs(P), 1.0)
        scale = np.maximum(scale, np.tile(natural, shape[0]))
    return np.maximum(scale, 1e-300)

def check_c_library(numpy_module, c_library, P, n=2000, seed=4, reference=None) -> CheckResult:
    """The generated C against the generated numpy: every exported function, on the sampled domain.

    Both print the same SymPy program, so they differ only by the order of
    floating-point operations (products for small powers, loop-invariant
    parameter terms).  Entry by entry, in units of the entry's scale
    (``entry_scale``), C's difference from the program in long double must be
    within ``C_ROUNDING_FACTOR`` times numpy's largest difference for that
    entry, or ``C_FLOOR``; and both must be non-finite in exactly the same
    places.  ``reference`` (default: the numpy module in long double where that
    is extended precision) gives the long-double outputs of a function
    ``reference(fn, call)``.  ``c_library`` is a ``CLibrary``, or the exception
    that building it raised (then the check is not run: the C library is optional).
    """
    t0 = time.perf_counter()
    name = "numpy and generated C agree"
    if isinstance(c_library, Exception):
        return CheckResult(name, "numerical", NOT_RUN, where=str(c_library), seconds=time.perf_counter() - t0)
    if reference is None and extended_long_double():
        def reference(fn, call):
            return getattr(numpy_module, fn)(*(np.asarray(a, dtype=np.longdouble) for a in call))
    rng = np.random.default_rng(seed)
    X, L = sample_domain(numpy_module, rng, n, P)
    worst, where = 0.0, ""
    rounding = {}              # output -> (numpy's, C's) largest error against long double
    with np.errstate(all="ignore"):
        for fn, (args, shapes) in numpy_module.C_SIGNATURES.items():
            call = (X, L, P) if "L" in args else (X, P)
            a, b = getattr(numpy_module, fn)(*call), getattr(c_library, fn)(*call)
            r = reference(fn, call) if reference is not None else None
            a, b = (a if isinstance(a, tuple) else (a,)), (b if isinstance(b, tuple) else (b,))
            r = None if r is None else (r if isinstance(r, tuple) else (r,))
            for k, (u, v) in enumerate(zip(a, b)):
                u, v = u.reshape(n, -1), v.reshape(n, -1)
                fin = np.isfinite(u)
                same_nonfinite = (u == v) | (np.isnan(u) & np.isnan(v))     # inf of one sign, or NaN, in both
                mismatch = np.any((fin != np.isfinite(v)) | (~fin & ~same_nonfinite), axis=1)
                if np.any(mismatch):
                    i = int(np.flatnonzero(mismatch)[0])
                    return CheckResult(name, "numerical", FAIL, np.inf, f"{fn} output {k}: non-finite pattern differs "
                                       f"at x={X[i].tolist()}", seconds=time.perf_counter() - t0)
                scale = entry_scale(np.where(fin, u, 0.0), a[0].reshape(n, -1), P, shapes[k])
                if r is None:
                    err = np.abs(np.where(fin, u - v, 0.0)) / scale / C_AGREEMENT.get(fn, C_FLOOR)
                else:
                    ref = np.asarray(r[k], dtype=float).reshape(n, -1)
                    ok = fin & np.isfinite(ref)
                    numpy_error = np.where(ok, np.abs(u - ref), 0.0) / scale
                    c_error = np.where(ok, np.abs(v - ref), 0.0) / scale
                    rounding[f"{fn}[{k}]"] = (float(numpy_error.max(initial=0.0)), float(c_error.max(initial=0.0)))
                    err = c_error / np.maximum(C_FLOOR, C_ROUNDING_FACTOR * numpy_error.max(axis=0, initial=0.0))
                if err.size and err.max() > worst:
                    i, j = np.unravel_index(np.argmax(err), err.shape)
                    worst, where = float(err[i, j]), f"{fn} output {k}, entry {j}, at x={X[i].tolist()}"
    status = PASS if worst <= 1.0 else FAIL
    how = (f"C's error against the program in long double within {C_ROUNDING_FACTOR:g}x numpy's largest on "
           f"that entry, or {C_FLOOR:g} of its scale" if reference is not None else
           f"C against numpy (no extended long double here) within {C_FLOOR:g} of each entry's scale (1e-5 for "
           f"the stress rate and its Jacobian)")
    return CheckResult(name, "numerical", status, worst, "" if status == PASS else where,
                       f"{n} samples, every C function; entrywise: {how}; the value is the worst ratio to that "
                       f"tolerance", time.perf_counter() - t0, {"rounding_numpy_c": rounding})
