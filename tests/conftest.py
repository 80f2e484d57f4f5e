import numpy as np
import pytest

from symgran.calibrate import simple_shear_L, table5_state
from symgran.runtime import Model


@pytest.fixture(scope="session")
def model():
    return Model("granular")


@pytest.fixture(scope="session")
def printed_model():
    return Model("granular_as_printed")


@pytest.fixture
def no_compiled_c(monkeypatch, tmp_path):
    """An install whose package build found no C compiler: no library was built, and none can be
    compiled now (an empty cache, a compiler that does not exist)."""
    from symgran.native import sources as native_sources
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(native_sources, "installed_library", lambda folder, stem: None)
    return tmp_path


@pytest.fixture(scope="session")
def P(model):
    return model.parameters()


def unimodular(b11, b22, b12, b13=0.0, b23=0.0):
    """b33 chosen so that det Be_bar = 1."""
    # det = b11(b22 b33 - b23^2) - b12(b12 b33 - b23 b13) + b13(b12 b23 - b22 b13), linear in b33
    a = b11 * b22 - b12 ** 2
    c = -b11 * b23 ** 2 + 2 * b12 * b23 * b13 - b22 * b13 ** 2
    return (1 - c) / a


def state(J_se=1 - 6.1147e-3, b=(1.0, 1.0, 0.0, 0.0, 0.0), phi_s=0.6):
    b11, b22, b12, b13, b23 = b
    return np.array([J_se, b11, b22, unimodular(b11, b22, b12, b13, b23), b12, b13, b23, phi_s])


def random_states(rng, n, phi_J=0.64, expanded_fraction=0.2):
    """Admissible, far from Table 5: Be_bar = unimodular part of a random SPD, eps_v up to 5 %."""
    A = rng.normal(size=(n, 3, 3)) * 0.2 + np.eye(3)
    S = A @ np.transpose(A, (0, 2, 1))
    S /= np.cbrt(np.linalg.det(S))[:, None, None]
    J = np.where(rng.random(n) < expanded_fraction, 1 + 0.05 * rng.random(n), 1 - 0.05 * rng.random(n))
    phi = rng.uniform(0.05, phi_J * 0.999, n)
    return np.column_stack([J, S[:, 0, 0], S[:, 1, 1], S[:, 2, 2], S[:, 0, 1], S[:, 0, 2], S[:, 1, 2], phi])


__all__ = ["simple_shear_L", "table5_state", "state", "random_states", "unimodular"]
