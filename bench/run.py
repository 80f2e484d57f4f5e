"""symgran benchmarks: one material point, batches, the implicit step, end to end, and the hand-written comparator.

    python bench/run.py            # full run: prints the table, writes bench/results.json
    python bench/run.py --quick    # tiny sizes, one repetition: proves that it runs (the test suite uses it)
    python bench/run.py --markdown # render bench/results.json into docs/performance.md

Every ratio is measured side by side in the same run, as the median of repeated
runs (the machines are shared and noisy).  A speed ratio against the
hand-written implementation is claimed only at equal accuracy: both sides are
compared with a tight solution (symgran, rtol 1e-11) of the same path, and
the errors in p, T12 and phi_s are reported beside the times.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import handwritten as hw  # noqa: E402
import report  # noqa: E402

from symgran import Model  # noqa: E402
from symgran.runtime.compile import CompileError, compile_functions  # noqa: E402
from symgran.examples import paper  # noqa: E402
from symgran.integrate.material_point import material_point_update  # noqa: E402
from symgran.runtime.forked import available_cores  # noqa: E402

ACCURACY = 1e-6          # required relative accuracy in p, T12, phi_s at equal accuracy
REFERENCE_RTOL = 1e-11
HANDWRITTEN_BUDGET = 120.0   # s per hand-written solve; beyond it the solve is reported as not finished


def median_time(fn, repeat, number=1):
    """Median over ``repeat`` runs of the time of ``number`` calls, per call (s)."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t) / number)
    return statistics.median(times)


def warm_up(fn):
    """One run before the timed ones: imports done, files in the page cache.  Nothing a run computes
    depends on an earlier run (the C is compiled at install), so one is enough."""
    fn()


def interleaved_median_times(fns, repeat):
    """Median time of each of ``fns`` over ``repeat`` rounds, each round running every one once:
    a burst of load then hits all of them alike, not the block of one (s)."""
    times = [[] for _ in fns]
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return [statistics.median(ts) for ts in times]


def sample_inputs(model, n, seed=0):
    rng = np.random.default_rng(seed)
    x = np.tile(paper.table5_state(mirror=True), (n, 1))
    x[:, 7] = rng.uniform(0.58, 0.63, n)
    x[:, 0] = 1 - rng.uniform(1e-3, 1e-2, n)
    L = np.zeros((n, 9))
    L[:, 1] = rng.uniform(-1, 1, n)
    L[:, [0, 4, 8]] = rng.normal(scale=1e-2, size=(n, 3))
    return x, L


# -- 1, 2: rhs and rhs with df/dx, per point and in batches ---------------------------------------

