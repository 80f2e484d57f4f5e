"""The libraries built at install are loaded only when their bytes match the record the package build
wrote beside them (issue 16): a missing record, or a truncated or replaced library, is said once,
naming the file and the way out, and the library is compiled into the cache instead; never loaded.

Each damaged library is loaded in a subprocess: were the check wrong, dlopen of a truncated library
may crash the interpreter (SIGBUS), and pytest with it."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from symgran.codegen.generate import default_generated_dir
from symgran.native import sources
from symgran.native.sources import CSV_STEM, installed_library, model_library_stem, record_mismatch, record_path

MODEL = "maxwell_neo_hookean"       # the smallest shipped model: the quickest to compile into the cache
SHIPPED = sorted(p.name[:-len("_c.c")] for p in default_generated_dir().glob("*_c.c"))

# a user folder holding a copy of the model and of the library the build put beside it: the loader looks
# there (c_library: beside the model's C file), loads, and says what it loaded and what it warned
MODEL_CHILD = r"""
import json, sys, warnings
import numpy as np
from symgran.runtime import Model
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    m = Model(sys.argv[1], directory=sys.argv[2])
    kernels = m.kernels()
x = np.array([[0.99, 1.1, 1 / 1.1, 1.0, 0.0, 0.0, 0.0], [1.02, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]])
L = np.array([[0.01, 0.3, 0, 0, -0.02, 0, 0, 0, 0.01], [-0.01] + [0] * 7 + [0.02]])
P = m.parameters()
print(json.dumps({"warnings": [f"{w.category.__name__}: {w.message}" for w in caught],
                  "kind": type(kernels).__name__, "path": str(getattr(kernels, "path", "")),
                  "rhs": kernels.rhs(x, L, P).tolist(), "numpy_rhs": m.numpy.rhs(x, L, P).tolist()}))
"""

# the CSV formatter's loader pointed at a folder holding a copy of the one built at install
CSV_CHILD = r"""
import json, sys, warnings
from pathlib import Path
from symgran.native import sources
real = sources.installed_library
sources.installed_library = lambda folder, stem: real(Path(sys.argv[1]), stem)
from symgran.runtime import fast_csv
values = [0.1, 1 / 3, 1e300, 5e-324, -0.0, 2.0 ** 63, 123.456, float("inf"), float("nan")]
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    got = fast_csv.repr_many(values)
    lib = fast_csv._library()
print(json.dumps({"warnings": [f"{w.category.__name__}: {w.message}" for w in caught],
                  "path": None if lib is None else lib._name, "got": got, "repr": [repr(v) for v in values]}))
"""


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One cache for the module: the model's library is compiled into it once, then found there."""
    return tmp_path_factory.mktemp("integrity_cache")


def _child(script, *args, cache, **env):
    res = subprocess.run([sys.executable, "-c", script, *map(str, args)], capture_output=True, text=True,
                         env=dict(os.environ, SYMGRAN_CACHE=str(cache), **env))
    assert res.returncode == 0, res.stderr      # a crash (SIGBUS: -7) or a traceback
    return json.loads(res.stdout.strip().splitlines()[-1])


def _installed_copy(stem, source_folder, folder, files=()):
    """A copy, in ``folder``, of the library ``_<stem>`` built at install and of its record (and ``files``)."""
    folder.mkdir()
    lib = installed_library(source_folder, stem)
    assert lib is not None, f"no library _{stem} was built at install; run `pip install -e .`"
    for f in (lib, record_path(lib), *files):
        shutil.copy(f, folder / f.name)
    return folder / lib.name


def _model_copy(tmp_path):
    gen = default_generated_dir()
    return _installed_copy(model_library_stem(MODEL), gen, tmp_path / "gen",
                           [gen / f"{MODEL}_numpy.py", gen / f"{MODEL}_c.c"])


