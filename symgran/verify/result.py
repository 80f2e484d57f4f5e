"""Check results: each verification returns one instead of raising deep inside."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

__all__ = ["CheckResult", "PASS", "FAIL", "NOT_PROVED", "NOT_RUN"]

PASS, FAIL, NOT_PROVED = "pass", "fail", "not-proved"
#: an optional check whose tool is absent (no C compiler): reported with the reason, not a failure
NOT_RUN = "not-run"


@dataclass
class CheckResult:
    name: str
    kind: str              # "symbolic" or "numerical"
    status: str            # pass | fail | not-proved | not-run
    worst: float | None = None
    where: str = ""        # counterexample, branch, or the factor not proved
    detail: str = ""
    seconds: float = 0.0
    data: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return self.status == PASS

    def to_dict(self) -> dict:
        return asdict(self)
