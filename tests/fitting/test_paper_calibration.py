"""The paper's own calibration (Section 5.3) as a fit (issue 18): Fig. 4's pressure drop and recovery
and Fig. 5's peak phi_s return Table 4's a2, a3, a4; Fig. 4 alone cannot determine a4, which acts only
through <-D.I> of (28) and so not at constant volume."""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from symgran.fitting import read_fit, run_fit
from symgran.paths import read_path, run_path

FITS = Path(__file__).resolve().parents[2] / "examples" / "fits"
EXAMPLE = FITS / "paper_calibration.toml"
TABLE4 = {"a2": 60.0, "a3": 40.0, "a4": 300.0}


def _targets_at_table4():
    """The three targets, computed by symgran at Table 4 as the example file defines them."""
    fig4 = run_path(read_path(FITS / "../paths/fig4_ramp.toml")).trajectory
    fig5 = run_path(read_path(FITS / "../paths/fig5_constant_normal_stress.toml")).trajectory
    p = fig4.column("p") / fig4.column("p")[0]
    k = int(np.argmin(p))
    j = k + int(np.flatnonzero(p[k:] >= 0.9)[0])
    recovery = fig4.t[j - 1] + (fig4.t[j] - fig4.t[j - 1]) * (0.9 - p[j - 1]) / (p[j] - p[j - 1])
    return {"drop": p[k], "recovery": recovery, "peak": float(np.max(fig5.column("phi_s")))}


def _variant(tmp_path, start, with_fig5=True):
    """The example fit with another start, and without its Fig. 5 data set if asked."""
    text = EXAMPLE.read_text()
    if not with_fig5:
        cut = text.index('[[data]]\npath = "../paths/fig5')
        text = text[:cut] + text[text.index("[fit]"):]
    text = text.replace('start = {a2 = 40.0, a3 = 20.0, a4 = 400.0}',
                        "start = {" + ", ".join(f"{k} = {v!r}" for k, v in start.items()) + "}")
    assert "start = {" + ", ".join(f"{k} = {v!r}" for k, v in start.items()) + "}" in text
    (tmp_path / "fit.toml").write_text(text.replace('"../paths/', f'"{FITS.parent / "paths"}/'))
    return read_fit(tmp_path / "fit.toml")


def test_the_example_targets_are_symgrans_values_at_table4():
    doc = tomllib.loads(EXAMPLE.read_text())
    given = {**doc["data"][0]["targets"], **doc["data"][1]["targets"]}
    for name, value in _targets_at_table4().items():
        assert abs(given[name]["value"] - value) <= 1e-9 * abs(value), (name, given[name]["value"], value)


@pytest.mark.slow
@pytest.mark.parametrize("start", [{"a2": 40.0, "a3": 20.0, "a4": 400.0}, {"a2": 100.0, "a3": 70.0, "a4": 150.0}],
                         ids=["below", "above"])
def test_three_targets_return_table4(tmp_path, start):
    result = run_fit(_variant(tmp_path, start))
    assert result.success and result.undetermined == []
    for name, value in zip(result.names, result.parameters):
        assert abs(value - TABLE4[name]) <= 0.01 * TABLE4[name], (name, value)


@pytest.mark.slow
def test_fig4_alone_meets_its_targets_and_leaves_a4_undetermined(tmp_path):
    """With only Fig. 4's two targets (constant volume), a2 and a3 meet them to 1e-6 and a4 is named
    undetermined: its column of the Jacobian is zero, where <-D.I> = 0."""
    fit = _variant(tmp_path, {"a2": 40.0, "a3": 20.0, "a4": 400.0}, with_fig5=False)
    result = run_fit(fit)
    assert result.undetermined == ["a4"]
    assert result.parameters[2] == 400.0                # not moved: the data do not see it
    weighted = np.sqrt(2 * result.cost)                 # |r|, residuals relative to the targets' values
    assert weighted <= 1e-6, weighted
    for name in ("a2", "a3"):
        assert abs(result.parameters[result.names.index(name)] - TABLE4[name]) <= 0.01 * TABLE4[name]
