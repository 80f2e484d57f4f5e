"""The generated C module: agrees with the numpy module everywhere, refuses stale code, falls back loudly."""
import shutil

import numpy as np
import pytest

from symgran.runtime.compile import CompileError
from symgran.codegen.generate import default_generated_dir
from symgran.runtime import Model
from symgran.runtime.c_library import CLibrary, c_source_path
from symgran.native.sources import write_record
from symgran.verify.numerical import C_AGREEMENT, entry_scale
from tests.conftest import random_states, simple_shear_L, table5_state


@pytest.fixture(autouse=True)
def private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path_factory.getbasetemp() / "symgran_cache"))


def _inputs(seed=3, n=400):
    """Random admissible states, plus the kinks: J_se = 1, zero L, phi_s near 0 and phi_J."""
    rng = np.random.default_rng(seed)
    X = random_states(rng, n)
    X[:20, 0] = 1.0
    X[20:30, 7] = 1e-9
    X[30:40, 7] = 0.64 * (1 - 1e-12)
    L = rng.normal(size=(n, 9))
    L[40:60] = 0.0
    return X, L


def max_deviation(lib, numpy_module, P, X, L, only=None, skip=()):
    """Largest |C - numpy| / the entry's scale (``verify.numerical.entry_scale``: its largest |numpy| over
    the points), entry by entry, over every exported function and block; inf where C and numpy disagree on
    which entries are non-finite."""
    worst = 0.0
    for name, (args, shapes) in numpy_module.C_SIGNATURES.items():
        if name in skip or (only is not None and name not in only):
            continue
        call = (X, L, P) if "L" in args else (X, P)
        a, b = getattr(numpy_module, name)(*call), getattr(lib, name)(*call)
        for k, (u, v) in enumerate(zip(a if isinstance(a, tuple) else (a,), b if isinstance(b, tuple) else (b,))):
            assert u.shape == v.shape, name
            fin = np.isfinite(u)
            if not np.array_equal(fin, np.isfinite(v)) or not np.array_equal(u[~fin], v[~fin]):
                return np.inf
            u2, v2 = np.where(fin, u, 0.0).reshape(len(u), -1), np.where(fin, v, 0.0).reshape(len(v), -1)
            value = (a[0] if isinstance(a, tuple) else a).reshape(len(u), -1)
            scale = entry_scale(u2, value, P, shapes[k])
            worst = max(worst, float(np.max(np.abs(u2 - v2) / scale)))
    return worst


def _near_table5(seed=5, n=300):
    """States and velocity gradients of the paper's paths: Table 5 perturbed, |L| <= 1/s."""
    rng = np.random.default_rng(seed)
    X = np.tile(table5_state(), (n, 1))
    X[:, 1:7] += 1e-3 * rng.normal(size=(n, 6))
    X[:, 0] = 1 - rng.uniform(0, 2e-2, n)
    X[:, 7] = rng.uniform(0.55, 0.63, n)
    L = rng.uniform(-1, 1, size=(n, 9))
    return X, L


@pytest.mark.slow
@pytest.mark.parametrize("name", ["granular", "granular_as_printed"])
def test_c_agrees_with_numpy_on_every_function_and_kink(name):
    """Far from equilibrium rates reach 1e10 and cancel, so agreement there is to 1e-9 of each entry's scale."""
    m = Model(name)
    lib, P = m.c_library(), m.parameters()
    assert max_deviation(lib, m.numpy, P, *_near_table5()) < 1e-11
    loose = tuple(C_AGREEMENT)          # the stress rate and its Jacobian: cancellation (verify.numerical)
    assert max_deviation(lib, m.numpy, P, *_inputs(), skip=loose) < 1e-9
    assert max_deviation(lib, m.numpy, P, *_inputs(), only=loose) < min(C_AGREEMENT.values())


