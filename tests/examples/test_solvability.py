"""Solvability of mixed control: decided branch by branch, reported as such, compared with (79)."""
import numpy as np
import pytest
from scipy import optimize

import symgran.drivers.rates as rates
from symgran.drivers import PathError, StrainStep, constant
from symgran.drivers.mixed import run_mixed_path
from symgran.drivers.rates import NEWTON_FAILED, NO_SOLUTION, solve_rates
from tests.conftest import simple_shear_L, state

G0 = 0.758618
# The Fig. 5 path's state after 10 s at -g0 and 10 s at L = 0 (an input here, not an expected value):
# phi_s = 0.6 < phi_c near phi_J once shearing restarts, eps_v = 6.1e-3, on the yield surface.
AFTER_HOLD = np.array([0.993885308422459, 1.0000709036832283, 0.9999858206004228, 0.9999858205564549,
                       -0.006522548102853887, 0.0, 0.0, 0.6000008315326982])


def paper_79(model, x, L, P):
    """r0 and the (79) denominator s+, typed here only as the test's independent reference."""
    o = model.outputs(x, L, P)
    names = model.parameter_names
    a1, a2, a3, a4, phi_J, G_s = (P[names.index(n)] for n in ("a1", "a2", "a3", "a4", "phi_J", "G_s"))
    k_s = float(model.law("k_s"))
    eps, phi, Gam, phic, p = o["eps_v"], x[7], o["Gamma"], o["phi_c"], o["p"]
    X = a2 / np.sqrt(max(eps, P[names.index("eps_v_floor")])) * max(phi - phic, 0.0)
    r0 = (1 - eps) * (o["D_d"] * X / (G_s * k_s + X * p) - a3 * Gam * eps * max(phic - phi, 0.0))
    s_plus = 1 - (1 - eps) * np.exp(-a1 * phi / (phi_J - phi)) - a4 * Gam * eps * (1 - eps) * max(phic - phi, 0.0)
    return r0, s_plus


@pytest.mark.parametrize("x, rate", [(AFTER_HOLD, 0.01 * G0), (AFTER_HOLD, 0.05 * G0), (AFTER_HOLD, 0.1 * G0),
                                     (state(b=(1.0003, 0.99985, 0.012, 0, 0), phi_s=0.62), G0)],
                         ids=["below phi_c, mild", "below phi_c, near the fold", "below phi_c, past it", "bulking"])
def test_volumetric_condition_is_79(model, P, x, rate):
    sol = solve_rates(model, x, simple_shear_L(rate), p=P)
    r0, s_plus = paper_79(model, x, sol.condition["L_at_zero_volume_change"], P)
    assert sol.condition["r0"] == pytest.approx(r0, rel=1e-6)
    assert sol.condition["slope_compaction"] == pytest.approx(s_plus, rel=1e-6)


def test_condition_check_fails_without_the_1_minus_eps_v_factor(model, P):
    """ERRATA (79): the printed denominator (no factor 1 - eps_v on the a4 term) is not what the tensor law gives."""
    x = AFTER_HOLD
    sol = solve_rates(model, x, simple_shear_L(0.05 * G0), p=P)
    o = model.outputs(x, sol.condition["L_at_zero_volume_change"], P)
    eps, phi = o["eps_v"], x[7]
    printed = 1 - (1 - eps) * np.exp(-0.02 * phi / (0.64 - phi)) - 300 * o["Gamma"] * eps * max(o["phi_c"] - phi, 0)
    assert abs(sol.condition["slope_compaction"] - printed) > 1e-5


