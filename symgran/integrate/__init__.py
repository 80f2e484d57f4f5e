"""Implicit integration of homogeneous deformation on generated code."""
from .material_point import StepResult, material_point_update, newton

__all__ = ["StepResult", "material_point_update", "newton"]
