"""A long step's ODE compiled to C (drivers.step_library): compiled after a long run, or after short
runs in this process and earlier ones, the same bits as before, loaded from disk by a fresh Model, a
failed compile or a damaged library only warns, and its Jacobian is the assembled one; the same for
the DAEs of mixed control on IDAS."""
import ctypes
import shutil
import warnings

import casadi as ca
import numpy as np
import pytest

from symgran.codegen import compile as compile_module
from symgran.codegen.compile import CompileError
from symgran.drivers import step_library
from symgran.drivers.coupling import sliding_block
from symgran.drivers.strain_path import StrainStep, constant, run_strain_path
from symgran.runtime import Model
from tests.conftest import table5_state
from tests.examples.test_compiled_ode import (CASES, _jacobians, _points, _relative, assert_same_jacobians,
                                              break_block)

STEPS = [StrainStep(0.05, constant(np.zeros(9)))]


_USUAL_CACHE = compile_module.cache_dir


def _fresh_model(**options):
    """A Model with no built steps, its kernels and externals loaded from the usual cache (compiled
    there once for the whole suite), whatever folder ``cache`` points compiles to."""
    moved, compile_module.cache_dir = compile_module.cache_dir, _USUAL_CACHE
    try:
        m = Model("granular", **options)
        m.casadi_externals()
    finally:
        compile_module.cache_dir = moved
    return m


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """Compiled oracles go to a folder of this test's own."""
    monkeypatch.setattr(compile_module, "cache_dir", lambda: tmp_path)
    return tmp_path


def _run(m):
    return run_strain_path(m, table5_state(), STEPS, samples=100, coupling=sliding_block(0.05, 0.8, 0.01))


def _step(m):
    (built,) = m.built_steps.values()
    return built


def _oracle_class(built):
    """What integrates the step: 'native' (the C driver of CVODE on the compiled library), or what
    CasADi's CVODES calls: 'External' (the compiled library) or 'SXFunction' (behind an MX call)."""
    if built.native is not None:
        assert built.integrator is None
        return "native"
    (kind,) = {f.class_name() for f in built.integrator.find_functions() if f.name() == "step_ode_compiled"}
    return kind


def _no_compiling(*args):
    raise AssertionError("a compiled oracle on disk must be loaded, not compiled again")


def _assert_close(a, b, rel):
    """Trajectories a and b agree to ``rel`` of each state's largest size."""
    err = np.max(np.abs(a.x - b.x), axis=0) / np.maximum(np.max(np.abs(b.x), axis=0), 1e-300)
    assert np.all(err <= rel), err


def test_a_long_step_is_compiled_after_its_run_and_then_runs_on_the_c_driver(cache, monkeypatch):
    m, again = _fresh_model(), _fresh_model()
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    first = _run(m)                                                   # on CasADi's CVODES, the SX oracle
    compiled = _step(m)
    assert compiled.after_run is None and list(cache.glob("step_oracle_*/libstep_oracle.so"))
    assert _oracle_class(compiled) == "native"
    second = _run(m)
    _assert_close(second, first, 1e-7)                                # both at rtol 1e-10
    assert _step(m) is compiled                                       # nothing rebuilt
    monkeypatch.setattr(step_library, "compile_oracle", _no_compiling)
    loaded = _run(again)                                              # another Model: from disk at once
    assert _step(again).after_run is None and _oracle_class(_step(again)) == "native"
    assert np.array_equal(loaded.x, second.x)                         # the same C, the same bits


def test_on_casadis_integrator_a_compiled_step_integrates_the_same_bits(cache, monkeypatch):
    import pickle
    m, again = _fresh_model(native_steps=False), _fresh_model(native_steps=False)
    assert pickle.loads(pickle.dumps(m)).native_steps is False
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    first = _run(m)
    compiled = _step(m)
    assert compiled.after_run is None and _oracle_class(compiled) == "External"
    assert np.array_equal(_run(m).x, first.x)                         # the same floating-point operations
    monkeypatch.setattr(step_library, "compile_oracle", _no_compiling)
    loaded = _run(again)
    assert _oracle_class(_step(again)) == "External" and np.array_equal(loaded.x, first.x)


def test_a_model_that_does_not_compile_steps_neither_compiles_nor_loads_them(cache, monkeypatch):
    import pickle
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    _run(_fresh_model())                                              # compiled, on disk
    m = _fresh_model(compile_steps=False)
    assert pickle.loads(pickle.dumps(m)).compile_steps is False
    _run(m)
    built = _step(m)
    assert built.after_run is None and _oracle_class(built) == "SXFunction"
    assert len(list(cache.glob("step_oracle_*"))) == 1


