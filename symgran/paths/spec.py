"""Load paths as data: the same objects from Python or from a TOML file (format: docs/load-paths.md).

A :class:`Path` names its model, parameter overrides, initial state and a list
of :class:`Step`.  Each step lasts ``duration`` seconds (with ``until``, the
longest it may run) and prescribes, per component:

* a velocity-gradient component ``L11`` ... ``L33`` [1/s], a spin ``W12``,
  ``W13``, ``W23`` [1/s] (used where the symmetric part is freed), or the total
  dilatation ``J`` (then L11 = L22 = L33 = J'/(3J)); each as a
  :class:`Constant`, a :class:`Ramp` over the step, a :class:`Table` of
  (time since step start, value) rows -- two rows at one time make a jump --
  or an :class:`Expression` in ``t`` (global time) and ``tau`` (time since the
  step started);
* or a held quantity ``T11`` ... ``T23`` or ``p`` [Pa]: :class:`Hold` (keep
  the value at the step start), :class:`RampTo` (linear to a value over the
  step) or :class:`Rate` (a constant rate, Pa/s).  Holding T_ij frees D_ij,
  holding ``p`` frees the volumetric rate along I; ``free`` gives explicit
  directions instead, one 3x3 matrix per held quantity.

A :class:`Repeat` runs its steps ``count`` times in turn (a cycle); a repeat
may hold one more level of repeats.  Its ``until`` ends the whole repetition:
``steady_cycle`` (no state changed by more than the tolerance from one cycle's
end to the next) or a quantity reached at a cycle's end.  Steps inside a
repeat are the same objects in every cycle, so reading, checking and building
cost what one cycle costs.

Every check here raises :class:`PathSpecError`, naming the step (the repeat and
its cycle), the key and, for a TOML file, the line.  What depends on the model --
the keys of [initial] and the quantities ``until`` may name -- is checked when
the path is validated with its model (``Path.validate(model=...)``, as
``run_path`` does): they come from the model's metadata.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from derivations import DEFAULT_MODEL

from ..drivers.rates import STRESS_INDEX, FreeDirections
from ..drivers.strain_path import csv_columns
from ..runtime.validate import InvalidInputError
from .expressions import ExpressionError, compile_expression
from ..structures.layer import Layer
from ..structures.layer_run import until_keys as layer_until_keys
from .positions import Positions

__all__ = ["PathSpecError", "Constant", "Ramp", "Table", "Expression", "Hold", "RampTo", "Rate", "Step", "Repeat",
           "Block", "Path", "L_NAMES", "SPIN_NAMES", "HELD_NAMES", "MAX_REPEAT_DEPTH", "until_columns"]

L_NAMES = tuple(f"L{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
SPIN_NAMES = ("W12", "W13", "W23")
HELD_NAMES = tuple(STRESS_INDEX) + ("p",)
MAX_REPEAT_DEPTH = 2          # a repeat, and one more inside it
MAX_SAMPLES = 10_000_000      # output points of a path: about 3 GB of rows; more is surely a typo


def until_columns(model) -> tuple:
    """The quantities an ``until`` may name on ``model``: its CSV columns and its other outputs."""
    return tuple(dict.fromkeys([*csv_columns(model), *model.output_names]))


class PathSpecError(InvalidInputError):
    """A load path that cannot run as written; the message names the key (and the line of a TOML file).

    An ``InvalidInputError``, the one class for bad input everywhere in symgran's Python API."""


