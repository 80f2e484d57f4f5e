"""Run-time side: imports only generated code and numpy/scipy/casadi."""
from .model import Model, load_generated_module
from .validate import InvalidInputError

__all__ = ["Model", "load_generated_module", "InvalidInputError"]
