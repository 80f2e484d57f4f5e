"""A small structure coupled to the material point: extra ODE states that read stresses and set L.

``Coupling`` is the general hook: states y with y' = rhs(y, T, t), and
velocity-gradient components set from y.  Both are CasADi-compatible
callables, so the coupled system still runs inside CVODES with no Python in
the loop.  ``sliding_block`` is Section 5.5's example: a block of mass ρ_b per
unit area on a layer of height H, ρ_b ü = -T12 (82), L12 = u̇/H.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Coupling", "sliding_block", "L_INDEX"]

L_INDEX = {f"L{i}{j}": 3 * (i - 1) + (j - 1) for i in (1, 2, 3) for j in (1, 2, 3)}


@dataclass(frozen=True)
class Coupling:
    """Extra states ``names`` (units ``units``) from ``y0``.

    ``rhs(y, T, t)`` returns the list of dy/dt, with T a dict of stress
    components (``T11`` ... ``T23``, ``p``); ``L(y, t)`` returns a dict of the
    velocity-gradient components it sets (``L12`` ...), which override the
    step's prescription.
    """

    names: tuple
    y0: tuple
    rhs: object
    L: object
    units: tuple = ()

    def __post_init__(self):
        if len(self.names) != len(self.y0):
            raise ValueError(f"coupling: {len(self.names)} state names but {len(self.y0)} initial values")
        if self.units and len(self.units) != len(self.names):
            raise ValueError(f"coupling: {len(self.names)} state names but {len(self.units)} units")


def sliding_block(H, rho_b, udot0, u0=0.0):
    """(82)-(83): ρ_b ü = -T12 with L12 = u̇/H; u(0) = u0, u̇(0) = udot0."""
    for name, value in (("H", H), ("rho_b", rho_b)):
        if not value > 0:
            raise ValueError(f"sliding block: {name} = {value!r} must be > 0")
    return Coupling(names=("u", "udot"), y0=(float(u0), float(udot0)),
                    rhs=lambda y, T, t: [y[1], -T["T12"] / rho_b],
                    L=lambda y, t: {"L12": y[1] / H}, units=("m", "m/s"))