def evaluation_costs(model, sizes, repeat):
    P = model.parameters()
    fns = model.casadi_functions()
    args = fns["rhs"].sx_in()
    f = fns["rhs"].call(args)[0]
    sx = {"rhs": fns["rhs"], "rhs_dfdx": ca.Function("rhs_dfdx", args, [f, ca.jacobian(f, args[0])])}
    try:
        compiled = compile_functions(sx, model.numpy.SOURCE_HASH, model.name + "_bench")
        compiled_note = ""
    except CompileError as exc:
        compiled, compiled_note = None, str(exc)
    try:
        gen_c, gen_c2 = model.c_library(), model.c_library(threads=os.cpu_count() or 1)
    except CompileError as exc:
        gen_c = gen_c2 = None
        compiled_note += f" generated C: {exc}"
    rows = []
    x1, L1 = sample_inputs(model, 1)
    numpy_calls = {"rhs": lambda x, L: model.numpy.rhs(x, L, P),
                   "rhs_dfdx": lambda x, L: model.numpy.rhs_jac(x, L, P)}
    c_calls = {"rhs": lambda lib, x, L: lib.rhs(x, L, P), "rhs_dfdx": lambda lib, x, L: lib.rhs_jac(x, L, P)}
    for what in ("rhs", "rhs_dfdx"):
        t_np = median_time(lambda: numpy_calls[what](x1[0], L1[0]), repeat, 200)
        xd, Ld, Pd = ca.DM(x1[0]), ca.DM(L1[0]), ca.DM(P)
        t_sx = median_time(lambda: sx[what](xd, Ld, Pd), repeat, 2000)
        t_c = median_time(lambda: compiled[what](xd, Ld, Pd), repeat, 2000) if compiled else None
        t_g = median_time(lambda: c_calls[what](gen_c, x1[0], L1[0]), repeat, 2000) if gen_c else None
        rows.append({"what": what, "N": 1, "numpy_us": t_np * 1e6, "casadi_sx_us": t_sx * 1e6,
                     "compiled_us": None if t_c is None else t_c * 1e6,
                     "generated_c_us": None if t_g is None else t_g * 1e6})
    for n in sizes:
        x, L = sample_inputs(model, n)
        xd, Ld, Pd = ca.DM(x.T), ca.DM(L.T), ca.DM(np.tile(P, (n, 1)).T)
        for what in ("rhs", "rhs_dfdx"):
            t_np = median_time(lambda: numpy_calls[what](x, L), repeat)
            m_sx = sx[what].map(n)
            t_sx = median_time(lambda: m_sx(xd, Ld, Pd), repeat)
            t_c = t_ct = None
            if compiled:
                m_c = compiled[what].map(n)
                t_c = median_time(lambda: m_c(xd, Ld, Pd), repeat)
                threads = os.cpu_count() or 1
                m_ct = compiled[what].map(n, "thread", threads)
                t_ct = median_time(lambda: m_ct(xd, Ld, Pd), repeat)
            t_g = t_gr = t_gt = None
            if gen_c:
                t_g = median_time(lambda: c_calls[what](gen_c, x, L), repeat)
                t_gt = median_time(lambda: c_calls[what](gen_c2, x, L), repeat)
                name = "rhs" if what == "rhs" else "rhs_jac"
                bufs = c_calls[what](gen_c, x, L)               # the caller's buffers, reused (out=)
                t_gr = median_time(lambda: getattr(gen_c, name)(x, L, P, out=bufs), repeat)
            rows.append({"what": what, "N": n, "numpy_ns_per_point": t_np / n * 1e9,
                         "casadi_sx_ns_per_point": t_sx / n * 1e9,
                         "compiled_ns_per_point": None if t_c is None else t_c / n * 1e9,
                         "compiled_threads_ns_per_point": None if t_ct is None else t_ct / n * 1e9,
                         "generated_c_ns_per_point": None if t_g is None else t_g / n * 1e9,
                         "generated_c_reused_ns_per_point": None if t_gr is None else t_gr / n * 1e9,
                         "generated_c_threads_ns_per_point": None if t_gt is None else t_gt / n * 1e9})
    return rows, compiled_note


# -- 3: implicit step with tangent, in batches ----------------------------------------------------

def implicit_step_costs(model, sizes, repeat):
    P = model.parameters()
    rows = []
    for n in sizes:
        x, L = sample_inputs(model, n, seed=1)
        L *= 0.1
        res = material_point_update(model.numpy, x, L, 1e-3, P)
        t = median_time(lambda: material_point_update(model.numpy, x, L, 1e-3, P), repeat)
        row = {"N": n, "us_per_point": t / n * 1e6, "converged_fraction": float(np.mean(res.converged))}
        try:
            libs = {"fused_c": model.c_library(), "fused_c_threads": model.c_library(threads=os.cpu_count() or 1)}
        except CompileError:
            libs = {}
        for key, lib in libs.items():
            r = material_point_update(lib, x, L, 1e-3, P)
            row[key + "_max_state_difference"] = float(np.max(np.abs(r.x - res.x)))
            t_c = median_time(lambda: material_point_update(lib, x, L, 1e-3, P), repeat)
            row[key + "_us_per_point"] = t_c / n * 1e6
        rows.append(row)
    return rows


# -- 4: end to end ----------------------------------------------------------------------------------

