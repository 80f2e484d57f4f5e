"""A command writes the same bytes on every run, whatever the cache holds (issue 14).

Each paper figure (``symgran paper all``) and each example path (``symgran run``) is run as a
process with an empty ``SYMGRAN_CACHE``, then again with the cache as the first run left it, then
twice at once; the paper's figures also with ``--jobs 1`` and ``--jobs 2``.  Every CSV must be the
same bytes in all of them.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples" / "paths").glob("*.toml"))


def _command(args, out):
    return [sys.executable, "-m", "symgran", *args, "--out", str(out), "--no-plots"]


def _run_all(commands, cache):
    """Run ``commands`` at once (each a list of arguments) with ``cache`` as SYMGRAN_CACHE."""
    env = dict(os.environ, SYMGRAN_CACHE=str(cache))
    procs = [subprocess.Popen(c, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for c in commands]
    for c, p in zip(commands, procs):
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, f"{' '.join(c)} exited {p.returncode}:\n{out}\n{err}"


def _csv_bytes(folder):
    files = sorted(Path(folder).glob("*.csv"))
    assert files, f"no CSV written in {folder}"
    return {f.name: f.read_bytes() for f in files}


def _same_bytes_in_every_run(tmp_path, command_of):
    """command_of(out) -> the command writing CSVs into out; runs: empty cache, warm, two at once."""
    cache = tmp_path / "cache"
    outs = {label: tmp_path / label for label in ("empty", "warm", "together_a", "together_b")}
    _run_all([command_of(outs["empty"])], cache)
    _run_all([command_of(outs["warm"])], cache)
    _run_all([command_of(outs[k]) for k in ("together_a", "together_b")], cache)
    reference = _csv_bytes(outs["empty"])
    for label, folder in outs.items():
        got = _csv_bytes(folder)
        assert got.keys() == reference.keys(), label
        differ = [name for name in got if got[name] != reference[name]]
        assert not differ, f"{label}: {differ} differ from the run with an empty cache"
    return reference


@pytest.mark.slow
def test_the_paper_figures_are_the_same_bytes_empty_warm_together_and_for_every_job_count(tmp_path):
    reference = _same_bytes_in_every_run(tmp_path, lambda out: _command(["paper", "all", "--jobs", "2"], out))
    assert len(reference) == 6
    one_job = tmp_path / "one_job"
    _run_all([_command(["paper", "all", "--jobs", "1"], one_job)], tmp_path / "cache")
    got = _csv_bytes(one_job)
    assert [n for n in got if got[n] != reference[n]] == []


@pytest.mark.slow
@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_each_example_path_is_the_same_bytes_empty_warm_and_together(tmp_path, path):
    _same_bytes_in_every_run(tmp_path, lambda out: _command(["run", str(path)], out))


def test_the_check_fails_on_a_command_whose_output_depends_on_the_run(tmp_path):
    """A command that writes what the cache holds (a counter kept in it) is caught."""
    script = ("import os, sys, pathlib; c = pathlib.Path(os.environ['SYMGRAN_CACHE']); c.mkdir(exist_ok=True); "
              "n = len(list(c.iterdir())); (c / str(os.getpid())).touch(); out = pathlib.Path(sys.argv[1]); "
              "out.mkdir(); (out / 'x.csv').write_text(f't,p\\n0.0,{n}\\n')")
    with pytest.raises(AssertionError, match="differ from the run with an empty cache"):
        _same_bytes_in_every_run(tmp_path, lambda out: [sys.executable, "-c", script, str(out)])
