"""The freed rates of mixed control at one state, and whether any exist.

Holding stress components T_h frees rates u along directions E_k:
L = L_prescribed + sum_k u_k E_k.  The u solve the held-stress rate condition

    F(u) = (dT_h/dx)(x) f(x, L(u)) = 0.                                   (i)

Solvability.  f depends on the volumetric rate D.I only through the elastic
rates (linear) and through the Macaulay bracket <-D.I> of (28) (compaction):
with D' and the spin fixed, f -- and so F -- is affine in c = -D.I on each
side of c = 0, with a kink there.  (``check_piecewise_affine`` tests this on
the generated code at the state in hand, along the isotropic shift
L + s I/3; it is not assumed.)  On each branch -- compaction c >= 0,
dilation c <= 0 -- the branch's affine extension

    F_sigma(L) = F(L_0) + c sigma (F(L_sigma) - F(L_0)) / h,

with L_0 and L_sigma the isotropic shifts of L to c = 0 and c = sigma h, is
smooth and equals F on its branch, so the branch root is found by Newton, and
a root counts only if its c lies on its branch.  If neither branch has one,
no velocity gradient satisfies the held stresses.  Where Newton fails on a
branch: with one freed rate the branch's half-line is scanned for a sign
change (``_scan_half_line``); with several, one of them isotropic, the
extension is A(v) + c B(v) in the other rates v, and c is eliminated
(``_projected_root``), which stays well posed where c is large (near a fold).

The report gives the pressure rate at c = 0 and its one-sided slopes along c
(r0 and s+, in units of the dilation slope), read from the generated code at
the D' of the compaction root: with r0 < 0 a root needs compaction, and it
exists only while s+ > 0.  For the granular model these are (77)-(79) of the
paper, corrected as ERRATA says (docs/engines.md; a test compares
them with the formulas, typed there only).  The decision itself is the branch
solves, not these numbers.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["STRESS_INDEX", "FreeDirections", "RateSolution", "solve_rates", "check_piecewise_affine", "verdict",
           "zero_dilation", "branch_slope"]

STRESS_INDEX = {"T11": (0, 0), "T22": (1, 1), "T33": (2, 2), "T12": (0, 1), "T13": (0, 2), "T23": (1, 2)}

SOLVED, NO_SOLUTION, NEWTON_FAILED = "solved", "no velocity gradient", "newton failed"

I3 = np.eye(3).reshape(9)


def zero_dilation(L):
    """L (..., 9) with the same D' and spin and D.I = 0: its isotropic shift to c = -D.I = 0."""
    L = np.asarray(L, dtype=float)
    return L - ((L[..., 0] + L[..., 4] + L[..., 8]) / 3.0)[..., None] * I3


def branch_slope(kern, x, L, P, sigma, h=1.0, function="rhs"):
    """(L0, f0, f1) for states x and velocity gradients L (batch-first, or one of each): L shifted
    to c = 0, the rates f there, and the slope of f in c on the branch sigma (+1 compaction, -1
    dilation), from f at c = sigma h.  On its branch f is affine in c (the module's docstring),
    so there f(L) = f0 + c f1 exactly, and off it this is the branch's affine extension.
    ``function``: the kernel of L taken as f (``rhs``, or e.g. ``stress_rate``, affine likewise)."""
    f = getattr(kern, function)
    s = np.asarray(sigma, dtype=float)                   # one branch, or one per row of a batch
    L0 = zero_dilation(L)
    f0 = np.asarray(f(x, L0, P), dtype=float)
    fs = np.asarray(f(x, L0 - (s * h / 3.0)[..., None] * I3, P), dtype=float)
    return L0, f0, (fs - f0) * (s / h)[..., None]


def sym_direction(i, j):
    """E = sym(e_i (x) e_j), row-major: the symmetric rate D_ij freed by holding T_ij."""
    E = np.zeros((3, 3))
    E[i, j] += 0.5
    E[j, i] += 0.5
    return E.reshape(9)