def _copy_generated(tmp_path, edit=None):
    for suffix in ("_numpy.py", "_c.c"):
        shutil.copy(default_generated_dir() / f"granular{suffix}", tmp_path / f"granular{suffix}")
    if edit:
        c = tmp_path / "granular_c.c"
        c.write_text(edit(c.read_text()))
    return Model("granular", directory=tmp_path)


def _break_rhs(text):
    """Flip the sign of the J_se rate in granular_rhs: a deliberately wrong model."""
    start = text.index("void granular_rhs(")
    k = text.index("sg_fi[0] = ", start) + len("sg_fi[0] = ")
    end = text.index(";", k)
    return text[:k] + "-(" + text[k:end] + ")" + text[end:]


@pytest.mark.slow
def test_a_broken_c_module_is_caught_by_the_agreement_check(tmp_path):
    m = _copy_generated(tmp_path, _break_rhs)
    assert max_deviation(CLibrary(m), m.numpy, m.parameters(), *_near_table5()) > 0.5


@pytest.mark.slow
def test_a_stale_c_module_is_refused(tmp_path):
    h = Model("granular").numpy.SOURCE_HASH
    m = _copy_generated(tmp_path, lambda t: t.replace(f'source_hash[] = "{h}"', f'source_hash[] = "{"0" * 64}"'))
    with pytest.raises(CompileError, match="generated from source 000000000000.*symgran generate granular"):
        CLibrary(m)


def test_missing_c_module_is_named(tmp_path):
    m = _copy_generated(tmp_path)
    (tmp_path / "granular_c.c").unlink()
    with pytest.raises(CompileError, match="granular_c.c: missing"):
        CLibrary(m)


def test_broadcasting_per_point_parameters_and_threads(model, P):
    lib = model.c_library()
    X, L = _inputs(n=5)
    # one L for all points, one state for all L's: exactly the explicitly repeated inputs
    np.testing.assert_array_equal(lib.rhs(X, L[0], P), lib.rhs(X, np.tile(L[0], (5, 1)), P))
    np.testing.assert_allclose(lib.rhs(X, L[0], P), model.numpy.rhs(X, L[0], P), rtol=1e-12)
    np.testing.assert_array_equal(lib.rhs(X[0], L, P), np.stack([lib.rhs(X[0], l, P) for l in L]))
    # a parameter vector per point is the same as separate calls
    Ps = np.tile(P, (5, 1))
    Ps[:, model.parameter_names.index("kappa_c")] *= np.linspace(0.5, 2.0, 5)
    f, J, JL = lib.rhs_jac(X, L, Ps)
    for k in range(5):
        fk, Jk, JLk = lib.rhs_jac(X[k], L[k], Ps[k])
        np.testing.assert_array_equal(f[k], fk)
        np.testing.assert_array_equal(J[k], Jk)
    assert not np.allclose(f, lib.rhs(X, L, P))
    # batch shapes beyond one axis, and unbatched energy is a scalar array
    assert lib.stress(X.reshape(5, 1, 8), P).shape == (5, 1, 6)
    assert lib.energy(X[0], P).shape == ()
    # threads split the batch and give the same numbers
    Xb, Lb = _inputs(n=9000)
    a = model.c_library(threads=2).rhs_jac(Xb, Lb, P)
    b = lib.rhs_jac(Xb, Lb, P)
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("args, match", [
    ((np.zeros(7), np.zeros(9)), "argument x has shape \\(7,\\); its last axis must have length 8"),
    ((np.zeros(8), np.zeros((2, 3))), "argument L has shape \\(2, 3\\); its last axis must have length 9"),
    ((np.zeros((2, 8)), np.zeros((3, 9))), "shape mismatch"),
])
def test_bad_shapes_are_named(model, P, args, match):
    with pytest.raises(ValueError, match=match):
        model.c_library().rhs(*args, P)


def test_short_parameter_vector_is_named(model, P):
    with pytest.raises(ValueError, match="argument p has shape"):
        model.c_library().stress(np.ones(8), P[:-1])


