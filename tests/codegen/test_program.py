"""with_jacobians: forward-mode derivatives through a program's intermediates, against sympy.diff,
and finite at kinks where the chain rule of sympy.diff is not."""
import numpy
import pytest
import sympy as sp

from generated.granular_numpy import _pospow
from symgran.codegen import program as program_module
from symgran.codegen.numpy_printer import SymgranNumPyPrinter
from symgran.codegen.program import program_from, with_jacobians
from symgran.symbolic.guards import PosPow
from tests.codegen.sympy_chain_rule import sympy_chain_rule


def _evaluate(prog, block, values):
    env = dict(values)
    for s, e in prog.assignments:
        env[s] = e.subs(env)
    return [sp.sympify(e).subs(env) for e in prog.block(block).exprs]


def test_a_block_output_that_is_a_bare_intermediate_keeps_its_derivative():
    """cse makes a repeated subexpression an intermediate w, and a block output may be w itself
    (as in energetics = (P, R, P - R)); a Symbol is a SymPy Boolean, which once read as a branch
    condition gave that row a zero derivative."""
    x, y = sp.symbols("x y", real=True)
    P, R = sp.sin(x) * y ** 2 + sp.exp(x * y), sp.cos(x * y) + x ** 3
    exprs = [P, R, P - R]
    prog = with_jacobians(program_from({"e": ((3,), exprs)}), [("e", [x, y], "jac")])
    assert any(isinstance(e, sp.Symbol) for e in prog.block("e").exprs)     # the case under test
    at = {x: sp.Rational(3, 10), y: sp.Rational(-7, 10)}
    got = _evaluate(prog, "jac", at)
    want = [sp.diff(e, v).subs(at) for e in exprs for v in (x, y)]
    assert all(abs(sp.N(g - w, 30)) < 1e-25 for g, w in zip(got, want)), (got, want)
    assert all(w != 0 for w in want)


def test_branch_conditions_have_no_derivative():
    x = sp.Symbol("x", real=True)
    prog = with_jacobians(program_from({"g": ((1,), [sp.Piecewise((x ** 2, x > 0), (-x, True))])}),
                          [("g", [x], "jac")])
    assert sp.N(_evaluate(prog, "jac", {x: sp.Rational(1, 2)})[0]) == 1.0
    assert sp.N(_evaluate(prog, "jac", {x: -sp.Rational(1, 2)})[0]) == -1.0


# -- the kink-safe rules on a program: finite where the function is ------------------------------------------


def _run_numpy(prog, block, values):
    """The program as the numpy module prints it, evaluated at ``values`` (symbol -> float)."""
    printer = SymgranNumPyPrinter()
    env = {"numpy": numpy, "_pospow": _pospow, **{s.name: numpy.float64(v) for s, v in values.items()}}
    with numpy.errstate(all="ignore"):
        for s, e in prog.assignments:
            env[s.name] = eval(printer.doprint(e), env)
        return numpy.array([eval(printer.doprint(e), env) for e in prog.block(block).exprs], dtype=float)


# the case: mu(I*) = mu1 + (mu2 - mu1) n^a / ((I0 s)^a + n^a) as ratio_law writes it, n = q (a
# norm, 0 at D' = 0), selected by n > 0; and a guard whose argument's tangent is infinite where it is 0
q, s_ = sp.symbols("q s", real=True)
alpha = sp.Symbol("alpha", positive=True)
n = sp.Rational(16, 25) * PosPow(q ** 2, sp.Rational(1, 2))
MU = sp.Piecewise(((n ** alpha + (3 * s_) ** alpha / 2) / ((3 * s_) ** alpha + n ** alpha), n > 0),
                  (sp.Rational(1, 2), True))
GUARD = PosPow(sp.log(s_ ** 2), 2) + PosPow(sp.log(s_ ** 2), 3)


@pytest.mark.parametrize("rule", ["kink-safe", "sympy chain rule"])
@pytest.mark.parametrize("case", ["mu at D' = 0", "guard of log at 0"])
def test_program_jacobians_are_finite_at_the_kink_and_the_old_chain_rule_is_not(monkeypatch, rule, case):
    if rule == "sympy chain rule":
        monkeypatch.setattr(program_module, "tangent", sympy_chain_rule)
    expr, at = {"mu at D' = 0": (MU, {q: 0.0, s_: 0.3, alpha: 0.5}),
                "guard of log at 0": (GUARD, {q: 0.0, s_: 0.0, alpha: 0.5})}[case]
    prog = with_jacobians(program_from({"g": ((1,), [expr])}), [("g", [q, s_, alpha], "jac")])
    value = _run_numpy(prog, "g", at)
    jac = _run_numpy(prog, "jac", at)
    assert numpy.all(numpy.isfinite(value))
    if rule == "kink-safe":
        assert numpy.all(numpy.isfinite(jac)), jac
    else:
        assert not numpy.all(numpy.isfinite(jac))     # what the check "finite at singular points" catches


@pytest.mark.parametrize("case", ["mu", "guard"])
def test_program_jacobians_match_sympy_where_smooth(case):
    expr = {"mu": MU, "guard": GUARD}[case]
    at = {q: 0.7, s_: 1.9, alpha: 0.5}
    prog = with_jacobians(program_from({"g": ((1,), [expr])}), [("g", [q, s_, alpha], "jac")])
    want = [float(sp.diff(expr, v).subs(at)) for v in (q, s_, alpha)]
    numpy.testing.assert_allclose(_run_numpy(prog, "jac", at), want, rtol=1e-13)
