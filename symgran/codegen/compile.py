"""Compiled C through CasADi's code generator and the system compiler, on demand.

The shared library is cached outside ``generated/`` (``$SYMGRAN_CACHE`` or
``~/.cache/symgran``), keyed by the generated module's source hash and the
function names, so a regenerated model gets a new library.  Built with
``-O3 -fPIC``, never ``-ffast-math`` (it would break IEEE inf/NaN handling that
the guards' branch selection relies on).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import casadi as ca

__all__ = ["CompileError", "cache_dir", "compile_functions", "CFLAGS"]

CFLAGS = ("-O3", "-fPIC", "-shared")


class CompileError(RuntimeError):
    pass


def cache_dir() -> Path:
    return Path(os.environ.get("SYMGRAN_CACHE", Path.home() / ".cache" / "symgran"))


def compile_functions(functions: dict, source_hash: str, model: str, compiler: str | None = None) -> dict:
    """casadi.external versions of ``functions`` (name -> casadi.Function)."""
    cc = compiler or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise CompileError("no C compiler found (set CC); use the CasADi SX functions instead")
    names = sorted(functions)
    key = hashlib.sha256((source_hash + "|" + ",".join(names) + "|" + " ".join(CFLAGS)).encode()).hexdigest()[:16]
    folder = cache_dir() / f"{model}_{key}"
    lib = folder / f"lib{model}.so"
    if not lib.exists():
        folder.mkdir(parents=True, exist_ok=True)
        cg = ca.CodeGenerator(f"{model}_gen.c", {"with_header": False})
        for n in names:
            cg.add(functions[n])
        tmp_c = cg.generate(str(folder) + os.sep)
        tmp_lib = folder / f"lib{model}.so.tmp{os.getpid()}"
        cmd = [cc, *CFLAGS, tmp_c, "-o", str(tmp_lib), "-lm"]
        try:
            res = subprocess.run(cmd, capture_output=True, text=True)
        except OSError as exc:
            raise CompileError(f"cannot run the C compiler {cc!r}: {exc.strerror}") from exc
        if res.returncode != 0:
            raise CompileError(f"compiling {tmp_c} failed: {' '.join(cmd)}\n{res.stderr[-2000:]}")
        os.replace(tmp_lib, lib)  # atomic: concurrent builders never see a partial library
    return {n: ca.external(n, str(lib)) for n in names}
