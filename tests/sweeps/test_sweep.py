"""`symgran sweep`: one path over a grid of constants, the same bytes on every scheduler, failures as
rows, an interrupted sweep resumed (issue 18)."""
from __future__ import annotations

import csv

import numpy as np
import pytest

import symgran.sweeps.schedulers as schedulers
from symgran.cli import main
from symgran.paths import read_path, run_path
from symgran.sweeps import SweepSpecError, read_sweep, run_sweep

PATH = """title = "a short simple shear"
samples = 40
[initial]
phi_s = 0.6
[[step]]
label = "shear"
duration = 0.5
L12 = 0.1
"""
SWEEP = """path = "shear.toml"
[vary]
a2 = {range = [20.0, 100.0], n = 3}
phi_J = {values = [0.64, 0.59]}
[report]
max_T12 = {column = "T12", reduce = "max"}
final_phi = {column = "phi_s", reduce = "last"}
t_peak = {column = "T12", reduce = "t_at_max"}
"""


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "shear.toml").write_text(PATH)
    (tmp_path / "sweep.toml").write_text(SWEEP)
    return tmp_path


def _rows(csv_path):
    with open(csv_path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_sweep_runs_every_point_and_reports_what_each_run_gives(folder):
    """Each row is the path run on its own with the row's constants; phi_J = 0.59 < phi_s = 0.6 is a
    failed point, a row with the run's message, not a lost sweep."""
    assert main(["sweep", str(folder / "sweep.toml"), "--out", str(folder / "out"), "--scheduler", "sync"]) == 0
    rows = _rows(folder / "out" / "sweep.csv")
    assert [int(r["point"]) for r in rows] == list(range(6))
    assert [(float(r["a2"]), float(r["phi_J"])) for r in rows] == [(a, b) for a in (20.0, 60.0, 100.0)
                                                                   for b in (0.64, 0.59)]
    for r in rows:
        if float(r["phi_J"]) == 0.59:
            assert r["status"] == "failed" and r["max_T12"] == ""
            assert r["message"].startswith("shear.toml: initial: state outside the admissible set: phi_s")
            continue
        assert r["status"] == "ok" and r["message"] == ""
        path = read_path(folder / "shear.toml")
        path.parameters = {"a2": float(r["a2"]), "phi_J": float(r["phi_J"])}
        traj = run_path(path).trajectory
        assert float(r["max_T12"]) == float(np.max(traj.column("T12")))
        assert float(r["final_phi"]) == float(traj.column("phi_s")[-1])
        assert float(r["t_peak"]) == float(traj.t[np.argmax(traj.column("T12"))])
    # the constants matter: the peak shear stress grows with a2
    ok = [float(r["max_T12"]) for r in rows if r["status"] == "ok"]
    assert ok == sorted(ok) and ok[0] < ok[-1]


@pytest.mark.slow
def test_every_scheduler_writes_the_same_bytes(folder):
    """sync, a local cluster of 2 worker processes, and a scheduler started here on localhost (its
    address given as a user would give a cluster's)."""
    import distributed
    out = {}
    assert main(["sweep", str(folder / "sweep.toml"), "--out", str(folder / "sync"), "--scheduler", "sync"]) == 0
    out["sync"] = (folder / "sync" / "sweep.csv").read_bytes()
    assert main(["sweep", str(folder / "sweep.toml"), "--out", str(folder / "local"), "--workers", "2"]) == 0
    out["local"] = (folder / "local" / "sweep.csv").read_bytes()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  scheduler_port=0) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        assert main(["sweep", str(folder / "sweep.toml"), "--out", str(folder / "remote"), "--scheduler",
                     cluster.scheduler_address]) == 0
    out["address"] = (folder / "remote" / "sweep.csv").read_bytes()
    assert out["sync"] == out["local"] == out["address"]
    assert out["sync"].count(b"\n") == 7


class _Interrupted(Exception):
    pass


