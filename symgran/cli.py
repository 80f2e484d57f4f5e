"""The ``symgran`` command line."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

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


def _calibrate(args) -> int:
    from .calibrate import calibrate
    from .runtime import Model
    result = calibrate(Model(args.model))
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
    from .drivers import PathError
    from .examples.paper import FIGURES, run_figure
    from .runtime import Model
    figs = list(FIGURES) if args.figure == "all" else [args.figure]
    model = None
    for fig in figs:
        try:
            model = Model(args.model) if model is None else model      # one for all figures
            _, written = run_figure(fig, args.out, args.model, plots=not args.no_plots, model=model)
        except ValueError as exc:
            print(f"symgran paper: error: {exc}", file=sys.stderr)
            return 2
        except PathError as exc:
            return _report_failure("paper", fig, exc, Path(args.out) / f"{fig}.csv")
        for path in written:
            print(f"wrote {path}")
    return 0


def _report_failure(command, what, exc, csv_path) -> int:
    """A failed run: say when and in which state, write the history computed so far; exit code 1."""
    print(f"symgran {command}: {what} failed: {exc}", file=sys.stderr)
    if exc.partial is not None:
        csv_path.parent.mkdir(parents=True, exist_ok=True)
        exc.partial.write_csv(csv_path)
        print(f"wrote the history computed so far to {csv_path}", file=sys.stderr)
    return 1


def _run(args) -> int:
    from pathlib import Path as FsPath
    from .drivers import PathError
    from .paths import PathSpecError, read_path, run_path
    out = FsPath(args.out)
    stem = FsPath(args.path).stem
    try:
        path = read_path(args.path)
        result = run_path(path, engine=args.engine)
    except PathSpecError as exc:
        print(f"symgran run: error: {exc}", file=sys.stderr)
        return 2
    except PathError as exc:
        return _report_failure("run", args.path, exc, out / f"{stem}.csv")
    out.mkdir(parents=True, exist_ok=True)
    traj = result.trajectory
    traj.write_csv(out / f"{stem}.csv")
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


def _cache(args) -> int:
    """The compiled-library cache: where it is and what it holds, or empty it."""
    import shutil

    from .codegen.compile import cache_dir
    root = cache_dir()
    entries = sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    if args.clear:
        for p in entries:
            shutil.rmtree(p)
        print(f"removed {len(entries)} compiled librar{'y' if len(entries) == 1 else 'ies'} from {root}")
        return 0
    total = 0
    print(f"compiled-library cache: {root} (set SYMGRAN_CACHE to move it)")
    for p in entries:
        size = sum(f.stat().st_size for f in p.iterdir() if f.is_file())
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
    c.add_argument("--model", default="granular")
    c.set_defaults(func=_calibrate)
    v = sub.add_parser("verify", help="prove D >= 0, unimodularity, hyperelastic reduction; check generated code")
    v.add_argument("model", nargs="?", default="granular")
    v.add_argument("--json", action="store_true")
    v.add_argument("--derivations", help="folder of derivation files (default: the project's derivations/)")
    v.add_argument("--generated", help="folder of generated code (default: the project's generated/)")
    v.add_argument("--samples", type=int, default=100_000, help="falsification samples (default 100000)")
    v.set_defaults(func=_verify)
    pp = sub.add_parser("paper", help="the paper's examples (Figs. 1-6): CSV and PNG")
    pp.add_argument("figure", help="fig1 ... fig6 or all")
    pp.add_argument("--out", default="out", help="output folder (default: out)")
    pp.add_argument("--model", default="granular")
    pp.add_argument("--no-plots", action="store_true")
    pp.set_defaults(func=_paper)
    r = sub.add_parser("run", help="run a load path written in TOML (README: Load paths): CSV and PNG")
    r.add_argument("path", help="the TOML file")
    r.add_argument("--engine", default=None, choices=("casadi", "implicit"),
                   help="casadi: CVODES for strain-rate steps, IDAS for held stresses (the default); implicit: "
                   "fixed substeps of the material-point update, first order")
    r.add_argument("--out", default="out", help="output folder (default: out)")
    r.add_argument("--no-plots", action="store_true")
    r.set_defaults(func=_run)
    k = sub.add_parser("cache", help="list (or --clear) the compiled C libraries cached by source hash")
    k.add_argument("--clear", action="store_true", help="remove every cached library (rebuilt on demand)")
    k.set_defaults(func=_cache)
    args = parser.parse_args(argv)
    return args.func(args)
