"""The paper's examples (Figs. 1-6): the features it describes, in numbers."""
import csv
import subprocess
import sys

import numpy as np
import pytest

from symgran.drivers import PathError, StrainStep, constant, csv_columns, run_strain_path
from symgran.examples.paper import GAMMA_DOT0, fig1, fig2, fig3, fig4, fig5, fig6
from tests.conftest import simple_shear_L, table5_state


@pytest.fixture(scope="module")
def f1(model):
    return fig1(model, samples=800)


@pytest.fixture(scope="module")
def f3(model):
    return fig3(model, samples=3000)["jump"]


@pytest.fixture(scope="module")
def f4(model):
    return fig4(model, samples=3000)["ramp"]


@pytest.fixture(scope="module")
def f5(model):
    return fig5(model, samples=3000)["ramp"]


@pytest.fixture(scope="module")
def f6(model):
    return fig6(model)["block"]


def half_cycles(tr):
    """Index ranges between sign changes of the block velocity."""
    turns = np.flatnonzero(np.diff(np.sign(tr.columns["udot"])) != 0) + 1
    edges = np.concatenate([[0], turns, [len(tr.t)]])
    return list(zip(edges[:-1], edges[1:]))


def test_fig1_p_zero_on_expansion_phi_rises_then_constant(f1):
    for a1, tr in f1.items():
        comp, exp = tr.step_index <= 0, tr.step_index == 1
        assert np.all(np.diff(tr.x[comp, 7]) >= -1e-12), a1
        assert tr.x[comp, 7][-1] > 0.6
        np.testing.assert_allclose(tr.x[exp, 7], tr.x[exp, 7][0], rtol=1e-9)
        expanded = exp & (tr.x[:, 0] > 1)
        # p of (13) is 0; the column p, -(T11 + T22 + T33)/3, is 0 to the round-off of the stress
        p13 = tr.model.numpy.outputs(tr.x, tr.L, tr.P)[:, tr.model.output_names.index("p")]
        assert np.any(expanded) and np.all(p13[expanded] == 0.0)
        assert np.max(np.abs(tr.columns["p"][expanded])) <= 1e-14 * np.max(np.abs(tr.columns["p"]))


def test_fig1_smaller_a1_compacts_faster_to_a_lower_peak_pressure(f1):
    peaks = {a1: tr.columns["p"].max() for a1, tr in f1.items()}
    phis = {a1: tr.x[:, 7].max() for a1, tr in f1.items()}
    assert peaks[0.002] < peaks[0.02] < peaks[0.2]
    assert phis[0.002] > phis[0.02] > phis[0.2]
    assert phis[0.002] < 0.64


def test_fig2_phi_c_starts_at_phi_J_and_decreases(model):
    for b, (I, phic) in fig2(model).items():
        assert np.all(phic < 0.64) and np.all(np.diff(phic) < 0)
    I = np.logspace(-6, 2, 50)
    _, low = fig2(model, b_c_values=(0.1,), I=I)[0.1]
    _, high = fig2(model, b_c_values=(0.3,), I=I)[0.3]
    # (26) with a_c fixed: I**b_c < 1 falls with b_c for I < 1, so phi_c rises; the curves cross at I = 1
    assert np.all(high[I < 0.99] > low[I < 0.99]) and np.all(high[I > 1.01] < low[I > 1.01])
    assert float(model.law("phi_c_of_I", 0.0)) == pytest.approx(0.64, rel=1e-15)


def test_fig3_phi_constant_while_L_zero_and_tracks_phi_c(f3):
    hold = f3.step_index == 1
    np.testing.assert_allclose(f3.x[hold, 7], f3.x[hold, 7][0], rtol=0, atol=1e-10)
    assert np.all(f3.columns["phi_c"][hold][1:] == pytest.approx(0.64, rel=1e-14))
    for phase in (3, 4):   # g0/2, then g0 again: phi_s reaches the new phi_c
        end = np.flatnonzero(f3.step_index == phase)[-1]
        assert abs(f3.x[end, 7] - f3.columns["phi_c"][end]) < 2e-5
    half = np.flatnonzero(f3.step_index == 3)[-1]
    assert f3.x[half, 7] > 0.601                      # phi_c(g0/2) > phi_c(g0)
    assert f3.x[-1, 7] == pytest.approx(0.6, abs=2e-5)


def test_fig4_pressure_drop_and_recovery(f4):
    p0 = f4.columns["p"][0]
    ramp_start = f4.t[np.flatnonzero(f4.step_index == 2)[0]]
    after = f4.t >= ramp_start
    k = np.flatnonzero(after)[np.argmin(f4.columns["p"][after])]
    assert 0.18 <= f4.columns["p"][k] / p0 <= 0.25
    assert GAMMA_DOT0 * (f4.t[k] - ramp_start) <= 0.5
    assert abs(f4.columns["p"][-1] / p0 - 1) < 0.01


