"""docs/authoring-models.md runs as written: its files are assembled, its commands succeed, and the
model it builds from nothing is the shipped maxwell_neo_hookean under another name."""
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from symgran.runtime.model import Model

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "authoring-models.md"
BLOCK = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```$", re.S | re.M)


def blocks(text):
    """(language, file or None, body) of every fenced block, in order."""
    out = []
    for lang, info, body in BLOCK.findall(text):
        target = re.search(r"file=(\S+)", info)
        out.append((lang, target.group(1) if target else None, body))
    return out


def assemble(text, folder: Path):
    """Write the blocks that name a file (appended in order); return the console commands."""
    commands = []
    for lang, target, body in blocks(text):
        if target:
            path = folder / target
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "a") as fh:
                fh.write(body)
        elif lang == "console":
            commands += [line[2:] for line in body.splitlines() if line.startswith("$ ")]
    return commands


def test_the_block_reader_sees_files_and_commands(tmp_path):
    text = "```python file=a.py\nx = 1\n```\n```console\n$ echo hi\nhi\n```\n```python file=a.py\ny = 2\n```\n"
    assert assemble(text, tmp_path) == ["echo hi"]
    assert (tmp_path / "a.py").read_text() == "x = 1\ny = 2\n"


@pytest.mark.slow
def test_the_tutorial_runs_and_builds_the_shipped_model(tmp_path):
    commands = assemble(TUTORIAL.read_text(), tmp_path)
    assert [c.split()[1] for c in commands] == ["generate", "generate", "verify", "run"]
    for command in commands:
        argv = shlex.split(command)
        r = subprocess.run([sys.executable, "-m", "symgran", *argv[1:]], cwd=tmp_path, capture_output=True, text=True)
        assert r.returncode == 0, f"{command}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    csv = list((tmp_path / "out").glob("*.csv"))
    assert len(csv) == 1
    header = csv[0].read_text().splitlines()[0].split(",")
    assert header[header.index("N1"):header.index("N1") + 3] == ["N1", "D_d", "dissipation"]
    assert "J" in header and "b12" in header
    mine, shipped = Model("my_maxwell", directory=tmp_path / "gen"), Model("maxwell_neo_hookean")
    assert mine.parameter_names == shipped.parameter_names and len(mine.state_names) == len(shipped.state_names)
    rng = np.random.default_rng(0)
    X = shipped.layout.sample(rng, 200, shipped.parameters())
    L = rng.normal(size=(200, 9))
    P = shipped.parameters()
    np.testing.assert_allclose(mine.rhs(X, L, P), shipped.rhs(X, L, P), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mine.stress(X, P), shipped.stress(X, P), rtol=1e-12, atol=1e-6)