def is_number(value) -> bool:
    """A real number as TOML or Python gives it: int or float, never a bool or a string."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def finite_number(value, what) -> float:
    if not is_number(value) or not np.isfinite(value):
        raise PathSpecError(f"{what} must be a finite number; got {value!r}")
    return float(value)


# -- prescriptions of a velocity-gradient component (or J) over one step ------------------------

@dataclass(frozen=True)
class Constant:
    value: float

    def __post_init__(self):
        if not is_number(self.value) or not np.isfinite(self.value):
            raise PathSpecError(f"must be a finite number; got {self.value!r}")

    def expr(self, t, t_start, duration):
        return self.value

    def breakpoints(self):
        return ()


@dataclass(frozen=True)
class Ramp:
    start: float
    end: float

    def __post_init__(self):
        for name in ("start", "end"):
            finite_number(getattr(self, name), f"ramp {name}")

    def expr(self, t, t_start, duration):
        return self.start + (self.end - self.start) * (t - t_start) / duration

    def breakpoints(self):
        return ()


@dataclass(frozen=True)
class Table:
    """Rows (tau, value), tau = time since the step start, piecewise linear; the last value holds after."""

    rows: tuple

    def __post_init__(self):
        taus = [r[0] for r in self.rows]
        if len(self.rows) < 1 or taus[0] != 0.0 or any(b < a for a, b in zip(taus, taus[1:])):
            raise PathSpecError(f"table rows must start at time 0 and be non-decreasing in time; got {taus}")

    def breakpoints(self):
        return tuple(sorted({r[0] for r in self.rows if r[0] > 0}))

    def piece(self, tau_a, tau_b):
        """The Ramp on [tau_a, tau_b], an interval between breakpoints (a jump at tau_a takes its last value)."""
        return Ramp(self._value(tau_a, right=True), self._value(tau_b, right=False))

    def _value(self, tau, right):
        """Value at tau; at a row time, the last row there (``right``) or the first (a jump has two)."""
        same = [v for t, v in self.rows if t == tau]
        if same:
            return same[-1] if right else same[0]
        if tau > self.rows[-1][0]:
            return self.rows[-1][1]
        for (ta, va), (tb, vb) in zip(self.rows, self.rows[1:]):
            if ta < tau < tb:
                return va + (vb - va) * (tau - ta) / (tb - ta)
        raise PathSpecError(f"table: time {tau!r} is outside its rows")

    def expr(self, t, t_start, duration):  # only used after splitting at breakpoints
        raise PathSpecError("a table must be split at its breakpoints before it is evaluated")


@dataclass(frozen=True)
class Expression:
    text: str
    what: str = "expression"

    def __post_init__(self):
        try:
            object.__setattr__(self, "_fn", compile_expression(self.text, self.what))
        except ExpressionError as exc:
            raise PathSpecError(str(exc)) from exc

    def expr(self, t, t_start, duration):
        return self._fn(t, t - t_start)

    def breakpoints(self):
        return ()


# -- held quantities ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Hold:
    """Keep the value at the step start."""

    def target(self, value0, t, t_start, duration):
        return value0


@dataclass(frozen=True)
class RampTo:
    value: float

    def target(self, value0, t, t_start, duration):
        return value0 + (self.value - value0) * (t - t_start) / duration


@dataclass(frozen=True)
class Rate:
    rate: float

    def target(self, value0, t, t_start, duration):
        return value0 + self.rate * (t - t_start)


@dataclass(frozen=True)
class Block:
    """(82): a block of mass rho_b per unit area on a layer of height H; sets L12 = u'/H."""

    H: float
    rho_b: float
    udot0: float = 0.0
    u0: float = 0.0


