"""A step's ODE for CVODES on the generated C, with its Jacobian assembled by the chain rule.

A driver writes the ODE of a step in SX as before, but through a
:class:`Recorder`: each ``rhs_expr``, ``stress_expr`` or ``energetics_expr``
returns a fresh placeholder y_c and records the call g_c(args).  ``oracle``
then makes the Function that ``casadi.integrator`` takes:

* values: each y_c is one call of the compiled g_c (``runtime.casadi_externals``),
  so CVODES's right-hand side no longer runs the model's 1,500 operations on
  CasADi's SX virtual machine;
* Jacobian, for v in (t, x, p):

      d ode/d v = ∂ode/∂v + Σ_c (∂ode/∂y_c) Σ_a (∂g_c/∂a)(∂a/∂v)

  with ∂ode/∂y_c and ∂a/∂v by CasADi AD of the (small) explicit part -- L(t, x),
  the dilatation, a coupling -- and ∂g_c/∂a the compiled Jacobian blocks, only
  the rows of g_c the ODE reads.

CasADi honours a custom Jacobian only through a call, so the oracle is an MX
call of the SX Function that carries it.  Derivatives beyond the first (e.g.
integrator sensitivities) are not available on this path; CasADi refuses them
naming the external, and ``graph="sx"`` gives them.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..runtime.casadi_externals import ARGUMENTS, sizes

__all__ = ["Recorder", "mx_call", "oracle", "oracle_functions", "on_sx_graph", "sparse_jacobian"]


class Recorder:
    """The model's ``*_expr`` interface, recording calls and returning placeholders."""

    def __init__(self, externals, n_x):
        """``externals``: the compiled externals (None: the SX graph); ``n_x``: the model's states."""
        self.externals = externals
        self.sizes = externals.sizes if externals is not None else sizes(n_x)   # each function's output length
        self.calls = []          # (kind, args, placeholder)
        self._placeholders = set()      # the placeholders' element hashes, for the check in _record

    def rhs_expr(self, x, L, p):
        return self._record("rhs", (x, L, p))

    def stress_expr(self, x, p):
        return self._record("stress", (x, p))

    def stress_rate_expr(self, x, L, p):
        return self._record("stress_rate", (x, L, p))

    def energetics_expr(self, x, L, p):
        return self._record("energetics", (x, L, p))

    def substitute(self, old, new):
        """Replace ``old`` by ``new`` in the recorded arguments (e.g. t by t_a + tau delta); returns a
        function that does the same to the caller's expressions."""
        def sub(e):
            return ca.substitute([e], [old], [new])[0]
        self.calls = [(kind, tuple(sub(a) for a in args), y) for kind, args, y in self.calls]
        return sub

    def _record(self, kind, args):
        args = tuple(ca.SX(a) for a in args)
        for name, a in zip(ARGUMENTS[kind], args):      # by the symbols each argument reads: linear in the calls
            if any(s.element_hash() in self._placeholders for s in ca.symvar(a)):
                raise ValueError(f"{kind}: argument {name} depends on another model function's output; "
                                 f"the compiled graph takes model-function arguments in t, x and p only "
                                 f"(use graph='sx')")
        y = ca.SX.sym(f"{kind}{len(self.calls)}", self.sizes[kind])
        self._placeholders.update(y[i].element_hash() for i in range(y.numel()))
        self.calls.append((kind, args, y))
        return y


DENSE_ROW = 64            # a row of a Jacobian that reads more of its variables than this is taken alone


def sparse_jacobian(e, v):
    """``ca.jacobian(e, v)`` with each row that reads more than DENSE_ROW of v (a sum over a whole
    structure, e.g. a layer's work or dissipation) taken alone, in reverse mode: CasADi colours
    the columns of a Jacobian as a whole, and one dense row makes that cost the square of its size."""
    reads = np.bincount(np.asarray(ca.jacobian_sparsity(e, v).get_triplet()[0], dtype=int), minlength=e.numel())
    dense = np.flatnonzero(reads > DENSE_ROW)
    if not len(dense):
        return ca.jacobian(e, v)
    rest = np.flatnonzero(reads <= DENSE_ROW)
    stacked = ca.vertcat(ca.jacobian(e[rest.tolist()], v), *[ca.jacobian(e[int(i)], v) for i in dense])
    order = np.argsort(np.concatenate([rest, dense]))            # back to the rows of e
    return stacked[order.tolist(), :]