def test_a_damaged_library_on_disk_is_said_and_the_step_runs_without_it(cache, monkeypatch):
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    first = _run(_fresh_model())
    (lib,) = cache.glob("step_oracle_*/libstep_oracle.so")
    damaged = lib.with_name("damaged")
    damaged.write_bytes(lib.read_bytes()[:200])                       # truncated, as a later process finds it
    damaged.replace(lib)
    m = _fresh_model()
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        again = _run(m)
    messages = [str(w.message) for w in said]
    assert len(messages) == 2, messages
    assert "libstep_oracle.so does not load" in messages[0]           # at the build, with the loader's reason
    with pytest.raises(OSError) as why:
        ctypes.CDLL(str(lib))
    assert messages[0].endswith(f": {why.value}"), messages[0]        # not the last folder CasADi tried
    assert "compiling a step's ODE failed" in messages[1]             # after the run: the same file
    assert messages[1].endswith(f"libstep_oracle.so does not load: {why.value}"), messages[1]
    assert _oracle_class(_step(m)) == "SXFunction"
    assert np.array_equal(again.x, first.x)


def test_a_short_step_is_not_compiled(cache):
    m = _fresh_model()
    _run(m)                                                           # a few hundred rhs calls
    assert _step(m).after_run is not None and _oracle_class(_step(m)) == "SXFunction"
    assert not list(cache.glob("step_oracle_*"))


def _calls_per_run(cache, monkeypatch):
    """The rhs calls of one ``_run``, measured on a probe whose own runs are then forgotten."""
    probe = _fresh_model()
    calls = []
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 10**9)
    _run(probe)
    probe_step = _step(probe)
    object.__setattr__(probe_step, "after_run", calls.append)        # records, compiles nothing
    _run(probe)
    (per_run,) = calls
    assert per_run > 0
    shutil.rmtree(cache / "step_call_counts")                        # the probe's own runs do not count
    return per_run


def test_short_runs_of_one_structure_add_up_to_a_compile(cache, monkeypatch):
    """A cyclic path or a calibration runs one structure many times, each run short."""
    per_run = _calls_per_run(cache, monkeypatch)
    m = _fresh_model()
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS",
                        step_library.BUILD_COUNTS_AS_RHS_CALLS + int(2.5 * per_run))
    for k in range(3):
        _run(m)
        assert _oracle_class(_step(m)) == ("SXFunction" if k < 2 else "native"), k
    assert _step(m).after_run is None


def test_runs_in_earlier_processes_count_towards_a_compile(cache, monkeypatch):
    """Each fresh Model stands for a process: it builds the oracle again (which counts) and runs once;
    the calls add up in the count on disk, so the second compiles and the third loads."""
    per_run = _calls_per_run(cache, monkeypatch)
    one_process = step_library.BUILD_COUNTS_AS_RHS_CALLS + per_run
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", int(1.5 * one_process))
    first = _fresh_model()
    reference = _run(first)
    assert _oracle_class(_step(first)) == "SXFunction" and not list(cache.glob("step_oracle_*"))
    (count,) = (cache / "step_call_counts").iterdir()
    assert int(count.read_text()) == one_process
    second = _fresh_model()
    again = _run(second)
    assert _oracle_class(_step(second)) == "native" and np.array_equal(again.x, reference.x)
    third = _fresh_model()
    _run(third)
    assert _step(third).after_run is None and _oracle_class(_step(third)) == "native"


def test_without_a_writable_count_the_calls_of_this_process_still_add_up(cache, monkeypatch):
    (cache / "step_call_counts").write_text("a file where the count folder would be")
    assert step_library._add_to_count(cache / "step_call_counts" / "key", 5) is None
    m = _fresh_model()
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", step_library.BUILD_COUNTS_AS_RHS_CALLS + 1)
    _run(m)
    assert _oracle_class(_step(m)) == "native"


def test_a_failed_compile_warns_once_and_keeps_the_step(cache, monkeypatch):
    m = _fresh_model()
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    calls = []

    def failing(*args):
        calls.append(args)
        raise CompileError("no room left on the disk")

    monkeypatch.setattr(step_library, "compile_oracle", failing)
    with pytest.warns(RuntimeWarning, match="compiling a step's ODE failed.*no room left on the disk"):
        first = _run(m)
    kept = _step(m)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        second = _run(m)                                              # not tried again
    assert len(calls) == 1 and _step(m) is kept
    assert np.array_equal(first.x, second.x)


