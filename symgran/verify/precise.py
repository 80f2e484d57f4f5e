"""Re-evaluate a derived quantity at high precision, from the SymPy program (no generated code)."""
from __future__ import annotations

import sympy as sp

from ..codegen.program import program_from
from ..symbolic.derive import derive
from ..symbolic.spec import ModelSpec

__all__ = ["HighPrecisionDissipation"]


class HighPrecisionDissipation:
    """D = T·D − ρΣ̇ of a spec at a point, evaluated with ``digits`` significant digits."""

    def __init__(self, spec: ModelSpec, digits: int = 50):
        d = derive(spec)
        self.prog = program_from({"D": ((), [d.dissipation])})
        self.names = ([q.symbol for q in spec.states] + [q.symbol for q in spec.inputs]
                      + [p.symbol for p in spec.parameters])
        self.digits = digits

    def __call__(self, x, L, p) -> float:
        values = {s: sp.Float(repr(float(v)), self.digits) for s, v in zip(self.names, list(x) + list(L) + list(p))}
        for w, e in self.prog.assignments:
            v = e.xreplace(values)
            values[w] = v if isinstance(v, sp.logic.boolalg.Boolean) else v.evalf(self.digits)
        return float(self.prog.blocks[0].exprs[0].xreplace(values).evalf(self.digits))
