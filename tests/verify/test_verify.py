"""symgran verify: the real models, and broken models each caught by the check that should catch it."""
import json
import shutil
import subprocess
import sys

import pytest
import sympy as sp

from symgran.codegen.generate import default_derivations_dir, default_generated_dir, write_models
from symgran.verify import FAIL, NOT_PROVED, NOT_RUN, PASS, format_report, verify
from symgran.verify.lemmas import LEMMAS, Lemma, prove, spd_lemmas
from symgran.verify.signs import nonnegative
from symgran.verify.symbolic import B_of


def by_name(results):
    return {r.name: r for r in results}


@pytest.fixture(scope="module")
def granular_results():
    return by_name(verify("granular"))


@pytest.fixture(scope="module")
def printed_results():
    return by_name(verify("granular_as_printed", samples=50_000))


@pytest.mark.slow
def test_every_check_passes_for_granular(granular_results):
    for name, r in granular_results.items():
        assert r.status == PASS, (name, r.where)
        assert r.seconds > 0


def test_the_singular_point_check_is_listed_and_covers_both_backends(granular_results):
    r = granular_results["finite at singular points"]
    assert r.status == PASS and r.data["backends"] == ["numpy", "C"] and "rest" in r.data["points"]
    assert "finite at singular points" in format_report("granular", list(granular_results.values()))


def test_certificate_covers_every_branch_and_uses_the_lemma(granular_results):
    r = granular_results["dissipation certificate"]
    assert len(r.data["branches"]) == 8
    assert "tr B tr B^-1 >= 9" in r.data["lemmas"]


def test_falsification_hits_every_branch(granular_results):
    r = granular_results["falsification D >= 0"]
    assert r.data["samples"] >= 100_000
    assert all(f > 0.01 for f in r.data["branch_fractions"].values())


@pytest.mark.slow
def test_printed_model_fails_dissipation_with_a_confirmed_counterexample(printed_results):
    assert printed_results["dissipation certificate"].status == FAIL
    assert "not identically 0" in printed_results["dissipation certificate"].where
    fals = printed_results["falsification D >= 0"]
    assert fals.status == FAIL
    assert "confirmed at 50 digits" in fals.where
    assert fals.data["high_precision_D"] < 0
    # the rest of the printed model is sound
    for name in ("unimodularity", "hyperelastic reduction", "det of the tensor state preserved",
                 "numpy and CasADi agree"):
        assert printed_results[name].status == PASS


def broken_model(tmp_path, old, new):
    """A copy of granular.py with one edit, generated into tmp_path; returns (derivations, generated)."""
    src = tmp_path / "derivations"
    src.mkdir()
    text = (default_derivations_dir() / "granular.py").read_text()
    assert old in text, old
    (src / "granular.py").write_text(text.replace(old, new))
    out = tmp_path / "generated"
    write_models(src, out, ["granular"])
    return src, out


