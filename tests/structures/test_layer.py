"""The layer with inertia (issue 17), vertical = "fixed": its one-cell limit, energy, convergence,
inputs and failures."""
from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from symgran.drivers.coupling import sliding_block
from symgran.drivers.strain_path import StrainStep, constant, run_strain_path
from symgran.paths import Constant
from symgran.structures import Layer, LayerError, LayerRunError, run_layer
from symgran.structures import layer_ode, layer_run

G0 = 0.758618                # Table 5's shear rate, 1/s
H = 0.05                     # Fig. 6's layer, m


def _table5(model):
    return np.array(model.numpy.NAMED_STATES["table5"]["x"])


def _at_rest(model):
    """Table 5's J_se and phi_s with Be_bar = I: no shear stress."""
    x = _table5(model)
    x[model.layout.tensor_slice] = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    return x


def _slope(cells, **kw):
    return Layer(height=H, cells=cells, slope_deg=22.0, **{"vertical": "fixed", "top": "free", **kw})


def _energy_error(series):
    scale = max(np.abs(series["work"]).max(), series["stored_energy"].max(), series["dissipated"].max())
    return np.abs(series["energy_residual"]).max() / scale


def test_one_cell_is_the_block_carrying_half_the_layers_mass(model):
    """One cell under the block of Fig. 6: its top node carries the block and half the cell, so the
    run is Section 5.5's block coupling with rho_b + rho H / 2, an independent code path."""
    P = model.parameters(kappa_c=0.002)
    x0 = _table5(model)
    rho_b = 0.8e-4 * P[model.parameter_names.index("G_s")]
    layer = Layer(height=H, cells=1, gravity=0.0, vertical="fixed", top="block", rho_b=rho_b,
                  start={"gamma_dot": G0}, profile_samples=10)
    s = run_layer(model, layer, x0, P, 0.3, samples=300, rtol=1e-10).series
    rho = float(model.numpy.density(x0, P))
    block = sliding_block(H, rho_b + rho * H / 2, G0 * H)
    c = run_strain_path(model, x0, [StrainStep(0.3, constant(np.zeros(9)), "block")], p=P, samples=300,
                        coupling=block, rtol=1e-10).columns
    assert np.allclose(c["t"], s["t"], rtol=0, atol=1e-15)
    for name in ("u", "udot"):
        assert np.max(np.abs(c[name] - s[name])) <= 1e-7 * np.max(np.abs(c[name])), name
    # the block coupling's dissipated is per volume, the layer's per area
    assert np.max(np.abs(c["dissipated"] * H - s["dissipated"])) <= 1e-7 * s["dissipated"][-1]
    assert s["udot"][0] == pytest.approx(G0 * H) and np.all(s["h"] == H)


def test_slope_flow_keeps_its_energy_account(model):
    """kinetic + stored + dissipated - work stays at its start to 1e-6 of the largest of them."""
    r = run_layer(model, _slope(16), _at_rest(model), model.parameters(), 0.2, samples=40, rtol=1e-9)
    s = r.series
    assert s["v_top"][-1] > 0.1 and s["dissipated"][-1] > 0          # it flows, and yields
    assert _energy_error(s) < 1e-6


def test_a_wrong_momentum_term_breaks_the_energy_account(model, monkeypatch):
    """Gravity pulling the nodes up the slope while the work counts it down: the account shows it."""
    made = layer_ode.node_balance

    def wrong_way(T12, M, M_inertia, g_along, nodes):
        return made(T12, M, M_inertia, -g_along, nodes)
    monkeypatch.setattr(layer_ode, "node_balance", wrong_way)
    s = run_layer(model, _slope(16), _at_rest(model), model.parameters(), 0.2, samples=40, rtol=1e-9).series
    assert _energy_error(s) > 1e-2


