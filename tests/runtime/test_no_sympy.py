"""Runtime code imports only generated code: no SymPy at run time."""
import subprocess
import sys

SCRIPT = """
import sys
import numpy as np
from symgran import Model
from symgran.calibrate import table5_state, simple_shear_L
m = Model("granular")
m.rhs_jac(table5_state(), simple_shear_L(0.7), m.parameters())
m.casadi_functions()["rhs"](table5_state(), simple_shear_L(0.7), m.parameters())
bad = sorted(k for k in sys.modules if k == "sympy" or k.startswith("sympy."))
print("SYMPY:" + ",".join(bad))
"""


def test_runtime_and_calibration_do_not_import_sympy():
    r = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith("SYMPY:"), r.stdout


def test_the_check_detects_a_sympy_import():
    r = subprocess.run([sys.executable, "-c", "import sympy\n" + SCRIPT], capture_output=True, text=True)
    assert "SYMPY:sympy" in r.stdout
