"""Load paths as data: the README's TOML examples run, agree with the Python drivers, and bad files are named."""
import csv
import re
import subprocess
import sys
from pathlib import Path as FsPath

import numpy as np
import pytest

from symgran.examples.paper import fig1, fig5, fig6
from symgran.paths import Constant, Hold, Path, PathSpecError, Step, parse_path, read_path, run_path

EXAMPLES = FsPath(__file__).resolve().parents[2] / "examples" / "paths"


@pytest.fixture(scope="module")
def runs(model):
    """Every example path, each on the model it names (the session's granular Model for granular)."""
    out = {}
    for f in sorted(EXAMPLES.glob("*.toml")):
        path = read_path(f)
        out[f.stem] = run_path(path, model=model if path.model == model.name else None)
    return out


def test_every_example_runs_with_the_run_checks(runs):
    assert set(runs) >= {"constant_pressure_shear", "oedometric_compaction", "drained_triaxial", "fig1_dilatation",
                         "fig3_jumps", "fig5_constant_normal_stress", "fig6_block"}
    for name, r in runs.items():
        w = r.trajectory.worst()
        assert w["min_dissipation"] >= -1e-9, name
        assert w["max_abs_det_Be_bar_minus_1"] < 1e-8, name
        assert not r.notes, (name, r.notes)


def test_constant_pressure_shear_holds_p(runs):
    p = runs["constant_pressure_shear"].trajectory.columns["p"]
    assert np.max(np.abs(p / p[0] - 1)) < 1e-8


def test_oedometric_compaction_stops_at_the_stresses_it_names(runs):
    tr = runs["oedometric_compaction"].trajectory
    c = tr.columns
    assert np.all(c["L22"] == 0) and np.all(c["L33"] == 0) and np.all(c["L12"] == 0)
    end1 = np.flatnonzero(tr.step_index == 0)[-1]
    assert 500 <= c["p"][end1] < 505                 # the first output past the target
    assert c["p"][end1 - 1] < 500
    assert 45 < c["p"][-1] <= 50
    assert c["T11"][end1] < c["T22"][end1] < 0       # axial stress larger than lateral


def test_drained_triaxial_holds_the_lateral_stresses_until_steady(runs):
    tr = runs["drained_triaxial"].trajectory
    for name in ("T22", "T33"):
        T = tr.columns[name]
        assert np.max(np.abs(T / T[0] - 1)) < 1e-8
    assert tr.t[-1] < 20.0                           # stopped by until.steady
    assert np.all(tr.columns["L11"] == -0.01)
    assert tr.columns["T11"][-1] < 1.5 * tr.columns["T22"][-1]


def test_fig1_in_toml_agrees_with_the_python_example(model, runs):
    tr = runs["fig1_dilatation"].trajectory
    ref = fig1(model, a1_values=(0.02,), samples=2000)[0.02]
    assert tr.J[-1] == pytest.approx(ref.J[-1], rel=1e-9)
    assert tr.x[:, 7].max() == pytest.approx(ref.x[:, 7].max(), rel=1e-8)
    assert tr.columns["p"].max() == pytest.approx(ref.columns["p"].max(), rel=1e-6)


def test_fig5_in_toml_agrees_with_the_python_example(model, runs):
    tr = runs["fig5_constant_normal_stress"].trajectory
    ref = fig5(model, samples=2000)["ramp"]
    assert tr.x[:, 7].max() == pytest.approx(ref.x[:, 7].max(), rel=1e-6)   # peaks sampled on different grids
    assert tr.J[-1] == pytest.approx(ref.J[-1], rel=1e-7)


def test_fig6_in_toml_agrees_with_the_python_example(model, runs):
    tr = runs["fig6_block"].trajectory
    ref = fig6(model, samples=4000)["block"]
    assert tr.columns["u"][-1] == pytest.approx(ref.columns["u"][-1], rel=1e-6)
    assert list(tr.extra_columns) == ["u", "udot", "dissipated", "step", "cycle"]


def test_a_python_path_is_the_same_as_its_toml(model):
    text = """
[initial]
state = "table5"
[[step]]
duration = 2.0
L12 = 0.758618
T22 = "hold"
"""
    a = run_path(parse_path(text), model=model).trajectory
    b = run_path(Path(steps=[Step(2.0, L={"L12": Constant(0.758618)}, held={"T22": Hold()})]), model=model).trajectory
    np.testing.assert_array_equal(a.x, b.x)


