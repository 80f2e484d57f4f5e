"""overstress_hardening: verified with no toolkit code written for it, closed forms, and broken variants caught.

The model (derivations/overstress_hardening.py): the energy and stress of maxwell_neo_hookean,
T = K (1 - 1/J_e) I + (G/J_e) B', with

    Gamma  = Gamma0 <gamma_e - kappa>/kappa,  gamma_e = sqrt(3/2)|B'|/2               (33)
    B'     = L'B + BL'^T - Gamma A_p                                                 (9)
    kappa' = h Gamma (kappa_inf - kappa).

Closed forms used below:

* Below yield (gamma_e < kappa) Gamma = 0 and the response is hyperelastic: a simple shear
  F = I + g e1 (x) e2 from rest gives B = F F^T, gamma_e = (g/2) sqrt(g^2 + 3) (from
  |B'|^2 = 2 g^4/3 + 2 g^2) and T12 = G g.  First yield where gamma_e = kappa:
  g_y^2 = (sqrt(9 + 16 kappa^2) - 3)/2.
* At L = 0 the deviatoric part of (9) is (B')' = -Gamma B', so B'(t) = exp(-int Gamma) B'(t0):
  the deviatoric stress keeps its direction (N1/T12 constant) and gamma_e falls until it meets
  kappa, where Gamma = 0: a solid keeps the stress of its hardened elastic limit.
* Steady simple shear at rate gd, kappa = kappa_inf: B' = 0 is the Maxwell steady state of
  tests/models/test_maxwell_neo_hookean.py with W = gd/Gamma: B = a [[1 + 2W^2, W, 0], [W, 1, 0],
  [0, 0, 1]], a = (1 + W^2)^(-1/3), where W solves W Gamma0 (gamma_e(B(W))/kappa_inf - 1) = gd.
"""
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from symgran.codegen.generate import default_derivations_dir
from symgran.paths import read_path, run_path
from symgran.runtime import Model
from symgran.symbolic.loader import load_model_spec
from symgran.verify import FAIL, NOT_PROVED, PASS, verify
from symgran.verify.symbolic import check_dissipation_certificate, check_hyperelastic_reduction, check_unimodularity

from .helpers import (EXAMPLES, L_row_major, by_name, components, gamma_e, integrate, simple_shear_B, steady_shear_B,
                      variant)

NAME = "overstress_hardening"
TOOLKIT = Path(__file__).resolve().parents[2] / "symgran"


@pytest.fixture(scope="module")
def m():
    return Model(NAME)


@pytest.fixture(scope="module")
def P(m):
    return m.parameters()


def state(J_e, B, kappa):
    return np.concatenate([[J_e], components(B), [kappa]])


# -- verification with no toolkit code written for the model --------------------------------------

def test_the_toolkit_names_nothing_of_the_new_models():
    names = ("overstress_hardening", "maxwell_neo_hookean", "kappa_inf", "Gamma0", "J_e", "rho_z", "det_Be_minus_1")
    pattern = re.compile("|".join(rf"\b{n}\b" for n in names))
    hits = [f"{p.relative_to(TOOLKIT)}: {line.strip()}" for p in sorted(TOOLKIT.rglob("*.py"))
            for line in p.read_text().splitlines() if pattern.search(line)]
    assert not hits, hits


def test_the_symbolic_checks_prove_unimodularity_the_hyperelastic_reduction_and_D_nonnegative():
    spec = load_model_spec(default_derivations_dir() / f"{NAME}.py")
    assert check_unimodularity(spec).status == PASS
    assert check_hyperelastic_reduction(spec).status == PASS
    cert = check_dissipation_certificate(spec)          # also proves Gamma >= 0 from its definition
    assert cert.status == PASS, cert.where
    assert "tr B tr B^-1 >= 9" in cert.data["lemmas"]
    assert len(cert.data["branches"]) == 2


def test_every_check_of_verify_passes():
    results = by_name(verify(NAME, samples=20_000))
    for name, r in results.items():
        assert r.status == PASS, (name, r.where)
    fractions = results["falsification D >= 0"].data["branch_fractions"]
    assert set(fractions) == {label for label, _ in Model(NAME).numpy.BRANCHES}
    assert all(f > 0.01 for f in fractions.values()), fractions


