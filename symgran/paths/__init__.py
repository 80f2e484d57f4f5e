"""Load paths as data: Python objects or TOML files, run on the drivers (docs/load-paths.md)."""
from .runner import DEFAULT_ENGINE, ENGINES, ExpressionDomainError, PathResult, initial_state, run_path
from .spec import Block, Constant, Expression, Hold, Path, PathSpecError, Ramp, RampTo, Rate, Repeat, Step, Table
from .toml_reader import parse_path, read_path
from .layer_path import run_layer_path

__all__ = ["Block", "Constant", "Expression", "Hold", "Path", "PathSpecError", "Ramp", "RampTo", "Rate", "Repeat", "Step",
           "Table", "parse_path", "read_path", "run_path", "initial_state", "PathResult", "ENGINES",
           "DEFAULT_ENGINE", "ExpressionDomainError", "run_layer_path"]
