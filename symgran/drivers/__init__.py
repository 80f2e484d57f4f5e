"""Load paths on generated code."""
from .strain_path import CSV_COLUMNS, PathError, StrainStep, Trajectory, constant, ramp, run_strain_path

__all__ = ["CSV_COLUMNS", "PathError", "StrainStep", "Trajectory", "constant", "ramp", "run_strain_path"]
