"""A layer started from an earlier run's profile file (``start = {profile = ..., t = ...}``): it goes
on as the run it was cut from, with the cells' masses; a file that cannot be such a start is
refused in words."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from symgran.cli import main
from symgran.paths import PathSpecError, parse_path, read_path, run_layer_path
from symgran.structures import Layer, LayerError, run_layer
from symgran.structures.profile_start import profile_start

H = 0.05
CELLS = 4
RTOL = 1e-9


def _table5(model):
    return np.array(model.numpy.NAMED_STATES["table5"]["x"])


def _slope(**kw):
    """Four held cells released from rest on 22 deg: they dilate as they start to flow, so their
    heights at a later time are no longer H / 4."""
    return Layer(**{"height": H, "cells": CELLS, "slope_deg": 22.0, "vertical": "held", "top": "free",
                    "profile_samples": 2, **kw})


def _mass(model, P, result, k):
    X = np.column_stack([result.profiles[name][k] for name in model.state_names])
    return np.asarray(model.numpy.density(X, P)).reshape(-1) * result.profiles["dy"][k]


@pytest.fixture(scope="module")
def cut(model, tmp_path_factory):
    """The whole run of 0.2 s, its first 0.1 s written as a profile file, and the file."""
    P, x0 = model.parameters(), _table5(model)
    whole = run_layer(model, _slope(), x0, P, [(0.1, "a"), (0.1, "b")], samples=8, rtol=RTOL)
    first = run_layer(model, _slope(), x0, P, 0.1, samples=4, rtol=RTOL)
    file = tmp_path_factory.mktemp("cut") / "first_profiles.csv"
    first.write_profiles(file)
    return P, x0, whole, first, file


def test_a_run_started_from_its_profile_file_goes_on_as_the_whole_run(model, cut):
    """The second half started from the first half's last profile ends where the whole run does, to
    the integrators' error; with the cells' masses of H / 4 high cells in place of the file's
    (the same states and velocities) it ends measurably elsewhere, so the masses are what makes it."""
    P, x0, whole, first, file = cut
    restart = _slope(height=float(first.profiles["dy"][-1].sum()), start={"profile": str(file)})
    second = run_layer(model, restart, x0, P, 0.1, samples=4, rtol=RTOL)
    # the start is the file's last profile, its masses kept exactly
    assert np.allclose(second.profiles["dy"][0], first.profiles["dy"][-1], rtol=1e-9, atol=0)
    assert np.allclose(_mass(model, P, second, 0), _mass(model, P, first, -1), rtol=1e-12, atol=0)
    assert second.profiles["dy"][0].std() > 1e-4 * H / CELLS      # the cells are not H / 4 high
    scale = np.max(np.abs(whole.profiles["v"][-1]))
    off = np.max(np.abs(second.profiles["v"][-1] - whole.profiles["v"][-1])) / scale
    assert off < 1e-6
    assert second.series["h"][-1] == pytest.approx(whole.series["h"][-1], rel=1e-9)
    assert second.series["v_top"][-1] == pytest.approx(whole.series["v_top"][-1], rel=1e-6)
    X, v, _ = profile_start(model, P, restart)
    even = run_layer(model, _slope(), x0, P, 0.1, samples=4, rtol=RTOL, start_profile=(X, v))
    assert np.max(np.abs(even.profiles["v"][-1] - whole.profiles["v"][-1])) / scale > 100 * off


def test_a_profile_start_at_an_earlier_time_of_the_file(model, cut):
    """t picks the file's profile: at t = 0 the cells are the rest start's, so the run is the first's."""
    P, x0, _, first, file = cut
    again = run_layer(model, _slope(start={"profile": str(file), "t": 0.0}), x0, P, 0.1, samples=4, rtol=RTOL)
    assert again.series["v_top"][-1] == pytest.approx(first.series["v_top"][-1], rel=1e-9)


