"""Fitting constants to measured curves and scalar targets, with exact sensitivities (docs/fitting.md)."""
from .run import FitResult, run_fit, write
from .spec import Fit, FitSpecError, parse_fit, read_fit

__all__ = ["Fit", "FitResult", "FitSpecError", "parse_fit", "read_fit", "run_fit", "write"]
