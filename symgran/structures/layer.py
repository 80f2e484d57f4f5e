"""A layer of material points across its height, sheared in x1, with its own inertia (issue 17).

The layer of initial height H lies on a plane inclined at theta, infinite in x1 and x3, with x2
across it.  It is cut into ``cells`` of equal initial height, each of fixed mass per area (mass
coordinates) and each one material point of the model; the horizontal velocity v1 lives on the
cells' faces (nodes), the bottom node held at rest (no slip).  In cell i, L12 = (v_{i+1} - v_i)/h_i,
the project's L_ij = dv_i/dx_j, and L11 = L33 = 0.  With ``vertical = "held"`` each cell's L22 is
freed to hold T22 at the weight above its centre; with ``vertical = "fixed"`` L22 = 0 and the cells
keep their height, as Fig. 6's layer does.

The horizontal momentum balance rho Dv1/Dt = dT12/dx2 + rho g sin(theta), integrated over the
mass M_j that a node carries (half of each cell beside it, and the block on top), is

    M_j v_j' = T12(cell above) - T12(cell below) + M_j g sin(theta),

with T12 = 0 above a free surface.  The semi-discrete system conserves energy exactly: the
kinetic energy's rate is the work of gravity and of the top less the cells' stress power, which
is each cell's stored-energy rate plus its dissipation (``layer_ode``).

This module holds the layer's description and its checks; ``layer_ode`` writes the ODE and
``layer_run`` integrates it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["Layer", "LayerError", "TOPS", "VERTICAL", "top_velocity"]

TOPS = ("free", "block", "velocity")
VERTICAL = ("held", "fixed")


class LayerError(ValueError):
    """A layer that cannot be built or run as described; the message names the quantity."""


@dataclass(frozen=True)
class Layer:
    """The layer's geometry, loads and boundary conditions (the ``[layer]`` table of a path).

    ``top``: ``"free"`` (T12 = 0 above the top cell), ``"block"`` (a block of ``rho_b`` kg/m^2
    that moves with the top, Section 5.5's, starting at ``udot0`` m/s: by default the start's own
    top velocity) or ``"velocity"`` (the top moves at ``v`` m/s: a number, or a prescription of a
    path's L components -- ``paths.Ramp``, ``Table``, ``Expression`` -- of the time t and of the
    time since each step's start tau).  ``start``: ``"rest"``, or
    ``{"gamma_dot": g}`` for a uniform shear rate g, the velocity growing linearly from the bottom,
    or ``{"steady_slope_deg": a}`` for the steady flow down a slope of a degrees
    (``steady_profile.steady_start`` from the start state, which must be in steady simple shear),
    or ``{"profile": file, "t": t}`` for the cells and nodes of an earlier run's profile file at
    its time t (by default its last; ``profile_start``): each cell's state and mass, and the nodes'
    velocities, the file's cell count and layer height those of this layer.
    """

    height: float
    cells: int
    slope_deg: float = 0.0
    gravity: float = 9.81
    vertical: str = "held"
    top: str = "free"
    inertia: bool = True
    start: object = "rest"
    profile_samples: int = 50
    map: str = "L12"            # the profile column of the figure's space-time map
    rho_b: float | None = None
    udot0: float | None = None
    weight: bool = False
    v: object = None            # a number, or an object with expr(t, t_step_start, step_duration)
    source: str = field(default="layer", compare=False)

    def __post_init__(self):
        at = f"{self.source}: "
        _positive(at, "height", self.height, "m")
        if isinstance(self.cells, bool) or not isinstance(self.cells, int) or self.cells < 1:
            raise LayerError(f"{at}cells = {self.cells!r} must be a whole number >= 1")
        if not (isinstance(self.slope_deg, (int, float)) and -90.0 < self.slope_deg < 90.0):
            raise LayerError(f"{at}slope_deg = {self.slope_deg!r} must be a number in (-90, 90)")
        if not (isinstance(self.gravity, (int, float)) and math.isfinite(self.gravity) and self.gravity >= 0):
            raise LayerError(f"{at}gravity = {self.gravity!r} m/s^2 must be a finite number >= 0")
        if self.vertical not in VERTICAL:
            raise LayerError(f"{at}vertical = {self.vertical!r} must be one of {', '.join(map(repr, VERTICAL))}")
        if self.top not in TOPS:
            raise LayerError(f"{at}top = {self.top!r} must be one of {', '.join(map(repr, TOPS))}")
        if not isinstance(self.inertia, bool):
            raise LayerError(f"{at}inertia = {self.inertia!r} must be true or false")
        if isinstance(self.profile_samples, bool) or not isinstance(self.profile_samples, int) \
                or self.profile_samples < 1:
            raise LayerError(f"{at}profile_samples = {self.profile_samples!r} must be a whole number >= 1")
        if not isinstance(self.map, str):
            raise LayerError(f"{at}map = {self.map!r} must be the name of a profile column")
        self.start_rate()                   # checks start
        given = {"rho_b": self.rho_b, "udot0": self.udot0, "v": self.v}
        needs = {"block": ("rho_b",), "velocity": ("v",), "free": ()}[self.top]
        for name in needs:
            if given[name] is None:
                raise LayerError(f"{at}top = {self.top!r} needs {name}")
        for name, value in given.items():
            if value is not None and name not in needs + (("udot0",) if self.top == "block" else ()):
                raise LayerError(f"{at}{name} = {value!r} applies to top = "
                                 f"{'block' if name != 'v' else 'velocity'} only, not top = {self.top!r}")
        if self.rho_b is not None:
            _positive(at, "rho_b", self.rho_b, "kg/m^2")
        if self.udot0 is not None and not (_number(self.udot0) and math.isfinite(self.udot0)):
            raise LayerError(f"{at}udot0 = {self.udot0!r} m/s must be a finite number")
        if self.v is not None and not (_number(self.v) and math.isfinite(self.v) or hasattr(self.v, "expr")):
            raise LayerError(f"{at}v = {self.v!r} m/s must be a finite number or a prescription (as of an L "
                             "component: a ramp, a table or an expression)")
        if self.weight and self.top != "block":
            raise LayerError(f"{at}weight = true applies to top = 'block' only")
        if self.weight and self.vertical != "held":
            raise LayerError(f"{at}weight = true loads the cells only with vertical = 'held'")

    def top_pieces(self, duration):
        """A step's pieces (a, b, v, own) between the breakpoints of the top's prescription ``v``
        (a table's piece is a ramp whose clock starts at a: own = True; else the step's clock)."""
        v = self.v
        cuts = sorted({b for b in (v.breakpoints() if hasattr(v, "breakpoints") else ()) if 0 < b < duration})
        edges = [0.0, *cuts, float(duration)]
        own = hasattr(v, "piece")
        return [(a, b, v.piece(a, b) if own else v, own) for a, b in zip(edges[:-1], edges[1:]) if b > a]

    def start_rate(self) -> float:
        """The uniform shear rate of the start (0 at rest)."""
        at = f"{self.source}: start"
        if self.start == "rest":
            return 0.0
        if isinstance(self.start, dict) and set(self.start) == {"steady_slope_deg"}:
            g = self.start["steady_slope_deg"]
            if isinstance(g, (int, float)) and not isinstance(g, bool) and 0 < g < 90:
                return 0.0               # the steady profile's velocities (``steady_profile.steady_start``)
            raise LayerError(f"{at}.steady_slope_deg = {g!r} must be a number in (0, 90)")
        if isinstance(self.start, dict) and "profile" in self.start:
            file, t = self.start["profile"], self.start.get("t")
            if set(self.start) - {"profile", "t"}:
                raise LayerError(f"{at} = {self.start!r}: a profile start takes profile and t only")
            if not isinstance(file, str) or not file:
                raise LayerError(f"{at}.profile = {file!r} must name a profile file (NAME_profiles.csv)")
            if t is not None and not (_number(t) and math.isfinite(t)):
                raise LayerError(f"{at}.t = {t!r} s must be a finite number, one of the file's times")
            return 0.0                   # the file's velocities (``profile_start``)
        if isinstance(self.start, dict) and set(self.start) == {"gamma_dot"}:
            g = self.start["gamma_dot"]
            if isinstance(g, (int, float)) and not isinstance(g, bool) and math.isfinite(g):
                return float(g)
            raise LayerError(f"{at}.gamma_dot = {g!r} 1/s must be a finite number")
        raise LayerError(f"{at} = {self.start!r} must be \"rest\", {{gamma_dot = <1/s>}}, "
                         f"{{steady_slope_deg = <degrees>}} or {{profile = \"<NAME_profiles.csv>\", t = <s>}}")


def top_velocity(v, t, t_start, duration):
    """A prescribed top's velocity ``v`` (a number or a prescription) at time t of a clock that
    began at t_start and runs ``duration`` (t may be a CasADi symbol)."""
    return v.expr(t, t_start, duration) if hasattr(v, "expr") else float(v)


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _positive(at, name, value, unit):
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
        raise LayerError(f"{at}{name} = {value!r} {unit} must be a finite number > 0")
