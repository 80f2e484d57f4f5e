"""Forward sensitivities of a strain path (drivers.sensitivity): d(columns)/d(parameters) from CVODES'
sensitivity equations on the SX graph, checked against central differences (issue 18)."""
import numpy as np
import pytest

import symgran.drivers.sensitivity as sensitivity
from symgran.drivers import StrainStep, constant, run_strain_path
from symgran.drivers.sensitivity import HeldStep, path_sensitivities
from tests.conftest import simple_shear_L, table5_state

G0 = 0.758618
WRT = ("a2", "G_s", "phi_J")
COLUMNS = ("p", "T12", "phi_s", "J_se", "I")
TIGHT = dict(samples=40, rtol=1e-12, atol=1e-14)


def _start():
    """Table 5 bulked to phi_s = 0.61 > phi_c: a2 acts, and the path stays off the kink phi_s = phi_c
    of (28), where the trajectory is not differentiable in the constants that move phi_c (phi_J)."""
    x = table5_state().copy()
    x[7] = 0.61
    return x


def _steps():
    """A shear-rate jump: the second step's sensitivities need the first's carried through."""
    return [StrainStep(0.1, constant(simple_shear_L(G0)), "fast"),
            StrainStep(0.1, constant(simple_shear_L(2 * G0)), "faster")]


def _central(model, P, name, column):
    """d(column)/d(name) by central differences, Richardson-extrapolated (O(h^4)) at h = 2e-3, 1e-3."""
    i = model.parameter_names.index(name)

    def diff(h):
        up, down = P.copy(), P.copy()
        up[i] += h
        down[i] -= h
        return (run_strain_path(model, _start(), _steps(), p=up, **TIGHT).column(column)
                - run_strain_path(model, _start(), _steps(), p=down, **TIGHT).column(column)) / (2 * h)
    h = 2e-3 * P[i]
    return (4 * diff(h / 2) - diff(h)) / 3


@pytest.fixture(scope="module")
def sens(model):
    return path_sensitivities(model, _start(), _steps(), WRT, **TIGHT)


@pytest.mark.parametrize("name", WRT)
def test_sensitivities_agree_with_central_differences(model, P, sens, name):
    j = WRT.index(name)
    grad = np.concatenate([_central(model, P, name, c) for c in COLUMNS])
    ours = np.concatenate([sens.column(c)[:, j] for c in COLUMNS])
    assert np.linalg.norm(grad) > 0
    assert np.max(np.abs(ours - grad)) <= 1e-6 * np.linalg.norm(grad), np.max(np.abs(ours - grad))
    # the trajectory itself is the strain path's (on the SX graph instead of the compiled one)
    ref = run_strain_path(model, _start(), _steps(), **TIGHT).column("T12")
    np.testing.assert_allclose(sens.trajectory.column("T12"), ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))


def test_without_the_chain_through_steps_the_check_fails(model, P, monkeypatch):
    """d x(t_j)/d x_k dropped (each step as if its start did not depend on the parameters): the
    second step's sensitivities are wrong, and the comparison above catches it."""
    real = sensitivity._directional

    def unchained(F, k):
        fn = real(F, k)
        return lambda x0, z0, p, Sx, Sp: fn(x0, z0, p, 0 * Sx, Sp)
    monkeypatch.setattr(sensitivity, "_directional", unchained)
    broken = path_sensitivities(model, _start(), _steps(), ("a2",), **TIGHT)
    grad = _central(model, P, "a2", "T12")
    assert np.max(np.abs(broken.column("T12")[:, 0] - grad)) > 1e-3 * np.linalg.norm(grad)


def test_bad_names_are_refused(model):
    with pytest.raises(ValueError, match="not parameters of 'granular'"):
        path_sensitivities(model, _start(), _steps(), ("a9",))
    sens = path_sensitivities(model, _start(), _steps()[:1], ("a2",), samples=4)
    with pytest.raises(KeyError, match="no sensitivity of column 'nope'"):
        sens.column("nope")


# --- held quantities: IDAS, its branches, and the held values' dependence on the constants ---------
HELD = ("T11", "T22", "T33")
HELD_COLUMNS = ("phi_s", "T12", "L22", "I")
HELD_RUN = dict(samples=120)


