"""symgran against JAX with diffrax on what JAX does best: batches of paths and derivatives through a solve.

    python bench/vs_jax.py             # issue 18's sizes: 1000 Fig. 4 paths; prints the table, writes bench/vs_jax.json
    python bench/vs_jax.py --quick     # small sizes: proves that it runs

Needs the benchmark extra (``pip install -e ".[bench]"``: JAX and diffrax, never a runtime
dependency of symgran).  Three measurements, side by side in one process, on the same cores:

1. **A sweep of Fig. 4 paths** (constant-volume shear reversal, 4000 outputs each) over a grid of
   a2, a3, a4, reporting min p: ``symgran sweep`` on a local Dask cluster of 2 workers, against
   ``jit(vmap(...))`` over diffrax's Kvaerno5.  Equal accuracy: each side runs at the loosest
   tolerance of a ladder whose min p/p0 is within ``ACCURACY`` of a tight reference (symgran at rtol
   1e-12) at probe points; the errors are printed beside the times.
2. **The gradient of Fig. 4's min p/p0** with respect to (a2, a3, a4): symgran's forward
   sensitivities (CVODES through CasADi, ``drivers.sensitivity``) against ``jit(jacfwd(...))``
   through diffrax (its ForwardMode adjoint); both against Richardson central differences of
   symgran at rtol 1e-12, each timed at the loosest rtol within 1e-5 of them (their resolution, see
   REFERENCE_STEP), with its error beside issue 18's 1e-6.
3. **The Dask overhead**: the same sweep on ``--scheduler sync`` against ``local`` with 2 workers.

JAX's trace-and-compile time is reported apart; the targets compare warm runs.
"""
from __future__ import annotations

import argparse
import importlib.util
import io
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from symgran.drivers.sensitivity import path_sensitivities  # noqa: E402
from symgran.fitting.residuals import normalised  # noqa: E402
from symgran.paths import read_path, run_path  # noqa: E402
from symgran.paths.runner import initial_state  # noqa: E402
from symgran.paths.sensitivity_steps import sensitivity_steps  # noqa: E402
from symgran.runtime.model import Model  # noqa: E402
from symgran.sweeps import read_sweep, run_sweep  # noqa: E402

FIG4 = ROOT / "examples" / "paths" / "fig4_ramp.toml"
ACCURACY = 1e-6            # relative, in min p/p0, against the reference
# The reference gradient: Richardson central differences with steps of 2% and 1% of each constant.  Its
# own resolution is about 1e-6 of its norm: with smaller steps the runs' noise (1e-9 in p/p0 at rtol
# 1e-12) dominates, with larger ones the path's kinks (phi_s crossing phi_c in (28) at times that move
# with the constants) make the response too rough for the extrapolation (steps of 1% and 4% give
# differences of 1e-5 and 3e-4 of the norm).  So each side is timed at the loosest rtol whose gradient
# is within 1e-5 of it, and the table gives each side's error beside issue 18's 1e-6.
REFERENCE_STEP = 2e-2
GRADIENT_ACCURACY = 1e-5
GRADIENT_TARGET = 1e-6
LADDER = (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)
ATOL = 1e-12               # both sides; the states are of order 1
BOUNDS = {"a2": (30.0, 90.0), "a3": (20.0, 60.0), "a4": (150.0, 450.0)}
WRT = tuple(BOUNDS)


def _path_text(rtol):
    text = FIG4.read_text()
    return f"rtol = {rtol!r}\natol = {ATOL!r}\n" + text


def _grid(n_side):
    axes = [np.linspace(lo, hi, n_side) for lo, hi in BOUNDS.values()]
    return np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T


def symgran_min_p(a, rtol):
    path = read_path(FIG4)
    path.parameters = dict(zip(WRT, map(float, a)))
    path.rtol, path.atol = rtol, ATOL
    p = run_path(path).trajectory.column("p")
    return float(np.min(p) / p[0])


def jax_runner(rtol, forward=False):
    import jax_model as jm
    run, _ = jm.path_function(jm.fig4_phases(), read_path(FIG4).samples, rtol, ATOL, forward=forward)
    return run


def loosest(errors_of, what, accuracy=ACCURACY, of="in min p/p0"):
    """The loosest rtol of the ladder whose error is within ``accuracy``, and that error; the
    tightest, if none is (the table then shows the error it has)."""
    for rtol in LADDER:
        err = errors_of(rtol)
        print(f"  {what}: rtol {rtol:g}: relative error {of} {err:.2e}", flush=True)
        if err <= accuracy:
            return rtol, err
    print(f"  {what} does not reach {accuracy:g} {of} on the ladder: timed at rtol {rtol:g}", flush=True)
    return rtol, err


