"""Read a load path from TOML (the format: docs/load-paths.md).

Every error names the file, the line and the key: unknown keys, a component
both prescribed and freed, a missing duration, free directions that do not
match the held quantities, malformed prescriptions.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path as _FsPath

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:      # Python 3.10
    import tomli as tomllib

from derivations import DEFAULT_MODEL

from ..structures.layer import Layer, LayerError
from ..structures.profile_start import profile_at
from .positions import Positions
from .spec import (HELD_NAMES, L_NAMES, MAX_REPEAT_DEPTH, SPIN_NAMES, Block, Constant, Expression,
                   Hold, Path, PathSpecError, Ramp, RampTo, Rate, Repeat, Step, Table, where)

__all__ = ["read_path", "parse_path"]

TOP_KEYS = {"title", "model", "engine", "samples", "substeps", "rtol", "atol", "parameters", "initial", "block", "layer",
            "step"}
BLOCK_KEYS = {"H", "rho_b", "udot0", "u0"}
LAYER_KEYS = {f.name for f in dataclasses.fields(Layer)} - {"source"}
STEP_KEYS = ({"label", "duration", "free", "until", "samples"} | set(L_NAMES) | set(SPIN_NAMES) | {"J"}
             | set(HELD_NAMES))
REPEAT_KEYS = {"label", "repeat", "step", "until", "samples"}


def read_text(filename, error=PathSpecError, what="a path"):
    """The text of a TOML file, or ``error`` naming the file: unreadable, or not UTF-8."""
    filename = _FsPath(filename)
    try:
        return filename.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{filename}: cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise error(f"{filename}: not UTF-8 text (byte {exc.start}); {what} is a TOML file") from exc


def read_input(filename, parse, error, what):
    """``parse(text, source, folder)`` of a TOML input file (a sweep, a fit) that names other files
    relative to its own folder; an unreadable file raises ``error``."""
    filename = _FsPath(filename)
    return parse(read_text(filename, error, what), str(filename), filename.resolve().parent)


def load_toml(text, source, error, top_keys):
    """(the table of ``text``, ``at(section, key)`` -> "file:line") for a TOML input file whose top-level
    keys must be among ``top_keys``; a parse error or an unknown key raises ``error``."""
    positions = Positions(text.splitlines())
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {exc}") from exc

    def at(section, key=None):
        line = positions.section_line(section, key)
        return f"{source}:{line}" if line else source

    for key in data:
        if key not in top_keys:
            raise error(f"{at(None, key)}: unknown key {key!r}; known: {', '.join(sorted(top_keys))}")
    return data, at, positions


def finite_number(value, what, error):
    """``value`` as a float when it is a finite number (never a boolean), else ``error`` naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise error(f"{what}: must be a finite number; got {value!r}")
    return float(value)


def bounds_table(table, what, error):
    """(names, ((low, high), ...)) of a TOML table {name = [low, high], ...} with low < high, finite;
    ``what`` names the table in errors ("file:line: fit.parameters")."""
    if not isinstance(table, dict) or not table:
        raise error(f"{what} = {{name = [low, high], ...}}")
    bounds = []
    for name, pair in table.items():
        where = f"{what}.{name}"
        if not isinstance(pair, list) or len(pair) != 2:
            raise error(f"{where}: [low, high]; got {pair!r}")
        lo, hi = (finite_number(v, where, error) for v in pair)
        if not lo < hi:
            raise error(f"{where}: low < high; got [{lo!r}, {hi!r}]")
        bounds.append((lo, hi))
    return tuple(table), tuple(bounds)


def read_path(filename) -> Path:
    """The path in ``filename``; a layer's start profile is read relative to the file's folder."""
    return parse_path(read_text(filename), str(filename), _FsPath(filename).resolve().parent)


def _layer_table(table, folder, at, named):
    """The [layer] table, a start profile's file resolved against ``folder``; a layer started from a
    profile file takes its height and cell count from the file where the table gives none."""
    start = table.get("start")
    if isinstance(start, dict) and isinstance(start.get("profile"), str):
        file = _FsPath(start["profile"])
        start = table["start"] = {**start, "profile": str(file if folder is None else _FsPath(folder) / file)}
        if "height" not in table or "cells" not in table:
            try:
                _, cells = profile_at(start["profile"], start.get("t"), named)
            except LayerError as exc:
                raise PathSpecError(f"{at}: layer.{str(exc).removeprefix(named + ': ')}") from exc
            table.setdefault("height", float(np.sum(cells["dy"])))
            table.setdefault("cells", len(cells["dy"]))
    for key in ("height", "cells"):
        if key not in table:
            raise PathSpecError(f"{at}: [layer] needs {key}")
    return table