def _compiled_jacobians(model, step, coupling):
    nx = 10 + (0 if coupling is None else 3)
    ts, xs, ps = ca.SX.sym("t"), ca.SX.sym("x", nx), ca.SX.sym("p", len(model.parameter_names))
    from symgran.drivers.step_ode import step_dae
    F, _ = step_dae(model, model.casadi_externals(), step, coupling, ts, xs, ps, in_c=True)
    J = F.factory("J", ca.dyn_in(), ["ode", "jac:ode:t", "jac:ode:x", "jac:ode:p"])
    z, u = ca.DM(0, 1), ca.DM(0, 1)
    return F, lambda t, x, p: J(t, x, z, p, u)


@pytest.mark.parametrize("case", ["constant shear", "sliding block"])
def test_the_compiled_jacobian_is_casadi_ad_of_the_sx_ode(P, cache, case):
    model = _fresh_model()
    step, coupling = CASES[case]
    F, got = _compiled_jacobians(model, step, coupling)
    (lib,) = cache.glob("step_oracle_*/libstep_oracle.so")
    assert hasattr(ctypes.CDLL(str(lib)), "jac_ode_compiled")        # CVODES's Jacobian is this C
    assert_same_jacobians(got, _jacobians(model, None, step, coupling), coupling, P, case)


@pytest.mark.parametrize("case, broken, output", [
    ("constant shear", ("rhs", 0), 2),            # df/dx, seen in d/dx
    ("sliding block", ("stress", 0), 2),          # dT/dx, seen in d/dx through the block's T12
])
def test_a_wrong_block_compiled_is_caught(P, cache, monkeypatch, case, broken, output):
    model = _fresh_model()
    break_block(monkeypatch, model.casadi_externals(), broken)
    step, coupling = CASES[case]
    x, t = _points(coupling)[0][0], 0.5
    _, got = _compiled_jacobians(model, step, coupling)
    ref = _jacobians(model, None, step, coupling)(t, x, P)
    assert _relative(got(t, x, P)[output], ref[output]) > 1e-3


def _mixed_run(m):
    from symgran.drivers.mixed import run_mixed_path
    from symgran.drivers.strain_path import ramp
    from symgran.examples import paper
    steps = [StrainStep(0.5, ramp(np.zeros(9), paper.simple_shear_L(paper.GAMMA_DOT0), 0.0, 0.5))]
    return run_mixed_path(m, table5_state(mirror=True), steps, held=("T11", "T22", "T33"), samples=50)


def _mixed_oracles(m):
    """What IDAS calls on each branch built: 'External' (the compiled library) or 'MXFunction'."""
    return {sigma: dae.class_name() for form in m.built_steps.values() for sigma, dae in form._dae.items()}


def test_a_mixed_dae_is_compiled_after_its_runs_loaded_by_a_fresh_model_and_integrates_the_same_bits(
        cache, monkeypatch):
    reference = _mixed_run(_fresh_model(compile_steps=False))
    m = _fresh_model()
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    first = _mixed_run(m)                                     # compiled after its first IDAS call
    assert set(_mixed_oracles(m).values()) == {"External"}, _mixed_oracles(m)
    assert np.array_equal(first.x, reference.x) and np.array_equal(first.t, reference.t)
    assert np.array_equal(_mixed_run(m).x, reference.x)       # on the compiled DAE throughout

    monkeypatch.setattr(step_library, "compile_oracle", _no_compiling)
    fresh = _fresh_model()
    loaded = _mixed_run(fresh)
    assert set(_mixed_oracles(fresh).values()) == {"External"}
    assert not any(form._compile_later for form in fresh.built_steps.values())
    assert np.array_equal(loaded.x, reference.x)
    off = _fresh_model(compile_steps=False)
    _mixed_run(off)
    assert set(_mixed_oracles(off).values()) == {"MXFunction"}


def test_a_short_mixed_run_is_not_compiled(cache):
    m = _fresh_model()
    _mixed_run(m)
    assert set(_mixed_oracles(m).values()) == {"MXFunction"}
    assert not list(cache.glob("step_oracle_*"))


# -- the C driver of CVODE (drivers.native_cvode) on the compiled library ------------------------------

def _case_run(m, case, **options):
    step, coupling = CASES[case]
    return run_strain_path(m, table5_state(), [step], samples=200, coupling=coupling, **options)


