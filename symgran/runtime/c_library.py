"""The generated C module (``generated/<model>_c.c``), compiled once and called on numpy arrays.

``CLibrary(model)`` loads the model's library (``symgran.native.sources``: the generated
kernels, the fused implicit step and the CasADi externals): the one the package
build compiled beside the generated modules, or, for a model in a user folder
or one regenerated since the install, the same text compiled into the cache
(``runtime.compile``) before its first computation.  It checks that the
library's source hash is the numpy module's (a stale C file is refused), and that a library
built at install holds the very C text it would be built from now (else it is compiled again),
and offers the numpy module's functions with the same batch-first
signatures: ``rhs``, ``rate_parts``, ``inelastic_jac``, ``rhs_jac``,
``rhs_jac_p``, ``stress``, ``stress_jac``, ``stress_jac_p``, ``stress_rate``, ``stress_rate_jac``,
``energetics``, ``energetics_jac``,
``energy``, ``outputs``, each
with an optional ``out=`` (the caller's output arrays, reused).  The
loop over points runs in C; with ``threads > 1`` a large batch is split into
chunks that run concurrently (ctypes releases the GIL).  Parameters may be
one vector for all points or one per point.

Like the numpy module, these are unchecked kernels: ``Model``'s checked
calls validate states and parameters.  Shapes are checked here (n_x states, from the model's
layout), because C would read past a short array.
"""
from __future__ import annotations

import ctypes
import math
import warnings
from pathlib import Path

import numpy as np

__all__ = ["CLibrary", "c_source_path"]

_MIN_CHUNK = 2048  # points per thread below which splitting costs more than it saves


def c_source_path(model) -> Path:
    return Path(model.numpy.__file__).with_name(f"{model.name}_c.c")


def _text_of(lib, model_name, what):
    """The 64-character text ``<model>_<what>`` of a library ('' when it has none: an older build)."""
    try:
        return (ctypes.c_char * 65).in_dll(lib, f"{model_name}_{what}").value.decode()
    except ValueError:
        return ""


def _model_library(model, src: Path, compiler):
    """(path, handle) of the model's library: the one built at install when its bytes match the record
    the build wrote beside it and it was built from this very C text, else the text compiled into the
    cache now (said, when an installed one is damaged or older)."""
    from .compile import CompileError, compile_source, load_library
    from ..native.sources import (installed_library, model_library_digest, model_library_stem, model_library_text,
                                  record_mismatch)
    stem, text = model_library_stem(model.name), src.read_text()
    n_p, groups = len(model.parameter_names), model.layout.groups
    installed = installed_library(src.parent, stem) if compiler is None else None
    if installed is not None:
        # checked before dlopen: a truncated library may crash the interpreter (SIGBUS) as it loads
        why = record_mismatch(installed)
        if why is not None:
            warnings.warn(f"symgran: {installed} {why}; it is not loaded: compiling {src.name} into the cache "
                          f"instead (`pip install -e .`, or reinstalling symgran, builds it again with its record)",
                          RuntimeWarning, stacklevel=4)
            installed = None
    if installed is not None:
        try:
            lib = load_library(installed)
        except CompileError as exc:
            warnings.warn(f"symgran: {exc}; compiling {src.name} into the cache instead", RuntimeWarning,
                          stacklevel=4)
            installed = None
    if installed is not None:
        if _text_of(lib, model.name, "library_sha256") == model_library_digest(model.name, text, n_p, groups):
            return installed, lib
        built = _text_of(lib, model.name, "source_hash")
        why = (f"from source {built[:12]}..., {src.name} is now from {model.numpy.SOURCE_HASH[:12]}..."
               if built != model.numpy.SOURCE_HASH else
               f"from another text of {src.name} (edited by hand?) or of symgran's own C (symgran/native)")
        warnings.warn(f"symgran: {installed.name} was built at install {why}; compiling {src.name} into the cache "
                      f"(`pip install -e .` builds it in)", RuntimeWarning, stacklevel=4)
    path = compile_source(model_library_text(model.name, text, n_p, groups), stem, compiler)
    lib = load_library(path)
    built = _text_of(lib, model.name, "source_hash")
    if built != model.numpy.SOURCE_HASH:
        raise CompileError(f"{src} was generated from source {built[:12]}..., the numpy module from "
                           f"{model.numpy.SOURCE_HASH[:12]}...; run `symgran generate {model.name}`")
    return path, lib


