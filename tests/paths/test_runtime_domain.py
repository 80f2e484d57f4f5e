"""An expression that is fine when read but leaves its domain while the path runs (sqrt(1 - t) past
t = 1, a J(t) that reaches 0) stops the run as a failed run -- exit 1, the rows so far in
NAME.partial.csv -- naming the expression, the step and the first time it fails (issue 16).

Before, the NaN or inf went into the integrator, which failed (or ran into the mass-balance check)
with a message that did not say which prescription was to blame.
"""
from __future__ import annotations

import csv
import math
import re

import numpy as np
import pytest

from symgran.cli import main
from symgran.drivers import PathError
from symgran.paths import ExpressionDomainError, PathSpecError, parse_path, run_path

# step 1 runs to t = 0.5 s with its own 20 outputs, so its rows do not depend on what follows
WARM_UP = '[initial]\nphi_s = 0.6\n\n[[step]]\nlabel = "warm up"\nduration = 0.5\nsamples = 20\nL12 = 0.1\n'
MESSAGE = re.compile(r"at t = (\S+) s \(gives (\S+)\)")


def _run(tmp_path, capsys, text, name="bad"):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    return path, code, err


def _rows(csv_path):
    with open(csv_path) as fh:
        return list(csv.reader(fh))


@pytest.fixture(scope="module")
def warm_up_rows(tmp_path_factory):
    """The CSV rows of the warm-up step run alone: what every partial CSV below must keep."""
    tmp = tmp_path_factory.mktemp("warm")
    (tmp / "warm.toml").write_text(WARM_UP)
    assert main(["run", str(tmp / "warm.toml"), "--out", str(tmp / "out"), "--no-plots"]) == 0
    return _rows(tmp / "out" / "warm.csv")


def _bad_step(body):
    return WARM_UP + f'\n[[step]]\nlabel = "bad"\n{body}\n'


# (key, expression, the rest of the step, the expression as a function of t: nan/inf/<= 0 where it fails)
CASES = {
    "sqrt": ("L12", "sqrt(1 - t)", "duration = 2.0\nsamples = 16", lambda t: math.sqrt(1 - t) if t <= 1 else math.nan),
    "log": ("L12", "log(t - 0.5)", "duration = 1.0\nsamples = 16",
            lambda t: math.log(t - 0.5) if t > 0.5 else -math.inf),
    "division": ("L12", "0.01/(tau - 0.5)", "duration = 1.0\nsamples = 10",
                 lambda t: 0.01 / (t - 1.0) if t != 1.0 else math.inf),
    "power": ("L12", "(1.2 - t)**0.5", "duration = 2.0\nsamples = 16",
              lambda t: (1.2 - t) ** 0.5 if t <= 1.2 else math.nan),
    "J to zero": ("J", "1 - 0.5*(t - 0.5)", "duration = 3.0\nsamples = 30", lambda t: 1 - 0.5 * (t - 0.5)),
    "held stresses": ("L11", "-0.01*sqrt(1.3 - t)", 'duration = 2.0\nsamples = 16\nT22 = "hold"\nT33 = "hold"',
                      lambda t: -0.01 * math.sqrt(1.3 - t) if t <= 1.3 else math.nan),
}


def _fails(key, value):
    return not math.isfinite(value) or (key == "J" and not value > 0)


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_an_expression_that_leaves_its_domain_is_named_and_the_run_exits_1(case, tmp_path, capsys, warm_up_rows):
    key, expression, rest, f = CASES[case]
    path, code, err = _run(tmp_path, capsys, _bad_step(f'{rest}\n{key} = {{expr = "{expression}"}}'))
    assert code == 1, err                                   # a failed run, not bad input (2)
    assert "Traceback" not in err
    line = [n for n, text in enumerate(path.read_text().splitlines(), 1) if text.startswith(f"{key} =")][-1]
    assert f"{path}:{line}: step 2 (bad): {key} = {expression!r} " in err    # the file, the key's line, the step
    assert "not a finite real number" in err or (key == "J" and "is not > 0" in err)
    t, gives = MESSAGE.search(err).groups()
    t = float(t)
    # the first time where it fails: the step's start (t = 0.5) or an output, and not the output before
    # (the step's own samples set its outputs: duration / samples apart from t = 0.5)
    duration, samples = (float(v.split("= ")[1]) for v in rest.splitlines()[:2])
    spacing = duration / samples
    assert _fails(key, f(t)) and (t == 0.5 or (t > 0.5 and not _fails(key, f(t - spacing))))
    assert float(gives) == f(t) or (math.isnan(float(gives)) and math.isnan(f(t)))
    # nothing of the failing step is integrated; every row before it is kept, exactly
    assert not (tmp_path / "out" / "bad.csv").exists()
    assert _rows(tmp_path / "out" / "bad.partial.csv") == warm_up_rows
    assert f"({len(warm_up_rows) - 1} rows, to t = 0.5 s)" in err


