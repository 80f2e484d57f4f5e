"""Check results: each verification returns one instead of raising deep inside."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

__all__ = ["CheckResult", "PASS", "FAIL", "NOT_PROVED"]

PASS, FAIL, NOT_PROVED = "pass", "fail", "not-proved"


@dataclass
class CheckResult:
    name: str
    kind: str              # "symbolic" or "numerical"
    status: str            # pass | fail | not-proved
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
