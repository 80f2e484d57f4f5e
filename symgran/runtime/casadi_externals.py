"""The model's functions and their Jacobian blocks as CasADi calls on the generated C.

``CasadiExternals(model)`` loads the externals of ``native/casadi_external.c``
(compiled with the generated kernels by ``CLibrary``) and offers, for each model
function g in {rhs, stress, stress_rate, energetics}:

* ``values(calls)``: the SX outputs of the compiled g of each call [(kind, args)];
* ``sizes[g]``: the length of g's output (n_x for rhs, from the model's layout);
* ``blocks(kind, args)``: dg/d(argument) at ``args`` for each argument, one
  call of each generated Jacobian kernel (rhs_jac, rhs_jac_p, stress_jac,
  stress_jac_p, energetics_jac).

Calls that all sit at one point (the same x, L and p: a coupled step reads f, T
and D there) share one call of ``ext_parts`` and of ``ext_parts_jac``
(``one_point``, ``values``, ``blocks(..., shared=)``): CasADi's cost per
external call is about as large as the C inside.
"""
from __future__ import annotations

__all__ = ["CasadiExternals", "ARGUMENTS", "sizes"]

ARGUMENTS = {"rhs": ("x", "L", "p"), "stress": ("x", "p"), "stress_rate": ("x", "L", "p"),
             "energetics": ("x", "L", "p")}


def sizes(n_x: int) -> dict:
    """The length of each function's output for a model with n_x states (``CasadiExternals.sizes``)."""
    return {"rhs": int(n_x), "stress": 6, "stress_rate": 6, "energetics": 3}


# (function, argument) -> (external, output index) of the generated kernel giving the block
_BLOCKS = {("rhs", "x"): ("ext_rhs_jac", 0), ("rhs", "L"): ("ext_rhs_jac", 1), ("rhs", "p"): ("ext_rhs_jac_p", 0),
           ("stress", "x"): ("ext_stress_jac", 0), ("stress", "p"): ("ext_stress_jac_p", 0),
           ("stress_rate", "x"): ("ext_stress_rate_jac", 0), ("stress_rate", "L"): ("ext_stress_rate_jac", 1),
           ("stress_rate", "p"): ("ext_stress_rate_jac", 2),
           ("energetics", "x"): ("ext_energetics_jac", 0), ("energetics", "L"): ("ext_energetics_jac", 1),
           ("energetics", "p"): ("ext_energetics_jac", 2)}
EXTERNALS = (("ext_rhs", "ext_stress", "ext_stress_rate", "ext_energetics", "ext_parts", "ext_parts_jac")
             + tuple(dict.fromkeys(n for n, _ in _BLOCKS.values())))
# ext_parts_jac's outputs, in order
_PARTS_BLOCKS = (("rhs", "x"), ("rhs", "L"), ("rhs", "p"), ("stress", "x"), ("stress", "p"),
                 ("energetics", "x"), ("energetics", "L"), ("energetics", "p"))
_PARTS_VALUES = ("rhs", "stress", "energetics")


class CasadiExternals:
    def __init__(self, model):
        import casadi as ca
        self.path = model.c_library().external_path()
        self.functions = {n: ca.external(f"{model.name}_{n}", str(self.path)) for n in EXTERNALS}
        #: each function's output length, the state's from the model's layout
        self.sizes = sizes(model.n_x)

    @staticmethod
    def one_point(calls):
        """The (x, L, p) at which all of several calls [(kind, args)] sit, or None."""
        if len(calls) < 2 or any(kind not in _PARTS_VALUES for kind, _ in calls):
            return None
        xs = {str(args[0]) for _, args in calls}
        ps = {str(args[-1]) for _, args in calls}
        with_L = [args for kind, args in calls if "L" in ARGUMENTS[kind]]
        if len(xs) == 1 and len(ps) == 1 and with_L and len({str(a[1]) for a in with_L}) == 1:
            return with_L[0]
        return None

    def values(self, calls):
        """The compiled g(args) of each call (SX vectors): one external call each, or one in all."""
        point = self.one_point(calls)
        if point is None:
            return [self.functions[f"ext_{kind}"](*args) for kind, args in calls]
        parts = dict(zip(_PARTS_VALUES, self.functions["ext_parts"](*point)))
        return [parts[kind] for kind, _ in calls]

    def shared_blocks(self, calls):
        """For calls at one point: {(kind, argument): block} from one ext_parts_jac call; else None."""
        point = self.one_point(calls)
        if point is None:
            return None
        return dict(zip(_PARTS_BLOCKS, self.functions["ext_parts_jac"](*point)))

    def blocks(self, kind, args, shared=None):
        """[d g / d args[k] for each k] at ``args`` (SX): from ``shared`` (``shared_blocks``), or each
        Jacobian kernel called once."""
        if shared is not None:
            return [shared[(kind, arg)] for arg in ARGUMENTS[kind]]
        calls = {}
        out = []
        for arg in ARGUMENTS[kind]:
            name, k = _BLOCKS[(kind, arg)]
            if name not in calls:
                res = self.functions[name](*args)
                calls[name] = res if isinstance(res, (tuple, list)) else [res]
            out.append(calls[name][k])
        return out
