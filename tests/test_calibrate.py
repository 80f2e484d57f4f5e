"""symgran calibrate: the paper's numbers, routed through generated code."""
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from symgran.calibrate import calibrate
from symgran.codegen.generate import default_generated_dir
from symgran.runtime import Model


@pytest.fixture(scope="module")
def result():
    return calibrate(Model("granular"))


def sig(value, digits):
    return float(f"{value:.{digits - 1}e}")


@pytest.mark.parametrize("key, printed, digits", [
    ("I0", 0.01285, 4),            # Table 4
    ("a_c", 0.2161, 4),            # Table 4
    ("eps_v0", 6.1147e-3, 5),      # Table 4 / (69)
    ("p_over_Gs", 9.8437e-3, 5),   # (68) as printed
    ("gamma_dot0", 0.758618, 6),   # Table 5
    ("b11_minus_1", 7.09029e-5, 6),
    ("b22_minus_1", -1.41803e-5, 6),
    ("b12", 6.52235e-3, 6),
])
def test_values_round_to_the_printed_ones(result, key, printed, digits):
    assert sig(result[key], digits) == printed


def test_friction_coefficients_are_tan_of_the_angles(result):
    assert result["mu1"] == pytest.approx(np.tan(np.radians(18.9)), rel=1e-14)
    assert result["mu2"] == pytest.approx(np.tan(np.radians(29.0)), rel=1e-14)


def test_gamma_m_is_close_to_b12(result):
    # (45): b12 = gamma/(1 + gamma^2)^(1/3), gamma small
    assert result["b12"] == pytest.approx(result["gamma_m"] / (1 + result["gamma_m"] ** 2) ** (1 / 3), rel=1e-6)


def test_table5_residual_is_small_but_not_zero(result):
    r = result["table5_residual"]
    assert max(abs(v) for v in r.values()) > 0
    assert max(abs(v) for v in r.values()) < 1e-4 * 0.758618


def test_exact_steady_state(result):
    s = result["exact_steady_state"]
    assert s["max_abs_rhs"] < 1e-10
    assert s["phi_s"] == pytest.approx(0.6, rel=1e-5)
    assert s["b12"] == pytest.approx(6.52235e-3, rel=1e-4)
    assert s["phi_c"] == pytest.approx(s["phi_s"], rel=1e-12)


def test_json_keys_from_the_cli():
    r = subprocess.run([sys.executable, "-m", "symgran", "calibrate", "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    for key in ("mu1", "mu2", "I0", "a_c", "p_over_Gs", "eps_v0", "gamma_dot0", "gamma_m", "b11_minus_1",
                "b22_minus_1", "b12", "table5_residual", "exact_steady_state"):
        assert key in data


@pytest.mark.parametrize("function, old, new, changed", [
    ("law_mu_of_I_star", "def law_mu_of_I_star(I_star, p):", None, ("I0", "mu1", "mu2")),
    ("law_phi_c_of_I", "def law_phi_c_of_I(I, p):", None, ("a_c",)),
    ("law_gamma_m_of", "def law_gamma_m_of(mu, eps_v, p):", None, ("gamma_m",)),
    ("outputs", "def outputs(x, L, p):", None, ("eps_v0", "gamma_dot0")),
])
def test_calibrate_follows_a_perturbed_generated_module(tmp_path, result, function, old, new, changed):
    src = default_generated_dir() / "granular_numpy.py"
    text = src.read_text()
    assert old in text
    # rename the generated function and wrap it with a 1e-3 perturbation
    text = text.replace(old, old.replace(function, f"_orig_{function}"))
    args = old[old.index("(") + 1:old.index(")")]
    text += (f"\n\ndef {function}({args}):\n"
             f"    out = _orig_{function}({args})\n"
             f"    return out * (1 + 1e-3)\n")
    (tmp_path / "granular_numpy.py").write_text(text)
    shutil.copy(default_generated_dir() / "granular_casadi.py", tmp_path / "granular_casadi.py")
    perturbed = calibrate(Model("granular", directory=tmp_path))
    for key in changed:
        assert perturbed[key] != pytest.approx(result[key], rel=1e-6), key