@dataclass
class Step:
    duration: float
    L: dict = field(default_factory=dict)          # L11 ... L33, W12, W13, W23, J -> prescription
    held: dict = field(default_factory=dict)       # T11 ... T23, p -> Hold | RampTo | Rate
    free: dict = field(default_factory=dict)       # held name -> 3x3 direction
    until: dict = field(default_factory=dict)      # column -> value reached, or "steady" -> tolerance [1/s]
    label: str = ""
    samples: int | None = None                     # output points in this step (None: its share of the path's)
    # the runner's StrainStep of each sub-step, kept for the step's next run (``runner._piece``)
    sub_steps: dict = field(default_factory=dict, compare=False, repr=False)

    def validate(self, where, block=None, columns=None):
        """``where(key)`` returns the prefix naming the step (and the key's line in a TOML file);
        ``columns``: the quantities ``until`` may name (``until_columns`` of the model; None: not
        checked yet)."""
        if isinstance(self.duration, bool) or not (isinstance(self.duration, (int, float))
                                                   and np.isfinite(self.duration) and self.duration > 0):
            raise PathSpecError(f"{where('duration')}: needs a duration > 0 in s (with `until`, the longest it "
                                f"may run); got {self.duration!r}")
        _check_samples(self.samples, where)
        for key in self.L:
            if key not in L_NAMES + SPIN_NAMES + ("J",):
                raise PathSpecError(f"{where(key)}: unknown key {key!r}")
        for key in self.held:
            if key not in HELD_NAMES:
                raise PathSpecError(f"{where(key)}: {key!r} cannot be held; held quantities are "
                                    f"{', '.join(HELD_NAMES)}")
        for key in self.free:
            if key not in self.held:
                raise PathSpecError(f"{where('free')}: a free direction is given for {key!r}, which is not held "
                                    f"(held: {', '.join(self.held) or 'none'})")
        if self.free and set(self.free) != set(self.held):
            missing = [h for h in self.held if h not in self.free]
            raise PathSpecError(f"{where('free')}: free directions are given for {', '.join(self.free)} but not "
                                f"for {', '.join(missing)}: give one per held quantity, or none")
        if self.held:
            self._check_free(where)
        freed = self.freed_components()
        for key in self.L:
            if key in L_NAMES and key in freed:
                raise PathSpecError(f"{where(key)}: {key} is prescribed but {freed[key]} is held, which frees it")
        if "J" in self.L:
            clash = [k for k in ("L11", "L22", "L33") if k in self.L] + [k for k in ("T11", "T22", "T33", "p")
                                                                         if k in self.held]
            if clash:
                raise PathSpecError(f"{where('J')}: J prescribes L11 = L22 = L33 = J'/(3J), so {clash[0]} cannot "
                                    "also be prescribed or held")
        for key in self.L:
            if key in SPIN_NAMES:
                i, j = int(key[1]), int(key[2])
                if f"T{i}{j}" not in self.held:
                    raise PathSpecError(f"{where(key)}: the spin {key} is only used where T{i}{j} is held "
                                        f"(otherwise prescribe L{i}{j} and L{j}{i})")
        if block is not None:
            if "L12" in self.L or "L12" in freed:
                raise PathSpecError(f"{where('L12')}: the block sets L12 = u'/H; it cannot also be prescribed "
                                    "or freed")
            if self.held:
                raise PathSpecError(f"{where(next(iter(self.held)))}: the block coupling runs with strain-rate "
                                    f"steps only; held here: {', '.join(self.held)}")
        for key, value in self.until.items():
            if key == "steady":
                if not (isinstance(value, (int, float)) and value > 0):
                    raise PathSpecError(f"{where('until')}: until.steady is a tolerance in 1/s and must be > 0; "
                                        f"got {value!r}")
            elif columns is not None and key not in columns:
                raise PathSpecError(f"{where('until')}: until.{key}: unknown quantity; use one of "
                                    f"{', '.join(columns)} or steady")
            elif not is_number(value) or not np.isfinite(value):
                raise PathSpecError(f"{where('until')}: until.{key} must be a finite number; got {value!r}")

    def _check_free(self, where):
        """Directions: numbers, one nonzero 3x3 matrix per held quantity, independent of each other."""
        names = tuple(self.held)
        directions = None
        if self.free:
            directions = []
            for h in names:
                M = self.free[h]
                if not all(is_number(v) and np.isfinite(v) for row in M for v in row):
                    raise PathSpecError(f"{where('free')}: free.{h} must hold finite numbers; got {M!r}")
                if not np.any(np.asarray(M, dtype=float)):
                    raise PathSpecError(f"{where('free')}: free.{h} is zero; a free direction must move L")
                directions.append(np.asarray(M, dtype=float).reshape(9))
        try:
            FreeDirections.for_held(names, tuple(STRESS_INDEX), directions)
        except ValueError as exc:
            raise PathSpecError(f"{where('free' if self.free else names[0])}: {exc}") from exc

    def freed_components(self):
        """L component -> the held quantity that frees it (default directions only)."""
        if self.free:
            return {}
        out = {}
        for h in self.held:
            if h == "p":
                continue
            i, j = STRESS_INDEX[h]
            out[f"L{i + 1}{j + 1}"] = h
            out[f"L{j + 1}{i + 1}"] = h
        return out

    def split(self):
        """Sub-steps at every table breakpoint, so that jumps and kinks restart the integrator."""
        cuts = sorted({b for v in self.L.values() for b in v.breakpoints() if 0 < b < self.duration})
        edges = [0.0] + cuts + [float(self.duration)]
        pieces = []
        for a, b in zip(edges[:-1], edges[1:]):
            if b <= a:
                continue
            L = {k: (v.piece(a, b) if isinstance(v, Table) else v) for k, v in self.L.items()}
            pieces.append((a, b, L))
        return pieces


