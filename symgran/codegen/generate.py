"""``symgran generate``: derivations/*.py -> generated/<model>_{numpy,casadi}.py and <model>_c.c.

All models are rendered in memory first; files are written only when every
model succeeded, so a broken derivation leaves ``generated/`` untouched.
Output is deterministic: fixed cse order, sorted inputs, no timestamps, and
the CLI pins ``PYTHONHASHSEED=0`` for the generating process.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from ..symbolic.derive import derive
from ..symbolic.loader import derivation_files, load_model, source_hash
from .programs import build_programs
from .render import header, render_c, render_casadi, render_numpy

__all__ = ["GenerateError", "default_derivations_dir", "default_generated_dir", "render_models", "write_models",
           "check_models", "toolkit_hash", "INIT_TEXT"]

PROJECT_ROOT = Path(__file__).resolve().parents[2]

INIT_TEXT = '"""Generated model code.  Written by `symgran generate`; do not edit by hand."""\n'


class GenerateError(RuntimeError):
    pass


def default_derivations_dir() -> Path:
    return PROJECT_ROOT / "derivations"


def default_generated_dir() -> Path:
    return PROJECT_ROOT / "generated"


def _versions():
    out = {}
    for pkg in ("symgran", "sympy", "casadi"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def toolkit_hash() -> str:
    """Hash of the toolkit code that shapes generated output (symbolic + codegen)."""
    h = hashlib.sha256()
    base = Path(__file__).resolve().parents[1]
    for sub in ("symbolic", "codegen"):
        for p in sorted((base / sub).glob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@dataclass(frozen=True)
class Rendered:
    model: str
    files: dict  # file name -> text


def render_model(path: Path, command: str, out_dir: Path | None = None) -> Rendered:
    """``out_dir``: where the files will live; they record the derivation file's path relative to
    it (``DERIVATION``), so that ``symgran verify NAME --generated DIR`` finds the derivation."""
    spec, sources = load_model(path)   # a variant's sources include the base it loads
    out_dir = Path(out_dir) if out_dir is not None else default_generated_dir()
    derivation = Path(os.path.relpath(Path(path).resolve(), out_dir.resolve())).as_posix()
    src_hash = source_hash(sources)
    label = f"{path.parent.name}/{path.name}" + "".join(
        f" + {Path(s).parent.name}/{Path(s).name}" for s in sorted({Path(s).name for s in sources[1:]}))
    d = derive(spec)
    progs = build_programs(d)
    versions = _versions()
    th = toolkit_hash()
    files = {}
    for backend, render in (("numpy", render_numpy), ("casadi", render_casadi)):
        head = header(spec.name, label, src_hash, th, versions, command, backend)
        files[f"{spec.name}_{backend}.py"] = render(d, progs, head, src_hash, derivation)
    files[f"{spec.name}_c.c"] = render_c(d, progs, header(spec.name, label, src_hash, th, versions, command, "C"),
                                         src_hash)
    return Rendered(spec.name, files)


def _select(derivations: Path, models):
    files = derivation_files(derivations)
    if not models:
        return files
    missing = [m for m in models if m not in files]
    if missing:
        raise GenerateError(f"no derivation file for model(s) {', '.join(missing)} in {derivations} "
                            f"(found: {', '.join(files) or 'none'})")
    return {m: files[m] for m in models}


def render_models(derivations: Path, models=(), command="symgran generate", out_dir=None) -> dict:
    out = {}
    for name, path in _select(Path(derivations), models).items():
        out.update(render_model(path, command, out_dir).files)
    return out


def write_models(derivations: Path, out_dir: Path, models=(), command="symgran generate") -> list:
    files = render_models(derivations, models, command, out_dir)  # raises before anything is written
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    init = out_dir / "__init__.py"
    if not init.exists() or init.read_text() != INIT_TEXT:
        init.write_text(INIT_TEXT)
    written = []
    for name, text in files.items():
        target = out_dir / name
        if not target.exists() or target.read_text() != text:
            target.write_text(text)
        written.append(target)
    return written


def check_models(derivations: Path, out_dir: Path, models=(), command="symgran generate") -> list:
    """Names of stale, missing or orphaned files; empty when generated/ is current."""
    files = render_models(derivations, models, command, out_dir)
    out_dir = Path(out_dir)
    problems = []
    for name, text in files.items():
        target = out_dir / name
        if not target.exists():
            problems.append(f"{target}: missing")
        elif target.read_text() != text:
            problems.append(f"{target}: stale (differs from what derivations/ generates)")
    if not models:
        known = set(files) | {"__init__.py"}
        for p in sorted([*out_dir.glob("*.py"), *out_dir.glob("*.c")]):
            if p.name not in known:
                problems.append(f"{p}: orphaned (no derivation file generates it)")
    return problems
