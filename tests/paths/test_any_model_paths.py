"""A path runs on any generated model: its columns, initial tables, `until` quantities, run checks
and plot panels come from the model's metadata, not from the granular model's (issue 15)."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from symgran.drivers import csv_columns
from symgran.drivers.strain_path import mass_of, state_violation
from symgran.paths import PathSpecError, parse_path, run_path
from symgran.paths.plot import default_plots, plot_trajectory
from symgran.runtime import Model

SHEAR = "[[step]]\nduration = 0.5\nL12 = 1.0\n"


@pytest.fixture(scope="module")
def maxwell():
    return Model("maxwell_neo_hookean")


def test_the_columns_are_the_models_states_and_declared_columns(maxwell):
    n = maxwell.numpy
    assert csv_columns(maxwell) == (["t"] + [f"L{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
                                    + list(n.STRESS_NAMES) + ["p", "J", "gamma"] + list(n.STATE_NAMES)
                                    + list(n.COLUMNS))


def test_a_path_without_initial_starts_from_the_first_named_state_and_writes_its_columns(maxwell, tmp_path):
    tr = run_path(parse_path(f'model = "{maxwell.name}"\n' + SHEAR), model=maxwell).trajectory
    first = next(iter(maxwell.layout.named_states.values()))
    assert np.array_equal(tr.x[0], first)
    path = tmp_path / "shear.csv"
    tr.write_csv(path)
    with open(path) as fh:
        assert next(csv.reader(fh)) == csv_columns(maxwell) + ["step", "cycle"]
    c = tr.columns
    assert np.array_equal(c["p"], -(c["T11"] + c["T22"] + c["T33"]) / 3)
    w = tr.worst()
    tensor = maxwell.layout.tensor["name"]
    assert set(w) == {"min_dissipation", f"max_abs_det_{tensor}_minus_1", "mass_balance_rel_drift",
                      f"min_eigenvalue_{tensor}", *(f"{m}_{g['name']}" for g in maxwell.layout.scalars
                                                    for m in ("min", "max"))}
    assert w["mass_balance_rel_drift"] < 1e-10 and w[f"max_abs_det_{tensor}_minus_1"] < 1e-8


def test_initial_keys_and_until_quantities_are_the_models(maxwell, model):
    head = f'model = "{maxwell.name}"\n'
    with pytest.raises(PathSpecError, match=r"<path>:3: unknown key initial.phi_s; known: J_e, b11"):
        run_path(parse_path(head + "[initial]\nphi_s = 0.6\n" + SHEAR), model=maxwell)
    with pytest.raises(PathSpecError, match="unknown state 'table5'; known: rest, sheared"):
        run_path(parse_path(head + '[initial]\nstate = "table5"\n' + SHEAR), model=maxwell)
    # N1, an output the Maxwell model declares, ends a step there and is unknown to the granular model
    until = SHEAR + "until = {N1 = 0.05}\n"
    r = run_path(parse_path(head + until), model=maxwell)
    N1 = r.trajectory.columns["N1"]
    assert r.notes == [] and N1[-1] >= 0.05 > N1[-2]
    with pytest.raises(PathSpecError, match=r"until.N1: unknown quantity; use one of t, L11, .*, phi_s, "):
        run_path(parse_path('[initial]\nstate = "table5"\n' + until), model=model)


def test_the_run_checks_read_the_declared_domain_and_density(maxwell):
    P = maxwell.parameters()
    rest = maxwell.layout.named_states["rest"]
    X = np.array([[*rest, 1.0], [*rest, 1.0]])
    mass0 = float(mass_of(maxwell, X[0, :-1], X[0, -1], P))
    assert state_violation(maxwell, X, mass0, P) is None
    X[1, 0] = -0.5
    assert state_violation(maxwell, X, mass0, P) == (1, "J_e must be in (0.0, inf); got -0.5")
    X[1, 0], X[1, -1] = 1.0, 1.01                  # det F moved, the density did not: mass lost
    assert "the mass balance rho J drifted by 0.01" in state_violation(maxwell, X, mass0, P)[1]


def test_the_plot_draws_the_declared_panels_or_a_default_for_the_state(maxwell, model, tmp_path):
    tr = run_path(parse_path(f'model = "{maxwell.name}"\n' + SHEAR), model=maxwell).trajectory
    plot_trajectory(tr, tmp_path / "declared.png", "declared")
    plot_trajectory(tr, tmp_path / "default.png", "default", plots=default_plots(maxwell))
    for name in ("declared", "default"):
        assert (tmp_path / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert default_plots(model) == (("stress [Pa]", ("T11", "T22", "T33", "T12", "p")), ("J_se", ("J_se",)),
                                    ("phi_s", ("phi_s",)), ("velocity gradient [1/s]", ("L11", "L22", "L33", "L12")))
