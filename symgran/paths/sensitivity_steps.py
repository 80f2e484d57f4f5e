"""A path's steps as the drivers' steps that ``drivers.sensitivity`` differentiates, repeats unrolled.

For fitting constants to data: the same L(t) as ``run_path`` gives each step (split at table
breakpoints), on the global clock; a step with held quantities becomes a ``HeldStep`` whose
targets are those of ``run_path`` (each a function of time and of the held value at the step's
start).  `until` conditions are refused, naming the step: their sensitivities are not derived
yet.  A path's [block] is the coupling that ``path_coupling`` gives.
"""
from __future__ import annotations

from ..drivers import StrainStep
from ..drivers.sensitivity import HeldStep
from .runner import _L_function, held_targets, path_coupling
from .spec import Path, PathSpecError, Repeat

__all__ = ["path_coupling", "sensitivity_steps"]


def sensitivity_steps(path: Path) -> list:
    """The path's steps as ``StrainStep`` and ``HeldStep`` objects, in order, with repeats written out."""
    out = []
    t = 0.0

    def walk(nodes, index, chain):
        nonlocal t
        for k, node in enumerate(nodes):
            where = path.where_of(index + (k,), chain + (node,))
            if isinstance(node, Repeat):
                if node.until:
                    raise PathSpecError(f"{where('until')}: a repeat with `until` cannot be differentiated yet")
                for _ in range(node.count):
                    walk(node.steps, index + (k,), chain + (node,))
                continue
            if node.until:
                raise PathSpecError(f"{where('until')}: a step with `until` cannot be differentiated yet")
            names = tuple(node.held)
            targets = held_targets(node, t) if names else None
            for a, b, pieces in node.split():
                step = StrainStep(b - a, _L_function(node, pieces, t, t + a, t + b, False), node.label or where(None))
                if names:
                    step = HeldStep(step, names, [node.free[h] for h in names] if node.free else None, targets,
                                    new_start=a == 0)
                out.append(step)
            t += node.duration
    walk(path.steps, (), ())
    return out