def test_the_top_velocity_converges_as_the_cells_double(model):
    """Flow down a 22 degree slope from rest for 0.2 s: the largest difference in v_top between 4
    and 8, 8 and 16, 16 and 32 cells falls each time (by 7.8x, then 2x with rtol 1e-8: the yield
    front crosses cells, so the order is not regular); the observed orders are printed."""
    P, x0 = model.parameters(), _at_rest(model)
    v = {n: run_layer(model, _slope(n, profile_samples=5), x0, P, 0.2, samples=20, rtol=1e-8).series["v_top"]
         for n in (4, 8, 16, 32)}
    d = [np.max(np.abs(v[n] - v[2 * n])) for n in (4, 8, 16)]
    order = np.log2(np.array(d[:-1]) / np.array(d[1:]))
    print(f"max |v_top(N) - v_top(2N)| for N = 4, 8, 16: {d}; observed orders {order}")
    assert d[1] < d[0] / 1.5 and d[2] < d[1] / 1.5 and d[2] < 1e-2 * np.max(np.abs(v[32]))


def test_a_start_at_rest_has_no_distortion_and_no_shear_stress(model):
    r = run_layer(model, _slope(4, profile_samples=1), _table5(model), model.parameters(), 0.01, samples=1)
    assert np.all(r.profiles["T12"][0] == 0) and np.all(r.profiles["b12"][0] == 0)
    assert np.all(r.profiles["J_se"][0] == _table5(model)[0])


def test_profiles_are_the_cells_at_the_profile_times(model):
    P, x0 = model.parameters(), _at_rest(model)
    r = run_layer(model, _slope(8, profile_samples=4), x0, P, 0.1, samples=10)
    assert np.allclose(r.profile_times, [0.0, 0.025, 0.05, 0.075, 0.1])
    assert len(r.series["t"]) == 13                      # 10 rounded up to 3 per profile interval, and t = 0
    y = r.profiles["y"]
    assert y.shape == (5, 8) and np.allclose(y[0], (np.arange(8) + 0.5) * H / 8)
    assert np.all(r.profiles["v"][0] == 0) and r.profiles["v"][-1, -1] > r.profiles["v"][-1, 0] > 0
    for name in (*model.state_names, *model.stress_names, *model.output_names, "L12", "L22"):
        assert r.profiles[name].shape == (5, 8), name
    # the nodes from the centres, up from the bottom at rest: the top node is the series' v_top
    nodes = [0.0]
    for c in r.profiles["v"][-1]:
        nodes.append(2 * c - nodes[-1])
    assert r.series["t"][-1] == pytest.approx(0.1) and nodes[-1] == pytest.approx(r.series["v_top"][-1], rel=1e-9)
    assert np.allclose(r.profiles["L12"][-1], np.diff(nodes) / (H / 8))


@pytest.mark.parametrize("change, words", [
    ({"height": 0.0}, "height = 0.0 m must be a finite number > 0"),
    ({"cells": 0}, "cells = 0 must be a whole number >= 1"),
    ({"cells": 2.5}, "cells = 2.5 must be a whole number >= 1"),
    ({"slope_deg": 95.0}, "slope_deg = 95.0 must be a number in (-90, 90)"),
    ({"gravity": -1.0}, "gravity = -1.0 m/s^2 must be a finite number >= 0"),
    ({"vertical": "free"}, "vertical = 'free' must be one of 'held', 'fixed'"),
    ({"top": "lid"}, "top = 'lid' must be one of 'free', 'block', 'velocity'"),
    ({"top": "block"}, "top = 'block' needs rho_b"),
    ({"top": "velocity"}, "top = 'velocity' needs v"),
    ({"top": "block", "rho_b": -0.8}, "rho_b = -0.8 kg/m^2 must be a finite number > 0"),
    ({"v": 0.1}, "v = 0.1 applies to top = velocity only, not top = 'free'"),
    ({"start": "moving"}, "start = 'moving' must be \"rest\", {gamma_dot = <1/s>}, {steady_slope_deg"),
    ({"start": {"steady_slope_deg": 95}}, "start.steady_slope_deg = 95 must be a number in (0, 90)"),
    ({"start": {"gamma_dot": float("nan")}}, "start.gamma_dot = nan 1/s must be a finite number"),
    ({"profile_samples": 0}, "profile_samples = 0 must be a whole number >= 1"),
])
def test_a_bad_layer_is_refused_naming_the_quantity(change, words):
    kw = {"height": H, "cells": 4, "vertical": "fixed", **change}
    with pytest.raises(LayerError) as info:
        Layer(**kw)
    assert words in str(info.value)


