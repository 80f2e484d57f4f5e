"""The ``symgran`` command line."""
from __future__ import annotations

import argparse
import gc
import json
import os
import sys
from pathlib import Path

from derivations import DEFAULT_MODEL

__all__ = ["main"]


def _generate(args) -> int:
    # Deterministic output needs a fixed hash seed in the generating process.
    if os.environ.get("PYTHONHASHSEED") != "0":
        env = dict(os.environ, PYTHONHASHSEED="0")
        os.execve(sys.executable, [sys.executable, "-m", "symgran", *sys.argv[1:]], env)
    from .codegen.generate import (GenerateError, check_models, default_derivations_dir, default_generated_dir,
                                   write_models)
    from .symbolic.loader import DerivationError
    derivations = Path(args.derivations) if args.derivations else default_derivations_dir()
    out = Path(args.out) if args.out else default_generated_dir()
    command = "symgran generate"  # the same for one model or all, so files do not depend on how they were made
    try:
        if args.check:
            problems = check_models(derivations, out, args.models, command)
            for p in problems:
                print(f"symgran generate --check: {p}", file=sys.stderr)
            if problems:
                print("run `symgran generate` to regenerate", file=sys.stderr)
                return 1
            print(f"generated code in {out} is up to date")
            return 0
        for path in write_models(derivations, out, args.models, command):
            print(f"wrote {path}")
        return 0
    except (GenerateError, DerivationError) as exc:
        print(f"symgran generate: error: {exc}", file=sys.stderr)
        print(f"nothing was written to {out}", file=sys.stderr)
        return 2