def test_a_table_with_a_jump_restarts_at_its_breakpoints(model):
    text = """
[initial]
state = "table5"
[[step]]
duration = 2.0
sample = 100
L12 = {table = [[0, 0.758618], [1, 0.758618], [1, 0.0], [2, 0.0]]}
"""
    with pytest.raises(PathSpecError, match="unknown key 'sample'"):
        parse_path(text)
    tr = run_path(parse_path(text.replace("sample = 100\n", "")), model=model).trajectory
    assert np.any(tr.t == 1.0)
    L12 = tr.columns["L12"]
    assert np.all(L12[tr.t < 1.0] == 0.758618) and np.all(L12[tr.t > 1.0] == 0.0)
    # Fig. 3: phi_s constant to 1e-10 once L = 0
    assert np.ptp(tr.x[tr.t > 1.0, 7]) < 1e-10


@pytest.mark.parametrize("text, message", [
    ("[[step]]\nduration = 1.0\nL12 = 0.1\nspeed = 3\n", r"<path>:4: step 1: unknown key 'speed'"),
    ("[[step]]\nduration = 1.0\nL22 = 0.1\nT22 = \"hold\"\n", r"<path>:3: step 1: L22 is prescribed but T22 is held"),
    ("[[step]]\nlabel = \"a\"\nL12 = 0.1\n", r"<path>:1: step 1 \(a\): needs a duration"),
    ("[[step]]\nduration = 1.0\nT22 = \"hold\"\nfree = {T11 = [[1,0,0],[0,0,0],[0,0,0]]}\n",
     r"<path>:4: step 1: a free direction is given for 'T11', which is not held"),
    ("[[step]]\nduration = 1.0\nT22 = \"hold\"\nT33 = \"hold\"\nfree = {T22 = [[0,0,0],[0,1,0],[0,0,0]]}\n",
     r"free directions are given for T22 but not for T33"),
    ("[[step]]\nduration = 1.0\nJ = {expr = \"1 + open(t)\"}\n", r"unknown function .open."),
    ("[[step]]\nduration = 1.0\nJ = {expr = \"1 + 0.1*t\"}\np = \"hold\"\n", r"J prescribes L11 = L22 = L33"),
    ("[[step]]\nduration = 1.0\nL12 = {ramp = [0]}\n", r"<path>:3: step 1: L12: ramp = \[start, end\]"),
    ("[[step]]\nduration = 1.0\nT12 = 5.0\n", r"a held quantity is \"hold\""),
    ("[[step]]\nduration = 1.0\nuntil = {speed = 1}\n", r"until.speed: unknown quantity"),
    ("colour = 1\n[[step]]\nduration = 1.0\n", r"<path>:1: unknown key 'colour'"),
    ("[initial]\nstate = \"table5\"\nphi = 0.6\n[[step]]\nduration = 1.0\n", r"<path>:3: unknown key initial.phi"),
    ("[[step]]\nduration = 1.0\nW12 = 0.1\n", r"the spin W12 is only used where T12 is held"),
    ("[[step]]\nduration = 1.0\np = \"hold\"\nT11 = \"hold\"\n", r"'p' and a normal stress cannot both be held"),
    ("model = 1\n[[step\n", r"not valid TOML"),
])
def test_bad_path_files_are_named(model, text, message):
    with pytest.raises((PathSpecError, ValueError), match=message):
        run_path(parse_path(text), model=model)


def test_unknown_parameter_and_bad_initial_state_name_the_key_and_line(model):
    with pytest.raises(PathSpecError, match=r"<path>:3: parameters.kappa: unknown parameter 'kappa'"):
        run_path(parse_path("[parameters]\nkappa_c = 0.002\nkappa = 1\n[[step]]\nduration = 1.0\n"), model=model)
    with pytest.raises(PathSpecError, match=r"parameters.a1: .*a1"):
        run_path(parse_path("[parameters]\na1 = -1\n[[step]]\nduration = 1.0\n"), model=model)
    with pytest.raises(PathSpecError, match=r"initial: state outside the admissible set: phi_s must be in"):
        run_path(parse_path("[initial]\nphi_s = 0.7\n[[step]]\nduration = 1.0\n"), model=model)


def test_a_prescribed_J_must_continue_the_path(model):
    text = "[initial]\nphi_s = 0.6\n[[step]]\nduration = 1.0\nJ = {expr = \"1.1 + 0.1*t\"}\n"
    with pytest.raises(PathSpecError, match=r"J\(t\) = 1.1 at the step start .* the path's J there is 1.0"):
        run_path(parse_path(text), model=model)


