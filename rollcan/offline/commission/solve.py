"""Which inputs' mappings explain the relations that fail: the fewest changes that do.

Each input's mapping factor k (mapped = k * true) is taken from a sign and one of the
unit ratios a mapping of its quantity can get wrong (`UNITS_OF`: km/h or mph for m/s,
deg for rad, g for m/s^2, and the other way round); a wheel pair's left/right swap is a
sign. Every combination of up to `MAX_CHANGES` changed factors is tried; the relations
that the drive can judge must all hold with it. The combination with the fewest changes
wins if it is the only one with that few; otherwise the drive cannot tell which input is
wrong, and nothing is guessed.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from rollcan.offline.commission.relations import POWERS, Relation

UNIT_RATIOS = {
    "km/h for m/s": 3.6,
    "deg for rad": 180.0 / math.pi,
    "g for m/s^2": 1.0 / 9.81,
    "mph for m/s": 1.0 / 0.44704,
}
"""Name -> mapped / true of a mapping that took the first unit for the second."""
UNITS_OF = {
    "v": ("km/h for m/s", "mph for m/s"),
    "yaw_rate": ("deg for rad",),
    "roll_rate": ("deg for rad",),
    "ay_m": ("g for m/s^2",),
    "ax_m": ("g for m/s^2",),
}
"""The unit errors each variable can have: its own quantity's units."""
MAX_CHANGES = 2
SCALED = ("ay_m", "v", "yaw_rate", "ax_m", "roll_rate")
SWAPS = ("swap_rear", "swap_front")


def _candidates(var: str) -> list[tuple[float, str]]:
    """(k, description) of every wrong factor `var` can have."""
    if var in SWAPS:
        return [(-1.0, "left and right swapped")]
    out: list[tuple[float, str]] = []
    signs = (1.0,) if var == "v" else (1.0, -1.0)  # wheel speeds' signs are checked per wheel
    for sign in signs:
        if sign < 0:
            out.append((-1.0, "sign flipped"))
        for name in UNITS_OF[var]:
            ratio = UNIT_RATIOS[name]
            for k, what in ((ratio, name), (1.0 / ratio, inverse_name(name))):
                desc = what if sign > 0 else f"sign flipped and {what}"
                out.append((sign * k, desc))
    return out


def inverse_name(name: str) -> str:
    """'km/h for m/s' -> 'm/s for km/h'."""
    a, b = name.split(" for ")
    return f"{b} for {a}"


@dataclass(frozen=True)
class Solution:
    """The factors found (variable -> (k, description)), or why none was."""

    factors: dict[str, tuple[float, str]]
    consistent: bool
    ambiguous: tuple[dict[str, tuple[float, str]], ...] = ()
    unexplained: bool = False


def _holds(rel: Relation, factors: dict[str, float]) -> bool:
    expected = 1.0
    for var, power in POWERS[rel.name].items():
        expected *= factors.get(var, 1.0) ** power
    return rel.holds_for(expected)


def solve(rels: dict[str, Relation], present: set[str]) -> Solution:
    """The fewest factor changes (of the variables in `present`) under which every usable
    relation holds."""
    judged = [r for r in rels.values() if r.usable]
    variables = [v for v in (*SCALED, *SWAPS) if v in present]
    if all(_holds(r, {}) for r in judged):
        return Solution({}, consistent=True)
    for n in range(1, MAX_CHANGES + 1):
        found = []
        for chosen in itertools.combinations(variables, n):
            for combo in itertools.product(*(_candidates(v) for v in chosen)):
                factors = dict(zip(chosen, combo, strict=True))
                ks = {v: k for v, (k, _) in factors.items()}
                if all(_holds(r, ks) for r in judged) and _touches(chosen, judged):
                    found.append(factors)
        if len(found) == 1:
            return Solution(found[0], consistent=False)
        if found:
            return Solution({}, consistent=False, ambiguous=tuple(found))
    return Solution({}, consistent=False, unexplained=True)


def _touches(chosen: tuple[str, ...], judged: list[Relation]) -> bool:
    """Every changed variable is in some judged relation (else the change is a guess)."""
    return all(any(v in POWERS[r.name] for r in judged) for v in chosen)
