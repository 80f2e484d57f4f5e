"""The numpy, CasADi and C printers: coverage of the model's nodes, unsupported nodes, numeric agreement."""
import dataclasses
from pathlib import Path

import casadi
import numpy
import pytest
import sympy as sp

from generated.granular_casadi import _pospow as ca_pospow
from generated.granular_numpy import _pospow as np_pospow
from symgran.codegen.casadi_printer import FUNCTION_TABLE, CasadiPrinter, UnsupportedNode
from symgran.codegen.numpy_printer import SymgranNumPyPrinter
from symgran.codegen.programs import build_programs
from symgran.symbolic.derive import derive
from symgran.symbolic.guards import PosPow
from symgran.symbolic.loader import load_model_spec

ROOT = Path(__file__).resolve().parents[2]

x, y = sp.symbols("x y")


# -- (a) every node of the granular model's programs is printable ----------------------------


@pytest.fixture(scope="module")
def program_set():
    spec = load_model_spec(ROOT / "derivations" / "granular.py")
    return build_programs(derive(spec))


@pytest.fixture(scope="module")
def program_expressions(program_set):
    progs = [getattr(program_set, f.name) for f in dataclasses.fields(program_set) if f.name != "laws"]
    progs += list(program_set.laws.values())
    assert len(progs) > 8 and program_set.laws
    return [e for p in progs for e in p.expressions()]


@pytest.fixture(scope="module")
def nodes_by_class(program_expressions):
    """One representative node per SymPy class, plus every ExprCondPair with its Piecewise parent."""
    reps, pairs_in_piecewise, pairs_seen = {}, 0, 0
    for e in program_expressions:
        for node in sp.preorder_traversal(e):
            reps.setdefault(type(node), node)
            if isinstance(node, sp.Piecewise):
                pairs_in_piecewise += len(node.args)
            if isinstance(node, sp.functions.elementary.piecewise.ExprCondPair):
                pairs_seen += 1
    return reps, pairs_in_piecewise, pairs_seen


def _has_print_method_on_mro(cls):
    return any(hasattr(CasadiPrinter, f"_print_{c.__name__}") for c in cls.__mro__)


@pytest.mark.slow
def test_model_programs_use_the_expected_node_kinds(nodes_by_class):
    names = {c.__name__ for c in nodes_by_class[0]}
    # the guard and the branch rules are really exercised by the model
    assert {"PosPow", "Piecewise", "Pow", "Add", "Mul", "Symbol"} <= names


def test_every_model_node_class_is_covered_by_the_casadi_printer(nodes_by_class):
    reps, _, _ = nodes_by_class
    supported = CasadiPrinter.supported_node_names()
    uncovered = sorted(c.__name__ for c in reps
                       if c.__name__ not in supported and not _has_print_method_on_mro(c)
                       and c is not sp.functions.elementary.piecewise.ExprCondPair)
    assert uncovered == []
    # functions without a rule of their own (unlike PosPow, Piecewise) must be in the table,
    # since the generic _print_Function rule rejects the rest
    for c in reps:
        if issubclass(c, sp.Function) and not hasattr(CasadiPrinter, f"_print_{c.__name__}"):
            assert c.__name__ in FUNCTION_TABLE, c.__name__


def test_every_distinct_model_node_prints_with_casadi(nodes_by_class):
    reps, pairs_in_piecewise, pairs_seen = nodes_by_class
    printer = CasadiPrinter()
    failures = []
    for cls, node in reps.items():
        if cls is sp.functions.elementary.piecewise.ExprCondPair:
            continue  # only ever printed through its Piecewise (checked below)
        try:
            out = printer.doprint(node)
        except Exception as exc:  # pragma: no cover - reported by the assert
            failures.append(f"{cls.__name__}: {exc}")
            continue
        assert isinstance(out, str) and out
    assert failures == []
    # every ExprCondPair in the programs is an argument of a Piecewise, never free-standing
    assert pairs_seen == pairs_in_piecewise


def test_every_model_expression_prints_with_both_printers(program_expressions):
    cp, npp = CasadiPrinter(), SymgranNumPyPrinter()
    for e in program_expressions:
        assert cp.doprint(e)
        assert npp.doprint(e)


