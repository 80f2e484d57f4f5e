"""Calling a CasADi Function on numpy arrays, without DM conversions.

``Function.buffer`` binds numpy memory to the inputs and outputs of one call.
Converting a DM result to numpy goes through Python lists (about 80 ns per
value, 4 ms for one 12 x 4000 integrator output); binding buffers costs
nothing per value.  CasADi reads and writes the nonzeros in column-major
order, so an (rows x cols) dense input or output is a C-ordered numpy array of
shape (cols, rows): an integrator's ``xf`` (nx x n_grid) arrives as (n_grid, nx).
"""
from __future__ import annotations

import numpy as np

__all__ = ["call_into"]


def call_into(fn, inputs: dict, outputs, stats: bool = False):
    """Evaluate ``fn`` on the named numpy inputs; return the named dense outputs.

    Inputs not named are zero.  Each output comes back as a C-ordered array of
    shape (cols, rows) of its sparsity.  A failed evaluation raises CasADi's
    RuntimeError, as a plain call does.  With ``stats``: (outputs, the call's
    statistics, e.g. an integrator's ``nfevals``).
    """
    buf, trigger = fn.buffer()
    keep = []
    for name, value in inputs.items():
        i = fn.index_in(name)
        a = np.ascontiguousarray(value, dtype=float)
        if a.size != fn.nnz_in(i):
            raise ValueError(f"{fn.name()}: input {name!r} has {a.size} values, expected {fn.nnz_in(i)}")
        keep.append(a)
        buf.set_arg(i, memoryview(a.reshape(-1)))
    results = {}
    for name in outputs:
        i = fn.index_out(name)
        sp = fn.sparsity_out(i)
        if not sp.is_dense():
            raise ValueError(f"{fn.name()}: output {name!r} is sparse; call_into returns dense outputs only")
        out = np.empty((sp.size2(), sp.size1()))
        buf.set_res(i, memoryview(out.reshape(-1)))
        results[name] = out
    trigger()
    return (results, buf.stats()) if stats else results
