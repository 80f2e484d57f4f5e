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
import shlex
import shutil
import stat
import warnings
from pathlib import Path

# the integrity record, shared with the package build (setup.py), which writes one beside each library it builds
from ..native.sources import record_mismatch, write_record

__all__ = ["CompileError", "cache_dir", "checked_cache_dir", "casadi_c_text", "compile_source", "compile_functions",
           "find_compiler", "load_library", "CFLAGS", "UNSAFE_FLAGS"]

# -ffp-contract=off: no fused multiply-add where the target has one, as in the package build (setup.py),
# so that a library built here computes the bits of the one built at install
CFLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared")


class CompileError(RuntimeError):
    pass


# flags that would let the compiler break IEEE semantics, on which the guards' branch selection relies
UNSAFE_FLAGS = ("-ffast-math", "-Ofast", "-funsafe-math-optimizations", "-ffinite-math-only")


def cache_dir() -> Path:
    return Path(os.environ.get("SYMGRAN_CACHE", Path.home() / ".cache" / "symgran"))


def checked_cache_dir() -> Path:
    """The cache folder, created (mode 0700) if absent, refused unless it is a folder of this user's
    that no one else may write: a library there is loaded, and its constructor runs."""
    root = cache_dir()
    try:
        root.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = root.stat()
    except OSError as exc:
        raise CompileError(f"the compiled-library cache {root} cannot be created: {exc.strerror} (set "
                           f"SYMGRAN_CACHE to a folder of your own)") from exc
    if not root.is_dir():
        raise CompileError(f"the compiled-library cache {root} is not a folder (set SYMGRAN_CACHE)")
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise CompileError(f"the compiled-library cache {root} belongs to another user (uid {st.st_uid}); "
                           f"symgran loads only libraries from a folder of its own (set SYMGRAN_CACHE)")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise CompileError(f"the compiled-library cache {root} may be written by others (mode "
                           f"{stat.S_IMODE(st.st_mode):o}); make it 0700 or set SYMGRAN_CACHE")
    if not os.access(root, os.W_OK | os.X_OK):
        raise CompileError(f"the compiled-library cache {root} is not writable (set SYMGRAN_CACHE)")
    return root


def find_compiler(compiler: str | None = None) -> list:
    """The compiler command (its words: ``$CC`` may carry flags), refusing flags that break IEEE."""
    cc = compiler or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise CompileError("no C compiler found (set CC)")
    words = shlex.split(cc) if isinstance(cc, str) else list(cc)
    unsafe = [w for w in words[1:] if w in UNSAFE_FLAGS]
    if unsafe:
        raise CompileError(f"the compiler command {cc!r} has {unsafe[0]}, which breaks the IEEE inf/NaN "
                           f"handling that symgran's guards rely on; remove it")
    return words


def _verified(lib: Path) -> bool:
    """The library's bytes are those recorded when it was built (checked before it is ever loaded)."""
    return record_mismatch(lib) is None


def compile_source(c_text, stem: str, compiler: str | None = None, key: str | None = None, link=(),
                   cached_only: bool = False) -> Path | None:
    """Path of the shared library built from ``c_text``, once per key, compiler, flags and ``link``.

    ``c_text`` is the C source, or a callable returning it on a cache miss (then
    ``key``, which must identify the text, is required).  ``link``: libraries to link
    against (paths), each also searched at run time from its folder.  With
    ``cached_only``, a library not built before is not built: None.

    A library is returned only when its bytes match the sha256 recorded beside it when it was
    built; a damaged one (truncated, overwritten) is said and built again.  Files are written under
    this process's own names, flushed and renamed, so concurrent builders never see a partial one;
    a failed compile leaves nothing behind.
    """
    cc = find_compiler(compiler)
    if key is None:
        if callable(c_text):
            raise ValueError("compile_source: a callable source needs a key")
        key = c_text
    link = [str(Path(lib)) for lib in link]
    digest = hashlib.sha256("\0".join((key, *cc, *CFLAGS, *link)).encode()).hexdigest()[:16]
    folder = checked_cache_dir() / f"{stem}_{digest}"
    lib = folder / f"lib{stem}.so"
    if lib.exists():
        if _verified(lib):
            return lib
        warnings.warn(f"symgran: {lib} is damaged (its content does not match the record written when it was "
                      f"built); building it again", RuntimeWarning, stacklevel=2)
    if cached_only:
        return None
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
    except OSError as exc:
        raise CompileError(f"cannot write the cache folder {folder}: {exc.strerror}") from exc
    src = folder / f"{stem}.{os.getpid()}.c"
    tmp_lib = folder / f"lib{stem}.so.tmp{os.getpid()}"
    rpaths = [f"-Wl,-rpath,{Path(lib).parent}" for lib in link]
    cmd = [*cc, *CFLAGS, str(src), "-o", str(tmp_lib), *link, *rpaths, "-lm"]
    try:
        src.write_text(c_text() if callable(c_text) else c_text)
        try:
            import subprocess       # here, not at the top: loading a cached library needs no compiler
            res = subprocess.run(cmd, capture_output=True, text=True)
        except OSError as exc:
            raise CompileError(f"cannot run the C compiler {cc[0]!r}: {exc.strerror}") from exc
        if res.returncode != 0 or not tmp_lib.is_file():
            raise CompileError(f"compiling {src} failed: {' '.join(cmd)}\n{res.stderr[-2000:]}")
        with open(tmp_lib, "rb+") as fh:
            os.fsync(fh.fileno())
        write_record(lib, of=tmp_lib)
        os.replace(tmp_lib, lib)        # atomic; the record of these bytes is already in place
        os.replace(src, folder / f"{stem}.c")  # kept beside the library, for the curious and for debuggers
    except OSError as exc:
        raise CompileError(f"cannot write the library {lib}: {exc.strerror}") from exc
    finally:
        for leftover in (src, tmp_lib):      # (write_record removes its own temporary)
            if leftover.exists():
                leftover.unlink()
        if not lib.exists() and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()              # a failed build leaves no folder behind either
    return lib


def load_library(path: Path):
    """ctypes.CDLL of a library, a load failure named with the way out (never a crash: the cache's
    libraries are checked against their records before this)."""
    import ctypes
    try:
        return ctypes.CDLL(str(path))
    except OSError as exc:
        raise CompileError(f"cannot load {path}: {exc}; `symgran cache --clear` removes the cached libraries "
                           f"(they are rebuilt on demand)") from exc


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
