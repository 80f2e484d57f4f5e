"""Verification of derived models: symbolic proofs and numerical checks of generated code."""
from .result import FAIL, NOT_PROVED, PASS, CheckResult
from .run import format_report, verify

__all__ = ["CheckResult", "PASS", "FAIL", "NOT_PROVED", "verify", "format_report"]
