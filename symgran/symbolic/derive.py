"""Derive everything numeric code needs from a :class:`ModelSpec`.

    f      = ẋ_el + ẋ_inel                       right-hand side, (6), (9), (28)
    T                                              stress (13), from the spec (derived)
    P      = T · D                                 stress power
    ρΣ̇     = ρ ∂Σ/∂x · f                           energy rate
    D      = T · D − ρ Σ̇                           dissipation (11)

Jacobians are not formed here: ``symgran.codegen.program.with_jacobians``
differentiates the eliminated programs (fast), and the CasADi module
differentiates its own printed graph by AD (an independent route).

Nothing here calls ``simplify``: expressions stay as the laws build them and
the code generator's common-subexpression elimination controls their size.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from . import guards, tensors as t
from .spec import ModelSpec

__all__ = ["DerivedModel", "derive", "STRESS_NAMES"]

#: Stress components in output order (Voigt-like, symmetric).
STRESS_NAMES = ("T11", "T22", "T33", "T12", "T13", "T23")


@dataclass(frozen=True)
class DerivedModel:
    spec: ModelSpec
    rhs: sp.Matrix            # (8, 1)
    stress: sp.Matrix         # (6, 1) in STRESS_NAMES order
    stress_power: sp.Expr
    energy: sp.Expr           # ρ Σ, energy per unit current volume
    energy_rate: sp.Expr      # ρ ∂Σ/∂x · f
    dissipation: sp.Expr      # (11)

    @property
    def x(self):
        return self.spec.state_symbols

    @property
    def L(self):
        return self.spec.input_symbols

    @property
    def params(self):
        return self.spec.parameter_symbols


def energy_rate(spec: ModelSpec, rates, opaque=False) -> sp.Expr:
    X = (lambda e: sp.sympify(e)) if opaque else spec.expand
    grad = [X(guards.derivative(spec.energy, s)) for s in spec.state_symbols]
    return X(spec.density) * sum(g * r for g, r in zip(grad, rates))


def derive(spec: ModelSpec, opaque=False) -> DerivedModel:
    """Derived quantities; with ``opaque`` the named definitions stay symbols (for proofs)."""
    X = (lambda e: sp.sympify(e)) if opaque else spec.expand
    L = spec.input_symbols
    f = sp.Matrix([X(e) + X(i) for e, i in zip(spec.elastic_rate, spec.inelastic_rate)])
    T = spec.stress.applyfunc(X)
    T6 = sp.Matrix(t.symmetric_components(T))
    Dm = t.sym(t.velocity_gradient(L))
    power = t.dot(T, Dm)
    rate = energy_rate(spec, list(f), opaque)
    return DerivedModel(
        spec=spec,
        rhs=f,
        stress=T6,
        stress_power=power,
        energy=X(spec.density * spec.energy),
        energy_rate=rate,
        dissipation=power - rate,
    )
