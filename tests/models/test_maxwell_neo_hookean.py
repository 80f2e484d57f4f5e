"""maxwell_neo_hookean against closed forms derived here, its verification, and broken variants caught.

The model (derivations/maxwell_neo_hookean.py): J_e' = J_e D.I and

    B' = L'B + BL'^T - Gamma A_p,   A_p = B - 3/tr(B^-1) I,   Gamma = 1/tau            (9)

with the energy (1/rho_z)[K (J_e - 1 - ln J_e) + (G/2)(tr B - 3)] and rho = rho_z/J_e, so that
T.D = rho Sigma' for every elastic process gives

    T = K (1 - 1/J_e) I + (G/J_e) B'.                                                  (T)

Steady simple shear, L = gd e1 (x) e2 (trace free: L' = L, J_e constant = 1).  With a = 3/tr(B^-1)
and W = gd tau, the components of B' = 0 read

    11: 2 gd b12 - Gamma (b11 - a) = 0      22: -Gamma (b22 - a) = 0      33: -Gamma (b33 - a) = 0
    12: gd b22 - Gamma b12 = 0              13, 23: b13 = b23 = 0,

so b22 = b33 = a, b12 = W a, b11 = a (1 + 2 W^2), and det B = a^3 (1 + W^2) = 1 gives
a = (1 + W^2)^(-1/3).  (Consistent: tr(B^-1) = 3/a for this B.)  By (T): T12 = G a W,
N1 = T11 - T22 = 2 G a W^2, T22 = T33.

Relaxation at L = 0 from B0: the deviatoric part of (9) is B'' = -Gamma dev(A_p) = -Gamma B'
(dev I = 0), so B'(t) = exp(-t/tau) B0' exactly, at any amplitude, and by (T) the deviatoric
stress decays as exp(-t/tau) (T12 = G g exp(-t/tau) after a shear step g from rest).  The whole
tensor is B(t) = alpha B0 + beta I with alpha = exp(-t/tau) and beta the root of
det(alpha B0 + beta I) = 1 on (-alpha lambda_min(B0), 1]: (9) preserves det B, and then
beta' = Gamma (a - beta) follows from tr(adj B B) = 3 (checked below).
"""
import csv
import subprocess
import sys

import numpy as np
import pytest

from symgran.paths import read_path, run_path
from symgran.runtime import Model
from symgran.symbolic.loader import load_model_spec
from symgran.codegen.generate import default_derivations_dir
from symgran.verify import FAIL, PASS, verify
from symgran.verify.symbolic import check_dissipation_certificate, check_hyperelastic_reduction, check_unimodularity

from .helpers import (EXAMPLES, A_p, L_row_major, by_name, components, dev, elastic_rate, integrate, matrix,
                      relaxed_B, simple_shear_B, steady_shear_B, variant)

NAME = "maxwell_neo_hookean"


@pytest.fixture(scope="module")
def m():
    return Model(NAME)


@pytest.fixture(scope="module")
def P(m):
    return m.parameters()


def law(B, L, tau):
    """(9) with Gamma = 1/tau, in numpy: the law itself, not the generated code."""
    return elastic_rate(B, L) - A_p(B) / tau


def state(J_e, B):
    return np.concatenate([[J_e], components(B)])


# -- the closed forms are solutions of the law ------------------------------------------------------

@pytest.mark.parametrize("W", [0.1, 1.0, 3.0])
def test_the_closed_steady_shear_solves_the_tensor_law(W):
    B = steady_shear_B(W)
    assert np.linalg.det(B) == pytest.approx(1.0, abs=1e-14)
    assert np.trace(np.linalg.inv(B)) == pytest.approx(3 / B[1, 1], rel=1e-14)
    tau = 0.7
    rate = law(B, L_row_major(L12=W / tau).reshape(3, 3), tau)
    assert np.max(np.abs(rate)) < 1e-13 * (1 + W ** 2)


def test_the_closed_relaxation_solves_the_tensor_law():
    B0, tau = simple_shear_B(2.0), 0.7
    for t in (0.0, 0.1, 0.7, 3.0):
        B, alpha, beta = relaxed_B(B0, t / tau)
        assert np.linalg.det(B) == pytest.approx(1.0, abs=1e-13)
        a = 3 / np.trace(np.linalg.inv(B))
        dB_dt = -alpha / tau * B0 + (a - beta) / tau * np.eye(3)        # alpha' B0 + beta' I
        assert np.max(np.abs(law(B, np.zeros((3, 3)), tau) - dB_dt)) < 1e-13


# -- the generated model against them ----------------------------------------------------------------