def _at(source, positions, section, key):
    line = positions.section_line(section, key)
    return f"{source}:{line}" if line else source


def _number(value, what):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PathSpecError(f"{what} must be a number; got {value!r}")
    if not math.isfinite(value):
        raise PathSpecError(f"{what} must be a finite number; got {value!r}")
    return float(value)


def _prescription(value, what):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return Constant(_number(value, what))
    if isinstance(value, dict) and len(value) == 1:
        (kind, arg), = value.items()
        if kind == "ramp":
            if not (isinstance(arg, list) and len(arg) == 2):
                raise PathSpecError(f"{what}: ramp = [start, end]; got {arg!r}")
            return Ramp(_number(arg[0], f"{what}.ramp[0]"), _number(arg[1], f"{what}.ramp[1]"))
        if kind == "table":
            if not (isinstance(arg, list) and arg and all(isinstance(r, list) and len(r) == 2 for r in arg)):
                raise PathSpecError(f"{what}: table = [[time since step start, value], ...]; got {arg!r}")
            try:
                return Table(tuple((_number(a, f"{what}.table"), _number(b, f"{what}.table")) for a, b in arg))
            except PathSpecError as exc:
                raise PathSpecError(f"{what}: {exc}") from exc
        if kind == "expr":
            if not isinstance(arg, str):
                raise PathSpecError(f"{what}: expr must be a string; got {arg!r}")
            return Expression(arg, what)
    raise PathSpecError(f"{what}: give a number (constant), {{ramp = [a, b]}}, {{table = [[tau, v], ...]}} or "
                        f"{{expr = \"...\"}}; got {value!r}")


def _held(value, what):
    if value == "hold":
        return Hold()
    if isinstance(value, dict) and len(value) == 1:
        (kind, arg), = value.items()
        if kind == "ramp_to":
            return RampTo(_number(arg, f"{what}.ramp_to"))
        if kind == "rate":
            return Rate(_number(arg, f"{what}.rate"))
    raise PathSpecError(f"{what}: a held quantity is \"hold\", {{ramp_to = value in Pa}} or {{rate = Pa/s}}; "
                        f"got {value!r}")


def _steps(raw_steps, source, positions, index, chain):
    """The [[step]] tables at ``index`` (an index path; ``chain`` the repeats around them): Step, or
    Repeat for a table with ``repeat = count`` and its own [[...step]] tables."""
    steps = []
    for n, raw in enumerate(raw_steps):
        if not isinstance(raw, dict):
            raise PathSpecError(f"{source}: [[step]] entries must be tables; got {raw!r}")
        label = str(raw.get("label", ""))
        is_repeat = "repeat" in raw or "step" in raw
        stub = Repeat(count=1, steps=[], label=label) if is_repeat else Step(duration=1.0, label=label)

        def at(key, n=n, stub=stub):
            return where(source, index + (n,), chain + (stub,), positions, key)

        if is_repeat:
            if len(index) + 1 > MAX_REPEAT_DEPTH:
                raise PathSpecError(f"{at(None)}: repeats nest only {MAX_REPEAT_DEPTH - 1} level deep")
            for key in raw:
                if key not in REPEAT_KEYS:
                    raise PathSpecError(f"{at(key)}: unknown key {key!r}; a repeat takes repeat (the number of "
                                        "cycles), label, until, samples and its [[step]] tables")
            if "repeat" not in raw or not isinstance(raw.get("step"), list) or not raw["step"]:
                raise PathSpecError(f"{at(None)}: a repeat needs repeat = <number of cycles> and at least one "
                                    "step of its own ([[step.step]] in TOML)")
            until = raw.get("until", {})
            if not isinstance(until, dict):
                raise PathSpecError(f"{at('until')}: until = {{steady_cycle = tolerance}} or {{quantity = value}}")
            body = _steps(raw["step"], source, positions, index + (n,), chain + (stub,))
            steps.append(Repeat(count=raw["repeat"], steps=body, until=dict(until), label=label,
                                samples=raw.get("samples")))
            continue
        for key in raw:
            if key not in STEP_KEYS:
                raise PathSpecError(f"{at(key)}: unknown key {key!r}; a step takes duration, until, label, free, "
                                    "samples, L11..L33, W12/W13/W23, J, T11..T23 and p")
        if "duration" not in raw:
            raise PathSpecError(f"{at(None)}: needs a duration in s (with `until`, the longest it may run)")
        L, held = {}, {}
        for key, value in raw.items():
            if key in L_NAMES or key in SPIN_NAMES or key == "J":
                L[key] = _prescription(value, f"{at(key)}: {key}")
            elif key in HELD_NAMES:
                held[key] = _held(value, f"{at(key)}: {key}")
        free = raw.get("free", {})
        if not isinstance(free, dict):
            raise PathSpecError(f"{at('free')}: free = {{T11 = [[...], [...], [...]], ...}}, one 3x3 direction "
                                "per held quantity")
        for key, M in free.items():
            if not (isinstance(M, list) and len(M) == 3 and all(isinstance(r, list) and len(r) == 3 for r in M)):
                raise PathSpecError(f"{at('free')}: free.{key} must be a 3x3 matrix; got {M!r}")
        until = raw.get("until", {})
        if not isinstance(until, dict):
            raise PathSpecError(f"{at('until')}: until = {{quantity = value}} or {{steady = tolerance}}")
        steps.append(Step(duration=raw["duration"] if not isinstance(raw["duration"], bool) else None, L=L,
                          held=held, free={k: [[_number(v, f"{at('free')}: free.{k}") for v in r] for r in M]
                                           for k, M in free.items()},
                          until=dict(until), label=label, samples=raw.get("samples")))
    return steps