@dataclass(frozen=True)
class FreeDirections:
    """Held quantities, the stress-rate rows that hold them, and the directions they free.

    ``weights`` (one row of stress weights per held quantity) and ``E`` (one
    row-major 3x3 direction per held quantity).  Holding T_ij frees D_ij; holding
    ``p`` (= -(T11 + T22 + T33)/3) frees the volumetric rate along I/3.
    """

    names: tuple
    weights: np.ndarray      # (k, 6) over STRESS_NAMES
    E: np.ndarray            # (k, 9)

    @classmethod
    def for_held(cls, held, stress_names, directions=None):
        held = tuple(held)
        if not held:
            raise ValueError("no held quantity: a mixed path needs at least one held stress or 'p'")
        if len(set(held)) != len(held):
            raise ValueError(f"held quantities {held} name one quantity twice")
        W = np.zeros((len(held), len(stress_names)))
        E = np.zeros((len(held), 9))
        for k, h in enumerate(held):
            if h == "p":
                W[k, [stress_names.index(n) for n in ("T11", "T22", "T33")]] = -1.0 / 3.0
                E[k] = np.eye(3).reshape(9) / 3.0
            elif h in STRESS_INDEX:
                W[k, stress_names.index(h)] = 1.0
                E[k] = sym_direction(*STRESS_INDEX[h])
            else:
                raise ValueError(f"held quantity {h!r} is not one of {', '.join(STRESS_INDEX)} or 'p'")
        if directions is None and "p" in held and any(h in ("T11", "T22", "T33") for h in held):
            raise ValueError("'p' and a normal stress cannot both be held with the default directions; "
                             "give explicit free directions")
        if directions is not None:
            E = np.asarray(directions, dtype=float).reshape(len(held), 9)
        if np.linalg.matrix_rank(E) < len(held):
            raise ValueError(f"free directions for {held} are linearly dependent; one unknown rate per held "
                             "quantity needs independent directions")
        return cls(held, W, E)

    def trace_weights(self):
        """w_k = tr E_k: how each unknown rate changes D.I."""
        return self.E[:, [0, 4, 8]].sum(axis=1)


@dataclass
class RateSolution:
    """Freed rates at one state; ``status`` says whether they exist, or whether Newton failed."""

    status: str
    u: np.ndarray | None
    residual: float
    solutions: list = field(default_factory=list)
    branches: dict = field(default_factory=dict)
    condition: dict = field(default_factory=dict)
    held: tuple = ()          # the held quantities, for the message

    @property
    def ok(self):
        return self.status == SOLVED

    def describe(self):
        c = self.condition
        parts = []
        if "r0" in c:
            parts.append(f"volumetric residual at D.I = 0: r0 = {c['r0']:.6g} 1/s")
            parts.append(f"compaction slope s+ = {c['slope_compaction']:.6g}, dilation slope s- = "
                         f"{c['slope_dilation']:.6g}")
            held = f"with {', '.join(self.held)} held, " if self.held else ""
            if c["r0"] < 0 and c["slope_compaction"] <= 0:
                parts.append(f"r0 < 0 needs compaction (D.I < 0), but compaction makes r more negative (s+ <= 0): "
                             f"{held}the inelastic rates of this state lower the pressure faster than compaction "
                             f"raises it")
            elif c["r0"] > 0 and c["slope_dilation"] <= 0:
                parts.append("r0 > 0 needs dilation (D.I > 0), but the dilation slope is <= 0")
        for name, b in self.branches.items():
            if not b["converged"]:
                parts.append(f"{name} branch: Newton did not converge")
            elif not b["valid"] and "scanned_to" in b:
                parts.append(f"{name} branch: no root with |D.I| up to {b['scanned_to']:.3g} 1/s")
            else:
                where = "valid" if b["valid"] else "off its branch"
                parts.append(f"{name} branch: root at D.I = {-b['c']:.6g} 1/s ({where})")
        return "; ".join(parts)


def verdict(sol: RateSolution, where: str) -> str:
    """The report of an unsolved rate problem, the same for every engine: "no velocity gradient
    satisfies ..." when it is decided, "did not converge ... not decided" when it is not.  ``where``:
    "in step N (label) at t = ..., state [...]"."""
    held = ", ".join(sol.held)
    if sol.status == NO_SOLUTION:
        return f"no velocity gradient satisfies the held {held} {where}: {sol.describe()}"
    return (f"the solve for the freed rates of {held} did not converge {where} (a Newton failure; "
            f"solvability not decided): {sol.describe()}")


def check_piecewise_affine(residual_c, c_scale, rtol=1e-7):
    """True if r(c) is affine on each side of 0: second differences vanish relative to the values."""
    h = c_scale
    for s in (1.0, -1.0):
        r0, r1, r2 = residual_c(0.0), residual_c(s * h), residual_c(2 * s * h)
        scale = max(np.max(np.abs(r0)), np.max(np.abs(r1)), np.max(np.abs(r2)), 1e-300)
        if np.max(np.abs(r2 - 2 * r1 + r0)) > rtol * scale:
            return False
    return True


