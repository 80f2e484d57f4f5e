"""A model specification: plain data, no numerics.

A derivation file builds one with :class:`ModelBuilder` and returns the frozen
:class:`ModelSpec`.  The builder derives what the toolkit owns (the
hyperelastic stress from the energy, dissipation terms) so that derivation
files state the constitutive *laws* and never a stress or a dissipation typed
by hand.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import sympy as sp

from . import guards, tensors as t

__all__ = ["Parameter", "Quantity", "Law", "Definition", "Certificate", "SingularPoint", "ModelSpec", "ModelBuilder",
           "SpecError"]


class SpecError(ValueError):
    """A derivation is incomplete or inconsistent."""


@dataclass(frozen=True)
class Quantity:
    """A named scalar: state component, input or output."""

    name: str
    symbol: sp.Symbol
    unit: str
    doc: str = ""


@dataclass(frozen=True)
class Parameter:
    """A run-time constant with its default, unit, allowed range and source.

    ``lower``/``upper`` are bounds, ``None`` for unbounded; ``lower_open``
    and ``upper_open`` say whether the bound itself is excluded.
    """

    name: str
    symbol: sp.Symbol
    default: float
    unit: str
    lower: float | None = None
    upper: float | None = None
    lower_open: bool = True
    upper_open: bool = True
    source: str = ""
    doc: str = ""

    def range_text(self) -> str:
        lo = "-inf" if self.lower is None else repr(self.lower)
        hi = "inf" if self.upper is None else repr(self.upper)
        left = "(" if (self.lower is None or self.lower_open) else "["
        right = ")" if (self.upper is None or self.upper_open) else "]"
        return f"{left}{lo}, {hi}{right}"


@dataclass(frozen=True)
class Law:
    """A constitutive law as a function of its own arguments, emitted alone.

    Used by calibration: the paper's inverse relations (64), (65) are solved
    numerically on these generated functions, never retyped.
    """

    name: str
    arguments: tuple[Quantity, ...]
    expr: sp.Expr
    unit: str
    doc: str = ""


@dataclass(frozen=True)
class Definition:
    """A named intermediate quantity kept opaque for verification.

    ``symbol`` carries the sign the definition guarantees (``nonnegative`` or
    ``positive`` assumptions); ``symgran verify`` proves that claim from
    ``expr``.  Code generation substitutes ``expr`` for ``symbol``.
    """

    name: str
    symbol: sp.Symbol
    expr: sp.Expr
    sign: str
    doc: str = ""


@dataclass(frozen=True)
class Certificate:
    """A model's claim D = sum(terms), each term >= 0, over named branches.

    ``branches`` is a list of alternatives per non-smooth place: each
    alternative is ``(label, substitutions)``; the verifier checks every
    combination.  ``margins`` are substitutions applied in every branch so
    that SymPy's assumptions can decide signs (for example
    phi_s = phi_J/(1 + w) with w > 0 encodes 0 < phi_s < phi_J).
    """

    terms: tuple[tuple[str, sp.Expr], ...]
    branches: tuple[tuple[tuple[str, dict], ...], ...]
    margins: dict
    compression: tuple[str, dict]
    expansion: tuple[str, dict]


@dataclass(frozen=True)
class SingularPoint:
    """A state and velocity gradient where the model is singular or not smooth, or at rest.

    Plain data: ``state`` in state order, ``inputs`` in input order (L row-major).
    ``symgran verify`` ("finite at singular points") evaluates every generated
    function and Jacobian there and requires finite values; the generated
    modules carry the points as ``SINGULAR_POINTS``.
    """

    label: str
    state: tuple[float, ...]
    inputs: tuple[float, ...]
    doc: str = ""


@dataclass(frozen=True)
class ModelSpec:
    """Everything the toolkit needs to derive and emit one model."""

    name: str
    doc: str
    states: tuple[Quantity, ...]
    inputs: tuple[Quantity, ...]
    parameters: tuple[Parameter, ...]
    density: sp.Expr
    energy: sp.Expr
    elastic_rate: tuple[sp.Expr, ...]
    inelastic_rate: tuple[sp.Expr, ...]
    stress: sp.Matrix
    stress_skew: sp.Matrix
    outputs: tuple[tuple[Quantity, sp.Expr], ...]
    laws: tuple[Law, ...]
    stress_is_derived: bool = True
    definitions: tuple[Definition, ...] = field(default=())
    certificate: Certificate | None = None
    distortional_rate: tuple[sp.Expr, ...] = field(default=())
    singular_points: tuple[SingularPoint, ...] = field(default=())

    def expand(self, expr):
        """Substitute every opaque definition (latest first), giving plain expressions."""
        expr = sp.sympify(expr)
        for d in reversed(self.definitions):
            if expr.has(d.symbol):
                expr = expr.xreplace({d.symbol: d.expr})
        return expr

    @property
    def state_symbols(self):
        return [q.symbol for q in self.states]

    @property
    def input_symbols(self):
        return [q.symbol for q in self.inputs]

    @property
    def parameter_symbols(self):
        return [q.symbol for q in self.parameters]


_STATE_NAMES = ("J_se", "b11", "b22", "b33", "b12", "b13", "b23", "phi_s")
_INPUT_NAMES = tuple(f"L{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))


class ModelBuilder:
    """Collects one model's pieces in the order a derivation states them.

    The state vector is the normative ``[J_se, b11, b22, b33, b12, b13, b23,
    phi_s]`` and the input is L row-major; both are fixed here so every model
    shares the runtime conventions.
    """

    def __init__(self, name: str, doc: str = ""):
        if not name.isidentifier():
            raise SpecError(f"model name {name!r} must be a Python identifier")
        self.name = name
        self.doc = doc
        units = {"J_se": "1", "phi_s": "1"}
        docs = {
            "J_se": "elastic dilatation of the solid particles (4)",
            "phi_s": "solid volume fraction (3)",
        }
        self.states = tuple(
            Quantity(n, sp.Symbol(n, positive=True) if n in ("J_se", "phi_s") else sp.Symbol(n, real=True),
                     units.get(n, "1"), docs.get(n, f"component {n[1:]} of the elastic distortion Be_bar (9)"))
            for n in _STATE_NAMES
        )
        self.inputs = tuple(
            Quantity(n, sp.Symbol(n, real=True), "1/s", f"velocity gradient dv{n[1]}/dx{n[2]}")
            for n in _INPUT_NAMES
        )
        self._parameters: list[Parameter] = []
        self._density = None
        self._energy = None
        self._elastic: dict[str, sp.Expr] = {}
        self._inelastic: dict[str, sp.Expr] = {}
        self._stress_override = None
        self._outputs: list[tuple[Quantity, sp.Expr]] = []
        self._laws: list[Law] = []
        self._stress_cache = None
        self._definitions: list[Definition] = []
        self._certificate = None
        self._distortional: dict[str, sp.Expr] = {}
        self._singular_points: list[SingularPoint] = []

    # -- symbols ---------------------------------------------------------
    def state(self, name: str) -> sp.Symbol:
        for q in self.states:
            if q.name == name:
                return q.symbol
        raise SpecError(f"no state named {name!r}; states are {_STATE_NAMES}")

    @property
    def Be(self) -> sp.Matrix:
        """The elastic distortion B̄e as a symmetric matrix of state symbols."""
        return t.symmetric_from_components([self.state(n) for n in _STATE_NAMES[1:7]])

    @property
    def L(self) -> sp.Matrix:
        return t.velocity_gradient([q.symbol for q in self.inputs])

    def parameter(self, name, default, unit, *, lower=None, upper=None, lower_open=True,
                  upper_open=True, source="", doc="", positive=False, nonnegative=False) -> sp.Symbol:
        if any(p.name == name for p in self._parameters):
            raise SpecError(f"parameter {name!r} declared twice")
        if not (isinstance(default, (int, float)) and math.isfinite(default)):
            raise SpecError(f"parameter {name!r} needs a finite numeric default")
        assumptions = {"positive": True} if positive else ({"nonnegative": True} if nonnegative else {"real": True})
        sym = sp.Symbol(name, **assumptions)
        self._parameters.append(Parameter(name, sym, float(default), unit, lower, upper, lower_open,
                                          upper_open, source, doc))
        return sym

    def singular_point(self, label: str, state: dict, L: dict | None = None, doc: str = ""):
        """Declare an input where the model is singular or at a kink, or at rest, for ``symgran verify``.

        ``state`` gives every state component by name, ``L`` the nonzero
        components of the velocity gradient by name (``{"L12": 0.7}``; the
        rest 0, all 0 when omitted).  The check "finite at singular points"
        evaluates every generated function and Jacobian there.
        """
        if not label or any(q.label == label for q in self._singular_points):
            raise SpecError(f"singular point {label!r}: the label must be new and not empty")
        names = [q.name for q in self.states]
        missing = [n for n in names if n not in state]
        unknown = [n for n in state if n not in names] + [n for n in (L or {}) if n not in _INPUT_NAMES]
        if missing or unknown:
            raise SpecError(f"singular point {label!r}: " + "; ".join(
                (["missing states " + ", ".join(missing)] if missing else [])
                + (["unknown names " + ", ".join(unknown)] if unknown else [])))
        values = [state[n] for n in names] + list((L or {}).values())
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise SpecError(f"singular point {label!r}: every value must be a finite number")
        self._singular_points.append(SingularPoint(label, tuple(float(state[n]) for n in names),
                                                   tuple(float((L or {}).get(n, 0.0)) for n in _INPUT_NAMES), doc))

    def define(self, name, expr, sign="real", doc=""):
        """An opaque named quantity; ``sign`` in {"real", "nonnegative", "positive"}.

        The returned symbol stands for ``expr`` in everything built after it.
        Its sign is an assumption for the symbolic checks, proved by them.
        """
        if sign not in ("real", "nonnegative", "positive"):
            raise SpecError(f"definition {name!r}: sign must be real, nonnegative or positive, not {sign!r}")
        if any(d.name == name for d in self._definitions):
            raise SpecError(f"definition {name!r} given twice")
        sym = sp.Symbol(name, **{sign: True})
        self._definitions.append(Definition(name, sym, sp.sympify(expr), sign, doc))
        return sym

    def set_certificate(self, terms: dict, branches, margins, compression, expansion):
        """The model's dissipation certificate (see :class:`Certificate`)."""
        self._certificate = Certificate(tuple((k, sp.sympify(v)) for k, v in terms.items()),
                                        tuple(tuple(alts) for alts in branches), dict(margins),
                                        compression, expansion)

    def set_distortional_rate(self, **rates):
        """Mark the inelastic B-rate (for the unimodularity check); a subset of the inelastic rates."""
        self._set_rates(self._distortional, rates, "distortional")

    # -- pieces ------------------------------------------------------------
    def set_density(self, rho):
        self._density = sp.sympify(rho)

    def set_energy(self, sigma):
        """Specific (per unit mass) strain energy Σ(x) written in state symbols."""
        self._energy = sp.sympify(sigma)

    def set_elastic_rates(self, **rates):
        """Rates with every inelastic mechanism switched off (Γ = 0, φ̇s = 0).

        They must be linear in L; the hyperelastic stress is derived from them.
        """
        self._set_rates(self._elastic, rates, "elastic")
        self._stress_cache = None

    def set_inelastic_rates(self, **rates):
        self._set_rates(self._inelastic, rates, "inelastic")

    def _set_rates(self, store, rates, kind):
        for name, expr in rates.items():
            self.state(name)
            if name in store:
                raise SpecError(f"{kind} rate of {name!r} given twice")
            store[name] = sp.sympify(expr)

    def _require(self, what):
        if what == "density" and self._density is None:
            raise SpecError("missing piece: density (call set_density, eq. (4))")
        if what == "energy" and self._energy is None:
            raise SpecError("missing piece: energy (call set_energy, eq. (12))")
        if what == "elastic" and not self._elastic:
            raise SpecError("missing piece: elastic rates (call set_elastic_rates)")

    def gradient_of_energy(self):
        self._require("energy")
        return [guards.derivative(self._energy, s) for s in (q.symbol for q in self.states)]

    def energy_rate_along(self, rates: dict):
        """ρ ∂Σ/∂x · ẋ for the given partial rates (missing states: zero rate)."""
        self._require("density")
        grad = dict(zip(_STATE_NAMES, self.gradient_of_energy()))
        for n in rates:
            self.state(n)
        return self._density * sum(grad[n] * sp.sympify(r) for n, r in rates.items())

    def dissipation_of(self, **inelastic_rates):
        """Dissipation −ρ ∂Σ/∂x · ẋ_inel of an inelastic rate, as in (14).

        For the distortional rate ẋ = −ΓA_p this is D_d = ρ Γ ∂Σ/∂B̄e · A_p.
        """
        return -self.energy_rate_along(inelastic_rates)

    def stress(self) -> sp.Matrix:
        """Cauchy stress derived from the energy: T·D = ρ Σ̇ for every elastic process.

        With ẋ_el linear in L, ρ ∂Σ/∂x·ẋ_el = T_full : L, so
        T_full = ∂(ρ ∂Σ/∂x·ẋ_el)/∂L and T = sym(T_full).  For (18) this is (13)
        with ρ = ρ_sz φs/J_se: p = φs ρ_sz ∂Σ/∂εv, T' = 2ρ ∂Σ/∂α1 B̄e'.  The
        skew part, zero for an objective energy, is kept for verification.
        """
        if self._stress_override is not None:
            return self._stress_override
        if self._stress_cache is None:
            self._require("elastic")
            power = self.energy_rate_along(self._elastic)
            # expand: the deviatoric parts' traces then cancel exactly (p = 0 exactly when eps_v = 0)
            full = sp.Matrix(3, 3, lambda i, j: sp.expand(sp.diff(power, self.L[i, j])))
            self._stress_cache = (t.sym(full), t.skew(full))
        return self._stress_cache[0]

    def override_stress(self, T: sp.Matrix):
        """Type a stress by hand instead of deriving it (for studying broken models)."""
        self._stress_override = sp.Matrix(T)

    def output(self, name, expr, unit, doc=""):
        if any(q.name == name for q, _ in self._outputs):
            raise SpecError(f"output {name!r} declared twice")
        self._outputs.append((Quantity(name, sp.Symbol(name), unit, doc), sp.sympify(expr)))

    def law(self, name, arguments: dict, expr, unit, doc=""):
        args = tuple(Quantity(n, s, u) for n, (s, u) in arguments.items())
        self._laws.append(Law(name, args, sp.sympify(expr), unit, doc))

    # -- freeze ------------------------------------------------------------
    def build(self) -> ModelSpec:
        for what in ("density", "energy", "elastic"):
            self._require(what)
        T = self.stress()
        skew = self._stress_cache[1] if self._stress_override is None else sp.zeros(3, 3)
        allowed = {q.symbol for q in self.states} | {q.symbol for q in self.inputs} | {
            p.symbol for p in self._parameters} | {d.symbol for d in self._definitions}
        elastic = tuple(self._elastic.get(n, sp.Integer(0)) for n in _STATE_NAMES)
        inelastic = tuple(self._inelastic.get(n, sp.Integer(0)) for n in _STATE_NAMES)
        for label, exprs in (("density", [self._density]), ("energy", [self._energy]),
                             ("elastic rate", elastic), ("inelastic rate", inelastic),
                             ("stress", list(T))):
            for e in exprs:
                stray = sp.sympify(e).free_symbols - allowed
                if stray:
                    names = ", ".join(sorted(str(s) for s in stray))
                    raise SpecError(f"{label} uses undeclared symbols: {names}")
        return ModelSpec(
            name=self.name, doc=self.doc, states=self.states, inputs=self.inputs,
            parameters=tuple(self._parameters), density=self._density, energy=self._energy,
            elastic_rate=elastic, inelastic_rate=inelastic, stress=T, stress_skew=skew,
            outputs=tuple(self._outputs), laws=tuple(self._laws),
            stress_is_derived=self._stress_override is None,
            definitions=tuple(self._definitions), certificate=self._certificate,
            distortional_rate=tuple(self._distortional.get(n, sp.Integer(0)) for n in _STATE_NAMES),
            singular_points=tuple(self._singular_points),
        )