# -- (b) unsupported nodes raise at once, naming their type ------------------------------------


@pytest.mark.parametrize("expr, name", [
    (sp.besselj(0, x), "besselj"),
    (sp.Integral(x, x), "Integral"),
    (sp.Integral(sp.exp(x), (x, 0, 1)), "Integral"),
    (sp.gamma(x), "gamma"),
    (sp.sign(x), "sign"),
    (sp.Max(x, y), "Max"),
    (sp.exp(sp.besselj(1, x)) + 1, "besselj"),            # nested inside supported nodes
    (sp.Piecewise((sp.erf(x), x > 0), (0, True)), "erf"),  # inside a branch
])
def test_unsupported_node_raises_naming_its_type(expr, name):
    with pytest.raises(UnsupportedNode) as info:
        CasadiPrinter().doprint(expr)
    assert name in str(info.value)


def test_unsupported_node_is_a_not_implemented_error():
    assert issubclass(UnsupportedNode, NotImplementedError)


def test_piecewise_without_final_true_branch_is_unsupported():
    with pytest.raises(UnsupportedNode, match="final True"):
        CasadiPrinter().doprint(sp.Piecewise((x, x > 0)))


# -- (c) numeric agreement of both printers with SymPy -----------------------------------------


def eval_numpy(expr, xv, yv):
    src = SymgranNumPyPrinter().doprint(expr)
    with numpy.errstate(all="ignore"):  # unselected branches may be non-finite by design
        out = eval(src, {"numpy": numpy, "_pospow": np_pospow},
                   {"x": numpy.asarray(xv, dtype=float), "y": numpy.asarray(yv, dtype=float)})
    return numpy.broadcast_to(numpy.asarray(out, dtype=float), numpy.shape(xv))


def eval_casadi(expr, xv, yv):
    src = CasadiPrinter().doprint(expr)
    X, Y = casadi.SX.sym("x"), casadi.SX.sym("y")
    out = eval(src, {"ca": casadi, "_pospow": ca_pospow}, {"x": X, "y": Y})
    f = casadi.Function("f", [X, Y], [casadi.SX(out)])
    return numpy.array([float(f(a, b)) for a, b in zip(numpy.ravel(xv), numpy.ravel(yv))])


def eval_sympy(expr, xv, yv):
    """SymPy's own value, at 30 digits, at the exact binary values of the points."""
    out = []
    for a, b in zip(numpy.ravel(xv), numpy.ravel(yv)):
        v = expr.xreplace({x: sp.Float(float(a), 30), y: sp.Float(float(b), 30)}).evalf(30)
        out.append(complex(v))
    out = numpy.array(out)
    assert numpy.all(out.imag == 0), (expr, out)
    return out.real


def random_expr(rng, depth):
    """A random small expression in x, y, positive wherever x, y > 0 (so log/sqrt/powers are real)."""
    def rational():
        return sp.Rational(int(rng.integers(1, 10)), int(rng.integers(1, 8)))

    if depth == 0 or rng.random() < 0.15:
        return [x, y, rational()][int(rng.integers(0, 3))]
    a = random_expr(rng, depth - 1)
    op = ["add", "mul", "div", "exp", "log", "sqrt", "pow", "tan", "pospow", "piecewise"][int(rng.integers(0, 10))]
    if op == "add":
        return a + random_expr(rng, depth - 1)
    if op == "mul":
        return a * random_expr(rng, depth - 1)
    if op == "div":
        return a / random_expr(rng, depth - 1)
    if op == "exp":
        return sp.exp(a / (1 + a))
    if op == "log":
        return sp.log(1 + a)
    if op == "sqrt":
        return sp.sqrt(a)
    if op == "pow":
        p = int(rng.choice([-3, -2, -1, 1, 2, 3, 5]))
        q = int(rng.choice([2, 3, 4]))
        return a ** sp.Rational(p, q)
    if op == "tan":
        return sp.tan(a / (1 + a))  # argument in (0, 1): away from the poles
    if op == "pospow":
        k = [sp.Integer(1), sp.Integer(2), sp.Rational(1, 2), sp.Rational(3, 2), sp.Rational(1, 3)][int(rng.integers(0, 5))]
        return PosPow(a - rational(), k) + sp.Rational(1, 2)
    b = random_expr(rng, depth - 1)
    cond = [x > rational(), x > y, a > rational(), y <= rational()][int(rng.integers(0, 4))]
    return sp.Piecewise((a, cond), (b, True))