def test_an_unsolvable_state_is_decided(model, P):
    Lp = simple_shear_L(0.1 * G0)
    sol = solve_rates(model, AFTER_HOLD, Lp, p=P)
    assert sol.status == NO_SOLUTION and sol.u is None
    assert sol.condition["r0"] < 0 and sol.condition["slope_compaction"] < 0
    for b in sol.branches.values():
        assert b["converged"] and not b["valid"]
    assert ("with T11, T22, T33 held, the inelastic rates of this state lower the pressure faster than "
            "compaction raises it") in sol.describe()
    # independent: a general-purpose root finder from many starts finds no root either
    _, dT = model.numpy.stress_jac(AFTER_HOLD, P)
    scale = 98.4

    def residual(u):
        return dT[:3] @ model.numpy.rhs(AFTER_HOLD, Lp + np.diag(u).ravel(), P) / scale

    rng = np.random.default_rng(0)
    best = min(np.max(np.abs(residual(optimize.root(residual, u0, method="hybr").x)))
               for u0 in rng.normal(scale=0.3, size=(20, 3)))
    assert best > 1e-6


def test_a_hard_but_solvable_state_is_solved(model, P):
    """Near the fold (s+ = 0.05): a large compaction rate, on the compaction branch, and a true root."""
    Lp = simple_shear_L(0.05 * G0)
    sol = solve_rates(model, AFTER_HOLD, Lp, p=P)
    assert sol.ok and 0 < sol.condition["slope_compaction"] < 0.1
    L = Lp + np.diag(sol.u).ravel()
    c = -(sol.u.sum())
    assert c > 0.1
    assert c == pytest.approx(-sol.condition["r0"] / sol.condition["slope_compaction"], rel=1e-8)
    _, dT = model.numpy.stress_jac(AFTER_HOLD, P)
    assert np.max(np.abs(dT[:3] @ model.numpy.rhs(AFTER_HOLD, L, P))) < 1e-9 * 98.4


def test_a_newton_failure_is_not_called_unsolvable(model, P, monkeypatch):
    """Every solver failing (Newton, and the projected solve behind it) is "not decided", never a verdict."""
    monkeypatch.setattr(rates, "_newton", lambda fun, z0, tol_f, max_iter=50: (np.asarray(z0, float), False))
    monkeypatch.setattr(rates, "_projected_root", lambda A_B, v0, tol_f, h: (v0, float("nan"), False))
    sol = solve_rates(model, AFTER_HOLD, simple_shear_L(0.1 * G0), p=P)
    assert sol.status == NEWTON_FAILED
    with pytest.raises(PathError) as err:
        run_mixed_path(model, AFTER_HOLD, [StrainStep(1.0, constant(simple_shear_L(0.1 * G0)), "shear")])
    assert "did not converge" in str(err.value) and "solvability not decided" in str(err.value)
    assert "no velocity gradient" not in str(err.value)


ACROSS_THE_FOLD = [0.06, 0.062, 0.064, 0.065, 0.066, 0.067, 0.068, 0.07, 0.075]     # x g0; s+ = 0 near 0.0664


@pytest.mark.parametrize("rate", ACROSS_THE_FOLD)
def test_three_freed_rates_are_decided_on_both_sides_of_the_fold(model, P, rate):
    """Held T11, T22, T33 under shear: as the rate nears the fold, the compaction root's c = -r0/s+
    grows without bound, where Newton on all three rates stalls ("not decided", before).  The
    isotropic rate is eliminated instead: solved where s+ > 0, decided unsolvable where s+ < 0."""
    Lp = simple_shear_L(rate * G0)
    sol = solve_rates(model, AFTER_HOLD, Lp, p=P)
    s_plus = sol.condition["slope_compaction"]
    assert sol.status == ("solved" if s_plus > 0 else NO_SOLUTION), sol.describe()
    if sol.ok:                      # a true root of the held condition, checked on the numpy module
        L = Lp + np.diag(sol.u).ravel()
        assert -(sol.u.sum()) == pytest.approx(-sol.condition["r0"] / s_plus, rel=1e-6)
        _, dT = model.numpy.stress_jac(AFTER_HOLD, P)
        assert np.max(np.abs(dT[:3] @ model.numpy.rhs(AFTER_HOLD, L, P))) < 1e-8 * 98.4
    else:
        assert not sol.branches["compaction"]["valid"] and sol.branches["compaction"]["c"] < 0