def test_an_interrupted_sweep_keeps_its_rows_and_resume_runs_only_the_rest(folder, monkeypatch):
    real = schedulers.evaluate
    calls = []

    def stops_after_two(task):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(task.index)
        return real(task)
    sweep = read_sweep(folder / "sweep.toml")
    out = folder / "out"
    out.mkdir()
    monkeypatch.setattr(schedulers, "evaluate", stops_after_two)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(sweep, out, scheduler="sync")
    kept = _rows(out / "sweep.csv")
    assert [int(r["point"]) for r in kept] == calls == [0, 1]           # flushed as they came
    # a row cut off mid-line (the interrupt came while it was written) is dropped on resume
    with open(out / "sweep.csv", "a") as fh:
        fh.write("2,60.0,0.64,0.19")
    calls.clear()
    monkeypatch.setattr(schedulers, "evaluate", lambda task: (calls.append(task.index), real(task))[1])
    summary = run_sweep(sweep, out, scheduler="sync", resume=True)
    assert calls == [2, 3, 4, 5] and summary.ran == 4 and summary.points == 6
    # the same bytes as a sweep run at once
    run_sweep(sweep, folder, scheduler="sync")
    assert (out / "sweep.csv").read_bytes() == (folder / "sweep.csv").read_bytes()


def test_resume_refuses_the_journal_of_another_sweep(folder):
    sweep = read_sweep(folder / "sweep.toml")
    run_sweep(sweep, folder, scheduler="sync")
    (folder / "other.toml").write_text(SWEEP.replace("n = 3", "n = 4"))
    with pytest.raises(SweepSpecError, match="point 1 was run with other constants|point 2 was run with other"):
        run_sweep(read_sweep(folder / "other.toml"), folder, scheduler="sync", resume=True)
    (folder / "renamed.toml").write_text(SWEEP.replace("max_T12", "peak_T12"))
    with pytest.raises(SweepSpecError, match="its columns are not this sweep's"):
        run_sweep(read_sweep(folder / "renamed.toml"), folder, scheduler="sync", resume=True)


