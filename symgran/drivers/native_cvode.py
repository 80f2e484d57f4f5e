"""CVODE called from C on a step's compiled library, with no CasADi layer in between.

Once a step's ODE is compiled into one library (``step_library``), CasADi's
integrator still stands between CVODES and that C: per call, its oracle wrapper
times the call with a system call, locks a mutex and checks for NaN, and its
linear solver evaluates the Jacobian at every Newton setup.  Fig. 6's 41,000
right-hand sides and 29,000 steps took 0.22 s there.  ``cvode_driver.c``
drives the same CVODE -- the SUNDIALS 2.x C API that CasADi's CVODES plugin
exports -- on the library's functions directly, with the Newton systems solved
by LU of I - gamma J (``cvode_driver.c``): 0.085 s for the same steps.  The
result is not CasADi's to the bit (another linear-solver strategy, so other
steps), but it is held to the same tolerances (tested against it).

The driver is compiled once (cached like every library, ``codegen.compile``)
and linked against CasADi's CVODES plugin by path, so it is tied to the pinned
CasADi.  When it cannot be built or loaded, compiled steps run on CasADi's
integrator, and symgran says so once.
"""
from __future__ import annotations

import ctypes
import functools
import _ctypes
import warnings
from pathlib import Path

import numpy as np

__all__ = ["NativeStep", "native_step", "SUPPORTED_OPTIONS", "FLAG_NAMES"]

SUPPORTED_OPTIONS = frozenset({"abstol", "reltol", "max_num_steps"})
# the CasADi releases whose CVODES plugin exports the SUNDIALS 2.x API that cvode_driver.c declares
# (CasADi is pinned; a new release is used only once the declarations are checked against its SUNDIALS)
CASADI_RELEASES = ("3.8",)

# CVODE 2.x return flags (cvode.h); -100 is the driver's own
FLAG_NAMES = {
    -1: "CV_TOO_MUCH_WORK: max_num_steps steps taken before the next output",
    -2: "CV_TOO_MUCH_ACC: the tolerances are too tight for the machine precision",
    -3: "CV_ERR_FAILURE: the error test failed repeatedly, or with the minimum step",
    -4: "CV_CONV_FAILURE: Newton failed to converge repeatedly, or with the minimum step",
    -5: "CV_LINIT_FAIL", -6: "CV_LSETUP_FAIL: the Jacobian or its LU failed unrecoverably",
    -7: "CV_LSOLVE_FAIL", -8: "CV_RHSFUNC_FAIL: the right-hand side failed unrecoverably",
    -9: "CV_FIRST_RHSFUNC_ERR: the right-hand side is not finite at the start",
    -10: "CV_REPTD_RHSFUNC_ERR: the right-hand side was not finite repeatedly",
    -11: "CV_UNREC_RHSFUNC_ERR", -20: "CV_MEM_FAIL", -22: "CV_ILL_INPUT", -27: "CV_TOO_CLOSE",
    -100: "the driver could not be set up (the oracle's Jacobian block is not n x n, or out of memory)",
}


def _casadi_libraries():
    import casadi as ca
    folder = Path(ca.__file__).resolve().parent
    libs = [folder / "libcasadi_integrator_cvodes.so", folder / "libcasadi_sundials_common.so"]
    missing = [str(p) for p in libs if not p.exists()]
    if missing:
        raise OSError(f"CasADi's SUNDIALS libraries are not where the driver links them: {', '.join(missing)}")
    return libs


@functools.lru_cache(maxsize=None)
def _driver():
    """The compiled driver (ctypes), or the reason it is not available (a str)."""
    import casadi as ca
    from ..codegen.compile import compile_source
    here = Path(__file__).resolve().parent
    source = (here.parent / "integrate" / "dense_lu.c").read_text() + (here / "cvode_driver.c").read_text()
    release = ".".join(ca.__version__.split(".")[:2])
    if release not in CASADI_RELEASES:
        return (f"it declares the SUNDIALS API of CasADi {', '.join(CASADI_RELEASES)}'s CVODES plugin, "
                f"and this is CasADi {ca.__version__}")
    try:
        libs = _casadi_libraries()
        path = compile_source(source, "cvode_driver", key=f"{source}|casadi {ca.__version__}", link=libs)
        lib = ctypes.CDLL(str(path))
    except (RuntimeError, OSError) as exc:        # CompileError, no compiler, a library that does not load
        return str(exc).splitlines()[0]
    run = lib.symgran_cvode_run
    vp = ctypes.c_void_p
    run.argtypes = [vp, vp, vp, vp, vp, ctypes.c_int, vp, vp, ctypes.c_double, ctypes.c_double, ctypes.c_long,
                    ctypes.c_int, vp, vp, vp]
    run.restype = ctypes.c_int
    return run