@pytest.mark.parametrize("case", ["constant shear", "ramp", "fig1 dilatation L(t)", "sliding block"])
def test_the_c_driver_agrees_with_casadis_integrator_on_the_same_library(cache, monkeypatch, case):
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    _case_run(_fresh_model(), case)                                   # compiles the step's library
    native, casadi = _fresh_model(), _fresh_model(native_steps=False)
    a, b = _case_run(native, case), _case_run(casadi, case)
    assert _oracle_class(_step(native)) == "native" and _oracle_class(_step(casadi)) == "External"
    _assert_close(a, b, 1e-7)                                         # both at rtol 1e-10
    stats = _step(native).native.last_stats
    assert stats["outputs"] == 200 and 0 < stats["jacobians"] < stats["steps"] < stats["rhs_calls"], stats
    loose = _case_run(_fresh_model(), case, rtol=1e-4, atol=1e-6)    # the bound above can fail
    with pytest.raises(AssertionError):
        _assert_close(loose, b, 1e-7)


def test_a_failed_c_driver_run_says_when_and_keeps_the_history(cache, monkeypatch):
    from symgran.drivers import PathError
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    steps = [StrainStep(0.05, constant(np.zeros(9)), "first"), StrainStep(0.05, constant(np.zeros(9)), "second")]
    block = sliding_block(0.05, 0.8, 0.01)
    run_strain_path(_fresh_model(), table5_state(), steps[:1], samples=100, coupling=block)   # compiles
    m = _fresh_model()
    with pytest.raises(PathError) as failed:
        run_strain_path(m, table5_state(), steps, samples=100, coupling=block, max_num_steps=3)
    message = str(failed.value)
    assert "integration failed in step 0 (first) after t = 0.0" in message, message
    assert "CV_TOO_MUCH_WORK" in message and "(t = " in message and "after 0 of 50 outputs" in message, message
    assert _oracle_class(_step(m)) == "native"
    assert len(failed.value.partial.t) == 1                           # the start: all that was computed


def test_without_the_c_driver_compiled_steps_run_on_casadis_integrator_and_say_so_once(cache, monkeypatch):
    from symgran.drivers import native_cvode
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    reference = _run(_fresh_model(native_steps=False))
    _run(_fresh_model(native_steps=False))                            # compiled: the library is on disk
    monkeypatch.setattr(native_cvode, "_driver", lambda: "no C compiler found (set CC)")
    monkeypatch.setattr(native_cvode, "_SAID", [])
    m = _fresh_model()
    with pytest.warns(RuntimeWarning, match="C driver of CVODE is not available.*no C compiler found"):
        first = _run(m)
    assert _oracle_class(_step(m)) == "External" and np.array_equal(first.x, reference.x)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _run(_fresh_model())                                          # said once


def test_the_c_driver_runs_only_the_options_it_sets(cache, monkeypatch):
    from symgran.drivers import native_cvode
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    _run(_fresh_model())
    (lib,) = cache.glob("step_oracle_*/libstep_oracle.so")
    assert native_cvode.native_step(lib, "step_ode_compiled", 13, 10, {"reltol": 1e-8}) is not None
    assert native_cvode.native_step(lib, "step_ode_compiled", 13, 10, {"reltol": 1e-8, "max_order": 2}) is None


def test_the_c_driver_is_used_only_with_the_casadi_release_whose_sundials_it_declares(monkeypatch):
    import casadi as ca

    from symgran.drivers import native_cvode
    native_cvode._driver.cache_clear()
    monkeypatch.setattr(ca, "__version__", "3.9.0")
    try:
        reason = native_cvode._driver()
    finally:
        native_cvode._driver.cache_clear()
    assert isinstance(reason, str) and "this is CasADi 3.9.0" in reason, reason


def test_the_c_driver_checks_its_inputs_and_the_library(cache, monkeypatch):
    from symgran.drivers import native_cvode
    monkeypatch.setattr(step_library, "COMPILE_AFTER_RHS_CALLS", 1)
    _run(_fresh_model())
    m = _fresh_model()
    _run(m)
    native = _step(m).native
    n_p = len(m.parameter_names) + 11                                # P, t_a, delta, L (9)
    with pytest.raises(ValueError, match=rf"x0 and p have shapes \(13,\) and \({n_p - 1},\), expected "
                                         rf"\(13,\) and \({n_p},\)"):
        native(np.zeros(13), np.zeros(n_p - 1))
    (lib,) = cache.glob("step_oracle_*/libstep_oracle.so")
    with pytest.warns(RuntimeWarning, match="cannot use .*libstep_oracle.so.*undefined symbol: no_such_step"):
        assert native_cvode.native_step(lib, "no_such_step", 13, 10, {"reltol": 1e-8}) is None