BROKEN = {
    "A_p without 3/tr(Be^-1)": (
        "    A_p = B - 3 / t.trace(B_inv) * I3", "    A_p = B - I3", "unimodularity"),
    "flipped a3 term of (28)": (
        '+ Gamma * (P["a3"] + P["a4"] * compaction) * eps_v * guards.macaulay(phi_c - phi_s)\n    )',
        '- Gamma * (P["a3"] + P["a4"] * compaction) * eps_v * guards.macaulay(phi_c - phi_s)\n    )',
        "dissipation certificate"),
    "T' typed with phi_s/(1 - eps_v)": (
        "    T = m.stress()\n",
        "    T = m.stress()\n"
        "    T = (-(phi_s * P['G_s'] * k_s * eps_v / (1 - eps_v)) * I3\n"
        "         + phi_s / (1 - eps_v) * P['G_s'] * t.dev(B))\n"
        "    m.override_stress(T)\n",
        "hyperelastic reduction"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(BROKEN))
def test_broken_model_is_caught_by_name(tmp_path, case):
    old, new, check = BROKEN[case]
    src, out = broken_model(tmp_path, old, new)
    results = by_name(verify("granular", derivations=src, generated=out, samples=20_000))
    assert results[check].status == FAIL, (check, results[check])
    assert results["generated code matches derivation"].status == PASS


@pytest.mark.slow
def test_typed_stress_fails_in_the_expanded_branch_only(tmp_path):
    old, new, _ = BROKEN["T' typed with phi_s/(1 - eps_v)"]
    src, out = broken_model(tmp_path, old, new)
    from symgran.symbolic.loader import load_model_spec
    from symgran.verify.symbolic import check_hyperelastic_reduction
    r = check_hyperelastic_reduction(load_model_spec(src / "granular.py"))
    assert "expansion" in r.where and "compression" not in r.where


@pytest.mark.slow
def test_flipped_a3_is_also_found_numerically(tmp_path):
    old, new, _ = BROKEN["flipped a3 term of (28)"]
    src, out = broken_model(tmp_path, old, new)
    results = by_name(verify("granular", derivations=src, generated=out, samples=50_000))
    assert results["falsification D >= 0"].status == FAIL
    assert "confirmed at 50 digits" in results["falsification D >= 0"].where


@pytest.mark.slow
def test_hand_edited_wrong_derivative_fails_the_jacobian_check(tmp_path):
    out = tmp_path / "generated"
    shutil.copytree(default_generated_dir(), out)
    target = out / "granular_numpy.py"
    text = target.read_text()
    old = "def rhs_jac(x, L, p):"
    assert old in text
    text = text.replace(old, "def _rhs_jac_as_generated(x, L, p):")
    text += ("\n\ndef rhs_jac(x, L, p):\n"
             "    f, jx, jl = _rhs_jac_as_generated(x, L, p)\n"
             "    jx = numpy.array(jx)\n"
             "    jx[..., 7, 7] *= 1.01  # a wrong derivative d(phi_s rate)/d(phi_s)\n"
             "    return f, jx, jl\n")
    target.write_text(text)
    results = by_name(verify("granular", derivations=default_derivations_dir(), generated=out, samples=20_000))
    assert results["Jacobians vs finite differences"].status == FAIL
    assert "df/dx" in results["Jacobians vs finite differences"].where
    assert results["generated code matches derivation"].status == FAIL


@pytest.mark.slow
def test_the_c_check_passes_and_catches_a_hand_edited_c_file(tmp_path, granular_results, monkeypatch):
    r = granular_results["numpy and generated C agree"]
    assert r.status == PASS and r.worst < 1.0        # the worst ratio to each function's tolerance
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "generated"
    shutil.copytree(default_generated_dir(), out)
    target = out / "granular_c.c"
    text = target.read_text()
    start = text.index("void granular_stress(")
    k = text.index("sg_Ti[3] = ", start) + len("sg_Ti[3] = ")
    target.write_text(text[:k] + "1.0001*" + text[k:])       # T12 off by 1e-4
    results = by_name(verify("granular", derivations=default_derivations_dir(), generated=out, samples=20_000))
    assert results["numpy and generated C agree"].status == FAIL
    assert "stress output 0, entry 3" in results["numpy and generated C agree"].where
    assert results["generated code matches derivation"].status == FAIL


class _Perturbed:
    """A C library whose ``fn`` output ``k`` is off by ``rel`` (relative): a subtly wrong C file."""

    def __init__(self, lib, fn, k, rel):
        self.lib, self.fn, self.k, self.rel = lib, fn, k, rel

    def __getattr__(self, name):
        got = getattr(self.lib, name)
        if name != self.fn:
            return got

        def wrong(*args):
            out = got(*args)
            parts = list(out) if isinstance(out, tuple) else [out]
            parts[self.k] = parts[self.k] * (1 + self.rel)
            return tuple(parts) if isinstance(out, tuple) else parts[0]
        return wrong


def test_the_c_check_holds_each_entry_to_numpy_s_own_rounding_error(monkeypatch):
    """The stress rate's Jacobian was held to a fixed 1e-5, which its d/dx needs at the far states
    (numpy 2e-6 off there); now each entry is held to numpy's own rounding error on it (or 1e-9),
    so C 1e-7 off in d/dp or in d/dx fails."""
    from symgran.runtime import Model
    from symgran.verify.numerical import C_AGREEMENT, check_c_library, extended_long_double
    if not extended_long_double():
        pytest.skip("numpy's longdouble is double here, so there is no reference: the check compares C with "
                    "numpy directly (test_without_an_extended_long_double_the_c_check_compares_c_with_numpy)")
    m = Model("granular")
    lib, P = m.c_library(), m.parameters()
    right = check_c_library(m.numpy, lib, P, n=500)
    assert right.status == PASS
    numpy_error, c_error = right.data["rounding_numpy_c"]["stress_rate_jac[1]"]
    assert 1e-7 < numpy_error < C_AGREEMENT["stress_rate_jac"]        # what the fixed tolerance was for
    for k in (1, 3):                                                   # d/dx, d/dp
        wrong = check_c_library(m.numpy, _Perturbed(lib, "stress_rate_jac", k, 1e-7), P, n=500)
        assert wrong.status == FAIL and f"stress_rate_jac output {k}" in wrong.where
    assert 1e-7 < C_AGREEMENT["stress_rate_jac"]              # the fixed tolerance would have let both pass
    from symgran.verify import numerical
    monkeypatch.setattr(numerical, "extended_long_double", lambda: False)      # the direct comparison
    for k in (1, 3):
        assert check_c_library(m.numpy, _Perturbed(lib, "stress_rate_jac", k, 1e-7), P, n=500).status == PASS


def test_without_an_extended_long_double_the_c_check_compares_c_with_numpy(monkeypatch):
    from symgran.runtime import Model
    from symgran.verify import numerical
    monkeypatch.setattr(numerical, "extended_long_double", lambda: False)
    m = Model("granular")
    lib, P = m.c_library(), m.parameters()
    r = numerical.check_c_library(m.numpy, lib, P, n=500)
    assert r.status == PASS and "no extended long double" in r.detail
    wrong = numerical.check_c_library(m.numpy, _Perturbed(lib, "stress", 0, 1e-6), P, n=500)
    assert wrong.status == FAIL and "stress output 0" in wrong.where


@pytest.mark.slow
def test_without_a_compiler_the_c_check_is_not_run_and_says_why(no_compiled_c):
    results = by_name(verify("granular", samples=20_000))
    r = results["numpy and generated C agree"]
    assert r.status == NOT_RUN and "cannot run the C compiler" in r.where
    report = format_report("granular", list(results.values()))
    assert "not-run" in report and "cannot run the C compiler" in report
    assert report.endswith("all checks pass")      # an optional tool missing is not a failed check


def test_lemmas_are_proved_and_a_false_lemma_is_not():
    assert all(prove(lem) for lem in LEMMAS)
    lam = sp.symbols("lambda1:4", positive=True)
    I1, I2, I3 = sp.symbols("I1 I2 I3")
    false = Lemma("false", "I1 I2 >= 10 I3", I1 * I2 - 10 * I3, lam[0] * (lam[1] - lam[2]) ** 2, False)
    assert not prove(false)


def test_sign_procedure_uses_lemmas_and_refuses_what_it_cannot_prove():
    b = sp.symbols("b11 b22 b33 b12 b13 b23", real=True)
    from symgran.symbolic import tensors as t
    B = t.symmetric_from_components(b)
    lemmas = spd_lemmas(B)
    Binv = t.inverse_via_adjugate(B)
    ApI = t.trace(B) - 9 / t.trace(Binv)                   # (16)
    G = sp.Symbol("G", positive=True)
    r = nonnegative(G * ApI, lemmas)
    assert r.proved and "tr B tr B^-1 >= 9" in r.used
    assert not nonnegative(-G * ApI, lemmas).proved
    assert not nonnegative(b[0] - b[1], lemmas).proved     # an indefinite factor is named, not passed
    assert nonnegative(b[0] - b[1], lemmas).unproved is not None


@pytest.mark.slow
def test_cli_exit_codes_and_json():
    # the exit codes and the JSON are the command's, whatever the model: the small one passes in 3 s
    ok = subprocess.run([sys.executable, "-m", "symgran", "verify", "maxwell_neo_hookean", "--json", "--samples",
                         "20000"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    data = json.loads(ok.stdout)
    assert {c["status"] for c in data["checks"]} == {PASS}
    assert all("seconds" in c for c in data["checks"])
    bad = subprocess.run([sys.executable, "-m", "symgran", "verify", "granular_as_printed", "--samples", "20000"],
                         capture_output=True, text=True)
    assert bad.returncode == 1
    assert "dissipation certificate" in bad.stdout and "fail" in bad.stdout


def plain_model(tensor=True):
    """A model without a certificate: J (volumetric), a tensor Be (when ``tensor``), phi (internal)."""
    from symgran.symbolic import ModelBuilder
    from symgran.symbolic import tensors as t
    from symgran.symbolic.states import uniform
    m = ModelBuilder("plain")
    J = m.scalar_state("Jv", kinematics="volumetric", lower=0.0, reference=1.0, sample=[uniform(0.9, 1.1)])
    names = ("e11", "e22", "e33", "e12", "e13", "e23")
    Be = m.tensor_state("Be", names) if tensor else t.identity()
    phi = m.scalar_state("phi", kinematics="internal", lower=0.0, upper=1.0, sample=[uniform(0.1, 0.9)])
    G = m.parameter("G", 1.0, "Pa", lower=0.0, positive=True)
    m.set_density(phi / J)
    m.set_energy(G * (t.trace(Be) - 3) + G * (J - 1) ** 2)
    Lp = t.dev(m.L)
    rates = dict(zip(names, t.symmetric_components(t.matmul(Lp, Be) + t.matmul(Be, Lp.T)))) if tensor else {}
    m.set_elastic_rates(Jv=J * t.trace(m.L), **rates)
    return m.build()


def test_a_model_without_certificate_is_not_proved():
    from symgran.verify.symbolic import check_dissipation_certificate, check_hyperelastic_reduction
    spec = plain_model()
    r = check_dissipation_certificate(spec)
    assert r.status == NOT_PROVED and "no certificate" in r.where
    assert check_hyperelastic_reduction(spec).status == NOT_PROVED
    assert B_of(spec).shape == (3, 3) and str(B_of(spec)[0, 1]) == "e12"     # the declared tensor's components


def test_the_unimodularity_check_reads_the_declared_tensor_and_is_not_run_without_one():
    from symgran.verify.symbolic import check_unimodularity
    r = check_unimodularity(plain_model())
    assert r.status == PASS and "general symmetric invertible Be" in r.detail
    r = check_unimodularity(plain_model(tensor=False))
    assert r.status == NOT_RUN and "no unimodular tensor state" in r.where
    with pytest.raises(ValueError, match="declares no tensor state"):
        B_of(plain_model(tensor=False))


def relaxing_volume(term_sign=1):
    """J alone relaxing to 1 (no tensor state), with the certificate D = K eta (J - 1)^2 (times ``term_sign``)."""
    from symgran.symbolic import ModelBuilder
    from symgran.symbolic import tensors as t
    from symgran.symbolic.states import uniform
    m = ModelBuilder("relaxing")
    J = m.scalar_state("Jv", kinematics="volumetric", lower=0.0, reference=1.0, sample=[uniform(0.9, 1.1)])
    K = m.parameter("K", 1.0, "Pa", lower=0.0, positive=True)
    eta = m.parameter("eta", 1.0, "1/s", lower=0.0, positive=True)
    m.set_density(1 / J)
    m.set_energy(K * (J - 1) ** 2 / 2)
    m.set_elastic_rates(Jv=J * t.trace(m.L))
    m.set_inelastic_rates(Jv=-eta * (J - 1) * J)
    e, d = sp.Symbol("e", positive=True), sp.Symbol("d", positive=True)
    compression, expansion = ("compression", {J: 1 / (1 + e)}), ("expansion", {J: 1 + d})
    m.set_certificate({"relaxation": term_sign * K * eta * (J - 1) ** 2}, [[compression, expansion]], {},
                      compression, expansion)
    return m.build()


def test_the_certificate_and_reduction_hold_for_a_model_without_a_tensor_state():
    from symgran.verify.symbolic import check_dissipation_certificate, check_hyperelastic_reduction
    spec = relaxing_volume()
    assert check_hyperelastic_reduction(spec).status == PASS
    r = check_dissipation_certificate(spec)
    assert r.status == PASS and r.data["branches"] == ["compression", "expansion"] and r.data["lemmas"] == []
    wrong = check_dissipation_certificate(relaxing_volume(term_sign=2))
    assert wrong.status == FAIL and "not identically 0" in wrong.where