_SAID = []


def native_step(library: Path, name: str, n_x: int, n_out: int, options: dict):
    """A :class:`NativeStep` on ``name`` in ``library``, or None: when ``options`` ask for more than
    CVODE's tolerances and step limit, or when the driver is not available (said once)."""
    if not set(options) <= SUPPORTED_OPTIONS:
        return None
    run = _driver()
    if isinstance(run, str):
        if not _SAID:
            _SAID.append(run)
            warnings.warn(f"symgran: the C driver of CVODE is not available, so compiled steps run on CasADi's "
                          f"integrator: {run}", RuntimeWarning, stacklevel=3)
        return None
    try:
        return NativeStep(run, ctypes.CDLL(str(library)), name, n_x, n_out, options)
    except (OSError, AttributeError) as exc:          # does not load, or lacks one of the oracle's functions
        warnings.warn(f"symgran: the C driver of CVODE cannot use {library}, so CasADi's integrator runs that "
                      f"step: {exc}", RuntimeWarning, stacklevel=3)
        return None


class NativeStep:
    """``(z0, p_full) -> z`` at the outputs tau = 1/n_out ... 1 (n_out, n_x), by CVODE in C.

    ``last_stats`` holds the last run's CVODE counts: steps, rhs calls, Jacobians, error-test
    failures, outputs reached.  A failed run raises :class:`NativeStepError` with where CVODE stopped."""

    def __init__(self, run, library, name, n_x, n_out, options):
        self._run, self._library = run, library          # the library stays loaded while this lives (__del__)
        self._fns = [ctypes.cast(getattr(library, f), ctypes.c_void_p) for f in
                     (name, f"{name}_work", f"jac_{name}", f"jac_{name}_work", f"jac_{name}_sparsity_out")]
        sparsity_in = getattr(library, f"{name}_sparsity_in")
        sparsity_in.restype = ctypes.POINTER(ctypes.c_longlong)
        sparsity_in.argtypes = [ctypes.c_longlong]
        self.n_p = int(sparsity_in(3)[0])               # inputs t, x, z, p, u: the rows of p
        self.n_x, self.n_out = int(n_x), int(n_out)
        self.rtol, self.atol = float(options.get("reltol", 1e-6)), float(options.get("abstol", 1e-8))
        self.max_num_steps = int(options.get("max_num_steps", 10000))
        self.last_stats = {}

    def __del__(self, _dlclose=_ctypes.dlclose):
        """Let the library go, as CasADi's external does: a later load then reads the file again."""
        library, self._library = getattr(self, "_library", None), None
        if library is not None:
            _dlclose(library._handle)

    def __call__(self, z0, p_full):
        z0 = np.ascontiguousarray(z0, dtype=float)
        p_full = np.ascontiguousarray(p_full, dtype=float)
        if z0.shape != (self.n_x,) or p_full.shape != (self.n_p,):
            raise ValueError(f"native step: x0 and p have shapes {z0.shape} and {p_full.shape}, expected "
                             f"({self.n_x},) and ({self.n_p},)")
        out = np.empty((self.n_out, self.n_x))
        stats = np.zeros(5, dtype=np.int64)
        tau = ctypes.c_double(0.0)
        done = self._run(*self._fns, self.n_x, z0.ctypes.data, p_full.ctypes.data, self.rtol, self.atol,
                         self.max_num_steps, self.n_out, out.ctypes.data, stats.ctypes.data, ctypes.byref(tau))
        self.last_stats = dict(zip(("steps", "rhs_calls", "jacobians", "error_test_failures", "outputs"),
                                   stats.tolist()))
        if done < 0:
            raise NativeStepError(done, tau.value, out[:int(stats[4])])
        return out


class NativeStepError(RuntimeError):
    """CVODE stopped: ``flag`` (named), at ``tau`` of the step; ``outputs`` are those it reached."""

    def __init__(self, flag, tau, outputs):
        self.flag, self.tau, self.outputs = flag, tau, outputs
        super().__init__(f"CVODE (symgran's C driver) failed at tau = {tau!r} of the step: "
                         f"{FLAG_NAMES.get(flag, f'flag {flag}')}")