def test_the_derived_stress_is_the_compressible_neo_hookean_stress(m, P):
    rng = np.random.default_rng(3)
    G, K = m.defaults["G"], m.defaults["K"]
    for _ in range(20):
        A = np.eye(3) + 0.3 * rng.normal(size=(3, 3))
        B = A @ A.T
        B /= np.cbrt(np.linalg.det(B))
        J = rng.uniform(0.5, 2.0)
        T = K * (1 - 1 / J) * np.eye(3) + G / J * dev(B)
        assert np.allclose(m.stress(state(J, B), P), components(T), rtol=1e-12, atol=1e-12 * G)


@pytest.mark.parametrize("W", [0.1, 1.0, 3.0])
def test_generated_rhs_vanishes_at_the_closed_steady_shear_and_gives_its_stress(m, P, W):
    tau, G = m.defaults["tau"], m.defaults["G"]
    x = state(1.0, steady_shear_B(W))
    L = L_row_major(L12=W / tau)
    f = m.rhs(x, L, P)
    assert np.max(np.abs(f)) < 1e-13 * (1 + W ** 2) / tau
    T = m.stress(x, P)
    a = (1 + W ** 2) ** (-1 / 3)
    assert T[3] == pytest.approx(G * a * W, rel=1e-12)                      # T12
    assert T[0] - T[1] == pytest.approx(2 * G * a * W ** 2, rel=1e-12)      # N1
    assert T[1] - T[2] == pytest.approx(0.0, abs=1e-12 * G)
    names = m.output_names
    out = m.numpy.outputs(x[None], L[None], P)[0]
    assert out[names.index("N1")] == pytest.approx(2 * G * a * W ** 2, rel=1e-12)
    assert out[names.index("p")] == pytest.approx(0.0, abs=1e-12 * G)


def test_shear_from_rest_reaches_the_closed_steady_state(m, P):
    tau = m.defaults["tau"]
    W = 1.0
    X = integrate(m, m.layout.named_states["rest"], L_row_major(L12=W / tau), np.array([25.0 * tau]), P)
    assert np.max(np.abs(X[-1] - state(1.0, steady_shear_B(W)))) < 1e-6


@pytest.mark.parametrize("g", [0.5, 2.0])
def test_relaxation_after_a_shear_step_is_the_closed_form(m, P, g):
    tau, G = m.defaults["tau"], m.defaults["G"]
    B0 = simple_shear_B(g)
    t = np.linspace(0.0, 4 * tau, 9)
    X = integrate(m, state(1.0, B0), np.zeros(9), t, P)
    T = m.stress(X, P)
    assert np.max(np.abs(T[:, 3] - G * g * np.exp(-t / tau))) < 1e-8 * G * g
    assert np.max(np.abs((T[:, 0] - T[:, 1]) - G * g ** 2 * np.exp(-t / tau))) < 1e-8 * G * g
    for k, tk in enumerate(t):
        assert np.max(np.abs(X[k, 1:] - components(relaxed_B(B0, tk / tau)[0]))) < 1e-9


# -- the example paths ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def runs(m):
    out = {}
    for kind in ("simple_shear", "relaxation", "uniaxial"):
        path = read_path(EXAMPLES / f"{NAME}_{kind}.toml")
        assert path.model == NAME
        out[kind] = run_path(path, model=m)
    return out


def test_the_example_paths_pass_the_run_checks(runs):
    for kind, r in runs.items():
        w = r.trajectory.worst()
        assert w["min_dissipation"] >= -1e-9, kind
        assert w["max_abs_det_Be_bar_minus_1"] < 1e-8, kind
        assert w["mass_balance_rel_drift"] < 1e-10, kind
        assert not r.notes, (kind, r.notes)


def test_the_simple_shear_example_ends_at_the_closed_steady_state(m, runs):
    tr = runs["simple_shear"].trajectory
    W = float(tr.columns["L12"][-1]) * m.defaults["tau"]
    assert np.max(np.abs(tr.x[-1] - state(1.0, steady_shear_B(W)))) < 1e-6
    a = (1 + W ** 2) ** (-1 / 3)
    assert tr.columns["T12"][-1] == pytest.approx(m.defaults["G"] * a * W, rel=1e-6)


def test_the_relaxation_example_decays_as_the_closed_form(m, runs):
    tr = runs["relaxation"].trajectory
    tau = m.defaults["tau"]
    relax = np.flatnonzero(tr.step_index == 1)
    k0 = relax[0] - 1                                        # the end of the shear step
    t0, B0 = tr.t[k0], matrix(tr.x[k0, 1:7])
    assert np.all(tr.columns["L12"][relax] == 0.0)
    decay = np.exp(-(tr.t[relax] - t0) / tau)
    T12_0, N1_0 = tr.columns["T12"][k0], tr.columns["N1"][k0]
    assert np.max(np.abs(tr.columns["T12"][relax] - T12_0 * decay)) < 1e-6 * T12_0
    assert np.max(np.abs(tr.columns["N1"][relax] - N1_0 * decay)) < 1e-6 * T12_0
    for k in relax[::50]:
        assert np.max(np.abs(tr.x[k, 1:7] - components(relaxed_B(B0, (tr.t[k] - t0) / tau)[0]))) < 1e-6


