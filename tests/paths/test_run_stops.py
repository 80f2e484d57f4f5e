"""Nothing silent: a run that leaves the admissible set, goes non-finite or lets an invariant drift
stops with the time, the state and the quantity, and keeps every row before (issue 16)."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from symgran.cli import main
from symgran.drivers import PathError
from symgran.drivers.strain_path import state_violation
from symgran.paths import parse_path, run_path


def test_a_volume_prescribed_down_to_zero_stops_before_anything_is_not_finite(tmp_path, capsys):
    """J -> 0 used to exit 0 with -inf and NaN in the CSV's last row."""
    path = tmp_path / "to_zero.toml"
    path.write_text('[initial]\nphi_s = 0.6\n[[step]]\nduration = 1.0\nJ = {ramp = [1.0, 0.0]}\n')
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "step 1:" in err and "at t = " in err and "state [" in err
    assert not (tmp_path / "out" / "to_zero.csv").exists()
    with open(tmp_path / "out" / "to_zero.partial.csv") as fh:
        rows = list(csv.reader(fh))[1:]
    assert len(rows) > 100 and all(np.isfinite(float(v)) for row in rows for v in row)


def test_a_tolerance_too_loose_to_hold_the_mass_balance_stops_the_run(model):
    text = ('rtol = 1e-3\n[initial]\nphi_s = 0.6\n[[step]]\nduration = 1.0\nJ = {ramp = [1.0, 0.8]}\n')
    with pytest.raises(PathError, match=r"step 1: the mass balance phi_s J / J_se drifted by .* \(more than 1e-08\) "
                                        r"at t = .* s, state \["):
        run_path(parse_path(text), model=model)
    try:
        run_path(parse_path(text), model=model)
    except PathError as exc:
        x, J = exc.partial.x, exc.partial.J
        mass = x[:, 7] * J / x[:, 0]
        assert np.max(np.abs(mass / mass[0] - 1)) <= 1e-8          # every row kept holds it
    assert run_path(parse_path(text.replace("rtol = 1e-3", "rtol = 1e-10")), model=model).notes == []


@pytest.mark.parametrize("row, message", [
    ([0.99, 1, 1, 1, 0, 0, 0, 0.6, 1.0], None),
    ([np.nan, 1, 1, 1, 0, 0, 0, 0.6, 1.0], "not finite"),
    ([-0.1, 1, 1, 1, 0, 0, 0, 0.6, 1.0], "J_se = -0.1 left"),
    ([0.99, 1, 1, 1, 0, 0, 0, -0.1, 1.0], "phi_s = -0.1 left"),
    ([0.99, 1, 1, 1, 2, 0, 0, 0.6, 1.0], "not positive definite"),
    ([0.99, 1.1, 1, 1, 0, 0, 0, 0.6, 1.0], "|det Be - 1| = 0.1 passed"),
    ([0.99, 1, 1, 1, 0, 0, 0, 0.61, 1.0], "mass balance"),
])
def test_each_invariant_is_checked(row, message):
    X = np.array([[0.99, 1, 1, 1, 0, 0, 0, 0.6, 1.0], row])
    found = state_violation(X, 0.6 / 0.99)
    if message is None:
        assert found is None
    else:
        assert found[0] == 1 and message in found[1]
