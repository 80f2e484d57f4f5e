"""A held pressure through a near-fold, and a fold located (issue 16): ``drivers.fold``."""
import numpy as np
import pytest

from symgran.drivers import PathError, StrainStep
from symgran.drivers.fold import applies, follow
from symgran.drivers.mixed import run_mixed_path
from symgran.drivers.rates import FreeDirections
from tests.examples.test_solvability import AFTER_HOLD, G0

RAMP = 1e-4       # s: the shear rate ramped from 0.01 to 0.21 g0 in this time, faster than compaction follows


def _ramp(t):
    return [0, G0 * (0.01 + 0.2 * t / RAMP), 0, 0, 0, 0, 0, 0, 0]


@pytest.mark.slow
def test_a_held_pressure_gets_through_the_near_fold_where_idas_gives_up(model, P, capfd):
    """IDAS stops near t = 1.7e-5 s on some machines (the margin s+ falls to 1e-3 of its start, the
    compaction rate reaches ~350 1/s), and then, followed in arc length, the state gets through;
    either way the run ends with p held and agrees with the implicit engine."""
    traj = run_mixed_path(model, AFTER_HOLD, [StrainStep(RAMP, _ramp, "ramp")], held=("p",), samples=50)
    assert traj.t[-1] == pytest.approx(RAMP, rel=1e-12) and len(traj.t) == 51
    p = traj.columns["p"]
    assert np.ptp(p) < 1e-9 * p[0]
    assert "linesearch" not in capfd.readouterr().err            # SUNDIALS' chatter is not printed raw
    # an independent integrator: the implicit engine (backward Euler, first order) with fine substeps
    from symgran.drivers.implicit_engine import run_implicit_step
    ref = run_implicit_step(model, AFTER_HOLD, StrainStep(RAMP, _ramp, "ramp"), P, held=("p",), samples=50,
                            substeps=400)
    dphi, dphi_ref = traj.x[:, 7] - AFTER_HOLD[7], ref.x[:, 7] - AFTER_HOLD[7]
    assert np.max(np.abs(dphi - dphi_ref)) < 2e-3 * np.max(np.abs(dphi_ref))
    assert dphi[-1] > 4e-3                                         # it compacted a lot, fast


class _Toy:
    """A stand-in model with an analytic fold: states (q, m), q held (its 'stress' is q itself).
    dq/dt = -1 + m c and dm/dt = -K c with c = -D.I: the held q needs c = 1/m, so that
    m^2 = m0^2 - 2 K t and the margin m reaches zero at t* = m0^2 / (2 K)."""

    n_x = 2
    stress_names = ("T11", "T22", "T33", "T12", "T13", "T23")

    def __init__(self, K):
        self.K = K

    def kernels(self):
        return self

    def rhs(self, x, L, P):
        c = -(L[0] + L[4] + L[8])
        return np.array([-1.0 + x[1] * max(c, 0.0), -self.K * max(c, 0.0)])

    def stress_jac(self, x, P):
        dT = np.zeros((6, 2))
        dT[:3, 0] = -1.0                # p = q
        return None, dT


@pytest.mark.parametrize("m0, K", [(0.3, 1.0), (1.0, 0.8)])
def test_a_fold_is_located_to_1e_minus_6_of_the_step(m0, K):
    toy = _Toy(K)
    fd = FreeDirections.for_held(("p",), toy.stress_names)
    assert applies(fd, 1.0) and not applies(fd, None)
    duration = 1.0
    outputs = np.linspace(0.0, duration, 101)[1:]
    out = follow(toy, None, fd, lambda t: np.zeros(9), lambda t: (0.0, 0.0), 1.0, 0.0,
                 np.array([1.0, m0, 1.0, 0.0]), outputs)
    t_star = m0 ** 2 / (2 * K)
    assert out.reason == "fold"
    assert abs(out.t_stop - t_star) < 1e-6 * duration
    assert np.all(out.t < t_star) and len(out.t) == np.sum(outputs < t_star)
    m = out.x[:, 1]
    np.testing.assert_allclose(m, np.sqrt(m0 ** 2 - 2 * K * out.t), rtol=1e-7)
    np.testing.assert_allclose(out.x[:, 0], 1.0, rtol=1e-9)       # q held


