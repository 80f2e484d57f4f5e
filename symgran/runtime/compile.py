"""Compiled C with the system compiler, on demand, cached by source hash.

The C that ships with the package is compiled at install (``setup.py``); this
cache holds what is compiled at run time: a model in a user folder, a packaged
model regenerated since the install (``symgran.native.sources``), and CasADi's code
generator for CasADi Functions.  The
shared library is cached outside ``generated/`` (``$SYMGRAN_CACHE`` or
``~/.cache/symgran``), keyed by the C text, the compiler and its flags, so a
regenerated model gets a new library and concurrent builders never see a
partial one.  Built with ``-O3 -fPIC``, never ``-ffast-math`` (it would break
IEEE inf/NaN handling that the guards' branch selection relies on).
"""
from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

__all__ = ["CompileError", "cache_dir", "casadi_c_text", "compile_source", "compile_functions", "find_compiler",
           "CFLAGS"]

# -ffp-contract=off: no fused multiply-add where the target has one, as in the package build (setup.py),
# so that a library built here computes the bits of the one built at install
CFLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared")


class CompileError(RuntimeError):
    pass


def cache_dir() -> Path:
    return Path(os.environ.get("SYMGRAN_CACHE", Path.home() / ".cache" / "symgran"))


def find_compiler(compiler: str | None = None) -> str:
    cc = compiler or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise CompileError("no C compiler found (set CC)")
    return cc


def compile_source(c_text, stem: str, compiler: str | None = None, key: str | None = None, link=(),
                   cached_only: bool = False) -> Path | None:
    """Path of the shared library built from ``c_text``, once per key, compiler, flags and ``link``.

    ``c_text`` is the C source, or a callable returning it on a cache miss (then
    ``key``, which must identify the text, is required).  ``link``: libraries to link
    against (paths), each also searched at run time from its folder.  With
    ``cached_only``, a library not built before is not built: None.
    """
    cc = find_compiler(compiler)
    if key is None:
        if callable(c_text):
            raise ValueError("compile_source: a callable source needs a key")
        key = c_text
    link = [str(Path(lib)) for lib in link]
    digest = hashlib.sha256("\0".join((key, cc, *CFLAGS, *link)).encode()).hexdigest()[:16]
    folder = cache_dir() / f"{stem}_{digest}"
    lib = folder / f"lib{stem}.so"
    if lib.exists():
        return lib
    if cached_only:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    # this process's own source and library names, so that concurrent builders never read a
    # half-written file; the finished library is renamed into place atomically
    src = folder / f"{stem}.{os.getpid()}.c"
    src.write_text(c_text() if callable(c_text) else c_text)
    tmp_lib = folder / f"lib{stem}.so.tmp{os.getpid()}"
    rpaths = [f"-Wl,-rpath,{Path(lib).parent}" for lib in link]
    cmd = [cc, *CFLAGS, str(src), "-o", str(tmp_lib), *link, *rpaths, "-lm"]
    try:
        import subprocess           # here, not at the top: loading a cached library needs no compiler
        res = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise CompileError(f"cannot run the C compiler {cc!r}: {exc.strerror}") from exc
    if res.returncode != 0:
        raise CompileError(f"compiling {src} failed: {' '.join(cmd)}\n{res.stderr[-2000:]}")
    os.replace(tmp_lib, lib)  # atomic
    os.replace(src, folder / f"{stem}.c")  # kept beside the library, for the curious and for debuggers
    return lib


def casadi_c_text(functions, file_name: str) -> str:
    """The C that CasADi's code generator writes for ``functions`` (casadi.Functions, in order)."""
    import tempfile

    import casadi as ca
    cg = ca.CodeGenerator(file_name, {"with_header": False})
    for f in functions:
        cg.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        return Path(cg.generate(tmp + os.sep)).read_text()


def compile_functions(functions: dict, source_hash: str, model: str, compiler: str | None = None) -> dict:
    """casadi.external versions of ``functions`` (name -> casadi.Function), via CasADi's code generator."""
    import casadi as ca
    names = sorted(functions)
    lib = compile_source(lambda: casadi_c_text([functions[n] for n in names], f"{model}_gen.c"), f"{model}_casadi",
                         compiler, key=f"{source_hash}|casadi {ca.__version__}|{','.join(names)}")
    return {n: ca.external(n, str(lib)) for n in names}
