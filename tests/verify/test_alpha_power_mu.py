"""A user's edit: mu(I*) of (42) as mu1 + (mu2 - mu1) I*^alpha / (I0^alpha + I*^alpha), alpha a new parameter.

Made in a copy of derivations/granular.py in a temporary folder and generated there, as a user
would.  With the kink-safe derivatives it reproduces the unedited model at alpha = 1, passes every
check of ``symgran verify`` at alpha = 0.5 and runs the six figures; the chain rule of sympy.diff
(alpha n^alpha / n, evaluated outside the branch n > 0 that selects it) fails the check "finite at
singular points", which names the function and the entry.
"""
import re

import numpy as np
import pytest

from symgran.codegen import program as program_module
from symgran.codegen.generate import default_derivations_dir, write_models
from symgran.examples import paper
from symgran.runtime import Model
from symgran.runtime.model import load_generated_module
from symgran.verify import PASS, verify
from symgran.verify.numerical import entry_scale, extended_long_double, sample_domain
from symgran.verify.singular import check_singular_points
from tests.codegen.sympy_chain_rule import sympy_chain_rule

MU_42 = '    mu_law = mu1 + (mu2 - mu1) / (1 + P["I0"] / I_star_sym)                      # (42)\n'
MU_ALPHA = ('    alpha = m.parameter("alpha", 0.5, "1", lower=0.0, positive=True, source="user",\n'
            '                        doc="exponent of mu(I*)")\n'
            '    mu_law = mu1 + (mu2 - mu1) * I_star_sym ** alpha / (P["I0"] ** alpha + I_star_sym ** alpha)\n')


def alpha_derivation(folder):
    text = (default_derivations_dir() / "granular.py").read_text()
    assert MU_42 in text
    folder.mkdir()
    (folder / "granular_alpha.py").write_text(text.replace(MU_42, MU_ALPHA)
                                              .replace('build(name="granular"', 'build(name="granular_alpha"'))
    return folder


@pytest.fixture(scope="module")
def alpha_model(tmp_path_factory):
    root = tmp_path_factory.mktemp("alpha")
    src = alpha_derivation(root / "derivations")
    out = root / "generated"
    write_models(src, out, ["granular_alpha"])
    return src, out


def _blocks(module, fn, args, X, L, P):
    dtype = np.longdouble if extended_long_double() else float     # the two programs, not their rounding
    out = getattr(module, fn)(*(np.asarray(a, dtype=dtype) for a in ((X, L, P) if "L" in args else (X, P))))
    return out if isinstance(out, tuple) else (out,)


@pytest.mark.slow
def test_at_alpha_one_it_reproduces_the_unedited_model(alpha_model):
    _, out = alpha_model
    base, edited = Model("granular").numpy, load_generated_module("granular_alpha", "numpy", out)
    assert edited.PARAMETER_NAMES == base.PARAMETER_NAMES + ("alpha",)
    P = np.array(base.PARAMETER_DEFAULTS)
    X, L = sample_domain(base, np.random.default_rng(5), 2000, P)
    L[::7] = 0.0                                                   # I = 0: mu = mu1 exactly
    for fn, (args, shapes) in base.C_SIGNATURES.items():
        a, b = _blocks(base, fn, args, X, L, P), _blocks(edited, fn, args, X, L, np.append(P, 1.0))
        for k, (u, v) in enumerate(zip(a, b)):
            if shapes[k] and shapes[k][-1] == len(P):
                v = v[..., :len(P)]                                # d/d alpha has no counterpart
            u, v = (np.asarray(z, dtype=float).reshape(len(X), -1) for z in (u, v))
            finite = np.isfinite(u)
            assert np.array_equal(finite, np.isfinite(v)), (fn, k)
            u, v = np.where(finite, u, 0.0), np.where(finite, v, 0.0)
            # each column's range (at least 1e-3 of its size; a d/dp column at least its natural size)
            scale = np.maximum(np.ptp(u, axis=0), 1e-3 * entry_scale(u, a[0].reshape(len(X), -1), P, shapes[k]))
            err = np.max(np.abs(u - v) / np.maximum(scale, 1e-300))
            assert err <= 1e-9, (fn, k, err)


@pytest.mark.slow
def test_at_alpha_half_every_check_of_verify_passes(alpha_model):
    src, out = alpha_model
    results = {r.name: r for r in verify("granular_alpha", derivations=src, generated=out, samples=20_000)}
    assert "finite at singular points" in results
    for name, r in results.items():
        assert r.status == PASS, (name, r.where)
    assert results["finite at singular points"].data["backends"] == ["numpy", "C"]


@pytest.mark.slow
@pytest.mark.parametrize("fig", ["fig1", "fig2", "fig3", "fig4", "fig5", "fig6"])
def test_at_alpha_half_every_paper_figure_runs(alpha_model, fig):
    _, out = alpha_model
    m = Model("granular_alpha", directory=out)
    assert m.defaults["alpha"] == 0.5
    curves = getattr(paper, fig)(m)                    # a failed integration raises PathError
    assert curves


def old_printing(text) -> bool:
    """The printing of the issue: d(n^alpha)/dn as alpha*n^alpha/n for an intermediate n (which may be 0);
    for a positive parameter (I0^alpha) that form is finite and fine."""
    powers = dict(re.findall(r"\b(\w+) = (dw?\d+|w\d+)\*\*alpha\n", text))
    return any(powers.get(power) == n for power, n in re.findall(r"\b\w+ = alpha\*(\w+)/(\w+)\n", text))


@pytest.mark.slow
def test_the_chain_rule_of_sympy_diff_fails_the_check_naming_function_and_entry(alpha_model, tmp_path,
                                                                                  monkeypatch):
    src, good = alpha_model
    monkeypatch.setattr(program_module, "tangent", sympy_chain_rule)
    write_models(src, tmp_path, ["granular_alpha"])
    text = (tmp_path / "granular_alpha_numpy.py").read_text()
    assert old_printing(text) and not old_printing((good / "granular_alpha_numpy.py").read_text())
    broken = load_generated_module("granular_alpha", "numpy", tmp_path)
    r = check_singular_points(broken, np.array(broken.PARAMETER_DEFAULTS))
    assert r.status == "fail"
    assert re.match(r"\w+: d \w+\[\w+\] / d \w+ = nan \(numpy\) at '[^']+': x=\[", r.where), r.where
    rhs_jac = {(f["entry"], f["point"]) for f in r.data["failures"] if f["function"] == "rhs_jac"}
    assert ("d f[J_se] / d L11", "rest") in rhs_jac and ("d f[J_se] / d J_se", "rest") in rhs_jac
    assert "rhs_jac (numpy)" in r.where
