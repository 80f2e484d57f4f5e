"""Sobol' indices of each reported value, from the rows of a Sobol' design (``spec.saltelli_matrices``).

The design's points are A (n), B (n) and AB_i (n each), so the rows hold the evaluations f_A,
f_B and f_AB that ``scipy.stats.sobol_indices`` takes as a dictionary; its default estimators
(Saltelli 2010 for the first order, Jansen 1999 for the total) give the indices.  Every point
must have succeeded: an index computed from fewer points is not the design's.
"""
from __future__ import annotations

import json

import numpy as np

__all__ = ["SobolError", "indices", "write"]


class SobolError(ValueError):
    """Sobol' indices that cannot be computed: a point failed or a value is not finite."""


def indices(sweep, rows):
    """{report name: {"first_order": {name: S_i}, "total_order": {name: S_Ti}}} from the sorted rows
    (``Journal.rows``: point -> fields)."""
    from scipy.stats import sobol_indices
    n, d = sweep.sobol[0], len(sweep.names)
    failed = [k for k, fields in sorted(rows.items()) if fields[-2] != "ok"]
    if failed:
        raise SobolError(f"{len(failed)} of the design's {len(rows)} points failed (points "
                         f"{', '.join(map(str, failed[:10]))}{' ...' if len(failed) > 10 else ''}): Sobol' indices "
                         f"need every point; see sweep.csv")
    first = 1 + d                                  # the row's fields: point, constants, then the reports
    values = np.array([[float(f) for f in rows[k][first:first + len(sweep.reports)]] for k in sorted(rows)]).T
    if not np.all(np.isfinite(values)):
        raise SobolError("a reported value is not finite: Sobol' indices need finite values")
    f_A, f_B = values[:, :n], values[:, n:2 * n]
    f_AB = values[:, 2 * n:].reshape(len(sweep.reports), d, n).transpose(1, 0, 2)
    out = {}
    for s, report in enumerate(sweep.reports):
        if np.ptp(values[s]) == 0:                 # no variance: every index is 0 by definition, not 0/0
            first_order = total_order = np.zeros(d)
        else:
            res = sobol_indices(func={"f_A": f_A[s:s + 1], "f_B": f_B[s:s + 1], "f_AB": f_AB[:, s:s + 1]}, n=n)
            first_order, total_order = np.ravel(res.first_order), np.ravel(res.total_order)   # (d,)
        out[report.name] = {"first_order": dict(zip(sweep.names, map(float, first_order))),
                            "total_order": dict(zip(sweep.names, map(float, total_order)))}
    return out


def write(sweep, result, folder, plots=True):
    """``sobol.json`` (and ``sobol.png``: a bar per constant and index) in ``folder``."""
    from ..runtime.atomic import atomic_path
    doc = {"n": sweep.sobol[0], "seed": sweep.sobol[1], "points": sweep.sobol[0] * (len(sweep.names) + 2),
           "bounds": dict(zip(sweep.names, map(list, sweep.axes))), "indices": result}
    with atomic_path(folder / "sobol.json") as tmp:
        tmp.write_text(json.dumps(doc, indent=2) + "\n")
    if not plots:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(result), figsize=(4 * len(result), 3.2), squeeze=False)
    x = np.arange(len(sweep.names))
    for ax, (name, idx) in zip(axes[0], result.items()):
        ax.bar(x - 0.2, [idx["first_order"][k] for k in sweep.names], 0.4, label="first order")
        ax.bar(x + 0.2, [idx["total_order"][k] for k in sweep.names], 0.4, label="total")
        ax.set_xticks(x, sweep.names)
        ax.set_title(name)
        ax.set_ylim(0, 1.05)
    axes[0][0].legend()
    fig.tight_layout()
    with atomic_path(folder / "sobol.png") as tmp:
        fig.savefig(tmp, format="png", metadata={"Software": None})
    plt.close(fig)
