"""A failed IDAS call loses nothing: every output reached before the failure is kept (issue 16)."""
import numpy as np
import pytest

import symgran.drivers.mixed as mixed
from symgran.drivers import PathError, StrainStep, constant
from symgran.drivers.mixed import run_mixed_path
from tests.conftest import simple_shear_L, table5_state

G0 = 0.758618
RATE = 0.01 * G0     # a solvable shear rate from the Table-5 state


def _failing_after(t_fail, n_params):
    """A stand-in for ``_Step.integrator``: the real IDAS, but any call whose interval reaches past
    ``t_fail`` raises as IDAS does, so that what the run keeps can be read off."""
    real = mixed._Step.integrator

    def integrator(self, sigma, n_out=1, calc_ic=True):
        integ = real(self, sigma, n_out, calc_ic)

        def call(x0, z0, p):
            t_a, delta = float(p[n_params]), float(p[n_params + 1])
            if t_a + delta > t_fail + 1e-12:
                raise RuntimeError("Error in Function::call for 'mixed' [IdasInterface]: IDA_CONV_FAIL")
            return integ(x0=x0, z0=z0, p=p)
        return call
    return integrator


@pytest.mark.parametrize("t_fail", [0.013, 0.5, 0.9991])
def test_a_failed_idas_call_keeps_the_outputs_before_it(model, P, monkeypatch, t_fail):
    steps = [StrainStep(1.0, constant(simple_shear_L(RATE)), "shear")]
    whole = run_mixed_path(model, table5_state(), steps, samples=1000, chunk=200)
    monkeypatch.setattr(mixed._Step, "integrator", _failing_after(t_fail, len(P)))
    # held T11, T22, T33 free an isotropic rate, so the arc-length follower would take over from the
    # failure (the test below); here what IDAS's own failure keeps is tested
    monkeypatch.setattr(mixed.fold, "applies", lambda fd, sigma: False)
    model.built_steps.clear()         # the failing stand-in must not be shared with other tests' runs
    try:
        with pytest.raises(PathError) as err:
            run_mixed_path(model, table5_state(), steps, samples=1000, chunk=200)
    finally:
        model.built_steps.clear()
    msg = str(err.value)
    assert msg.startswith("IDAS failed in step 1 (shear) on the ") and "IDA_CONV_FAIL" in msg
    part = err.value.partial
    grid = whole.t[whole.t <= t_fail + 1e-12]
    # every output before the failure (the chunk of 200 it was in, too) and the last state reached
    np.testing.assert_array_equal(part.t[:len(grid)], grid)
    assert len(part.t) == len(grid) + 1 and grid[-1] < part.t[-1] <= t_fail + 1e-12
    assert t_fail - part.t[-1] < 1e-6
    for name in ("T11", "T12", "phi_s"):
        np.testing.assert_allclose(part.columns[name][:len(grid)], whole.columns[name][:len(grid)],
                                   rtol=1e-8, atol=1e-8 * np.ptp(whole.columns[name]))
    # the last row carries the prescribed shear rate, not zero
    assert part.columns["L12"][-1] == pytest.approx(RATE, rel=1e-12)


def test_a_failure_at_the_start_keeps_the_prescribed_L_in_the_initial_row(model, P, monkeypatch):
    monkeypatch.setattr(mixed, "solve_rates", lambda *a, **k: _unsolved())
    with pytest.raises(PathError) as err:
        run_mixed_path(model, table5_state(), [StrainStep(1.0, constant(simple_shear_L(RATE)), "shear")])
    assert "did not converge" in str(err.value)
    assert err.value.partial.columns["L12"][0] == pytest.approx(RATE, rel=1e-12)


def _unsolved():
    from symgran.drivers.rates import NEWTON_FAILED, RateSolution
    return RateSolution(NEWTON_FAILED, None, float("nan"))


