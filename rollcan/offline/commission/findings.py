"""What commissioning reports: findings with their evidence, and the corrections."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any


class Status(StrEnum):
    """A check's verdict."""

    OK = "ok"
    PROBLEM = "problem"
    NO_EXCITATION = "not enough excitation"
    MISSING = "not mapped"


@dataclass(frozen=True)
class Correction:
    """A change to one input's mapping: SI = factor * (old SI) + offset, or its signal
    taken from another input's (`signal_of`: a swap); `why`: the evidence in words."""

    input: str
    factor: float = 1.0
    offset: float = 0.0
    signal_of: str | None = None
    period: float | None = None
    why: str = ""


@dataclass
class Finding:
    """One check of one or more inputs: its verdict, evidence figures and confidence
    ("high", "medium", "low"; "" where nothing was found either way)."""

    check: str
    inputs: tuple[str, ...]
    status: Status
    message: str
    evidence: dict[str, Any] = field(default_factory=dict)
    confidence: str = ""
    corrections: tuple[Correction, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        out = asdict(self)
        out["status"] = str(self.status)
        out["inputs"] = list(self.inputs)
        out["corrections"] = [asdict(c) for c in self.corrections]
        return out


def confidence(t_stat: float, seconds: float) -> str:
    """How sure a finding is from its test statistic (estimate / standard error) and how
    much of the drive it rests on."""
    if abs(t_stat) >= 10 and seconds >= 20:
        return "high"
    if abs(t_stat) >= 4 and seconds >= 10:
        return "medium"
    return "low"


T_MIN = 4.0
"""An offset or bias is a finding only this many standard errors from zero."""


def bias_finding(
    name: str,
    bias: float,
    t_stat: float,
    limit: float,
    seconds: float,
    text: str,
    evidence: dict[str, Any],
) -> Finding:
    """Input `name`'s bias (SI, `t_stat` standard errors from zero): a problem beyond
    `limit` and T_MIN standard errors, corrected by the offset -bias."""
    problem = abs(bias) > limit and abs(t_stat) > T_MIN
    return Finding(
        f"{name}.bias",
        (name,),
        Status.PROBLEM if problem else Status.OK,
        text,
        evidence,
        confidence(t_stat, seconds),
        (Correction(name, offset=-bias, why=text),) if problem else (),
    )