def sweep_time(folder, n_side, rtol, scheduler, workers):
    (folder / "fig4.toml").write_text(_path_text(rtol))
    ranges = "\n".join(f"{k} = {{range = [{lo!r}, {hi!r}], n = {n_side}}}" for k, (lo, hi) in BOUNDS.items())
    (folder / "sweep.toml").write_text(f'path = "fig4.toml"\n[vary]\n{ranges}\n[report]\n'
                                       f'min_p = {{column = "p", reduce = "min"}}\n')
    out = folder / f"out_{scheduler}"
    out.mkdir(exist_ok=True)
    t = time.perf_counter()
    summary = run_sweep(read_sweep(folder / "sweep.toml"), out, scheduler=scheduler, workers=workers, plots=False,
                        stream=io.StringIO())
    elapsed = time.perf_counter() - t
    if summary.failed:
        raise SystemExit(f"the {scheduler} sweep had {summary.failed} failed points")
    rows = (out / "sweep.csv").read_text().splitlines()
    header = rows[0].split(",")
    values = np.array([float(r.split(",")[header.index("min_p")]) for r in rows[1:]])
    return elapsed, values


def measure_sweep(args, folder):
    import jax
    import jax.numpy as jnp
    probes = _grid(2)[[0, 3, 7]]
    refs = np.array([symgran_min_p(a, 1e-12) for a in probes])

    def rel(values):
        return float(np.max(np.abs(values - refs) / np.abs(refs)))
    print("1. equal accuracy, at three corners of the grid", flush=True)
    s_rtol, s_err = loosest(lambda r: rel(np.array([symgran_min_p(a, r) for a in probes])), "symgran")
    j_rtol, j_err = loosest(lambda r: rel(np.asarray(jax.jit(jax.vmap(jax_runner(r)))(jnp.asarray(probes))).min(1)),
                            "jax")
    points = _grid(args.side)
    print(f"   sweeps of {len(points)} Fig. 4 paths", flush=True)
    sweep_time(folder, 2, s_rtol, "sync", None)                    # warm: imports, the model's kernels
    t_local, v_local = sweep_time(folder, args.side, s_rtol, "local", 2)
    t_sync, v_sync = sweep_time(folder, args.side, s_rtol, "sync", None)
    batch = jnp.asarray(points[:args.jax_paths])
    f = jax.jit(jax.vmap(jax_runner(j_rtol)))
    t = time.perf_counter()
    f(batch).block_until_ready()
    t_compile = time.perf_counter() - t
    t = time.perf_counter()
    jv = np.asarray(f(batch).block_until_ready()).min(axis=1)
    t_jax = time.perf_counter() - t
    p0 = float(run_path(read_path(FIG4)).trajectory.column("p")[0])       # the start's: the same for every point
    n, m = len(points), len(batch)
    return {"paths": n, "symgran_rtol": s_rtol, "symgran_error": s_err, "jax_rtol": j_rtol, "jax_error": j_err,
            "symgran_local2_s": t_local, "symgran_sync_s": t_sync, "jax_paths": m,
            "jax_compile_s": t_compile, "jax_warm_s": t_jax,
            "symgran_paths_per_s": n / t_local, "jax_paths_per_s": m / t_jax,
            "throughput_ratio": (n / t_local) / (m / t_jax), "dask_ratio": t_sync / t_local,
            "same_bytes_sync_local": bool(np.array_equal(v_local, v_sync)),
            "jax_vs_symgran_max_rel": float(np.max(np.abs(jv / (v_local[:m] / p0) - 1)))}


def symgran_gradient(rtol, repeat):
    """(gradient of min p/p0, median time of ``repeat`` warm runs): forward sensitivities of the Fig. 4 path."""
    path = read_path(FIG4)
    model = Model(path.model)
    P = model.parameters(path.parameters)
    x0 = initial_state(model, P, path.initial, path.source)
    steps = sensitivity_steps(path)

    def once():
        sens = path_sensitivities(model, x0, steps, WRT, p=P, samples=path.samples, rtol=rtol, atol=ATOL)
        ratio, d_ratio = normalised(sens.trajectory.column("p"), sens.column("p"))
        return d_ratio[int(np.argmin(ratio))]
    once()
    times, g = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        g = once()
        times.append(time.perf_counter() - t)
    return g, statistics.median(times)