@pytest.mark.parametrize("rate", [0.065, 0.07])
def test_without_the_projection_newton_leaves_the_fold_undecided(model, P, monkeypatch, rate):
    """The test above fails when the isotropic rate is not eliminated."""
    monkeypatch.setattr(rates, "_isotropic_split", lambda fd: None)
    assert solve_rates(model, AFTER_HOLD, simple_shear_L(rate * G0), p=P).status == NEWTON_FAILED


@pytest.mark.parametrize("held, e", [(("T11", "T22", "T33"), [1 / 3, 1 / 3, 1 / 3]), (("p", "T12"), [1.0, 0.0]),
                                     (("T12", "T13"), None), (("T11", "T12"), None)])
def test_the_isotropic_freed_rate_is_found_only_where_it_exists(model, held, e):
    from symgran.drivers.rates import FreeDirections, _isotropic_split
    fd = FreeDirections.for_held(held, model.stress_names)
    split = _isotropic_split(fd)
    if e is None:
        assert split is None
        return
    got, N = split
    np.testing.assert_allclose(got, e, atol=1e-12)
    L = fd.E.T @ got                                        # an isotropic L of trace 1
    np.testing.assert_allclose(L, np.eye(3).ravel() / 3.0, atol=1e-12)
    assert N.shape == (len(held), len(held) - 1) and np.allclose(N.T @ got, 0.0, atol=1e-12)


def test_the_run_stops_when_no_velocity_gradient_exists_and_keeps_the_history(model, P):
    steps = [StrainStep(1.0, constant(np.zeros(9)), "hold"),
             StrainStep(1.0, constant(simple_shear_L(0.1 * G0)), "jump")]
    with pytest.raises(PathError) as err:
        run_mixed_path(model, AFTER_HOLD, steps, samples=100)
    msg = str(err.value)
    assert msg.startswith("no velocity gradient satisfies the held T11, T22, T33 in step 2 (jump) at t = 1.0")
    assert "state [0.99388" in msg and "compaction slope s+ = -0.08" in msg
    partial = err.value.partial
    assert partial.t[-1] == pytest.approx(1.0) and len(partial.t) >= 50
    T = partial.columns["T11"]
    assert np.max(np.abs(T / T[0] - 1)) < 1e-8


def test_branch_switching_without_progress_fails_loudly(model, monkeypatch):
    """A switch that cannot advance (D.I flips sign within the tolerance) stops the run instead of looping."""
    import symgran.drivers.mixed as mixed
    from symgran.examples.paper import _reversal_steps
    from tests.conftest import table5_state
    monkeypatch.setattr(mixed._Run, "_crossing", lambda self, k, step, dae, sigma, t0, x0, z0, width:
                        (t0, x0, z0))
    with pytest.raises(PathError, match="branch switching at D.I = 0 makes no progress in step 3 \\(ramp\\)"):
        run_mixed_path(model, table5_state(mirror=True), _reversal_steps(10.0, 0.75), samples=400)


def _squeeze_T22(model, P):
    """Table 5 squeezed along 1 with T22 held: one freed rate, D22, whose branch Newton stalls at a kink."""
    from tests.conftest import table5_state
    L = np.zeros(9)
    L[0] = -0.01
    return table5_state(), L


def test_one_freed_rate_is_decided_by_scanning_its_branch(model, P):
    """Newton from u = 0 stalls on the compaction branch; the half-line scan finds its root."""
    x, L = _squeeze_T22(model, P)
    sol = solve_rates(model, x, L, held=("T22",), p=P)
    assert sol.ok and sol.branches["compaction"]["valid"] and "scanned_to" in sol.branches["compaction"]
    D = L + np.diag([0.0, sol.u[0], 0.0]).ravel()
    assert -(D[0] + D[4] + D[8]) > 0                         # on the compaction branch
    _, dT = model.numpy.stress_jac(x, P)
    T22 = model.numpy.stress(x, P)[1]
    assert abs(dT[1] @ model.numpy.rhs(x, D, P)) < 1e-10 * abs(T22)     # an independent check of the root


