"""The steady flow down a slope (issue 17): the semi-analytic profile from the generated functions,
its Bagnold limit, and the held layer released from rest reaching it."""
from __future__ import annotations

import numpy as np
import pytest

from symgran.structures import Layer, run_layer
from symgran.structures.steady_profile import (steady_centres, steady_shear_residuals, steady_shear_state,
                                               steady_slope_profile, steady_start)

H, CELLS, SLOPE, G = 0.05, 20, 22.0, 9.81


def _table5(model):
    return np.array(model.numpy.NAMED_STATES["table5"]["x"])


def _profile(model, P, x0):
    """At the centres of 20 cells of equal mass per area (from the bottom), as a layer of x0's
    density and height H has them."""
    mass = float(model.numpy.density(x0, P)) * H
    depth = (np.arange(CELLS)[::-1] + 0.5) * mass / CELLS
    return depth, steady_slope_profile(model, P, SLOPE, G, mass, depth, x0, 0.758618, points=150)


def _I(model, P, prof):
    X = np.column_stack([prof[n] for n in model.state_names])
    L = np.zeros((len(X), 9))
    L[:, 1] = prof["gamma_dot"]
    return np.asarray(model.numpy.outputs(X, L, P))[:, list(model.output_names).index("I")]


def test_a_steady_shear_state_meets_its_stresses_and_stays(model):
    P = model.parameters()
    x, rate = steady_shear_state(model, P, -500.0, 500.0 * np.tan(np.radians(SLOPE)), _table5(model), 1.0)
    L = np.zeros(9)
    L[1] = rate
    T = np.asarray(model.numpy.stress(x, P))
    assert T[list(model.stress_names).index("T22")] == pytest.approx(-500.0, rel=1e-9)
    assert np.max(np.abs(model.numpy.rhs(x, L, P))) < 1e-8 * rate and rate > 0
    with pytest.raises(ValueError, match="no steady simple shear"):        # a stress ratio no flow reaches
        steady_shear_state(model, P, -500.0, 5000.0, _table5(model), 1.0)


def test_with_stiff_grains_and_no_kappa_floor_the_profile_is_bagnolds(model):
    """G_s = 1e7 Pa and kappa_c = 1e-8: the elastic strains vanish, I is uniform, and
    v(x2) = (2/3)(I/d) sqrt(g cos theta) [H^(3/2) - (H - x2)^(3/2)] to 1e-3."""
    P = model.parameters(G_s=1e7, kappa_c=1e-8)
    depth, prof = _profile(model, P, _table5(model))
    I = _I(model, P, prof)
    assert (I.max() - I.min()) / I.mean() < 1e-3
    rho = np.asarray(model.numpy.density(np.column_stack([prof[n] for n in model.state_names]), P))
    surface = prof["y"][-1] + depth[-1] / rho[-1]
    d = P[model.parameter_names.index("d")]
    bagnold = (2 / 3) * (I.mean() / d) * np.sqrt(G * np.cos(np.radians(SLOPE))) * (
        surface ** 1.5 - (surface - prof["y"]) ** 1.5)
    assert np.max(np.abs(prof["v"] - bagnold)) < 1e-3 * prof["v"].max()


def test_with_table4_the_inertial_number_varies_over_the_depth(model):
    """Not Bagnold's profile: the stress ratio at a given I depends on the pressure through kappa (51)."""
    P = model.parameters()
    _, prof = _profile(model, P, _table5(model))
    I = _I(model, P, prof)
    assert 0.08 < (I.max() - I.min()) / I.mean() < 0.25          # 13 % between the cells' centres
    assert np.all(np.diff(prof["v"]) > 0) and np.all(np.diff(prof["y"]) > 0)


@pytest.mark.slow
def test_a_held_layer_released_from_rest_reaches_the_steady_profile(model):
    """20 held cells from rest on 22 degrees: after 1 s of flow their centre velocities are the
    semi-analytic profile's to 1 % of the top's (the top cells, which shear least, are the last to
    settle)."""
    P = model.parameters()
    layer = Layer(height=H, cells=CELLS, slope_deg=SLOPE, vertical="held", top="free", profile_samples=5)
    r = run_layer(model, layer, _table5(model), P, 1.0, samples=5)
    prof = steady_centres(model, P, r, _table5(model))          # what `symgran run` draws beside the profiles
    v = r.profiles["v"][-1]
    assert np.max(np.abs(v - prof["v"])) < 0.01 * prof["v"][-1]
    assert np.max(np.abs(r.profiles["y"][-1] - prof["y"])) < 0.01 * H