def test_cli_runs_a_path_and_reports_failures(tmp_path):
    r = subprocess.run([sys.executable, "-m", "symgran", "run", str(EXAMPLES / "constant_pressure_shear.toml"),
                        "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "constant_pressure_shear.png").read_bytes()[:4] == b"\x89PNG"
    with open(tmp_path / "constant_pressure_shear.csv") as fh:
        assert next(csv.reader(fh))[:3] == ["t", "L11", "L12"]
    bad = tmp_path / "bad.toml"
    bad.write_text("[[step]]\nduration = 1.0\nL22 = 0.1\nT22 = \"hold\"\n")
    r = subprocess.run([sys.executable, "-m", "symgran", "run", str(bad), "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and f"{bad}:3: step 1: L22 is prescribed but T22 is held" in r.stderr
    # after 1 s of holding, shearing at 0.1 g0 with the normal stresses held has no solution
    failing = tmp_path / "failing.toml"
    failing.write_text("""
[initial]
J_se = 0.993885308422459
b11 = 1.0000709036832283
b22 = 0.9999858206004228
b12 = -0.006522548102853887
phi_s = 0.6000008315326982
[[step]]
label = "hold"
duration = 1.0
T11 = "hold"
T22 = "hold"
T33 = "hold"
[[step]]
label = "shear"
duration = 1.0
L12 = 0.0758618
T11 = "hold"
T22 = "hold"
T33 = "hold"
""")
    r = subprocess.run([sys.executable, "-m", "symgran", "run", str(failing), "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 1
    # the runner names the step once, with the file's numbering; the driver's words say "this step"
    assert re.search(r"failing.toml:\d+: step 2 \(shear\): no velocity gradient satisfies the held T11, T22, T33 "
                     r"in this step at t = 1\.0", r.stderr), r.stderr
    assert "step 1 (shear)" not in r.stderr
    r_implicit = subprocess.run([sys.executable, "-m", "symgran", "run", str(failing), "--out", str(tmp_path / "imp"),
                                 "--engine", "implicit", "--no-plots"], capture_output=True, text=True)
    assert r_implicit.returncode == 1
    assert re.search(r"failing.toml:\d+: step 2 \(shear\): no velocity gradient satisfies the held T11, T22, T33 "
                     r"in this step at t = 1\.0", r_implicit.stderr), r_implicit.stderr
    assert f"to {tmp_path / 'failing.partial.csv'}" in r.stderr
    assert not (tmp_path / "failing.csv").exists()          # a failed run never writes NAME.csv
    with open(tmp_path / "failing.partial.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[-1]["t"]) == pytest.approx(1.0) and len(rows) > 100
    # an earlier complete run's CSV is kept when a later run of the same name fails
    (tmp_path / "failing.csv").write_text("complete\n")
    subprocess.run([sys.executable, "-m", "symgran", "run", str(failing), "--out", str(tmp_path)],
                   capture_output=True, text=True)
    assert (tmp_path / "failing.csv").read_text() == "complete\n"
    # --out naming a file is refused before anything runs
    r = subprocess.run([sys.executable, "-m", "symgran", "run", str(failing), "--out", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and f"--out {bad}: is a file, not a folder" in r.stderr


def test_the_implicit_engine_agrees_with_casadi_at_first_order(model):
    """Triaxial hold on both engines: the implicit error halves with the substep and is small."""
    text = """
samples = 20
[initial]
eps_v = 6.1147e-3
phi_s = 0.60
[[step]]
duration = 0.4
L11 = -0.01
T22 = "hold"
T33 = "hold"
"""
    ref = run_path(parse_path(text), model=model).trajectory
    errors = []
    for n in (2, 4):
        tr = run_path(parse_path(f"substeps = {n}\n" + text), engine="implicit", model=model).trajectory
        for name in ("T22", "T33"):
            assert np.max(np.abs(tr.columns[name] / tr.columns[name][0] - 1)) < 1e-9
        errors.append(np.max(np.abs(tr.columns["T11"] - ref.columns["T11"])) / abs(ref.columns["T11"][0]))
    assert errors[1] < 2e-3                                  # h = 5 ms, first order
    assert 1.7 < errors[0] / errors[1] < 2.3
    with pytest.raises(PathSpecError, match="engine 'rk4' is not one of casadi, implicit"):
        run_path(parse_path(text), engine="rk4", model=model)


class _Terminal:
    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_bar_only_on_a_terminal(model):
    import io
    from symgran.paths.progress import Progress
    text = "[initial]\nstate = \"table5\"\n[[step]]\nduration = 0.5\nL12 = 0.758618\n[[step]]\nduration = 0.5\n"
    term, pipe = _Terminal(), io.StringIO()
    run_path(parse_path(text), model=model, progress=Progress(1.0, stream=term))
    run_path(parse_path(text), model=model, progress=Progress(1.0, stream=pipe))
    assert "100.0 %" in term.text and "step 2" in term.text
    assert pipe.getvalue() == ""


def test_worst_reports_admissibility(runs):
    w = runs["fig3_jumps"].trajectory.worst()
    assert w["min_J_se"] > 0 and w["min_eigenvalue_Be_bar"] > 0 and 0 < w["min_phi_s"] <= w["max_phi_s"] < 0.64


def test_python_paths_are_checked_like_toml_ones(model):
    from symgran.drivers.rates import FreeDirections
    with pytest.raises(PathSpecError, match="unknown key initial.phi"):
        run_path(Path(steps=[Step(1.0)], initial={"phi": 0.6, "phi_s": 0.6}), model=model)
    with pytest.raises(ValueError, match="'p' and a normal stress cannot both be held"):
        FreeDirections.for_held(("p", "T11"), model.stress_names)
    # with explicit directions the pair is allowed
    E = [np.eye(3) / 3, np.diag([1.0, -0.5, -0.5])]
    fd = FreeDirections.for_held(("p", "T11"), model.stress_names, E)
    assert fd.E.shape == (2, 9)


def test_a_block_path_in_several_steps_keeps_its_energy_balance(model):
    """The coupling's states and the dissipated energy continue across steps (KE + H rho Sigma + H int D)."""
    text = """
[parameters]
kappa_c = 0.002
[initial]
state = "table5"
[block]
H = 0.05
rho_b = 0.8
udot0 = 0.0379309
[[step]]
duration = 0.05
[[step]]
duration = 0.05
"""
    tr = run_path(parse_path(text), model=model).trajectory
    P = model.parameters(kappa_c=0.002)
    E = 0.5 * 0.8 * tr.columns["udot"] ** 2 + 0.05 * model.numpy.energy(tr.x, P) + 0.05 * tr.columns["dissipated"]
    assert np.max(np.abs(E / E[0] - 1)) < 1e-6
    d = tr.columns["dissipated"]
    # no reset to 0 at the step boundary (a drop of about d).  In the elastic phases D is 0 to
    # round-off, and CVODES's error on the integral lets it wobble by about 1e-9 of its value
    # (2e-10 on the SX graph, 3.5e-10 on the compiled one, at rtol 1e-10)
    assert np.min(np.diff(d)) > -1e-8 * d[-1] and d[-1] > 0.1


@pytest.mark.parametrize("engine", ["casadi", "implicit"])
def test_a_held_rate_runs_on_across_a_table_breakpoint(model, engine):
    """A step split at a breakpoint of its L12 table holds T22 at its rate from the step's start: the
    later piece takes the step's held value at its start, not its own (which would double the ramp)."""
    text = """
samples = 400
[initial]
state = "table5"
[[step]]
duration = 2.0
L12 = {table = [[0, 0.758618], [1, 0.758618], [2, 0.758618]]}
T22 = {rate = -5.0}
"""
    tr = run_path(parse_path(text), engine=engine, model=model).trajectory
    assert np.any(tr.t == 1.0)
    T22 = tr.columns["T22"]
    tol = 1e-8 if engine == "casadi" else 1e-6
    np.testing.assert_allclose(T22, T22[0] - 5.0 * tr.t, rtol=0, atol=tol * abs(T22[0]))


def test_a_path_run_again_reuses_its_sub_steps_and_a_changed_step_is_new(model):
    """The runner keeps each sub-step's integrator on the path's step (a sweep runs one parsed path at
    many constants); the same run again gives the same bytes, and a step changed in place is run as
    changed, as a freshly parsed path is."""
    text = """
[initial]
state = "table5"
[[step]]
duration = 0.5
L12 = {ramp = [0.0, 0.758618]}
[[step]]
duration = 0.5
L12 = 0.758618
"""
    path = parse_path(text)
    first = run_path(path, model=model).trajectory
    assert all(step.sub_steps for step in path.steps)
    again = run_path(path, model=model).trajectory
    assert np.array_equal(first.x, again.x)
    path.steps[1].L["L12"] = path.steps[0].L["L12"]          # now a ramp too
    changed = run_path(path, model=model).trajectory
    fresh = run_path(parse_path(text.replace("L12 = 0.758618\n", "L12 = {ramp = [0.0, 0.758618]}\n")),
                     model=model).trajectory
    assert np.array_equal(changed.x, fresh.x) and not np.array_equal(changed.x, first.x)