def test_the_same_path_inside_its_domain_runs(tmp_path, capsys):
    """sqrt(2 - t) up to t = 1 is a real number at every time: the check does not fire falsely."""
    body = 'duration = 0.5\nL12 = {expr = "0.1*sqrt(2 - t)"}'
    path, code, err = _run(tmp_path, capsys, _bad_step(body), "fine")
    assert code == 0, err
    rows = _rows(tmp_path / "out" / "fine.csv")
    header, data = rows[0], np.array(rows[1:], dtype=float)
    t, L12 = data[:, header.index("t")], data[:, header.index("L12")]
    assert t[-1] == 1.0
    # (the model's output I is inf at the zero-pressure start: a model output, not a prescription)
    assert all(np.all(np.isfinite(data[:, header.index(c)])) for c in ("t", "L12", "T12", "p", "J", "gamma"))
    late = t > 0.5
    np.testing.assert_allclose(L12[late], 0.1 * np.sqrt(2 - t[late]), rtol=1e-12)
    # and the same step run to t = 2.5 crosses t = 2, where it fails
    path, code, err = _run(tmp_path, capsys, _bad_step(body.replace("0.5", "2.0", 1)), "too_long")
    assert code == 1 and "L12 = '0.1*sqrt(2 - t)' is not a finite real number at t = " in err
    assert float(MESSAGE.search(err).group(1)) > 2.0


def test_a_step_with_until_stops_at_its_condition_before_the_bad_time(tmp_path, capsys):
    """A step with `until` runs in windows; a window holding the bad time is retried in halves, like
    any failed window, so a condition met before the expression fails still ends the step."""
    text = ('[initial]\nphi_s = 0.6\n[[step]]\nlabel = "to gamma"\nduration = 2.0\n'
            'L12 = {expr = "sqrt(0.97 - t)"}\nuntil = {gamma = 0.62}\n')
    path, code, err = _run(tmp_path, capsys, text, "until")
    assert code == 0, err
    rows = _rows(tmp_path / "out" / "until.csv")
    data = np.array(rows[1:], dtype=float)
    gamma, t = data[:, rows[0].index("gamma")], data[:, rows[0].index("t")]
    assert gamma[-1] >= 0.62 > gamma[-2] and t[-1] < 0.97
    # gamma never reaches 0.7 before t = 0.97 (its most is 2/3 0.97^1.5 = 0.637): the run fails there,
    # keeping the rows up to the bad time
    path, code, err = _run(tmp_path, capsys, text.replace("0.62", "0.7"), "until_bad")
    assert code == 1, err
    assert "step 1 (to gamma): L12 = 'sqrt(0.97 - t)' is not a finite real number at t = " in err
    t_bad = float(MESSAGE.search(err).group(1))
    t_kept = np.array(_rows(tmp_path / "out" / "until_bad.partial.csv")[1:], dtype=float)[:, 0]
    assert 0.97 < t_bad < 0.98 and 0.96 < t_kept[-1] <= 0.97


def test_a_repeat_names_the_cycle_where_the_expression_fails(tmp_path, capsys):
    text = ('[initial]\nphi_s = 0.6\n[[step]]\nlabel = "cycles"\nrepeat = 5\n  [[step.step]]\n  label = "up"\n'
            '  duration = 0.5\n  L12 = {expr = "0.1*sqrt(1.7 - t)"}\n  [[step.step]]\n  label = "down"\n'
            '  duration = 0.5\n  L12 = -0.1\n')
    path, code, err = _run(tmp_path, capsys, text, "cycles")
    assert code == 1, err
    # cycle 3's "up" starts at t = 2.0 > 1.7
    assert (f"{path}:9: step 1 (up) of step 1 (cycles), cycle 3: L12 = '0.1*sqrt(1.7 - t)' is not a finite real "
            f"number at t = 2.0 s (gives nan)") in err