def _fig5_short():
    """Fig. 5 in short, from its steady state: -g0, rest, a ramp to +g0 (where D.I changes sign: a branch
    switch), +g0.  a2 and a4 leave the steady state as it is, so the response is smooth in them (G_s is not:
    it moves the start across the kink phi_s = phi_c of (28), and only one-sided derivatives exist)."""
    from symgran.drivers import ramp
    dt = 0.75 / G0
    return table5_state(mirror=True), [
        HeldStep(StrainStep(1.0, constant(simple_shear_L(-G0)), "-g0"), HELD),
        HeldStep(StrainStep(0.5, constant(np.zeros(9)), "0"), HELD),
        HeldStep(StrainStep(dt, ramp(np.zeros(9), simple_shear_L(G0), 1.5, dt), "ramp"), HELD),
        HeldStep(StrainStep(0.5, constant(simple_shear_L(G0)), "+g0"), HELD)]


def _bulked_held():
    """The shear-rate jump of the strain tests from the bulked start, with T11, T22, T33 held: the held
    values T(x0, G_s) move with G_s."""
    return _start(), [HeldStep(s, HELD) for s in _steps()]


def _held_central(model, P, path, name, column, rel=4e-2):
    """Richardson-extrapolated central differences at h = rel, rel/2 of the constant: the held runs'
    own noise (the freed rates are off IDAS's error test) rules out smaller steps."""
    i = model.parameter_names.index(name)
    x0, steps = path()

    def diff(h):
        up, down = P.copy(), P.copy()
        up[i] += h
        down[i] -= h
        return (path_sensitivities(model, x0, steps, (), p=up, **HELD_RUN).trajectory.column(column)
                - path_sensitivities(model, x0, steps, (), p=down, **HELD_RUN).trajectory.column(column)) / (2 * h)
    h = rel * P[i]
    return (4 * diff(h / 2) - diff(h)) / 3


CASES = {"a2": _fig5_short, "a4": _fig5_short, "G_s": _bulked_held}


@pytest.fixture(scope="module")
def held_sens(model):
    return {path.__name__: path_sensitivities(model, *path(), [n for n, p in CASES.items() if p is path], **HELD_RUN)
            for path in set(CASES.values())}


@pytest.mark.parametrize("name", list(CASES))
def test_held_sensitivities_agree_with_central_differences(model, P, held_sens, name):
    path = CASES[name]
    sens = held_sens[path.__name__]
    j = sens.wrt.index(name)
    grad = np.concatenate([_held_central(model, P, path, name, c) for c in HELD_COLUMNS])
    ours = np.concatenate([sens.column(c)[:, j] for c in HELD_COLUMNS])
    assert np.linalg.norm(grad) > 0
    assert np.linalg.norm(ours - grad) <= 2e-5 * np.linalg.norm(grad), np.linalg.norm(ours - grad) / np.linalg.norm(grad)


def test_the_peak_of_phi_s_has_the_gradient_of_central_differences(model, P, held_sens):
    """The scalar a fit of Fig. 5 uses, its peak phi_s, to 5e-6 of the gradient's norm: the held runs'
    sensitivities are as accurate as IDAS makes the freed rates, which are off its error test (run at
    rtol 1e-10, 1e-11 and 1e-12 they differ by 1e-6 of the gradient).  a2 moves the peak by only
    1.5e-10 per unit, so its difference step is 20% of it: the runs' noise in phi_s (about 1e-11) is
    then below that."""
    sens = held_sens["_fig5_short"]
    k = int(np.argmax(sens.trajectory.column("phi_s")))
    rel = {"a2": 0.2, "a4": 4e-2}
    peak = np.array([_held_central(model, P, _fig5_short, w, "phi_s", rel[w])[k] for w in sens.wrt])
    assert np.linalg.norm(sens.column("phi_s")[k] - peak) <= 5e-6 * np.linalg.norm(peak)