SCAN_RATES = 1e6          # the branch scan's largest |D.I|, in units of the prescribed rates
SCAN_POINTS = 400         # geometrically spaced |D.I| of the scan


def _scan_half_line(values, sigma, h, tol_f):
    """c = sigma s (s >= 0) of the first root along the half-line, found by a sign change on a
    geometric grid of s from 1e-12 h to SCAN_RATES h and refined by Brent's method; None if none."""
    from scipy.optimize import brentq
    s = np.concatenate([[0.0], np.geomspace(1e-12 * h, SCAN_RATES * h, SCAN_POINTS)])
    F = values(sigma * s)
    if not np.all(np.isfinite(F)):
        F = np.where(np.isfinite(F), F, np.nan)
    zero = np.flatnonzero(np.abs(F) <= tol_f)
    change = np.flatnonzero(np.sign(F[:-1]) * np.sign(F[1:]) < 0)
    first = min([*zero[:1], *change[:1]], default=None)
    if first is None:
        return None
    if first in zero[:1]:
        return sigma * s[first]
    root = brentq(lambda si: float(values(np.array([sigma * si]))[0]), s[first], s[first + 1],
                  xtol=1e-15 * max(s[first + 1], 1e-300), rtol=4 * np.finfo(float).eps, maxiter=200)
    return sigma * root


def _isotropic_split(fd):
    """(e, N) for freed directions that can shift L isotropically: e in u-space moves L along I
    only (dev(E^T e) = 0, tr(E^T e) = 1), N (k, k-1) spans the rest; None when no such e exists."""
    M = fd.E.T - np.outer(I3, fd.trace_weights()) / 3.0          # u -> dev(E^T u), (9, k)
    _, sv, Vt = np.linalg.svd(M)
    rank = int(np.sum(sv > 1e-12 * max(sv[0], 1e-300)))
    null = Vt[rank:].T                                            # (k, k - rank)
    w = fd.trace_weights()
    e = null @ (null.T @ w)
    if null.shape[1] == 0 or abs(w @ e) < 1e-12 * max(np.linalg.norm(w), 1e-300):
        return None
    e = e / (w @ e)
    Q, _ = np.linalg.qr(np.column_stack([e, np.eye(len(w))]))
    return e, Q[:, 1:len(w)]


def _projected_root(A_B, v0, tol_f, h, polish=3):
    """(v, c, converged) with A(v) + c B(v) = 0: c eliminated by projection (c = -B.A / B.B), the
    rest solved for v by Levenberg-Marquardt, then ``polish`` Newton steps on (v, c) together (a
    forward-difference Jacobian in v), for the last digits.  ``A_B(v)`` returns (A, B) (k each).
    ``tol_f`` is for rates of the size h; a root with |c| > h is held to tol_f |c| / h, as the
    rows' round-off grows with the rates in L (near a fold, |c| >> h)."""
    from scipy.optimize import least_squares

    def projected(v):
        A, B = A_B(v)
        BB = float(B @ B)
        return A - (B @ A) / BB * B if BB > 0 else A

    def full(v, c):
        A, B = A_B(v)
        return A + c * B, A, B

    sol = least_squares(projected, v0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200 * (len(v0) + 1))
    v = sol.x
    A, B = A_B(v)
    BB = float(B @ B)
    if not (BB > 0 and np.all(np.isfinite(sol.fun))):
        return v, float("nan"), False
    c = -float(B @ A) / BB
    F = A + c * B
    for _ in range(polish):
        dv = np.sqrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(v))
        J = np.column_stack([(full(v + dv[j] * np.eye(len(v))[j], c)[0] - F) / dv[j] for j in range(len(v))] + [B])
        try:
            step = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            break
        F_new, A_new, B_new = full(v + step[:-1], c + step[-1])
        if not (np.all(np.isfinite(F_new)) and np.max(np.abs(F_new)) < np.max(np.abs(F))):
            break
        v, c, F, A, B = v + step[:-1], c + step[-1], F_new, A_new, B_new
    # the tolerance at the root's rates, or the round-off of A + c B if that is more
    round_off = 8 * np.finfo(float).eps * (np.max(np.abs(A)) + abs(c) * np.max(np.abs(B)))
    return v, float(c), bool(np.max(np.abs(F)) <= tol_f * max(1.0, abs(c) / h) + round_off)