def random_case(seed):
    rng = numpy.random.default_rng(seed)
    while True:
        expr = random_expr(rng, 3)
        if expr.is_number or sp.count_ops(expr) < 3:
            continue  # too trivial to test a printer
        pts = rng.uniform(0.25, 3.0, size=(2, 6))
        ref = eval_sympy(expr, *pts)
        if numpy.all(numpy.isfinite(ref)) and numpy.all(numpy.abs(ref) < 1e100) and numpy.all(
                (ref == 0) | (numpy.abs(ref) > 1e-100)):
            return expr, pts, ref


RANDOM_SEEDS = list(range(20))


@pytest.mark.parametrize("seed", RANDOM_SEEDS)
def test_random_expressions_agree_with_sympy(seed):
    expr, (xv, yv), ref = random_case(seed)
    got_np = eval_numpy(expr, xv, yv)
    got_ca = eval_casadi(expr, xv, yv)
    numpy.testing.assert_allclose(got_np, ref, rtol=1e-12, atol=1e-300, err_msg=f"numpy: {expr}")
    numpy.testing.assert_allclose(got_ca, ref, rtol=1e-12, atol=1e-300, err_msg=f"casadi: {expr}")


def test_random_expressions_cover_the_requested_constructs():
    kinds = set()
    for seed in RANDOM_SEEDS:
        expr, _, _ = random_case(seed)
        for node in sp.preorder_traversal(expr):
            kinds.add(type(node).__name__)
            if isinstance(node, sp.Pow) and node.exp.is_Rational and not node.exp.is_Integer:
                kinds.add("rational power")
    assert {"exp", "log", "tan", "Piecewise", "PosPow", "Rational", "rational power"} <= kinds


HANDPICKED = [
    sp.exp(x) * sp.log(y) + sp.Rational(2, 7),
    sp.sqrt(x + y) - x ** sp.Rational(1, 3) + y ** sp.Rational(-5, 2),
    sp.tan(x / 3) * y ** sp.Rational(7, 4),
    x ** 2 + x ** 3 / y + x ** 4 - y ** -2 + x ** -1,
    sp.exp(-x * y) / (1 + sp.exp(x)),
    PosPow(x - 1, sp.Rational(3, 2)) + PosPow(1 - y, 2) - PosPow(x - y, 0),
    sp.Piecewise((x ** 2, x > 1), (sp.log(y), y > 1), (sp.Rational(-1, 3), True)),
    sp.Piecewise((x, x >= y), (y, True)) * sp.pi + sp.E,
    sp.Float(0.1) * x + sp.Rational(10 ** 20, 3) * y ** 20 * sp.Rational(1, 10 ** 20),
]


@pytest.mark.parametrize("i", range(len(HANDPICKED)))
def test_handpicked_expressions_agree_with_sympy(i):
    expr = HANDPICKED[i]
    rng = numpy.random.default_rng(100 + i)
    xv, yv = rng.uniform(0.2, 2.5, size=(2, 8))
    ref = eval_sympy(expr, xv, yv)
    numpy.testing.assert_allclose(eval_numpy(expr, xv, yv), ref, rtol=1e-12, atol=1e-300)
    numpy.testing.assert_allclose(eval_casadi(expr, xv, yv), ref, rtol=1e-12, atol=1e-300)