def test_fig5_peak_phi_and_constant_normal_stresses(f5):
    assert 0.605 <= f5.x[:, 7].max() <= 0.615
    for name in ("T11", "T22", "T33"):
        T = f5.columns[name]
        assert np.max(np.abs(T / T[0] - 1)) < 1e-8, name
    # not isochoric: compaction during the ramp, then dilation back to the steady state
    ramp = f5.step_index == 2
    assert f5.J[ramp].min() < f5.J[0] - 1e-4
    assert abs(f5.x[-1, 7] - f5.x[0, 7]) < 1e-4


def test_fig5_peak_phi_rises_with_a4(model):
    """(28): a4 is the compaction-rate term that the paper calibrates on this peak (Section 5.4.2)."""
    from symgran.drivers.mixed import run_mixed_path
    from symgran.examples.paper import _reversal_steps
    peaks = [run_mixed_path(model, table5_state(mirror=True), _reversal_steps(10.0, 0.75),
                            p=model.parameters(a4=a4), samples=600).x[:, 7].max() for a4 in (0.0, 300.0, 600.0)]
    assert peaks[0] < peaks[1] - 5e-4 and peaks[1] < peaks[2] - 5e-4


def test_fig6_block_slides_then_oscillates(f6):
    u, udot = f6.columns["u"], f6.columns["udot"]
    first_stop = np.flatnonzero(udot <= 0)[0]
    assert np.all(np.diff(u[:first_stop]) > 0)            # slides forward first
    assert len(half_cycles(f6)) > 50                      # then oscillates


def test_fig6_yielding_recurs_ever_more_weakly(f6):
    cycles = half_cycles(f6)[1:-1]                        # whole half-cycles after the slide
    g, Gamma = f6.columns["g"], f6.columns["Gamma"]
    peak_g = np.array([g[a:b].max() for a, b in cycles])
    assert np.all(np.diff(peak_g) < 0)                    # the largest yield function per half-cycle falls
    elastic = np.array([np.mean(Gamma[a:b] == 0) for a, b in cycles])
    assert elastic[-10:].mean() > elastic[:10].mean() + 0.3   # the elastic fraction of time grows
    assert np.mean(np.diff(elastic) >= 0) > 0.8           # (sampled on the output grid, so not strictly)


def test_fig6_kappa_decreases_to_kappa_c(f6):
    kappa = f6.columns["kappa"]
    cycles = half_cycles(f6)[1:]
    peaks = np.array([kappa[a:b].max() for a, b in cycles])
    assert np.all(np.diff(peaks) <= 0)
    late = f6.t > 0.8
    assert np.all(kappa[late] == 0.002)


def test_fig6_amplitude_tends_to_the_elastic_limit(f6):
    H, C, kappa_c = 0.05, 0.9, 0.002
    limit = 2 * H * (1 - C) * kappa_c / np.sqrt(3)
    u = f6.columns["u"]
    cycles = half_cycles(f6)[1:-1]
    amp = np.array([(u[a:c].max() - u[a:c].min()) / 2 for (a, _), (_, c) in zip(cycles[::2], cycles[1::2])])
    assert np.all(np.diff(amp) < 0)
    assert amp[0] > 5 * limit and limit < amp[-1] < 1.15 * limit


def test_fig6_energy_balance(model, f6):
    """KE + H rho Sigma + H int D dt is constant (Section 5.5)."""
    P = model.parameters(kappa_c=0.002)
    H, rho_b = 0.05, 0.8e-4 * 1e4
    E = 0.5 * rho_b * f6.columns["udot"] ** 2 + H * model.numpy.energy(f6.x, P) + H * f6.columns["dissipated"]
    assert np.max(np.abs(E / E[0] - 1)) < 1e-6
    # the balance is not trivially met: kinetic energy is spent
    assert f6.columns["dissipated"][-1] * H > 0.5 * (0.5 * rho_b * f6.columns["udot"][0] ** 2)


def test_fig6_energy_check_fails_for_a_wrong_coupling(model):
    """The same balance with L12 = u'/(2H) (a wrong coupling) is violated."""
    from symgran.drivers.coupling import Coupling
    P = model.parameters(kappa_c=0.002)
    H, rho_b = 0.05, 0.8
    wrong = Coupling(("u", "udot"), (0.0, GAMMA_DOT0 * H), lambda y, T, t: [y[1], -T["T12"] / rho_b],
                     lambda y, t: {"L12": y[1] / (2 * H)})
    tr = run_strain_path(model, table5_state(), [StrainStep(0.1, constant(np.zeros(9)))], p=P, coupling=wrong,
                         samples=2000)
    E = 0.5 * rho_b * tr.columns["udot"] ** 2 + H * model.numpy.energy(tr.x, P) + H * tr.columns["dissipated"]
    assert np.max(np.abs(E / E[0] - 1)) > 1e-2


