"""Symbolic side of symgran: tensors, guards, model specs and derivation."""
from . import guards, tensors
from .spec import Law, ModelBuilder, ModelSpec, Parameter, Quantity, SingularPoint, SpecError

__all__ = ["guards", "tensors", "Law", "ModelBuilder", "ModelSpec", "Parameter", "Quantity", "SingularPoint",
           "SpecError"]
