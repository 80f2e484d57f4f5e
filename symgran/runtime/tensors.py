"""Numpy twins of the symbolic storage convention: six components <-> symmetric 3x3 (batched)."""
from __future__ import annotations

import numpy as np

__all__ = ["SYM_INDEX", "adjugate", "mean_pressure", "sym_matrix", "sym_components"]

#: The same order as ``symgran.symbolic.tensors.SYM_INDEX`` (11 22 33 12 13 23: B11 ... B23, T11 ... T23).
SYM_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def sym_matrix(c):
    """(..., 6) components -> (..., 3, 3) symmetric matrices."""
    c = np.asarray(c, dtype=float)
    if c.shape[-1] != 6:
        raise ValueError(f"a symmetric tensor has 6 components, got shape {c.shape}")
    B = np.empty(c.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(SYM_INDEX):
        B[..., i, j] = c[..., k]
        B[..., j, i] = c[..., k]
    return B


def sym_components(B):
    """(..., 3, 3) -> (..., 6) components (upper triangle, SYM_INDEX order)."""
    B = np.asarray(B)
    return np.stack([B[..., i, j] for i, j in SYM_INDEX], axis=-1)


def adjugate(M):
    """adj(M) for a small square M (the transposed cofactors), defined where M is singular too."""
    m = M.shape[0]
    if m == 1:
        return np.ones((1, 1))
    adj = np.empty_like(M)
    for i in range(m):
        for j in range(m):
            minor = np.delete(np.delete(M, i, axis=0), j, axis=1)
            adj[j, i] = (-1.0) ** (i + j) * np.linalg.det(minor)
    return adj


def mean_pressure(T11, T22, T33):
    """p = -(T11 + T22 + T33) / 3, the mean pressure every trajectory reports (numpy arrays or CasADi)."""
    return -(T11 + T22 + T33) / 3