def test_the_uniaxial_example_holds_the_lateral_stresses_and_then_the_axial_one(m, runs):
    tr = runs["uniaxial"].trajectory
    c, G = tr.columns, m.defaults["G"]
    for name in ("T22", "T33"):
        assert np.max(np.abs(c[name] - c[name][0])) < 1e-8 * G
    creep = np.flatnonzero(tr.step_index == 1)
    T11 = c["T11"][creep[0] - 1]
    assert T11 > 0.01 * G                                    # stretched
    assert np.max(np.abs(c["T11"][creep] - T11)) < 1e-8 * G  # held
    assert np.all(c["L11"][creep] > 0)                       # a fluid: creeps at the held stress
    assert np.allclose(c["L22"], c["L33"], rtol=1e-6, atol=1e-12)


def test_symgran_run_writes_the_csv_columns_and_figure_of_the_metadata(m, tmp_path):
    toml = EXAMPLES / f"{NAME}_relaxation.toml"
    proc = subprocess.run([sys.executable, "-m", "symgran", "run", str(toml), "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    with open(tmp_path / f"{toml.stem}.csv") as fh:
        header = next(csv.reader(fh))
    n = m.numpy
    start = header.index(n.STATE_NAMES[0])
    assert header[start:start + len(n.STATE_NAMES) + len(n.COLUMNS)] == list(n.STATE_NAMES) + list(n.COLUMNS)
    assert header.count("J") == 1 and "J_e" in header
    assert (tmp_path / f"{toml.stem}.png").stat().st_size > 0


# -- verification ------------------------------------------------------------------------------------

def test_the_symbolic_checks_prove_the_model():
    spec = load_model_spec(default_derivations_dir() / f"{NAME}.py")
    assert check_unimodularity(spec).status == PASS
    assert check_hyperelastic_reduction(spec).status == PASS
    cert = check_dissipation_certificate(spec)
    assert cert.status == PASS, cert.where
    assert "tr B tr B^-1 >= 9" in cert.data["lemmas"]


def test_every_check_of_verify_passes():
    results = by_name(verify(NAME, samples=20_000))
    for name, r in results.items():
        assert r.status == PASS, (name, r.where)
    assert "finite at singular points" in results


NOT_UNIMODULAR = ("    A_p = B - 3 / t.trace(B_inv) * I3", "    A_p = B - I3")
WRONG_SIGN = ('    Gamma = 1 / P["tau"]', '    Gamma = -1 / P["tau"]')


def test_a_relaxation_towards_I_is_caught_as_not_unimodular(tmp_path):
    src, _ = variant(tmp_path, NAME, [NOT_UNIMODULAR], "maxwell_not_unimodular")
    r = check_unimodularity(load_model_spec(src / "maxwell_not_unimodular.py"))
    assert r.status == FAIL and "not identically 0" in r.where


@pytest.mark.slow
def test_a_relaxation_towards_I_fails_det_preserved_numerically(tmp_path):
    src, out = variant(tmp_path, NAME, [NOT_UNIMODULAR], "maxwell_not_unimodular")
    results = by_name(verify("maxwell_not_unimodular", derivations=src, generated=out, samples=5_000))
    assert results["unimodularity"].status == FAIL
    det = [r for name, r in results.items() if name.startswith("det ")]
    assert len(det) == 1 and det[0].status == FAIL


def test_a_negative_relaxation_rate_is_not_proved_dissipative(tmp_path):
    src, _ = variant(tmp_path, NAME, [WRONG_SIGN], "maxwell_wrong_sign")
    spec = load_model_spec(src / "maxwell_wrong_sign.py")
    assert check_unimodularity(spec).status == PASS           # the direction is still A_p
    assert check_dissipation_certificate(spec).status != PASS


@pytest.mark.slow
def test_a_negative_relaxation_rate_fails_the_falsification_of_D(tmp_path):
    src, out = variant(tmp_path, NAME, [WRONG_SIGN], "maxwell_wrong_sign")
    results = by_name(verify("maxwell_wrong_sign", derivations=src, generated=out, samples=5_000))
    fals = results["falsification D >= 0"]
    assert fals.status == FAIL and "confirmed at 50 digits" in fals.where
