"""Symbolic checks: identities proved by SymPy, with no sampling.

* unimodularity of the model's tensor state B (B̄e of (9) in the granular
  model; read from the spec's ``TensorState`` group): tr(adj B Ḃ) ≡ 0 and
  every inelastic direction A satisfies A·B⁻¹ ≡ 0, for a general symmetric
  invertible B and a general L (not run for a model without a tensor state);
* hyperelastic reduction: with the elastic rates only (every inelastic
  mechanism off: Γ = 0 and φ̇s = 0 in the granular model), D ≡ 0 in both
  branches the certificate names for it (compression and expansion);
* dissipation certificate: D − Σ terms ≡ 0 in every branch combination, each
  term ≥ 0 (assumptions, then factor by factor with the SPD lemmas), and the
  sign claimed for each opaque definition proved from its definition.
"""
from __future__ import annotations

import itertools
import time

import sympy as sp

from ..symbolic import tensors as t
from ..symbolic.derive import energy_rate
from ..symbolic.spec import ModelSpec
from ..symbolic.states import TensorState
from .lemmas import LEMMAS, prove, spd_lemmas
from .result import FAIL, NOT_PROVED, NOT_RUN, PASS, CheckResult
from .signs import nonnegative

__all__ = ["check_unimodularity", "check_hyperelastic_reduction", "check_dissipation_certificate",
           "check_lemmas", "B_of", "tensor_group"]


def tensor_group(spec: ModelSpec) -> TensorState | None:
    """The spec's unimodular tensor state (at most one), or None."""
    return next((g for g in spec.groups if isinstance(g, TensorState)), None)


def _B_names(spec: ModelSpec) -> tuple:
    g = tensor_group(spec)
    if g is None:
        raise ValueError(f"model {spec.name!r} declares no tensor state (ModelBuilder.tensor_state)")
    return g.components


def B_of(spec: ModelSpec) -> sp.Matrix:
    """The tensor state as a symmetric matrix of its component symbols (ValueError without one)."""
    sym = dict(zip((q.name for q in spec.states), spec.state_symbols))
    return t.symmetric_from_components([sym[n] for n in _B_names(spec)])


def _rate_matrix(spec, rates):
    r = dict(zip((q.name for q in spec.states), rates))
    return t.symmetric_from_components([r[n] for n in _B_names(spec)])


def _is_zero(expr) -> bool:
    expr = sp.sympify(expr)
    if expr == 0:
        return True
    return sp.cancel(sp.expand(expr)) == 0


def _abstract(expr, variables):
    """Replace each maximal subtree depending only on ``variables`` by a fresh symbol.

    Equal subtrees get the same symbol.  If the result is identically 0 with the
    new symbols free, the original is identically 0 for every value of the
    variables (a sufficient condition that avoids expanding, e.g., adj(B)/det(B)).
    """
    table: dict = {}

    def walk(e):
        fs = e.free_symbols
        if not e.is_Atom and fs and fs <= variables:
            if e not in table:
                table[e] = sp.Dummy(f"g{len(table)}", real=True)
            return table[e]
        if e.is_Atom or not e.args:
            return e
        return e.func(*[walk(a) for a in e.args])

    return walk(sp.sympify(expr)), table


def _identically_zero(expr, variables, rng_seed=0):
    """(True, "") if proved ≡ 0; (False, point) with a witness if not ≡ 0; (None, "") if undecided."""
    expr = sp.sympify(expr)
    if expr == 0:
        return True, ""
    abstracted, _ = _abstract(expr, variables)
    # numerator of the single fraction, expanded: far cheaper than cancel/expand on the whole
    if sp.expand(sp.fraction(sp.together(abstracted))[0]) == 0:
        return True, ""
    # Not proved by abstraction: a nonzero exact value at one generic point disproves the
    # identity (any point will do, admissible or not); a zero value leaves it undecided.
    import random
    rnd = random.Random(rng_seed)
    point = {s: sp.Rational(rnd.randint(1001, 1997), 1000) for s in sorted(expr.free_symbols, key=sp.default_sort_key)}
    value = expr.xreplace(point).evalf(60)
    if value.is_number and abs(value) > sp.Float("1e-40", 60):
        return False, ", ".join(f"{k}={v}" for k, v in point.items())
    return None, ""


def check_lemmas() -> CheckResult:
    t0 = time.perf_counter()
    bad = [lem.name for lem in LEMMAS if not prove(lem)]
    return CheckResult("lemmas on SPD invariants", "symbolic", FAIL if bad else PASS, where=", ".join(bad),
                       detail="; ".join(lem.statement for lem in LEMMAS), seconds=time.perf_counter() - t0)


def check_unimodularity(spec: ModelSpec) -> CheckResult:
    """det B stays 1 under the tensor state's full rate (elastic + inelastic, as (9)); each inelastic
    direction (the rate's derivative by an opaque definition, as A_p by Γ) is orthogonal to B^-1."""
    t0 = time.perf_counter()
    g = tensor_group(spec)
    if g is None:
        return CheckResult("unimodularity", "symbolic", NOT_RUN, where="no unimodular tensor state "
                           "(ModelBuilder.tensor_state)", seconds=time.perf_counter() - t0)
    B = B_of(spec)
    Bdot = _rate_matrix(spec, [e + d for e, d in zip(spec.elastic_rate, spec.inelastic_rate)])
    failures = []
    trace_rate = t.trace(B.adjugate() @ Bdot)
    if not _is_zero(trace_rate):
        failures.append(f"tr(adj({g.name}) d{g.name}/dt) is not identically 0")
    dist = _rate_matrix(spec, spec.inelastic_rate)
    opaque = [d.symbol for d in spec.definitions if dist.has(d.symbol)]
    directions = [(str(s), -dist.diff(s)) for s in opaque] or [("inelastic rate", dist)]
    for label, A in directions:
        if not _is_zero(t.dot(A, B.adjugate().T)):  # A . B^-1 = A . adj(B)^T / det B
            failures.append(f"A . {g.name}^-1 is not identically 0 (inelastic direction of {label})")
    status = FAIL if failures else PASS
    return CheckResult("unimodularity", "symbolic", status, where="; ".join(failures),
                       detail=f"general symmetric invertible {g.name}, general L; directions: "
                              + ", ".join(lbl for lbl, _ in directions), seconds=time.perf_counter() - t0)


