"""The granular model with D_d in (28) exactly as printed in (30).

Differs from ``granular`` only there: (30) is twice what (14) gives for the
energy (18), which lets the dissipation go negative (ERRATA).  Kept so users
can compare with the paper and so the verifier has a real model to catch.
"""
from symgran.symbolic.loader import load_sibling

_granular = load_sibling(__file__, "granular")


def model():
    spec = _granular.build(name="granular_as_printed", distortional_dissipation=_granular.DD_PRINTED,
                           doc=__doc__.strip().splitlines()[0])
    return spec
