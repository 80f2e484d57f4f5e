"""The generated numpy interface on CasADi Functions: compiled C when a compiler is present, else the SX VM.

``CasadiBackend(model)`` offers ``inelastic_jac``, ``rate_parts``, ``rhs``,
``stress`` and ``stress_jac`` with the generated numpy module's signatures
(batch-first arrays in, arrays out), so ``material_point_update`` and the
mixed-control solver can run on it unchanged.  A batch goes through
``Function.map(N)`` -- one call, the loop in C -- and a single point costs
about 15 us instead of the numpy module's 200-500 us (the SX VM is as fast
as compiled C for one point, so ``Model.casadi_backend()`` uses SX and needs no
compiler).  With ``compiled=True`` the library is built and cached by source
hash (``runtime.compile``); without a C compiler the SX functions are used,
and a warning says so once per backend.  For batches use the generated C
(``Model.c_library()``, ``runtime.c_library``): CasADi's C through
``Function.map`` is 3-4x slower than it (docs/performance.md).
"""
from __future__ import annotations

import warnings

import numpy as np

__all__ = ["CasadiBackend"]

_FUNCTIONS = ("inelastic_jac", "rate_parts", "rhs", "rhs_jac", "stress", "jac_stress_x")


class CasadiBackend:
    def __init__(self, model, compiled=True):
        from .compile import CompileError, compile_functions
        fns = model.casadi_functions()
        chosen = {n: fns[n] for n in _FUNCTIONS}
        self.kind = "CasADi SX"
        if compiled:
            try:
                chosen = compile_functions(chosen, model.numpy.SOURCE_HASH, model.name)
                self.kind = "compiled C"
            except CompileError as exc:
                warnings.warn(f"symgran: {exc}; using the CasADi SX virtual machine instead", RuntimeWarning,
                              stacklevel=2)
        self._f = chosen
        self._maps = {}
        self.metadata = model.numpy        # names, units and bounds, as the generated module holds them
        self.layout = model.layout         # the state's groups (runtime.layout), as the metadata declares them
        self.n_x = model.n_x

    def _call(self, name, *args):
        """Evaluate ``name`` on batch-first arrays; the last argument (parameters) is shared."""
        arrays = [np.asarray(a, dtype=float) for a in args]
        batched = arrays[0].ndim == 2
        n = arrays[0].shape[0] if batched else 1
        fn = self._f[name]
        if n > 1:
            key = (name, n)
            if key not in self._maps:
                self._maps[key] = fn.map(n)
            fn = self._maps[key]
        inputs = [a.T if a.ndim == 2 else a for a in arrays[:-1]] + [arrays[-1]]
        outs = fn.call(inputs)
        result = []
        for k, out in enumerate(outs):
            rows, cols = fn.size1_out(k), fn.size2_out(k) // n
            a = np.array(out)
            if cols == 1:
                a = a.T                                       # (n, rows)
            else:
                a = a.reshape(rows, n, cols).transpose(1, 0, 2)   # (n, rows, cols)
            result.append(a if batched else a[0])
        return result

    def inelastic_jac(self, x, L, p):
        return tuple(self._call("inelastic_jac", x, L, p))

    def rate_parts(self, x, L, p):
        return tuple(self._call("rate_parts", x, L, p))

    def rhs(self, x, L, p):
        return self._call("rhs", x, L, p)[0]

    def rhs_jac(self, x, L, p):
        return tuple(self._call("rhs_jac", x, L, p))

    def stress(self, x, p):
        return self._call("stress", x, p)[0]

    def stress_jac(self, x, p):
        return self.stress(x, p), self._call("jac_stress_x", x, p)[0]