# (expression, x, y, expected): the unselected branch or guard is non-finite at the point.
NONFINITE_UNSELECTED = [
    (sp.Piecewise((1 / x, x > 0), (0, True)), 0.0, 0.0, 0.0),
    (sp.Piecewise((1 / x, x > 0), (0, True)), -1.0, 0.0, 0.0),
    (sp.Piecewise((1 / x, x > 0), (0, True)), 4.0, 0.0, 0.25),
    (sp.Piecewise((sp.log(x), x > 0), (1, True)), 0.0, 0.0, 1.0),
    (sp.Piecewise((sp.log(x), x > 0), (1, True)), -2.0, 0.0, 1.0),
    (sp.Piecewise((sp.sqrt(x), x > 0), (x ** 2, True)), -2.0, 0.0, 4.0),
    (sp.Piecewise((x ** sp.Rational(1, 3), x > 0), (0, True)), -8.0, 0.0, 0.0),
    (sp.Piecewise((x / y, y > 0), (0, True)), 0.0, 0.0, 0.0),
    (sp.Piecewise((sp.exp(1 / x), x > 0), (2, True)), 0.0, 0.0, 2.0),
    (sp.Piecewise((1 / x, x > 0), (sp.Piecewise((1 / y, y > 0), (7, True)), True)), 0.0, 0.0, 7.0),
    (sp.Piecewise((1 / (x - 1), x > 1), (1 / (1 - x), x < 1), (5, True)), 1.0, 0.0, 5.0),
    (PosPow(x, -1), 0.0, 0.0, 0.0),
    (PosPow(x, sp.Rational(-1, 2)), -1.0, 0.0, 0.0),
    (PosPow(x, sp.Rational(1, 2)), -1.0, 0.0, 0.0),
    (PosPow(x, sp.Rational(1, 3)) * y, -8.0, 2.0, 0.0),
    (PosPow(x, 0), 0.0, 0.0, 0.0),
    (sp.diff(PosPow(x, sp.Rational(1, 2)), x), 0.0, 0.0, 0.0),   # guarded_sqrt'(0) = 0, not inf
]


@pytest.mark.parametrize("expr, xv, yv, expected", NONFINITE_UNSELECTED)
def test_unselected_nonfinite_branch_does_not_leak(expr, xv, yv, expected):
    ref = eval_sympy(expr, [xv], [yv])
    assert ref[0] == pytest.approx(expected, rel=1e-15, abs=0)
    got_np = eval_numpy(expr, [xv], [yv])[0]
    got_ca = eval_casadi(expr, [xv], [yv])[0]
    assert numpy.isfinite(got_np) and numpy.isfinite(got_ca)
    assert got_np == pytest.approx(expected, rel=1e-15, abs=0)
    assert got_ca == pytest.approx(expected, rel=1e-15, abs=0)



@pytest.mark.parametrize("cond", [sp.And(x > 0, y > 0), sp.Or(x > 1, y > 1), sp.Not(x > y)])
def test_two_argument_logic_agrees(cond):
    expr = sp.Piecewise((x + y, cond), (x - y, True))
    xv, yv = numpy.array([0.5, -0.5, 2.0, 0.3]), numpy.array([0.7, 0.2, -1.0, 0.1])
    ref = eval_sympy(expr, xv, yv)
    numpy.testing.assert_allclose(eval_numpy(expr, xv, yv), ref, rtol=1e-15)
    numpy.testing.assert_allclose(eval_casadi(expr, xv, yv), ref, rtol=1e-15)


@pytest.mark.parametrize("cond", [sp.And(x > 0, y > 0, x < y), sp.Or(x > 2, y > 2, x < -1)])
def test_three_argument_logic_prints_with_casadi(cond):
    expr = sp.Piecewise((x + y, cond), (x - y, True))
    assert len(cond.args) == 3
    xv, yv = numpy.array([0.5, 0.7, 3.0, -2.0]), numpy.array([0.7, 0.2, 0.0, 0.1])
    ref = eval_sympy(expr, xv, yv)
    numpy.testing.assert_allclose(eval_numpy(expr, xv, yv), ref, rtol=1e-15)  # numpy side is fine
    numpy.testing.assert_allclose(eval_casadi(expr, xv, yv), ref, rtol=1e-15)


# -- (d) the C printer: the same cases, compiled once ----------------------------------------------

C_LOGIC = [sp.Piecewise((x + y, c), (x - y, True)) for c in
           (sp.And(x > 0, y > 0), sp.Or(x > 1, y > 1), sp.Not(x > y), sp.And(x > 0, y > 0, x < y))]


