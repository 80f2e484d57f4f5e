"""The state metadata's one reader: admissibility, offsets, sampling and initial tables of any model."""
import numpy as np
import pytest

from symgran.runtime.conditions import ConditionError, evaluate, names_in
from symgran.runtime.model import Model


@pytest.fixture(scope="module")
def granular():
    return Model("granular")


def test_conditions_evaluate_on_arrays_and_refuse_code():
    v = {"a": np.array([1.0, -2.0, 3.0]), "b": 2.0}
    assert evaluate("a > 0 and abs(a) < b", v).tolist() == [True, False, False]
    assert evaluate("0 < a <= 3 or not a > -3", v).tolist() == [True, False, True]
    assert evaluate("0.5*b", v) == 1.0 and evaluate(2.5, v) == 2.5
    assert names_in("max(a, b) - c**2") == {"a", "b", "c"}
    for bad in ("__import__('os')", "a.real", "[a]", "'text'", "a if b else c", "lambda: 1", "True"):
        with pytest.raises(ConditionError):
            names_in(bad)
    with pytest.raises(ConditionError, match="no value for c"):
        evaluate("a + c", v)


def test_domain_messages_name_the_state_and_the_bound(granular):
    L, P = granular.layout, granular.parameters()
    x = L.named_states["table5"]
    bad = np.array([x, x, x, x, x])
    bad[1, 0] = -0.1                       # J_se outside (0, inf)
    bad[2, 7] = 0.7                        # phi_s above phi_J
    bad[3, 1:4] = [1.0, 1.0, 1.01]         # det Be != 1
    bad[4, 2] = np.nan
    why = L.problems(bad, P)
    assert why[0] == ""
    assert why[1] == "J_se must be in (0.0, inf); got -0.1"
    assert why[2] == "phi_s must be in (0.0, phi_J = 0.64); got 0.7"
    assert why[3].startswith("|det Be_bar - 1| must be <= 1e-08")
    assert why[4] == "the state is not finite"
    assert L.problems(bad[2], None)[0] == ""      # a parameter bound is skipped without parameters


def test_reference_sampling_and_initial_tables_follow_the_metadata(granular):
    L, P = granular.layout, granular.parameters()
    assert L.reference().tolist() == [1, 1, 1, 1, 0, 0, 0, 0]
    X = L.sample(np.random.default_rng(0), 4000, P)
    assert np.all(L.problems(X, P) == "")
    assert 0.15 < np.mean(X[:, 0] > 1) < 0.35          # a quarter expanded
    assert X[:, 7].max() > 0.64 * (1 - 1e-6)            # phi_s approaches phi_J
    x = L.initial_state({"eps_v": 0.01, "phi_s": 0.6, "b12": 0.1})
    assert x[0] == 0.99 and abs(L.det_defect(x)[0]) < 1e-15
    assert L.initial_state({"state": "table5_mirrored"})[4] == -L.named_states["table5"][4]
    for table, message in (({"phi_s": 0.6, "J_se": 1, "eps_v": 0}, "give J_se or eps_v, not both"),
                           ({"J_se": 1.0}, "needs phi_s"), ({"phi_s": 0.6, "J": 1}, "unknown key 'J'"),
                           ({"state": "nope"}, "unknown state 'nope'"),
                           ({"state": "table5", "phi_s": 0.5}, "not both \\(phi_s\\)")):
        with pytest.raises(ValueError, match=message):
            L.initial_state(table)


def test_definiteness_and_det_agree_with_numpy_on_random_tensors(granular):
    """The check's Sylvester criterion and written-out det against numpy's eigvalsh and det, on random
    symmetric tensors of which about half are indefinite (det is not 1 there, so only definiteness
    and det_defect are compared)."""
    L = granular.layout
    rng = np.random.default_rng(3)
    X = np.tile(L.named_states["table5"], (4000, 1))
    X[:, 1:7] = rng.normal(size=(4000, 6)) + np.array([1.5, 1.5, 1.5, 0, 0, 0])
    from symgran.runtime.tensors import sym_matrix
    B = sym_matrix(X[:, 1:7])
    definite = np.linalg.eigvalsh(B)[:, 0] > 0
    assert 0.2 < definite.mean() < 0.8
    why = L.problems(X, granular.parameters())
    assert np.array_equal(np.char.find(why.astype(str), "positive definite") >= 0, ~definite)
    np.testing.assert_allclose(L.det_defect(X), np.linalg.det(B) - 1, rtol=0, atol=1e-12)
