"""symgran: a symbolic toolkit for the Rubin-Ciambella-Nadler granular model.

The mathematics lives in ``derivations/`` (SymPy); ``symgran generate`` writes
numpy and CasADi code into ``generated/``; the runtime (``symgran.runtime``)
uses only that generated code.
"""
from .runtime import InvalidInputError, Model

__all__ = ["Model", "InvalidInputError"]
__version__ = "0.1.0"
