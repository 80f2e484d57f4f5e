"""State groups a derivation declares: what the toolkit must know about each part of the state.

A model's state is a sequence of groups, in declaration order:

* :class:`ScalarState`: one component, with its admissible interval (bounds are
  numbers or expressions of parameters, e.g. ``"q_max"``), its elastic kinematics
  (``"volumetric"``: x' = x tr L when every inelastic mechanism is off, as an elastic
  dilatation or J = det F; ``"internal"``: x' = 0, as a hardening variable), the
  reference value the integrators subtract (1 for a volume ratio: its
  elastic strain then keeps its relative precision), the value an initial
  table may leave out, and the sampling domain of ``symgran verify``;
* :class:`TensorState`: a unimodular symmetric tensor (det = 1, positive
  definite) stored as six components ``11 22 33 12 13 23``, whose elastic rate
  is L′B + BL′ᵀ, as B̄e in (9).

The runtime reads all of it from the generated metadata (``STATE_GROUPS``):
admissibility, offsets, sampling, initial tables, the elastic predictor of the
material-point update.  Nothing outside ``derivations/`` names a state.

Sampling pieces (:func:`uniform`, :func:`log_gap`) draw one scalar; a list of
them is a mixture with the given weights.  Their numbers may be expressions of
parameters (``"0.999*q_max"``), read by ``symgran.runtime.conditions``.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

__all__ = ["ScalarState", "TensorState", "uniform", "log_gap", "SCALAR_KINEMATICS"]

SCALAR_KINEMATICS = ("volumetric", "internal")


def uniform(low, high, weight=1.0):
    """x uniform in [low, high]."""
    return ("uniform", low, high, float(weight))


def log_gap(reference, smallest, largest, side="below", weight=1.0):
    """x = reference -/+ g with log10 g uniform in [log10 smallest, log10 largest] (``side`` below/above):
    a value approaching a bound or a kink over many decades."""
    if side not in ("below", "above"):
        raise ValueError(f"log_gap side = {side!r}: must be 'below' or 'above'")
    return ("log_gap", reference, smallest, largest, side, float(weight))


@dataclass(frozen=True)
class ScalarState:
    name: str
    symbol: sp.Symbol
    unit: str
    doc: str
    kinematics: str                    # "volumetric" | "internal"
    lower: object = None               # float, parameter expression (str) or None
    upper: object = None
    lower_open: bool = True
    upper_open: bool = True
    reference: float = 0.0             # integrators work with x - reference
    initial: float | None = None       # value an initial table may omit; None: required
    sample: tuple = ()                 # sampling pieces over the whole domain (verify)
    smooth: tuple = ()                 # sampling pieces away from kinks (Jacobian checks)
    aliases: tuple = ()                # ((name, expression of name giving x), ...) for initial tables

    @property
    def names(self):
        return (self.name,)

    def metadata(self, index):
        return {"kind": "scalar", "name": self.name, "index": index, "kinematics": self.kinematics,
                "lower": self.lower, "upper": self.upper, "lower_open": self.lower_open,
                "upper_open": self.upper_open, "reference": self.reference, "initial": self.initial,
                "sample": self.sample, "smooth": self.smooth or self.sample, "aliases": dict(self.aliases),
                "unit": self.unit, "doc": self.doc}


@dataclass(frozen=True)
class TensorState:
    name: str
    components: tuple                  # six names in the order 11 22 33 12 13 23
    symbols: tuple
    unit: str
    doc: str
    spread: tuple = (1e-4, 1.0)        # sampled: unimodular part of I + s N, log10 s uniform over this range
    smooth_spread: float = 0.01

    @property
    def names(self):
        return self.components

    def matrix(self):
        from .tensors import symmetric_from_components
        return symmetric_from_components(list(self.symbols))

    def metadata(self, index):
        return {"kind": "unimodular_tensor", "name": self.name, "index": index, "components": self.components,
                "kinematics": "distortion", "spread": self.spread, "smooth_spread": self.smooth_spread,
                "unit": self.unit, "doc": self.doc}