def test_without_a_fold_the_follower_reaches_the_end():
    """K < 0: compaction raises the margin, no fold; the follower reaches the last output (so the
    test above fails on a model without a fold)."""
    toy = _Toy(-1.0)
    fd = FreeDirections.for_held(("p",), toy.stress_names)
    outputs = np.linspace(0.0, 1.0, 11)[1:]
    out = follow(toy, None, fd, lambda t: np.zeros(9), lambda t: (0.0, 0.0), 1.0, 0.0,
                 np.array([1.0, 0.3, 1.0, 0.0]), outputs)
    assert out.reason == "end" and len(out.t) == 10
    np.testing.assert_allclose(out.x[:, 1], np.sqrt(0.09 + 2 * out.t), rtol=1e-7)


@pytest.mark.slow
def test_a_fold_in_a_run_is_reported_as_no_velocity_gradient(model, P, monkeypatch):
    """The run's report of the follower's fold: the verdict, the time, no IDAS failure.  IDAS is made
    to give up from t = 1.7e-5 s on, where it does on some machines (on others it gets through the
    near-fold alone), so that the run takes the follower's route wherever it runs."""
    import symgran.drivers.fold as fold
    import symgran.drivers.mixed as mixed
    integrate = mixed._Run._integrate

    def giving_up(self, dae, sigma, n, t, x, z, delta):
        if t + delta > 1.7e-5:
            raise RuntimeError('.../idas_interface.cpp: IDASolve returned "IDA_CONV_FAIL". Consult IDAS')
        return integrate(self, dae, sigma, n, t, x, z, delta)
    monkeypatch.setattr(mixed._Run, "_integrate", giving_up)
    real = fold.follow

    def folding(*args, **kw):
        out = real(*args, **kw)
        out.reason, out.t_stop = "fold", float(out.t[-1]) if len(out.t) else args[6]
        return out
    monkeypatch.setattr(fold, "follow", folding)
    with pytest.raises(PathError) as err:
        run_mixed_path(model, AFTER_HOLD, [StrainStep(RAMP, _ramp, "ramp")], held=("p",), samples=50)
    msg = str(err.value)
    assert msg.startswith("no velocity gradient satisfies the held p beyond t = ")
    assert "in step 1 (ramp)" in msg and "solvability margin) crosses zero there" in msg
    assert err.value.partial.t[-1] == pytest.approx(RAMP, rel=1e-9)


class _TwoHeld(_Toy):
    """A stand-in with two held quantities, p = q1 and T12 = q2, freeing c = -D.I and s = 2 D12:
    dq1/dt = -1 + m c, dm/dt = -K c (held q1 needs c = 1/m: it diverges at t1 = m0^2 / 2K) and
    dq2/dt = s^2 - 2 s + m2, dm2/dt = 1 (held q2 needs s = 1 - sqrt(1 - m2): the two roots merge
    at m2 = 1, t2 = 1 - m2(0), at a finite s and c).  The fold is at the earlier of t1 and t2."""

    n_x = 4

    def rhs(self, x, L, P):
        c, s = -(L[0] + L[4] + L[8]), L[1] + L[3]
        return np.array([-1.0 + x[2] * max(c, 0.0), s * s - 2 * s + x[3], -self.K * max(c, 0.0), 1.0])

    def stress_jac(self, x, P):
        dT = np.zeros((6, 4))
        dT[:3, 0] = -1.0                # p = q1
        dT[3, 1] = 1.0                  # T12 = q2
        return None, dT


@pytest.mark.parametrize("m0, K, m20, merge", [(1.0, 0.1, 0.4037, True), (0.3, 1.0, 0.4037, False)],
                         ids=["roots merge at a finite rate", "the isotropic rate diverges first"])