@pytest.mark.parametrize("fixture", ["f3", "f4", "f5", "f6"])
def test_checks_along_every_run(request, fixture):
    worst = request.getfixturevalue(fixture).worst()
    assert worst["min_dissipation"] >= -1e-9
    assert worst["max_abs_det_Be_bar_minus_1"] < 1e-8
    assert worst["mass_balance_rel_drift"] < 1e-10


# the granular model's CSV columns as they were before the columns came from the model's metadata
GRANULAR_COLUMNS = (["t"] + [f"L{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
                    + ["T11", "T22", "T33", "T12", "T13", "T23", "p", "J", "gamma",
                       "J_se", "b11", "b22", "b33", "b12", "b13", "b23", "phi_s",
                       "phi_c", "eps_v", "I", "kappa", "Gamma", "dissipation", "det_B_minus_1"])


def test_the_columns_of_the_granular_model_are_those_it_always_had(model):
    assert csv_columns(model) == GRANULAR_COLUMNS


def test_p_is_the_mean_pressure_of_the_stress_and_agrees_with_the_models_p(model, f3):
    """The toolkit's p column is -(T11 + T22 + T33)/3 (it overrides the model's output p, (13))."""
    c = f3.columns
    assert np.array_equal(c["p"], -(c["T11"] + c["T22"] + c["T33"]) / 3)
    p13 = model.numpy.outputs(f3.x, f3.L, model.parameters())[:, model.output_names.index("p")]
    assert np.max(np.abs(c["p"] - p13)) <= 1e-12 * np.max(np.abs(p13))


def test_csv_has_the_normative_columns(model, tmp_path, f3):
    path = tmp_path / "f.csv"
    f3.write_csv(path, curve="jump")
    with open(path) as fh:
        header = next(csv.reader(fh))
    assert header == ["curve"] + csv_columns(model)
    for name in ("t", "L12", "T12", "p", "J", "gamma", "J_se", "phi_s", "phi_c", "eps_v", "I", "kappa", "Gamma",
                 "dissipation", "det_B_minus_1"):
        assert name in header


def test_step_boundaries_are_output_points(f4):
    for k in range(1, 4):
        first = np.flatnonzero(f4.step_index == k)[0]
        assert f4.step_index[first - 1] == k - 1


def test_failed_integration_keeps_the_history_and_says_when(model):
    steps = [StrainStep(1.0, constant(simple_shear_L(-GAMMA_DOT0)), "fine"),
             StrainStep(1.0, constant(simple_shear_L(-1e5 * GAMMA_DOT0)), "violent")]
    with pytest.raises(PathError) as err:
        run_strain_path(model, table5_state(mirror=True), steps, samples=200, max_num_steps=500)
    assert "step 2 (violent)" in str(err.value) and "after t = 1.0" in str(err.value)   # numbered from 1
    assert "state [" in str(err.value)
    partial = err.value.partial
    assert partial is not None and partial.t[-1] == pytest.approx(1.0) and len(partial.t) >= 50


def test_bad_duration_is_rejected():
    with pytest.raises(ValueError, match="duration = -1.0 must be finite and > 0"):
        StrainStep(-1.0, constant(np.zeros(9)), "bad")


def test_cli_writes_csv_and_png(tmp_path):
    r = subprocess.run([sys.executable, "-m", "symgran", "paper", "fig3", "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "fig3.csv").stat().st_size > 1000
    assert (tmp_path / "fig3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = subprocess.run([sys.executable, "-m", "symgran", "paper", "fig7", "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "fig7: not available; available: fig1, fig2, fig3, fig4, fig5, fig6" in r.stderr


@pytest.mark.slow
def test_cli_all_in_two_processes_writes_the_same_bytes_as_in_one(tmp_path):
    outputs = {}
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        r = subprocess.run([sys.executable, "-m", "symgran", "paper", "all", "--no-plots", "--jobs", str(jobs),
                            "--out", str(out)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert r.stdout.splitlines() == [f"wrote {out / f'fig{k}.csv'}" for k in range(1, 7)]
        outputs[jobs] = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(outputs[1]) == [f"fig{k}.csv" for k in range(1, 7)]
    assert outputs[1] == outputs[2]


def test_fig6_csv_adds_the_block_columns(model, tmp_path, f6):
    path = tmp_path / "fig6.csv"
    f6.write_csv(path, curve="block")
    with open(path) as fh:
        header = next(csv.reader(fh))
    assert header == ["curve"] + csv_columns(model) + ["u", "udot", "dissipated"]