def end_to_end(repeat, figures, process_figure="all"):
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for plots in (False, True):
            for fig in figures:
                def run(fig=fig, plots=plots):
                    paper.run_figure(fig, tmp, plots=plots)
                if not plots:
                    warm_up(run)
                rows.append({"figure": fig, "plots": plots, "seconds": median_time(run, repeat)})
            rows.append({"figure": "all", "plots": plots,
                         "seconds": sum(r["seconds"] for r in rows if r["plots"] == plots and r["figure"] != "all")})
        # as on a user's machine, Python caches bytecode (this one sets PYTHONDONTWRITEBYTECODE, which
        # recompiles every module in every process: about 0.1 s); the first run writes the cache
        env_bytecode = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        for plots in (False, True):
            for jobs in (None, 1):        # the default (the cores available) and one process
                cmd = ([sys.executable, "-m", "symgran", "paper", process_figure, "--out", tmp]
                       + ([] if plots else ["--no-plots"]) + ([] if jobs is None else ["--jobs", str(jobs)]))

                def process(cmd=cmd):
                    subprocess.run(cmd, check=True, capture_output=True, env=env_bytecode)
                warm_up(process)
                t = median_time(process, repeat)
                rows.append({"figure": f"symgran paper {process_figure} (process)", "plots": plots,
                             "jobs": min(jobs or available_cores(), len(paper.FIGURES) if process_figure == "all" else 1),
                             "seconds": t})
        env = dict(env_bytecode, PYTHONPROFILEIMPORTTIME="1")
        out = subprocess.run([sys.executable, "-X", "importtime", "-c", "import symgran.cli; import symgran.examples.paper"],
                             capture_output=True, text=True, env=env).stderr
        cumulative = [int(line.split("|")[1]) for line in out.splitlines() if line.startswith("import time:")
                      and line.split("|")[1].strip().isdigit()]
        rows.append({"figure": "import symgran (process)", "plots": False,
                     "seconds": max(cumulative) / 1e6 if cumulative else None,
                     "matplotlib_imported": "matplotlib" in out})
    return rows


def fresh_install(repeat, process_figure="all"):
    """``symgran paper <figure> --no-plots`` as a process right after a fresh install, and warm.

    symgran is installed afresh (``pip install --no-deps --target``: the package build compiles its
    C and pip compiles its bytecode, as for a user) into a folder of its own, beside this
    environment's dependencies, with an empty ``SYMGRAN_CACHE``; its first run is timed, then the
    median of ``repeat`` warm runs, in this one benchmark run.  The cache must still be empty
    afterwards: nothing is compiled at first use.
    """
    root = HERE.parent
    with tempfile.TemporaryDirectory() as tmp:
        site, cache, out = Path(tmp) / "site", Path(tmp) / "cache", Path(tmp) / "out"
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site),
                        str(root)], check=True, capture_output=True)
        install_seconds = time.perf_counter() - t
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        env.update(PYTHONPATH=str(site), SYMGRAN_CACHE=str(cache))
        where = subprocess.run([sys.executable, "-c", "import symgran; print(symgran.__file__)"], cwd=tmp, env=env,
                               check=True, capture_output=True, text=True).stdout.strip()
        if not Path(where).is_relative_to(site):
            raise RuntimeError(f"fresh_install: the fresh install is not the one imported ({where})")
        cmd = [sys.executable, "-m", "symgran", "paper", process_figure, "--out", str(out), "--no-plots"]

        def process():
            subprocess.run(cmd, cwd=tmp, env=env, check=True, capture_output=True)
        t = time.perf_counter()
        process()
        first = time.perf_counter() - t
        warm = median_time(process, repeat)
        compiled = sorted(p.name for p in cache.iterdir()) if cache.exists() else []
    return {"figure": f"symgran paper {process_figure} --no-plots (process)", "install_seconds": install_seconds,
            "first_run_seconds": first, "warm_seconds": warm, "first_over_warm": first / warm,
            "compiled_at_first_run": compiled}


# -- 4c: long cyclic paths ----------------------------------------------------------------------------

def _reversal_cycles_toml(cycles, step=0.05):
    return (f'title = "shear reversals"\nsamples = {2 * cycles}\n\n[initial]\nstate = "table5_mirrored"\n\n'
            f'[[step]]\nrepeat = {cycles}\n  [[step.step]]\n  duration = {step}\n  L12 = 0.758618\n'
            f'  [[step.step]]\n  duration = {step}\n  L12 = -0.758618\n')


