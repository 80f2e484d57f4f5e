"""The model's functions and their Jacobian blocks as CasADi calls on the generated C.

``CasadiExternals(model)`` loads the externals of ``runtime/casadi_external.c``
(compiled with the generated kernels by ``CLibrary``) and offers, for each model
function g in {rhs, stress, energetics}:

* ``value(kind, args)``: the SX output of one call of the compiled g;
* ``blocks(kind, args)``: dg/d(argument) at ``args`` for each argument, one
  call of each generated Jacobian kernel (rhs_jac, rhs_jac_p, stress_jac,
  stress_jac_p, energetics_jac).
"""
from __future__ import annotations

from collections import OrderedDict

__all__ = ["CasadiExternals", "ARGUMENTS", "SIZES"]

ARGUMENTS = {"rhs": ("x", "L", "p"), "stress": ("x", "p"), "energetics": ("x", "L", "p")}
SIZES = {"rhs": 8, "stress": 6, "energetics": 3}

# (function, argument) -> (external, output index) of the generated kernel giving the block
_BLOCKS = {("rhs", "x"): ("ext_rhs_jac", 0), ("rhs", "L"): ("ext_rhs_jac", 1), ("rhs", "p"): ("ext_rhs_jac_p", 0),
           ("stress", "x"): ("ext_stress_jac", 0), ("stress", "p"): ("ext_stress_jac_p", 0),
           ("energetics", "x"): ("ext_energetics_jac", 0), ("energetics", "L"): ("ext_energetics_jac", 1),
           ("energetics", "p"): ("ext_energetics_jac", 2)}
EXTERNALS = ("ext_rhs", "ext_stress", "ext_energetics") + tuple(dict.fromkeys(n for n, _ in _BLOCKS.values()))


class CasadiExternals:
    def __init__(self, model):
        import casadi as ca
        path = str(model.c_library().external_path())
        self.functions = {n: ca.external(f"{model.name}_{n}", path) for n in EXTERNALS}
        self.oracles = OrderedDict()    # drivers.compiled_ode's built step Functions, by structure

    def value(self, kind, args):
        """The compiled g(args): an SX vector (one external call)."""
        return self.functions[f"ext_{kind}"](*args)

    def blocks(self, kind, args):
        """[d g / d args[k] for each k] at ``args`` (SX), each Jacobian kernel called once."""
        calls = {}
        out = []
        for arg in ARGUMENTS[kind]:
            name, k = _BLOCKS[(kind, arg)]
            if name not in calls:
                res = self.functions[name](*args)
                calls[name] = res if isinstance(res, (tuple, list)) else [res]
            out.append(calls[name][k])
        return out