def _apply(expr, subs_list):
    for s in subs_list:
        expr = sp.sympify(expr).subs(s)
    return expr


def check_hyperelastic_reduction(spec: ModelSpec) -> CheckResult:
    """With the elastic rates only (every inelastic rate 0), D = T·D − ρΣ̇ ≡ 0 in both branches the
    certificate names (compression, expansion)."""
    t0 = time.perf_counter()
    cert = spec.certificate
    if cert is None:
        return CheckResult("hyperelastic reduction", "symbolic", NOT_PROVED,
                           where="the model declares no certificate, so no branches (ModelBuilder.set_certificate)",
                           seconds=time.perf_counter() - t0)
    Dm = t.sym(t.velocity_gradient(spec.input_symbols))
    power = t.dot(spec.stress, Dm)
    D_el = power - energy_rate(spec, spec.elastic_rate, opaque=True)
    failures = []
    for label, subs in (cert.compression, cert.expansion):
        expr = _apply(D_el, [subs, cert.margins])
        if not _is_zero(expr):
            failures.append(f"D != 0 for an elastic process in the {label} branch")
    return CheckResult("hyperelastic reduction", "symbolic", FAIL if failures else PASS, where="; ".join(failures),
                       detail="elastic rates only (inelastic rates 0); branches: " + ", ".join(
                           lbl for lbl, _ in (cert.compression, cert.expansion)), seconds=time.perf_counter() - t0)


def check_dissipation_certificate(spec: ModelSpec) -> CheckResult:
    t0 = time.perf_counter()
    cert = spec.certificate
    if cert is None:
        return CheckResult("dissipation certificate", "symbolic", NOT_PROVED,
                           where="the model declares no certificate (ModelBuilder.set_certificate)")
    # the SPD lemmas on the tensor state's invariants; a model without a tensor state has none
    B = B_of(spec) if tensor_group(spec) is not None else None
    lemmas = spd_lemmas(B) if B is not None else []
    variables = set(B.free_symbols) if B is not None else set()
    if not all(prove(lem) for lem, _ in lemmas):
        return CheckResult("dissipation certificate", "symbolic", FAIL, where="a lemma failed its proof")
    # 1. the opaque definitions carry the signs they claim
    for defn in spec.definitions:
        if defn.sign == "real":
            continue
        expr = _apply(spec.expand(defn.expr), [cert.margins])
        sign = nonnegative(expr, lemmas)
        if not sign or (defn.sign == "positive" and not expr.is_positive):
            return CheckResult("dissipation certificate", "symbolic", NOT_PROVED,
                               where=f"sign of {defn.name} ({defn.sign}) not proved from its definition",
                               seconds=time.perf_counter() - t0)
    # 2. D - sum(terms) == 0 and every term >= 0, in every branch combination.
    # D = D_el - rho dSigma/dx . f_inel exactly, and D_el == 0 is the
    # hyperelastic reduction (checked first), so the identity is proved on the
    # inelastic part, which is far smaller (no L beyond <-D.I>).
    reduction = check_hyperelastic_reduction(spec)
    if not reduction.passed:
        return CheckResult("dissipation certificate", "symbolic", FAIL,
                           where=f"needs the hyperelastic reduction, which failed: {reduction.where}",
                           seconds=time.perf_counter() - t0)
    D_inel = -energy_rate(spec, spec.inelastic_rate, opaque=True)
    used, cases = set(), []
    for combo in itertools.product(*cert.branches):
        label = ", ".join(lbl for lbl, _ in combo)
        subs = [s for _, s in combo] + [cert.margins]
        D = _apply(D_inel, subs)
        terms = [(name, _apply(expr, subs)) for name, expr in cert.terms]
        zero, witness = _identically_zero(D - sum(e for _, e in terms), variables)
        if zero is False:
            return CheckResult("dissipation certificate", "symbolic", FAIL,
                               where=f"branch [{label}]: D minus the certificate is not identically 0; "
                                     f"nonzero at {witness}", seconds=time.perf_counter() - t0)
        if zero is None:
            return CheckResult("dissipation certificate", "symbolic", NOT_PROVED,
                               where=f"branch [{label}]: D minus the certificate not proved identically 0",
                               seconds=time.perf_counter() - t0)
        for name, expr in terms:
            sign = nonnegative(expr, lemmas)
            if not sign:
                return CheckResult("dissipation certificate", "symbolic", NOT_PROVED,
                                   where=f"branch [{label}], term '{name}': factor {sign.unproved} not proved >= 0",
                                   seconds=time.perf_counter() - t0)
            used |= set(sign.used)
        cases.append(label)
    return CheckResult("dissipation certificate", "symbolic", PASS,
                       detail=f"{len(cases)} branch combinations; lemmas used: {', '.join(sorted(used)) or 'none'}",
                       seconds=time.perf_counter() - t0, data={"branches": cases, "lemmas": sorted(used)})