def _truncate(lib):
    data = lib.read_bytes()
    with open(lib, "r+b") as fh:                # damaged in place, as a copy cut short would leave it
        fh.truncate(len(data) // 2)


def _replace(lib):
    """Another valid library, where this one should be (the granular model's, built at install)."""
    lib.write_bytes(installed_library(default_generated_dir(), model_library_stem("granular")).read_bytes())


def _unrecord(lib):
    record_path(lib).unlink()                   # as an install made before the records were written


DAMAGES = {"truncated": (_truncate, "does not match its integrity record"),
           "replaced": (_replace, "does not match its integrity record"),
           "without its record": (_unrecord, "has no integrity record")}


@pytest.mark.parametrize("stem, folder", [(model_library_stem(m), default_generated_dir()) for m in SHIPPED]
                         + [(CSV_STEM, sources.HERE)], ids=[*SHIPPED, CSV_STEM])
def test_every_library_built_at_install_carries_the_record_of_its_bytes(stem, folder, tmp_path):
    lib = installed_library(folder, stem)
    assert lib is not None, f"no library _{stem} was built at install; run `pip install -e .`"
    assert record_mismatch(lib) is None
    copy = _installed_copy(stem, folder, tmp_path / "copy")     # and the check fails on damaged bytes
    _truncate(copy)
    assert "does not match its integrity record" in record_mismatch(copy)


def test_an_intact_installed_model_library_loads_without_a_word(tmp_path, cache):
    lib = _model_copy(tmp_path)
    out = _child(MODEL_CHILD, MODEL, lib.parent, cache=cache)
    assert out["warnings"] == [] and out["kind"] == "CLibrary"
    assert Path(out["path"]).resolve() == lib.resolve()            # the copy, not a library from the cache
    np.testing.assert_allclose(out["rhs"], out["numpy_rhs"], rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("damage", DAMAGES)
def test_a_damaged_installed_model_library_is_said_and_compiled_into_the_cache(tmp_path, cache, damage):
    lib = _model_copy(tmp_path)
    harm, why = DAMAGES[damage]
    harm(lib)
    out = _child(MODEL_CHILD, MODEL, lib.parent, cache=cache)
    assert len(out["warnings"]) == 1, out["warnings"]
    message = out["warnings"][0]
    assert message.startswith(f"RuntimeWarning: symgran: {lib} {why}") and "is not loaded" in message
    assert f"compiling {MODEL}_c.c into the cache" in message and "`pip install -e .`" in message
    assert out["kind"] == "CLibrary" and Path(out["path"]).is_relative_to(cache)
    np.testing.assert_allclose(out["rhs"], out["numpy_rhs"], rtol=1e-12, atol=1e-300)


def test_an_intact_installed_csv_formatter_loads_without_a_word(tmp_path, cache):
    lib = _installed_copy(CSV_STEM, sources.HERE, tmp_path / "native")
    out = _child(CSV_CHILD, lib.parent, cache=cache)
    assert out["warnings"] == [] and Path(out["path"]).resolve() == lib.resolve()
    assert out["got"] == out["repr"]


@pytest.mark.parametrize("damage", DAMAGES)
def test_a_damaged_installed_csv_formatter_is_said_and_compiled_into_the_cache(tmp_path, cache, damage):
    lib = _installed_copy(CSV_STEM, sources.HERE, tmp_path / "native")
    harm, why = DAMAGES[damage]
    harm(lib)
    out = _child(CSV_CHILD, lib.parent, cache=cache)
    assert len(out["warnings"]) == 1, out["warnings"]
    message = out["warnings"][0]
    assert message.startswith(f"RuntimeWarning: symgran: {lib} {why}") and "`pip install -e .`" in message
    assert "the CSV formatter is compiled into the cache instead" in message
    assert Path(out["path"]).is_relative_to(cache) and out["got"] == out["repr"]


def test_a_damaged_csv_formatter_without_a_compiler_falls_back_to_python(tmp_path):
    """Nothing to compile it with: said, and the values are formatted in Python (csv_rows: None)."""
    lib = _installed_copy(CSV_STEM, sources.HERE, tmp_path / "native")
    _truncate(lib)
    out = _child(CSV_CHILD, lib.parent, cache=tmp_path / "cache", CC=str(tmp_path / "no-such-cc"))
    assert len(out["warnings"]) == 2, out["warnings"]
    assert out["warnings"][0].startswith(f"RuntimeWarning: symgran: {lib} does not match its integrity record")
    assert "C compiler" in out["warnings"][1] and "formatted in Python instead" in out["warnings"][1]
    assert out["path"] is None and out["got"] is None
