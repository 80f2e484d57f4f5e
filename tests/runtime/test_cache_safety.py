"""The compiled-library cache cannot crash the interpreter or be poisoned (issue 16)."""
from __future__ import annotations

import ctypes
import os

import numpy as np
import pytest

from symgran.runtime import Model
from symgran.runtime.compile import CompileError, compile_source, load_library

SOURCE_A = "double sg_value(void) { return 1.0; }\n"
SOURCE_B = "double sg_value(void) { return 2.0; }\n"


def _value(path):
    lib = ctypes.CDLL(str(path))
    lib.sg_value.restype = ctypes.c_double
    return lib.sg_value()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    root = tmp_path / "cache"
    monkeypatch.setenv("SYMGRAN_CACHE", str(root))
    return root


def test_a_truncated_library_is_said_and_built_again_never_loaded(cache):
    lib = compile_source(SOURCE_A, "truncated")
    data = lib.read_bytes()
    lib.write_bytes(data[:len(data) // 2])          # loading this would crash the process (SIGBUS)
    with pytest.warns(RuntimeWarning, match="is damaged .* building it again"):
        again = compile_source(SOURCE_A, "truncated")
    assert again == lib and again.read_bytes() == data and _value(again) == 1.0


def test_a_library_planted_under_the_expected_name_is_not_loaded(cache):
    a, b = compile_source(SOURCE_A, "planted"), compile_source(SOURCE_B, "other")
    a.write_bytes(b.read_bytes())                   # another valid library, where A's should be
    with pytest.warns(RuntimeWarning, match="is damaged"):
        path = compile_source(SOURCE_A, "planted")
    assert _value(path) == 1.0


def test_a_cache_others_may_write_or_own_is_refused_and_the_kernels_fall_back(cache):
    cache.mkdir(mode=0o700)
    os.chmod(cache, 0o777)
    with pytest.raises(CompileError, match="may be written by others .mode 777."):
        compile_source(SOURCE_A, "open")
    os.chmod(cache, 0o700)
    if hasattr(os, "chown") and os.getuid() == 0:    # as root, give the folder to another user
        os.chown(cache, 65534, 65534)
        with pytest.raises(CompileError, match="belongs to another user"):
            compile_source(SOURCE_A, "owned")
        os.chown(cache, 0, 0)


def test_a_cache_path_that_is_a_file_is_named(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("SYMGRAN_CACHE", str(blocker / "cache"))
    with pytest.raises(CompileError, match="cannot be created.*set SYMGRAN_CACHE"):
        compile_source(SOURCE_A, "blocked")


def test_a_failed_compile_leaves_nothing_behind(cache, monkeypatch):
    monkeypatch.setenv("CC", "false")
    with pytest.raises(CompileError, match="compiling .* failed"):
        compile_source(SOURCE_A, "failing")
    assert [p for p in cache.rglob("*")] == []


def test_unsafe_floating_point_flags_are_refused(cache, monkeypatch):
    monkeypatch.setenv("CC", "cc -ffast-math")
    with pytest.raises(CompileError, match="-ffast-math, which breaks the IEEE"):
        compile_source(SOURCE_A, "fast")


def test_a_garbage_file_is_named_with_the_way_out(tmp_path):
    junk = tmp_path / "junk.so"
    junk.write_bytes(b"not a library")
    with pytest.raises(CompileError, match="cannot load .*junk.so.*symgran cache --clear"):
        load_library(junk)


def test_a_damaged_cached_model_library_is_rebuilt_and_computes(cache, tmp_path):
    """A user-folder model's library, built by another process and then truncated: this process
    says so, builds it again, and its kernels agree with the numpy module's."""
    import shutil
    import subprocess
    import sys
    from symgran.codegen.generate import default_generated_dir
    folder = tmp_path / "gen"
    folder.mkdir()
    for suffix in ("_numpy.py", "_c.c"):
        shutil.copy(default_generated_dir() / f"granular{suffix}", folder / f"granular{suffix}")
    built = subprocess.run([sys.executable, "-c", "from symgran.runtime import Model; "
                            f"print(Model('granular', directory={str(folder)!r}).c_library().path)"],
                           capture_output=True, text=True, check=True, env=dict(os.environ, SYMGRAN_CACHE=str(cache)))
    path = built.stdout.strip().splitlines()[-1]
    with open(path, "r+b") as fh:                   # damaged in place, as a crash during a copy would
        fh.truncate(1000)
    m = Model("granular", directory=folder)
    with pytest.warns(RuntimeWarning, match="is damaged"):
        lib = m.c_library()
    x, L, P = np.tile([0.994, 1, 1, 1, 0, 0, 0, 0.6], (2, 1)), np.tile(np.eye(3).ravel() * 0.01, (2, 1)), m.parameters()
    np.testing.assert_allclose(lib.rhs(x, L, P), m.numpy.rhs(x, L, P), rtol=1e-12, atol=1e-300)
