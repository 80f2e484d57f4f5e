"""generate: determinism, drift check, error reporting, and user-defined models."""
import re
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from symgran.codegen.generate import check_models, default_derivations_dir, default_generated_dir, render_models
from symgran.runtime import Model

ROOT = Path(__file__).resolve().parents[2]


def run_cli(*args, env_extra=None):
    env = dict(os.environ)
    env.pop("PYTHONHASHSEED", None)
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-m", "symgran", *args], capture_output=True, text=True, env=env,
                          cwd=ROOT)


@pytest.mark.slow
def test_generated_files_are_current():
    assert check_models(default_derivations_dir(), default_generated_dir()) == []


@pytest.mark.slow
def test_regeneration_is_byte_identical_across_processes_and_hash_seeds(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    r1 = run_cli("generate", "granular", "--out", str(a), env_extra={"PYTHONHASHSEED": "123"})
    r2 = run_cli("generate", "granular", "--out", str(b), env_extra={"PYTHONHASHSEED": "987"})
    assert r1.returncode == 0 and r2.returncode == 0, r1.stderr + r2.stderr
    for name in ("granular_numpy.py", "granular_casadi.py", "granular_c.c"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
        # the same bytes as generated/, but for where the derivation lies relative to the folder
        assert _without_derivation((a / name).read_bytes()) == _without_derivation(
            (default_generated_dir() / name).read_bytes())
    assert b"DERIVATION = '../derivations/granular.py'" in (default_generated_dir() / "granular_numpy.py").read_bytes()


def _without_derivation(text: bytes) -> bytes:
    return re.sub(rb"^DERIVATION = .*$", b"", text, flags=re.M)


def test_header_names_source_hash_versions_and_command():
    head = (default_generated_dir() / "granular_numpy.py").read_text().splitlines()[:6]
    text = "\n".join(head)
    assert "source: derivations/granular.py" in text
    assert "source sha256: " in text and "toolkit sha256: " in text
    assert "sympy 1.14.0" in text and "casadi 3.8.2" in text
    assert "command: symgran generate" in text


# the drift checks hold for any model: they run on the smallest shipped one (2 s to generate, not 8)
SMALL = "maxwell_neo_hookean"


@pytest.mark.slow
def test_check_names_a_hand_edited_file(tmp_path):
    out = tmp_path / "gen"
    assert run_cli("generate", SMALL, "--out", str(out)).returncode == 0
    target = out / f"{SMALL}_numpy.py"
    target.write_text(target.read_text().replace(f"MODEL = '{SMALL}'", f"MODEL = '{SMALL}'  # edited"))
    r = run_cli("generate", SMALL, "--check", "--out", str(out))
    assert r.returncode == 1
    assert f"{SMALL}_numpy.py: stale" in r.stderr
    assert f"{SMALL}_casadi.py" not in r.stderr


def _small_derivations(tmp_path):
    """A derivations folder holding only the small model (so that a check of every model is quick)."""
    src = tmp_path / "derivations"
    src.mkdir()
    (src / f"{SMALL}.py").write_text((default_derivations_dir() / f"{SMALL}.py").read_text())
    return src


@pytest.mark.slow
def test_check_names_a_hand_edited_c_file_and_an_orphan(tmp_path):
    src, out = _small_derivations(tmp_path), tmp_path / "gen"
    assert run_cli("generate", "--derivations", str(src), "--out", str(out)).returncode == 0
    target = out / f"{SMALL}_c.c"
    target.write_text(target.read_text().replace("#include <math.h>", "#include <math.h>\n#include <stdio.h>"))
    (out / "old_model_c.c").write_text("/* left behind */\n")
    r = run_cli("generate", "--check", "--derivations", str(src), "--out", str(out))
    assert r.returncode == 1
    assert f"{SMALL}_c.c: stale" in r.stderr and "old_model_c.c: orphaned" in r.stderr


@pytest.mark.slow
def test_check_fails_when_a_derivation_changes(tmp_path):
    src, out = _small_derivations(tmp_path), tmp_path / "gen"
    text = (src / f"{SMALL}.py").read_text()
    assert run_cli("generate", "--derivations", str(src), "--out", str(out)).returncode == 0
    assert run_cli("generate", "--check", "--derivations", str(src), "--out", str(out)).returncode == 0
    assert '"tau", 1.0,' in text
    (src / f"{SMALL}.py").write_text(text.replace('"tau", 1.0,', '"tau", 1.5,'))
    r = run_cli("generate", "--check", "--derivations", str(src), "--out", str(out))
    assert r.returncode == 1 and f"{SMALL}_numpy.py: stale" in r.stderr and f"{SMALL}_c.c: stale" in r.stderr


BROKEN_SYNTAX = "def model(:\n    pass\n"
MISSING_MODEL = "import sympy\n"
MISSING_ENERGY = textwrap.dedent("""
    from symgran.symbolic import ModelBuilder
    from symgran.symbolic.states import uniform
    def model():
        m = ModelBuilder("bad")
        m.set_density(m.scalar_state("Jv", kinematics="volumetric", lower=0.0, sample=[uniform(0.9, 1.1)]))
        return m.build()
""")


@pytest.mark.parametrize("text, expected", [
    (BROKEN_SYNTAX, "bad.py, line 1: SyntaxError"),
    (MISSING_MODEL, "bad.py: missing piece: a function model()"),
    (MISSING_ENERGY, "bad.py: missing piece: energy"),
])
def test_broken_derivation_is_named_and_nothing_is_written(tmp_path, text, expected):
    src = tmp_path / "derivations"
    src.mkdir()
    (src / "bad.py").write_text(text)
    out = tmp_path / "gen"
    out.mkdir()
    (out / "keep.txt").write_text("untouched")
    r = run_cli("generate", "--derivations", str(src), "--out", str(out))
    assert r.returncode == 2
    assert expected in r.stderr, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


ALPHA2_VARIANT = textwrap.dedent('''
    """Granular with an alpha2 term: Sigma += G2/(2 rho_sz) (alpha2 - 3)."""
    import sympy as sp
    from symgran.symbolic import ModelBuilder, guards, tensors as t
    from symgran.symbolic.states import uniform

    def model():
        m = ModelBuilder("alpha2", "neo-Hookean plus alpha2 = B.B")
        G_s = m.parameter("G_s", 1e4, "Pa", lower=0.0, positive=True)
        G_2 = m.parameter("G_2", 3e3, "Pa", lower=0.0, positive=True)
        k_s = m.parameter("k_s", 2.0, "1", lower=0.0, positive=True)
        rho_sz = m.parameter("rho_sz", 2550.0, "kg/m^3", lower=0.0, positive=True)
        phi_J = m.parameter("phi_J", 0.64, "1", lower=0.0, upper=1.0, positive=True)
        J = m.scalar_state("J_se", kinematics="volumetric", lower=0.0, reference=1.0, initial=1.0,
                           sample=[uniform(0.92, 1.1)])
        B = m.tensor_state("Be", ("b11", "b22", "b33", "b12", "b13", "b23"))
        phi = m.scalar_state("phi_s", kinematics="internal", lower=0.0, upper="phi_J",
                             sample=[uniform("0.05*phi_J", "0.999*phi_J")])
        L = m.L
        eps = guards.macaulay(1 - J)
        a1, a2 = t.trace(B), t.dot(B, B)
        m.set_energy((G_s * (-k_s * (eps + sp.log(1 - eps)) + (a1 - 3) / 2) + G_2 * (a2 - 3) / 2) / rho_sz)
        m.set_density(rho_sz * phi / J)
        Lp = t.dev(L)
        Bdot = Lp @ B + B @ Lp.T
        m.set_elastic_rates(J_se=J * t.trace(t.sym(L)),
                            **dict(zip(("b11", "b22", "b33", "b12", "b13", "b23"), t.symmetric_components(Bdot))))
        m.set_inelastic_rates()
        m.output("eps_v", eps, "1")
        return m.build()
''')


@pytest.mark.slow
def test_user_model_in_a_temporary_folder_needs_no_toolkit_change(tmp_path):
    src = tmp_path / "mymodels"
    src.mkdir()
    (src / "alpha2.py").write_text(ALPHA2_VARIANT)
    out = tmp_path / "gen"
    r = run_cli("generate", "alpha2", "--derivations", str(src), "--out", str(out))
    assert r.returncode == 0, r.stderr
    m = Model("alpha2", directory=out)
    rng = np.random.default_rng(3)
    A = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
    Bm = A @ A.T
    Bm /= np.cbrt(np.linalg.det(Bm))
    x = np.array([0.99, Bm[0, 0], Bm[1, 1], Bm[2, 2], Bm[0, 1], Bm[0, 2], Bm[1, 2], 0.6])
    p = m.parameters()
    T = m.stress(x, p)
    # Hyperelastic stress from the full energy: T' = 2 rho dev(B dSigma/dB),
    # dSigma/dB = (G_s I/2 + G_2 B)/rho_sz for Sigma(alpha1, alpha2).
    rho = 2550.0 * 0.6 / 0.99
    dS = (1e4 * np.eye(3) / 2 + 3e3 * Bm) / 2550.0
    Tp = 2 * rho * (Bm @ dS)
    Tp -= np.trace(Tp) / 3 * np.eye(3)
    eps = 0.01
    pressure = 0.6 * 1e4 * 2.0 * eps / (1 - eps)
    expected = Tp - pressure * np.eye(3)
    got = np.array([[T[0], T[3], T[4]], [T[3], T[1], T[5]], [T[4], T[5], T[2]]])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)
    # no inelasticity: the dissipation vanishes for any L
    L = rng.normal(size=9)
    power, rate, D = m.energetics(x, L, p)
    assert abs(D) <= 1e-12 * abs(power)
    assert abs(power) > 1.0


def test_render_models_unknown_model_is_named():
    from symgran.codegen.generate import GenerateError
    with pytest.raises(GenerateError, match="no derivation file for model.*nosuch"):
        render_models(default_derivations_dir(), ["nosuch"])