def on_sx_graph(model, recorder, ode):
    """``ode`` with each placeholder replaced by the model's SX graph of its function (the SX
    counterpart of ``oracle``: CasADi AD throughout)."""
    if not recorder.calls:
        return ode
    g = model.casadi_graphs()
    values = [getattr(g, f"{kind}_expr")(*args) for kind, args, _ in recorder.calls]
    return ca.substitute([ode], [y for _, _, y in recorder.calls], values)[0]


def oracle(name, recorder: Recorder, t, x, p, ode, z=None, alg=None):
    """The DAE Function (inputs t, x, z, p, u; outputs ode, alg, quad, zero) for CVODES, or with
    algebraic states ``z`` and equations ``alg`` for IDAS."""
    return mx_call(oracle_functions(name, recorder, t, x, p, ode, z, alg)[0])


def mx_call(inner):
    """``inner`` behind an MX call: CasADi uses a custom Jacobian only through a call."""
    mx = [ca.MX.sym(inner.name_in(i), inner.sparsity_in(i)) for i in range(inner.n_in())]
    return ca.Function(inner.name().removesuffix("_compiled"), mx, inner.call(mx), inner.name_in(), inner.name_out())


def oracle_functions(name, recorder: Recorder, t, x, p, ode, z=None, alg=None):
    """(inner, jacobian): the SX DAE Function ``<name>_compiled`` that calls the compiled model
    functions, with ``jacobian`` = ``jac_<name>_compiled`` (all blocks, assembled by the chain rule)
    as its custom Jacobian; ``oracle`` calls it from MX."""
    ext = recorder.externals
    placeholders = [y for _, _, y in recorder.calls]
    calls = [(kind, args) for kind, args, _ in recorder.calls]
    values = ext.values(calls)
    shared = ext.shared_blocks(calls)
    z = ca.SX.sym("z", 0) if z is None else z
    alg = ca.SX(0, 1) if alg is None else alg

    def evaluated(e):
        return ca.substitute([e], placeholders, values)[0] if placeholders else e

    # one Jacobian of everything, e = (ode, alg) in v = (t, x, z, p), split into blocks at the end
    e, v = ca.vertcat(ode, alg), ca.vertcat(t, x, z, p)
    J = sparse_jacobian(e, v)
    if placeholders:
        A_all = sparse_jacobian(e, ca.vertcat(*placeholders))
        # the chain rule as three products, each linear in the number of calls:
        # de/dv += A_all[:, read] B D, with D = d(all arguments)/dv, B the compiled blocks dg_c/da of
        # each call (the rows of g_c the DAE reads) side by side per call and diagonal over calls
        start, read, B, arguments = 0, [], [], []
        for kind, args, y in recorder.calls:
            A = A_all[:, start:start + y.numel()]
            if A.nnz():
                rows = sorted(set(A.sparsity().get_col()))      # the components of y_c that the DAE reads
                read += [start + r for r in rows]
                B.append(ca.horzcat(*[block[rows, :] for block in ext.blocks(kind, args, shared)]))
                arguments += [ca.vec(a) for a in args]
            start += y.numel()
        if read:
            D = sparse_jacobian(ca.vertcat(*arguments), v)
            J += ca.mtimes(A_all[:, read], ca.mtimes(ca.diagcat(*B), D))
    J = evaluated(J)
    n_o, n_x, n_z = ode.numel(), x.numel(), z.numel()
    cols = {"t": slice(0, 1), "x": slice(1, 1 + n_x), "z": slice(1 + n_x, 1 + n_x + n_z),
            "p": slice(1 + n_x + n_z, v.numel())}
    rows = {"ode": slice(0, n_o), "alg": slice(n_o, n_o + alg.numel())}
    u, empty = ca.SX.sym("u", 0), ca.SX(0, 1)
    ins, outs = [t, x, z, p, u], [evaluated(ode), evaluated(alg), empty, empty]
    in_names, out_names = ca.dyn_in(), ca.dyn_out()
    blocks, block_names = [], []
    for oname, o in zip(out_names, outs):
        for iname, i in zip(in_names, ins):
            known = oname in rows and iname in cols
            blocks.append(J[rows[oname], cols[iname]] if known else ca.SX(o.numel(), i.numel()))
            block_names.append(f"jac_{oname}_{iname}")
    nominal = [ca.SX.sym(f"out_{n}", ca.Sparsity(o.size1(), o.size2())) for n, o in zip(out_names, outs)]
    inner_name = f"{name}_compiled"
    jacobian = ca.Function(f"jac_{inner_name}", ins + nominal, blocks,
                           in_names + [f"out_{n}" for n in out_names], block_names)
    inner = ca.Function(inner_name, ins, outs, in_names, out_names,
                        {"custom_jacobian": jacobian, "jac_penalty": 0, "never_inline": True})
    return inner, jacobian
