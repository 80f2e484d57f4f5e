"""State groups declared by a derivation: checked when the model is built, named in every error."""
import pytest
import sympy as sp

from symgran.symbolic import ModelBuilder, SpecError
from symgran.symbolic import tensors as t
from symgran.symbolic.states import log_gap, uniform

B_NAMES = ("b11", "b22", "b33", "b12", "b13", "b23")


def builder(name="plain", volumetric_rate=None, tensor_rate=True):
    m = ModelBuilder(name)
    G = m.parameter("G", 1.0, "Pa", lower=0.0, positive=True)
    m.parameter("k_max", 2.0, "1", lower=0.0, positive=True)
    J = m.scalar_state("Jv", "volume ratio", kinematics="volumetric", lower=0.0, reference=1.0, initial=1.0,
                       sample=[log_gap(1.0, 1e-6, 0.1), uniform(1.0, 1.2)], aliases={"strain": "1 - strain"})
    B = m.tensor_state("Be", B_NAMES, "elastic distortion")
    k = m.scalar_state("k", "hardening", kinematics="internal", lower=0.5, upper="k_max", lower_open=False,
                       sample=[uniform(0.5, "0.9*k_max")])
    trL = sum(m.L[i, i] for i in range(3))
    Lp = t.dev(m.L)
    rates = dict(zip(B_NAMES, t.symmetric_components(t.matmul(Lp, B) + t.matmul(B, Lp.T)))) if tensor_rate else {}
    m.set_elastic_rates(Jv=J * trL if volumetric_rate is None else volumetric_rate(J, trL), **rates)
    m.set_density(1 / J)
    m.set_energy(J * G * (t.trace(B) - 3) + 0 * k)
    return m


def test_states_keep_the_declaration_order_and_the_groups_their_metadata():
    spec = builder().build()
    assert [q.name for q in spec.states] == ["Jv", *B_NAMES, "k"]
    J, B, k = (g.metadata(i) for g, i in zip(spec.groups, (0, 1, 7)))
    assert (J["kinematics"], J["reference"], J["aliases"]) == ("volumetric", 1.0, {"strain": "1 - strain"})
    assert B["kind"] == "unimodular_tensor" and B["index"] == 1 and B["components"] == B_NAMES
    assert (k["lower"], k["upper"], k["lower_open"], k["smooth"]) == (0.5, "k_max", False, k["sample"])
    assert spec.columns == ("dissipation",)          # no outputs: the default is dissipation alone


def test_an_elastic_rate_that_contradicts_its_kinematics_is_named():
    with pytest.raises(SpecError, match="elastic rate of 'Jv' .* kinematics \\(volumetric\\)"):
        builder(volumetric_rate=lambda J, trL: 2 * J * trL).build()
    with pytest.raises(SpecError, match="elastic rate of 'b11' is 0"):
        builder(tensor_rate=False).build()


@pytest.mark.parametrize("declare, message", [
    (lambda m: m.branch("bad", "k > nope"), "branch 'bad': 'k > nope' uses unknown names nope"),
    (lambda m: m.branch("syntax", "k >"), "branch 'syntax': cannot read"),
    (lambda m: m.smooth_where("__import__('os')"), "smooth_where: .* is not allowed"),
    (lambda m: m.columns("k"), "columns: 'k' is neither an output"),
    (lambda m: m.plot("stress", "T11", "T99"), "plot 'stress': unknown columns T99"),
])
def test_texts_naming_unknown_quantities_are_refused_at_build(declare, message):
    m = builder()
    declare(m)
    with pytest.raises(SpecError, match=message):
        m.build()


def test_a_bound_or_sample_naming_an_unknown_parameter_is_refused():
    m = ModelBuilder("plain")
    m.scalar_state("x", kinematics="internal", upper="x_max", sample=[uniform(0, 1)])
    m.set_density(sp.Integer(1))
    m.set_energy(sp.Integer(0))
    m.set_elastic_rates()
    with pytest.raises(SpecError, match="state 'x' bound or sample: 'x_max' uses unknown names x_max"):
        m.build()


@pytest.mark.parametrize("declare, message", [
    (lambda m: m.scalar_state("Jv", kinematics="volumetric", sample=[uniform(0, 1)]), "state name 'Jv' is already used"),
    (lambda m: m.scalar_state("G", kinematics="internal", sample=[uniform(0, 1)]), "state name 'G' is already used"),
    (lambda m: m.scalar_state("q", kinematics="elastic", sample=[uniform(0, 1)]), "kinematics must be one of"),
    (lambda m: m.scalar_state("q", kinematics="internal"), "needs sample="),
    (lambda m: m.tensor_state("C", ("c1", "c2")), "needs six component names"),
    (lambda m: m.tensor_state("C", [f"c{i}" for i in range(6)]), "at most one unimodular tensor"),
    (lambda m: m.named_state("rest", {"Jv": 1.0}), "named state 'rest': give exactly the states"),
])
def test_bad_declarations_are_named(declare, message):
    with pytest.raises(SpecError, match=message):
        declare(builder())


def test_a_model_without_states_is_a_missing_piece():
    m = ModelBuilder("empty")
    with pytest.raises(SpecError, match="missing piece: states"):
        m.build()


@pytest.mark.parametrize("name", ["J", "gamma", "p", "T12", "step"])
def test_a_state_may_not_take_a_toolkit_column_name(name):
    m = ModelBuilder("plain")
    with pytest.raises(SpecError, match=f"state name '{name}' is already used .* toolkit's columns"):
        m.scalar_state(name, kinematics="internal", sample=[uniform(0, 1)])
