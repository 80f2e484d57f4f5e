"""The C texts of symgran's compiled libraries, and where a library built at install lives.

Two kinds of library, each one C text:

* a model's library, ``<model>_lib``: the generated kernels (``generated/<model>_c.c``), the fused
  implicit step (``dense_lu.c``, ``material_point.c``) and the CasADi external wrappers
  (``casadi_external.c``), joined by the defines that name the model's kernels and give its shape
  (``state_defines``: SG_NP, SG_NX, where its volumetric scalars and its tensor sit, read from the
  generated metadata ``STATE_GROUPS``), and the sha256 of all that text, so that a library is used
  only for the text it was built from (the model's and symgran's own C);
* the CSV formatter, ``shortest_decimal``: Ryu's power-of-5 tables, computed exactly here, and
  ``shortest_decimal.c``.

The package build (``setup.py``) compiles both for the models that ship, beside their modules, so
that nothing is compiled at first use; ``runtime.compile`` builds the same texts into the cache for
a model in a user folder, or for a packaged model regenerated after the install.  This module uses
the standard library only: the build loads it by path, before numpy or symgran are importable.

Beside every library that either builds is a record of its bytes' sha256 (``<library>.sha256``,
``write_record``), and a library is loaded only when its bytes match it (``record_mismatch``): a
truncated or replaced library would be dlopen'ed, and may crash the interpreter (SIGBUS).
"""
from __future__ import annotations

import ast
import hashlib
import importlib.machinery
import os
from pathlib import Path

__all__ = ["CSV_STEM", "RECORD_SUFFIX", "csv_formatter_text", "file_digest", "installed_library",
           "model_library_digest", "model_library_stem", "model_library_text", "parameter_count", "record_mismatch",
           "record_path", "state_defines", "state_groups", "write_record"]

HERE = Path(__file__).resolve().parent
CSV_STEM = "shortest_decimal"
RECORD_SUFFIX = ".sha256"


def model_library_stem(model_name: str) -> str:
    return f"{model_name}_lib"


def state_defines(n_p: int, groups) -> str:
    """The defines by which the fused step and the externals read a model's shape: SG_NP parameters,
    SG_NX states, SG_NVOL volumetric scalars at the indices SG_VOL_INDEX (elastic rate x tr L, as
    (6)), and SG_TENSOR, the index of the unimodular tensor's first component (as (9); -1 without
    one).  ``groups``: the generated ``STATE_GROUPS``."""
    n_x = sum(6 if g["kind"] == "unimodular_tensor" else 1 for g in groups)
    vol = [int(g["index"]) for g in groups if g["kind"] == "scalar" and g["kinematics"] == "volumetric"]
    tensor = [int(g["index"]) for g in groups if g["kind"] == "unimodular_tensor"]
    return (f"\n#define SG_NP {int(n_p)}\n#define SG_NX {n_x}\n#define SG_NVOL {len(vol)}\n"
            f"#define SG_VOL_INDEX {{{', '.join(map(str, vol or [-1]))}}}\n"
            f"#define SG_TENSOR {tensor[0] if tensor else -1}\n")


def _model_library_body(model_name: str, kernels_text: str, n_p: int, groups) -> str:
    m = model_name
    return (kernels_text
            + f"\n#define SG_INELASTIC_JAC {m}_inelastic_jac\n#define SG_RATE_PARTS {m}_rate_parts\n"
              f"#define SG_STRESS_JAC {m}_stress_jac\n#define SG_STEP_NAME {m}_material_point_step\n"
            + state_defines(n_p, groups)
            + (HERE / "dense_lu.c").read_text() + (HERE / "material_point.c").read_text()
            + f"\n#define SG_EXT(name) {m}_##name\n#define SG_RHS {m}_rhs\n"
              f"#define SG_RHS_JAC {m}_rhs_jac\n#define SG_RHS_JAC_P {m}_rhs_jac_p\n"
              f"#define SG_STRESS {m}_stress\n#define SG_STRESS_JAC_P {m}_stress_jac_p\n"
              f"#define SG_STRESS_RATE {m}_stress_rate\n#define SG_STRESS_RATE_JAC {m}_stress_rate_jac\n"
              f"#define SG_ENERGETICS {m}_energetics\n#define SG_ENERGETICS_JAC {m}_energetics_jac\n"
            + (HERE / "casadi_external.c").read_text())