def test_the_held_runs_switch_branch_and_hold_their_stresses(model, held_sens):
    """Fig. 5 in short crosses D.I = 0 in its ramp; the held stresses' sensitivities are those of their
    targets: zero for a2, a4, and T(x0)/G_s for G_s (the stress is linear in G_s at a fixed state)."""
    fig5 = held_sens["_fig5_short"]
    c = -fig5.trajectory.L[:, [0, 4, 8]].sum(axis=1)
    ramp = fig5.trajectory.step_index == 2
    assert np.max(c[ramp]) > 1e-3 and np.min(c[ramp]) < -1e-3
    bulked = held_sens["_bulked_held"]
    G_s = bulked.P[model.parameter_names.index("G_s")]
    for h in HELD:
        assert np.max(np.abs(fig5.column(h))) <= 1e-8 * np.max(np.abs(fig5.trajectory.column(h)))
        np.testing.assert_allclose(bulked.column(h)[:, 0], bulked.trajectory.column(h)[0] / G_s, rtol=1e-7)


@pytest.mark.parametrize("broken", ["held values", "freed rates"])
def test_held_checks_fail_on_a_broken_derivation(model, P, monkeypatch, broken):
    """Without the held values' derivative W dT/dP, or without the freed rates' sensitivities (L taken
    as if prescribed), the comparison with central differences fails."""
    if broken == "held values":
        real = sensitivity._held_values
        monkeypatch.setattr(sensitivity, "_held_values", lambda *a: (real(*a)[0], 0 * real(*a)[1]))
        name = "G_s"
    else:
        monkeypatch.setattr(sensitivity, "_freed_L", lambda fd, dZ: np.zeros((dZ.shape[0], 9, dZ.shape[2])))
        name = "a4"
    path = CASES[name]
    broken_sens = path_sensitivities(model, *path(), (name,), **HELD_RUN)
    grad = np.concatenate([_held_central(model, P, path, name, c) for c in HELD_COLUMNS])
    ours = np.concatenate([broken_sens.column(c)[:, 0] for c in HELD_COLUMNS])
    assert np.linalg.norm(ours - grad) > 1e-3 * np.linalg.norm(grad), np.linalg.norm(ours - grad) / np.linalg.norm(grad)


# --- the block of (82): a coupling whose states set L12 --------------------------------------------
BLOCK_WRT = ("G_s", "a2")
BLOCK_COLUMNS = ("u", "udot", "T12", "L12", "phi_s")


def _block():
    from symgran.drivers.coupling import sliding_block
    return sliding_block(0.05, 0.8, G0 * 0.05)


def _block_run(model, p=None, wrt=()):
    return path_sensitivities(model, _start(), [StrainStep(0.05, constant(np.zeros(9)), "block")], wrt, p=p,
                              coupling=_block(), **TIGHT)


def _block_central(model, P, name, column):
    """Richardson central differences; a2 moves u' by only 1e-4 of itself, so its step is 4% (with
    smaller steps the runs' noise dominates): it resolves the gradient to 2e-6 of its norm."""
    i = model.parameter_names.index(name)

    def diff(h):
        up, down = P.copy(), P.copy()
        up[i] += h
        down[i] -= h
        return (_block_run(model, up).trajectory.column(column) - _block_run(model, down).trajectory.column(column)) \
            / (2 * h)
    h = BLOCK_STEP[name] * P[i]
    return (4 * diff(h / 2) - diff(h)) / 3


BLOCK_STEP = {"G_s": 2e-3, "a2": 4e-2}
BLOCK_TOLERANCE = {"G_s": 1e-6, "a2": 2e-6}


@pytest.mark.parametrize("broken", [False, True], ids=["derived", "without L's sensitivity"])
def test_block_sensitivities_agree_with_central_differences(model, P, monkeypatch, broken):
    """The block's u and u' are states of CVODES, and L12 = u'/H is set from them: its sensitivity
    L_x S enters the columns that depend on L; dropped, the comparison fails."""
    if broken:
        monkeypatch.setattr(sensitivity, "_coupled_L_sensitivity", lambda *a: np.zeros((len(a[2]), 9, a[7].shape[2])))
    sens = _block_run(model, wrt=BLOCK_WRT)
    for j, name in enumerate(BLOCK_WRT):
        grad = np.concatenate([_block_central(model, P, name, c) for c in BLOCK_COLUMNS])
        ours = np.concatenate([sens.column(c)[:, j] for c in BLOCK_COLUMNS])
        error = np.max(np.abs(ours - grad)) / np.linalg.norm(grad)
        assert (error > 1e-3) if broken else (error <= BLOCK_TOLERANCE[name]), (name, error)