def test_a_bad_duration_is_refused_naming_the_step(model):
    with pytest.raises(LayerError, match=r"step 2 \(b\): duration = -1 s must be a finite number > 0"):
        run_layer(model, _slope(4), _at_rest(model), model.parameters(), [(0.1, "a"), (-1, "b")])


class _FailingAt:
    """An integrator whose ``n``-th call fails as CVODES does, or returns a NaN state (``nan``)."""

    def __init__(self, integrator, n, nan=False):
        self.integrator, self.n, self.nan, self.calls = integrator, n, nan, 0

    def __call__(self, **kw):
        self.calls += 1
        out = self.integrator(**kw)
        if self.calls == self.n and not self.nan:
            raise RuntimeError('.../cvodes_interface.cpp:403: CVode returned "CV_TOO_MUCH_WORK". Consult ...')
        if self.calls == self.n:
            xf = np.array(out["xf"])
            xf[3, -1] = np.nan
            out = {"xf": xf}
        return out


@pytest.mark.parametrize("nan", [False, True])
def test_a_failed_run_says_when_and_keeps_the_chunks_before(model, monkeypatch, nan):
    made = layer_run.layer_ode
    monkeypatch.setattr(layer_run, "layer_ode", lambda *a: dataclasses.replace(
        made(*a), integrator=_FailingAt(made(*a).integrator, 3, nan)))
    with pytest.raises(LayerRunError) as info:
        run_layer(model, _slope(4, profile_samples=10), _at_rest(model), model.parameters(), 0.2, samples=10)
    exc, kept = info.value, info.value.partial
    if nan:     # the third chunk's rows up to the bad one are kept
        assert "cell 1: a state that is not a finite real number at t = 0.06 s" in str(exc)
        assert kept.series["t"][-1] == pytest.approx(0.04)
    else:
        assert "failed after t = 0.04 s: CVode returned CV_TOO_MUCH_WORK: it took max_num_steps" in str(exc)
        assert kept.series["t"][-1] == pytest.approx(0.04)
    assert np.allclose(kept.profile_times, [0.0, 0.02, 0.04])
    assert np.all(np.isfinite(kept.series["v_top"]))


@pytest.mark.slow
def test_fig6s_set_up_converges_as_the_cells_double(model):
    """The block on the inertial layer (examples/layers/fig6_layer_inertia.toml) for 0.1 s: the
    largest difference in u at four times falls by more than 2x from (50, 100) to (100, 200) cells
    (docs/layer.md's table; 25 to 50 is not yet asymptotic)."""
    P = model.parameters(kappa_c=0.002)
    u = {}
    for n in (50, 100, 200):
        layer = Layer(height=H, cells=n, gravity=0.0, vertical="fixed", top="block", rho_b=0.8,
                      start={"gamma_dot": G0}, profile_samples=10)
        u[n] = run_layer(model, layer, _table5(model), P, 0.1, samples=20).series["u"][[5, 10, 15, 20]]
    assert u[100] == pytest.approx([4.2343e-4, 4.5953e-4, 3.2319e-4, 2.9512e-4], rel=1e-4)
    d1, d2 = np.max(np.abs(u[50] - u[100])), np.max(np.abs(u[100] - u[200]))
    assert d2 < d1 / 2 and d2 < 0.05 * np.max(np.abs(u[200]))


@pytest.mark.parametrize("cells", [1, 3, 8])
def test_without_the_layers_inertia_the_block_is_fig6_on_any_number_of_cells(model, cells):
    """The homogeneous limit: no gravity, fixed heights, the layer's inertia dropped, the block on
    top and a uniform start.  The nodes' force balances are IDAS's constraints, and every cell
    stays the one material point of Fig. 6 (the paper's example, by the block coupling)."""
    from symgran.examples.paper import fig6
    P = model.parameters(kappa_c=0.002)
    ref = fig6(model, duration=0.2, samples=40, rtol=1e-10)["block"].columns
    layer = Layer(height=H, cells=cells, gravity=0.0, vertical="fixed", top="block", rho_b=0.8, inertia=False,
                  start={"gamma_dot": G0}, profile_samples=4)
    r = run_layer(model, layer, _table5(model), P, 0.2, samples=40, rtol=1e-10)
    for name in ("u", "udot"):
        assert np.max(np.abs(r.series[name] - ref[name])) <= 1e-6 * np.max(np.abs(ref[name])), name
    k = [int(np.argmin(np.abs(ref["t"] - t))) for t in r.profile_times]
    for name in ("b12", "J_se", "phi_s"):
        assert np.allclose(r.profiles[name], ref[name][k][:, None], rtol=0, atol=1e-9), name
    assert _energy_error(r.series) < 1e-6


