"""The numpy storage helpers match the symbolic convention, on non-diagonal inputs."""
import numpy as np
import pytest
import sympy as sp

from symgran.runtime.tensors import SYM_INDEX, adjugate, sym_components, sym_matrix
from symgran.symbolic import tensors as t


@pytest.mark.parametrize("seed", range(3))
def test_round_trip_and_symbolic_twin(seed):
    rng = np.random.default_rng(seed)
    c = rng.normal(size=(4, 6))
    B = sym_matrix(c)
    np.testing.assert_array_equal(B, np.transpose(B, (0, 2, 1)))
    np.testing.assert_array_equal(sym_components(B), c)
    symbolic = np.array(t.symmetric_from_components([sp.Float(v) for v in c[0]]), dtype=float)
    np.testing.assert_array_equal(B[0], symbolic)
    assert SYM_INDEX == t.SYM_INDEX


def test_wrong_width_is_rejected():
    with pytest.raises(ValueError, match="6 components"):
        sym_matrix(np.zeros(5))


def test_adjugate_is_det_times_inverse_and_annihilates_a_singular_matrix():
    rng = np.random.default_rng(3)
    for m in (1, 2, 3):
        M = rng.standard_normal((m, m))
        assert np.allclose(adjugate(M), np.linalg.det(M) * np.linalg.inv(M), rtol=0, atol=1e-12)
    S = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.5, -1.0, 2.0]])        # rank 2
    adj = adjugate(S)
    assert np.abs(adj).max() > 1.0 and np.allclose(adj @ S, 0.0, atol=1e-12)
