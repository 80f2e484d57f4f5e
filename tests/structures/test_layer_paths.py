"""A [layer] table in a TOML path and `symgran run` on it: the two CSV files, their bytes, errors."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from symgran.cli import main
from symgran.paths import PathSpecError, parse_path, read_path, run_layer_path, run_path
from symgran.structures import layer_run

SLOPE = """
title = "flow down a slope from rest"
samples = 20

[initial]
J_se = 0.9938853
phi_s = 0.6

[layer]
height = 0.05
cells = 6
slope_deg = 22.0
vertical = "fixed"
profile_samples = 4

[[step]]
label = "release"
duration = 0.05

[[step]]
label = "on"
duration = 0.05
"""


def test_a_layer_path_runs_its_steps_on_the_cells(model):
    r = run_layer_path(parse_path(SLOPE, "slope.toml"), model=model)
    s = r.series
    assert np.allclose(r.profile_times, [0.0, 0.025, 0.05, 0.075, 0.1])
    assert set(np.unique(s["step"])) == {1.0, 2.0} and s["t"][-1] == pytest.approx(0.1)
    assert np.all(np.diff(s["t"]) > 0) and s["v_top"][-1] > 0.05
    # the second step goes on from the first: one step of 0.1 s gives the same flow
    one = run_layer_path(parse_path(SLOPE.replace('\n[[step]]\nlabel = "on"\nduration = 0.05\n', "")
                                    .replace("duration = 0.05", "duration = 0.1"), "one.toml"), model=model)
    assert one.series["v_top"][-1] == pytest.approx(s["v_top"][-1], rel=1e-6)


def test_symgran_run_writes_the_series_and_the_profiles_the_same_bytes_each_time(tmp_path):
    path = tmp_path / "slope.toml"
    path.write_text(SLOPE)
    runs = []
    for k in range(2):
        out = tmp_path / f"out{k}"
        assert main(["run", str(path), "--out", str(out), "--no-plots"]) == 0
        runs.append({name: (out / name).read_bytes() for name in ("slope.csv", "slope_profiles.csv")})
    assert runs[0] == runs[1]
    series, profiles = (runs[0][n].decode().splitlines() for n in ("slope.csv", "slope_profiles.csv"))
    assert series[0] == "t,step,h,v_top,kinetic_energy,stored_energy,dissipated,work,energy_residual"
    assert profiles[0].startswith("t,cell,y,v,L12,L22,J_se,") and len(profiles) == 1 + 5 * 6
    assert profiles[1].split(",")[:2] == ["0.0", "1.0"] and profiles[-1].split(",")[:2] == ["0.1", "6.0"]


def test_a_failed_layer_run_writes_what_it_computed(tmp_path, monkeypatch, capsys):
    made = layer_run.layer_ode

    class Failing:
        def __init__(self, integrator):
            self.integrator, self.calls = integrator, 0

        def __call__(self, **kw):
            self.calls += 1
            if self.calls == 3:
                raise RuntimeError('CVode returned "CV_CONV_FAILURE". Consult CVODES documentation.')
            return self.integrator(**kw)
    monkeypatch.setattr(layer_run, "layer_ode",
                        lambda *a: dataclasses.replace(made(*a), integrator=Failing(made(*a).integrator)))
    path = tmp_path / "slope.toml"
    path.write_text(SLOPE)
    assert main(["run", str(path), "--out", str(tmp_path), "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "step 2 (on): the integration failed after t = 0.05 s: CVode returned CV_CONV_FAILURE" in err
    rows = (tmp_path / "slope.partial.csv").read_text().splitlines()
    assert rows[-1].startswith("0.05,1.0,") and not (tmp_path / "slope.csv").exists()
    assert len((tmp_path / "slope_profiles.partial.csv").read_text().splitlines()) == 1 + 3 * 6


@pytest.mark.parametrize("edit, words", [
    (("cells = 6", "cells = 6\nlid = 1"), "slope.toml:12: unknown key layer.lid; known: cells, gravity"),
    (("cells = 6\n", ""), "slope.toml:9: [layer] needs cells"),
    (("cells = 6", "cells = -6"), "slope.toml:11: layer.cells = -6 must be a whole number >= 1"),
    (('label = "release"', 'label = "release"\nL12 = 1.0'), "slope.toml:18: step 1 (release): L12: a layer sets"),
    (('label = "release"', 'label = "release"\nuntil = {v_top = 1.0}'), "until is not available for a layer"),
    (("[layer]", "[block]\nH = 0.05\nrho_b = 0.8\n\n[layer]"), "takes its block as layer.top = \"block\""),
    (("[[step]]", "engine = \"implicit\"\n[[step]]"), None),
])
def test_a_bad_layer_path_is_refused_in_words(edit, words):
    text = SLOPE.replace(*edit, 1)
    if words is None:       # engine is a top-level key: placed before the first table instead
        text = 'engine = "implicit"\n' + SLOPE
        words = "a layer runs on engine casadi only"
    with pytest.raises(PathSpecError) as info:
        parse_path(text, "slope.toml")
    assert words in str(info.value)


def test_run_path_points_a_layer_path_at_run_layer_path(model):
    with pytest.raises(PathSpecError, match="runs with run_layer_path"):
        run_path(parse_path(SLOPE, "slope.toml"), model=model)


LAYERS = sorted((Path(__file__).resolve().parents[2] / "examples" / "layers").glob("*.toml"))


@pytest.mark.parametrize("example", LAYERS, ids=[f.stem for f in LAYERS])
def test_every_layer_example_runs_its_first_tenth_of_a_second_keeping_its_energy(model, example):
    path = read_path(example)
    path.steps = [dataclasses.replace(path.steps[0], duration=0.1)]
    path.samples, path.layer = 20, dataclasses.replace(path.layer, cells=12, profile_samples=4)
    s = run_layer_path(path, model=model).series
    scale = max(np.abs(s["work"]).max(), s["stored_energy"].max(), s["dissipated"].max())
    assert np.abs(s["energy_residual"]).max() < 1e-5 * scale and s["dissipated"][-1] > 0


def test_the_figure_script_draws_both_blocks(tmp_path):
    import runpy
    script = runpy.run_path(str(LAYERS[0].parent / "fig6_inertia_figure.py"))
    script["main"](["--out", str(tmp_path), "--cells", "3", "--duration", "0.02", "--samples", "10"])
    rows = (tmp_path / "fig6_inertia.csv").read_text().splitlines()
    assert rows[0] == "t,Fig. 6 (no layer inertia),\"inertial layer, 3 cells\"" and len(rows) == 12
    assert (tmp_path / "fig6_inertia.png").stat().st_size > 0


def test_the_figure_maps_the_column_the_layer_names_and_a_wrong_one_is_refused(tmp_path, capsys):
    path = tmp_path / "slope.toml"
    path.write_text(SLOPE.replace('vertical = "fixed"', 'vertical = "fixed"\nmap = "I"'))
    assert main(["run", str(path), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "slope.png").stat().st_size > 0
    path.write_text(SLOPE.replace('vertical = "fixed"', 'vertical = "fixed"\nmap = "nope"'))
    assert main(["run", str(path), "--out", str(tmp_path / "bad"), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "map = 'nope' is not a profile column of model 'granular'; its columns: y, v, L12, L22, J_se" in err