class CLibrary:
    def __init__(self, model, threads: int = 1, compiler: str | None = None):
        from .compile import CompileError
        src = c_source_path(model)
        if not src.exists():
            raise CompileError(f"{src}: missing; run `symgran generate {model.name}`")
        if not hasattr(model.numpy, "C_SIGNATURES"):
            raise CompileError(f"{model.numpy.__file__} predates the C module; run `symgran generate {model.name}`")
        self.path, self._lib = _model_library(model, src, compiler)
        if int(threads) < 1:
            raise ValueError(f"threads = {threads!r}: must be an integer >= 1")
        self.threads = int(threads)
        self.n_p = len(model.parameter_names)
        self.layout = model.layout         # the state's groups (runtime.layout), as the metadata declares them
        self.n_x = model.n_x
        self._width = {"x": self.n_x, "L": 9}
        self.kind = "generated C"
        self.metadata = model.numpy        # names, units and bounds, as the generated module holds them
        self._signatures = model.numpy.C_SIGNATURES
        self._fns = {}
        for name, (args, shapes) in self._signatures.items():
            fn = getattr(self._lib, f"{model.name}_{name}")
            fn.restype = None
            fn.argtypes = ([ctypes.c_long] + [ctypes.c_void_p] * len(args) + [ctypes.c_long]
                           + [ctypes.c_void_p] * len(shapes))
            self._fns[name] = fn
        self._pool = None
        self._model_name = model.name
        self._step = None

    def __reduce__(self):
        raise TypeError("a CLibrary holds a loaded shared library and cannot be pickled; send the Model (it "
                        "pickles by name) and call Model.c_library() in the worker")

    # -- the call ---------------------------------------------------------------
    def _call(self, name, *arrays, out=None):
        args, shapes = self._signatures[name]
        flat, batches = [], []
        for a, arr in zip(args, arrays):
            arr = np.asarray(arr, dtype=float)
            w = self._width.get(a, self.n_p)
            if arr.ndim == 0 or arr.shape[-1] != w:
                raise ValueError(f"{name}: argument {a} has shape {arr.shape}; its last axis must have length {w}")
            flat.append(arr)
            if not (a == "p" and arr.ndim == 1):
                batches.append(arr.shape[:-1])
        batch = batches[0] if all(b == batches[0] for b in batches) else np.broadcast_shapes(*batches)
        n = math.prod(batch)
        for k, (a, arr) in enumerate(zip(args, flat)):
            if not (a == "p" and arr.ndim == 1):
                if arr.shape[:-1] != batch:
                    arr = np.broadcast_to(arr, batch + arr.shape[-1:])
                flat[k] = np.ascontiguousarray(arr).reshape(n, arr.shape[-1])
            elif not arr.flags.c_contiguous:
                flat[k] = np.ascontiguousarray(arr)
        p_stride = 0 if flat[-1].ndim == 1 else self.n_p
        outs = self._outputs(name, shapes, batch, n, out)
        fn = self._fns[name]
        if n < 2 * _MIN_CHUNK or self.threads == 1:
            fn(n, *[a.ctypes.data for a in flat], p_stride, *[o.ctypes.data for o in outs])
        else:
            list(self._executor().map(lambda c: self._run(fn, c[0], c[1], flat, p_stride, outs), self._chunks(n)))
        result = tuple(o.reshape(batch + tuple(s)) for o, s in zip(outs, shapes))
        return result[0] if len(result) == 1 else result

    @staticmethod
    def _outputs(name, shapes, batch, n, out):
        """Fresh output arrays, or the caller's (reused buffers save the page faults of a large batch)."""
        if out is None:
            return [np.empty((n, math.prod(s))) for s in shapes]
        out = out if isinstance(out, (tuple, list)) else (out,)
        if len(out) != len(shapes):
            raise ValueError(f"{name}: out has {len(out)} arrays; the function returns {len(shapes)}")
        flat = []
        for k, (o, s) in enumerate(zip(out, shapes)):
            want = batch + tuple(s)
            if not (isinstance(o, np.ndarray) and o.shape == want and o.dtype == np.float64
                    and o.flags.c_contiguous and o.flags.writeable):
                got = (o.shape, o.dtype) if isinstance(o, np.ndarray) else type(o).__name__
                raise ValueError(f"{name}: out[{k}] must be a writeable C-contiguous float64 array of shape "
                                 f"{want}, got {got}")
            flat.append(o.reshape(n, math.prod(s)))
        return flat

    @staticmethod
    def _run(fn, start, stop, flat, p_stride, outs):
        """Points start..stop-1: each pointer moves by start rows (a shared p does not move)."""
        ptrs = [a.ctypes.data + (0 if a.ndim == 1 else 8 * start * a.shape[1]) for a in flat]
        fn(stop - start, *ptrs, p_stride, *[o.ctypes.data + 8 * start * o.shape[1] for o in outs])

    def _chunks(self, n):
        k = min(self.threads, max(1, n // _MIN_CHUNK))
        edges = [n * j // k for j in range(k + 1)]
        return list(zip(edges[:-1], edges[1:]))

    def _executor(self):
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor    # only with threads: it costs 10 ms to import
            self._pool = ThreadPoolExecutor(self.threads)
        return self._pool

    # -- the fused implicit step and the CasADi externals --------------------------
    def external_path(self) -> Path:
        """The library holding the CasADi externals ``<model>_ext_*`` (``native/casadi_external.c``)."""
        return self.path

    def _step_function(self):
        """The fused step ``<model>_material_point_step`` (``native/material_point.c``), loaded once."""
        if self._step is None:
            fn = getattr(self._lib, f"{self._model_name}_material_point_step")
            fn.restype = None
            fn.argtypes = ([ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p,
                            ctypes.c_long, ctypes.c_double, ctypes.c_long, ctypes.c_long] + [ctypes.c_void_p] * 6)
            self._step = fn
        return self._step

    def material_point_step(self, x_n, L, h, p, tol, max_iterations, tangent):
        """The fused C step for x_n (n, n_x), L (n, 9): x, T, dx/dL, dT/dL, residual, status (n, 4).

        status columns: converged, Newton iterations, Jacobian and residual evaluations.
        """
        fn = self._step_function()
        x_n = np.ascontiguousarray(x_n, dtype=float)
        L = np.ascontiguousarray(L, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        n, n_x = x_n.shape[0], self.n_x
        if x_n.shape != (n, n_x) or L.shape != (n, 9) or p.shape[-1] != self.n_p or p.ndim > 2 or (
                p.ndim == 2 and p.shape[0] != n):
            raise ValueError(f"material_point_step: x {x_n.shape}, L {L.shape}, p {p.shape}; expected (n, {n_x}), "
                             f"(n, 9) and ({self.n_p},) or (n, {self.n_p})")
        p_stride = 0 if p.ndim == 1 else self.n_p
        # one buffer for the double outputs (a small batch pays for one allocation, not five), each
        # output a contiguous (n, width) block of it, so that threads write their rows in place
        widths = (n_x, 6, 9 * n_x, 54, 1)         # x, T, dx/dL, dT/dL, residual
        buf = np.empty(n * sum(widths))
        status = np.zeros((n, 4), dtype=np.int64 if ctypes.sizeof(ctypes.c_long) == 8 else np.int32)
        offsets = np.cumsum((0,) + widths[:-1])
        outs = [buf[n * o:n * (o + w)].reshape(n, w) for o, w in zip(offsets, widths)]
        base, sbase, xb, Lb, pb = (buf.ctypes.data, status.ctypes.data, x_n.ctypes.data, L.ctypes.data,
                                   p.ctypes.data)

        def run(start, stop):
            ptr = [base + 8 * (n * int(o) + start * w) for o, w in zip(offsets, widths)]
            fn(stop - start, xb + 8 * n_x * start, Lb + 8 * 9 * start, float(h),
               pb + (8 * start * self.n_p if p_stride else 0), p_stride, float(tol), int(max_iterations), int(bool(tangent)), *ptr[:4],
               sbase + status.itemsize * 4 * start, ptr[4])

        chunks = self._chunks(n) if self.threads > 1 and n >= 2 * _MIN_CHUNK else [(0, n)]
        if len(chunks) == 1:
            run(0, n)
        else:
            list(self._executor().map(lambda c: run(*c), chunks))
        x, T, dx, dT, r = outs
        return x, T, dx.reshape(n, n_x, 9), dT.reshape(n, 6, 9), r.reshape(n), status

    # -- the numpy module's interface -------------------------------------------
    def rhs(self, x, L, p, out=None):
        return self._call("rhs", x, L, p, out=out)

    def rate_parts(self, x, L, p, out=None):
        return self._call("rate_parts", x, L, p, out=out)

    def inelastic_jac(self, x, L, p, out=None):
        return self._call("inelastic_jac", x, L, p, out=out)

    def rhs_jac(self, x, L, p, out=None):
        return self._call("rhs_jac", x, L, p, out=out)

    def rhs_jac_p(self, x, L, p, out=None):
        return self._call("rhs_jac_p", x, L, p, out=out)

    def stress(self, x, p, out=None):
        return self._call("stress", x, p, out=out)

    def stress_jac(self, x, p, out=None):
        return self._call("stress_jac", x, p, out=out)

    def stress_jac_p(self, x, p, out=None):
        return self._call("stress_jac_p", x, p, out=out)

    def stress_rate(self, x, L, p, out=None):
        return self._call("stress_rate", x, L, p, out=out)

    def stress_rate_jac(self, x, L, p, out=None):
        return self._call("stress_rate_jac", x, L, p, out=out)

    def energetics(self, x, L, p, out=None):
        return self._call("energetics", x, L, p, out=out)

    def energetics_jac(self, x, L, p, out=None):
        return self._call("energetics_jac", x, L, p, out=out)

    def energy(self, x, p, out=None):
        return self._call("energy", x, p, out=out)

    def density(self, x, p, out=None):
        return self._call("density", x, p, out=out)

    def outputs(self, x, L, p, out=None):
        return self._call("outputs", x, L, p, out=out)