def test_a_scan_that_misses_the_root_gives_the_wrong_verdict(model, P, monkeypatch):
    """The decision above is the scan's: a scan that missed the root would say "none" (so the first
    test's independent root check is what guards it), Newton alone finds nothing."""
    monkeypatch.setattr(rates, "_scan_half_line", lambda *a, **k: None)
    x, L = _squeeze_T22(model, P)
    sol = solve_rates(model, x, L, held=("T22",), p=P)
    assert sol.status == NO_SOLUTION and not sol.branches["compaction"]["valid"]


def test_one_freed_rate_without_a_root_is_decided_with_the_scanned_bound(model, P):
    L = simple_shear_L(0.1 * G0)
    sol = solve_rates(model, AFTER_HOLD, L, held=("p",), p=P)
    assert sol.status == NO_SOLUTION
    assert "no root with |D.I| up to" in sol.describe()


@pytest.mark.parametrize("held, rate", [(("T11", "T22", "T33"), 0.1), (("p",), 0.1), (("T11", "T22", "T33"), 0.066)],
                         ids=["normal stresses", "p", "normal stresses just past the fold"])
def test_both_engines_give_the_same_verdict(model, P, held, rate):
    """The implicit engine decides solvability as the casadi engine does, in the same words.  Just past
    the fold (s+ = -2.6e-4) its backward-Euler substeps of 5e-3 s still find a discrete solution (at
    200 substeps per output too): its verdict is its discrete problem's, which becomes the rate
    problem's at 2000 substeps per output (5e-5 s), where it fails at the first substep."""
    from symgran.drivers.implicit_engine import run_implicit_step
    step = StrainStep(1.0, constant(simple_shear_L(rate * G0)), "jump")
    substeps = 2000 if rate < 0.1 else 20
    messages = []
    for run in (lambda: run_mixed_path(model, AFTER_HOLD, [step], held=held, samples=10),
                lambda: run_implicit_step(model, AFTER_HOLD, step, P, held=held, samples=10, substeps=substeps)):
        with pytest.raises(PathError) as err:
            run()
        messages.append(str(err.value))
    head = f"no velocity gradient satisfies the held {', '.join(held)} in step 1 (jump) at t = 0.0, state ["
    assert all(m.startswith(head) for m in messages)
    assert messages[0].split("compaction slope")[1][:10] == messages[1].split("compaction slope")[1][:10]


def test_both_engines_run_the_squeeze_with_T22_held(tmp_path):
    """The path of the issue's report: both engines now find the freed rate and hold T22."""
    import csv
    from symgran.cli import main
    columns = {}
    for engine in ("casadi", "implicit"):
        path = tmp_path / f"{engine}.toml"
        path.write_text(f'engine = "{engine}"\nsamples = 200\n[initial]\nstate = "table5"\n[[step]]\n'
                        'duration = 0.5\nlabel = "squeeze"\nL11 = -0.01\nT22 = "hold"\n')
        assert main(["run", str(path), "--out", str(tmp_path), "--no-plots"]) == 0
        with open(tmp_path / f"{engine}.csv") as fh:
            rows = list(csv.DictReader(fh))
        columns[engine] = {k: np.array([float(r[k]) for r in rows]) for k in ("T22", "L22", "phi_s")}
    for c in columns.values():
        assert np.ptp(c["T22"]) < 1e-8 * abs(c["T22"][0])
    # first order in h against the DAE: the freed rate agrees to a few per cent, phi_s closely
    assert np.allclose(columns["implicit"]["phi_s"], columns["casadi"]["phi_s"], rtol=1e-4)
    assert np.allclose(columns["implicit"]["L22"][5:], columns["casadi"]["L22"][5:], rtol=5e-2)
