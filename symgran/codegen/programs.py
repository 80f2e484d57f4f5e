"""The fixed set of programs every model exports, built from a DerivedModel.

Signatures (numpy side, batch-first; ``...`` is any batch shape, and each
argument may also be unbatched):

    rhs(x, L, p)          -> f (..., n_x)
    rate_parts(x, L, p)   -> elastic rate (..., n_x), inelastic rate (..., n_x); f is their sum
    inelastic_jac(x, L, p)-> inelastic rate, its d/dx (..., n_x, n_x) and d/dL (..., n_x, 9)
    rhs_jac(x, L, p)      -> f (..., n_x), df/dx (..., n_x, n_x), df/dL (..., n_x, 9)
    rhs_jac_p(x, L, p)    -> f (..., n_x), df/dp (..., n_x, n_p): parameter sensitivities (calibration)
    stress(x, p)          -> T (..., 6)  [T11 T22 T33 T12 T13 T23]
    stress_jac(x, p)      -> T (..., 6), dT/dx (..., 6, 8)
    stress_jac_p(x, p)    -> T (..., 6), dT/dp (..., 6, n_p)
    stress_rate(x, L, p)  -> Ṫ = (dT/dx) f (..., 6): the rate of T at fixed p (mixed control)
    stress_rate_jac(x, L, p) -> Ṫ, d/dx (..., 6, 8), d/dL (..., 6, 9), d/dp (..., 6, n_p)
    energetics(x, L, p)   -> stress power T·D, energy rate ρΣ̇, dissipation D (..., 3)
    energetics_jac(x, L, p) -> energetics, d/dx (..., 3, 8), d/dL (..., 3, 9), d/dp (..., 3, n_p)
    energy(x, p)          -> ρΣ (...,)
    density(x, p)         -> ρ (...,)
    outputs(x, L, p)      -> diagnostics (..., n_outputs)
    law_<name>(args..., p)-> one constitutive law alone
"""
from __future__ import annotations

from dataclasses import dataclass


from ..symbolic.derive import STRESS_NAMES, DerivedModel
from ..symbolic.guards import derivative
from .program import Program, program_from, with_jacobians

__all__ = ["ProgramSet", "build_programs", "block_rows", "ENERGETICS_NAMES"]

ENERGETICS_NAMES = ("stress_power", "energy_rate", "dissipation")


@dataclass(frozen=True)
class ProgramSet:
    rhs: Program
    rate_parts: Program
    inelastic_jac: Program
    rhs_jac: Program
    rhs_jac_p: Program
    stress: Program
    stress_jac: Program
    stress_jac_p: Program
    stress_rate: Program
    stress_rate_jac: Program
    energetics: Program
    energetics_jac: Program
    energy: Program
    density: Program
    outputs: Program
    laws: dict


def build_programs(d: DerivedModel) -> ProgramSet:
    x, L = d.x, d.L
    n = len(x)
    rhs = program_from({"f": ((n,), list(d.rhs))})
    E = d.spec.expand
    rate_parts = program_from({"elastic": ((n,), [E(e) for e in d.spec.elastic_rate]),
                               "inelastic": ((n,), [E(e) for e in d.spec.inelastic_rate])})
    inelastic = program_from({"inelastic": ((n,), [E(e) for e in d.spec.inelastic_rate])})
    inelastic_jac = with_jacobians(inelastic, [("inelastic", x, "jac_x"), ("inelastic", L, "jac_L")])
    rhs_jac = with_jacobians(rhs, [("f", x, "jac_x"), ("f", L, "jac_L")])
    params = [q.symbol for q in d.spec.parameters]
    rhs_jac_p = with_jacobians(rhs, [("f", params, "jac_p")])
    stress = program_from({"T": ((6,), list(d.stress))})
    stress_jac = with_jacobians(stress, [("T", x, "jac_T_x")])
    stress_jac_p = with_jacobians(stress, [("T", params, "jac_T_p")])
    rate = [sum(derivative(d.stress[i], xj) * d.rhs[j] for j, xj in enumerate(x)) for i in range(6)]
    stress_rate = program_from({"Tdot": ((6,), rate)})
    stress_rate_jac = with_jacobians(stress_rate, [("Tdot", x, "jac_x"), ("Tdot", L, "jac_L"),
                                                   ("Tdot", params, "jac_p")])
    energetics = program_from({"energetics": ((3,), [d.stress_power, d.energy_rate, d.dissipation])})
    energetics_jac = with_jacobians(energetics, [("energetics", x, "jac_x"), ("energetics", L, "jac_L"),
                                                 ("energetics", params, "jac_p")])
    energy = program_from({"energy": ((), [d.energy])})
    density = program_from({"density": ((), [E(d.spec.density)])})
    outputs = program_from({"outputs": ((len(d.spec.outputs),), [E(e) for _, e in d.spec.outputs])})
    laws = {law.name: program_from({law.name: ((), [law.expr])}) for law in d.spec.laws}
    return ProgramSet(rhs, rate_parts, inelastic_jac, rhs_jac, rhs_jac_p, stress, stress_jac, stress_jac_p,
                      stress_rate, stress_rate_jac, energetics, energetics_jac, energy, density, outputs, laws)


def block_rows(spec) -> dict:
    """The names of the entries of each value block above (a Jacobian block adds its ``wrt``)."""
    states = tuple(q.name for q in spec.states)
    return {"f": states, "elastic": states, "inelastic": states, "T": STRESS_NAMES, "Tdot": STRESS_NAMES,
            "energetics": ENERGETICS_NAMES, "energy": (), "density": (), "outputs": tuple(q.name for q, _ in spec.outputs)}
