"""Bad command-line input exits 2 with a message that names it, before any work (issue 16)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from symgran.cli import main
from symgran.runtime.atomic import atomic_path


@pytest.mark.parametrize("argv, message", [
    (["verify", "--samples", "0"], "--samples 0: must be an integer >= 1"),
    (["calibrate", "--model", "nope"], "--model nope: no generated model 'nope'"),
    (["paper", "fig7"], "fig7: not available"),
    (["paper", "all", "--jobs", "0"], "--jobs 0: must be >= 1"),
])
def test_bad_arguments_exit_2_and_say_why(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_an_out_folder_that_is_a_file_is_refused_before_the_figures_run(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("")
    assert main(["paper", "fig2", "--out", str(target), "--no-plots"]) == 2
    assert f"--out {target}: is a file, not a folder" in capsys.readouterr().err


def test_a_closed_pipe_ends_quietly():
    """`symgran calibrate | head`: the reader is gone before anything is written; no traceback."""
    p = subprocess.Popen([sys.executable, "-m", "symgran", "calibrate"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait() == 0
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_an_interrupted_write_keeps_the_earlier_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("complete\n")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_text("half a fi")
            raise KeyboardInterrupt
    assert target.read_text() == "complete\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]
    with atomic_path(target) as tmp:
        tmp.write_text("new\n")
    assert target.read_text() == "new\n" and sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]
