"""symgran verify on models declared here, with states unlike the granular model's.

``small``: a volume ratio J (volumetric) and a unimodular tensor C (7 states), a neo-Hookean-like
energy and a viscous relaxation of C towards I along the unimodular direction A = C - 3/tr(C^-1) I
(as A_p of (9)); its own BRANCHES and SMOOTH_WHERE.  ``volume_only``: J alone (no tensor state).
Each check reads the model's metadata; a branch that cannot be hit, or a SMOOTH_WHERE that never
holds, fails the check that needs it, naming it.
"""
import numpy as np
import pytest

from symgran.codegen.generate import write_models
from symgran.runtime.model import load_generated_module
from symgran.symbolic.loader import load_model_spec
from symgran.verify import FAIL, NOT_PROVED, NOT_RUN, PASS, verify
from symgran.verify.numerical import (check_backends, check_determinant_rate, check_falsification, check_jacobians,
                                      smooth_points)
from symgran.verify.symbolic import check_unimodularity

SMALL = '''"""A volume ratio and a unimodular tensor relaxing towards I."""
import sympy as sp

from symgran.symbolic import ModelBuilder, tensors as t
from symgran.symbolic.states import log_gap, uniform


def model():
    m = ModelBuilder("{name}", __doc__)
    K = m.parameter("K", 5.0, "Pa", lower=0.0, positive=True)
    G = m.parameter("G", 2.0, "Pa", lower=0.0, positive=True)
    eta = m.parameter("eta", 0.5, "1/s", lower=0.0, positive=True)
    rho0 = m.parameter("rho0", 3.0, "kg/m^3", lower=0.0, positive=True)
    J = m.scalar_state("Jv", "volume ratio", kinematics="volumetric", lower=0.0, reference=1.0, initial=1.0,
                       sample=[log_gap(1.0, 1e-6, 0.2, "below"), uniform(1.0, 1.3)], smooth=[uniform(0.8, 0.99)])
    C = m.tensor_state("C", ("c11", "c22", "c33", "c12", "c13", "c23"), "elastic distortion")
    trL = sum(m.L[i, i] for i in range(3))
    Lp = t.dev(m.L)
    m.set_density(rho0 / J)
    m.set_energy((K * (J - 1) ** 2 / 2 + G * (t.trace(C) - 3) / 2) / rho0)
    names = ("c11", "c22", "c33", "c12", "c13", "c23")
    m.set_elastic_rates(Jv=J * trL, **dict(zip(names, t.symmetric_components(t.matmul(Lp, C) + t.matmul(C, Lp.T)))))
    A = C - 3 / t.trace(t.inverse_via_adjugate(C)) * t.identity()
    m.set_inelastic_rates(**dict(zip(names, t.symmetric_components(-eta * A))))
    m.output("p", -t.trace(m.stress()) / 3, "Pa", "pressure")
    m.output("distortion", t.trace(C) - 3, "1", "tr C - 3")
    m.singular_point("rest", {{"Jv": 1.0, "c11": 1.0, "c22": 1.0, "c33": 1.0, "c12": 0.0, "c13": 0.0, "c23": 0.0}})
{declarations}
    return m.build()
'''

BRANCHES = ('    m.branch("compressed", "Jv < 1")\n'
            '    m.branch("expanded", "Jv > 1")\n'
            '    m.branch("strongly distorted", "distortion > 1")\n'
            '    m.smooth_where("distortion > 1e-5 and p > 0")\n')

VOLUME_ONLY = '''"""A volume ratio alone."""
from symgran.symbolic import ModelBuilder
from symgran.symbolic.states import uniform


def model():
    m = ModelBuilder("volume_only", __doc__)
    K = m.parameter("K", 5.0, "Pa", lower=0.0, positive=True)
    J = m.scalar_state("Jv", "volume ratio", kinematics="volumetric", lower=0.0, reference=1.0, initial=1.0,
                       sample=[uniform(0.7, 1.3)])
    m.set_density(1 / J)
    m.set_energy(K * (J - 1) ** 2 / 2)
    m.set_elastic_rates(Jv=J * sum(m.L[i, i] for i in range(3)))
    m.output("p", -(m.stress()[0, 0] + m.stress()[1, 1] + m.stress()[2, 2]) / 3, "Pa", "pressure")
    m.branch("compressed", "Jv < 1")
    return m.build()
'''


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """The models generated into a temporary folder: (derivations, generated)."""
    root = tmp_path_factory.mktemp("any_model")
    src, out = root / "derivations", root / "generated"
    src.mkdir()
    texts = {
        "small": SMALL.format(name="small", declarations=BRANCHES),
        "small_unreachable": SMALL.format(name="small_unreachable", declarations=BRANCHES
                                          + '    m.branch("beyond the sampled J", "Jv > 2")\n'),
        "small_never_smooth": SMALL.format(name="small_never_smooth",
                                           declarations='    m.smooth_where("Jv > 1 and Jv < 1")\n'),
        "volume_only": VOLUME_ONLY,
    }
    for name, text in texts.items():
        (src / f"{name}.py").write_text(text)
    write_models(src, out, list(texts))
    return src, out


