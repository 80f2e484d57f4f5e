"""The toolkit names no quantity of a particular model: a copy of granular with every state,
parameter, output and definition renamed goes through generate, verify and run from the command
line, and its path gives the granular numbers under the new names."""
import io
import re
import subprocess
import sys
import tokenize
from pathlib import Path

import numpy as np
import pytest

from symgran.symbolic.loader import load_model

ROOT = Path(__file__).resolve().parents[1]
PATH = '''title = "constant-pressure shear from Table 5"
model = "{model}"

[initial]
state = "table5"

[[step]]
label = "shear at constant p"
duration = 2.0
L12 = 0.758618
p = "hold"
'''


def renamed_source(text, mapping):
    """Rename every quantity in a derivation's string literals (names, conditions, bounds) and keyword
    arguments (``set_inelastic_rates(J_se=...)``), leaving the code's own variables alone."""
    pattern = re.compile(r"\b(" + "|".join(sorted(map(re.escape, mapping), key=len, reverse=True)) + r")\b")
    toks = list(tokenize.generate_tokens(io.StringIO(text).readline))
    depth = 0
    for k, tok in enumerate(toks):
        if tok.type == tokenize.OP and tok.string in "([{":
            depth += 1
        elif tok.type == tokenize.OP and tok.string in ")]}":
            depth -= 1
        if tok.type == tokenize.STRING:
            toks[k] = tok._replace(string=pattern.sub(lambda m: mapping[m.group(1)], tok.string))
        elif tok.type == tokenize.NAME and depth > 0 and tok.string in mapping and toks[k + 1].string == "=":
            toks[k] = tok._replace(string=mapping[tok.string])
    return tokenize.untokenize(toks)


def granular_names():
    spec, _ = load_model(ROOT / "derivations" / "granular.py")
    return ({q.name for q in spec.states} | {p.name for p in spec.parameters} | {q.name for q, _ in spec.outputs}
            | {d.name for d in spec.definitions} | {a for g in spec.groups for a in dict(getattr(g, "aliases", ()))})


def cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "symgran", *args], cwd=cwd, capture_output=True, text=True)


def read_csv(path):
    lines = path.read_text().splitlines()
    return lines[0].split(","), np.array([[float(v) for v in line.split(",")] for line in lines[1:]])


def test_the_renamer_renames_names_and_keywords_only():
    text = 'm.rate(J_se=J_se * 2, doc="J_se > phi_J")\nx = {"J_se_max": 1}\n'
    out = renamed_source(text, {"J_se": "v", "phi_J": "w"})
    assert out == 'm.rate(v=J_se * 2, doc="v > w")\nx = {"J_se_max": 1}\n'


@pytest.mark.slow
def test_a_renamed_copy_of_granular_generates_verifies_and_runs(tmp_path):
    mapping = {n: f"q_{n}" for n in granular_names()}
    mapping["granular"] = "renamed"
    source = renamed_source((ROOT / "derivations" / "granular.py").read_text(), mapping)
    assert "J_se" not in re.findall(r'"([^"]*)"', source)           # no state name left in a literal
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "renamed.py").write_text(source)
    for model in ("renamed", "granular"):
        (tmp_path / f"{model}.toml").write_text(PATH.format(model=model))
    steps = [("generate", "renamed", "--derivations", "models", "--out", "gen"),
             ("generate", "--check", "renamed", "--derivations", "models", "--out", "gen"),
             ("verify", "renamed", "--generated", "gen", "--samples", "20000"),
             ("run", "renamed.toml", "--generated", "gen", "--out", "out", "--no-plots"),
             ("run", "granular.toml", "--out", "out", "--no-plots")]
    for args in steps:
        r = cli(*args, cwd=tmp_path)
        assert r.returncode == 0, f"{' '.join(args)}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    names, renamed = read_csv(tmp_path / "out" / "renamed.csv")
    granular_header, granular = read_csv(tmp_path / "out" / "granular.csv")
    toolkit = {"t", "p", "J", "gamma"}            # the toolkit's own columns (p = -tr T/3) keep their names
    assert names == [n if n in toolkit else mapping.get(n, n) for n in granular_header] and "q_phi_s" in names
    scale = np.maximum(np.ptp(granular, axis=0), 1e-3 * np.max(np.abs(granular), axis=0)) + 1e-300
    assert np.max(np.abs(renamed - granular) / scale) < 1e-9
