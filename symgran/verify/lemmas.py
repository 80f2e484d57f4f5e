"""Named lemmas on symmetric positive-definite B, each proved symbolically.

The invariants of a symmetric B are the elementary symmetric polynomials of
its eigenvalues (coefficients of the characteristic polynomial):
I1 = tr B = e1(λ), I2 = tr adj B = e2(λ), I3 = det B = e3(λ), and B is SPD
iff all λ > 0.  Each lemma states a sign of a polynomial in the invariants and
is proved by an exact identity in positive λ whose right side SymPy's
assumptions decide.  (16) of the paper, A_p·I >= 0, is lemma ``I1 I2 >= 9 I3``,
i.e. tr B · tr B^-1 >= 9.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..symbolic import tensors as t

__all__ = ["Lemma", "spd_lemmas", "prove"]

_lam = sp.symbols("lambda1:4", positive=True)
_e1 = sum(_lam)
_e2 = _lam[0] * _lam[1] + _lam[0] * _lam[2] + _lam[1] * _lam[2]
_e3 = _lam[0] * _lam[1] * _lam[2]


@dataclass(frozen=True)
class Lemma:
    name: str
    statement: str
    invariant_form: object          # polynomial in (I1, I2, I3)
    certificate: sp.Expr            # the same in eigenvalues, in a form with decidable sign
    strict: bool                    # > 0 (True) or >= 0 (False)


_I1, _I2, _I3 = sp.symbols("I1 I2 I3")

LEMMAS = (
    Lemma("trace positive", "tr B > 0 for SPD B", _I1, _e1, True),
    Lemma("trace of adjugate positive", "tr adj B > 0 for SPD B", _I2, _e2, True),
    Lemma("determinant positive", "det B > 0 for SPD B", _I3, _e3, True),
    Lemma("tr B tr B^-1 >= 9", "I1 I2 - 9 I3 >= 0 for SPD B; (16): A_p.I = (I1 I2 - 9 I3)/I2 >= 0",
          _I1 * _I2 - 9 * _I3,
          _lam[2] * (_lam[0] - _lam[1]) ** 2 + _lam[1] * (_lam[0] - _lam[2]) ** 2
          + _lam[0] * (_lam[1] - _lam[2]) ** 2, False),
)


def prove(lemma: Lemma) -> bool:
    """The eigenvalue identity holds exactly and its right side has the claimed sign."""
    lhs = lemma.invariant_form.subs({_I1: _e1, _I2: _e2, _I3: _e3})
    identity = sp.expand(lhs - lemma.certificate) == 0
    sign = lemma.certificate.is_positive if lemma.strict else lemma.certificate.is_nonnegative
    return bool(identity and sign)


def spd_lemmas(B: sp.Matrix):
    """(lemma, polynomial in B's components) for the symmetric matrix B."""
    inv = {_I1: t.trace(B), _I2: t.trace(B.adjugate()), _I3: B.det(method="berkowitz")}
    return [(lem, sp.expand(lem.invariant_form.subs(inv))) for lem in LEMMAS]