def module(models, name):
    return load_generated_module(name, "numpy", models[1])


def defaults(numpy_module):
    return np.array(numpy_module.PARAMETER_DEFAULTS)


def test_the_numerical_checks_read_the_model_s_own_states_and_branches(models):
    small = module(models, "small")
    assert len(small.STATE_NAMES) == 7 and small.SMOOTH_WHERE == "distortion > 1e-5 and p > 0"
    P = defaults(small)
    fals = check_falsification(small, P, n=20_000)
    assert fals.status == PASS, fals.where
    assert list(fals.data["branch_fractions"]) == ["compressed", "expanded", "strongly distorted"]
    assert all(f > 0.01 for f in fals.data["branch_fractions"].values())
    det = check_determinant_rate(small, P, n=5000)
    assert det.status == PASS and "samples of C" in det.detail
    jac = check_jacobians(small, P, n=20)
    assert jac.status == PASS, jac.where


def test_smooth_points_satisfy_smooth_where_and_lie_in_the_smooth_pieces(models):
    small = module(models, "small")
    P = defaults(small)
    X, L = smooth_points(small, P, np.random.default_rng(0), 50)
    assert X.shape == (50, 7) and L.shape == (50, 9)
    assert np.all((X[:, 0] >= 0.8) & (X[:, 0] <= 0.99))                       # J's smooth piece
    out = small.outputs(X, L, P)
    assert np.all(out[:, small.OUTPUT_NAMES.index("distortion")] > 1e-5)
    assert np.all(out[:, small.OUTPUT_NAMES.index("p")] > 0)


def test_a_branch_that_is_never_hit_fails_the_falsification_naming_it(models):
    broken = module(models, "small_unreachable")
    r = check_falsification(broken, defaults(broken), n=20_000)
    assert r.status == FAIL
    assert r.data["branch_fractions"]["beyond the sampled J"] == 0
    assert "branches never hit" in r.where and "'beyond the sampled J' (Jv > 2)" in r.where
    assert "compressed" not in r.where


def test_a_smooth_where_that_never_holds_fails_the_jacobian_check_naming_it(models):
    broken = module(models, "small_never_smooth")
    r = check_jacobians(broken, defaults(broken), n=5)
    assert r.status == FAIL
    assert "SMOOTH_WHERE = 'Jv > 1 and Jv < 1'" in r.where and "only 0 of" in r.where


def test_without_a_tensor_state_the_tensor_checks_are_not_run_and_say_why(models):
    src, _ = models
    volume = module(models, "volume_only")
    P = defaults(volume)
    assert volume.STATE_NAMES == ("Jv",)
    det = check_determinant_rate(volume, P)
    assert det.status == NOT_RUN and det.where == "no unimodular tensor state"
    uni = check_unimodularity(load_model_spec(src / "volume_only.py"))
    assert uni.status == NOT_RUN and "no unimodular tensor state" in uni.where
    assert check_falsification(volume, P, n=5000).status == PASS
    assert check_jacobians(volume, P, n=5).status == PASS        # no SMOOTH_WHERE: every smooth point


@pytest.mark.slow
def test_every_check_of_verify_runs_on_a_model_unlike_the_granular_one(models):
    src, out = models
    results = {r.name: r for r in verify("small", derivations=src, generated=out, samples=20_000)}
    # no certificate: not proved, as for any model that declares none
    assert results.pop("dissipation certificate").status == NOT_PROVED
    assert results.pop("hyperelastic reduction").status == NOT_PROVED
    for name, r in results.items():
        assert r.status == PASS, (name, r.where)
    assert results["finite at singular points"].data["points"] == ["rest"]


def test_the_backends_agree_on_the_small_model(models):
    from symgran.runtime.model import Model
    m = Model("small", directory=models[1])
    r = check_backends(m.numpy, m.casadi_functions(), defaults(m.numpy), n=50)
    assert r.status == PASS, r.where
