"""CVODES on the generated C (drivers.compiled_ode): the assembled Jacobian is CasADi AD of the SX ODE,
a wrong block is caught, and whole paths agree with the SX graph."""
import casadi as ca
import numpy as np
import pytest

from symgran.drivers.compiled_ode import DENSE_ROW, Recorder, sparse_jacobian
from symgran.drivers.mixed import run_mixed_path
from symgran.drivers.coupling import sliding_block
from symgran.drivers.strain_path import StrainStep, constant, ramp, run_strain_path, step_dae
from symgran.examples import paper
from tests.conftest import table5_state, unimodular


def _fig1_L(t):
    J = 1 + 0.1 * (ca.cos(ca.pi * t) - 1)
    rate = -0.1 * ca.pi * ca.sin(ca.pi * t) / J / 3
    return [rate, 0, 0, 0, rate, 0, 0, 0, rate]


CASES = {
    "constant shear": (StrainStep(1.0, constant([0, 1e-3, 0, 0, 0, 0, 0, 0, 0])), None),
    "ramp": (StrainStep(1.0, ramp([0, 1e-3, 0, 0, -1e-4, 0, 0, 0, 0], [0, -1e-3, 0, 0, 0, 0, 0, 0, 2e-4], 0.0, 1.0)),
             None),
    "fig1 dilatation L(t)": (StrainStep(1.0, _fig1_L), None),
    "sliding block": (StrainStep(1.0, constant(np.zeros(9))), sliding_block(0.05, 0.8, 0.01)),
}


def _points(coupling, n=5, seed=3):
    rng = np.random.default_rng(seed)
    X = np.tile(np.concatenate([table5_state(), [1.0, 0.0]]), (n, 1))
    X[:, 1:7] += 1e-3 * rng.normal(size=(n, 6))
    X[:, 3] = unimodular(X[:, 1], X[:, 2], X[:, 4], X[:, 5], X[:, 6])
    X[:, 7] = rng.uniform(0.57, 0.63, n)
    X[:, 8] = rng.uniform(0.95, 1.05, n)
    if coupling is not None:
        X = np.column_stack([X, rng.uniform(0, 1e-3, n), rng.uniform(-1e-2, 1e-2, n), rng.uniform(0, 10, n)])
    return X, rng.uniform(0.1, 0.9, n)


def _jacobians(model, externals, step, coupling):
    """f(t, x, p) -> (ode, d/dt, d/dx, d/dp) of the step's DAE, on the SX graph or the compiled oracle."""
    nx = 10 + (0 if coupling is None else 3)
    ts, xs, ps = ca.SX.sym("t"), ca.SX.sym("x", nx), ca.SX.sym("p", len(model.parameter_names))
    dae, _ = step_dae(model, externals, step, coupling, ts, xs, ps)
    if externals is None:
        ode = dae["ode"]
        return ca.Function("ref", [ts, xs, ps], [ode, ca.jacobian(ode, ts), ca.jacobian(ode, xs),
                                                  ca.jacobian(ode, ps)])
    J = dae.factory("J", ca.dyn_in(), ["ode", "jac:ode:t", "jac:ode:x", "jac:ode:p"])
    z, u = ca.DM(0, 1), ca.DM(0, 1)
    return lambda t, x, p: J(t, x, z, p, u)


def break_block(monkeypatch, ext, broken):
    """Make the compiled Jacobian block ``broken`` = (function, argument index) 1 % off."""
    right = ext.blocks

    def wrong(kind, args, shared=None):
        blocks = right(kind, args, shared)
        return [b * 1.01 if (kind, k) == broken else b for k, b in enumerate(blocks)]

    monkeypatch.setattr(ext, "blocks", wrong)


def _relative(a, b):
    """Largest |a - b| over the largest |b| of the same row (rows are states of different units)."""
    a, b = np.atleast_2d(np.array(a)), np.atleast_2d(np.array(b))
    scale = np.max(np.abs(b), axis=1, keepdims=True) + 1e-300
    return float(np.max(np.abs(a - b) / scale))


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_the_assembled_jacobian_is_casadi_ad_of_the_sx_ode(model, P, case):
    step, coupling = CASES[case]
    ref = _jacobians(model, None, step, coupling)
    assert_same_jacobians(_jacobians(model, model.casadi_externals(), step, coupling), ref, coupling, P, case)