# -- closed forms -------------------------------------------------------------------------------------

def test_below_yield_the_response_is_hyperelastic(m, P):
    G, kappa0 = m.defaults["G"], m.layout.named_states["rest"][-1]
    g = 0.01
    assert g / 2 * np.sqrt(g ** 2 + 3) < kappa0 == pytest.approx(0.01)
    X = integrate(m, m.layout.named_states["rest"], L_row_major(L12=1.0), np.array([g]), P)
    assert np.max(np.abs(X[-1] - state(1.0, simple_shear_B(g), kappa0))) < 1e-12
    assert m.stress(X[-1], P)[3] == pytest.approx(G * g, rel=1e-10)


def test_first_yield_is_where_gamma_e_meets_kappa(m, P):
    kappa0 = m.layout.named_states["rest"][-1]
    g_y = np.sqrt((np.sqrt(9 + 16 * kappa0 ** 2) - 3) / 2)
    names = m.output_names
    for factor, yielding in ((1 - 1e-6, False), (1 + 1e-6, True)):
        B = simple_shear_B(g_y * factor)
        x = state(1.0, B, kappa0)
        out = m.numpy.outputs(x[None], L_row_major(L12=1.0)[None], P)[0]
        assert out[names.index("gamma_e")] == pytest.approx(gamma_e(B), rel=1e-12)
        assert (out[names.index("Gamma")] > 0) == yielding
    assert gamma_e(simple_shear_B(g_y)) == pytest.approx(kappa0, rel=1e-12)


def steady_W(m, gd):
    Gamma0, kappa_inf = m.defaults["Gamma0"], m.defaults["kappa_inf"]
    W_yield = brentq(lambda W: gamma_e(steady_shear_B(W)) - kappa_inf, 1e-6, 1.0, xtol=1e-16)
    return brentq(lambda W: W * Gamma0 * (gamma_e(steady_shear_B(W)) / kappa_inf - 1) - gd, W_yield, 1.0, xtol=1e-16)


def test_the_closed_steady_shear_is_a_rest_point_of_the_generated_rhs(m, P):
    W = steady_W(m, 1.0)
    x = state(1.0, steady_shear_B(W), m.defaults["kappa_inf"])
    f = m.rhs(x, L_row_major(L12=1.0), P)
    assert np.max(np.abs(f)) < 1e-12
    Gamma = m.numpy.outputs(x[None], L_row_major(L12=1.0)[None], P)[0][m.output_names.index("Gamma")]
    assert Gamma == pytest.approx(1.0 / W, rel=1e-10)


# -- the example paths ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def runs(m):
    out = {}
    for kind in ("simple_shear", "relaxation", "uniaxial"):
        path = read_path(EXAMPLES / f"{NAME}_{kind}.toml")
        assert path.model == NAME
        out[kind] = run_path(path, model=m)
    return out


def test_the_example_paths_pass_the_run_checks_with_D_equal_to_D_d(m, runs):
    kappa0, kappa_inf = m.layout.named_states["rest"][-1], m.defaults["kappa_inf"]
    for kind, r in runs.items():
        tr = r.trajectory
        w = tr.worst()
        assert w["min_dissipation"] >= -1e-9, kind
        assert w["max_abs_det_Be_bar_minus_1"] < 1e-8, kind
        assert kappa0 <= w["min_kappa"] and w["max_kappa"] <= kappa_inf * (1 + 1e-12), kind
        # hardening only, to the integration tolerance (rtol 1e-10)
        assert np.all(np.diff(tr.columns["kappa"]) >= -1e-10 * kappa_inf), kind
        D, D_d = tr.columns["dissipation"], tr.columns["D_d"]
        assert np.max(np.abs(D - D_d)) < 1e-9 * np.max(np.abs(D_d)), kind         # kappa stores no energy
        assert not r.notes, (kind, r.notes)


def test_the_simple_shear_example_ends_at_the_closed_steady_state(m, runs):
    tr = runs["simple_shear"].trajectory
    gd = float(tr.columns["L12"][-1])
    W = steady_W(m, gd)
    assert np.max(np.abs(tr.x[-1] - state(1.0, steady_shear_B(W), m.defaults["kappa_inf"]))) < 1e-6
    assert tr.columns["Gamma"][-1] == pytest.approx(gd / W, rel=1e-6)


