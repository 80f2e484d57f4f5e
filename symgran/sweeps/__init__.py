"""Sweeps: one load path run over a grid of constants, on Dask or in this process (docs/sweeps.md)."""
from .run import SweepSummary, run_sweep
from .spec import Report, Sweep, SweepSpecError, parse_sweep, read_sweep

__all__ = ["Report", "Sweep", "SweepSpecError", "SweepSummary", "parse_sweep", "read_sweep", "run_sweep"]
