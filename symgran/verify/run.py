"""``symgran verify``: run every check on one model and report."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..codegen.generate import check_models, default_derivations_dir, default_generated_dir
from ..runtime.model import Model, load_generated_module
from ..runtime.validate import InvalidInputError
from ..symbolic.loader import load_model_spec
from .numerical import check_backends, check_c_library, check_determinant_rate, check_falsification, check_jacobians
from .precise import HighPrecisionDissipation
from .result import FAIL, NOT_PROVED, PASS, CheckResult
from .singular import check_singular_points
from .symbolic import check_dissipation_certificate, check_hyperelastic_reduction, check_lemmas, check_unimodularity

__all__ = ["verify", "format_report"]


def _derivations_of(model, generated: Path) -> Path:
    """The folder of a model's derivation file, as its generated metadata records it (relative to
    the generated folder), else the project's derivations/."""
    from ..symbolic.loader import DerivationError
    if generated == default_generated_dir():
        return default_derivations_dir()
    try:
        recorded = load_generated_module(model, "numpy", generated).DERIVATION
    except (InvalidInputError, AttributeError) as exc:
        raise DerivationError(f"no generated model {model!r} in {generated} to verify ({exc}); run `symgran "
                              f"generate {model} --derivations DIR --out {generated}`") from None
    path = (generated / recorded).resolve()
    if not path.exists():
        raise DerivationError(f"{generated}: the derivation of {model!r} was generated from {path}, which no longer "
                              f"exists; give --derivations DIR")
    return path.parent


def verify(model, derivations=None, generated=None, samples=100_000, seed=0):
    """Every check on the model named ``model`` (its derivation file and generated code); a list of
    CheckResult.  What each check samples or proves is read from the model's own declarations."""
    generated = Path(generated) if generated else default_generated_dir()
    derivations = Path(derivations) if derivations else _derivations_of(model, generated)
    spec = load_model_spec(derivations / f"{model}.py")
    results = []
    t0 = time.perf_counter()
    stale = check_models(derivations, generated, [model])
    results.append(CheckResult("generated code matches derivation", "consistency", FAIL if stale else PASS,
                               where="; ".join(stale), seconds=time.perf_counter() - t0))
    results.append(check_lemmas())
    results.append(check_unimodularity(spec))
    results.append(check_hyperelastic_reduction(spec))
    results.append(check_dissipation_certificate(spec))
    m = Model(model, directory=None if generated == default_generated_dir() else generated)
    P = np.array(m.numpy.PARAMETER_DEFAULTS)
    results.append(check_falsification(m.numpy, P, n=samples, seed=seed,
                                       high_precision=HighPrecisionDissipation(spec)))
    results.append(check_determinant_rate(m.numpy, P, seed=seed + 1))
    results.append(check_jacobians(m.numpy, P, seed=seed + 2))
    from ..runtime.compile import CompileError
    try:
        c_library = m.c_library()
    except CompileError as exc:
        c_library = exc
    results.append(check_singular_points(m.numpy, P, c_library))
    results.append(check_backends(m.numpy, m.casadi_functions(), P, seed=seed + 3))
    results.append(check_c_library(m.numpy, c_library, P, seed=seed + 4))
    return results


def format_report(model, results) -> str:
    rows = [f"symgran verify {model}", f"{'check':36s} {'kind':12s} {'status':11s} {'worst':>11s} {'seconds':>8s}"]
    for r in results:
        worst = "" if r.worst is None else f"{r.worst:.3g}"
        rows.append(f"{r.name:36s} {r.kind:12s} {r.status:11s} {worst:>11s} {r.seconds:8.2f}")
        if r.where:
            rows.append(f"    where: {r.where}")
        if r.detail:
            rows.append(f"    {r.detail}")
    bad = [r for r in results if r.status in (FAIL, NOT_PROVED)]
    rows.append("all checks pass" if not bad else f"{len(bad)} check(s) failed or not proved: "
                + ", ".join(r.name for r in bad))
    return "\n".join(rows)