def assert_same_jacobians(got, ref, coupling, P, case):
    """(ode, d/dt, d/dx, d/dp) of ``got`` within 1e-9 of ``ref`` at a few states."""
    X, T = _points(coupling)
    for x, t in zip(X, T):
        for name, a, b in zip(("ode", "d/dt", "d/dx", "d/dp"), got(t, x, P), ref(t, x, P)):
            assert _relative(a, b) < 1e-9, (case, name)


@pytest.mark.parametrize("case, broken, output", [
    ("constant shear", ("rhs", 0), 2),            # df/dx, seen in d/dx
    ("fig1 dilatation L(t)", ("rhs", 1), 1),      # df/dL, seen in d/dt through L(t)
    ("constant shear", ("rhs", 2), 3),            # df/dp, seen in d/dp
    ("sliding block", ("stress", 0), 2),          # dT/dx, seen in d/dx through the block's T12
    ("sliding block", ("energetics", 1), 2),      # de/dL, seen in d/dx through L12 = udot / H
])
def test_a_wrong_block_is_caught(model, P, monkeypatch, case, broken, output):
    """The same comparison fails when one compiled Jacobian block is off by 1 %."""
    ext = model.casadi_externals()
    break_block(monkeypatch, ext, broken)
    step, coupling = CASES[case]
    x, t = _points(coupling)[0][0], 0.5
    got = _jacobians(model, ext, step, coupling)(t, x, P)
    ref = _jacobians(model, None, step, coupling)(t, x, P)
    assert _relative(got[output], ref[output]) > 1e-3


def test_model_calls_of_model_outputs_are_refused(model):
    rec = Recorder(model.casadi_externals(), model.n_x)
    x, p = ca.SX.sym("x", 8), ca.SX.sym("p", len(model.parameter_names))
    T = rec.stress_expr(x, p)
    with pytest.raises(ValueError, match="argument L depends on another model function's output"):
        rec.rhs_expr(x, ca.vertcat(T, T[:3]), p)


def _columns(tr):
    return np.column_stack([tr.columns["p"], tr.columns["T12"], tr.columns["phi_s"]])


@pytest.mark.parametrize("fig", ["fig3", "fig6"])
def test_paths_on_the_compiled_graph_agree_with_the_sx_graph(model, fig):
    a = next(iter(getattr(paper, fig)(model, graph="sx").values()))
    b = next(iter(getattr(paper, fig)(model, graph="compiled").values()))
    assert a.t.shape == b.t.shape
    err = np.max(np.abs(_columns(b) - _columns(a)), axis=0) / np.max(np.abs(_columns(a)), axis=0)
    assert np.all(err < 1e-6), err         # the integration tolerance's size, both at rtol 1e-10


@pytest.mark.parametrize("graph", ["compiled", "sx"])
def test_steps_of_one_structure_share_one_integrator(model, graph):
    model.built_steps.clear()
    curves = paper.fig1(model, graph=graph)             # 3 curves x 2 steps, one L(t), 1000 outputs each
    assert len(model.built_steps) == 1 and len(curves) == 3
    model.built_steps.clear()
    paper.fig3(model, graph=graph)                      # 5 constant rates, as parameters: one integrator
    assert len(model.built_steps) == 1


@pytest.mark.parametrize("graph", ["compiled", "sx"])
def test_steps_whose_constants_differ_past_six_digits_are_built_apart(model, graph):
    """The cache key holds every bit of the ODE's constants: str() of an SX prints 6 digits, so a
    block on H = 0.05000004 reused the integrator built for H = 0.05 (8e-10 off a fresh Model)."""
    from symgran.runtime import Model
    steps = [StrainStep(0.05, constant(np.zeros(9)))]

    def run(m, H):
        return run_strain_path(m, table5_state(), steps, samples=100, graph=graph,
                               coupling=sliding_block(H, 0.8, 0.01)).x

    model.built_steps.clear()
    first = run(model, 0.05)
    again = run(model, 0.05000004)
    assert len(model.built_steps) == 2
    assert np.array_equal(again, run(Model("granular"), 0.05000004))
    assert not np.array_equal(again, first)
    assert np.array_equal(run(model, 0.05), first) and len(model.built_steps) == 2     # equal ODEs still share


