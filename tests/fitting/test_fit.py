"""`symgran fit`: constants fitted to curves and targets with the Jacobian from forward sensitivities;
what the data cannot determine is said (issue 18)."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from symgran.cli import main
from symgran.fitting import read_fit, run_fit
from symgran.fitting.residuals import Problem
from symgran.paths import read_path, run_path

# phi_s = 0.61 > phi_c: bulking, where a2 acts and a3 does not (<phi_c - phi_s> = 0 in (28)); J_se = 0.995,
# compressed, so that the path starts off the kink J_se = 1 of eps_v
PATH = """samples = 40
rtol = 1e-12
atol = 1e-14
[initial]
J_se = 0.995
phi_s = 0.61
[[step]]
label = "fast"
duration = 0.1
L12 = 0.758618
[[step]]
label = "faster"
duration = 0.1
L12 = 1.517236
"""
TRUE = {"a2": 75.0, "G_s": 1.3e4}


def _measure(folder, constants, noise=0.01, seed=1, name="measured.csv"):
    """The path run at ``constants``, every second output, with Gaussian noise of 1% (+1e-4 Pa)."""
    path = read_path(folder / "shear.toml")
    path.parameters = dict(constants)
    traj = run_path(path).trajectory
    rng = np.random.default_rng(seed)
    rows = ["t,p,sigma_p,T12,sigma_T12"]
    for k in range(0, len(traj.t), 2):
        p, T = float(traj.column("p")[k]), float(traj.column("T12")[k])
        sp, sT = noise * abs(p) + 1e-4, noise * abs(T) + 1e-4
        rows.append(",".join(repr(float(v)) for v in (traj.t[k], p + sp * rng.standard_normal(), sp,
                                                      T + sT * rng.standard_normal(), sT)))
    (folder / name).write_text("\n".join(rows) + "\n")
    return traj


def _fit_file(folder, parameters, start, data='csv = "measured.csv"\ncolumns = ["p", "T12"]'):
    text = (f'[[data]]\npath = "shear.toml"\n{data}\n[fit]\nparameters = {{{parameters}}}\n'
            f'start = {{{start}}}\n')
    (folder / "fit.toml").write_text(text)
    return folder / "fit.toml"


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "shear.toml").write_text(PATH)
    return tmp_path


@pytest.mark.parametrize("start", ["a2 = 40.0, G_s = 8e3", "a2 = 150.0, G_s = 3e4"])
def test_synthetic_data_give_back_their_constants_within_two_standard_errors(folder, start):
    _measure(folder, TRUE)
    fit = _fit_file(folder, "a2 = [1.0, 200.0], G_s = [1e3, 1e5]", start)
    assert main(["fit", str(fit), "--out", str(folder / "out")]) == 0
    doc = json.loads((folder / "out" / "fit.json").read_text())
    assert doc["success"] and doc["undetermined"] == []
    for name, value in TRUE.items():
        err = doc["std_errors"][name]
        assert 0 < err < 0.1 * value
        assert abs(doc["parameters"][name] - value) < 2 * err, (name, doc["parameters"][name], err)
    assert (folder / "out" / "fit_measured.png").read_bytes()[:4] == b"\x89PNG"


def test_the_recovery_check_fails_when_the_model_cannot_fit_the_data(folder):
    """Data made with G_s = 1.3e4, fitted with G_s held at the model's 1e4: a2 takes up the slack and
    misses its true value by more than two standard errors, so the test above can fail."""
    _measure(folder, TRUE)
    fit = _fit_file(folder, "a2 = [1.0, 200.0]", "a2 = 40.0")
    result = run_fit(read_fit(fit))
    assert abs(result.parameters[0] - TRUE["a2"]) > 2 * result.std_errors[0]


def test_a_constant_the_data_cannot_see_is_named_undetermined(folder, capsys):
    """a3 acts only below phi_c: on this bulking path it has no effect, its column of J is zero."""
    _measure(folder, TRUE)
    fit = _fit_file(folder, "a2 = [1.0, 200.0], G_s = [1e3, 1e5], a3 = [1.0, 200.0]", "a2 = 40.0, G_s = 8e3")
    assert main(["fit", str(fit), "--out", str(folder / "out"), "--no-plots"]) == 0
    doc = json.loads((folder / "out" / "fit.json").read_text())
    assert doc["std_errors"]["a3"] is None and doc["undetermined"] == ["a3"]
    assert doc["singular_values"][-1] == 0.0
    assert doc["std_errors"]["a2"] is not None and abs(doc["parameters"]["a2"] - 75.0) < 2 * doc["std_errors"]["a2"]
    assert "the data do not determine a3" in capsys.readouterr().out


def test_a_scalar_target_is_met(folder):
    """The peak shear stress at a2 = 70 as the only datum, a2 fitted from 30: met to 1e-8."""
    path = read_path(folder / "shear.toml")
    path.parameters = {"a2": 70.0}
    peak = float(np.max(run_path(path).trajectory.column("T12")))
    fit = _fit_file(folder, "a2 = [1.0, 200.0]", "a2 = 30.0", data=f"targets = {{T12 = {{reduce = \"max\", "
                                                                     f"value = {peak!r}}}}}")
    result = run_fit(read_fit(fit))
    assert result.success and abs(result.parameters[0] - 70.0) < 1e-6 * 70.0
    assert result.cost < 1e-16


@pytest.mark.parametrize("kind", ["strain", "held"])
def test_the_residual_jacobian_is_the_derivative_of_the_residuals(folder, kind):
    """J from the sensitivities against central differences of r, to 1e-6 of its norm (2e-5 with T22
    held: the freed rate is as accurate as IDAS makes it, off its error test)."""
    if kind == "held":
        (folder / "shear.toml").write_text(HELD)
    _measure(folder, TRUE)
    fit = read_fit(_fit_file(folder, "a2 = [1.0, 200.0], G_s = [1e3, 1e5]", "a2 = 60.0, G_s = 1e4"))
    problem = Problem(fit)
    theta = np.array([60.0, 1e4])
    r, J, _ = problem.evaluate(theta)
    for j in range(2):
        def central(rel, j=j):
            up, down = theta.copy(), theta.copy()
            up[j] += rel * theta[j]
            down[j] -= rel * theta[j]
            return (problem.evaluate(up)[0] - problem.evaluate(down)[0]) / (2 * rel * theta[j])
        fd = (4 * central(1e-3) - central(2e-3)) / 3                  # Richardson: O(h^4)
        tol = 1e-6 if kind == "strain" else 2e-5
        assert np.max(np.abs(J[:, j] - fd)) <= tol * np.linalg.norm(fd), np.max(np.abs(J[:, j] - fd))


# Fig. 6's block (examples/paths/fig6_block.toml) for 0.1 s, at looser tolerances than the figure's
BLOCK = ("samples = 100\nrtol = 1e-10\natol = 1e-12\n" +
         (Path(__file__).resolve().parents[2] / "examples" / "paths" / "fig6_block.toml").read_text()
         .replace("duration = 1.0", "duration = 0.1"))
HELD = PATH.replace('L12 = 0.758618\n', 'L12 = 0.758618\nT22 = "hold"\n', 1)
BAD = {
    "unknown key": ("[[data]]\npath = \"shear.toml\"\nspeed = 1\n", r"data 1: speed: unknown key"),
    "missing column": (None, r"column 'T11' is not in the csv"),
    "start outside": (None, r"fit.start.a2 = 500.0 is outside its bounds"),
    "bound outside the model's range": (None, r"fit.parameters.G_s: the bound -1.0: parameter G_s = -1.0 is outside"),
    "until step": (None, r"shear.toml:15: step 2 \(faster\): a step with `until` cannot be differentiated yet"),
    "time without level": ("targets = {T12 = {reduce = \"time\", value = 0.1}}",
                           r"targets.T12: reduce = \"time\" needs level"),
    "level without time": ("targets = {T12 = {reduce = \"max\", value = 0.1, level = 2.0}}",
                           r"targets.T12: level goes with reduce = \"time\""),
    "bad after": ("targets = {T12 = {reduce = \"time\", value = 0.1, level = 2.0, after = \"end\"}}",
                  r"after = 'end' goes with reduce = \"time\" and is one of start, min, max"),
    "not a parameter": (None, r"fit.parameters.a9: not a parameter of model 'granular'"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_fits_exit_2_naming_the_key(folder, capsys, case):
    _measure(folder, TRUE)
    text, message = BAD[case]
    if case == "unknown key":
        (folder / "fit.toml").write_text(text)
        fit = folder / "fit.toml"
    elif case == "missing column":
        fit = _fit_file(folder, "a2 = [1.0, 200.0]", "a2 = 40.0", data='csv = "measured.csv"\ncolumns = ["T11"]')
    elif case == "start outside":
        fit = _fit_file(folder, "a2 = [1.0, 200.0]", "a2 = 500.0")
    elif case == "bound outside the model's range":
        fit = _fit_file(folder, "G_s = [-1.0, 1e5]", "G_s = 1e4")
    elif case == "until step":
        (folder / "shear.toml").write_text(PATH.replace("L12 = 1.517236\n", "L12 = 1.517236\nuntil = {T12 = 1e9}\n"))
        fit = _fit_file(folder, "a2 = [1.0, 200.0]", "a2 = 40.0")
    elif text is not None and text.startswith("targets"):
        fit = _fit_file(folder, "a2 = [1.0, 200.0]", "a2 = 40.0", data=text)
    else:
        fit = _fit_file(folder, "a9 = [1.0, 200.0]", "a9 = 40.0")
    assert main(["fit", str(fit), "--out", str(folder / "out")]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and "Traceback" not in err, err


def test_a_held_path_gives_back_its_constants(folder):
    """The same synthetic test with T22 held (IDAS and its sensitivities): within two standard errors."""
    (folder / "shear.toml").write_text(HELD)
    _measure(folder, TRUE)
    result = run_fit(read_fit(_fit_file(folder, "a2 = [1.0, 200.0], G_s = [1e3, 1e5]", "a2 = 40.0, G_s = 8e3")))
    assert result.success and result.undetermined == []
    for name, value, err in zip(result.names, result.parameters, result.std_errors):
        assert 0 < err < 0.1 * TRUE[name] and abs(value - TRUE[name]) < 2 * err, (name, value, err)


def _time_target(level, value, after="start", column="T12"):
    return (f'targets = {{rise = {{column = "{column}", reduce = "time", level = {level!r}, after = "{after}", '
            f'value = {value!r}, normalise = "initial"}}}}' if column == "p" else
            f'targets = {{rise = {{column = "{column}", reduce = "time", level = {level!r}, after = "{after}", '
            f'value = {value!r}}}}}')


def test_a_time_target_is_met_and_has_the_derivative_of_its_interpolation(folder):
    """The time at which T12 first reaches 0.3 Pa, made at G_s = 1.3e4 and fitted from 1e4: met to 1e-8;
    its derivative (that of the linear interpolation between the outputs around it) against central
    differences."""
    path = read_path(folder / "shear.toml")
    path.parameters = {"G_s": 1.3e4}
    traj = run_path(path).trajectory
    T12 = traj.column("T12")
    level = 0.5 * float(T12[-1])
    k = int(np.flatnonzero(T12 >= level)[0])
    t_star = float(traj.t[k - 1] + (traj.t[k] - traj.t[k - 1]) * (level - T12[k - 1]) / (T12[k] - T12[k - 1]))
    fit = read_fit(_fit_file(folder, "G_s = [1e3, 1e5]", "G_s = 1e4", data=_time_target(level, t_star)))
    problem = Problem(fit)
    theta = np.array([1.1e4])
    r, J, _ = problem.evaluate(theta)
    h = 1e-4 * theta[0]
    fd = (problem.evaluate(theta + h)[0] - problem.evaluate(theta - h)[0]) / (2 * h)
    assert abs(J[0, 0] - fd[0]) <= 1e-5 * abs(fd[0]) and abs(fd[0]) > 0
    result = run_fit(fit)
    assert result.success and abs(result.parameters[0] - 1.3e4) < 1e-6 * 1.3e4
    assert result.cost < 1e-16


def test_a_level_the_path_does_not_reach_fails_in_words(folder, capsys):
    fit = _fit_file(folder, "G_s = [1e3, 1e5]", "G_s = 1e4", data=_time_target(1e9, 0.1))
    assert main(["fit", str(fit), "--out", str(folder / "out"), "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "a run of the fit failed at G_s = 10000.0 (evaluation 1): data 'shear': target 'rise': T12 does not " \
           "reach 1000000000.0 after its start" in err and "Traceback" not in err, err


def test_the_block_path_gives_back_its_stiffness(folder):
    """Fig. 6's block for 0.1 s: the block's displacement u at G_s = 1.3e4, with 1% noise, fitted for G_s
    from 1e4 (the block's states and L12 = u'/H carry their sensitivities): within two standard errors."""
    (folder / "shear.toml").write_text(BLOCK)
    path = read_path(folder / "shear.toml")
    path.parameters = {**path.parameters, "G_s": 1.3e4}
    traj = run_path(path).trajectory
    rng = np.random.default_rng(2)
    u = traj.column("u")[1::4]
    sigma = 0.01 * np.max(np.abs(u))
    rows = ["t,u,sigma_u"] + [f"{float(t)!r},{float(v + sigma * rng.standard_normal())!r},{float(sigma)!r}"
                              for t, v in zip(traj.t[1::4], u)]
    (folder / "measured.csv").write_text("\n".join(rows) + "\n")
    result = run_fit(read_fit(_fit_file(folder, "G_s = [1e3, 1e5]", "G_s = 1e4", data='csv = "measured.csv"\n'
                                                                                      'columns = ["u"]')))
    assert result.success
    assert 0 < result.std_errors[0] < 0.05 * 1.3e4 and abs(result.parameters[0] - 1.3e4) < 2 * result.std_errors[0]


def test_a_target_normalised_by_a_zero_start_fails_in_words(folder, capsys):
    """T12 starts at 0 on this path (an isotropic start): T12/T12(0) is not defined."""
    fit = _fit_file(folder, "G_s = [1e3, 1e5]", "G_s = 1e4",
                    data='targets = {T12 = {reduce = "max", value = 2.0, normalise = "initial"}}')
    assert main(["fit", str(fit), "--out", str(folder / "out"), "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "target 'T12': T12 is 0 at the path's start, so it cannot be normalised" in err and "Traceback" not in err
