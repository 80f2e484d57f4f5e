"""The layer's cost against its number of cells (issue 17): slope flow from rest on 22 degrees.

    python bench/layer.py                 # 50 ... 400 cells, fixed and held heights
    python bench/layer.py --quick         # 4 and 8 cells: proves that it runs

For each number of cells and each vertical condition it prints the wall time of 0.1 s of flow,
the integrator's internal steps, the time per internal step and that time per cell: the cost per
step should grow no faster than linearly with the cells, so the last column should not grow.
Then 100 held cells for 1 s (the issue's target: at most 10 s), side by side with each held
cell's stretch taken 1 (``layer_run.stretch``: the change of variable that equalises the hold's
slopes across the kink of <-D.I>; without it IDAS needs restarts), and `symgran run` of
examples/layers/slope_flow_fixed_height.toml (100 cells, 1 s) as a process.
"""
from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from symgran import Model
from symgran.structures import Layer
from symgran.structures import layer_run

ROOT = Path(__file__).resolve().parents[1]


def _counting(made, counts):
    """``layer_ode`` whose integrator adds its internal steps to counts["steps"]."""
    class Counting:
        def __init__(self, integrator):
            self.integrator = integrator

        def __call__(self, **kw):
            out = self.integrator(**kw)
            counts["steps"] += int(self.integrator.stats()["nsteps"])
            return out

    def build(*args, **kw):
        system = made(*args, **kw)
        return dataclasses.replace(system, integrator=Counting(system.integrator))
    return build


def cost(model, cells, vertical, duration):
    x0 = np.array(model.numpy.NAMED_STATES["table5"]["x"])
    layer = Layer(height=0.05, cells=cells, slope_deg=22.0, vertical=vertical, top="free", profile_samples=10)
    counts = {"steps": 0}
    made = layer_run.layer_ode
    layer_run.layer_ode = _counting(made, counts)
    try:
        start = time.perf_counter()
        layer_run.run_layer(model, layer, x0, model.parameters(), duration, samples=20)
        seconds = time.perf_counter() - start
    finally:
        layer_run.layer_ode = made
    per_step = seconds / max(counts["steps"], 1)
    return {"cells": cells, "vertical": vertical, "duration": duration, "seconds": seconds, "steps": counts["steps"],
            "us_per_step": 1e6 * per_step, "us_per_step_and_cell": 1e6 * per_step / cells}


def _print(r):
    print(f"{r['vertical']:>5} {r['cells']:>4} cells, {r['duration']:g} s: {r['seconds']:8.2f} s, {r['steps']:>6} steps, "
          f"{r['us_per_step']:9.1f} us/step, {r['us_per_step_and_cell']:7.2f} us/step/cell", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    model = Model("granular")
    sizes = (4, 8) if args.quick else (50, 100, 200, 400)
    rows = []
    for vertical in ("fixed", "held"):
        for n in sizes:
            rows.append(cost(model, n, vertical, 0.1))
            _print(rows[-1])
    n, duration = (8, 0.1) if args.quick else (100, 1.0)
    rows.append(cost(model, n, "held", duration))
    _print(rows[-1])
    stretch = layer_run.stretch
    layer_run.stretch = lambda system, row, P: np.ones(system.n_cells)
    try:
        rows.append(dict(cost(model, n, "held", duration), stretch="1"))
    finally:
        layer_run.stretch = stretch
    print(f"      (each stretch 1: {rows[-1]['seconds']:.2f} s, {rows[-1]['seconds'] / rows[-2]['seconds']:.2f} times "
          f"as long)", flush=True)
    if not args.quick:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "symgran", "run", str(ROOT / "examples/layers/slope_flow_fixed_height.toml"),
                            "--out", out, "--no-plots"], check=True, capture_output=True)
            print(f"symgran run slope_flow_fixed_height.toml (100 cells, 1 s), process: "
                  f"{time.perf_counter() - start:.2f} s")
    return rows


if __name__ == "__main__":
    main()
