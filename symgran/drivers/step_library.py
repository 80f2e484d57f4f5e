"""A step's ODE and its Jacobian compiled to one C library, for the steps where CasADi's layers cost most.

The oracle of ``compiled_ode`` is an MX call of an SX Function that calls the
compiled model functions.  Per CVODES call, CasADi's MX and SX virtual
machines cost more than the C inside: in Fig. 6, 2.2 us per right-hand side
for 0.5 us of C, and 11 us per Jacobian for about 2.3 us.  CasADi's code
generator writes the SX Function and its Jacobian (``jac_<name>``, which
``casadi.external`` finds beside it) as C; compiled and linked against the
model's externals library, CVODES calls that C directly, with the same
floating-point operations, so the trajectory is the same to the bit.

A compile takes about 0.4 s, so a step structure is compiled only after its
integrations made ``COMPILE_AFTER_RHS_CALLS`` right-hand-side calls in all.  The
library is cached on disk (``codegen.compile``) under the step's exact key
(``step_ode.exact_key``), the externals library it links to, CasADi's version and
the source of the modules that build the oracle; a later run in any process
loads it without building the SX oracle.
"""
from __future__ import annotations

import functools
import hashlib
import warnings
from pathlib import Path

import casadi as ca

__all__ = ["COMPILE_AFTER_RHS_CALLS", "compile_oracle", "load", "warn_failed"]

COMPILE_AFTER_RHS_CALLS = 10_000      # Fig. 6 makes 41,000 in one run; Figs. 1, 3 and 4 a few thousand
_STEM = "step_oracle"


@functools.lru_cache(maxsize=None)
def _builders_hash() -> str:
    """The source of the modules whose code decides what an oracle computes."""
    here = Path(__file__).resolve().parent
    files = [here / "compiled_ode.py", here / "step_ode.py", here / "step_library.py",
             here.parent / "runtime" / "casadi_externals.py"]
    return hashlib.sha256(b"\0".join(f.read_bytes() for f in files)).hexdigest()


def _library(externals, structure_key: str, name: str, text=None):
    """The library of ``name`` for ``structure_key``, built from ``text`` if given, else only if cached.

    Its key: the structure (exact), the name, the externals library it calls, CasADi's
    version and the oracle-building source.
    """
    from ..codegen.compile import compile_source
    key = f"{structure_key}|{name}|{externals.path}|casadi {ca.__version__}|{_builders_hash()}"
    return compile_source(text if text is not None else "", _STEM, key=key, link=[externals.path],
                          cached_only=text is None)


def load(externals, structure_key: str, name: str):
    """The compiled oracle ``name`` of the structure as a casadi.external, or None if it was never
    compiled, or if its library does not load (a damaged cache: said, and the step runs without)."""
    path = _library(externals, structure_key, name)
    if path is None:
        return None
    try:
        return ca.external(name, str(path))
    except RuntimeError as exc:
        warnings.warn(f"symgran: the compiled step {path} does not load, so the step runs on CasADi's virtual "
                      f"machine (delete the file to compile it again): {_why_not_loaded(path, exc)}",
                      RuntimeWarning, stacklevel=2)
        return None


def _why_not_loaded(path, exc):
    """The loader's own reason (CasADi's message lists every folder it tried, the real one among them)."""
    import ctypes
    try:
        ctypes.CDLL(str(path))
    except OSError as os_error:
        return str(os_error)
    return str(exc).splitlines()[0]


def compile_oracle(externals, structure_key: str, inner, jacobian):
    """Write ``inner`` and ``jacobian`` (``compiled_ode.oracle_functions``) as C, compile it once
    (cached under the structure's key) and load it: a casadi.external named like ``inner``, whose
    Jacobian is the compiled ``jacobian``."""
    if jacobian.name() != f"jac_{inner.name()}":
        raise ValueError(f"the Jacobian of {inner.name()!r} must be named 'jac_{inner.name()}', not "
                         f"{jacobian.name()!r} (casadi.external looks it up by that name)")

    from ..codegen.compile import casadi_c_text
    path = _library(externals, structure_key, inner.name(), lambda: casadi_c_text([inner, jacobian], f"{_STEM}.c"))
    try:
        return ca.external(inner.name(), str(path))
    except RuntimeError as exc:
        raise RuntimeError(f"{path} does not load: {_why_not_loaded(path, exc)}") from exc


def warn_failed(exc):
    warnings.warn(f"symgran: compiling a step's ODE failed; it stays on CasADi's virtual machine: {exc}",
                  RuntimeWarning, stacklevel=3)
