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
from .states import SCALAR_KINEMATICS, ScalarState, TensorState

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
    x = x_max/(1 + w) with w > 0 encodes 0 < x < x_max).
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
    groups: tuple = field(default=())               # ScalarState / TensorState, in state order
    branches: tuple = field(default=())             # (label, condition) the falsification must sample
    smooth_where: str = ""                          # condition for the Jacobian check's points
    columns: tuple = field(default=())              # outputs (and energetics) a path CSV writes
    plots: tuple = field(default=())                # (ylabel, column names) panels
    named_states: dict = field(default_factory=dict)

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


_INPUT_NAMES = tuple(f"L{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
#: Columns every path writes besides L and the states (symgran.drivers.strain_path); no state may take these names.
TOOLKIT_COLUMNS = ("t", "T11", "T22", "T33", "T12", "T13", "T23", "p", "J", "gamma", "step", "cycle", "inner_cycle")


class ModelBuilder:
    """Collects one model's pieces in the order a derivation states them.

    The state is what the derivation declares, group by group
    (:meth:`scalar_state`, :meth:`tensor_state`), in that order; the input is
    the velocity gradient L, row-major, for every model.
    """

    def __init__(self, name: str, doc: str = ""):
        if not name.isidentifier():
            raise SpecError(f"model name {name!r} must be a Python identifier")
        self.name = name
        self.doc = doc
        self._groups: list = []
        self.inputs = tuple(
            Quantity(n, sp.Symbol(n, real=True), "1/s", f"velocity gradient dv{n[1]}/dx{n[2]}")
            for n in _INPUT_NAMES
        )
        self._parameters: list[Parameter] = []
        self._density = None
        self._energy = None
        self._elastic: dict[str, sp.Expr] = {}
        self._elastic_given = False
        self._inelastic: dict[str, sp.Expr] = {}
        self._stress_override = None
        self._outputs: list[tuple[Quantity, sp.Expr]] = []
        self._laws: list[Law] = []
        self._stress_cache = None
        self._definitions: list[Definition] = []
        self._certificate = None
        self._distortional: dict[str, sp.Expr] = {}
        self._singular_points: list[SingularPoint] = []
        self._branches: list[tuple[str, str]] = []
        self._smooth_where = ""
        self._columns = None
        self._plots: list[tuple[str, tuple]] = []
        self._named_states: dict[str, tuple] = {}

    # -- state ------------------------------------------------------------
    @property
    def states(self) -> tuple:
        out = []
        for g in self._groups:
            if isinstance(g, ScalarState):
                out.append(Quantity(g.name, g.symbol, g.unit, g.doc))
            else:
                out += [Quantity(n, s, g.unit, f"component {n} of {g.name} ({g.doc})")
                        for n, s in zip(g.components, g.symbols)]
        return tuple(out)

    def _new_names(self, names):
        taken = ({q.name for q in self.states} | {p.name for p in self._parameters} | set(_INPUT_NAMES)
                 | set(TOOLKIT_COLUMNS))
        for n in names:
            if not (isinstance(n, str) and n.isidentifier()):
                raise SpecError(f"state name {n!r} must be a Python identifier")
            if n in taken or names.count(n) > 1:
                raise SpecError(f"state name {n!r} is already used (states, parameters, L11 ... L33 and the "
                                f"toolkit's columns {', '.join(TOOLKIT_COLUMNS)} must differ)")

    def scalar_state(self, name, doc="", unit="1", *, kinematics, lower=None, upper=None, lower_open=True,
                     upper_open=True, reference=0.0, initial=None, sample=(), smooth=(), aliases=None) -> sp.Symbol:
        """Declare one scalar state (see :mod:`symgran.symbolic.states`); returns its symbol.

        ``kinematics``: "volumetric" (elastic rate x tr L) or "internal" (elastic rate 0), checked
        against the elastic rates at :meth:`build`.  ``lower``/``upper``: the admissible interval,
        numbers or expressions of parameters; ``sample``: the pieces ``symgran verify`` draws from
        (required); ``smooth``: pieces away from kinks for the Jacobian check (default ``sample``);
        ``aliases``: ``{"strain": "1 - strain"}`` lets an initial table give the state through another
        quantity.
        """
        self._new_names([name])
        if kinematics not in SCALAR_KINEMATICS:
            raise SpecError(f"state {name!r}: kinematics must be one of {SCALAR_KINEMATICS}, not {kinematics!r}")
        if not sample:
            raise SpecError(f"state {name!r}: needs sample=[...] (uniform, log_gap): the domain symgran verify samples")
        numeric_lower = isinstance(lower, (int, float))
        positive = numeric_lower and (lower > 0 or (lower == 0 and lower_open))
        sym = sp.Symbol(name, positive=True) if positive else sp.Symbol(name, real=True)
        self._groups.append(ScalarState(name, sym, unit, doc, kinematics, lower, upper, lower_open, upper_open,
                                        float(reference), None if initial is None else float(initial),
                                        tuple(sample), tuple(smooth), tuple((aliases or {}).items())))
        return sym

    def tensor_state(self, name, components, doc="", unit="1", spread=(1e-4, 1.0), smooth_spread=0.01) -> sp.Matrix:
        """Declare a unimodular symmetric positive-definite tensor state (as B̄e of (9)), stored as the
        six ``components`` in the order 11 22 33 12 13 23; returns it as a symmetric matrix."""
        components = tuple(components)
        if len(components) != 6:
            raise SpecError(f"tensor state {name!r}: needs six component names (11 22 33 12 13 23)")
        if any(isinstance(g, TensorState) for g in self._groups):
            raise SpecError(f"tensor state {name!r}: a model has at most one unimodular tensor state")
        self._new_names(list(components))
        syms = tuple(sp.Symbol(n, real=True) for n in components)
        g = TensorState(name, components, syms, unit, doc, tuple(spread), float(smooth_spread))
        self._groups.append(g)
        return g.matrix()

    def state(self, name: str) -> sp.Symbol:
        for q in self.states:
            if q.name == name:
                return q.symbol
        raise SpecError(f"no state named {name!r}; states are {tuple(q.name for q in self.states)}")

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

    def branch(self, label: str, condition: str):
        """A region the falsification of D >= 0 must sample (``symgran verify`` fails when none
        falls in it): ``condition`` over state, input, output and parameter names, e.g.
        ``"Gamma > 0 and q < q_max"`` (read by ``symgran.runtime.conditions``)."""
        if not label or any(b[0] == label for b in self._branches):
            raise SpecError(f"branch {label!r}: the label must be new and not empty")
        self._branches.append((label, str(condition)))

    def smooth_where(self, condition: str):
        """Where the model is smooth, with margins from every kink: the Jacobian check of
        ``symgran verify`` compares with finite differences only at sampled points where
        ``condition`` holds (same names as :meth:`branch`)."""
        self._smooth_where = str(condition)

    def columns(self, *names):
        """The outputs (and energetics: ``dissipation``) a path's CSV writes after the states, in
        order; default: every output, then ``dissipation``."""
        self._columns = tuple(names)

    def plot(self, ylabel: str, *names):
        """A panel of a path's figure: these columns against time (default: one panel per state)."""
        self._plots.append((ylabel, tuple(names)))

    def named_state(self, name: str, values: dict, doc: str = ""):
        """A state an initial table may name (``state = "name"``): every component by name."""
        if not name.isidentifier() or name in self._named_states:
            raise SpecError(f"named state {name!r}: must be a new identifier")
        names = [q.name for q in self.states]
        if sorted(values) != sorted(names):
            raise SpecError(f"named state {name!r}: give exactly the states {', '.join(names)}")
        self._named_states[name] = (tuple(float(values[n]) for n in names), doc)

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
        self._elastic_given = True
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
        if what == "elastic" and not self._elastic_given:
            raise SpecError("missing piece: elastic rates (call set_elastic_rates)")

    def gradient_of_energy(self):
        self._require("energy")
        return [guards.derivative(self._energy, s) for s in (q.symbol for q in self.states)]

    def energy_rate_along(self, rates: dict):
        """ρ ∂Σ/∂x · ẋ for the given partial rates (missing states: zero rate)."""
        self._require("density")
        grad = dict(zip((q.name for q in self.states), self.gradient_of_energy()))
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
        T_full = ∂(ρ ∂Σ/∂x·ẋ_el)/∂L and T = sym(T_full) (for the paper's energy (18), its (13)).
        The skew part, zero for an objective energy, is kept for verification.
        """
        if self._stress_override is not None:
            return self._stress_override
        if self._stress_cache is None:
            self._require("elastic")
            power = self.energy_rate_along(self._elastic)
            # expand: the deviatoric parts' traces then cancel exactly (p = 0 exactly at zero volumetric strain)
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
        if not self._groups:
            raise SpecError("missing piece: states (declare them with scalar_state and tensor_state)")
        for what in ("density", "energy", "elastic"):
            self._require(what)
        names = [q.name for q in self.states]
        T = self.stress()
        skew = self._stress_cache[1] if self._stress_override is None else sp.zeros(3, 3)
        allowed = {q.symbol for q in self.states} | {q.symbol for q in self.inputs} | {
            p.symbol for p in self._parameters} | {d.symbol for d in self._definitions}
        elastic = tuple(self._elastic.get(n, sp.Integer(0)) for n in names)
        inelastic = tuple(self._inelastic.get(n, sp.Integer(0)) for n in names)
        for label, exprs in (("density", [self._density]), ("energy", [self._energy]),
                             ("elastic rate", elastic), ("inelastic rate", inelastic),
                             ("stress", list(T))):
            for e in exprs:
                stray = sp.sympify(e).free_symbols - allowed
                if stray:
                    names_ = ", ".join(sorted(str(s) for s in stray))
                    raise SpecError(f"{label} uses undeclared symbols: {names_}")
        self._check_kinematics(dict(zip(names, elastic)))
        self._check_texts()
        return ModelSpec(
            name=self.name, doc=self.doc, states=self.states, inputs=self.inputs,
            parameters=tuple(self._parameters), density=self._density, energy=self._energy,
            elastic_rate=elastic, inelastic_rate=inelastic, stress=T, stress_skew=skew,
            outputs=tuple(self._outputs), laws=tuple(self._laws),
            stress_is_derived=self._stress_override is None,
            definitions=tuple(self._definitions), certificate=self._certificate,
            distortional_rate=tuple(self._distortional.get(n, sp.Integer(0)) for n in names),
            singular_points=tuple(self._singular_points),
            groups=tuple(self._groups), branches=tuple(self._branches), smooth_where=self._smooth_where,
            columns=self._columns if self._columns is not None else tuple(q.name for q, _ in self._outputs)
            + ("dissipation",),
            plots=tuple(self._plots), named_states=dict(self._named_states),
        )

    def _check_kinematics(self, elastic):
        """Each group's elastic rate is the one its kinematics names (the material-point update's
        exact elastic predictor relies on it)."""
        trL = sum(self.L[i, i] for i in range(3))
        for g in self._groups:
            if isinstance(g, ScalarState):
                expected = g.symbol * trL if g.kinematics == "volumetric" else sp.Integer(0)
                pairs = [(g.name, elastic[g.name], expected)]
            else:
                B, Lp = g.matrix(), t.dev(self.L)
                rate = t.symmetric_components(t.matmul(Lp, B) + t.matmul(B, Lp.T))
                pairs = [(n, elastic[n], r) for n, r in zip(g.components, rate)]
            for n, given, expected in pairs:
                if sp.expand(sp.sympify(given) - expected) != 0:
                    raise SpecError(f"elastic rate of {n!r} is {given}, but its group's kinematics "
                                    f"({getattr(g, 'kinematics', 'distortion')}) gives {sp.expand(expected)}")

    def _check_texts(self):
        """Every condition and parameter expression names only known quantities."""
        from ..runtime.conditions import ConditionError, names_in
        known = ({q.name for q in self.states} | set(_INPUT_NAMES) | {q.name for q, _ in self._outputs}
                 | {p.name for p in self._parameters})
        params = {p.name for p in self._parameters}
        texts = [(f"branch {label!r}", c, known) for label, c in self._branches]
        if self._smooth_where:
            texts.append(("smooth_where", self._smooth_where, known))
        for g in self._groups:
            if isinstance(g, ScalarState):
                values = [g.lower, g.upper] + [v for piece in g.sample + g.smooth for v in piece[1:4]]
                texts += [(f"state {g.name!r} bound or sample", v, params) for v in values if isinstance(v, str)]
                texts += [(f"state {g.name!r} alias {a!r}", e, {a}) for a, e in g.aliases]
        for where, text, allowed in texts:
            try:
                unknown = sorted(names_in(text) - allowed)
            except ConditionError as exc:
                raise SpecError(f"{where}: {exc}") from exc
            if unknown:
                raise SpecError(f"{where}: {text!r} uses unknown names {', '.join(unknown)}")
        outputs_known = {q.name for q, _ in self._outputs} | {"stress_power", "energy_rate", "dissipation"}
        for n in self._columns or ():
            if n not in outputs_known:
                raise SpecError(f"columns: {n!r} is neither an output nor stress_power/energy_rate/dissipation")
        columns_known = outputs_known | {q.name for q in self.states} | set(_INPUT_NAMES) | {
            "T11", "T22", "T33", "T12", "T13", "T23", "p", "J", "gamma"}
        for ylabel, names in self._plots:
            unknown = [n for n in names if n not in columns_known]
            if unknown:
                raise SpecError(f"plot {ylabel!r}: unknown columns {', '.join(unknown)}")