def _output_folder(command, out) -> Path | None:
    """``--out``, created now, before any work: None (said on stderr) when it cannot hold the results."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        print(f"symgran {command}: error: --out {out}: is a file, not a folder", file=sys.stderr)
        return None
    except OSError as exc:
        print(f"symgran {command}: error: --out {out}: cannot create the folder: {exc.strerror}", file=sys.stderr)
        return None
    if not os.access(out, os.W_OK | os.X_OK):
        print(f"symgran {command}: error: --out {out}: the folder is not writable", file=sys.stderr)
        return None
    return out


def _read_with_folder(command, reader, filename, out):
    """(what ``reader`` reads from ``filename``, the ``--out`` folder), or (None, None) said on stderr."""
    from .runtime.validate import InvalidInputError
    try:
        spec = reader(filename)
    except InvalidInputError as exc:
        print(f"symgran {command}: error: {exc}", file=sys.stderr)
        return None, None
    folder = _output_folder(command, out)
    return (spec, folder) if folder is not None else (None, None)


def _calibrate(args) -> int:
    from .calibrate import calibrate
    from .runtime import Model
    from .runtime.validate import InvalidInputError
    try:
        model = Model(args.model)
    except InvalidInputError as exc:
        print(f"symgran calibrate: error: --model {args.model}: {exc}", file=sys.stderr)
        return 2
    result = calibrate(model)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for key, value in result.items():
        if isinstance(value, dict):
            print(f"{key}:")
            for k, v in value.items():
                print(f"    {k:16s} {v: .9g}")
        else:
            print(f"{key:20s} {value: .9g}")
    return 0


def _verify(args) -> int:
    from .symbolic.loader import DerivationError
    from .verify import FAIL, NOT_PROVED, format_report, verify
    if args.samples < 1:
        print(f"symgran verify: error: --samples {args.samples}: must be an integer >= 1", file=sys.stderr)
        return 2
    try:
        results = verify(args.model, args.derivations, args.generated, samples=args.samples)
    except DerivationError as exc:
        print(f"symgran verify: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"model": args.model, "checks": [r.to_dict() for r in results]}, indent=2, default=float))
    else:
        print(format_report(args.model, results))
    return 1 if any(r.status in (FAIL, NOT_PROVED) for r in results) else 0


def _paper(args) -> int:
    from .examples.paper import FIGURE_SECONDS, FIGURES, load_shared
    from .runtime import Model
    from .runtime.forked import WorkerError, available_cores, run_shared
    if args.figure != "all" and args.figure not in FIGURES:
        print(f"symgran paper: error: {args.figure}: not available; available: {', '.join(FIGURES)}", file=sys.stderr)
        return 2
    if args.jobs is not None and args.jobs < 1:
        print(f"symgran paper: error: --jobs {args.jobs}: must be >= 1", file=sys.stderr)
        return 2
    figs = list(FIGURES) if args.figure == "all" else [args.figure]
    plots = not args.no_plots
    if _output_folder("paper", args.out) is None:
        return 2
    try:
        model = Model(args.model)           # one for all figures, loaded before the workers fork
    except ValueError as exc:
        print(f"symgran paper: error: {exc}", file=sys.stderr)
        return 2
    load_shared(model)
    # what is loaded now lives until the process ends: out of the collector's sight (CPython's
    # gc.freeze, meant for this, before a fork), the workers' collections and the exit skip it,
    # 0.04 s of the 0.5 s process
    gc.freeze()
    cost = {f: s + (p if plots else 0.0) for f, (s, p) in FIGURE_SECONDS.items()}
    try:
        reports = run_shared(figs, lambda fig: _paper_figure(fig, args.out, model, plots),
                             args.jobs or available_cores(), cost)
    except WorkerError as exc:
        reports = exc.results
        print(f"symgran paper: {exc}", file=sys.stderr)
    for report in reports:
        if report is not None:
            print("\n".join(report["out"]), end="\n" if report["out"] else "")
            print("\n".join(report["err"]), end="\n" if report["err"] else "", file=sys.stderr)
    return max(1 if r is None else r["code"] for r in reports)


def _paper_figure(fig, out, model, plots) -> dict:
    """Run one figure: its exit code (0 written, 1 failed, history kept) and the lines to print."""
    from .drivers import PathError
    from .examples.paper import run_figure
    try:
        _, written = run_figure(fig, out, plots=plots, model=model)
    except PathError as exc:
        return {"code": 1, "out": [], "err": _failure_lines("paper", fig, exc, Path(out) / f"{fig}.partial.csv")}
    _forget_partial(Path(out) / f"{fig}.partial.csv")
    return {"code": 0, "out": [f"wrote {path}" for path in written], "err": []}


def _forget_partial(partial: Path):
    """A complete run replaces the history a failed one left: no stale NAME.partial.csv beside NAME.csv."""
    if partial.exists():
        partial.unlink()


def _failure_lines(command, what, exc, csv_path) -> list[str]:
    """A failed run: say when and in which state, write the history computed so far to
    ``NAME.partial.csv`` (an earlier complete NAME.csv stays as it was)."""
    lines = [f"symgran {command}: {what} failed: {exc}"]
    if exc.partial is not None:
        csv_path.parent.mkdir(parents=True, exist_ok=True)
        exc.partial.write_csv(csv_path)
        lines.append(f"wrote the history computed so far ({len(exc.partial.t)} rows, to t = "
                     f"{float(exc.partial.t[-1])!r} s) to {csv_path}")
    return lines


def _report_failure(command, what, exc, csv_path) -> int:
    """``_failure_lines`` on stderr; exit code 1."""
    for line in _failure_lines(command, what, exc, csv_path):
        print(line, file=sys.stderr)
    return 1


def _run(args) -> int:
    from pathlib import Path as FsPath
    from .drivers import PathError
    from .paths import PathSpecError, read_path, run_path
    stem = FsPath(args.path).stem
    path, out = _read_with_folder("run", read_path, args.path, args.out)
    if path is None:
        return 2
    model = None
    if args.generated:
        from .runtime import InvalidInputError, Model
        try:
            model = Model(path.model, directory=args.generated)
        except InvalidInputError as exc:
            print(f"symgran run: error: {args.path}: model {path.model!r}: {exc}", file=sys.stderr)
            return 2
    if path.layer is not None:
        return _run_layer(args, path, out, stem, model)
    try:
        result = run_path(path, engine=args.engine, model=model)
    except PathSpecError as exc:
        print(f"symgran run: error: {exc}", file=sys.stderr)
        return 2
    except PathError as exc:
        return _report_failure("run", args.path, exc, out / f"{stem}.partial.csv")
    traj = result.trajectory
    traj.write_csv(out / f"{stem}.csv")
    _forget_partial(out / f"{stem}.partial.csv")
    print(f"wrote {out / (stem + '.csv')}")
    if not args.no_plots:
        from .paths.plot import plot_trajectory
        plot_trajectory(traj, out / f"{stem}.png", path.title or stem)
        print(f"wrote {out / (stem + '.png')}")
    for note in result.notes:
        print(f"note: {note}", file=sys.stderr)
    worst = traj.worst()
    print("checks: " + ", ".join(f"{k} = {v:.3g}" for k, v in worst.items()))
    return 0


def _run_layer(args, path, out, stem, model) -> int:
    """A path with [layer]: NAME.csv (the series), NAME_profiles.csv and, unless --no-plots, NAME.png."""
    from .paths import PathSpecError, run_layer_path
    from .structures import LayerError, LayerRunError
    if args.engine not in (None, "casadi"):
        print(f"symgran run: error: {args.path}: a layer runs on engine casadi only", file=sys.stderr)
        return 2
    files = {"series": out / f"{stem}.csv", "profiles": out / f"{stem}_profiles.csv"}
    partial = {k: f.with_name(f.stem + ".partial.csv") for k, f in files.items()}
    try:
        result = run_layer_path(path, model=model)
    except (PathSpecError, LayerError) as exc:
        print(f"symgran run: error: {exc}", file=sys.stderr)
        return 2
    except LayerRunError as exc:
        print(f"symgran run: {args.path} failed: {exc}", file=sys.stderr)
        out.mkdir(parents=True, exist_ok=True)
        exc.partial.write_series(partial["series"])
        exc.partial.write_profiles(partial["profiles"])
        print(f"wrote what was computed before the failure (to t = {float(exc.partial.series['t'][-1])!r} s) to "
              f"{partial['series']} and {partial['profiles']}", file=sys.stderr)
        return 1
    result.write_series(files["series"])
    result.write_profiles(files["profiles"])
    for kind in files:
        _forget_partial(partial[kind])
        print(f"wrote {files[kind]}")
    if not args.no_plots:
        from .paths.layer_path import steady_of
        from .structures.layer_plot import plot_layer
        try:
            steady = steady_of(path, result, model)
        except ValueError as exc:
            steady = None
            print(f"note: the figure has no steady flow beside the profiles: {exc}", file=sys.stderr)
        plot_layer(result, out / f"{stem}.png", path.title or stem, steady)
        print(f"wrote {out / (stem + '.png')}")
    s = result.series
    print(f"checks: energy_residual = {float(abs(s['energy_residual']).max()):.3g} J/m^2 "
          f"(of work {float(abs(s['work']).max()):.3g}, dissipated {float(s['dissipated'][-1]):.3g})")
    return 0


def _sweep(args) -> int:
    """A load path over a grid of constants: DIR/sweep.csv, one row per point (docs/sweeps.md)."""
    from .runtime.validate import InvalidInputError
    from .sweeps import read_sweep, run_sweep
    from .sweeps.schedulers import DaskMissing
    if args.workers is not None and args.workers < 1:
        print(f"symgran sweep: error: --workers {args.workers}: must be an integer >= 1", file=sys.stderr)
        return 2
    sweep, out = _read_with_folder("sweep", read_sweep, args.sweep, args.out)
    if sweep is None:
        return 2
    try:
        summary = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                            plots=not args.no_plots)
    except (InvalidInputError, DaskMissing) as exc:
        print(f"symgran sweep: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {summary.csv}: {summary.points} points ({summary.ran} run now), {summary.failed} failed")
    if summary.sobol is not None:
        print(f"wrote {summary.sobol}" + ("" if args.no_plots else f" and {summary.sobol.with_suffix('.png')}"))
    if summary.note:                    # a Sobol' design without its indices: the sweep is not what was asked
        print(f"symgran sweep: {summary.note}", file=sys.stderr)
        return 1
    return 0


def _fit(args) -> int:
    """Constants fitted to measured curves and targets: DIR/fit.json and DIR/fit_NAME.png (docs/fitting.md)."""
    import numpy as np

    from .fitting import read_fit, run_fit, write
    from .fitting.residuals import FitError
    from .runtime.validate import InvalidInputError
    fit, out = _read_with_folder("fit", read_fit, args.fit, args.out)
    if fit is None:
        return 2
    try:
        result = run_fit(fit)
    except InvalidInputError as exc:
        print(f"symgran fit: error: {exc}", file=sys.stderr)
        return 2
    except FitError as exc:
        print(f"symgran fit: {args.fit}: a run of the fit failed {exc}", file=sys.stderr)
        return 1
    for path in write(fit, result, out, plots=not args.no_plots):
        print(f"wrote {path}")
    for name, value, err in zip(result.names, result.parameters, result.std_errors):
        print(f"  {name} = {value:.6g} +- {err:.2g}" if np.isfinite(err) else
              f"  {name} = {value:.6g} (not determined)" if np.isinf(err) else
              f"  {name} = {value:.6g} (no standard error: no more data than constants)")
    for combination in result.undetermined:
        print(f"  the data do not determine {combination}")
    return 0 if result.success else 1


def _cache(args) -> int:
    """The compiled-library cache: where it is and what it holds, or empty it."""
    import shutil

    from .runtime.compile import cache_dir
    root = cache_dir()
    try:
        entries = sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    except OSError as exc:
        print(f"symgran cache: cannot read the compiled-library cache {root}: {exc.strerror}", file=sys.stderr)
        return 1
    if args.clear:
        removed = 0
        for p in entries:
            try:
                shutil.rmtree(p)
            except OSError as exc:          # a folder the user may not write: say so, remove what can be
                print(f"symgran cache: cannot remove {exc.filename or p}: {exc.strerror}; {removed} of "
                      f"{len(entries)} entries removed (the cache must be writable to be cleared)", file=sys.stderr)
                return 1
            removed += 1
        print(f"removed {removed} compiled librar{'y' if removed == 1 else 'ies'} from {root}")
        return 0
    total = 0
    print(f"compiled-library cache: {root} (set SYMGRAN_CACHE to move it)")
    for p in entries:
        try:
            size = sum(f.stat().st_size for f in p.iterdir() if f.is_file())
        except OSError as exc:
            print(f"  {p.name:48s} unreadable ({exc.strerror})")
            continue
        total += size
        print(f"  {p.name:48s} {size / 1e6:8.2f} MB")
    print(f"{len(entries)} entr{'y' if len(entries) == 1 else 'ies'}, {total / 1e6:.2f} MB; every entry is rebuilt "
          f"on demand, so `symgran cache --clear` is always safe")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="symgran", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="emit numpy, CasADi and C code from derivations/")
    g.add_argument("models", nargs="*", help="models to generate (default: every derivation file)")
    g.add_argument("--check", action="store_true", help="exit 1 and name stale files instead of writing")
    g.add_argument("--derivations", help="folder of derivation files (default: the project's derivations/)")
    g.add_argument("--out", help="output folder (default: the project's generated/)")
    g.set_defaults(func=_generate)
    c = sub.add_parser("calibrate", help="the paper's calibration numbers (Tables 4, 5) from generated code")
    c.add_argument("--json", action="store_true")
    c.add_argument("--model", default=DEFAULT_MODEL)
    c.set_defaults(func=_calibrate)
    v = sub.add_parser("verify", help="prove D >= 0, unimodularity, hyperelastic reduction; check generated code")
    v.add_argument("model", nargs="?", default=DEFAULT_MODEL)
    v.add_argument("--json", action="store_true")
    v.add_argument("--derivations", help="folder of derivation files (default: the project's derivations/)")
    v.add_argument("--generated", help="folder of generated code (default: the project's generated/)")
    v.add_argument("--samples", type=int, default=100_000, help="falsification samples (default 100000)")
    v.set_defaults(func=_verify)
    pp = sub.add_parser("paper", help="the paper's examples (Figs. 1-6): CSV and PNG")
    pp.add_argument("figure", help="fig1 ... fig6 or all")
    pp.add_argument("--out", default="out", help="output folder (default: out)")
    pp.add_argument("--model", default=DEFAULT_MODEL)
    pp.add_argument("--no-plots", action="store_true")
    pp.add_argument("--jobs", type=int, default=None,
                    help="processes that share the figures (default: the cores available; forked on Linux only, "
                    "elsewhere one)")
    pp.set_defaults(func=_paper)
    r = sub.add_parser("run", help="run a load path written in TOML (docs/load-paths.md): CSV and PNG")
    r.add_argument("path", help="the TOML file")
    r.add_argument("--engine", default=None, choices=("casadi", "implicit"),
                   help="casadi: CVODES for strain-rate steps, IDAS for held stresses (the default); implicit: "
                   "fixed substeps of the material-point update, first order")
    r.add_argument("--out", default="out", help="output folder (default: out)")
    r.add_argument("--generated", help="folder of the path's generated model (default: the project's generated/)")
    r.add_argument("--no-plots", action="store_true")
    r.set_defaults(func=_run)
    w = sub.add_parser("sweep", help="a load path over a grid of constants, on Dask (docs/sweeps.md): sweep.csv")
    w.add_argument("sweep", help="the sweep's TOML file")
    w.add_argument("--out", default="out", help="output folder (default: out)")
    w.add_argument("--scheduler", default="local",
                   help="local (a Dask cluster of worker processes, the default), sync (in this process), or a "
                   "running scheduler's address, tcp://host:8786")
    w.add_argument("--workers", type=int, default=None, help="worker processes of --scheduler local (default: cores)")
    w.add_argument("--resume", action="store_true", help="keep the rows of an interrupted sweep; run only the rest")
    w.add_argument("--no-plots", action="store_true", help="no sobol.png for a Sobol' design")
    w.set_defaults(func=_sweep)
    f = sub.add_parser("fit", help="fit constants to measured curves and targets (docs/fitting.md): fit.json")
    f.add_argument("fit", help="the fit's TOML file")
    f.add_argument("--out", default="out", help="output folder (default: out)")
    f.add_argument("--no-plots", action="store_true")
    f.set_defaults(func=_fit)
    k = sub.add_parser("cache", help="list (or --clear) the compiled C libraries cached by source hash")
    k.add_argument("--clear", action="store_true", help="remove every cached library (rebuilt on demand)")
    k.set_defaults(func=_cache)
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()              # here, so that a closed pipe is met inside the try
        return code
    except BrokenPipeError:          # `symgran calibrate | head`: the reader left; say nothing more
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:        # every worker is ended (runtime.forked); files are whole or absent
        print(f"symgran {args.command}: interrupted", file=sys.stderr)
        return 130
