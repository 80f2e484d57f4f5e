"""A step's ODE and its Jacobian compiled to one C library, for the steps where CasADi's layers cost most.

The oracle of ``compiled_ode`` is an MX call of an SX Function that calls the
compiled model functions.  Per CVODES call, CasADi's MX and SX virtual
machines cost more than the C inside: in Fig. 6, 2.2 us per right-hand side
for 0.5 us of C, and 11 us per Jacobian for about 2.3 us.  CasADi's code
generator writes the SX Function and its Jacobian (``jac_<name>``, which
``casadi.external`` finds beside it) as C; compiled and linked against the
model's externals library, CasADi's CVODES calls that C directly, with the same
floating-point operations, so the trajectory is the same to the bit.  By default
symgran's C driver of CVODE integrates it instead (``native_cvode``), with no
CasADi layer at all.

A compile takes about 0.4 s, so a structure is compiled only after its
integrations made ``COMPILE_AFTER_RHS_CALLS`` right-hand-side calls in all
(``CompileAfterUse``), each build of its SX oracle counting as
``BUILD_COUNTS_AS_RHS_CALLS`` more, counted in this process and, in a file beside
the libraries, in earlier ones: one long run (Fig. 6: compiled after its first
run), the many short runs of a cyclic path or a calibration, or a path that every
process runs again (the steps of Figs. 1, 3, 4 and 5: compiled by the second to
fourth process that runs them).  The library is cached on disk (``codegen.compile``)
under the structure's exact key (``step_ode.exact_key``), the externals library
it links to, CasADi's version and the source of the modules that build the
oracle; a later build in any process loads it without building the SX oracle.
CVODES's steps (``step_ode``) and IDAS's mixed-control DAEs (``mixed``) both
use it.
"""
from __future__ import annotations

import functools
import hashlib
import warnings
from pathlib import Path

import casadi as ca

__all__ = ["BUILD_COUNTS_AS_RHS_CALLS", "COMPILE_AFTER_RHS_CALLS", "CompileAfterUse", "cached", "compile_oracle", "load",
           "warn_failed"]

COMPILE_AFTER_RHS_CALLS = 10_000      # Fig. 6 makes 41,000 in one run; Figs. 1, 3, 4 and 5 a few thousand
# Building a structure's SX oracle, in a process that found no library to load, costs 3 ms (a CVODES
# step) to 12 ms (a mixed-control DAE); the library saves about 1.3 us per rhs call (Fig. 6: 0.33 s ->
# 0.28 s for 41,000 calls).  So each build counts as this many calls.
BUILD_COUNTS_AS_RHS_CALLS = 3_000
_STEM = "step_oracle"


@functools.lru_cache(maxsize=None)
def _builders_hash() -> str:
    """The source of the modules whose code decides what an oracle computes."""
    here = Path(__file__).resolve().parent
    files = [here / "compiled_ode.py", here / "step_ode.py", here / "mixed.py", here / "step_library.py",
             here.parent / "runtime" / "casadi_externals.py"]
    return hashlib.sha256(b"\0".join(f.read_bytes() for f in files)).hexdigest()


def _library(externals, structure_key: str, name: str, text=None):
    """The library of ``name`` for ``structure_key``, built from ``text`` if given, else only if cached.

    Its key: the structure (exact), the name, the externals library it calls, CasADi's
    version and the oracle-building source.
    """
    from ..codegen.compile import compile_source
    return compile_source(text if text is not None else "", _STEM, key=_key(externals, structure_key, name),
                          link=[externals.path], cached_only=text is None)


def _key(externals, structure_key, name):
    return f"{structure_key}|{name}|{externals.path}|casadi {ca.__version__}|{_builders_hash()}"


def cached(externals, structure_key: str, name: str):
    """The path of the structure's library of ``name`` when one was compiled, else None."""
    return _library(externals, structure_key, name)


def load(externals, structure_key: str, name: str):
    """The compiled oracle ``name`` of the structure as a casadi.external, or None if it was never
    compiled, or if its library does not load (a damaged cache: said, and the step runs without)."""
    path = cached(externals, structure_key, name)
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


class CompileAfterUse:
    """Made when a structure's SX oracle was built, and told the rhs calls of each of its runs; once
    they reach ``COMPILE_AFTER_RHS_CALLS`` in all, the build counting as ``BUILD_COUNTS_AS_RHS_CALLS``,
    compiles the oracle (``compile_oracle``) and hands the casadi.external to ``use``.

    The calls are counted in this process and added to a count on disk, beside the libraries, so
    that runs in earlier processes count too (``symgran paper`` runs Fig. 5's DAEs, 360 to 3,400
    calls each, once per process).  Without a writable cache the count is this process's alone.  A
    failed compile warns (``warn_failed``) and is not tried again in this process.
    """

    def __init__(self, externals, structure_key: str, inner, jacobian, use):
        self._args = (externals, structure_key, inner, jacobian)
        self._use = use
        self._file = _count_file(externals, structure_key, inner.name())
        self._build = BUILD_COUNTS_AS_RHS_CALLS      # added with the first run's calls
        self.calls = 0                                # in this process, the build included
        self.done = False

    def __call__(self, rhs_calls: int):
        if self.done:
            return
        added, self._build = int(rhs_calls) + self._build, 0
        self.calls += added
        total = _add_to_count(self._file, added)
        if max(self.calls, total or 0) < COMPILE_AFTER_RHS_CALLS:
            return
        self.done = True
        try:
            compiled = compile_oracle(*self._args)
        except (RuntimeError, OSError) as exc:     # CompileError, an unwritable cache, CasADi not loading it
            warn_failed(exc)
            return
        self._use(compiled)


def _count_file(externals, structure_key, name) -> Path:
    """Where the rhs calls of a structure's runs are counted: one file per library key."""
    from ..codegen.compile import cache_dir
    digest = hashlib.sha256(_key(externals, structure_key, name).encode()).hexdigest()[:16]
    return cache_dir() / "step_call_counts" / digest


def _add_to_count(path: Path, calls: int):
    """Add ``calls`` to the count in ``path`` and return the new total, or None when the cache is not
    writable.  Concurrent processes may lose a count now and then; the threshold is a heuristic."""
    import os
    try:
        try:
            before = int(path.read_text() or 0)
        except (FileNotFoundError, ValueError):
            before = 0
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}")
        tmp.write_text(str(before + calls))
        os.replace(tmp, path)
        return before + calls
    except OSError:
        return None