@pytest.mark.slow
def test_without_a_compiler_the_kernels_fall_back_and_say_so_once(no_compiled_c, monkeypatch):
    m = Model("granular")
    with pytest.warns(RuntimeWarning, match="cannot run the C compiler.*using the generated numpy kernels"):
        backend = m.kernels()
    assert backend is m.numpy
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # decided, and said, once per Model
        assert m.kernels() is m.numpy
        assert m.kernels(fallback="casadi") is m.casadi_backend()
    with pytest.raises(ValueError, match="threads = 0"):
        monkeypatch.delenv("CC")
        CLibrary(m, threads=0)


def test_outputs_into_the_callers_arrays(model, P):
    lib = model.c_library()
    X, L = _near_table5(n=7)
    out = (np.empty((7, 8)), np.empty((7, 8, 8)), np.empty((7, 8, 9)))
    res = lib.rhs_jac(X, L, P, out=out)
    for r, o, ref in zip(res, out, lib.rhs_jac(X, L, P)):
        assert np.shares_memory(r, o)
        np.testing.assert_array_equal(o, ref)
    with pytest.raises(ValueError, match=r"out\[1\] must be a writeable C-contiguous float64 array of shape "
                                         r"\(7, 8, 8\), got \(\(7, 8, 9\)"):
        lib.rhs_jac(X, L, P, out=(out[0], out[2], out[2]))
    with pytest.raises(ValueError, match="out has 1 arrays; the function returns 3"):
        lib.rhs_jac(X, L, P, out=out[0])
    with pytest.raises(ValueError, match="C-contiguous"):
        lib.rhs(X, L, P, out=np.empty((8, 7)).T)


def test_parameter_only_subexpressions_follow_per_point_parameters(model, P):
    """The loop computes parameter-only terms once for a shared p: a per-point p must recompute them."""
    lib = model.c_library()
    X, L = _near_table5(n=3)
    Ps = np.tile(P, (3, 1))
    Ps[1, model.parameter_names.index("zeta1_deg")] += 2.0   # enters through tan(): a parameter-only term
    f = lib.outputs(X, L, Ps)
    for k in range(3):
        np.testing.assert_array_equal(f[k], lib.outputs(X[k], L[k], Ps[k]))
    assert not np.array_equal(f[1], lib.outputs(X[1], L[1], P))


def test_models_pickle_by_name_and_libraries_say_how_to_travel(model, P):
    import pickle
    from concurrent.futures import ProcessPoolExecutor
    m = pickle.loads(pickle.dumps(model))
    assert m.name == model.name and m is not model
    X, L = _near_table5(n=4)
    with ProcessPoolExecutor(1) as pool:       # a worker rebuilds the Model and its C library
        f = pool.submit(_worker_rhs, model, X, L, P).result()
    np.testing.assert_array_equal(f, model.c_library().rhs(X, L, P))
    with pytest.raises(TypeError, match="cannot be pickled; send the Model"):
        pickle.dumps(model.c_library())


def _worker_rhs(model, X, L, P):
    return model.kernels().rhs(X, L, P)


@pytest.mark.slow
def _strict_c99(text, tmp_path):
    """The compiler's complaints about ``text`` as strict C99 ('' when there are none)."""
    import subprocess

    from symgran.runtime.compile import find_compiler
    f = tmp_path / "strict.c"
    f.write_text(text)
    r = subprocess.run([*find_compiler(), "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-c",
                        str(f), "-o", str(tmp_path / "strict.o")], capture_output=True, text=True)
    return "" if r.returncode == 0 else r.stderr[-1500:] or f"exit status {r.returncode}"


@pytest.mark.parametrize("name", ["granular", "granular_as_printed"])
def test_generated_c_and_the_model_library_are_strict_c99(name, tmp_path):
    """Self-contained C99 with math.h only: no POSIX constants (M_PI), no warnings; the library's text
    (the kernels, the model's shape, the fused step and the CasADi externals) likewise."""
    from symgran.native.sources import model_library_text
    m = Model(name)
    src = c_source_path(m).read_text()
    for label, text in (("kernels", src),
                        ("library", model_library_text(name, src, len(m.parameter_names), m.layout.groups))):
        assert _strict_c99(text, tmp_path) == "", label


