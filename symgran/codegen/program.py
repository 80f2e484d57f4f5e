"""Straight-line programs: what the printers print.

A :class:`Program` is a list of assignments ``w_k = e_k(inputs, w_<k)`` and
named output blocks, built by common-subexpression elimination.  Jacobians are
derived *on the program* by forward-mode differentiation over the assignments,
so each ``diff`` acts on one small expression.  This keeps derivation time and
code size near-linear in the model (about 1 s and 1,600 operations for the
rhs with its full Jacobian) where whole-tree ``Matrix.jacobian`` needs ~100 s.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

__all__ = ["Block", "Program", "program_from", "with_jacobians"]


@dataclass(frozen=True)
class Block:
    name: str
    shape: tuple[int, ...]
    exprs: tuple[sp.Expr, ...]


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
        out.append(Block(b.name, b.shape, tuple(reduced[k:k + len(b.exprs)])))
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
    index = {v: j for j, v in enumerate(all_vars)}
    derivs: dict[sp.Symbol, dict[int, sp.Expr]] = {}
    names = _symbols(prefix + "w")
    assignments = list(prog.assignments)

    def gradient(expr):
        grad: dict[int, sp.Expr] = {}
        # branch conditions: piecewise constant, derivative 0.  (Not every Boolean: a SymPy Symbol is
        # one, and a bare intermediate symbol as a block output carries its derivative.)
        if isinstance(expr, (sp.core.relational.Relational, sp.logic.boolalg.BooleanFunction,
                             sp.logic.boolalg.BooleanAtom)):
            return grad
        for a in sorted(expr.free_symbols, key=sp.default_sort_key):
            if a in index:
                terms = [(index[a], sp.diff(expr, a))]
            elif derivs.get(a):
                da = sp.diff(expr, a)
                terms = [(j, da * dw) for j, dw in derivs[a].items()]
            else:
                continue
            for j, term in terms:
                if term != 0:
                    grad[j] = grad.get(j, sp.Integer(0)) + term
        return {j: g for j, g in grad.items() if g != 0}

    for w, e in prog.assignments:
        named = {}
        for j, g in sorted(gradient(e).items()):
            if g.is_Atom:
                named[j] = g
            else:
                s = next(names)
                assignments.append((s, g))
                named[j] = s
        derivs[w] = named
    blocks = list(prog.blocks)
    for block_name, wrt, new_name in requests:
        b = prog.block(block_name)
        cols = [index[v] for v in wrt]
        exprs = []
        for out in b.exprs:
            grad = gradient(sp.sympify(out))
            exprs.extend(grad.get(j, sp.Integer(0)) for j in cols)
        blocks.append(Block(new_name, b.shape + (len(cols),), tuple(exprs)))
    # A second elimination merges what the derivative terms repeat.
    return _eliminate(tuple(assignments), blocks, prefix)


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