def test_without_inertia_a_prescribed_top_shears_every_cell_alike(model):
    """Table 5's steady shear under a top moving at g0 H: every cell is the material point sheared at
    g0, and the traction's work is what they dissipate and store."""
    x0 = _table5(model)
    layer = Layer(height=H, cells=4, gravity=0.0, vertical="fixed", top="velocity", v=G0 * H, inertia=False,
                  start={"gamma_dot": G0}, profile_samples=2)
    r = run_layer(model, layer, x0, model.parameters(), 0.2, samples=4, rtol=1e-10)
    assert np.allclose(r.profiles["L12"], G0, rtol=1e-9)
    L = np.zeros(9)
    L[1] = G0
    point = run_strain_path(model, x0, [StrainStep(0.2, constant(L), "shear")], p=model.parameters(), samples=2,
                            rtol=1e-10).columns
    for name in model.state_names:
        assert np.allclose(r.profiles[name], point[name][:, None], rtol=0, atol=1e-9), name
    s = r.series
    stored = s["stored_energy"][-1] - s["stored_energy"][0]
    assert s["work"][-1] == pytest.approx(s["dissipated"][-1] + stored, rel=1e-8) and s["work"][-1] > 0
    assert np.all(s["kinetic_energy"] == 0)


# -- vertical = "held": each cell holds T22 at its overburden, its L22 freed -----------------------------

def _held_slope(cells, **kw):
    return Layer(height=H, cells=cells, slope_deg=22.0, vertical="held", top="free", **kw)


def test_held_cells_start_at_their_overburden_and_keep_it_while_the_layer_flows(model):
    """Released from rest: each cell's J_se solved for T22 = -g cos(theta) (mass above its centre),
    then held there to 1e-8 of itself while the layer shears, dilates and keeps its energy account."""
    P = model.parameters()
    r = run_layer(model, _held_slope(4, profile_samples=10), _table5(model), P, 0.3, samples=30)
    pf, s = r.profiles, r.series
    rho = np.asarray(model.numpy.density(np.column_stack([pf[n][0] for n in model.state_names]), P))
    dm = rho * H / 4                                                   # each cell's mass per area
    above = dm / 2 + np.concatenate([np.cumsum(dm[::-1])[::-1][1:], [0.0]])
    assert np.allclose(pf["T22"][0], -9.81 * np.cos(np.radians(22.0)) * above, rtol=1e-12)
    assert np.all(np.diff(pf["J_se"][0]) > 0)                          # deeper cells more compressed
    assert np.max(np.abs(pf["T22"] / pf["T22"][0] - 1)) < 1e-8
    assert s["v_top"][-1] > 0.05 and s["h"][-1] > H                     # it flows, and dilates
    y, top = r.profiles["y"][-1], s["h"][np.argmin(np.abs(s["t"] - r.profile_times[-1]))]
    assert y[-1] < top and np.all(np.diff(y) > 0)
    assert _energy_error(s) < 1e-6 and np.min(pf["dissipation"]) >= 0