@pytest.mark.parametrize("groups", [
    # no tensor and no volumetric scalar; a tensor only; two volumetric scalars around the tensor
    ({"kind": "scalar", "index": 0, "kinematics": "internal"},),
    ({"kind": "unimodular_tensor", "index": 0},),
    ({"kind": "scalar", "index": 0, "kinematics": "volumetric"}, {"kind": "unimodular_tensor", "index": 1},
     {"kind": "scalar", "index": 7, "kinematics": "volumetric"},
     {"kind": "scalar", "index": 8, "kinematics": "internal"}),
], ids=["scalar-only", "tensor-only", "two-volumetric"])
def test_the_fused_step_is_strict_c99_for_any_layout(groups, tmp_path):
    """material_point.c shaped by the defines of sources.state_defines, on stand-in kernels."""
    from symgran.native.sources import HERE, state_defines
    kernels = ("#include <math.h>\n"
               "void k_inelastic_jac(long, const double *, const double *, const double *, long, double *, "
               "double *, double *);\n"
               "void k_rate_parts(long, const double *, const double *, const double *, long, double *, double *);\n"
               "void k_stress_jac(long, const double *, const double *, long, double *, double *);\n"
               "#define SG_INELASTIC_JAC k_inelastic_jac\n#define SG_RATE_PARTS k_rate_parts\n"
               "#define SG_STRESS_JAC k_stress_jac\n#define SG_STEP_NAME k_step\n")
    step = (HERE / "dense_lu.c").read_text() + (HERE / "material_point.c").read_text()
    text = kernels + state_defines(3, groups) + step
    assert _strict_c99(text, tmp_path) == ""


def test_the_library_defines_the_model_s_shape():
    from symgran.native.sources import state_defines
    groups = Model("granular").layout.groups
    tensor = next(g["index"] for g in groups if g["kind"] == "unimodular_tensor")
    vol = [g["index"] for g in groups if g["kind"] == "scalar" and g["kinematics"] == "volumetric"]
    text = state_defines(17, groups)
    assert f"#define SG_NX {Model('granular').n_x}\n" in text and "#define SG_NP 17\n" in text
    assert f"#define SG_TENSOR {tensor}\n" in text and f"#define SG_NVOL {len(vol)}\n" in text
    assert f"#define SG_VOL_INDEX {{{', '.join(map(str, vol))}}}\n" in text
    assert "#define SG_TENSOR -1\n" in state_defines(1, ({"kind": "scalar", "index": 0, "kinematics": "internal"},))


@pytest.mark.slow
def test_the_cache_command_lists_and_clears_and_libraries_come_back(tmp_path, monkeypatch, capsys):
    """A model in a user folder is compiled into the cache (a packaged one was built at install)."""
    from symgran.cli import main
    cache, folder = tmp_path / "cache", tmp_path / "gen"
    folder.mkdir()
    monkeypatch.setenv("SYMGRAN_CACHE", str(cache))
    _copy_generated(folder).c_library()
    assert main(["cache"]) == 0
    out = capsys.readouterr().out
    assert str(cache) in out and "granular_lib_" in out and "1 entry" in out
    assert main(["cache", "--clear"]) == 0
    assert "removed 1 compiled library" in capsys.readouterr().out
    assert not any(cache.iterdir())
    X, L = _near_table5(n=2)
    m = Model("granular", directory=folder)
    np.testing.assert_allclose(m.c_library().rhs(X, L, m.parameters()), m.numpy.rhs(X, L, m.parameters()),
                               rtol=1e-12)


# -- the library built at install ------------------------------------------------------------------

