"""with_jacobians: forward-mode derivatives through a program's intermediates, against sympy.diff."""
import sympy as sp

from symgran.codegen.program import program_from, with_jacobians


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