def model_library_digest(model_name: str, kernels_text: str, n_p: int, groups) -> str:
    """sha256 of a model library's C text (all of it but this record), which the library carries as
    ``<model>_library_sha256``."""
    return hashlib.sha256(_model_library_body(model_name, kernels_text, n_p, groups).encode()).hexdigest()


def model_library_text(model_name: str, kernels_text: str, n_p: int, groups) -> str:
    """One translation unit: the kernels, the model's shape, then the fused step and the externals on
    them, and the sha256 of that text.  ``groups``: the generated ``STATE_GROUPS``."""
    body = _model_library_body(model_name, kernels_text, n_p, groups)
    digest = hashlib.sha256(body.encode()).hexdigest()
    return body + f'\nconst char {model_name}_library_sha256[] = "{digest}";\n'


def _literal(numpy_module: Path, name: str):
    """The literal value of ``name`` in a generated numpy module, read without importing it."""
    tree = ast.parse(Path(numpy_module).read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise ValueError(f"{numpy_module}: no {name}")


def parameter_count(numpy_module: Path) -> int:
    """len(PARAMETER_NAMES) of a generated numpy module, read without importing it."""
    return len(_literal(numpy_module, "PARAMETER_NAMES"))


def state_groups(numpy_module: Path) -> tuple:
    """STATE_GROUPS of a generated numpy module, read without importing it."""
    return tuple(_literal(numpy_module, "STATE_GROUPS"))


def _split(value):
    mask = (1 << 64) - 1
    return f"{{{value & mask}u, {value >> 64}u}}"


def csv_formatter_text() -> str:
    """Ryu's tables -- 5^i scaled to 125 bits (i < 326), and 2^(len(5^i) - 1 + 125) / 5^i + 1
    (i < 342) -- in front of ``shortest_decimal.c``."""
    pow5, inv = [], []
    for i in range(326):
        p = 5 ** i
        shift = p.bit_length() - 125
        pow5.append(_split(p >> shift if shift >= 0 else p << -shift))
    for i in range(342):
        p = 5 ** i
        inv.append(_split((1 << (p.bit_length() - 1 + 125)) // p + 1))
    return ("#include <stdint.h>\n"
            f"static const uint64_t SG_POW5_SPLIT[326][2] = {{{', '.join(pow5)}}};\n"
            f"static const uint64_t SG_POW5_INV_SPLIT[342][2] = {{{', '.join(inv)}}};\n"
            + (HERE / "shortest_decimal.c").read_text())


def installed_library(folder: Path, stem: str) -> Path | None:
    """The library ``_<stem>`` that the package build put in ``folder`` (an extension module's file
    name, e.g. ``_granular_lib.cpython-311-x86_64-linux-gnu.so``), or None."""
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = Path(folder) / f"_{stem}{suffix}"
        if path.exists():
            return path
    return None


# -- the integrity record beside a library ---------------------------------------------------------

def file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def record_path(lib: Path) -> Path:
    """Where the sha256 of ``lib``'s bytes is recorded: ``<lib>.sha256`` beside it."""
    lib = Path(lib)
    return lib.with_name(lib.name + RECORD_SUFFIX)


def write_record(lib: Path, of: Path | None = None) -> Path:
    """Records beside ``lib`` the sha256 of the bytes of ``of`` (default: ``lib`` itself; the cache
    records a library's bytes before it renames them into place).  Written under this process's own
    name and renamed, so a reader sees the old record or the new one, never a partial one."""
    record = record_path(lib)
    tmp = record.with_name(f"{record.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(file_digest(of if of is not None else lib) + "\n")
        os.replace(tmp, record)
    finally:
        if tmp.exists():
            tmp.unlink()
    return record


def record_mismatch(lib: Path) -> str | None:
    """None when ``lib``'s bytes are those its record names (check before loading it); else why not,
    as the end of a sentence that names the library."""
    record = record_path(lib)
    try:
        recorded = record.read_text().strip()
    except FileNotFoundError:
        return f"has no integrity record ({record.name})"
    except (OSError, UnicodeDecodeError) as exc:
        return f"has an unreadable integrity record {record.name} ({getattr(exc, 'strerror', None) or exc})"
    try:
        actual = file_digest(lib)
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if recorded != actual:
        return f"does not match its integrity record {record.name} (truncated or replaced since it was built)"
    return None