def test_the_library_built_at_install_is_used_and_nothing_is_compiled(model, P, tmp_path, monkeypatch):
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path / "cache"))
    from symgran.native.sources import installed_library
    lib = Model("granular").c_library()
    assert lib.path == installed_library(c_source_path(model).parent, "granular_lib")
    x, L = np.tile(table5_state(), (3, 1)), np.tile(simple_shear_L(0.7), (3, 1))
    assert np.allclose(lib.rhs(x, L, P), model.numpy.rhs(x, L, P), rtol=1e-12, atol=1e-300)
    assert not (tmp_path / "cache").exists()


@pytest.mark.slow
def test_a_library_older_than_its_model_is_said_and_the_model_compiled_into_the_cache(P, tmp_path, monkeypatch):
    """After `symgran generate` in an editable checkout the built library holds the old source:
    it is not used; the model is compiled into the cache before its first computation, said."""
    import importlib.machinery
    from symgran.runtime.compile import compile_source
    from symgran.native.sources import model_library_text
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "gen"
    folder.mkdir()
    m = _copy_generated(folder)
    old = (folder / "granular_c.c").read_text().replace(m.numpy.SOURCE_HASH, "0" * 64)
    built = compile_source(model_library_text("granular", old, len(P), m.layout.groups), "stale_install")
    planted = folder / f"_granular_lib{importlib.machinery.EXTENSION_SUFFIXES[0]}"
    planted.write_bytes(built.read_bytes())
    write_record(planted)          # as the package build does: intact, but from an older source
    with pytest.warns(RuntimeWarning, match="was built at install from source 000000000000.*compiling granular_c.c into "
                                            "the cache"):
        lib = m.c_library()
    assert lib.path.is_relative_to(tmp_path / "cache")
    x, L = table5_state(), simple_shear_L(0.7)
    assert np.allclose(lib.rhs(x, L, P), m.numpy.rhs(x, L, P), rtol=1e-12, atol=1e-300)
    # without the old library beside it, the user-folder model compiles silently
    (folder / f"_granular_lib{importlib.machinery.EXTENSION_SUFFIXES[0]}").unlink()
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert Model("granular", directory=folder).c_library().path == lib.path


@pytest.mark.slow
@pytest.mark.parametrize("older", ["other symgran C", "before the library hash"])
def test_a_library_built_from_other_c_of_symgran_is_said_and_compiled_again(P, tmp_path, monkeypatch, older):
    """The record a library carries is the sha256 of all its C text: one built from the same kernels but
    another text of symgran's own C (native/material_point.c, ...), or from before that record, is
    not used; the model is compiled into the cache, said."""
    import importlib.machinery
    from symgran.native.sources import model_library_digest, model_library_text
    from symgran.runtime.compile import compile_source
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "gen"
    folder.mkdir()
    m = _copy_generated(folder)
    kernels = (folder / "granular_c.c").read_text()
    digest = model_library_digest("granular", kernels, len(P), m.layout.groups)
    text = model_library_text("granular", kernels, len(P), m.layout.groups)
    assert text.count(digest) == 1
    text = (text.replace(digest, "0" * 64) if older == "other symgran C"
            else text.replace("granular_library_sha256", "granular_kernels_sha256"))
    installed = folder / f"_granular_lib{importlib.machinery.EXTENSION_SUFFIXES[0]}"
    installed.write_bytes(compile_source(text, "older_native").read_bytes())
    write_record(installed)        # as the package build does: intact, but from other C
    with pytest.warns(RuntimeWarning, match=r"was built at install from another text of granular_c.c \(edited by "
                                            r"hand\?\) or of symgran's own C .*compiling granular_c.c into the cache"):
        lib = m.c_library()
    assert lib.path.is_relative_to(tmp_path / "cache")
    x, L = np.tile(table5_state(), (2, 1)), np.tile(simple_shear_L(0.7), (2, 1))
    assert np.allclose(lib.rhs(x, L, P), m.numpy.rhs(x, L, P), rtol=1e-12, atol=1e-300)