def test_mixed_steps_whose_constants_differ_past_six_digits_are_built_apart(model):
    from symgran.runtime import Model
    x0 = table5_state(mirror=True)

    g0 = paper.GAMMA_DOT0

    def run(m, rate):            # Fig. 5's ramp, to a final shear rate that prints alike to 6 digits
        steps = [StrainStep(0.5, ramp(np.zeros(9), paper.simple_shear_L(rate), 0.0, 0.5))]
        return run_mixed_path(m, x0, steps, held=("T11", "T22", "T33"), samples=50).x

    model.built_steps.clear()
    first = run(model, g0)
    again = run(model, g0 * (1 + 4e-7))
    assert len([k for k in model.built_steps if k[0] == "mixed"]) == 2
    assert np.array_equal(again, run(Model("granular"), g0 * (1 + 4e-7)))
    assert not np.array_equal(again, first)


def test_mixed_steps_of_one_structure_share_one_dae_and_rerun_with_other_parameters(model):
    """Fig. 5's three constant rates share one DAE (L and the held targets are parameters), the ramp
    has its own; a rerun with other parameters and another start builds nothing and gives exactly
    what a fresh Model gives."""
    from symgran.runtime import Model
    model.built_steps.clear()
    paper.fig5(model, samples=400)
    mixed = [v for k, v in model.built_steps.items() if k[0] == "mixed"]
    assert len(mixed) == 2 and len(model.built_steps) == 2
    assert {s.L_values is None for s in mixed} == {True, False}
    built = {id(i) for s in mixed for i in s._built.values()}
    steps = paper._reversal_steps(10.0, 0.75)
    x0 = table5_state(mirror=True)
    x0[7] -= 2e-4                                                   # another start: other held stresses
    P = model.parameters(a4=1.5 * model.defaults["a4"])
    again = run_mixed_path(model, x0, steps, p=P, samples=400)
    assert len(model.built_steps) == 2
    assert {id(i) for s in mixed for i in s._built.values()} >= built      # the same integrators, reused
    fresh = run_mixed_path(Model("granular"), x0, steps, p=P, samples=400)
    assert np.array_equal(again.x, fresh.x) and np.array_equal(again.t, fresh.t)
    first = paper.fig5(model, samples=400)["ramp"]
    assert np.max(np.abs(first.x[:, 7] - again.x[:, 7])) > 1e-5        # the parameters did change the path


def test_cvodes_holds_the_elastic_strains_not_one_plus_them_to_rtol(model):
    """CVODES integrates J_se - 1 and the diagonal of B_e less 1 (``step_ode.reference_state``, from the
    references the derivation declares): p hangs
    on J_se - 1 (about 1e-3 here), which rtol 1e-10 held to only 1e-7 of itself when J_se was the state.
    Fig. 4 at the default tolerance was 1e-6 off a tight reference in p; it is now within 1e-7."""
    from symgran.drivers.step_ode import reference_state
    assert reference_state(model, 10).tolist() == [1, 1, 1, 1, 0, 0, 0, 0, 1, 0]
    ref = paper.fig4(model, rtol=1e-11, atol=1e-14)["ramp"]
    got = paper.fig4(model)["ramp"]
    p_ref = ref.columns["p"]
    assert np.max(np.abs(got.columns["p"] - p_ref)) / np.max(np.abs(p_ref)) < 1e-7
    assert np.array_equal(got.x[0], table5_state(mirror=True))        # the states are the model's, offset undone


def test_graph_is_checked(model):
    with pytest.raises(ValueError, match="graph = 'jit': must be 'auto', 'compiled' or 'sx'"):
        run_strain_path(model, table5_state(), [CASES["ramp"][0]], graph="jit")


def test_without_a_compiler_auto_runs_on_sx_and_compiled_refuses(no_compiled_c):
    from symgran.runtime.compile import CompileError
    from symgran.runtime import Model
    m = Model("granular")
    steps = [CASES["constant shear"][0]]
    with pytest.warns(RuntimeWarning, match="using the generated numpy kernels instead"):
        tr = run_strain_path(m, table5_state(), steps, samples=20)
    assert np.all(np.isfinite(tr.x))
    with pytest.raises(CompileError):
        run_strain_path(m, table5_state(), steps, samples=20, graph="compiled")