def _check_samples(samples, where):
    if samples is not None and (isinstance(samples, bool) or not isinstance(samples, int) or samples < 1):
        raise PathSpecError(f"{where('samples')}: samples must be an integer >= 1; got {samples!r}")


@dataclass
class Repeat:
    """``steps`` (Step or, one level down, Repeat) run ``count`` times in turn.

    ``until``: ``{"steady_cycle": tol}`` ends the repetition after the first cycle whose end
    state differs from the previous cycle's end by at most ``tol`` in every state component
    (``{"steady_cycle": {state_name: tol, ...}}``: in the states named); ``{column: value}`` ends it
    after the first cycle at whose end the column has reached the value.  ``samples``: output
    points per cycle, spread over its steps by duration (at least one each).
    """

    count: int
    steps: list
    until: dict = field(default_factory=dict)
    label: str = ""
    samples: int | None = None

    @property
    def duration(self):
        """The longest the repetition may run: ``count`` cycles."""
        return self.count * self.cycle_duration

    @property
    def cycle_duration(self):
        return sum(s.duration for s in self.steps)

    def validate(self, where, block=None, depth=1, inner_where=None, columns=None):
        """``where(key)`` names this repeat; ``inner_where(k)`` gives the ``where`` of its k-th step;
        ``columns`` as for ``Step.validate``."""
        if depth > MAX_REPEAT_DEPTH:
            raise PathSpecError(f"{where(None)}: repeats nest only {MAX_REPEAT_DEPTH - 1} level deep")
        if isinstance(self.count, bool) or not isinstance(self.count, int) or self.count < 1:
            raise PathSpecError(f"{where('repeat')}: repeat must be an integer >= 1 (the number of cycles); "
                                f"got {self.count!r}")
        if not self.steps:
            raise PathSpecError(f"{where(None)}: a repeat needs at least one step")
        _check_samples(self.samples, where)
        if self.samples is not None and self.samples < len(self.steps):
            raise PathSpecError(f"{where('samples')}: samples per cycle must be at least the number of steps in "
                                f"a cycle ({len(self.steps)}); got {self.samples!r}")
        for key, value in self.until.items():
            if key == "steady_cycle":
                tols = value if isinstance(value, dict) else {None: value}
                for name, tol in tols.items():    # the names are the model's states: checked when it runs
                    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not tol > 0:
                        raise PathSpecError(f"{where('until')}: until.steady_cycle is a tolerance > 0 (or a table "
                                            f"of them by state); got {tol!r}")
            elif columns is not None and key not in columns:
                raise PathSpecError(f"{where('until')}: until.{key}: unknown quantity; use one of "
                                    f"{', '.join(columns)} or steady_cycle")
            elif isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise PathSpecError(f"{where('until')}: until.{key} must be a finite number; got {value!r}")
        for k, step in enumerate(self.steps):
            w = inner_where(k)
            if isinstance(step, Repeat):
                step.validate(w, block, depth + 1, lambda j, k=k: inner_where(k, j), columns)
            elif isinstance(step, Step):
                step.validate(w, block, columns)
            else:
                raise PathSpecError(f"{w(None)}: a repeat holds Step or Repeat objects; got {type(step).__name__}")


