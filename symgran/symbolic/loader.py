"""Load derivation files: each ``derivations/<name>.py`` defines ``model()``."""
from __future__ import annotations

import hashlib
import importlib.util
import traceback
from pathlib import Path

from .spec import ModelSpec, SpecError

__all__ = ["DerivationError", "derivation_files", "load_derivation_module", "load_model", "load_model_spec", "load_sibling",
           "source_hash"]


class DerivationError(RuntimeError):
    """A derivation file could not be loaded; the message names file and cause."""


def derivation_files(directory: Path) -> dict[str, Path]:
    directory = Path(directory)
    if not directory.is_dir():
        raise DerivationError(f"derivations folder {directory} does not exist")
    return {p.stem: p for p in sorted(directory.glob("*.py")) if not p.name.startswith("_")}


def load_derivation_module(path: Path):
    path = Path(path).resolve()
    name = f"symgran_derivation_{path.parent.name}_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # report which file, what, and where
        tb = traceback.extract_tb(exc.__traceback__)
        line = next((f.lineno for f in reversed(tb) if Path(f.filename).resolve() == path), None)
        if isinstance(exc, SyntaxError) and exc.filename and Path(exc.filename).resolve() == path:
            line = exc.lineno
        where = f"{path.name}" + (f", line {line}" if line else "")
        raise DerivationError(f"{where}: {type(exc).__name__}: {exc}") from exc
    return module


def load_sibling(this_file, stem):
    """Load another derivation file of the same folder (for variants)."""
    return load_derivation_module(Path(this_file).with_name(f"{stem}.py"))


def load_model_spec(path: Path) -> ModelSpec:
    return load_model(path)[0]


def load_model(path: Path):
    """(spec, source files): the derivation file and the sibling files it loaded (variants)."""
    path = Path(path)
    module = load_derivation_module(path)
    if not callable(getattr(module, "model", None)):
        raise DerivationError(f"{path.name}: missing piece: a function model() returning a ModelSpec")
    try:
        spec = module.model()
    except SpecError as exc:
        raise DerivationError(f"{path.name}: {exc}") from exc
    except Exception as exc:
        tb = traceback.extract_tb(exc.__traceback__)
        frames = [f for f in tb if Path(f.filename).parent.resolve() == path.parent.resolve()]
        where = f"{Path(frames[-1].filename).name}, line {frames[-1].lineno}" if frames else path.name
        raise DerivationError(f"{path.name}: model() failed at {where}: {type(exc).__name__}: {exc}") from exc
    if not isinstance(spec, ModelSpec):
        raise DerivationError(f"{path.name}: model() returned {type(spec).__name__}, not a ModelSpec")
    if spec.name != path.stem:
        raise DerivationError(f"{path.name}: model() is named {spec.name!r}; it must be named {path.stem!r}")
    siblings = [Path(v.__file__) for v in vars(module).values()
                if getattr(v, "__file__", None) and Path(v.__file__).resolve().parent == path.resolve().parent]
    return spec, [path] + siblings


def source_hash(paths) -> str:
    h = hashlib.sha256()
    for p in sorted({Path(p).resolve() for p in paths}, key=lambda q: q.name):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()