@pytest.fixture(scope="module")
def c_functions(tmp_path_factory):
    """Every test expression as ``double e_k(double x, double y)`` in one compiled library."""
    import ctypes

    from symgran.codegen.c_printer import SymgranCPrinter
    from symgran.runtime.compile import compile_source
    exprs = ([random_case(s)[0] for s in RANDOM_SEEDS] + HANDPICKED + [e for e, *_ in NONFINITE_UNSELECTED]
             + C_LOGIC)
    printer = SymgranCPrinter()
    text = "#include <math.h>\n" + "".join(f"double e_{k}(double x, double y) {{ return {printer.doprint(e)}; }}\n"
                                           for k, e in enumerate(exprs))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SYMGRAN_CACHE", str(tmp_path_factory.mktemp("cache")))
        lib = ctypes.CDLL(str(compile_source(text, "printer_cases")))
    table = {}
    for k, e in enumerate(exprs):
        fn = getattr(lib, f"e_{k}")
        fn.restype, fn.argtypes = ctypes.c_double, [ctypes.c_double, ctypes.c_double]
        table[e] = fn
    return table


def eval_c(table, expr, xv, yv):
    return numpy.array([table[expr](float(a), float(b)) for a, b in zip(numpy.ravel(xv), numpy.ravel(yv))])


@pytest.mark.parametrize("seed", RANDOM_SEEDS)
def test_c_random_expressions_agree_with_sympy(c_functions, seed):
    expr, (xv, yv), ref = random_case(seed)
    numpy.testing.assert_allclose(eval_c(c_functions, expr, xv, yv), ref, rtol=1e-12, atol=1e-300,
                                  err_msg=f"C: {expr}")


@pytest.mark.parametrize("i", range(len(HANDPICKED)))
def test_c_handpicked_expressions_agree_with_sympy(c_functions, i):
    expr = HANDPICKED[i]
    xv, yv = numpy.random.default_rng(100 + i).uniform(0.2, 2.5, size=(2, 8))
    numpy.testing.assert_allclose(eval_c(c_functions, expr, xv, yv), eval_sympy(expr, xv, yv), rtol=1e-12,
                                  atol=1e-300)


@pytest.mark.parametrize("expr, xv, yv, expected", NONFINITE_UNSELECTED)
def test_c_unselected_nonfinite_branch_does_not_leak(c_functions, expr, xv, yv, expected):
    got = eval_c(c_functions, expr, [xv], [yv])[0]
    assert numpy.isfinite(got) and got == pytest.approx(expected, rel=1e-15, abs=0)


@pytest.mark.parametrize("i", range(len(C_LOGIC)))
def test_c_logic_agrees(c_functions, i):
    xv, yv = numpy.array([0.5, -0.5, 2.0, 0.3, 3.0]), numpy.array([0.7, 0.2, -1.0, 0.1, 0.0])
    numpy.testing.assert_allclose(eval_c(c_functions, C_LOGIC[i], xv, yv), eval_sympy(C_LOGIC[i], xv, yv),
                                  rtol=1e-15)


def test_c_printer_rules():
    from symgran.codegen.c_printer import SymgranCPrinter
    c = SymgranCPrinter()
    assert c.doprint(x ** 3) == "((x)*(x)*(x))"
    assert c.doprint(x ** -2) == "(1.0/((x)*(x)))"
    assert c.doprint(sp.sqrt(x)) == "sqrt(x)"
    assert "pow(x, 0.3" in c.doprint(x ** sp.Rational(3, 10))
    assert c.doprint(PosPow(x, 1)) == "((x) > 0 ? (x) : 0.0)"
    with pytest.raises(NotImplementedError, match="final True"):
        c.doprint(sp.Piecewise((x, x > 0)))
    with pytest.raises(Exception):        # strict: an unknown function is refused, not printed
        c.doprint(sp.besselj(0, x))
    # a model symbol named like a C keyword or a math.h function is renamed, never shadowing it
    assert c.doprint(sp.Symbol("exp") * 2) == "2.0*exp_"
    assert c.doprint(sp.exp(sp.Symbol("y0"))) == "exp(y0_)"
    assert c.doprint(sp.Symbol("double")) == "double_"