def test_calls_at_one_point_share_one_external_call_and_others_do_not(model):
    ext = model.casadi_externals()
    x, y, L, p = ca.SX.sym("x", 8), ca.SX.sym("y", 8), ca.SX.sym("L", 9), ca.SX.sym("p", len(model.parameter_names))
    assert ext.one_point([("rhs", (x, L, p)), ("stress", (x, p))]) is not None
    assert ext.one_point([("rhs", (x, L, p)), ("stress", (y, p))]) is None          # T read elsewhere
    assert ext.one_point([("rhs", (x, L, p)), ("energetics", (x, 2 * L, p))]) is None
    assert ext.one_point([("rhs", (x, L, p))]) is None                              # one call: ext_rhs
    # shared or not, the values and blocks are the same numbers
    calls = [("rhs", (x, L, p)), ("stress", (x, p)), ("energetics", (x, L, p))]
    shared = ext.shared_blocks(calls)
    rng = np.random.default_rng(1)
    xv, Lv, pv = table5_state(), rng.uniform(-1, 1, 9), model.parameters()
    for (kind, args), merged in zip(calls, ext.values(calls)):
        alone = ext.values([(kind, args)])[0]
        f = ca.Function("f", [x, L, p], [merged - alone] + [a - b for a, b in zip(ext.blocks(kind, args, shared),
                                                                               ext.blocks(kind, args))])
        assert all(np.max(np.abs(np.array(r))) == 0.0 for r in f(xv, Lv, pv)), kind