def test_the_relaxation_example_keeps_the_stress_direction_and_stops_at_the_elastic_limit(m, runs):
    tr = runs["relaxation"].trajectory
    c = tr.columns
    relax = np.flatnonzero(tr.step_index == 1)
    k0 = relax[0] - 1
    assert c["Gamma"][k0] > 0                                 # the shear went past yield
    ratio = (c["T11"] - c["T22"])[relax] / c["T12"][relax]
    assert np.max(np.abs(ratio / ratio[0] - 1)) < 1e-8
    assert c["gamma_e"][-1] == pytest.approx(c["kappa"][-1], rel=1e-6)
    assert c["Gamma"][-1] < 1e-6 * c["Gamma"][k0]
    assert 0.5 * c["T12"][k0] < c["T12"][-1] < c["T12"][k0]  # a solid: relaxes to its elastic limit, not to 0


def test_the_uniaxial_example_holds_the_stresses_and_its_creep_arrests(m, runs):
    tr = runs["uniaxial"].trajectory
    c, G = tr.columns, m.defaults["G"]
    for name in ("T22", "T33"):
        assert np.max(np.abs(c[name] - c[name][0])) < 1e-8 * G
    creep = np.flatnonzero(tr.step_index == 1)
    T11 = c["T11"][creep[0] - 1]
    assert T11 > 0.01 * G
    assert np.max(np.abs(c["T11"][creep] - T11)) < 1e-8 * G
    assert abs(c["L11"][creep[-1]]) < 1e-6 * c["L11"][creep[0]]            # hardened to gamma_e: no more creep
    assert c["kappa"][-1] == pytest.approx(c["gamma_e"][-1], rel=1e-6)


# -- broken variants, each caught by name ---------------------------------------------------------------

STORED_HARDENING = ('P["G"] / 2 * (t.trace(B) - 3)) / P["rho_z"])',
                    'P["G"] / 2 * (t.trace(B) - 3) + P["G"] * kappa) / P["rho_z"])')
WRONG_SIGN = ('Gamma = m.define("Gamma", P["Gamma0"]', 'Gamma = m.define("Gamma", -P["Gamma0"]')


def test_a_hardening_that_stores_energy_fails_the_dissipation_certificate(tmp_path):
    """kappa in the energy (G kappa per unit volume): D = D_d - rho dSigma/dkappa kappa', which the
    certificate D = D_d no longer matches; the rest of the model is sound."""
    src, _ = variant(tmp_path, NAME, [STORED_HARDENING], "hardening_stores_energy")
    spec = load_model_spec(src / "hardening_stores_energy.py")
    assert check_unimodularity(spec).status == PASS
    assert check_hyperelastic_reduction(spec).status == PASS
    cert = check_dissipation_certificate(spec)
    assert cert.status == FAIL and "not identically 0" in cert.where


@pytest.mark.slow
def test_a_hardening_that_stores_energy_fails_the_falsification_of_D(tmp_path):
    src, out = variant(tmp_path, NAME, [STORED_HARDENING], "hardening_stores_energy")
    results = by_name(verify("hardening_stores_energy", derivations=src, generated=out, samples=20_000))
    fals = results["falsification D >= 0"]
    assert fals.status == FAIL and "confirmed at 50 digits" in fals.where
    assert results["unimodularity"].status == PASS


def test_a_negative_overstress_rate_is_named_by_the_certificate(tmp_path):
    src, _ = variant(tmp_path, NAME, [WRONG_SIGN], "overstress_wrong_sign")
    cert = check_dissipation_certificate(load_model_spec(src / "overstress_wrong_sign.py"))
    assert cert.status == NOT_PROVED and "sign of Gamma" in cert.where


@pytest.mark.slow
def test_a_negative_overstress_rate_fails_the_falsification_of_D(tmp_path):
    src, out = variant(tmp_path, NAME, [WRONG_SIGN], "overstress_wrong_sign")
    results = by_name(verify("overstress_wrong_sign", derivations=src, generated=out, samples=20_000))
    fals = results["falsification D >= 0"]
    assert fals.status == FAIL and "confirmed at 50 digits" in fals.where