def _write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def _table(file):
    with open(file, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


@pytest.mark.parametrize("change, words", [
    ("cells", "holds 4 cells, the layer has cells = 5"),
    ("height", "its cells are "),
    ("t", "holds no profile at t = 0.03 s; its times run from 0.0 to 0.1 s, the nearest 0.05 s"),
    ("state", "has no column of model 'granular''s states phi_s"),
    ("dy", "not a layer's profile file: it needs a header with t, cell, dy, L12"),
    ("nan", "holds cells whose dy is not a finite number > 0 m"),
    ("missing", "cannot read"),
])
def test_a_profile_file_that_cannot_be_the_start_is_refused_in_words(model, cut, tmp_path, change, words):
    P, x0, _, _, file = cut
    header, rows = _table(file)
    start, kw = {"profile": str(file)}, {}
    if change == "cells":
        kw["cells"] = 5
    elif change == "height":
        kw["height"] = 0.06
    elif change == "t":
        start["t"] = 0.03
    elif change in ("state", "dy"):
        k = header.index("phi_s" if change == "state" else "dy")
        start["profile"] = str(_write(tmp_path / "cut.csv", header[:k] + header[k + 1:],
                                      [r[:k] + r[k + 1:] for r in rows]))
    elif change == "nan":
        k = header.index("dy")
        start["profile"] = str(_write(tmp_path / "nan.csv", header, [r[:k] + ["nan"] + r[k + 1:] for r in rows]))
    else:
        start["profile"] = str(tmp_path / "absent.csv")
    with pytest.raises(LayerError, match="start.profile") as info:
        run_layer(model, _slope(start=start, **kw), x0, P, 0.01, samples=2)
    assert words in str(info.value)


@pytest.mark.parametrize("start, words", [
    ({"profile": 3}, "start.profile = 3 must name a profile file"),
    ({"profile": "a.csv", "t": "end"}, "start.t = 'end' s must be a finite number"),
    ({"profile": "a.csv", "at": 1.0}, "a profile start takes profile and t only"),
])
def test_a_bad_profile_start_is_refused_naming_the_key(start, words):
    with pytest.raises(LayerError) as info:
        _slope(start=start)
    assert words in str(info.value)


RESTART = """
samples = 4
[initial]
state = "table5"
[layer]
slope_deg = 22.0
profile_samples = 2
start = {profile = "first_profiles.csv"}
[[step]]
duration = 0.1
"""


def test_a_path_reads_its_start_profile_beside_it_with_the_files_height_and_cells(model, cut, tmp_path):
    """The profile's file is found relative to the path's folder, not the working directory; the path
    need not write the layer's height and cells, which the file gives; `symgran run` runs it."""
    P, x0, whole, first, file = cut
    folder = tmp_path / "paths"
    folder.mkdir()
    (folder / "first_profiles.csv").write_bytes(file.read_bytes())
    toml = folder / "restart.toml"
    toml.write_text(f"rtol = {RTOL!r}\n" + RESTART)
    path = read_path(toml)
    assert path.layer.cells == CELLS and path.layer.height == first.profiles["dy"][-1].sum()
    r = run_layer_path(path, model=model)
    assert r.series["v_top"][-1] == pytest.approx(whole.series["v_top"][-1], rel=1e-6)
    with pytest.raises(PathSpecError, match=r"<path>:\d+: layer.start.profile = .*first_profiles.csv.*cannot read"):
        parse_path(RESTART, "<path>", tmp_path / "elsewhere")
    assert main(["run", str(toml), "--out", str(tmp_path / "out"), "--no-plots"]) == 0
    assert (tmp_path / "out" / "restart_profiles.csv").exists()


@pytest.mark.parametrize("masses, words", [
    (np.ones(3), "start_profile's masses must be 4 finite numbers > 0 kg/m^2"),
    (np.array([1.0, 1.0, -1.0, 1.0]), "start_profile's masses must be 4 finite numbers > 0 kg/m^2"),
    (np.array([1.0, 1.0, np.nan, 1.0]), "start_profile's masses must be 4 finite numbers > 0 kg/m^2"),
])
def test_given_masses_that_cannot_be_the_cells_are_refused(model, masses, words):
    P, x0 = model.parameters(), _table5(model)
    start = (np.tile(x0, (CELLS, 1)), np.zeros(CELLS + 1), masses)
    with pytest.raises(LayerError) as info:
        run_layer(model, _slope(), x0, P, 0.01, samples=2, start_profile=start)
    assert words in str(info.value)
    with pytest.raises(LayerError, match="then optionally the 4 cells' masses"):
        run_layer(model, _slope(), x0, P, 0.01, samples=2, start_profile=start + (masses,))