def _released(model, cells, duration, profile_samples, samples):
    """A held layer of ``cells`` released from rest on 22 degrees, and the semi-analytic steady
    profile at its cells' centres (their own masses)."""
    P = model.parameters()
    layer = Layer(height=H, cells=cells, slope_deg=SLOPE, vertical="held", top="free", profile_samples=profile_samples)
    r = run_layer(model, layer, _table5(model), P, duration, samples=samples)
    return r, steady_centres(model, P, r, _table5(model))


@pytest.mark.slow
def test_a_held_layer_of_100_cells_released_from_rest_reaches_the_steady_profile(model):
    """100 held cells from rest on 22 degrees: from 0.5 s of flow on, their centre velocities are
    the semi-analytic profile's to 1 % of the top's, and their heights to 0.1 % of H; the
    difference still falls (0.44 % at 1 s, 0.16 % at 3 s: the top cells, which shear least,
    settle last)."""
    r, prof = _released(model, 100, 3.0, 6, 6)
    error = np.max(np.abs(r.profiles["v"] - prof["v"]), axis=1) / prof["v"][-1]
    heights = np.max(np.abs(r.profiles["y"] - prof["y"]), axis=1) / H
    print(f"max |v - v_steady| / v_top at t = {r.profile_times}: {error}")
    late = r.profile_times >= 0.5
    assert np.all(error[late] < 0.01) and np.all(heights[late] < 1e-3)
    assert error[-1] < 0.5 * error[r.profile_times == 1.0][0]


@pytest.mark.slow
def test_a_held_layers_surface_velocity_and_profile_converge_as_the_cells_double(model):
    """Held layers of 12, 24, 48 and 96 cells from rest on 22 degrees for 3 s: the largest
    difference of v_top over the last 1.5 s and of the centre velocities at 3 s (each coarse cell
    against the mean of its two fine ones) fall as the cells double, and so does the difference
    from the semi-analytic steady profile, towards what the flow has yet to settle (0.16 %).  The
    observed orders are printed (between 1 and 2)."""
    runs = {n: _released(model, n, 3.0, 3, 30) for n in (12, 24, 48, 96)}
    d_top, d_profile, steady = [], [], []
    for n in (12, 24, 48):
        (a, _), (b, _) = runs[n], runs[2 * n]
        late = a.series["t"] >= 1.5
        d_top.append(np.max(np.abs(a.series["v_top"][late] - b.series["v_top"][late])))
        fine = b.profiles["v"][-1]
        d_profile.append(np.max(np.abs(a.profiles["v"][-1] - 0.5 * (fine[0::2] + fine[1::2]))))
    for n, (r, prof) in runs.items():
        steady.append(np.max(np.abs(r.profiles["v"][-1] - prof["v"])) / prof["v"][-1])
    for name, d in (("v_top", d_top), ("profile", d_profile)):
        print(f"{name}: differences for N = 12, 24, 48 against 2N: {d}; observed orders "
              f"{np.log2(np.array(d[:-1]) / np.array(d[1:]))}")
    print(f"max |v - v_steady| / v_top at 3 s for N = 12 ... 96: {steady}")
    assert all(d[k + 1] < d[k] for d in (d_top, d_profile) for k in range(2))
    assert all(steady[k + 1] < steady[k] for k in range(3)) and steady[-1] < 0.005


@pytest.mark.slow
def test_a_layer_in_the_steady_flow_of_22_degrees_decelerates_on_15_and_creeps(model):
    """4 held cells in the steady flow of 22 degrees, put on 15 degrees (tan 15 < mu_1): the layer
    slows within 0.1 s, then rings (elastic shear waves, damped by the inelastic rate (32), which
    follows the deformation rate) while it creeps.  Within 40 s of simulated time the largest
    |v_top| over a second falls below 1e-3 of its start; it does not stop: the top still moves
    down the slope, ever more slowly (u grows, its rate falls)."""
    layer = Layer(height=H, cells=4, slope_deg=15.0, vertical="held", top="free",
                  start={"steady_slope_deg": 22.0}, profile_samples=40)
    r = run_layer(model, layer, _table5(model), model.parameters(), 40.0, samples=2000)
    s = r.series
    t, v = s["t"], s["v_top"]
    envelope = np.array([np.max(np.abs(v[(t > a) & (t <= a + 1)])) for a in range(40)])
    assert envelope[-1] < 1e-3 * v[0] < envelope[10]
    assert np.all(np.diff(envelope[::8]) < 0)                             # over 8 s windows it falls
    u = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    late = [np.interp(a, t, u) for a in (20.0, 30.0, 40.0)]
    assert 0 < late[1] - late[0] and 0 < late[2] - late[1] < late[1] - late[0]
    scale = max(np.abs(s["work"]).max(), s["stored_energy"].max(), s["dissipated"].max())
    assert np.abs(s["energy_residual"]).max() < 1e-6 * scale


