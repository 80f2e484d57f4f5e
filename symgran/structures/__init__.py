"""Structures that couple many material points, or a body, to the material: the layer (issue 17)."""
from .layer import Layer, LayerError
from .layer_run import LayerResult, LayerRunError, run_layer

__all__ = ["Layer", "LayerError", "LayerResult", "LayerRunError", "run_layer"]