BAD = {
    "unknown key": ("speed = 3\n", r"sweep.toml:1: unknown key 'speed'"),
    "no path": (SWEEP.replace('path = "shear.toml"\n', ""), r"path = \"...\" names the load path"),
    "not a parameter": (SWEEP.replace("phi_J =", "phi_JJ ="), r"sweep.toml:4: vary.phi_JJ: not a parameter of the"),
    "out of range": (SWEEP.replace("0.64, 0.59", "0.64, -0.59"), r"sweep.toml:4: vary.phi_J = -0.59: parameter"),
    "n of 1": (SWEEP.replace("n = 3", "n = 1"), r"sweep.toml:3: vary.a2: n must be an integer >= 2"),
    "boolean value": (SWEEP.replace("0.64, 0.59", "0.64, true"), r"sweep.toml:4: vary.phi_J: values: must be a"),
    "unknown column": (SWEEP.replace('column = "phi_s"', 'column = "phi_z"'),
                       r"sweep.toml:7: report.final_phi: column 'phi_z' is not one of the trajectory's"),
    "unknown reduce": (SWEEP.replace('reduce = "last"', 'reduce = "median"'),
                       r"sweep.toml:7: report.final_phi: reduce = 'median'; allowed: min, max"),
    "no report": (SWEEP[:SWEEP.index("[report]")], r"\[report\] names at least one value"),
    "missing path file": (SWEEP.replace("shear.toml", "nope.toml"), r"nope.toml: cannot read"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_sweeps_exit_2_naming_the_line_and_key(folder, capsys, case):
    text, message = BAD[case]
    (folder / "sweep.toml").write_text(text if case != "unknown key" else SWEEP.replace("path =", text + "path =", 1))
    assert main(["sweep", str(folder / "sweep.toml"), "--out", str(folder / "out"), "--scheduler", "sync"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    import re
    assert re.search(message, err), err
    assert not (folder / "out" / "sweep.csv").exists()                # nothing ran


def test_without_dask_the_local_scheduler_says_how_to_get_it(folder, capsys, monkeypatch):
    def missing():
        raise schedulers.DaskMissing("a sweep on Dask needs dask.distributed: pip install 'symgran[sweep]' (or run "
                                     "it with --scheduler sync)")
    monkeypatch.setattr(schedulers, "_distributed", missing)
    assert main(["sweep", str(folder / "sweep.toml"), "--out", str(folder / "out")]) == 2
    err = capsys.readouterr().err
    assert "pip install 'symgran[sweep]'" in err and "Traceback" not in err
    assert not (folder / "out" / "sweep.csv").exists()                # said before anything is written
    # sync needs no Dask
    assert main(["sweep", str(folder / "sweep.toml"), "--out", str(folder / "out"), "--scheduler", "sync"]) == 0


SOBOL = """path = "shear.toml"
[sample]
method = "sobol"
n = 8
seed = 1
bounds = {a2 = [20.0, 100.0], a4 = [100.0, 1000.0]}
[report]
max_T12 = {column = "T12", reduce = "max"}
"""


def test_a_sobol_design_gives_the_indices_of_each_reported_value(folder):
    """Constant-volume shear: a4 acts only through <-D.I> (28), which is 0, so its indices are exactly
    0, and a2 carries the variance (first order ~1 at n = 8).  The same check with G_s, which does
    act, in place of a4 gives G_s an index: the check can fail."""
    (folder / "sobol.toml").write_text(SOBOL)
    assert main(["sweep", str(folder / "sobol.toml"), "--out", str(folder / "out"), "--scheduler", "sync"]) == 0
    import json
    doc = json.loads((folder / "out" / "sobol.json").read_text())
    idx = doc["indices"]["max_T12"]
    assert doc["points"] == 32 and len(_rows(folder / "out" / "sweep.csv")) == 32
    assert idx["first_order"]["a4"] == 0.0 and idx["total_order"]["a4"] == 0.0
    assert idx["first_order"]["a2"] > 0.85 and idx["total_order"]["a2"] > 0.85
    assert (folder / "out" / "sobol.png").read_bytes()[:4] == b"\x89PNG"
    # the design: A and B, then AB_i = A with B's column i
    sweep = read_sweep(folder / "sobol.toml")
    P = np.array([[p["a2"], p["a4"]] for p in sweep.points()])
    A, B = P[:8], P[8:16]
    np.testing.assert_array_equal(P[16:24], np.column_stack([B[:, 0], A[:, 1]]))
    np.testing.assert_array_equal(P[24:32], np.column_stack([A[:, 0], B[:, 1]]))
    assert np.all((P[:, 0] >= 20) & (P[:, 0] <= 100)) and len(np.unique(P[:16, 0])) == 16
    (folder / "active.toml").write_text(SOBOL.replace("a4 = [100.0, 1000.0]", "G_s = [1e4, 4e4]"))
    assert main(["sweep", str(folder / "active.toml"), "--out", str(folder / "active"), "--scheduler", "sync",
                 "--no-plots"]) == 0
    active = json.loads((folder / "active" / "sobol.json").read_text())["indices"]["max_T12"]
    assert active["total_order"]["G_s"] > 0.05


def test_a_sobol_design_with_a_failed_point_has_no_indices_and_exits_1(folder, capsys):
    (folder / "sobol.toml").write_text(SOBOL.replace("a4 = [100.0, 1000.0]", "phi_J = [0.59, 0.64]"))
    assert main(["sweep", str(folder / "sobol.toml"), "--out", str(folder / "out"), "--scheduler", "sync"]) == 1
    err = capsys.readouterr().err
    assert "points failed" in err and "Sobol' indices need every point" in err
    assert not (folder / "out" / "sobol.json").exists() and (folder / "out" / "sweep.csv").exists()


SAMPLE_BAD = {
    "n not a power of 2": (SOBOL.replace("n = 8", "n = 6"), r"sweep.toml:4: sample.n must be a power of 2"),
    "low >= high": (SOBOL.replace("[20.0, 100.0]", "[100.0, 20.0]"), r"sample.bounds.a2: low < high"),
    "method": (SOBOL.replace('"sobol"', '"lhs"'), r"sweep.toml:3: sample.method = 'lhs'; allowed: 'sobol'"),
    "both designs": (SOBOL + '[vary]\na2 = {values = [1.0]}\n', r"either \[vary\] \(a grid\) or \[sample\]"),
}


@pytest.mark.parametrize("case", list(SAMPLE_BAD), ids=list(SAMPLE_BAD))
def test_bad_sobol_designs_exit_2(folder, capsys, case):
    text, message = SAMPLE_BAD[case]
    (folder / "sweep.toml").write_text(text)
    assert main(["sweep", str(folder / "sweep.toml"), "--out", str(folder / "out"), "--scheduler", "sync"]) == 2
    import re
    err = capsys.readouterr().err
    assert re.search(message, err) and "Traceback" not in err, err
