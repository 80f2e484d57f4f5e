"""Nothing silent: a run that leaves the admissible set, goes non-finite or lets an invariant drift
stops with the time, the state and the quantity, and keeps every row before (issue 16)."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from symgran.cli import main
from symgran.drivers import PathError
from symgran.drivers.strain_path import mass_of, state_violation
from symgran.paths import parse_path, run_path


def test_a_volume_prescribed_down_to_zero_stops_before_anything_is_not_finite(tmp_path, capsys):
    """J -> 0 used to exit 0 with -inf and NaN in the CSV's last row."""
    path = tmp_path / "to_zero.toml"
    path.write_text('[initial]\nphi_s = 0.6\n[[step]]\nduration = 1.0\nJ = {ramp = [1.0, 0.0]}\n')
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "step 1:" in err and "at t = " in err and "state [" in err
    assert not (tmp_path / "out" / "to_zero.csv").exists()
    with open(tmp_path / "out" / "to_zero.partial.csv") as fh:
        rows = list(csv.reader(fh))[1:]
    assert len(rows) > 100 and all(np.isfinite(float(v)) for row in rows for v in row)


def test_a_tolerance_too_loose_to_hold_the_mass_balance_stops_the_run(model):
    text = ('rtol = 1e-3\n[initial]\nphi_s = 0.6\n[[step]]\nduration = 1.0\nJ = {ramp = [1.0, 0.8]}\n')
    with pytest.raises(PathError, match=r"step 1: the mass balance rho J drifted by .* \(more than 1e-08\) "
                                        r"at t = .* s, state \["):
        run_path(parse_path(text), model=model)
    try:
        run_path(parse_path(text), model=model)
    except PathError as exc:
        x, J = exc.partial.x, exc.partial.J
        mass = x[:, 7] * J / x[:, 0]
        assert np.max(np.abs(mass / mass[0] - 1)) <= 1e-8          # every row kept holds it
    assert run_path(parse_path(text.replace("rtol = 1e-3", "rtol = 1e-10")), model=model).notes == []


@pytest.mark.parametrize("row, message", [
    ([0.99, 1, 1, 1, 0, 0, 0, 0.6, 1.0], None),
    ([np.nan, 1, 1, 1, 0, 0, 0, 0.6, 1.0], "not finite"),
    ([-0.1, 1, 1, 1, 0, 0, 0, 0.6, 1.0], "J_se must be in (0.0, inf); got -0.1"),
    ([0.99, 1, 1, 1, 0, 0, 0, -0.1, 1.0], "phi_s must be in (0.0, phi_J = 0.64); got -0.1"),
    ([0.99, 1, 1, 1, 0, 0, 0, 0.65, 1.0], "phi_s must be in (0.0, phi_J = 0.64); got 0.65"),
    ([0.99, 1, 1, 1, 2, 0, 0, 0.6, 1.0], "must be symmetric positive definite; smallest eigenvalue -1.0"),
    ([0.99, 1.1, 1, 1, 0, 0, 0, 0.6, 1.0], "|det Be_bar - 1| must be <= 1e-08; got 0.1"),
    ([0.99, 1, 1, 1, 0, 0, 0, 0.61, 1.0], "mass balance"),
])
def test_each_invariant_is_checked(model, P, row, message):
    X = np.array([[0.99, 1, 1, 1, 0, 0, 0, 0.6, 1.0], row])
    found = state_violation(model, X, mass_of(model, X[0, :8], X[0, 8], P), P)
    if message is None:
        assert found is None
    else:
        assert found[0] == 1 and message in found[1]


class _FailsAfter:
    """StrainSegments whose integration fails on any step that reaches past ``t_fail``; its rows
    are t (the time of each output) in every column, so that the recovered ones can be read off."""

    def __init__(self, t_fail):
        from symgran.drivers.strain_path import StrainSegments
        self.t_fail, self.n_x = t_fail, 10
        self.advance_keeping = StrainSegments.advance_keeping.__get__(self)

    def advance(self, state, step, t_start, n_out):
        if t_start + step.duration > self.t_fail + 1e-12:
            raise RuntimeError("CV_TOO_MUCH_WORK")
        t = t_start + step.duration * np.arange(1, n_out + 1) / n_out
        return np.tile(t[:, None], (1, self.n_x)), np.tile(t[:, None], (1, 9))


@pytest.mark.parametrize("t_fail", [0.0, 0.37, 0.5, 0.999])
def test_a_failed_step_keeps_every_output_reached_before_the_failure(t_fail):
    from symgran.drivers import StrainStep, constant
    step = StrainStep(1.0, constant(np.zeros(9)))
    X, L, exc = _FailsAfter(t_fail).advance_keeping(np.zeros(10), step, 0.0, 128)
    assert str(exc) == "CV_TOO_MUCH_WORK"
    reached = np.arange(1, 129) / 128
    expected = reached[reached <= t_fail + 1e-12]
    # halved down to 1/64 of the step: at most two of the 128 outputs before the failure are lost
    assert len(X) >= len(expected) - 2 and np.all(X[:, 0] <= t_fail + 1e-12)
    np.testing.assert_array_equal(X[:, 0], expected[:len(X)])
    assert len(L) == len(X)


