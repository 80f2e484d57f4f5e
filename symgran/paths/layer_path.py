"""A path with a [layer] table: its steps run on the layer's cells (``structures.layer_run``)."""
from __future__ import annotations

from ..runtime.model import Model
from ..runtime.validate import InvalidInputError
from ..structures.layer_run import LayerResult, run_layer
from .runner import _parameters, initial_state
from .spec import Path, PathSpecError, Repeat

__all__ = ["layer_steps", "run_layer_path", "steady_of"]


def _setup(path, model):
    """(model, P, x0) of a layer path: its model, its [parameters] and its [initial] state, checked."""
    if path.layer is None:
        raise PathSpecError(f"{path.source or 'path'}: has no [layer]; run it with run_path")
    path.validate()
    if model is None:
        try:
            model = Model(path.model)
        except InvalidInputError as exc:
            raise PathSpecError(f"{path.at(None, 'model')}: model {path.model!r}: {exc}") from exc
    path.validate(model=model)
    P = _parameters(model, path)
    return model, P, initial_state(model, P, path.initial, path.source)


def steady_of(path: Path, result: LayerResult, model: Model | None = None):
    """The steady flow of a free layer on the path's slope at the result's cells' centres
    (``steady_profile.steady_centres``, from the path's [initial] state, which must be in steady
    simple shear), or None where the layer has a block or a prescribed top, or no slope."""
    layer = path.layer
    if layer is None or layer.top != "free" or not layer.slope_deg > 0 or not layer.gravity > 0:
        return None
    from ..structures.steady_profile import steady_centres
    model, P, x0 = _setup(path, model)
    return steady_centres(model, P, result, x0)


def run_layer_path(path: Path, model: Model | None = None) -> LayerResult:
    """Every cell from the path's [initial] state with its [parameters], through its steps; a failure
    raises ``LayerRunError`` with what was computed before it in ``.partial``."""
    model, P, x0 = _setup(path, model)
    kw = {} if path.rtol is None else {"rtol": path.rtol}
    return run_layer(model, path.layer, x0, P, layer_steps(path.steps), samples=path.samples, atol=path.atol, **kw)


def layer_steps(steps, cycles=""):
    """(duration, label, until) of each step in turn, a repeat's steps once per cycle, each labelled
    with its cycles ("shear, cycle 2")."""
    out = []
    for step in steps:
        if isinstance(step, Repeat):
            for c in range(step.count):
                at = f"{step.label + ' ' if step.label else ''}cycle {c + 1}"
                out += layer_steps(step.steps, f"{cycles}, {at}" if cycles else at)
        else:
            label = ", ".join(p for p in (step.label, cycles) if p)
            out.append((step.duration, label, dict(step.until)))
    return out
