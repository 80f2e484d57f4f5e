"""Strongly objective implicit material-point update, batch-first.

The state's layout comes from the model's metadata (``runtime.layout.StateLayout``): scalars
whose kinematics is "volumetric" (elastic rate x tr L, the kinematics of (6)), "internal"
scalars (elastic rate 0) and at most one unimodular tensor B (elastic rate L'B + BL'ᵀ, the
kinematics of (9)).  For a step of size h with a velocity gradient L held constant over it:

1. **Elastic predictor, exact.** With every inelastic mechanism off the elastic rates
   (6), (9) are solved exactly: x_pred = x_n exp(h tr L) for each volumetric scalar,
   x_pred = x_n for each internal one, and B_pred = F̄ B_n F̄ᵀ with F̄ = exp(hL′), the
   unimodular part of exp(hL).  A rigid rotation is therefore applied exactly: L = W
   gives B_n+1 = R B_n Rᵀ, R = exp(hW).
2. **Inelastic corrector, backward Euler.** x = x_pred + h f_inel(x, L),
   solved by Newton with the generated Jacobian ∂f_inel/∂x (the residual
   Jacobian is I − h ∂f_inel/∂x).  f_inel is isotropic, so the corrector
   commutes with rotations and the update is strongly objective.
3. **Projection.** B ← B / det(B)^(1/3): the inelastic rate is tangent to
   det B = 1 (verified symbolically), so the discrete step leaves only an
   O(h²) defect, which the projection removes exactly.

This is the operator split of the Hollenstein–Jabareen–Rubin integrators the
paper cites (exact elastic kinematics, implicit inelastic relaxation); it is
first order in h (the split and backward Euler), as a test measures.

Consistent tangents: by the implicit function theorem on the corrector,
(I − h ∂f_inel/∂x) dy = dx_pred + h ∂f_inel/∂L dL, then the projection's
derivative; dx_pred/dL uses the Fréchet derivative of the matrix exponential
(block-matrix formula, batched).  ∂T/∂L = ∂T/∂x · ∂x_{n+1}/∂L.

Runtime only: imports numpy and a generated module, never SymPy.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from ..runtime.layout import StateLayout
from ..runtime.tensors import SYM_INDEX as _SYM
from ..runtime.validate import InvalidInputError, check_parameters, state_problems
from ..runtime.tensors import sym_components as _components
from ..runtime.tensors import sym_matrix as _to_matrix

__all__ = ["StepResult", "material_point_update", "newton", "MAX_NEWTON_ITERATIONS"]

MAX_NEWTON_ITERATIONS = 50


@dataclass
class StepResult:
    """One step for a batch of N points; nothing is raised for a failed point."""

    x: np.ndarray            # (N, n_x) state at the end of the step
    stress: np.ndarray       # (N, 6)
    dx_dL: np.ndarray        # (N, n_x, 9) consistent tangent of the state
    dT_dL: np.ndarray        # (N, 6, 9) consistent tangent of the stress
    converged: np.ndarray    # (N,) bool
    iterations: np.ndarray   # (N,) Newton iterations
    residual: np.ndarray     # (N,) final scaled residual
    message: str
    njev: int = 0            # generated Jacobian evaluations (batched calls; the fused C step: most at one point)
    nfev: int = 0

    @property
    def success(self) -> bool:
        return bool(np.all(self.converged))


def newton(residual_and_jacobian, y0, scale, tol=1e-10, max_iterations=MAX_NEWTON_ITERATIONS, residual=None,
           max_halvings=30):
    """Batched damped Newton: returns (converged, iterations, y, scaled residual, calls), never raises.

    ``residual_and_jacobian(y, rows)`` returns R (n, m) and dR/dy (n, m, m) for
    the rows ``rows``; convergence is ||R / scale||_inf <= tol per point.  With
    ``residual(y, rows)`` given, each Newton step is backtracked (halved up to
    ``max_halvings`` times) until the scaled residual decreases, which keeps the
    iteration from diverging across the model's kinks (e.g. the onset of yield).
    """
    y = y0.copy()
    n = y.shape[0]
    converged = np.zeros(n, dtype=bool)
    iterations = np.zeros(n, dtype=int)
    res = np.full(n, np.inf)
    calls = 0

    def norm(R, rows):
        r = np.max(np.abs(R) / scale[rows], axis=1)
        return np.where(np.isfinite(r), r, np.inf)

    for it in range(max_iterations + 1):
        active = np.flatnonzero(~converged)
        if active.size == 0:
            break
        R, J = residual_and_jacobian(y[active], active)
        calls += 1
        r = norm(R, active)
        res[active] = r
        done = r <= tol
        converged[active[done]] = True
        step = ~done & np.isfinite(r)
        if it == max_iterations or not np.any(step):
            break
        idx = active[step]
        dy = np.zeros((idx.size, y.shape[1]))
        try:
            dy = np.linalg.solve(J[step], -R[step][..., None])[..., 0]
        except np.linalg.LinAlgError:
            ok = np.linalg.cond(J[step]) < 1 / np.finfo(float).eps
            if np.any(ok):
                dy[ok] = np.linalg.solve(J[step][ok], -R[step][ok][..., None])[..., 0]
        if residual is None:
            y[idx] += dy
        else:
            lam = np.ones(idx.size)
            pending = np.arange(idx.size)
            r0 = r[step]
            for _ in range(max_halvings + 1):
                trial = y[idx[pending]] + lam[pending, None] * dy[pending]
                rt = norm(residual(trial, idx[pending]), idx[pending])
                accept = rt < r0[pending]
                y[idx[pending[accept]]] = trial[accept]
                pending = pending[~accept]
                if pending.size == 0:
                    break
                lam[pending] *= 0.5
            if pending.size:  # no decrease along the Newton direction: take the smallest step anyway
                y[idx[pending]] += lam[pending, None] * dy[pending]
        iterations[idx] += 1
    return converged, iterations, y, res, calls


def _taylor_degree(norm, tol=1e-17, max_degree=18):
    """Smallest degree d with norm^(d+1)/(d+1)! <= tol (norm <= 1/2 after scaling)."""
    term, d = norm, 0
    while d < max_degree:
        d += 1
        term *= norm / (d + 1)
        if term <= tol:
            break
    return d


def _scaling(M):
    norm = float(np.max(np.sum(np.abs(M), axis=-2))) if M.size else 0.0
    if not np.isfinite(norm):
        return None, norm
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    return s, norm / 2.0 ** s


def expm_batched(M, degree=None):
    """exp of a stack of small matrices (..., m, m), vectorised over the stack.

    Scaling and squaring with one common s (||M / 2^s||_1 <= 1/2 over the
    stack), a Taylor series whose degree makes the truncation error below
    1e-17 relative (at most 18), then s squarings.  scipy's expm loops in
    Python over a stack, which made it the whole cost of a batched step.
    """
    M = np.asarray(M, dtype=float)
    s, norm = _scaling(M)
    if s is None:
        return np.full(M.shape, np.nan)
    d = degree or _taylor_degree(norm)
    A = M / 2.0 ** s
    eye = np.eye(M.shape[-1])
    E = eye + A / d
    for k in range(d - 1, 0, -1):          # Horner: I + A (I + A/2 (I + ...))
        E = eye + (A @ E) / k
    for _ in range(s):
        E = E @ E
    return E


def _expm_and_frechet(A, directions):
    """exp(A) (n,3,3) and its Fréchet derivatives along directions (k,3,3) -> (n,k,3,3).

    The Taylor recurrence of ``expm_batched`` differentiated along each
    direction (product rule through Horner and the squarings), on 3x3 blocks:
    four times cheaper than the exponential of the 6x6 block matrix
    [[A, E], [0, A]], whose upper right block it equals.
    """
    s, norm = _scaling(A)
    if s is None:
        n, k = A.shape[0], directions.shape[0]
        return np.full(A.shape, np.nan), np.full((n, k, 3, 3), np.nan)
    d = _taylor_degree(norm)
    As, Ds = A / 2.0 ** s, directions[None] / 2.0 ** s       # (n,3,3), (1,k,3,3)
    eye = np.eye(3)
    X = eye + As / d
    dX = np.broadcast_to(Ds / d, (A.shape[0],) + Ds.shape[1:]).copy()
    for j in range(d - 1, 0, -1):
        dX = (Ds @ X[:, None] + As[:, None] @ dX) / j
        X = eye + (As @ X) / j
    for _ in range(s):
        dX = X[:, None] @ dX + dX @ X[:, None]
        X = X @ X
    return X, dX


def _predictor(layout, x, L, h):
    """Exact elastic step of (6), (9) and its derivative with respect to L (row-major): each
    volumetric scalar times exp(h tr L), the tensor F̄ B F̄ᵀ, the internal scalars unchanged."""
    n = x.shape[0]
    Lm = L.reshape(n, 3, 3)
    trL = np.trace(Lm, axis1=1, axis2=2)
    xp = x.copy()
    dxp = np.zeros((n, layout.n, 9))
    vol = list(layout.volumetric)
    if vol:
        xp[:, vol] = x[:, vol] * np.exp(h * trL)[:, None]
        for i in vol:
            dxp[:, i, [0, 4, 8]] = (xp[:, i] * h)[:, None]
    if layout.tensor is not None:
        t = layout.tensor_slice
        Lp = Lm - trL[:, None, None] / 3 * np.eye(3)
        basis = np.eye(9).reshape(9, 3, 3)
        dev_basis = basis - np.trace(basis, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
        F, dF = _expm_and_frechet(h * Lp, h * dev_basis)           # F̄ = exp(hL'), dF̄/dL_k
        B = _to_matrix(x[:, t])
        FB = F @ B
        Bp = FB @ np.transpose(F, (0, 2, 1))
        dB = dF @ (B @ np.transpose(F, (0, 2, 1)))[:, None] + (FB[:, None] @ np.transpose(dF, (0, 1, 3, 2)))
        xp[:, t] = _components(Bp)
        dxp[:, t, :] = np.transpose(_components(dB), (0, 2, 1))
    return xp, dxp


def _project(layout, x):
    """B / det(B)^(1/3) of the tensor state, and the derivative of the projected state (n, n_x, n_x)."""
    n, m = x.shape[0], layout.n
    ok = np.all(np.isfinite(x), axis=1)
    y = x.copy()
    J = np.tile(np.eye(m), (n, 1, 1))
    if layout.tensor is None:
        y[~ok] = np.nan
        return y, J
    t = layout.tensor_slice
    B = _to_matrix(np.where(ok[:, None], x, 0.0)[:, t]) + (~ok)[:, None, None] * np.eye(3)
    det = np.linalg.det(B)
    ok &= det > 0
    B[~ok] = np.eye(3)   # a diverged point: keep it NaN below, but never raise
    det[~ok] = 1.0
    s = np.cbrt(det)
    y[:, t] = x[:, t] / s[:, None]
    y[~ok] = np.nan
    Binv = np.linalg.inv(B)
    # d(b/s) = db/s - b/(3 s) tr(B^-1 dB); tr(B^-1 dB) over the 6 components (off-diagonals twice)
    g = np.stack([Binv[:, i, j] * (1 if i == j else 2) for i, j in _SYM], axis=-1)   # (n, 6)
    J[:, t, t] = (np.eye(6)[None] - x[:, t, None] * g[:, None, :] / 3) / s[:, None, None]
    return y, J


_LAYOUTS = weakref.WeakKeyDictionary()


def state_layout(kernels) -> StateLayout:
    """The state layout of ``kernels`` (a generated numpy module, or a backend whose ``metadata`` is
    one), read once per module from its ``STATE_GROUPS``."""
    layout = getattr(kernels, "layout", None)
    if isinstance(layout, StateLayout):
        return layout
    meta = getattr(kernels, "metadata", kernels)
    if meta not in _LAYOUTS:
        _LAYOUTS[meta] = StateLayout(meta)
    return _LAYOUTS[meta]


def material_point_update(kernels, x_n, L, h, p, tol=1e-10, max_iterations=MAX_NEWTON_ITERATIONS,
                          tangent=True) -> StepResult:
    """One implicit step for a batch: x_n (N, n_x) or (n_x,), L (N, 9) or (9,), h > 0, p (n_p,).

    ``kernels``: the generated numpy module, ``Model.casadi_backend()`` (this algorithm on
    them), or ``Model.c_library()`` (the same algorithm fused in C, ``material_point.c``).
    """
    x_n = np.atleast_2d(np.asarray(x_n, dtype=float))
    L = np.broadcast_to(np.atleast_2d(np.asarray(L, dtype=float)), (x_n.shape[0], 9)).copy()
    if isinstance(h, bool) or not (np.isfinite(h) and h > 0):
        raise ValueError(f"step size h = {h!r} must be finite and > 0")
    meta = getattr(kernels, "metadata", kernels)
    layout = state_layout(kernels)
    n_x = layout.n
    p = check_parameters(p, meta.PARAMETER_NAMES, meta.PARAMETER_BOUNDS)      # InvalidInputError, named
    if x_n.shape[1:] != (n_x,):
        raise InvalidInputError(f"state x_n must have shape ({n_x},) or (N, {n_x}); got {x_n.shape}")
    bad = _inadmissible(layout, x_n, L, p)
    if (bad != "").any():                # each point has its own status: the others are computed as if alone
        return _with_failed_points(kernels, x_n, L, h, p, tol, max_iterations, tangent, bad)
    if hasattr(kernels, "material_point_step"):     # the generated C library: the fused C step
        return _fused_update(kernels, x_n, L, h, p, tol, max_iterations, tangent)
    xp, dxp = _predictor(layout, x_n, L, h)
    scale = np.abs(xp) + 1e-8
    counters = {"nfev": 0}

    def residual_and_jacobian(y, rows):
        f, J, _ = kernels.inelastic_jac(y, L[rows], p)
        counters["nfev"] += 1
        R = y - xp[rows] - h * f
        return R, np.eye(n_x)[None] - h * J

    def residual(y, rows):
        counters["nfev"] += 1
        return y - xp[rows] - h * kernels.rate_parts(y, L[rows], p)[1]

    with np.errstate(all="ignore"):
        converged, iterations, y, res, njev = newton(residual_and_jacobian, xp, scale, tol, max_iterations,
                                                     residual=residual)
        x_new, dproj = _project(layout, y)
        T, dT_dx = kernels.stress_jac(x_new, p)
    n = x_n.shape[0]
    dx_dL = np.full((n, n_x, 9), np.nan)
    if tangent:
        with np.errstate(all="ignore"):
            f, Jx, JL = kernels.inelastic_jac(y, L, p)
            A = np.eye(n_x)[None] - h * Jx
            rhs = dxp + h * JL
            dy = np.linalg.solve(A, rhs)
            dx_dL = dproj @ dy
    dT_dL = dT_dx @ dx_dL
    bad = ~converged | ~np.all(np.isfinite(x_new), axis=1)
    converged = converged & ~bad
    message = _message(converged, res, x_n, max_iterations)
    return StepResult(x_new, T, dx_dL, dT_dL, converged, iterations, res, message, njev, counters["nfev"])


def _inadmissible(layout, x_n, L, p):
    """Per point: the reason its input cannot be stepped ('' when it can): a non-finite L, or a state
    that ``state_problems`` (the admissibility rule of every checked call) refuses."""
    why = state_problems(layout, x_n, p)
    why[(why == "") & ~np.all(np.isfinite(L), axis=1)] = "a non-finite entry in L"
    return why


def _with_failed_points(kernels, x_n, L, h, p, tol, max_iterations, tangent, why):
    """The step of the admissible points, NaN and converged = False (with the reason) for the others."""
    bad = why != ""
    n, n_x, good = x_n.shape[0], x_n.shape[1], np.flatnonzero(why == "")
    out = StepResult(np.full((n, n_x), np.nan), np.full((n, 6), np.nan), np.full((n, n_x, 9), np.nan),
                     np.full((n, 6, 9), np.nan), np.zeros(n, dtype=bool), np.zeros(n, dtype=int),
                     np.full(n, np.nan), "", 0, 0)
    if good.size:
        r = material_point_update(kernels, x_n[good], L[good], h, p[good] if p.ndim == 2 else p, tol,
                                  max_iterations, tangent)
        for name in ("x", "stress", "dx_dL", "dT_dL", "converged", "iterations", "residual"):
            getattr(out, name)[good] = getattr(r, name)
        out.njev, out.nfev = r.njev, r.nfev
    k = int(np.flatnonzero(bad)[0])
    out.message = (f"{int(bad.sum())} of {n} points have inputs that cannot be stepped; first: index {k}, "
                   f"{why[k]}, state {x_n[k].tolist()}"
                   + ("" if not good.size or np.all(out.converged[good]) else
                      f"; {int((~out.converged[good]).sum())} more did not converge, first index "
                      f"{int(good[np.flatnonzero(~out.converged[good])[0]])}"))
    return out


def _message(converged, res, x_n, max_iterations):
    if np.all(converged):
        return "converged"
    k = int(np.flatnonzero(~converged)[0])
    return (f"{int((~converged).sum())} of {len(converged)} points did not converge in {max_iterations} Newton "
            f"iterations; first: index {k}, scaled residual {res[k]:.3g}, state {x_n[k].tolist()}")


def _fused_update(lib, x_n, L, h, p, tol, max_iterations, tangent):
    """The same algorithm in C, one pass per point (``material_point.c``).

    njev and nfev are per-point counts here (the numpy step counts batched calls): the most
    Jacobian evaluations at any point, and the most evaluations of either kernel at any point.
    """
    x_new, T, dx_dL, dT_dL, res, status = lib.material_point_step(x_n, L, h, p, tol, max_iterations, tangent)
    converged = status[:, 0].astype(bool)
    message = _message(converged, res, x_n, max_iterations)
    return StepResult(x_new, T, dx_dL, dT_dL, converged, status[:, 1].astype(int), res, message,
                      int(status[:, 2].max(initial=0)), int((status[:, 2] + status[:, 3]).max(initial=0)))