def test_a_held_cell_under_a_moving_top_is_the_material_point_holding_t22(model):
    """One cell without inertia under a top moving at g0 H, T22 held: the mixed driver's point with
    T22 held and L12 = g0 (drivers/mixed.py: its own branches of D.I), through compaction into
    dilation.  They differ only in that the cell's L12 = v / h follows its height (J - 1 = -0.9 %):
    J and phi_s agree to 1.5e-4 and 1e-4.  The comparison sees the compaction branch: with the
    compaction coefficient a4 halved in the cell only, they are more than 2.5e-4 and 1.5e-4 apart."""
    from symgran.paths import Hold, Path, Step, run_path

    def both(P_cell):
        layer = Layer(height=H, cells=1, vertical="held", top="velocity", v=G0 * H, inertia=False,
                      start={"gamma_dot": G0}, profile_samples=10)
        r = run_layer(model, layer, _table5(model), P_cell, 1.0, samples=10, rtol=1e-9)
        start = {n: float(r.profiles[n][0, 0]) for n in model.state_names}
        point = run_path(Path(steps=[Step(1.0, L={"L12": Constant(G0)}, held={"T22": Hold()})], initial=start,
                              samples=10), model=model).trajectory.columns
        return (np.max(np.abs(r.series["h"] / H - point["J"])),
                np.max(np.abs(r.profiles["phi_s"][:, 0] - point["phi_s"])))
    P = model.parameters()
    dJ, dphi = both(P)
    assert dJ < 1.5e-4 and dphi < 1e-4
    broken = P.copy()
    broken[list(model.parameter_names).index("a4")] *= 0.5
    dJ, dphi = both(broken)
    assert dJ > 2.5e-4 and dphi > 1.5e-4


def test_a_given_start_profile_is_the_start_it_describes(model):
    """A uniform shear rate given as a profile (the cells' states and the node velocities) runs as
    start = {gamma_dot = g0}, on a layer whose own start is rest (so the profile must replace it);
    a profile of the wrong shape is refused in words."""
    P, x0 = model.parameters(), _table5(model)
    layer = _slope(4, start={"gamma_dot": G0}, profile_samples=2)
    a = run_layer(model, layer, x0, P, 0.05, samples=4).series
    v = G0 * np.linspace(0.0, H, 5)
    at_rest = _slope(4, profile_samples=2)
    b = run_layer(model, at_rest, x0, P, 0.05, samples=4, start_profile=(np.tile(x0, (4, 1)), v)).series
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(run_layer(model, at_rest, x0, P, 0.05, samples=4).series["v_top"], b["v_top"])
    with pytest.raises(LayerError, match=r"start_profile must be the cells' states \(4, 8\) and the 5 node"):
        run_layer(model, layer, x0, P, 0.05, start_profile=(np.tile(x0, (3, 1)), v))


def test_a_held_layer_in_equilibrium_on_a_level_bed_stays_at_rest(model):
    """No slope: each cell at its overburden, no shear stress, nothing to move it."""
    layer = Layer(height=H, cells=6, slope_deg=0.0, vertical="held", top="free", profile_samples=4)
    r = run_layer(model, layer, _table5(model), model.parameters(), 0.5, samples=8)
    assert np.max(np.abs(r.series["v_top"])) < 1e-12 and np.max(np.abs(r.profiles["L12"])) < 1e-9
    assert np.max(np.abs(r.profiles["T22"] / r.profiles["T22"][0] - 1)) < 1e-9
    assert np.max(np.abs(r.series["h"] / H - 1)) < 1e-9


def test_a_held_layer_passing_through_rest_restarts_idas_where_it_fails(model, monkeypatch):
    """4 held cells in the steady flow of 22 degrees, put on 15: within 1 s they slow and ring
    through rest, where |D'| (31) has its kink, and IDAS's Newton iteration fails on a chunk.  Run
    again output by output, each restarted in halves where it fails, the run goes through with
    every cell at its overburden and the energy account kept.  Without restarts it fails, and the
    outputs of the failed chunk before the failure are kept."""
    layer = Layer(height=H, cells=4, slope_deg=15.0, vertical="held", top="free",
                  start={"steady_slope_deg": 22.0}, profile_samples=2)
    r = run_layer(model, layer, _table5(model), model.parameters(), 1.0, samples=12)
    s, pf = r.series, r.profiles
    assert s["t"][-1] == pytest.approx(1.0) and s["v_top"][-1] < 0.1 * s["v_top"][0]
    assert np.max(np.abs(pf["T22"] / pf["T22"][0] - 1)) < 1e-6 and _energy_error(s) < 1e-6
    monkeypatch.setattr(layer_run, "RESTARTS", 0)
    with pytest.raises(LayerRunError, match="IDA_CONV_FAIL") as failed:
        run_layer(model, layer, _table5(model), model.parameters(), 1.0, samples=12)
    assert failed.value.partial.series["t"][-1] > 0.0 + 1e-9        # within the failed chunk [0, 0.5]
    assert "fold" not in str(failed.value)          # a kink that restarts get through, not a fold