def _calc_ic_fails(t_from, n_params, also_without=False):
    """A stand-in for ``_Step.integrator`` whose calls starting at or after ``t_from`` fail in IDAS's
    consistent-initial-value solve, as IDACalcIC's line search does on a residual at round-off."""
    real = mixed._Step.integrator

    def integrator(self, sigma, n_out=1, calc_ic=True):
        integ = real(self, sigma, n_out, calc_ic)

        def call(x0, z0, p):
            if float(p[n_params]) >= t_from and (calc_ic or also_without):
                raise RuntimeError('.../idas_interface.cpp:560: IDACalcIC returned "IDA_LINESEARCH_FAIL". Consult')
            return integ(x0=x0, z0=z0, p=p)
        return call
    return integrator


@pytest.mark.parametrize("also_without", [False, True], ids=["retried without it", "failing without it too"])
def test_a_failed_initial_value_solve_is_retried_without_it(model, P, monkeypatch, also_without):
    """The rates given at a call's start are IDAS's own: a call whose IDACalcIC fails is made again
    without it, and the run goes on; only a failure without it too stops the run."""
    steps = [StrainStep(1.0, constant(simple_shear_L(RATE)), "shear")]
    whole = run_mixed_path(model, table5_state(), steps, samples=100, chunk=20)
    monkeypatch.setattr(mixed._Step, "integrator", _calc_ic_fails(0.3, len(P), also_without))
    monkeypatch.setattr(mixed.fold, "applies", lambda fd, sigma: False)     # IDAS alone, as above
    model.built_steps.clear()
    try:
        if also_without:
            with pytest.raises(PathError, match="IDACalcIC returned IDA_LINESEARCH_FAIL") as err:
                run_mixed_path(model, table5_state(), steps, samples=100, chunk=20)
            # calls start every 20 outputs (0.2 s): the one from 0.2 s passes, every one from 0.4 s fails
            assert err.value.partial.t[-1] == pytest.approx(0.4, abs=1e-12)
            return
        retried = run_mixed_path(model, table5_state(), steps, samples=100, chunk=20)
    finally:
        model.built_steps.clear()
    np.testing.assert_array_equal(retried.t, whole.t)
    for name in ("T11", "T12", "phi_s"):
        np.testing.assert_allclose(retried.columns[name], whole.columns[name], rtol=1e-8,
                                   atol=1e-8 * np.ptp(whole.columns[name]))


def test_sundials_times_are_reported_in_seconds():
    """IDAS integrates in tau = (t - t_a) / delta: its "At t = 0.946268 and h = 1.90293e-14" is
    t_a + 0.946268 delta and 1.90293e-14 delta, in seconds."""
    text = ("At t = 0.946268 and h = 1.90293e-14, the corrector convergence failed repeatedly or with "
            "|h| = hmin. | tout = 1 too close to t0 = 0.5")
    out = mixed._in_seconds(text, 2.6e-5, 2e-6)
    assert out.startswith(f"At t = {2.6e-5 + 0.946268 * 2e-6!r} s and h = {1.90293e-14 * 2e-6!r} s, the corrector")
    assert f"tout = {2.6e-5 + 2e-6!r} s" in out and f"t0 = {2.6e-5 + 0.5 * 2e-6!r} s" in out
    assert mixed._in_seconds("no times here", 1.0, 2.0) == "no times here"


@pytest.mark.parametrize("t_fail", [0.5, 0.9991])
def test_after_idas_fails_the_arc_length_follower_finishes_the_step(model, P, monkeypatch, t_fail):
    """With held T11, T22, T33 (an isotropic freed rate among three), an IDAS failure that is no fold
    is taken over by the follower of ``drivers.fold``, an independent integrator of the same
    condition: the step completes, and agrees with the unfailed run."""
    steps = [StrainStep(1.0, constant(simple_shear_L(RATE)), "shear")]
    whole = run_mixed_path(model, table5_state(), steps, samples=100, chunk=20)
    monkeypatch.setattr(mixed._Step, "integrator", _failing_after(t_fail, len(P)))
    model.built_steps.clear()
    try:
        followed = run_mixed_path(model, table5_state(), steps, samples=100, chunk=20)
    finally:
        model.built_steps.clear()
    np.testing.assert_array_equal(followed.t, whole.t)
    for name in ("T11", "T22", "T33", "T12", "phi_s"):
        np.testing.assert_allclose(followed.columns[name], whole.columns[name], rtol=1e-8,
                                   atol=1e-8 * max(np.ptp(whole.columns[name]), 1e-300))
