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


NOBODY = 65534
# Run as root, the scenario first drops to nobody: root writes a folder whatever its mode.  It keeps one
# capability, CAP_DAC_READ_SEARCH (read any file; write none that nobody may not), across the exec, because
# the interpreter may live where nobody cannot read it (a pyenv under /root, mode 0700, as in CI).
AS_NOBODY = r"""
import ctypes, os, sys
libc = ctypes.CDLL(None, use_errno=True)
read_search = 1 << 2                                    # CAP_DAC_READ_SEARCH
libc.prctl(8, 1, 0, 0, 0)                               # PR_SET_KEEPCAPS: the permitted set outlives setuid
os.setgroups([])
os.setgid(65534)
os.setuid(65534)                                        # real, effective and saved: no way back to root
class Header(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]
class Data(ctypes.Structure):
    _fields_ = [("effective", ctypes.c_uint32), ("permitted", ctypes.c_uint32), ("inheritable", ctypes.c_uint32)]
sets = (Data * 2)(Data(read_search, read_search, read_search), Data(0, 0, 0))
if libc.capset(ctypes.byref(Header(0x20080522, 0)), sets) == 0:    # _LINUX_CAPABILITY_VERSION_3
    libc.prctl(47, 2, 2, 0, 0)                          # PR_CAP_AMBIENT_RAISE: kept across the exec
assert (os.getuid(), os.geteuid(), os.getgid()) == (65534, 65534, 65534)
os.execv(sys.executable, [sys.executable, *sys.argv[1:]])
"""


def _symgran_as_a_user(argv, home, cache):
    """``python -m symgran argv`` as a user who is not root (as nobody when this is root), with HOME and
    SYMGRAN_CACHE pointing at ``home`` and ``cache``."""
    import subprocess
    import sys
    launcher = [sys.executable, "-c", AS_NOBODY] if os.getuid() == 0 else [sys.executable]
    env = dict(os.environ, HOME=str(home), SYMGRAN_CACHE=str(cache), PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run([*launcher, "-m", "symgran", *map(str, argv)], capture_output=True, text=True, env=env,
                          cwd=home, timeout=600)


def test_an_empty_read_only_cache_computes_anyway_and_says_why_as_a_user():
    """A cache the user may not write (mode 0500, the user's own): a model in a user folder, which would
    be compiled into it, computes on the numpy kernels, said once, with no PermissionError traceback.
    Not root (root writes it anyway): as root the run is made as nobody.  The same run with the cache
    made writable compiles into it, which shows that the first one met a folder it could not write."""
    import csv
    import shutil
    import tempfile
    from pathlib import Path

    from symgran.codegen.generate import default_generated_dir
    name = "maxwell_neo_hookean"
    example = Path(__file__).resolve().parents[2] / "examples" / "paths" / f"{name}_simple_shear.toml"
    # not under pytest's tmp_path, whose folders are the invoking user's alone (0700)
    with tempfile.TemporaryDirectory(prefix="symgran_read_only_") as base:
        base = Path(base)
        os.chmod(base, 0o755)
        home, gen, cache = base / "home", base / "gen", base / "home" / "cache"
        for folder in (home, gen, cache, home / "out_read_only", home / "out_writable"):
            folder.mkdir()
        for suffix in ("_numpy.py", "_c.c", "_casadi.py"):
            shutil.copy(default_generated_dir() / f"{name}{suffix}", gen / f"{name}{suffix}")
        if os.getuid() == 0:
            for p in (home, *home.iterdir(), gen, *gen.iterdir()):
                os.chown(p, NOBODY, NOBODY)
        os.chmod(cache, 0o500)
        try:
            argv = ["run", example, "--generated", gen, "--no-plots", "--out"]
            ro = _symgran_as_a_user([*argv, home / "out_read_only"], home, cache)
            assert ro.returncode == 0, ro.stderr
            assert "Traceback" not in ro.stderr and "PermissionError" not in ro.stderr, ro.stderr
            assert ro.stderr.count(f"the compiled-library cache {cache} is not writable (set SYMGRAN_CACHE); using the "
                                   f"generated numpy kernels instead") == 1, ro.stderr
            assert list(cache.iterdir()) == []
            os.chmod(cache, 0o700)
            rw = _symgran_as_a_user([*argv, home / "out_writable"], home, cache)
            assert rw.returncode == 0 and "Traceback" not in rw.stderr, rw.stderr
            assert "not writable" not in rw.stderr, rw.stderr
            assert [p.name.startswith(f"{name}_lib_") for p in cache.iterdir()] == [True]
            if os.getuid() == 0:                        # written by nobody, not by root
                assert all(p.stat().st_uid == NOBODY for p in cache.rglob("*"))
            tables = []
            for out in ("out_read_only", "out_writable"):
                with open(home / out / f"{example.stem}.csv", newline="") as fh:
                    rows = list(csv.reader(fh))
                tables.append((rows[0], np.array(rows[1:], dtype=float)))
            (head_ro, ro_values), (head_rw, rw_values) = tables
            assert head_ro == head_rw and ro_values.shape == rw_values.shape and len(ro_values) > 1
            np.testing.assert_allclose(ro_values, rw_values, rtol=1e-9, atol=1e-9)
            # `symgran cache --clear` on the cache made read-only again: named, exit 1, no traceback
            os.chmod(cache, 0o500)
            clear = _symgran_as_a_user(["cache", "--clear"], home, cache)
            assert clear.returncode == 1, clear.stderr
            assert "Traceback" not in clear.stderr and "symgran cache: cannot remove " in clear.stderr, clear.stderr
            assert "0 of 1 entries removed (the cache must be writable to be cleared)" in clear.stderr
            os.chmod(cache, 0o700)
            clear = _symgran_as_a_user(["cache", "--clear"], home, cache)
            assert clear.returncode == 0 and "removed 1 compiled library from" in clear.stdout, clear.stderr
            assert list(cache.iterdir()) == []
        finally:
            os.chmod(cache, 0o700)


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
