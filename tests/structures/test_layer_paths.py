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
    assert profiles[0].startswith("t,cell,y,v,dy,L12,L22,J_se,") and len(profiles) == 1 + 5 * 6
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
    (('label = "release"', 'label = "release"\nuntil = {T11 = 1.0}'),
     "slope.toml:18: step 1 (release): until.T11: unknown quantity; use one of h, v_top, kinetic_energy"),
    (('[[step]]\nlabel = "on"\nduration = 0.05', '[[step]]\nrepeat = 2\nuntil = {v_top = 1.0}\n'
      '  [[step.step]]\n  duration = 0.05'), "until: a layer's repeat runs all its cycles"),
    (("profile_samples = 4", "profile_samples = 4\nv = 0.1"), "v = 0.1 applies to top = velocity only"),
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


def test_until_ends_a_layer_step_where_its_quantity_is_reached_and_the_next_step_goes_on(model):
    text = SLOPE.replace('label = "release"\nduration = 0.05', 'label = "release"\nduration = 0.05\n'
                         'until = {v_top = 0.02}')
    r = run_layer_path(parse_path(text, "slope.toml"), model=model)
    s = r.series
    first = s["step"] == 1
    assert s["v_top"][first][-1] >= 0.02 > s["v_top"][first][-2]      # the first output past 0.02 m/s
    t_stop = s["t"][first][-1]
    assert 0 < t_stop < 0.05 and s["t"][-1] == pytest.approx(t_stop + 0.05)
    assert t_stop in r.profile_times and not r.notes        # a profile where the step ended
    never = run_layer_path(parse_path(text.replace("v_top = 0.02", "v_top = 5.0"), "slope.toml"), model=model)
    assert never.series["t"][-1] == pytest.approx(0.1)
    assert "until {'v_top': 5.0} was not reached within its duration 0.05 s" in never.notes[0]


CYCLES = """
title = "a top moved back and forth"
samples = 120

[initial]
state = "table5"

[layer]
height = 0.05
cells = 5
gravity = 0.0
vertical = "fixed"
top = "velocity"
v = {table = [[0.0, 0.0], [0.02, 0.01], [0.05, 0.01], [0.05, -0.01], [0.1, -0.01]]}
profile_samples = 6

[[step]]
label = "shake"
repeat = 3
  [[step.step]]
  label = "back and forth"
  duration = 0.1
"""


def test_a_repeat_runs_its_steps_once_per_cycle_with_the_top_on_its_table(model):
    r = run_layer_path(parse_path(CYCLES, "cycles.toml"), model=model)
    s = r.series
    assert set(np.unique(s["step"])) == {1.0, 2.0, 3.0} and s["t"][-1] == pytest.approx(0.3)
    for c in range(3):        # in each cycle: the ramp up, the hold, the jump back at 0.05 s and the hold
        tau = s["t"] - 0.1 * c
        inside = (s["step"] == c + 1) & (tau > 1e-9)
        want = np.interp(tau[inside], [0.0, 0.02, 0.05], [0.0, 0.01, 0.01])
        want[tau[inside] > 0.05 + 1e-12] = -0.01
        assert np.allclose(s["v_top"][inside], want, rtol=0, atol=1e-7)
    scale = max(np.abs(s["work"]).max(), s["stored_energy"].max(), s["dissipated"].max())
    assert np.abs(s["energy_residual"]).max() < 1e-6 * scale     # the jumps' impulses in the work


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
    assert "map = 'nope' is not a profile column of model 'granular'; its columns: y, v, dy, L12, L22, J_se" in err



def test_the_figure_draws_the_steady_flow_beside_the_profiles(tmp_path, monkeypatch, capsys):
    """A free layer on 22 degrees from Table 5's state: the figure has the semi-analytic steady flow at
    the cells' centres; on 15 degrees (below mu_1) there is none, and a note says why."""
    import symgran.structures.layer_plot as layer_plot
    drawn, real = {}, layer_plot.plot_layer

    def spy(result, png, title="", steady=None):
        drawn["steady"] = steady
        real(result, png, title, steady)
    monkeypatch.setattr(layer_plot, "plot_layer", spy)
    path = tmp_path / "slope.toml"
    path.write_text(SLOPE.replace("J_se = 0.9938853\nphi_s = 0.6", 'state = "table5"'))
    assert main(["run", str(path), "--out", str(tmp_path)]) == 0
    steady = drawn["steady"]
    assert len(steady["v"]) == 6 and np.all(np.diff(steady["v"]) > 0) and np.all(np.diff(steady["y"]) > 0)
    assert (tmp_path / "slope.png").stat().st_size > 0 and "no steady flow" not in capsys.readouterr().err
    path.write_text(path.read_text().replace("slope_deg = 22.0", "slope_deg = 15.0"))
    assert main(["run", str(path), "--out", str(tmp_path / "gentle")]) == 0
    assert drawn["steady"] is None
    assert "note: the figure has no steady flow beside the profiles: no steady simple shear" in capsys.readouterr().err

STEADY = """
title = "the steady flow of 22 degrees, on a slope of SLOPE degrees"
samples = 40

[initial]
state = "table5"

[layer]
height = 0.05
cells = 8
slope_deg = SLOPE
start = {steady_slope_deg = 22.0}
profile_samples = 4

[[step]]
duration = 0.1
"""


def test_a_layer_started_in_the_steady_flow_of_its_slope_stays_there_and_on_a_gentler_one_slows(model):
    """start = {steady_slope_deg = 22}: the semi-analytic steady profile on 8 held cells.  On 22
    degrees it is (to the cells' discretisation) the layer's own steady flow, run with the equal
    masses the profile was computed for: its height keeps to 5e-5 (with each cell's mass from its
    own density, up to 3 % off, it moved by 3.3e-4); on 15 degrees, below mu_1 = tan(18.9 degrees),
    the layer slows, to a tenth of its speed within 0.1 s."""
    same = run_layer_path(parse_path(STEADY.replace("SLOPE", "22.0"), "steady.toml"), model=model).series
    assert 0.07 < same["v_top"][0] < 0.09
    assert np.max(np.abs(same["v_top"] / same["v_top"][0] - 1)) < 0.02
    assert np.max(np.abs(same["h"] / same["h"][0] - 1)) < 5e-5
    slows = run_layer_path(parse_path(STEADY.replace("SLOPE", "15.0"), "steady.toml"), model=model).series
    assert slows["v_top"][0] == same["v_top"][0] and np.min(slows["v_top"]) < 0.1 * slows["v_top"][0]
