"""The block of Fig. 6 with and without the layer's inertia: u(t) of the block for the paper's
homogeneous layer (82)-(84) and for the inertial layer of fig6_layer_inertia.toml at several
numbers of cells.  Writes fig6_inertia.png (and its numbers, fig6_inertia.csv) into --out.

    python examples/layers/fig6_inertia_figure.py --out out [--cells 25 50 100 200] [--duration 0.2]
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from symgran import Model
from symgran.examples.paper import fig6
from symgran.paths import read_path, run_layer_path
from symgran.runtime.atomic import atomic_path
from symgran.runtime.csv_table import write_table

HERE = Path(__file__).resolve().parent


def curves(cells, duration, samples):
    """{label: (t, u)}: Fig. 6 as printed, then the inertial layer at each number of cells."""
    model = Model("granular")
    point = fig6(model, duration=duration, samples=samples)["block"]
    out = {"Fig. 6 (no layer inertia)": (point.t, point.columns["u"])}
    for n in cells:
        path = read_path(HERE / "fig6_layer_inertia.toml")
        path.layer = dataclasses.replace(path.layer, cells=n, profile_samples=10)
        path.steps = [dataclasses.replace(path.steps[0], duration=duration)]
        path.samples = samples
        s = run_layer_path(path, model=model).series
        out[f"inertial layer, {n} cells"] = (s["t"], s["u"])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out")
    ap.add_argument("--cells", type=int, nargs="+", default=[25, 50, 100, 200])
    ap.add_argument("--duration", type=float, default=0.2)
    ap.add_argument("--samples", type=int, default=200)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    found = curves(args.cells, args.duration, args.samples)
    t = next(iter(found.values()))[0]
    write_table(out / "fig6_inertia.csv", ["t", *found], np.column_stack([t] + [np.interp(t, *c) for c in found.values()]))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    f, a = plt.subplots(figsize=(7, 4))
    for label, (tc, u) in found.items():
        a.plot(tc, 1e3 * u, label=label)
    a.set(xlabel="t [s]", ylabel="block displacement u [mm]", title="Fig. 6's block, with the layer's own inertia")
    a.legend(fontsize=8)
    f.tight_layout()
    with atomic_path(out / "fig6_inertia.png") as tmp:
        f.savefig(tmp, dpi=110, format="png")
    print(f"wrote {out / 'fig6_inertia.png'} and {out / 'fig6_inertia.csv'}")


if __name__ == "__main__":
    main()