def long_paths(repeat, process_cycles, step_counts):
    """Shear reversals of 0.05 s as one [[step]] with repeat: ``symgran run`` of ``process_cycles`` cycles
    as a whole process, and the in-process cost per step for each of ``step_counts``."""
    from symgran.paths import parse_path, run_path
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp) / "cycles.toml"
        toml.write_text(_reversal_cycles_toml(process_cycles))
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        cmd = [sys.executable, "-m", "symgran", "run", str(toml), "--out", tmp, "--no-plots"]

        def process():
            subprocess.run(cmd, check=True, capture_output=True, env=env)
        warm_up(process)
        rows.append({"what": f"symgran run, {process_cycles} cycles ({2 * process_cycles} steps), process",
                     "steps": 2 * process_cycles, "seconds": median_time(process, repeat)})
        model = Model("granular")
        for n in step_counts:
            path_text = _reversal_cycles_toml(n // 2)

            def run(path_text=path_text):
                run_path(parse_path(path_text), model=model)
            warm_up(run)
            t = median_time(run, repeat)
            rows.append({"what": f"run_path, {n} steps, in-process", "steps": n, "seconds": t,
                         "ms_per_step": t / n * 1e3})
    return rows


# -- 5, 6: the hand-written implementation at equal accuracy --------------------------------------

def _columns_symgran(traj):
    c = traj.columns
    return np.column_stack([c["p"], c["T12"], c["phi_s"]])


def _columns_handwritten(Y, P):
    out = []
    for y in Y:
        T, p = hw.stress(y[:8], P)
        out.append((p, T[0, 1], y[7]))
    return np.array(out)


def _error(A, ref):
    scale = np.maximum(np.max(np.abs(ref), axis=0), 1e-300)
    return float(np.max(np.max(np.abs(A - ref), axis=0) / scale))


def _symgran_case(model, fig, **tol):
    curves = getattr(paper, fig)(model, **tol)
    if fig == "fig1":
        return {k: _columns_symgran(v) for k, v in curves.items()}
    return {"main": _columns_symgran(next(iter(curves.values())))}


def _handwritten_case(fig, rtol, atol, counter, samples):
    P = hw.TABLE4
    if fig == "fig1":
        out = {}
        for a1 in (0.002, 0.02, 0.2):
            t, Y = hw.fig1(P, samples, rtol, atol, counter, a1=a1)
            out[a1] = (t, Y, dict(P, a1=a1))
        return out
    t, Y = hw.CASES[fig](P, samples, rtol, atol, counter)
    return {"main": (t, Y, dict(P, kappa_c=0.002) if fig == "fig6" else P)}


SAMPLES = {"fig1": 2000, "fig3": 4000, "fig4": 4000, "fig5": 4000, "fig6": 20000}


def _forget_built_steps(model):
    """Drop the step integrators that earlier runs built, so that each timed run builds its own
    (within a run, steps of one structure still share one, as in ``symgran paper all``)."""
    model.built_steps.clear()


def comparison(model, figures, repeat, hw_rtols):
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for fig in figures:
            ref = _symgran_case(model, fig, rtol=REFERENCE_RTOL, atol=1e-14)
            default_err = max(_error(v, ref[k]) for k, v in _symgran_case(model, fig).items())
            for sym_rtol in hw_rtols + [1e-10, 3e-11]:   # symgran too at the loosest tolerance accurate enough
                sym_err = max(_error(v, ref[k]) for k, v in _symgran_case(model, fig, rtol=sym_rtol).items())
                if sym_err <= ACCURACY:
                    break

            def run_symgran(sym_rtol=sym_rtol, graph="auto", m=model):
                _forget_built_steps(m)
                curves = getattr(paper, fig)(m, rtol=sym_rtol, graph=graph)
                paper._write_trajectories(os.path.join(tmp, f"{fig}.csv"), curves, "curve")
            warm_up(run_symgran)
            # symgran's runs take a fraction of a second, so a burst of load on this shared machine
            # moves a median of three; nine cost little (the hand-written run takes seconds)
            # beside the default (CVODES and IDAS on the compiled C), the SX graph that runs without a
            # compiler: what the compiled route gains
            t_sym, t_sym_sx = interleaved_median_times([run_symgran, lambda: run_symgran(graph="sx")], 3 * repeat)
            chosen = None
            for rtol in hw_rtols:               # the loosest tolerance that reaches the accuracy
                counter = hw.Counter(budget=HANDWRITTEN_BUDGET)
                try:
                    res = _handwritten_case(fig, rtol, rtol * 1e-3, counter, SAMPLES[fig])
                except RuntimeError as exc:
                    chosen = {"rtol": rtol, "error": None, "failure": f"rtol {rtol:g}: {exc}"}
                    break                           # a tighter tolerance would only take longer
                err = max(_error(_columns_handwritten(Y, P), ref[k]) for k, (t, Y, P) in res.items())
                chosen = {"rtol": rtol, "error": err, "calls": counter.calls}
                if err <= ACCURACY:
                    break
            row = {"figure": fig, "symgran_seconds": t_sym, "symgran_sx_seconds": t_sym_sx,
                   "symgran_error": sym_err, "symgran_rtol": sym_rtol,
                   "symgran_default_tolerance_error": default_err}
            if chosen and chosen.get("error") is not None:
                rtol = chosen["rtol"]

                def run_hw():
                    counter = hw.Counter()
                    res = _handwritten_case(fig, rtol, rtol * 1e-3, counter, SAMPLES[fig])
                    for k, (t, Y, P) in res.items():
                        hw.write_csv(os.path.join(tmp, f"hw_{fig}_{k}.csv"), t, Y, P)
                    return counter.calls
                t_hw = median_time(run_hw, repeat)
                x, L = sample_inputs(model, 1)
                t_call = median_time(lambda: hw.rates(x[0], L[0].reshape(3, 3), hw.TABLE4), repeat, 500)
                row.update({"handwritten_seconds": t_hw, "handwritten_error": chosen["error"],
                            "handwritten_rtol": rtol, "handwritten_rhs_calls": chosen["calls"],
                            "handwritten_us_per_rhs": t_call * 1e6, "ratio": t_hw / t_sym,
                            "equal_accuracy": bool(chosen["error"] <= ACCURACY and sym_err <= ACCURACY)})
            else:
                row.update({"handwritten_failure": chosen.get("failure") if chosen else "not run"})
            rows.append(row)
            print(f"  {fig}: symgran {row['symgran_seconds']:.3g} s, hand-written "
                  f"{row.get('handwritten_seconds', float('nan')):.3g} s", file=sys.stderr, flush=True)
    ok = [r for r in rows if "ratio" in r]
    if ok:
        rows.append({"figure": "together", "symgran_seconds": sum(r["symgran_seconds"] for r in ok),
                     "symgran_sx_seconds": sum(r["symgran_sx_seconds"] for r in ok),
                     "handwritten_seconds": sum(r["handwritten_seconds"] for r in ok),
                     "ratio": sum(r["handwritten_seconds"] for r in ok) / sum(r["symgran_seconds"] for r in ok),
                     "equal_accuracy": all(r["equal_accuracy"] for r in ok)})
    return rows


# -- the table ------------------------------------------------------------------------------------

def _fmt(v, spec=".3g"):
    return "-" if v is None else format(v, spec)


def print_table(results):
    results = {"evaluations": [], "implicit_step": [], "end_to_end": [], "fresh_install": [], "long_paths": [],
               "comparison": [], **results}
    print(f"machine: {results['machine']}")
    print("\n1. one material point, per evaluation [us]")
    print(f"{'':10s} {'numpy':>10s} {'casadi SX':>10s} {'CasADi C':>10s} {'gen. C':>10s}")
    for r in results["evaluations"]:
        if r["N"] == 1:
            print(f"{r['what']:10s} {_fmt(r['numpy_us']):>10s} {_fmt(r['casadi_sx_us']):>10s} "
                  f"{_fmt(r['compiled_us']):>10s} {_fmt(r.get('generated_c_us')):>10s}")
    print("\n2. batches [ns per point]  (CasADi C: Function.map of CasADi's C; gen. C: symgran's C printer, "
          "whose rhs_dfdx also writes df/dL; out=: into reused output arrays)")
    print(f"{'':10s} {'N':>8s} {'numpy':>10s} {'casadi SX':>10s} {'CasADi C':>10s} {'threads':>10s} "
          f"{'gen. C':>10s} {'gen. C out=':>11s} {'threads':>10s}")
    for r in results["evaluations"]:
        if r["N"] > 1:
            print(f"{r['what']:10s} {r['N']:8d} {_fmt(r['numpy_ns_per_point']):>10s} "
                  f"{_fmt(r['casadi_sx_ns_per_point']):>10s} {_fmt(r['compiled_ns_per_point']):>10s} "
                  f"{_fmt(r.get('compiled_threads_ns_per_point')):>10s} "
                  f"{_fmt(r.get('generated_c_ns_per_point')):>10s} "
                  f"{_fmt(r.get('generated_c_reused_ns_per_point')):>11s} "
                  f"{_fmt(r.get('generated_c_threads_ns_per_point')):>10s}")
    print("\n3. implicit step with tangent [us per point]  (numpy algorithm; fused C step, 1 thread and all cores)")
    print(f"{'':12s} {'numpy':>8s} {'fused C':>8s} {'threads':>8s} {'|dx| C-numpy':>13s}")
    for r in results["implicit_step"]:
        print(f"N = {r['N']:8d} {_fmt(r['us_per_point']):>8s} {_fmt(r.get('fused_c_us_per_point')):>8s} "
              f"{_fmt(r.get('fused_c_threads_us_per_point')):>8s} {_fmt(r.get('fused_c_max_state_difference')):>13s}"
              f"  (converged {r['converged_fraction']:.3f})")
    print("\n4. end to end [s]")
    for r in results["end_to_end"]:
        jobs = f"{r['jobs']} process{'es' if r['jobs'] > 1 else ''}" if "jobs" in r else ""
        print(f"{r['figure']:32s} {'plots' if r['plots'] else 'no plots':9s} {_fmt(r['seconds']):>8s}  {jobs}")
    for r in results.get("fresh_install", []):
        print(f"\n4b. after a fresh install ({_fmt(r['install_seconds'])} s to install): {r['figure']} first run "
              f"{_fmt(r['first_run_seconds'])} s, warm {_fmt(r['warm_seconds'])} s, first/warm "
              f"{_fmt(r['first_over_warm'])}; compiled at first run: {', '.join(r['compiled_at_first_run']) or 'nothing'}")
    if results.get("long_paths"):
        print("\n4c. long cyclic paths (shear reversals of 0.05 s, one [[step]] with repeat)")
        for r in results["long_paths"]:
            per = f"  {_fmt(r['ms_per_step'])} ms per step" if "ms_per_step" in r else ""
            print(f"{r['what']:55s} {_fmt(r['seconds']):>8s} s{per}")
    print(f"\n5-6. hand-written (3x3 numpy, Radau, FD Jacobian) at equal accuracy ({ACCURACY:g} in p, T12, phi_s)")
    print("   (symgran s: CVODES/IDAS on the compiled C, as by default; SX s: the same on the SX graph)")
    print(f"{'':9s} {'symgran s':>10s} {'SX s':>7s} {'error':>9s} {'rtol':>7s} "
          f"{'hand s':>9s} {'error':>9s} {'rtol':>7s} {'calls':>7s} {'us/call':>8s} {'ratio':>7s}")
    for r in results["comparison"]:
        times = f"{r['figure']:9s} {_fmt(r['symgran_seconds']):>10s} {_fmt(r.get('symgran_sx_seconds')):>7s} "
        if "handwritten_failure" in r:
            print(times + f"{_fmt(r['symgran_error']):>9s}  "
                  f"hand-written failed: {r['handwritten_failure'][:60]}")
            continue
        print(times +
              f"{_fmt(r.get('symgran_error')):>9s} "
              f"{_fmt(r.get('symgran_rtol'), '.0e'):>7s} {_fmt(r['handwritten_seconds']):>9s} {_fmt(r.get('handwritten_error')):>9s} "
              f"{_fmt(r.get('handwritten_rtol'), '.0e'):>7s} {_fmt(r.get('handwritten_rhs_calls'), 'd'):>7s} "
              f"{_fmt(r.get('handwritten_us_per_rhs')):>8s} {_fmt(r['ratio']):>7s}"
              + ("" if r["equal_accuracy"] else "  (not at equal accuracy)"))
    if results.get("compiled_note"):
        print(f"\nnote: {results['compiled_note']}")


def plot_costs(results, png):
    """Cost per point against N, log-log, for docs/performance.md."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [r for r in results.get("evaluations", []) if r["N"] > 1]
    if not rows:
        return None
    f, ax = plt.subplots(figsize=(6, 4))
    for what, style in (("rhs", "-"), ("rhs_dfdx", "--")):
        sel = [r for r in rows if r["what"] == what]
        N = [r["N"] for r in sel]
        for key, label in (("numpy_ns_per_point", "numpy"), ("casadi_sx_ns_per_point", "CasADi SX"),
                           ("compiled_ns_per_point", "CasADi C"),
                           ("compiled_threads_ns_per_point", "CasADi C, threads"),
                           ("generated_c_ns_per_point", "generated C"),
                           ("generated_c_threads_ns_per_point", "generated C, threads")):
            vals = [r.get(key) for r in sel]
            if all(v is not None for v in vals):
                ax.loglog(N, vals, style, marker="o", label=f"{what}: {label}")
    steps = results.get("implicit_step", [])
    for key, label in (("us_per_point", "implicit step + tangent: numpy"),
                       ("fused_c_us_per_point", "implicit step + tangent: fused C")):
        if steps and all(r.get(key) is not None for r in steps):
            ax.loglog([r["N"] for r in steps], [r[key] * 1e3 for r in steps], ":", marker="s", label=label)
    ax.set(xlabel="batch size N", ylabel="ns per point", title=results["machine"][:60])
    ax.legend(fontsize=7)
    f.tight_layout()
    f.savefig(png, dpi=110)
    plt.close(f)
    return png


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes, one repetition (asserts nothing)")
    ap.add_argument("--out", default=str(HERE / "results.json"))
    ap.add_argument("--only", help="comma-separated sections: evaluations, implicit_step, end_to_end, fresh_install, long_paths, "
                         "comparison")
    ap.add_argument("--figures", help="comma-separated paper figures for the comparison (default: all)")
    ap.add_argument("--markdown", action="store_true",
                    help="only render the results file (--out) into the Latest results of --doc, and print it")
    ap.add_argument("--doc", default=str(HERE.parent / "docs" / "performance.md"))
    args = ap.parse_args(argv)
    if args.markdown:
        doc = report.write(json.loads(Path(args.out).read_text()), Path(args.doc))
        print(report.render(json.loads(Path(args.out).read_text())))
        print(f"wrote {doc}")
        return 0
    model = Model("granular")
    if args.quick:
        sizes, step_sizes, repeat, figures, hw_rtols = [100], [20], 1, ["fig3"], [1e-6]
        e2e_figures, process_figure = ["fig2", "fig3"], "fig2"
        long_sizes = (20, [10, 100])
    else:
        sizes, step_sizes, repeat = [10 ** 3, 10 ** 4, 10 ** 5, 10 ** 6], [10 ** 3, 10 ** 4, 10 ** 5], 3
        figures, hw_rtols = ["fig1", "fig3", "fig4", "fig5", "fig6"], [1e-6, 1e-7, 1e-8, 1e-9]
        e2e_figures, process_figure = ["fig1", "fig2", "fig3", "fig4", "fig5", "fig6"], "all"
        long_sizes = (1000, [100, 1000, 10000])
    if args.figures:
        figures = args.figures.split(",")
    results = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                          f"Python {platform.python_version()}, casadi {ca.__version__}, numpy {np.__version__}",
               "quick": args.quick}
    sections = [("evaluations", lambda: evaluation_costs(model, sizes, repeat)),
                ("implicit_step", lambda: implicit_step_costs(model, step_sizes, repeat)),
                ("end_to_end", lambda: end_to_end(repeat, e2e_figures, process_figure)),
                ("fresh_install", lambda: [fresh_install(max(repeat, 5), process_figure)]),
                ("long_paths", lambda: long_paths(repeat, *long_sizes)),
                ("comparison", lambda: comparison(model, figures, repeat, hw_rtols))]
    only = set(args.only.split(",")) if args.only else None
    if only and Path(args.out).exists():          # a partial run updates the sections it ran
        results = {**json.loads(Path(args.out).read_text()), **results}
    for name, run in sections:
        if only and name not in only:
            continue
        t = time.perf_counter()
        value = run()
        if name == "evaluations":
            results["evaluations"], results["compiled_note"] = value
        else:
            results[name] = value
        print(f"[{name}: {time.perf_counter() - t:.0f} s]", file=sys.stderr, flush=True)
        Path(args.out).write_text(json.dumps(results, indent=2, default=float))   # keep what is done
    print_table(results)
    print(f"\nwrote {args.out}")
    if not args.quick:
        png = plot_costs(results, HERE / "cost_per_point.png")
        if png:
            print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
