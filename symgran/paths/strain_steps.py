"""A path of strain-rate steps as the list of ``StrainStep`` the drivers integrate, repeats unrolled.

What the sensitivity driver (``drivers.sensitivity``) runs, for fitting constants to data: the
same L(t) as ``run_path`` gives each step (split at table breakpoints), on the global clock.
Held stresses, `until` conditions and the block coupling are refused, naming the step: their
sensitivities are not derived yet.
"""
from __future__ import annotations

from ..drivers import StrainStep
from .runner import _L_function
from .spec import Path, PathSpecError, Repeat

__all__ = ["strain_steps"]


def strain_steps(path: Path) -> list:
    """The path's steps as ``StrainStep`` objects, in order, with repeats written out."""
    if path.block is not None:
        raise PathSpecError(f"{path.at(None, 'block')}: a path with a [block] coupling cannot be differentiated yet")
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
            if node.held:
                raise PathSpecError(f"{where(next(iter(node.held)))}: held stresses cannot be differentiated yet; "
                                    f"only strain-rate steps")
            if node.until:
                raise PathSpecError(f"{where('until')}: a step with `until` cannot be differentiated yet")
            for a, b, pieces in node.split():
                out.append(StrainStep(b - a, _L_function(node, pieces, t, t + a, t + b, False),
                                      node.label or where(None)))
            t += node.duration
    walk(path.steps, (), ())
    return out
