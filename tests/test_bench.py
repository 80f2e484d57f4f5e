"""The benchmark runs (quick mode: tiny sizes, one repetition).  It asserts no times."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.mark.slow
def test_benchmark_runs_in_quick_mode(tmp_path):
    out = tmp_path / "results.json"
    r = subprocess.run([sys.executable, str(BENCH / "run.py"), "--quick", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    for heading in ("1. one material point", "2. batches", "3. implicit step", "4. end to end", "5-6. hand-written"):
        assert heading in r.stdout
    results = json.loads(out.read_text())
    assert {"machine", "evaluations", "implicit_step", "end_to_end", "comparison"} <= set(results)
    fig3 = next(row for row in results["comparison"] if row["figure"] == "fig3")
    assert fig3["symgran_error"] < 1e-6          # the accuracy claim, not a time
    (fresh,) = results["fresh_install"]
    assert fresh["compiled_at_first_run"] == []  # a fresh install compiles nothing at first use
    doc = tmp_path / "performance.md"
    doc.write_text("# Performance\n\nkept\n\n## Latest results\n\nold numbers\n")
    r = subprocess.run([sys.executable, str(BENCH / "run.py"), "--markdown", "--out", str(out), "--doc", str(doc)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    text = doc.read_text()
    assert text.startswith("# Performance\n\nkept\n") and "old numbers" not in text
    assert "| fig3 |" in text and "not measured" in text      # quick mode measures no N = 1e5


def test_the_handwritten_model_is_the_generated_one(model, P):
    """The comparator is an independent transcription of the tensor laws: it must agree with the derivation."""
    sys.path.insert(0, str(BENCH))
    try:
        import handwritten as hw
    finally:
        sys.path.remove(str(BENCH))
    rng = np.random.default_rng(3)
    differs = []
    for _ in range(20):
        x = hw.TABLE5_MIRRORED.copy()
        x[7] = rng.uniform(0.55, 0.635)
        x[0] = 1 - rng.uniform(0, 0.02)
        L = rng.normal(scale=0.3, size=(3, 3))
        f_hw, f_gen = hw.rates(x, L, hw.TABLE4), model.numpy.rhs(x, L.ravel(), P)
        np.testing.assert_allclose(f_hw, f_gen, rtol=1e-9, atol=1e-12 * np.max(np.abs(f_gen)))
        np.testing.assert_allclose(hw.stress(x, hw.TABLE4)[0][[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]],
                                   model.numpy.stress(x, P), rtol=1e-12)
        # and the comparison can fail: a3 off by 2.5 % changes phi_s_dot wherever phi_s < phi_c yields
        broken = hw.rates(x, L, dict(hw.TABLE4, a3=41.0))
        differs.append(not np.allclose(broken, f_gen, rtol=1e-9, atol=1e-12 * np.max(np.abs(f_gen))))
    assert any(differs)


def test_the_layer_benchmark_runs_in_quick_mode():
    r = subprocess.run([sys.executable, str(BENCH / "layer.py"), "--quick"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 6 and sum("us/step/cell" in line for line in lines) == 5
    assert "each stretch 1" in lines[-1]
