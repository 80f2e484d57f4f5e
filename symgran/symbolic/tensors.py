"""Tensor helpers on 3x3 SymPy matrices.

Matrix products are spelled ``A @ B`` (or :func:`matmul`) and element-wise
products never appear here, so the two cannot be confused.  Every helper has a
numpy twin in the tests, checked on random non-diagonal inputs.
"""
from __future__ import annotations

import sympy as sp

from .guards import derivative

__all__ = [
    "SYM_INDEX",
    "identity",
    "symmetric_from_components",
    "symmetric_components",
    "velocity_gradient",
    "trace",
    "sym",
    "skew",
    "dev",
    "dot",
    "matmul",
    "inverse_via_adjugate",
    "d_scalar_d_symmetric",
]

#: Storage order of a symmetric tensor's six independent components (1-based
#: names in the state vector: 11 22 33 12 13 23).
SYM_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def identity() -> sp.Matrix:
    return sp.eye(3)


def symmetric_from_components(c) -> sp.Matrix:
    """The symmetric matrix whose components in :data:`SYM_INDEX` order are ``c``."""
    if len(c) != 6:
        raise ValueError(f"a symmetric tensor has 6 components, got {len(c)}")
    m = sp.zeros(3, 3)
    for value, (i, j) in zip(c, SYM_INDEX):
        m[i, j] = value
        m[j, i] = value
    return m


def symmetric_components(m: sp.Matrix) -> list:
    """The six components of a symmetric matrix in :data:`SYM_INDEX` order."""
    return [m[i, j] for i, j in SYM_INDEX]


def velocity_gradient(components) -> sp.Matrix:
    """L from its nine components, row-major: ``L[i, j] = dv_i/dx_j``."""
    if len(components) != 9:
        raise ValueError(f"L has 9 components, got {len(components)}")
    return sp.Matrix(3, 3, list(components))


def trace(a: sp.Matrix):
    return a[0, 0] + a[1, 1] + a[2, 2]


def sym(a: sp.Matrix) -> sp.Matrix:
    return (a + a.T) / 2


def skew(a: sp.Matrix) -> sp.Matrix:
    return (a - a.T) / 2


def dev(a: sp.Matrix) -> sp.Matrix:
    """Deviatoric part (2): A' = A - (A . I)/3 I."""
    return a - trace(a) / 3 * identity()


def dot(a: sp.Matrix, b: sp.Matrix):
    """Inner product A . B = tr(A B^T) of (2)."""
    return sum(a[i, j] * b[i, j] for i in range(3) for j in range(3))


def matmul(a: sp.Matrix, b: sp.Matrix) -> sp.Matrix:
    """Matrix product, spelled out so it is never mistaken for an element-wise one."""
    return a @ b


def inverse_via_adjugate(a: sp.Matrix) -> sp.Matrix:
    """A^-1 = adj(A)/det(A) for a general (not necessarily unimodular) A."""
    return a.adjugate() / a.det(method="berkowitz")


def d_scalar_d_symmetric(f, components) -> sp.Matrix:
    """Tensor derivative dF/dA of a scalar written in A's six components.

    A diagonal component appears once in the component list, an off-diagonal
    one stands for two equal entries A_ij = A_ji, so its partial derivative
    counts both: (dF/dA)_ij = 1/2 dF/dA_ij for i != j.  With this,
    dF/dA . dA = dF for every symmetric increment dA.
    """
    out = sp.zeros(3, 3)
    for c, (i, j) in zip(components, SYM_INDEX):
        g = derivative(f, c)
        if i == j:
            out[i, i] = g
        else:
            out[i, j] = g / 2
            out[j, i] = g / 2
    return out