def central_gradient(a, rel=REFERENCE_STEP):
    """Richardson-extrapolated central differences of symgran's min p/p0 at rtol 1e-12, steps rel and
    rel/2 of each constant."""
    out = []
    for i in range(3):
        def diff(h, i=i):
            up, down = np.array(a, float), np.array(a, float)
            up[i] += h
            down[i] -= h
            return (symgran_min_p(up, 1e-12) - symgran_min_p(down, 1e-12)) / (2 * h)
        h = rel * a[i]
        out.append((4 * diff(h / 2) - diff(h)) / 3)
    return np.array(out)


def measure_gradient(args):
    """Each side at the loosest rtol of the ladder whose gradient is within 1e-6 of the reference's norm."""
    import jax
    import jax.numpy as jnp
    import jax_model as jm
    a = np.array([60.0, 40.0, 300.0])
    print("2. gradient of min p/p0 at Table 4", flush=True)
    ref = central_gradient(a)
    norm = float(np.linalg.norm(ref))
    found = {}

    def symgran_error(rtol):
        found["symgran"] = symgran_gradient(rtol, args.repeat)
        return float(np.linalg.norm(found["symgran"][0] - ref)) / norm

    def jax_error(rtol):
        grad = jax.jit(jax.jacfwd(jm.min_p_ratio(jax_runner(rtol, forward=True))))
        t = time.perf_counter()
        g = np.asarray(grad(jnp.asarray(a)).block_until_ready())
        found["jax"] = (grad, g, time.perf_counter() - t)
        return float(np.linalg.norm(g - ref)) / norm
    s_rtol, s_err = loosest(symgran_error, "symgran", GRADIENT_ACCURACY, "in the gradient")
    j_rtol, j_err = loosest(jax_error, "jax", GRADIENT_ACCURACY, "in the gradient")
    g_s, t_s = found["symgran"]
    grad, g_j, t_compile = found["jax"]
    times = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        grad(jnp.asarray(a)).block_until_ready()
        times.append(time.perf_counter() - t)
    t_j = statistics.median(times)
    return {"reference": ref.tolist(), "symgran": g_s.tolist(), "jax": g_j.tolist(), "symgran_rtol": s_rtol,
            "jax_rtol": j_rtol, "symgran_error": s_err, "jax_error": j_err, "symgran_s": t_s,
            "jax_compile_s": t_compile, "jax_warm_s": t_j, "ratio": t_j / t_s}


