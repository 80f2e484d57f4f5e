"""Bad path files get a clear error and exit code 2, never a traceback (issue 16).

Each file in tests/data/bad_paths starts with a line ``# expect: <text>``: what the error must say.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from symgran.cli import main

BAD = sorted((Path(__file__).resolve().parents[1] / "data" / "bad_paths").glob("*.toml"))


def _expected(path):
    first = path.read_bytes().split(b"\n", 1)[0].decode()
    assert first.startswith("# expect: "), f"{path.name}: the first line must say what the error says"
    return first[len("# expect: "):]


def test_there_are_at_least_fifty_bad_inputs():
    assert len(BAD) >= 50


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_a_bad_path_file_is_named_and_exits_2(path, tmp_path, capsys):
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert _expected(path) in err
    assert str(path) in err                 # the file is named
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())    # nothing written


def test_the_python_api_raises_one_class_for_bad_input(model):
    """A bad path from Python, a bad expression, a bad state or parameter: all InvalidInputError."""
    from symgran import InvalidInputError
    from symgran.paths import Expression, Path, Step, run_path
    with pytest.raises(InvalidInputError, match="samples must be an integer"):
        run_path(Path(steps=[Step(1.0)], samples=True), model=model)
    with pytest.raises(InvalidInputError, match="divides by zero"):
        Expression("1/0")
    with pytest.raises(InvalidInputError, match="parameter C = 1.5 is outside"):
        model.parameters(C=1.5)
