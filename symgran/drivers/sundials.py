"""What a SUNDIALS integrator's failure flag means, in words, for a failure report.

CasADi reports a failed CVODES or IDAS call as ``.../cvodes_interface.cpp:403: CVode returned
"CV_TOO_MUCH_WORK". Consult CVODES documentation.``: the flag is the information, the rest
points at CasADi's source.  ``said`` keeps the flag (which users search for) and says what it
means for a material-point run, from the SUNDIALS user guides' descriptions of the flags.
"""
from __future__ import annotations

import re

__all__ = ["said"]

_RETURNED = re.compile(r'(\w+) returned "([A-Z][A-Z_]+)"')    # as CasADi writes it, quotes and all

_NOT_FINITE = "the rates were not finite real numbers (NaN or inf) at the states it tried"
_TOO_MUCH_WORK = ("it took max_num_steps internal steps without reaching the next output (a rate that grows "
                  "without bound, or a transient far faster than the outputs)")
_ERROR_TEST = "its local error test failed repeatedly, down to the smallest step it can take"
_CONVERGENCE = "the Newton iteration of its implicit step failed repeatedly, down to the smallest step"
_LINEAR = "its linear solver failed (a singular or non-finite Jacobian)"

MEANINGS = {
    "CV_TOO_MUCH_WORK": _TOO_MUCH_WORK, "IDA_TOO_MUCH_WORK": _TOO_MUCH_WORK,
    "CV_TOO_MUCH_ACC": "the accuracy asked for (rtol, atol) is beyond double precision",
    "IDA_TOO_MUCH_ACC": "the accuracy asked for (rtol, atol) is beyond double precision",
    "CV_ERR_FAILURE": _ERROR_TEST, "IDA_ERR_FAIL": _ERROR_TEST,
    "CV_CONV_FAILURE": _CONVERGENCE, "IDA_CONV_FAIL": _CONVERGENCE,
    "CV_LSETUP_FAIL": _LINEAR, "CV_LSOLVE_FAIL": _LINEAR, "IDA_LSETUP_FAIL": _LINEAR, "IDA_LSOLVE_FAIL": _LINEAR,
    "CV_RHSFUNC_FAIL": _NOT_FINITE, "CV_FIRST_RHSFUNC_ERR": _NOT_FINITE, "CV_REPTD_RHSFUNC_ERR": _NOT_FINITE,
    "CV_UNREC_RHSFUNC_ERR": _NOT_FINITE, "IDA_RES_FAIL": _NOT_FINITE, "IDA_REP_RES_ERR": _NOT_FINITE,
    "IDA_FIRST_RES_FAIL": _NOT_FINITE,
    "IDA_NO_RECOVERY": "the initial-condition solve could not recover from a failed residual evaluation",
}


def said(exc: BaseException) -> str:
    """One line for a failed integrator call: ``CVode returned CV_TOO_MUCH_WORK: it took ...``,
    or the error's first line when it carries no flag as CasADi writes it (so a line already
    said passes through unchanged)."""
    text = str(exc)
    found = _RETURNED.search(text)
    if found is None:
        return text.splitlines()[0] if text.strip() else type(exc).__name__
    who, flag = found.groups()
    meaning = MEANINGS.get(flag)
    return f"{who} returned {flag}" + (f": {meaning}" if meaning else "")