def test_a_rate_that_turns_nan_fails_in_words_and_prints_nothing_raw(model, capfd):
    """An L(t) given through the Python API (not checked as a path's expressions are) that turns
    NaN at t = 1.2: CasADi used to print one "NaN detected" warning per rhs call, tens of lines;
    now the failure says what the flag means and nothing reaches stderr."""
    import casadi as ca
    from symgran.drivers import StrainStep, run_strain_path
    from symgran.paths.runner import initial_state
    P = model.parameters()
    x0 = initial_state(model, P, {"phi_s": 0.6})
    step = StrainStep(2.0, lambda t: [0, 0.1 * ca.sqrt(1.2 - t), 0, 0, 0, 0, 0, 0, 0], "root")
    with pytest.raises(PathError) as info:
        run_strain_path(model, x0, [step], samples=10)
    msg = str(info.value)
    assert "returned CV_" in msg and "the rates were not finite real numbers (NaN or inf)" in msg
    assert "Consult CVODES documentation" not in msg
    assert info.value.partial.t[-1] == pytest.approx(1.2)      # every output before t = 1.2 kept
    err = capfd.readouterr().err
    assert err == "", err


def test_sundials_flags_are_said_in_words():
    from symgran.drivers.sundials import said
    casadi_text = ('.../casadi/interfaces/sundials/cvodes_interface.cpp:403: CVode returned "CV_TOO_MUCH_WORK". '
                   'Consult CVODES documentation.\nmore')
    line = said(RuntimeError(casadi_text))
    assert line.startswith("CVode returned CV_TOO_MUCH_WORK: it took max_num_steps internal steps")
    assert said(RuntimeError(line)) == line                       # a line already said passes unchanged
    assert said(RuntimeError('IDASolve returned "IDA_CONV_FAIL". Consult')).startswith(
        "IDASolve returned IDA_CONV_FAIL: the Newton iteration")
    assert said(RuntimeError('CVode returned "CV_SOMETHING_NEW".')) == "CVode returned CV_SOMETHING_NEW"
    assert said(RuntimeError("first line\nsecond")) == "first line" and said(RuntimeError()) == "RuntimeError"


@pytest.mark.parametrize("rows", [1, 7, 100_000])
def test_the_invariants_checked_in_batches_stop_the_run_where_they_did_one_piece_at_a_time(model, monkeypatch, rows):
    """A repeat whose loose tolerance lets the mass balance drift in its second cycle: checked after
    every piece (CHECK_ROWS = 1), every 7 rows, or only at the end, the run stops with the same
    message and the same rows -- the batching changes nothing but the cost."""
    import symgran.paths.runner as runner
    text = ('rtol = 1e-6\nsamples = 60\n[initial]\nphi_s = 0.6\n[[step]]\nlabel = "cycles"\nrepeat = 6\n'
            '  [[step.step]]\n  label = "squeeze"\n  duration = 0.2\n  J = {ramp = [1.0, 0.98]}\n'
            '  [[step.step]]\n  label = "release"\n  duration = 0.2\n  J = {ramp = [0.98, 1.0]}\n')
    monkeypatch.setattr(runner, "CHECK_ROWS", 1)
    with pytest.raises(PathError) as one:
        run_path(parse_path(text), model=model)
    monkeypatch.setattr(runner, "CHECK_ROWS", rows)
    with pytest.raises(PathError) as batched:
        run_path(parse_path(text), model=model)
    assert "cycle 2: the mass balance rho J drifted" in str(one.value)
    assert str(batched.value) == str(one.value)
    a, b = one.value.partial, batched.value.partial
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.x, b.x)
    for name in ("step", "cycle", "L11"):
        np.testing.assert_array_equal(a.columns[name], b.columns[name])


def test_a_failure_past_the_point_where_until_is_met_is_integrated_once(model, monkeypatch):
    """The example's unloading meets p = 50 Pa, and the integrator fails later in the same window
    (CV_TOO_MUCH_WORK near zero pressure).  The step ends where `until` is met, from the rows kept
    before the failure: one failed call, not one per halving of the window (seven, each about 4 s),
    and the same rows."""
    from pathlib import Path

    from symgran.drivers.strain_path import StrainSegments
    advance, failed = StrainSegments.advance, []

    def counted(self, *args, **kw):
        try:
            return advance(self, *args, **kw)
        except RuntimeError:
            failed.append(args[2])              # t_start
            raise
    monkeypatch.setattr(StrainSegments, "advance", counted)
    from symgran.paths import read_path
    example = Path(__file__).parents[2] / "examples" / "paths" / "oedometric_compaction.toml"
    r = run_path(read_path(example), model=model)
    p, step = r.trajectory.columns["p"], r.trajectory.columns["step"]
    assert p[step == 2][-1] <= 50.0 < p[step == 2][-2]       # the unloading ended where until is met
    assert len(failed) == 1
