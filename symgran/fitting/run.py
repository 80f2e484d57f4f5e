"""Fit constants by bounded least squares on exact Jacobians; what the data determine, and how well.

``scipy.optimize.least_squares`` (trust-region reflective, within the bounds) minimises
1/2 |r(theta)|^2 with J = dr/dtheta from the forward sensitivities (``residuals.Problem``).  At
the solution, with m residuals, n constants and s^2 = |r|^2 / (m - n), the covariance is
s^2 (J^T J)^+, from the singular value decomposition J = U S V^T.  A singular value below 1e-8 of
the largest is a direction the data cannot determine: the constants along it have no finite
standard error (null in fit.json), and the combination is named in ``undetermined``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from .residuals import Problem
from .spec import Fit

__all__ = ["FitResult", "run_fit"]

UNDETERMINED = 1e-8        # singular values below this fraction of the largest


@dataclass
class FitResult:
    names: tuple
    parameters: np.ndarray
    std_errors: np.ndarray      # inf along undetermined directions; nan with no more data than constants
    correlation: np.ndarray     # nan where a standard error is not finite
    singular_values: np.ndarray
    undetermined: list          # the combinations the data cannot determine, as text
    cost: float
    evaluations: int
    status: str
    success: bool
    trajectories: dict

    def as_json(self):
        def finite(v):
            return float(v) if np.isfinite(v) else None
        return {"parameters": dict(zip(self.names, map(float, self.parameters))),
                "std_errors": dict(zip(self.names, map(finite, self.std_errors))),
                "correlation": [[finite(v) for v in row] for row in self.correlation],
                "singular_values": [float(v) for v in self.singular_values],
                "undetermined": self.undetermined, "cost": float(self.cost), "evaluations": self.evaluations,
                "status": self.status, "success": self.success}


def _combination(v, names):
    """A null direction as text: "tau" alone, or "G - 0.5 K" (scaled so its largest entry is 1)."""
    v = v / v[np.argmax(np.abs(v))]
    terms = [(c, n) for c, n in zip(v, names) if abs(c) > 1e-3]
    if len(terms) == 1:
        return terms[0][1]
    text = " ".join(f"{'+' if c > 0 else '-'} {abs(c):.3g} {n}" for c, n in terms)
    return text[2:] if text.startswith("+ ") else "-" + text[2:]


def statistics(J, r, names):
    """(std errors, correlation, singular values, undetermined combinations) at a solution."""
    m, n = J.shape
    _, S, Vt = np.linalg.svd(J, full_matrices=True)
    S_full = np.zeros(n)
    S_full[:len(S)] = S
    keep = S_full > UNDETERMINED * max(S_full[0], 1e-300)
    s2 = float(r @ r) / (m - n) if m > n else np.nan
    V = Vt.T
    cov = (V[:, keep] / S_full[keep] ** 2) @ V[:, keep].T * s2
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    null = V[:, ~keep]
    free = np.any(np.abs(null) > 1e-6, axis=1) if null.size else np.zeros(n, bool)
    std[free] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    corr[free, :] = np.nan
    corr[:, free] = np.nan
    return std, corr, S_full, [_combination(null[:, k], names) for k in range(null.shape[1])]


def run_fit(fit: Fit) -> FitResult:
    from scipy.optimize import least_squares
    problem = Problem(fit)

    def fun(theta):
        return problem.evaluate(theta)[0]

    def jac(theta):
        return problem.evaluate(theta)[1]

    sol = least_squares(fun, problem.start(), jac=jac, bounds=(fit.lower, fit.upper), method="trf",
                        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    r, J, trajs = problem.evaluate(sol.x)
    std, corr, S, undetermined = statistics(J, r, fit.names)
    return FitResult(fit.names, sol.x, std, corr, S, undetermined, float(sol.cost), problem.evaluations,
                     str(sol.message), bool(sol.success), trajs)


def write(fit: Fit, result: FitResult, folder, plots=True):
    """fit.json, and fit_NAME.png for each data set (data against the fitted curves, and residuals)."""
    from ..runtime.atomic import atomic_path
    with atomic_path(folder / "fit.json") as tmp:
        tmp.write_text(json.dumps(result.as_json(), indent=2) + "\n")
    written = [folder / "fit.json"]
    if not plots:
        return written
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    for ds in fit.datasets:
        if not ds.curves:
            continue
        traj = result.trajectories[ds.name]
        fig, axes = plt.subplots(2, len(ds.curves), figsize=(4.5 * len(ds.curves), 5.5), squeeze=False,
                                 sharex="col")
        for k, curve in enumerate(ds.curves):
            model = traj.column(curve.column)
            model = model / model[0] if curve.normalise else model
            ax, res = axes[0][k], axes[1][k]
            ax.plot(curve.t, curve.values, ".", ms=3, label="data")
            ax.plot(traj.t, model, "-", label="fitted")
            ax.set_ylabel(curve.column + (" / initial" if curve.normalise else ""))
            ax.legend()
            res.plot(curve.t, curve.values - np.interp(curve.t, traj.t, model), ".", ms=3)
            res.axhline(0.0, color="k", lw=0.5)
            res.set_xlabel("t [s]")
            res.set_ylabel("data - fitted")
        fig.tight_layout()
        with atomic_path(folder / f"fit_{ds.name}.png") as tmp:
            fig.savefig(tmp, format="png", metadata={"Software": None})
        plt.close(fig)
        written.append(folder / f"fit_{ds.name}.png")
    return written