def test_L_columns_on_the_grid_are_the_prescribed_and_coupled_L(model):
    """L at each output, evaluated in blocks (the last one padded): Fig. 1's L(t) and Fig. 6's L12 = u'/H."""
    tr = paper.fig1(model, a1_values=(0.02,))[0.02]                 # 2 x 1000 outputs: blocks of 256
    J = 1 + 0.1 * (np.cos(np.pi * tr.t) - 1)
    rate = -0.1 * np.pi * np.sin(np.pi * tr.t) / J / 3
    for name in ("L11", "L22", "L33"):
        np.testing.assert_allclose(tr.columns[name], rate, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(tr.columns["L12"], 0.0)
    tr = paper.fig6(model, samples=700)["block"]
    np.testing.assert_allclose(tr.columns["L12"], tr.columns["udot"] / 0.05, rtol=1e-13)


# -- mixed control: IDAS's DAE, with the stress rate (dT/dx) f ------------------------------------

def _mixed_step(model, externals, held, step, alpha=10.0):
    from symgran.drivers.mixed import _Step
    from symgran.drivers.rates import FreeDirections
    fd = FreeDirections.for_held(held, model.stress_names)
    targets = [lambda t, v0, v=v: v0 + v + 10.0 * t for v in range(len(fd.names))]   # ramped, so d/dt counts
    return _Step(model, externals, fd, step, targets, len(model.parameter_names), 200, alpha, {})


def _p_full(form, P, t_a, delta):
    from symgran.drivers.mixed import _BoundStep
    return _BoundStep(form, form.L_values, np.arange(form.n_held, dtype=float)).p_full(P, t_a, delta)


def _dae_jacobians(dae):
    """(ode, alg, and their d/dtau, d/dx, d/dz, d/dp) of one branch's DAE, SX dict or compiled oracle."""
    outs = ["ode", "alg"] + [f"jac:{o}:{i}" for o in ("ode", "alg") for i in ("t", "x", "z", "p")]
    if isinstance(dae, dict):
        f = ca.Function("ref", [dae["t"], dae["x"], dae["z"], dae["p"]],
                        [dae["ode"], dae["alg"]] + [ca.jacobian(dae[o], dae[i]) for o in ("ode", "alg")
                                                    for i in ("t", "x", "z", "p")])
        return lambda t, x, z, p: f(t, x, z, p)
    J = dae.factory("J", ca.dyn_in(), outs)
    return lambda t, x, z, p: J(t, x, z, p, ca.DM(0, 1))


@pytest.mark.parametrize("held", [("T11", "T22", "T33"), ("T22",), ("p",)])
def test_the_mixed_dae_jacobian_is_casadi_ad_of_the_sx_dae(model, P, held):
    """Every block of both branches (or the smooth one): d(ode, alg)/d(tau, x, z, p)."""
    step = StrainStep(1.0, ramp([0, 1e-3, 0, 0, 0, 0, 0, 0, 0], [0, -1e-3, 0, 0, 0, 0, 0, 0, 0], 0.0, 1.0))
    ref, got = _mixed_step(model, None, held, step), _mixed_step(model, model.casadi_externals(), held, step)
    X, T = _points(None, n=3)
    rng = np.random.default_rng(4)
    p_full = _p_full(ref, P, 0.3, 2.0)
    assert ref.branches == got.branches == (1.0, -1.0)       # each of these frees a volumetric rate
    for sigma in ref.branches:
        a, b = _dae_jacobians(got.dae(sigma)), _dae_jacobians(ref.dae(sigma))
        for x, t in zip(X, T):
            z = rng.uniform(-1e-3, 1e-3, len(held))
            for k, (u, v) in enumerate(zip(a(t, x, z, p_full), b(t, x, z, p_full))):
                assert _relative(u, v) < 1e-8, (held, sigma, k)


def test_a_wrong_stress_rate_block_is_caught(model, P, monkeypatch):
    ext = model.casadi_externals()
    break_block(monkeypatch, ext, ("stress_rate", 0))
    step = StrainStep(1.0, constant([0, 1e-3, 0, 0, 0, 0, 0, 0, 0]))
    # without the drift term, whose dT/dx would hide a wrong d(Tdot)/dx
    ref, got = _mixed_step(model, None, ("T22",), step, 0.0), _mixed_step(model, ext, ("T22",), step, 0.0)
    x, z, p_full = _points(None)[0][0], np.array([1e-4]), _p_full(ref, P, 0.0, 1.0)
    assert ref.L_values is not None and p_full[len(P) + 2:len(P) + 11].tolist() == ref.L_values.tolist()
    alg_x, sigma = 7, 1.0                                # jac:alg:x, the compaction branch
    assert _relative(_dae_jacobians(got.dae(sigma))(0.5, x, z, p_full)[alg_x],
                     _dae_jacobians(ref.dae(sigma))(0.5, x, z, p_full)[alg_x]) > 1e-3


def test_stress_rate_is_casadi_ad_of_the_stress_times_the_rhs(model, P):
    """The generated (dT/dx) f and its Jacobians against CasADi AD of the SX graphs."""
    g = model.casadi_graphs()
    x, L, p = ca.SX.sym("x", 8), ca.SX.sym("L", 9), ca.SX.sym("p", len(P))
    r = g.stress_rate_expr(x, L, p)
    ref = ca.Function("r", [x, L, p], [r, ca.jacobian(r, x), ca.jacobian(r, L), ca.jacobian(r, p)])
    X, _ = _points(None, n=4)
    rng = np.random.default_rng(6)
    for xv in X[:, :8]:
        Lv = rng.uniform(-1, 1, 9)
        got = model.numpy.stress_rate_jac(xv, Lv, P)
        np.testing.assert_allclose(model.numpy.stress_rate(xv, Lv, P), got[0], rtol=1e-12)
        for k, (u, v) in enumerate(zip(got, ref(xv, Lv, P))):
            v = np.array(v).reshape(u.shape)
            floor = np.max(np.abs(got[0])) / np.where(P != 0, np.abs(P), 1.0) if k == 3 else 0.0
            scale = np.maximum(np.max(np.abs(v), axis=0), floor) + 1e-300
            assert np.max(np.abs(u - v) / scale) < 1e-8, k


def test_fig5_on_the_compiled_dae_agrees_with_the_sx_dae(model):
    a = paper.fig5(model, graph="sx")["ramp"]
    b = paper.fig5(model, graph="compiled")["ramp"]
    assert a.t.shape == b.t.shape
    err = np.max(np.abs(_columns(b) - _columns(a)), axis=0) / np.max(np.abs(_columns(a)), axis=0)
    assert np.all(err < 1e-8), err        # rtol 1e-12 on both


def test_a_jacobian_with_dense_rows_is_casadis_own():
    """Rows that read more than DENSE_ROW variables (a structure's sums) are taken alone: the
    Jacobian is CasADi's, the same sparsity and the same values, its rows in their order."""
    v = ca.SX.sym("v", 3 * DENSE_ROW)
    n = v.numel()
    e = ca.vertcat(ca.sum1(ca.sin(v)), *[v[i] * v[i + 1] for i in range(n - 1)], ca.sum1(v ** 2) * v[0])
    J, reference = sparse_jacobian(e, v), ca.jacobian(e, v)
    assert J.sparsity() == reference.sparsity()
    x = np.random.default_rng(1).normal(size=n)
    a, b = (np.array(ca.Function("f", [v], [M])(x)) for M in (J, reference))
    assert np.max(np.abs(a - b)) <= 1e-14 * np.max(np.abs(b)) and np.any(a != 0)