def test_a_layer_of_stiff_grains_starts_in_bagnolds_profile(model):
    """steady_start at G_s = 1e7 Pa and kappa_c = 1e-8: the states at the cells' centres and the
    nodes' velocities, solved with the generated Jacobians (finite differences straddle the kinks
    of (28) there and stall at residuals of 1e-8).  The nodes below the top have Bagnold's shape,
    v proportional to 1 - (1 - y / h)^(3/2), to 1e-4, with the nodes' heights y from the cells'
    masses (the top node's velocity is extrapolated from the top cell's centre)."""
    P = model.parameters(G_s=1e7, kappa_c=1e-8)
    layer = Layer(height=H, cells=CELLS, slope_deg=SLOPE, vertical="held", top="free",
                  start={"steady_slope_deg": SLOPE})
    X, v, dm = steady_start(model, P, layer, _table5(model))
    y = np.concatenate([[0.0], np.cumsum(dm / np.asarray(model.numpy.density(X, P)))])
    shape = 1 - (1 - y / y[-1]) ** 1.5
    assert v[0] == 0 and np.max(np.abs(v[:-1] / v[-2] - shape[:-1] / shape[-2])) < 1e-4
    assert np.ptp(dm) == 0 and len(v) == CELLS + 1


@pytest.mark.parametrize("cells", [20, pytest.param(100, marks=pytest.mark.slow)])
def test_a_layer_of_stiffer_grains_without_kappa_floor_reaches_bagnolds_profile(model, cells):
    """G_s = 1e5 Pa (ten times Table 4's) and kappa_c = 1e-8: over the steady layer I varies by
    1.4 %, and its semi-analytic profile is Bagnold's to 0.2 %.  Released from rest on 22 degrees,
    the held layer's centre velocities come within 1 % of Bagnold's profile (at the layer's own
    height) after about 6 s of flow; the test asserts it at 10 s, and that the difference falls
    from 5 s to 10 s.  (With G_s = 1e6 Pa the held layer fails within 2 ms of the release:
    test_layer.py.)"""
    P = model.parameters(G_s=1e5, kappa_c=1e-8)
    layer = Layer(height=H, cells=cells, slope_deg=SLOPE, vertical="held", top="free", profile_samples=2)
    r = run_layer(model, layer, _table5(model), P, 10.0, samples=10)
    prof = steady_centres(model, P, r, _table5(model))
    I = _I(model, P, prof)
    assert (I.max() - I.min()) / I.mean() < 0.02
    d = P[model.parameter_names.index("d")]
    off = []
    for k in (1, 2):                    # at 5 s and at 10 s
        y, v, dy = r.profiles["y"][k], r.profiles["v"][k], r.profiles["dy"][k]
        h = y[-1] + dy[-1] / 2
        bagnold = (2 / 3) * (I.mean() / d) * np.sqrt(G * np.cos(np.radians(SLOPE))) * (h ** 1.5 - (h - y) ** 1.5)
        off.append(np.max(np.abs(v - bagnold)) / bagnold[-1])
    assert np.allclose(r.profile_times, [0.0, 5.0, 10.0])
    assert off[1] < off[0] and off[1] < 0.01


@pytest.mark.parametrize("G_s", [1e4, 1e7])
def test_the_steady_shear_jacobian_is_the_residuals_derivative(model, G_s):
    """steady_shear_residuals' jacobian (from rhs_jac, stress_jac and det's cofactors) against
    central differences of its residuals, off the kinks, to 1e-6 of its largest entry."""
    P = model.parameters(G_s=G_s, kappa_c=1e-8)
    residuals, jacobian = steady_shear_residuals(model, P, -500.0, 200.0)
    z = np.concatenate([_table5(model), [np.log(0.9)]])
    z[1:5] += [2e-3, -1e-3, -1e-3, 3e-3]            # a sheared tensor off det = 1
    z[-2] -= 0.02                                    # phi_s well below phi_c
    J, h = jacobian(z), 1e-6
    numeric = np.column_stack([(residuals(z + h * e) - residuals(z - h * e)) / (2 * h) for e in np.eye(len(z))])
    assert np.max(np.abs(J - numeric)) < 1e-6 * np.max(np.abs(J))
    assert abs(residuals(z)[len(z) - 1]) > 1e-5      # the det row is not trivially 0 there