def table(result):
    sw, gr = result["sweep"], result["gradient"]
    rows = [
        ("sweep of Fig. 4 paths", f"{sw['paths']} paths: {sw['symgran_local2_s']:.2f} s "
                                  f"({sw['symgran_paths_per_s']:.1f}/s)",
         f"{sw['jax_paths']} paths: {sw['jax_warm_s']:.2f} s ({sw['jax_paths_per_s']:.1f}/s; "
         f"compile {sw['jax_compile_s']:.1f} s)", f"{sw['throughput_ratio']:.1f}x", ">= 10x"),
        ("  at rtol / error in min p/p0", f"{sw['symgran_rtol']:g} / {sw['symgran_error']:.1e}",
         f"{sw['jax_rtol']:g} / {sw['jax_error']:.1e}", "", f"<= {ACCURACY:g}"),
        ("gradient of min p/p0", f"{gr['symgran_s'] * 1e3:.0f} ms", f"{gr['jax_warm_s'] * 1e3:.0f} ms "
                                                                  f"(compile {gr['jax_compile_s']:.1f} s)",
         f"{gr['ratio']:.1f}x", ">= 10x"),
        ("  at rtol / error / |central differences|", f"{gr['symgran_rtol']:g} / {gr['symgran_error']:.1e}",
         f"{gr['jax_rtol']:g} / {gr['jax_error']:.1e}", "", f"<= {GRADIENT_TARGET:g}"),
        ("Dask: local (2 workers) vs sync", f"{sw['symgran_local2_s']:.2f} s", f"sync {sw['symgran_sync_s']:.2f} s",
         f"{sw['dask_ratio']:.2f}x", ">= 1.7x"),
    ]
    widths = [max(len(r[k]) for r in rows + [("", "symgran", "JAX + diffrax", "ratio", "target")]) for k in range(5)]
    head = ("", "symgran", "JAX + diffrax", "ratio", "target")
    lines = ["  ".join(c.ljust(w) for c, w in zip(head, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(lines)


def targets(result):
    """(target, measured, met) of docs/vs-jax.md, judged on the measured numbers."""
    sw, gr = result["sweep"], result["gradient"]
    return [
        ("sweep of Fig. 4 paths: symgran ≥ 10× JAX's throughput",
         f"{sw['symgran_paths_per_s']:.1f} against {sw['jax_paths_per_s']:.1f} paths/s = "
         f"{sw['throughput_ratio']:.1f}×",
         sw["throughput_ratio"] >= 10),
        ("… at equal accuracy (min p/p₀ within 10⁻⁶)",
         f"rtol {sw['symgran_rtol']:g}: {sw['symgran_error']:.1e}; JAX rtol {sw['jax_rtol']:g}: {sw['jax_error']:.1e}",
         max(sw["symgran_error"], sw["jax_error"]) <= ACCURACY),
        ("gradient of min p/p₀: symgran ≥ 10× faster than JAX",
         f"{gr['symgran_s'] * 1e3:.0f} ms against {gr['jax_warm_s'] * 1e3:.0f} ms = {gr['ratio']:.1f}×",
         gr["ratio"] >= 10),
        ("… both within 10⁻⁶ of the gradient's norm (the reference resolves 10⁻⁶; timed within 10⁻⁵)",
         f"rtol {gr['symgran_rtol']:g}: {gr['symgran_error']:.1e}; JAX rtol {gr['jax_rtol']:g}: "
         f"{gr['jax_error']:.1e}", max(gr["symgran_error"], gr["jax_error"]) <= GRADIENT_TARGET),
        ("Dask: local (2 workers) ≥ 1.7× sync",
         f"{sw['symgran_sync_s']:.1f} s / {sw['symgran_local2_s']:.1f} s = {sw['dask_ratio']:.2f}×",
         sw["dask_ratio"] >= 1.7),
    ]


def markdown(result):
    sw, gr = result["sweep"], result["gradient"]
    rows = [f"| {t} | {m} | {'yes' if ok else '**no**'} |" for t, m, ok in targets(result)]
    return "\n".join([
        f"Machine: {result['machine']}.", "",
        "| target | measured | met |", "| --- | --- | --- |", *rows, "",
        f"JAX's trace and compile: {sw['jax_compile_s']:.0f} s for the batch of {sw['jax_paths']}, "
        f"{gr['jax_compile_s']:.0f} s for the gradient, in every process. The sweep's values on `sync` and "
        f"`local` are the same bytes: {'yes' if sw['same_bytes_sync_local'] else '**no**'}. JAX's and symgran's "
        f"min p differ by at most {sw['jax_vs_symgran_max_rel']:.1e} over the batch.", ""])


def render(doc=ROOT / "docs" / "vs-jax.md", results=HERE / "vs_jax.json"):
    result = json.loads(results.read_text())
    text = doc.read_text()
    head = text[:text.index("## Latest results")]
    doc.write_text(head + "## Latest results\n\nRendered from bench/vs_jax.json by `python bench/vs_jax.py "
                   "--markdown`.\n\n" + markdown(result))
    print(markdown(result))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes: proves that it runs")
    parser.add_argument("--markdown", action="store_true", help="only render bench/vs_jax.json into docs/vs-jax.md")
    args = parser.parse_args(argv)
    if args.markdown:
        return render()
    args.side, args.jax_paths, args.repeat = (3, 8, 1) if args.quick else (10, 1000, 3)
    if importlib.util.find_spec("jax") is None or importlib.util.find_spec("diffrax") is None:
        raise SystemExit('bench/vs_jax.py needs the benchmark extra: pip install -e ".[bench]"')
    with tempfile.TemporaryDirectory() as tmp:
        sweep = measure_sweep(args, Path(tmp))
    gradient = measure_gradient(args)
    import jax
    import diffrax
    import casadi
    machine = (f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
               f"casadi {casadi.__version__}, jax {jax.__version__}, diffrax {diffrax.__version__}")
    result = {"sweep": sweep, "gradient": gradient, "quick": args.quick, "machine": machine}
    print(table(result))
    if not args.quick:
        (HERE / "vs_jax.json").write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {HERE / 'vs_jax.json'}")
        render()


if __name__ == "__main__":
    main()
