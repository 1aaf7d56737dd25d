"""What commissioning reports: findings with their evidence, and the corrections."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any


class Status(StrEnum):
    """A check's verdict."""

    OK = "ok"
    PROBLEM = "problem"
    NO_EXCITATION = "not enough excitation"
    MISSING = "no data"
    """An input the check needs is not mapped, or has no usable value in the drive."""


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


def margin(estimate: float, se: float, limit: float) -> float:
    """How many standard errors `estimate` is inside `limit` (the t-statistic of a check
    that passed: a confidence in the pass, not in a deviation)."""
    return (limit - abs(estimate)) / se if se > 0 else math.inf


def bias_finding(
    name: str,
    bias: float,
    se: float,
    limit: float,
    seconds: float,
    text: str,
    evidence: dict[str, Any],
) -> Finding:
    """Input `name`'s bias (SI) with its standard error `se`: a problem beyond `limit` and
    T_MIN standard errors, corrected by the offset -bias."""
    t_stat = bias / se if se > 0 else math.inf
    problem = abs(bias) > limit and abs(t_stat) > T_MIN
    return Finding(
        f"{name}.bias",
        (name,),
        Status.PROBLEM if problem else Status.OK,
        text,
        evidence,
        confidence(t_stat if problem else margin(bias, se, limit), seconds),
        (Correction(name, offset=-bias, why=text),) if problem else (),
    )