def test_a_held_cell_whose_hold_folds_beside_its_freed_rate_is_named(model, monkeypatch):
    """Stiff grains (G_s = 1e6 Pa): within 1 ms of the release the two bottom cells compact so fast
    that their hold of T22 is not monotone in L22 beside its solution -- a fold, where two freed
    rates merge and IDAS fails at any step size.  The failure names the cells, their L22 and the
    folds, in place of only IDAS's flag.  The fold is (28)'s a4 term's: at the same state with
    a4 = 0 no cell's hold folds."""
    layer = Layer(height=H, cells=20, slope_deg=22.0, vertical="held", top="free", profile_samples=20)
    seen, said_folds = [], layer_run._said_folds
    monkeypatch.setattr(layer_run, "_said_folds", lambda *a: seen.append(a) or said_folds(*a))
    with pytest.raises(LayerRunError) as failed:
        run_layer(model, layer, _table5(model), model.parameters(G_s=1e6), 0.05, samples=100)
    system, row, P = seen[-1]
    assert [cell for cell, *_ in layer_run.folds(system, row, P)] == [1, 2]
    assert layer_run.folds(system, row, model.parameters(G_s=1e6, a4=0.0)) == []
    said = str(failed.value)
    assert "IDA_CONV_FAIL" in said and "the hold of T22 at the overburden is not monotone" in said
    found = re.search(r"cell 2: L22 = (\S+) /s, a fold at (\S+) /s", said)
    assert found and float(found.group(1)) < 0 and abs(float(found.group(2)) - float(found.group(1))) < 0.1
    assert "cell 3:" not in said            # the cells above hold without a fold


def test_a_held_cells_stretch_is_a_change_of_variable_that_leaves_the_result(model, monkeypatch):
    """The stretch k that equalises each hold's slopes on the two sides of the kink of <-D.I> (28)
    is a change of the algebraic variable only: with every k taken 1.5 times as large, a held
    layer flowing from rest is the same to 1e-6 in v_top and h, at rtol 1e-8."""
    layer = _slope(8, vertical="held", profile_samples=4)
    P, x0 = model.parameters(), _table5(model)
    a = run_layer(model, layer, x0, P, 0.2, samples=20, rtol=1e-8).series
    stretch = layer_run.stretch
    monkeypatch.setattr(layer_run, "stretch", lambda system, row, P: 1.5 * stretch(system, row, P))
    b = run_layer(model, layer, x0, P, 0.2, samples=20, rtol=1e-8).series
    assert not np.array_equal(a["v_top"], b["v_top"])                 # another route to the same result
    assert np.max(np.abs(a["v_top"] - b["v_top"])) < 1e-6 * np.max(np.abs(a["v_top"]))
    assert np.max(np.abs(a["h"] - b["h"])) < 1e-6 * H


def test_a_prescribed_tops_jump_is_an_impulse_whose_work_the_account_keeps(model, monkeypatch):
    """A top whose table jumps from 0.01 to 0.03 m/s: the jump's work is the jump of its kinetic
    energy; left out, the account is off by it."""
    from symgran.paths import Table
    layer = Layer(height=H, cells=4, gravity=0.0, vertical="fixed", top="velocity", profile_samples=4,
                  v=Table(((0.0, 0.01), (0.05, 0.01), (0.05, 0.03), (0.1, 0.03))), start={"gamma_dot": 0.2})
    s = run_layer(model, layer, _table5(model), model.parameters(), 0.1, samples=20, rtol=1e-9).series
    assert np.allclose(s["v_top"][s["t"] > 0.05 + 1e-12], 0.03) and _energy_error(s) < 1e-6

    def no_impulse(self, value, mass):
        z = self.z.copy()
        z[self.system.slots[-1]] = value
        self.z = z
    monkeypatch.setattr(layer_run._Rows, "set_top", no_impulse)
    s = run_layer(model, layer, _table5(model), model.parameters(), 0.1, samples=20, rtol=1e-9).series
    assert _energy_error(s) > 1e-4