def _newton(fun, z0, tol_f, max_iter=50):
    """Damped Newton on a small system; ``fun(z)`` returns (F, dF/dz).  Returns (z, converged)."""
    z = np.array(z0, dtype=float)
    F, J = fun(z)
    for _ in range(max_iter):
        if np.max(np.abs(F)) <= tol_f:
            return z, True
        try:
            step = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            return z, False
        lam = 1.0
        while lam > 1e-6:
            Fn, Jn = fun(z + lam * step)
            if np.all(np.isfinite(Fn)) and np.max(np.abs(Fn)) < np.max(np.abs(F)) * (1 - 1e-4 * lam) + tol_f:
                break
            lam /= 2
        else:
            return z, False
        z, F, J = z + lam * step, Fn, Jn
    return z, bool(np.max(np.abs(F)) <= tol_f)


def solve_rates(model, x, L_prescribed, held=("T11", "T22", "T33"), p=None, u_guess=None, directions=None,
                target_rate=None, tol=1e-12) -> RateSolution:
    """Freed rates u at state x: (i) on the held rows, decided branch by branch.

    ``target_rate`` is the rate of the held targets (default 0: held constant).

    Never raises on a failed solve: the status is ``solved``, ``no velocity
    gradient`` (each branch's root, if any, is off its branch) or ``newton
    failed`` (a branch solve did not converge, so nothing is decided).
    """
    P = model.parameters() if p is None else model.check_parameters(p)
    x = np.asarray(x, dtype=float).reshape(model.n_x)
    L_prescribed = np.asarray(L_prescribed, dtype=float).reshape(9)
    fd = FreeDirections.for_held(held, model.stress_names, directions)
    k = len(fd.names)
    # the generated C (the numpy module's own program, so the same kink convention), else numpy
    kern = model.kernels()
    T, dT = kern.stress_jac(x, P)
    dTh = fd.weights @ dT                                         # (k, n_x)
    # rows in units of 1/s: stress rates over the held stresses' magnitude, or, where that is
    # below 1e-3 of the held stresses' stiffness against the freed rates (a path held stress
    # free), over that; the tolerance no finer than the rows' round-off (about eps stiffness/scale)
    rate_scale = max(np.max(np.abs(L_prescribed)), 1e-3)
    stiffness = float(np.max(np.abs(dTh @ kern.rhs_jac(x, L_prescribed, P)[2] @ fd.E.T)))
    row_scale = max(float(np.max(np.abs(fd.weights @ T))), 1e-3 * stiffness, 1e-300)
    tol_f = rate_scale * max(tol, 8 * np.finfo(float).eps * stiffness / row_scale)
    rate0 = np.zeros(k) if target_rate is None else np.asarray(target_rate, dtype=float).reshape(k)

    def L_of(u):
        return L_prescribed + fd.E.T @ u

    def F_L(L):
        """(i) at L and its L-Jacobian, from the generated rhs_jac (kink convention: docs/model.md)."""
        f, _, dfdL = kern.rhs_jac(x, L, P)
        return (dTh @ f - rate0) / row_scale, dTh @ dfdL / row_scale

    def F(u):
        Fv, J = F_L(L_of(u))
        return Fv, J @ fd.E.T

    def residual(u):
        return float(np.max(np.abs(F(u)[0]))) * row_scale

    w = fd.trace_weights()
    u0 = np.zeros(k) if u_guess is None else np.asarray(u_guess, dtype=float).reshape(k)

    def smooth_solve(condition=None):
        u, ok = _newton(F, u0, tol_f)
        return RateSolution(SOLVED if ok else NEWTON_FAILED, u if ok else None, residual(u) if ok else float("nan"),
                            [u] if ok else [], condition=condition or {}, held=fd.names)

    if np.allclose(w, 0.0):
        return smooth_solve()         # no volumetric freedom: the kink at D.I = 0 is fixed by the prescription

    def c_of(L):
        return -(L[0] + L[4] + L[8])

    def shifted(L, c):
        """L with the same D' and spin and D.I = -c (an isotropic shift)."""
        return L + (c_of(L) - c) / 3.0 * I3

    L_guess = L_of(u0)
    if not check_piecewise_affine(lambda c: F_L(shifted(L_guess, c))[0], max(abs(c_of(L_guess)), rate_scale)):
        return smooth_solve({"piecewise_affine": False})

    h = rate_scale
    dc_du = -w                                            # c = -D.I
    dL0_du = fd.E.T + np.outer(I3, dc_du) / 3.0           # L0 = L + c I/3 (and Ls = L0 - sigma h I/3)

    def extension(u, sigma):
        """The branch's affine extension in c at fixed D': equal to F on the branch, smooth across it."""
        L = L_of(u)
        c = c_of(L)
        F0, J0 = F_L(shifted(L, 0.0))
        Fs, Js = F_L(shifted(L, sigma * h))
        value = F0 + c * sigma * (Fs - F0) / h
        jac = J0 @ dL0_du + sigma / h * (np.outer(Fs - F0, dc_du) + c * (Js - J0) @ dL0_du)
        return value, jac

    def extension_values(us, sigma):
        """The extension's values at a batch of single freed rates (k = 1), for the branch scan."""
        Ls = L_prescribed[None, :] + us[:, None] * fd.E[0][None, :]
        _, f0, f1 = branch_slope(kern, np.broadcast_to(x, (len(us), x.size)), Ls, P, sigma, h)
        f = f0 - (Ls[:, 0] + Ls[:, 4] + Ls[:, 8])[:, None] * f1           # f0 + c f1, c = -D.I
        return ((f @ dTh.T - rate0) / row_scale)[:, 0]

    split = _isotropic_split(fd) if k > 1 else None
    branches, roots = {}, []
    for name, sigma in (("compaction", 1.0), ("dilation", -1.0)):
        u, ok = _newton(lambda u, sigma=sigma: extension(u, sigma), u0, tol_f)
        c = c_of(L_of(u))
        valid = ok and sigma * c >= -tol_f
        branches[name] = {"converged": ok, "c": float(c), "valid": bool(valid), "u": u}
        if not valid and k == 1:
            # one freed rate: Newton may stall at a kink of D' or land on a root off the branch, so
            # the branch's half-line is searched for a sign change instead (a decision up to the scan's
            # largest rate, SCAN_RATES x the prescribed rates)
            u_c = lambda c: np.array([(-c - (L_prescribed[0] + L_prescribed[4] + L_prescribed[8])) / w[0]])
            found = _scan_half_line(lambda cs: extension_values(np.array([u_c(c)[0] for c in cs]), sigma),
                                    sigma, h, tol_f)
            branches[name]["scanned_to"] = SCAN_RATES * h
            if found is not None:
                u = u_c(found)
                branches[name].update(converged=True, valid=True, c=float(c_of(L_of(u))), u=u)
            else:
                branches[name]["converged"] = True     # decided: no root up to the scanned rate
        elif not ok and split is not None:
            # several freed rates, one of them isotropic, and Newton failed: on the branch
            # F = A(v) + c B(v), with v the other rates, so c is eliminated (exactly) and v solved
            # for; Newton on all of u stalls where the root's c is large (the margin B small, near a fold)
            e, N = split

            def A_B(v, sigma=sigma):
                u_dev = u0 + N @ v                                  # c enters through e only
                _, f0, f1 = branch_slope(kern, x, L_of(u_dev), P, sigma, h)
                return (dTh @ f0 - rate0) / row_scale, dTh @ f1 / row_scale

            v, c_root, ok_v = _projected_root(A_B, np.zeros(k - 1), tol_f, h)
            if ok_v:
                u_dev = u0 + N @ v
                u = u_dev + e * (c_of(L_of(u_dev)) - c_root)        # tr E^T e = 1: c drops by one per unit
                branches[name].update(converged=True, valid=bool(sigma * c_root >= -tol_f), c=float(c_root), u=u,
                                      projected=True)
        if branches[name]["valid"]:
            roots.append(branches[name]["u"])

    # the condition: the pressure rate along c at the D' of the compaction root, in units of its
    # dilation slope, so that r0 is in 1/s and s+ is (79)'s denominator for held normal stresses
    u_ref = branches["compaction"]["u"] if branches["compaction"]["converged"] else u0
    L0 = shifted(L_of(u_ref), 0.0)
    pdot_rows = -np.sum(dT[[model.stress_names.index(n) for n in ("T11", "T22", "T33")]], axis=0) / 3.0

    def pdot(c):
        return float(pdot_rows @ kern.rhs(x, shifted(L0, c), P))

    g0 = pdot(0.0)
    s_minus = (g0 - pdot(-h)) / h
    s_plus = (pdot(h) - g0) / h
    condition = {"piecewise_affine": True, "r0": float(g0 / s_minus), "slope_compaction": float(s_plus / s_minus),
                 "slope_dilation": 1.0, "L_at_zero_volume_change": L0}

    if roots:
        u = min(roots, key=lambda r: np.linalg.norm(r - u0))
        return RateSolution(SOLVED, u, residual(u), roots, branches, condition, fd.names)
    status = NO_SOLUTION if all(b["converged"] for b in branches.values()) else NEWTON_FAILED
    return RateSolution(status, None, float("nan"), [], branches, condition, fd.names)
