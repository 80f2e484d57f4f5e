"""Load paths on generated code."""
from .strain_path import PathError, StrainStep, Trajectory, constant, csv_columns, ramp, run_strain_path

__all__ = ["PathError", "StrainStep", "Trajectory", "constant", "csv_columns", "ramp", "run_strain_path"]