ENGINE_NAMES = ("casadi", "implicit")


@dataclass
class Path:
    steps: list
    model: str = DEFAULT_MODEL
    parameters: dict = field(default_factory=dict)
    initial: dict | None = None                      # None: the model's first named state (runner.initial_state)
    block: Block | None = None
    layer: Layer | None = None                       # the cells of a layer (issue 17) in place of one point
    samples: int = 4000
    rtol: float | None = None
    atol: float = 1e-12
    substeps: int = 10                                # engine implicit: substeps per output interval
    engine: str | None = None                         # None: the command line's or the default
    title: str = ""
    source: str = ""                                  # file name, for messages
    lines: list = field(default_factory=list, repr=False)   # the TOML text, for line numbers in messages
    positions: Positions | None = field(default=None, repr=False)   # found once from ``lines``

    def at(self, section, key):
        """'file:line' of ``key`` in [section] (None: the top level) of a TOML file, or the file."""
        line = self.positions.section_line(section, key) if self.positions is not None else None
        return f"{self.source}:{line}" if line else (self.source or "path")

    def validate(self, lines=None, model=None):
        """Check the path; with ``model``, also what depends on it (the keys of [initial], the
        quantities of ``until``)."""
        if lines is not None or (self.positions is None and self.lines):
            self.positions = Positions(lines if lines is not None else self.lines)
        if not self.steps:
            raise PathSpecError(f"{self.source or 'path'}: has no steps")
        for key, value, lo, hi in (("samples", self.samples, 2, MAX_SAMPLES), ("substeps", self.substeps, 1, 10 ** 6)):
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise PathSpecError(f"{self.at(None, key)}: {key} must be an integer >= {lo} and <= {hi}; "
                                    f"got {value!r}")
        for key in ("model", "title"):
            if not isinstance(getattr(self, key), str):
                raise PathSpecError(f"{self.at(None, key)}: {key} must be a string; got {getattr(self, key)!r}")
        if self.engine is not None and self.engine not in ENGINE_NAMES:
            raise PathSpecError(f"{self.at(None, 'engine')}: engine {self.engine!r} is not one of "
                                f"{', '.join(ENGINE_NAMES)}")
        if self.rtol is not None and not (is_number(self.rtol) and 0 < self.rtol < 1):
            raise PathSpecError(f"{self.at(None, 'rtol')}: rtol must be a number in (0, 1); got {self.rtol!r}")
        if not (is_number(self.atol) and np.isfinite(self.atol) and self.atol > 0):
            raise PathSpecError(f"{self.at(None, 'atol')}: atol must be > 0 and finite; got {self.atol!r}")
        for name, table in (("parameters", self.parameters), ("initial", self.initial)):
            if name == "initial" and table is None:
                continue
            if not isinstance(table, dict):
                raise PathSpecError(f"{self.at(None, name)}: [{name}] must be a table; got {table!r}")
            for key, value in table.items():
                if name == "initial" and key == "state":
                    continue
                if not is_number(value):
                    raise PathSpecError(f"{self.at(name, key)}: {name}.{key} must be a number; got {value!r}")
        if self.block is not None:
            for key in ("H", "rho_b", "udot0", "u0"):
                value = getattr(self.block, key)
                finite_number(value, f"{self.at('block', key)}: block.{key}")
                if key in ("H", "rho_b") and not value > 0:
                    raise PathSpecError(f"{self.at('block', key)}: block.{key} must be > 0; got {value!r}")
        if self.layer is not None:
            self._check_layer_steps()
        columns = None
        if self.layer is not None:             # a layer's steps end on its series (structures.layer_run)
            columns = tuple(k for k in layer_until_keys(self.layer) if k != "steady")
        if model is not None:
            self._check_initial_keys(model)
            columns = columns or until_columns(model)
        for n, step in enumerate(self.steps):
            w = self.where_of((n,), (step,))
            if isinstance(step, Repeat):
                step.validate(w, self.block, 1, lambda *k, n=n, step=step: self.where_of(
                    (n, *k), _chain(step, k)), columns)
            elif isinstance(step, Step):
                step.validate(w, self.block, columns)
            else:
                raise PathSpecError(f"{w(None)}: a path holds Step or Repeat objects; got {type(step).__name__}")
        return self

    def _check_layer_steps(self):
        """A layer sets each cell's L itself: its steps (and repeats) give durations, labels and until."""
        if self.block is not None:
            raise PathSpecError(f"{self.at('block', None)}: a path with [layer] takes its block as layer.top = "
                                "\"block\" (with rho_b), not as [block]")
        if self.engine == "implicit":
            raise PathSpecError(f"{self.at(None, 'engine')}: a layer runs on engine casadi only")

        def check(index, chain):
            step, w = chain[-1], self.where_of(index, chain)
            if step.samples is not None:
                raise PathSpecError(f"{w('samples')}: samples: a layer's outputs are set by the path's samples "
                                    "and layer.profile_samples")
            if isinstance(step, Repeat):
                if step.until:
                    raise PathSpecError(f"{w('until')}: until: a layer's repeat runs all its cycles; end a step "
                                        "of it with the step's own until")
                for k, inner in enumerate(step.steps):
                    check((*index, k), (*chain, inner))
                return
            for what, keys in (("L", step.L), ("held", step.held), ("free", step.free)):
                if keys:
                    key = next(iter(keys))
                    raise PathSpecError(f"{w(key)}: {key}: a layer sets each cell's L from its velocities; its "
                                        "steps take duration, label and until only")
        for n, step in enumerate(self.steps):
            check((n,), (step,))

    def _check_initial_keys(self, model):
        """[initial] names a named state or the model's states (and their aliases)."""
        known = model.layout.initial_keys()
        for key in self.initial or {}:
            if key not in known:
                raise PathSpecError(f"{self.at('initial', key)}: unknown key initial.{key}; known: "
                                    f"{', '.join(sorted(known))}")

    def where_of(self, index, chain, cycles=()):
        """``where(key)`` for the step at ``index`` (an index path; ``chain`` its step and the repeats
        around it, outermost first; ``cycles`` their cycle numbers when running)."""
        return lambda key: where(self.source, index, chain, self.positions, key, cycles)


def _chain(repeat, ks):
    """The repeats and the step along the index path ``ks`` inside ``repeat``, outermost first."""
    out, node = [repeat], repeat
    for k in ks:
        node = node.steps[k]
        out.append(node)
    return tuple(out)


def where(source, index, chain, positions=None, key=None, cycles=()):
    """'file:line: step 2 (label) of step 1 (repeat label), cycle 37': the step at ``index`` (an index
    path of [[step]] tables), with the line of ``key`` in a TOML file when known."""
    if isinstance(index, int):
        index, chain = (index,), (chain,)
    line = positions.step_line(index, key) if positions is not None else None
    head = f"{source}:{line}: " if line else (f"{source}: " if source else "")
    names = []
    for depth, (n, node) in enumerate(zip(index, chain)):
        name = f"step {n + 1}" + (f" ({node.label})" if getattr(node, "label", "") else "")
        if depth < len(cycles):
            name += f", cycle {cycles[depth]}"
        names.append(name)
    return head + " of ".join(reversed(names))