def test_a_bad_value_between_two_outputs_is_named_when_the_integration_fails(tmp_path, capsys):
    """sqrt((t - 0.625)^2 - 0.005) is nan on (0.554, 0.696), between the step's outputs 0.5, 0.75 and
    1.0: the grid check passes, the integrator fails, and the failure names the expression."""
    expression = "0.01*sqrt((t - 0.625)**2 - 0.005)"
    path, code, err = _run(tmp_path, capsys, _bad_step(f'duration = 0.5\nsamples = 2\nL12 = {{expr = "{expression}"}}'))
    assert code == 1, err
    assert "Traceback" not in err
    assert f"step 2 (bad): L12 = {expression!r} is not a finite real number at t = " in err
    assert "between two outputs, where the integration failed: integration failed after t = 0.5" in err
    t = float(MESSAGE.search(err).group(1))
    assert 0.5 < t < 0.75 and (t - 0.625) ** 2 < 0.005


def test_the_python_api_raises_a_path_error_that_names_the_key(model):
    """A failed run (PathError with the history so far), not bad input (InvalidInputError)."""
    text = _bad_step('duration = 2.0\nsamples = 16\nL12 = {expr = "sqrt(1 - t)"}')
    with pytest.raises(ExpressionDomainError) as info:
        run_path(parse_path(text, "p.toml"), model=model)
    exc = info.value
    assert isinstance(exc, PathError) and not isinstance(exc, PathSpecError)
    assert exc.key == "L12" and exc.partial.t[-1] == 0.5 and np.all(exc.partial.step_index == 0)
    # the same path ending where sqrt(1 - t) is still real runs
    assert run_path(parse_path(text.replace("duration = 2.0", "duration = 0.5"), "p.toml"), model=model).notes == []


@pytest.mark.slow
def test_a_pole_between_two_outputs_is_named_when_the_integration_fails(tmp_path, capsys):
    """0.01/(t - 1.2345) is finite at every output (0.5 + k 2/7) but unbounded between 1.07 and
    1.36: CVODES runs out of steps, and the failure names the expression and where it blows up."""
    expression = "0.01/(t - 1.2345)"
    path, code, err = _run(tmp_path, capsys, _bad_step(f'duration = 2.0\nsamples = 7\nL12 = {{expr = "{expression}"}}'))
    assert code == 1, err
    assert "Traceback" not in err and "CasADi" not in err           # no raw solver warnings
    assert f"step 2 (bad): L12 = {expression!r} is unbounded near t = " in err
    assert "CV_TOO_MUCH_WORK: it took max_num_steps internal steps" in err
    t = float(re.search(r"unbounded near t = (\S+) s", err).group(1))
    assert abs(t - 1.2345) < 1e-9
    kept = np.array(_rows(tmp_path / "out" / "bad.partial.csv")[1:], dtype=float)[:, 0]
    assert kept[-1] == pytest.approx(0.5 + 2 * 2.0 / 7, abs=1e-12)   # every output before the pole


# what attribute_failure finds between t_last = 1.0 and t_next = 1.6 (no integration needed)
POLES = {
    "odd pole": ("0.01/(t - 1.2345)", 1.2345),
    "even pole": ("1/(t - 1.4321)**2", 1.4321),
    "J's rate": ("1 + 0.1/(t - 1.111)**2", 1.111),      # J stays > 0; its rate J'/(3J) is what blows up
    "tan": ("tan(pi*t)", 1.5),
}


@pytest.mark.parametrize("case", list(POLES), ids=list(POLES))
def test_a_pole_is_located_between_outputs(case):
    from symgran.paths.domain import attribute_failure
    from symgran.paths.spec import Expression
    text, t_pole = POLES[case]
    key = "J" if case == "J's rate" else "L12"
    found = attribute_failure({key: Expression(text)}, 0.0, 1.0, 1.6, {})
    assert found is not None and found[0] == key
    t = float(re.search(r"(?:unbounded near|at) t = (\S+) s", found[1]).group(1))
    assert abs(t - t_pole) < 1e-6, found


@pytest.mark.parametrize("text", ["exp(-((t - 1.2345)/1e-3)**2)", "1/((t - 1.2345)**2 + 1e-4)", "0.1*t", "1e8*t"],
                         ids=["narrow gaussian", "tall smooth peak", "ramp", "large ramp"])
def test_a_smooth_peak_is_not_called_a_pole(text):
    """The check fails on a pole and passes on a peak that is steep but bounded: the zoom settles."""
    from symgran.paths.domain import attribute_failure
    from symgran.paths.spec import Expression
    assert attribute_failure({"L12": Expression(text)}, 0.0, 1.0, 1.6, {}) is None
