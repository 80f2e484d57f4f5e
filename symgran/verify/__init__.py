"""Verification of derived models: symbolic proofs and numerical checks of generated code."""
from .result import FAIL, NOT_PROVED, NOT_RUN, PASS, CheckResult
from .run import format_report, verify

__all__ = ["CheckResult", "PASS", "FAIL", "NOT_PROVED", "NOT_RUN", "verify", "format_report"]
