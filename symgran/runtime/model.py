"""A generated model at run time: metadata, parameters and checked calls.

Loads ``generated/<name>_numpy.py`` (and the CasADi module on demand) by
package import or from a folder given by the user; never imports SymPy.
Instances hold no global state; many can coexist with different parameters.
"""
from __future__ import annotations

import importlib
import importlib.util
from collections import OrderedDict
import warnings
from pathlib import Path

import numpy as np

from .layout import StateLayout
from .validate import InvalidInputError, as_batch, check_finite, check_parameters, check_state

__all__ = ["Model", "load_generated_module"]


def load_generated_module(name: str, backend: str, directory=None):
    module_name = f"{name}_{backend}"
    if directory is None:
        try:
            return importlib.import_module(f"generated.{module_name}")
        except ModuleNotFoundError as exc:
            raise InvalidInputError(f"no generated model {name!r} ({backend}); run `symgran generate {name}`") from exc
    path = Path(directory) / f"{module_name}.py"
    if not path.exists():
        raise InvalidInputError(f"no generated model file {path}; run `symgran generate {name} --out {directory}`")
    spec = importlib.util.spec_from_file_location(f"symgran_generated_{abs(hash(str(path.resolve())))}_{module_name}",
                                                  path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Model:
    """Checked access to one generated model.

    >>> m = Model("my_model"); p = m.parameters(G=2e4); f = m.rhs(x, L, p)   # a model by name
    """

    def __init__(self, name: str, directory=None, det_tol: float = 1e-8):
        self.name = name
        self.directory = directory
        self.det_tol = det_tol
        self.numpy = load_generated_module(name, "numpy", directory)
        self._casadi_functions = None
        self._casadi_graphs = None
        self._casadi_backend = None
        self._casadi_externals = None
        # integrators of path steps, by structure (drivers.step_ode): a cache, dropped when pickled
        self.built_steps = OrderedDict()
        self._c_libraries = {}
        n = self.numpy
        self.state_names = n.STATE_NAMES
        self.input_names = n.INPUT_NAMES
        self.parameter_names = n.PARAMETER_NAMES
        self.parameter_units = dict(zip(n.PARAMETER_NAMES, n.PARAMETER_UNITS))
        self.defaults = dict(zip(n.PARAMETER_NAMES, n.PARAMETER_DEFAULTS))
        self.output_names = n.OUTPUT_NAMES
        self.stress_names = n.STRESS_NAMES
        self.layout = StateLayout(n)
        self.n_x = self.layout.n

    def __reduce__(self):
        """Pickled by name and folder, so that a Model travels to worker processes (multiprocessing,
        Dask); each worker loads the generated modules, and compiles or finds the C library, itself."""
        return (Model, (self.name, self.directory, self.det_tol))

    # -- parameters -----------------------------------------------------------
    def parameters(self, overrides: dict | None = None, **kw) -> np.ndarray:
        """Default parameter vector (Table 4, SI) with named overrides, checked."""
        values = dict(self.defaults)
        for key, value in {**(overrides or {}), **kw}.items():
            if key not in values:
                raise InvalidInputError(f"unknown parameter {key!r}; known parameters: {', '.join(self.parameter_names)}")
            values[key] = float(value)
        return self.check_parameters(np.array([values[k] for k in self.parameter_names]))

    def check_parameters(self, p) -> np.ndarray:
        return check_parameters(p, self.parameter_names, self.numpy.PARAMETER_BOUNDS)

    def _p(self, p):
        return self.parameters() if p is None else self.check_parameters(p)

    def check_state(self, x, p=None):
        x = as_batch(x, self.n_x, "state x")
        return check_state(self.layout, x, self._p(p), self.det_tol)

    # -- checked numpy calls -----------------------------------------------------
    def _xLp(self, x, L, p):
        p = self._p(p)
        x = self.check_state(x, p)
        L = as_batch(L, 9, "velocity gradient L")
        return x, L, p

    def rhs(self, x, L, p=None):
        x, L, p = self._xLp(x, L, p)
        return check_finite("rhs", self.numpy.rhs(x, L, p), x)

    def _checked_blocks(self, fn, labels, x, L, p):
        """Call a multi-output generated function on checked inputs; every output checked finite."""
        x, L, p = self._xLp(x, L, p)
        out = getattr(self.numpy, fn)(x, L, p)
        for label, v in zip(labels, out):
            check_finite(label, v, x)
        return out

    def rate_parts(self, x, L, p=None):
        return self._checked_blocks("rate_parts", ("elastic rate", "inelastic rate"), x, L, p)

    def rhs_jac(self, x, L, p=None):
        return self._checked_blocks("rhs_jac", ("rhs", "df/dx", "df/dL"), x, L, p)

    def rhs_jac_p(self, x, L, p=None):
        """f and df/dp (..., n_x, n_p), the sensitivities to the parameters in ``parameter_names`` order."""
        return self._checked_blocks("rhs_jac_p", ("rhs", "df/dp"), x, L, p)

    def stress(self, x, p=None):
        p = self._p(p)
        x = self.check_state(x, p)
        return check_finite("stress", self.numpy.stress(x, p), x)

    def energetics(self, x, L, p=None):
        x, L, p = self._xLp(x, L, p)
        return check_finite("energetics", self.numpy.energetics(x, L, p), x)

    def density(self, x, p=None):
        p = self._p(p)
        x = self.check_state(x, p)
        return check_finite("density", self.numpy.density(x, p), x)

    def outputs(self, x, L, p=None) -> dict:
        x, L, p = self._xLp(x, L, p)
        out = check_finite("outputs", self.numpy.outputs(x, L, p), x, allow_inf=True)
        return {k: out[..., i] for i, k in enumerate(self.output_names)}

    def law(self, name, *args, p=None):
        fn = getattr(self.numpy, f"law_{name}", None)
        if fn is None:
            raise InvalidInputError(f"model {self.name!r} has no law {name!r}; laws: {', '.join(self.numpy.LAWS)}")
        return check_finite(f"law {name}", fn(*args, self._p(p)), allow_inf=True)

    # -- CasADi ---------------------------------------------------------------
    def casadi_graphs(self):
        """rhs_expr, stress_expr, stress_rate_expr, energetics_expr as calls of Functions built once per Model.

        Calling a built SX Function on SX arguments inlines its graph in C++, so a
        driver that needs the rhs in every step does not rebuild it in Python.
        """
        if self._casadi_graphs is None:
            import casadi as ca
            module = load_generated_module(self.name, "casadi", self.directory)
            x, L, p = ca.SX.sym("x", self.n_x), ca.SX.sym("L", 9), ca.SX.sym("p", len(self.parameter_names))
            f, T = module.rhs_expr(x, L, p), module.stress_expr(x, p)
            self._casadi_graphs = _Graphs(ca.Function("rhs", [x, L, p], [f]), ca.Function("stress", [x, p], [T]),
                                          ca.Function("stress_rate", [x, L, p], [ca.mtimes(ca.jacobian(T, x), f)]),
                                          ca.Function("energetics", [x, L, p], [module.energetics_expr(x, L, p)]))
        return self._casadi_graphs

    def casadi_backend(self):
        """The numpy module's interface on CasADi SX Functions: ~15 us per single-point call (built once)."""
        if self._casadi_backend is None:
            from .backend import CasadiBackend
            self._casadi_backend = CasadiBackend(self, compiled=False)
        return self._casadi_backend

    # -- generated C ------------------------------------------------------------
    def c_library(self, threads: int = 1):
        """The generated C module, compiled once (cached by source) and loaded: batch loops in C.

        Raises ``CompileError`` when there is no C compiler or the C file is
        stale; ``kernels`` falls back instead.
        """
        if self._c_libraries.get(threads) is None:
            from .c_library import CLibrary
            self._c_libraries[threads] = CLibrary(self, threads)
        return self._c_libraries[threads]

    def kernels(self, threads: int = 1, fallback: str = "numpy"):
        """The fastest kernels: the generated C library, else ``fallback`` (said once per Model).

        ``fallback`` is "numpy" (the generated numpy module, best in batches) or
        "casadi" (the CasADi SX backend, best for single points).  The C library
        also carries the fused implicit step that ``material_point_update`` uses.
        """
        if fallback not in ("numpy", "casadi"):
            raise ValueError(f"fallback = {fallback!r}: must be 'numpy' or 'casadi'")
        from .compile import CompileError
        if threads not in self._c_libraries:
            try:
                self.c_library(threads)
            except CompileError as exc:
                warnings.warn(f"symgran: {exc}; using the generated {fallback} kernels instead (slower)",
                              RuntimeWarning, stacklevel=2)
                self._c_libraries[threads] = None
        lib = self._c_libraries[threads]
        if lib is not None:
            return lib
        return self.numpy if fallback == "numpy" else self.casadi_backend()

    def casadi_externals(self):
        """The generated C kernels and their Jacobian blocks as CasADi external calls (built once).

        Raises ``CompileError`` without a C compiler.
        """
        if self._casadi_externals is None:
            from .casadi_externals import CasadiExternals
            self._casadi_externals = CasadiExternals(self)
        return self._casadi_externals

    def casadi_functions(self) -> dict:
        """Named casadi.Functions (built once per Model instance)."""
        if self._casadi_functions is None:
            module = load_generated_module(self.name, "casadi", self.directory)
            self._casadi_functions = module.build_functions()
        return self._casadi_functions


class _Graphs:
    """The generated ``*_expr`` builders' interface, backed by built Functions."""

    def __init__(self, rhs, stress, stress_rate, energetics):
        self._rhs, self._stress, self._stress_rate, self._energetics = rhs, stress, stress_rate, energetics

    def rhs_expr(self, x, L, p):
        return self._rhs(x, L, p)

    def stress_expr(self, x, p):
        return self._stress(x, p)

    def stress_rate_expr(self, x, L, p):
        """(dT/dx) f: CasADi AD of the stress graph times the rhs graph."""
        return self._stress_rate(x, L, p)

    def energetics_expr(self, x, L, p):
        return self._energetics(x, L, p)
