"""Compiled C on demand: cached by source hash, agrees with the SX functions."""
import numpy as np

from symgran.runtime.compile import CFLAGS, compile_functions
from tests.conftest import random_states


def test_compiled_functions_agree_with_sx_and_are_cached(model, P, tmp_path, monkeypatch):
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path))
    assert "-ffast-math" not in CFLAGS
    F = model.casadi_functions()
    chosen = {k: F[k] for k in ("rhs", "rhs_jac")}
    compiled = compile_functions(chosen, model.numpy.SOURCE_HASH, model.name)
    libs = list(tmp_path.rglob("*.so"))
    assert len(libs) == 1
    stamp = libs[0].stat().st_mtime_ns
    compile_functions(chosen, model.numpy.SOURCE_HASH, model.name)  # cache hit: no rebuild
    assert libs[0].stat().st_mtime_ns == stamp
    rng = np.random.default_rng(4)
    X = random_states(rng, 20)
    L = rng.normal(size=(20, 9))
    for x, l in zip(X, L):
        np.testing.assert_allclose(np.array(compiled["rhs"](x, l, P)), np.array(F["rhs"](x, l, P)), rtol=1e-13,
                                   atol=1e-13)
        a = compiled["rhs_jac"](x, l, P)
        b = F["rhs_jac"](x, l, P)
        for u, v in zip(a, b):
            np.testing.assert_allclose(np.array(u), np.array(v), rtol=1e-12, atol=1e-12 * np.max(np.abs(v)))
    # a batch through Function.map: columns are points (transposed w.r.t. numpy)
    mapped = compiled["rhs"].map(20)
    np.testing.assert_allclose(np.array(mapped(X.T, L.T, P)).T, model.numpy.rhs(X, L, P), rtol=1e-12,
                               atol=1e-12)


def _build(text, cache):
    import ctypes
    import os

    from symgran.runtime.compile import compile_source
    os.environ["SYMGRAN_CACHE"] = cache
    lib = ctypes.CDLL(str(compile_source(text, "concurrent")))
    lib.twice.restype, lib.twice.argtypes = ctypes.c_double, [ctypes.c_double]
    return lib.twice(21.0)


def test_concurrent_builds_of_one_source_both_succeed(tmp_path):
    from concurrent.futures import ProcessPoolExecutor
    text = "double twice(double x) { return 2.0 * x; }\n" + "/* padding */\n" * 20000
    with ProcessPoolExecutor(2) as pool:
        results = list(pool.map(_build, [text] * 4, [str(tmp_path)] * 4))
    assert results == [42.0] * 4
    assert [p.name for p in tmp_path.rglob("*.c")] == ["concurrent.c"]   # no half-written or stray sources


def test_a_compile_error_names_the_source_and_the_command(tmp_path, monkeypatch):
    import pytest

    from symgran.runtime.compile import CompileError, compile_source
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path))
    with pytest.raises(CompileError, match=r"compiling .*broken\.\d+\.c failed: .* -O3 .*\n.*error"):
        compile_source("this is not C;\n", "broken")
