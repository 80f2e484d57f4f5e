"""Shared by the tests of the shipped example models: the tensor law in numpy, integration of the
generated right-hand side, and broken variants made as a user would (a copy with one edit,
generated into a temporary folder)."""
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from symgran.codegen.generate import default_derivations_dir, write_models
from symgran.runtime import Model

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "paths"


def dev(A):
    return A - np.trace(A) / 3 * np.eye(3)


def A_p(B):
    """The inelastic direction of (9): B - 3/tr(B^-1) I."""
    return B - 3 / np.trace(np.linalg.inv(B)) * np.eye(3)


def elastic_rate(B, L):
    """L'B + BL'^T of (9)."""
    Lp = dev(L)
    return Lp @ B + B @ Lp.T


def gamma_e(B):
    """(33): sqrt(3/2) |B'| / 2."""
    return np.sqrt(1.5) * np.linalg.norm(dev(B)) / 2


def components(B):
    """The six stored components, order 11 22 33 12 13 23."""
    return np.array([B[0, 0], B[1, 1], B[2, 2], B[0, 1], B[0, 2], B[1, 2]])


def matrix(b):
    b11, b22, b33, b12, b13, b23 = b
    return np.array([[b11, b12, b13], [b12, b22, b23], [b13, b23, b33]])


def simple_shear_B(g):
    """Be_bar = F F^T for F = I + g e1 (x) e2 from Be_bar = I: det 1."""
    F = np.eye(3)
    F[0, 1] = g
    return F @ F.T


def steady_shear_B(W):
    """B' = 0 of (9) in simple shear at Weissenberg number W = gd/Gamma (derived in
    test_maxwell_neo_hookean.py): a [[1 + 2W^2, W, 0], [W, 1, 0], [0, 0, 1]], a = (1 + W^2)^(-1/3)."""
    a = (1 + W ** 2) ** (-1 / 3)
    return a * np.array([[1 + 2 * W ** 2, W, 0.0], [W, 1.0, 0.0], [0.0, 0.0, 1.0]])


def relaxed_B(B0, s):
    """(9) at L = 0 with a constant Gamma, after Gamma t = s (derived in test_maxwell_neo_hookean.py):
    alpha B0 + beta I with alpha = exp(-s) and beta the root of det = 1 on (-alpha lambda_min, 1]."""
    alpha = np.exp(-s)
    lam = np.linalg.eigvalsh(B0)
    beta = brentq(lambda b: np.prod(alpha * lam + b) - 1, -alpha * lam[0] * (1 - 1e-15), 1.0, xtol=1e-16, rtol=1e-15)
    return alpha * B0 + beta * np.eye(3), alpha, beta


def L_row_major(**components_):
    L = np.zeros(9)
    names = [f"L{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
    for k, v in components_.items():
        L[names.index(k)] = v
    return L


def integrate(model: Model, x0, L, t_eval, p=None, rtol=1e-12, atol=1e-14):
    """x(t) at t_eval under a constant L, integrating the generated numpy rhs (scipy's DOP853)."""
    P = model.parameters() if p is None else p
    L = np.asarray(L, dtype=float)

    def f(_t, x):
        return model.numpy.rhs(x[None, :], L[None, :], P)[0]

    sol = solve_ivp(f, (0.0, float(t_eval[-1])), np.asarray(x0, dtype=float), method="DOP853", t_eval=t_eval,
                    rtol=rtol, atol=atol)
    assert sol.success, sol.message
    return sol.y.T


def variant(tmp_path, model_name, edits, variant_name):
    """A copy of derivations/<model_name>.py with each (old, new) edit, named ``variant_name`` and
    generated into tmp_path/generated: (derivations folder, generated folder)."""
    src = tmp_path / "derivations"
    src.mkdir(exist_ok=True)
    text = (default_derivations_dir() / f"{model_name}.py").read_text()
    for old, new in [(f'def build(name="{model_name}"', f'def build(name="{variant_name}"'), *edits]:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    (src / f"{variant_name}.py").write_text(text)
    out = tmp_path / "generated"
    write_models(src, out, [variant_name])
    return src, out


def by_name(results):
    return {r.name: r for r in results}