def test_a_fold_with_two_freed_rates_is_located(m0, K, m20, merge):
    toy = _TwoHeld(K)
    fd = FreeDirections.for_held(("p", "T12"), toy.stress_names)
    assert applies(fd, 1.0)
    t1, t2 = m0 ** 2 / (2 * K), 1.0 - m20
    t_star = min(t1, t2)
    outputs = np.linspace(0.0, 1.0, 101)[1:]
    u0 = np.array([-1.0 / m0, 1.0 - np.sqrt(1.0 - m20)])           # c = -tr(u_p I/3) = 1/m0, s = u_12
    out = follow(toy, None, fd, lambda t: np.zeros(9), lambda t: (np.zeros(2), np.zeros(2)), 1.0, 0.0,
                 np.array([1.0, 0.5, m0, m20, 1.0, 0.0]), outputs, u0=u0)
    assert out.reason == "fold" and out.merge == merge
    assert abs(out.t_stop - t_star) < 1e-6
    assert np.all(out.t < t_star) and len(out.t) == np.sum(outputs < t_star)
    np.testing.assert_allclose(out.x[:, 0], 1.0, rtol=1e-8)                 # q1 held
    np.testing.assert_allclose(out.x[:, 1], 0.5, rtol=1e-8)                 # q2 held
    np.testing.assert_allclose(out.x[:, 2], np.sqrt(m0 ** 2 - 2 * K * out.t), rtol=1e-7)
    s = out.L[:, 1] + out.L[:, 3]
    np.testing.assert_allclose(s, 1.0 - np.sqrt(1.0 - (m20 + out.t)), rtol=1e-6, atol=1e-8)


def test_two_freed_rates_without_a_fold_reach_the_end():
    """No fold within the outputs (t1 = 5, t2 = 1.5 > 1): the follower reaches the last one, so the
    test above fails on a model without a fold."""
    toy = _TwoHeld(0.1)
    fd = FreeDirections.for_held(("p", "T12"), toy.stress_names)
    outputs = np.linspace(0.0, 1.0, 11)[1:]
    out = follow(toy, None, fd, lambda t: np.zeros(9), lambda t: (np.zeros(2), np.zeros(2)), 1.0, 0.0,
                 np.array([1.0, 0.5, 1.0, -0.5, 1.0, 0.0]), outputs, u0=np.array([-1.0, 1.0 - np.sqrt(1.5)]))
    assert out.reason == "end" and len(out.t) == 10
    np.testing.assert_allclose(out.L[:, 1] + out.L[:, 3], 1.0 - np.sqrt(1.0 - (-0.5 + out.t)), rtol=1e-6, atol=1e-10)


@pytest.mark.slow
def test_held_normal_stresses_meet_a_fold_where_two_rate_solutions_merge(model, P, monkeypatch):
    """The ramp above with T11, T22, T33 held (three freed rates): IDAS stops at 2.6e-5 s; followed in
    arc length, the run ends at a fold at t* = 2.789e-5 s, at a finite compaction rate (D.I = -64 1/s),
    where two solutions of the rate problem merge.  Checked independently at the fold's state: the
    rate solve has a root 1e-6 of the step before t*, and none is found 1e-6 of the step after."""
    import symgran.drivers.fold as fold
    from symgran.drivers.rates import solve_rates
    seen = {}
    real = fold.follow

    def keep(*args, **kw):
        seen["out"] = real(*args, **kw)
        return seen["out"]
    monkeypatch.setattr(fold, "follow", keep)
    with pytest.raises(PathError) as err:
        run_mixed_path(model, AFTER_HOLD, [StrainStep(RAMP, _ramp, "ramp")], samples=50)
    out = seen["out"]
    msg = str(err.value)
    assert msg.startswith(f"no velocity gradient satisfies the held T11, T22, T33 beyond t = {out.t_stop!r} "
                          "in step 1 (ramp)"), msg
    assert "two solutions of the held condition merge there" in msg
    assert out.merge and 2.78e-5 < out.t_stop < 2.80e-5 and 50 < out.c_stop < 80
    assert err.value.partial.t[-1] < out.t_stop                        # the outputs before the fold are kept
    delta = 1e-6 * RAMP
    before = solve_rates(model, out.x_stop[:model.n_x], _ramp(out.t_stop - delta), p=P, u_guess=out.u_stop)
    after = solve_rates(model, out.x_stop[:model.n_x], _ramp(out.t_stop + delta), p=P, u_guess=out.u_stop)
    assert before.ok and before.branches["compaction"]["c"] == pytest.approx(out.c_stop, rel=0.05)
    assert not after.ok
