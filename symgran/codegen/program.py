"""Straight-line programs: what the printers print.

A :class:`Program` is a list of assignments ``w_k = e_k(inputs, w_<k)`` and
named output blocks, built by common-subexpression elimination.  Jacobians are
derived *on the program* by forward-mode differentiation over the assignments,
so each derivative acts on one small expression.  This keeps derivation time
and code size near-linear in the model (about 1 s and 1,700 operations for the
rhs with its full Jacobian) where whole-tree ``Matrix.jacobian`` needs ~100 s.
The rules are the kink-safe ones of ``symgran.symbolic.guards.tangent``: a
branch's derivative, chain rule included, stays inside the branch that selects
it, so an intermediate that is non-finite outside its branch never meets the
branch's 0.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import sympy as sp

from ..symbolic.guards import tangent

__all__ = ["Block", "Program", "program_from", "with_jacobians"]


@dataclass(frozen=True)
class Block:
    """Named outputs, row-major; a Jacobian block says which block it differentiates (``of``) and in
    which variables (``wrt``, their names: its last axis)."""

    name: str
    shape: tuple[int, ...]
    exprs: tuple[sp.Expr, ...]
    of: str = ""
    wrt: tuple[str, ...] = ()


@dataclass(frozen=True)
class Program:
    assignments: tuple[tuple[sp.Symbol, sp.Expr], ...]
    blocks: tuple[Block, ...]

    def block(self, name) -> Block:
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(name)

    def expressions(self):
        yield from (e for _, e in self.assignments)
        for b in self.blocks:
            yield from b.exprs

    def count_ops(self) -> int:
        return sum(sp.count_ops(e) for e in self.expressions())


def _symbols(prefix):
    return sp.numbered_symbols(prefix, real=True)


def _eliminate(assignments, blocks, prefix):
    """cse over assignments and block outputs, keeping assignment order valid."""
    exprs = [e for _, e in assignments] + [e for b in blocks for e in b.exprs]
    reps, reduced = sp.cse(exprs, symbols=_symbols(prefix), order="canonical")
    n = len(assignments)
    merged = _topological(tuple(reps) + tuple((s, e) for (s, _), e in zip(assignments, reduced[:n])))
    out, k = [], n
    for b in blocks:
        out.append(replace(b, exprs=tuple(reduced[k:k + len(b.exprs)])))
        k += len(b.exprs)
    return Program(merged, tuple(out))


def program_from(blocks: dict, prefix="w") -> Program:
    """Program for ``{name: (shape, exprs)}`` by deterministic cse."""
    bl = [Block(name, tuple(shape), tuple(sp.sympify(e) for e in exprs)) for name, (shape, exprs) in blocks.items()]
    for b in bl:
        size = 1
        for n in b.shape:
            size *= n
        if size != len(b.exprs):
            raise ValueError(f"block {b.name}: shape {b.shape} does not hold {len(b.exprs)} values")
    return _eliminate((), bl, prefix)


def with_jacobians(prog: Program, requests, prefix="d") -> Program:
    """Add blocks d(block)/d(wrt) for each ``(block_name, wrt, new_name)``.

    The new block has shape ``block.shape + (len(wrt),)``, row-major.
    """
    requests = list(requests)
    all_vars = []
    for _, wrt, _ in requests:
        for v in wrt:
            if v not in all_vars:
                all_vars.append(v)
    # each variable's own tangent; an intermediate's is added as it is differentiated
    seeds = {v: {j: sp.Integer(1)} for j, v in enumerate(all_vars)}
    index = {v: j for j, v in enumerate(all_vars)}
    names = _symbols(prefix + "w")
    assignments = list(prog.assignments)

    def name(g):
        s = next(names)
        assignments.append((s, g))
        return s

    for w, e in prog.assignments:
        named = {j: (g if g.is_Atom else name(g)) for j, g in tangent(e, seeds, name).items()}
        if named:
            seeds[w] = named
    blocks = list(prog.blocks)
    for block_name, wrt, new_name in requests:
        b = prog.block(block_name)
        cols = [index[v] for v in wrt]
        exprs = []
        for out in b.exprs:
            grad = tangent(sp.sympify(out), seeds, name)
            exprs.extend(grad.get(j, sp.Integer(0)) for j in cols)
        blocks.append(Block(new_name, b.shape + (len(cols),), tuple(exprs), of=b.name,
                            wrt=tuple(v.name for v in wrt)))
    # A second elimination merges what the derivative terms repeat.
    return _prune(_eliminate(tuple(assignments), blocks, prefix))


def _prune(prog: Program) -> Program:
    """Without the assignments that no block needs (a partial named for a column no request keeps)."""
    needed = set().union(*(sp.sympify(e).free_symbols for b in prog.blocks for e in b.exprs))
    kept = []
    for s, e in reversed(prog.assignments):
        if s in needed:
            kept.append((s, e))
            needed |= e.free_symbols
    return Program(tuple(reversed(kept)), prog.blocks)


def _topological(assignments):
    defined = {s for s, _ in assignments}
    done, order = set(), []
    pending = list(assignments)
    while pending:
        rest = []
        for s, e in pending:
            if (e.free_symbols & defined) <= done:
                order.append((s, e))
                done.add(s)
            else:
                rest.append((s, e))
        if len(rest) == len(pending):
            raise RuntimeError("cyclic assignments in program")
        pending = rest
    return tuple(order)