def parse_path(text: str, source: str = "<path>", folder=None) -> Path:
    lines = text.splitlines()
    positions = Positions(lines)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PathSpecError(f"{source}: not valid TOML: {exc}") from exc
    for key in data:
        if key not in TOP_KEYS:
            raise PathSpecError(f"{_at(source, positions, None, key)}: unknown key {key!r}; known: "
                                f"{', '.join(sorted(TOP_KEYS))}")
    # the keys of [initial] are the model's: checked when the path runs (Path.validate(model=...))
    for section, known in (("initial", None), ("block", BLOCK_KEYS), ("layer", LAYER_KEYS)):
        table = data.get(section, {})
        if not isinstance(table, dict):
            raise PathSpecError(f"{_at(source, positions, None, section)}: [{section}] must be a table")
        for key in table:
            if known is not None and key not in known:
                raise PathSpecError(f"{_at(source, positions, section, key)}: unknown key {section}.{key}; known: "
                                    f"{', '.join(sorted(known))}")
    raw_steps = data.get("step", [])
    if not isinstance(raw_steps, list) or not raw_steps:
        raise PathSpecError(f"{source}: a path needs at least one [[step]]")
    steps = _steps(raw_steps, source, positions, (), ())
    block = None
    if "block" in data:
        b = data["block"]
        for key in ("H", "rho_b"):
            if key not in b:
                raise PathSpecError(f"{_at(source, positions, 'block', None)}: [block] needs {key}")
        block = Block(**{k: _number(v, f"{_at(source, positions, 'block', k)}: block.{k}") for k, v in b.items()})
    layer = None
    if "layer" in data:
        named = f"{source}: layer"
        table = _layer_table(dict(data["layer"]), folder, _at(source, positions, "layer", None), named)
        if "v" in table and not isinstance(table["v"], (int, float)):       # a prescription, as of an L component
            table["v"] = _prescription(table["v"], f"{_at(source, positions, 'layer', 'v')}: layer.v")
        try:
            layer = Layer(**table, source=named)
        except LayerError as exc:           # named at the line of the key it is about
            said = str(exc).removeprefix(named + ": ")
            key = said.split(" ", 1)[0].split(".", 1)[0]
            raise PathSpecError(f"{_at(source, positions, 'layer', key if key in LAYER_KEYS else None)}: "
                                f"layer.{said}") from exc
    path = Path(steps=steps, model=data.get("model", DEFAULT_MODEL), parameters=data.get("parameters", {}),
                initial=data.get("initial"), block=block, layer=layer,
                samples=data.get("samples", 4000), rtol=data.get("rtol"), atol=data.get("atol", 1e-12),
                substeps=data.get("substeps", 10), engine=data.get("engine"),
                title=data.get("title", ""), source=source, lines=lines, positions=positions)
    return path.validate()
