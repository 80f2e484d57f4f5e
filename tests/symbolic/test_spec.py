"""ModelBuilder.singular_point: plain data in state and input order, checked when declared."""
import pytest
import sympy as sp

from symgran.symbolic.states import uniform
from symgran.symbolic import ModelBuilder, SingularPoint, SpecError

REST = {"J_se": 1.0, "b11": 1.0, "b22": 1.0, "b33": 1.0, "b12": 0.0, "b13": 0.0, "b23": 0.0, "phi_s": 0.6}


def builder():
    m = ModelBuilder("plain")
    J = m.scalar_state("J_se", kinematics="volumetric", lower=0.0, reference=1.0, sample=[uniform(0.9, 1.1)])
    Be = m.tensor_state("Be", ("b11", "b22", "b33", "b12", "b13", "b23"))
    phi = m.scalar_state("phi_s", kinematics="internal", lower=0.0, upper=1.0, sample=[uniform(0.1, 0.9)])
    G = m.parameter("G", 1.0, "Pa", lower=0.0, positive=True)
    m.set_density(phi / J)
    m.set_energy(G * (sp.trace(Be) - 3))
    Lp = m.L - (m.L[0, 0] + m.L[1, 1] + m.L[2, 2]) / 3 * sp.eye(3)
    rate = Lp * Be + Be * Lp.T
    m.set_elastic_rates(J_se=J * (m.L[0, 0] + m.L[1, 1] + m.L[2, 2]),
                        **{n: rate[i, j] for n, (i, j) in zip(("b11", "b22", "b33", "b12", "b13", "b23"),
                                                             ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)))})
    return m


def test_points_are_stored_in_state_and_input_order():
    m = builder()
    m.singular_point("rest", REST, doc="at rest")
    m.singular_point("shear", {**REST, "b12": 0.01}, {"L12": 0.7, "L33": -1})
    spec = m.build()
    assert spec.singular_points[0] == SingularPoint("rest", tuple(REST.values()), (0.0,) * 9, "at rest")
    shear = spec.singular_points[1]
    assert shear.state[4] == 0.01 and shear.inputs == (0.0, 0.7, 0, 0, 0, 0, 0, 0, -1.0)
    assert all(isinstance(v, float) for v in shear.state + shear.inputs)


def test_a_model_without_points_has_none():
    assert builder().build().singular_points == ()


@pytest.mark.parametrize("state, L, message", [
    ({k: v for k, v in REST.items() if k != "phi_s"}, None, "missing states phi_s"),
    (REST, {"L44": 1.0}, "unknown names L44"),
    ({**REST, "rho": 1.0}, None, "unknown names rho"),
    ({**REST, "J_se": float("nan")}, None, "finite number"),
    (REST, {"L11": float("inf")}, "finite number"),
    (REST, {"L11": "fast"}, "finite number"),
])
def test_a_wrong_point_is_refused_naming_what_is_wrong(state, L, message):
    with pytest.raises(SpecError, match=message):
        builder().singular_point("p", state, L)


def test_a_label_is_given_once():
    m = builder()
    m.singular_point("rest", REST)
    with pytest.raises(SpecError, match="'rest'"):
        m.singular_point("rest", REST)
    with pytest.raises(SpecError, match="not empty"):
        m.singular_point("", REST)
