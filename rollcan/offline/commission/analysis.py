"""`commission(log, config)`: every mapped input checked against the others and the
vehicle's kinematics, in an order where each stage rests on what the ones before fixed:

1. each wheel against the other three (rollcan.offline.commission.wheels);
2. front against rear wheels (the driven axle's slip, a_x,m's sign from the wheels);
3. the relations between lateral and longitudinal acceleration, yaw rate, wheel speeds
   and roll rate (relations, solved for sign and unit errors by solve);
4. steering and yaw-rate bias against the single-track model (steering);
5. the roll gyro's and lateral accelerometer's biases, and every input's supply (health).

Each stage's corrections are applied to the drive before the next; the relations are then
fitted once more on the corrected drive (`after`), which is what the fixed config gives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from rollcan.gateway.config import GatewayConfig
from rollcan.offline.commission import health, solve, steering, wheels
from rollcan.offline.commission.findings import Correction, Finding, Status
from rollcan.offline.commission.grid import WHEELS, Grid, make_grid
from rollcan.offline.commission.relations import POWERS, WHAT, Relation, relations
from rollcan.offline.commission.series import read_drive

_SWAP_PAIRS = {"swap_rear": ("wheel_rl", "wheel_rr"), "swap_front": ("wheel_fl", "wheel_fr")}


@dataclass
class Report:
    """The findings of one drive, and the mapping changes they call for.

    corrections: per input table (as the config names it), SI = factor * old + offset
    and a new period; renames: table -> the input it really is (swapped wheels).
    """

    log: str
    config: str
    vehicle: str
    duration: float
    findings: list[Finding] = field(default_factory=list)
    corrections: dict[str, Correction] = field(default_factory=dict)
    renames: dict[str, str] = field(default_factory=dict)

    @property
    def problems(self) -> list[Finding]:
        """The findings that are problems."""
        return [f for f in self.findings if f.status is Status.PROBLEM]

    @property
    def consistent(self) -> bool:
        """No problem found."""
        return not self.problems

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "log": self.log,
            "config": self.config,
            "vehicle": self.vehicle,
            "duration_s": self.duration,
            "consistent": self.consistent,
            "problems": len(self.problems),
            "findings": [f.as_dict() for f in self.findings],
            "corrections": {k: vars(c) for k, c in self.corrections.items()},
            "renames": self.renames,
        }


class _State:
    """The drive as corrected so far, and what was corrected, by the config's tables."""

    def __init__(self, grid: Grid) -> None:
        self.grid = grid
        self.origin = {name: name for name in grid.raw}
        self.corrections: dict[str, Correction] = {}

    def apply(self, fixes: tuple[Correction, ...]) -> None:
        factors: dict[str, tuple[float, float]] = {}
        swaps: dict[str, str] = {}
        for c in fixes:
            if c.signal_of is not None:
                swaps[c.input] = c.signal_of
                continue
            table = self.origin.get(c.input, c.input)
            old = self.corrections.get(table, Correction(table))
            self.corrections[table] = replace(
                old,
                factor=c.factor * old.factor,
                offset=c.factor * old.offset + c.offset,
                period=c.period if c.period is not None else old.period,
                why="; ".join(w for w in (old.why, c.why) if w),
            )
            if c.factor != 1.0 or c.offset != 0.0:
                factors[c.input] = (c.factor, c.offset)
        if factors:
            self.grid = self.grid.corrected(factors)
        if swaps:
            g = self.grid
            raw, sm, us = dict(g.raw), dict(g.smooth), dict(g.usable)
            origin = dict(self.origin)
            for a, b in swaps.items():
                raw[a], sm[a], us[a] = g.raw[b], g.smooth[b], g.usable[b]
                origin[a] = self.origin[b]
            self.grid = Grid(g.t, raw, sm, us)
            self.origin = origin


def _relation_findings(rels: dict[str, Relation], sol: solve.Solution) -> list[Finding]:
    out: list[Finding] = []
    for name, rel in rels.items():
        involved = tuple(v for v in POWERS[name] if not v.startswith("swap"))
        f = rel.fit
        ev = f.evidence(("fit_slope", "fit_intercept")) if f is not None else {}
        ev["slope"] = rel.slope
        road = ""
        if rel.road is not None:
            words, figures = rel.road.describe(1.0, *rel.window(1.0))
            road, ev = f"; {words}", {**ev, **figures}
        if not rel.usable:
            corr = f"correlation {f.corr:.2f} over {f.seconds:.0f} s{road}" if f else "no data"
            out.append(
                Finding(
                    f"relation.{name}",
                    involved,
                    Status.NO_EXCITATION,
                    f"{WHAT[name]}: not enough excitation ({corr})",
                    ev,
                )
            )
            continue
        assert f is not None
        out.append(
            Finding(
                f"relation.{name}",
                involved,
                Status.OK if sol.consistent or rel.holds else Status.PROBLEM,
                f"{WHAT[name]}: slope {rel.slope:.4g} +- {rel.slope_se:.2g}, corr "
                f"{f.corr:.3f}, {f.seconds:.0f} s ({100 * f.share:.0f} % of the drive){road}",
                ev,
                "high" if abs(f.corr) > 0.9 else "medium",
            )
        )
    return out


def _solution_findings(rels: dict[str, Relation], sol: solve.Solution) -> list[Finding]:
    usable = {n: r for n, r in rels.items() if r.usable}
    evidence = {
        n: {
            "slope": r.slope,
            "corr": r.fit.corr if r.fit else 0.0,
            "seconds": r.fit.seconds if r.fit else 0.0,
        }
        for n, r in usable.items()
    }
    if sol.ambiguous:
        options = [", ".join(f"{v} {d}" for v, (_, d) in o.items()) for o in sol.ambiguous]
        return [
            Finding(
                "relations",
                (),
                Status.PROBLEM,
                "the relations fail, and the drive cannot tell which input is wrong: "
                + " | ".join(options),
                {"relations": evidence},
                "low",
            )
        ]
    if sol.unexplained:
        return [
            Finding(
                "relations",
                (),
                Status.PROBLEM,
                "the relations fail, and no sign or unit error of up to "
                f"{solve.MAX_CHANGES} inputs explains them (a scale or a model error; a "
                "road banked beyond 8 deg or a grade shifts the accelerometers' too): "
                + "; ".join(f"{n} slope {e['slope']:.3g}" for n, e in evidence.items()),
                {"relations": evidence},
                "medium",
            )
        ]
    out = []
    for var, (k, what) in sol.factors.items():
        rel_ev = {n: e for n, e in evidence.items() if var in POWERS[n]}
        said = "; ".join(
            f"{WHAT[n]} slope {e['slope']:.4g} (corr {e['corr']:.3f}, {e['seconds']:.0f} s)"
            for n, e in rel_ev.items()
        )
        if var in _SWAP_PAIRS:
            a, b = _SWAP_PAIRS[var]
            why = f"{a} and {b} swapped: {said}"
            fixes = (Correction(a, signal_of=b, why=why), Correction(b, signal_of=a, why=why))
            out.append(
                Finding(
                    f"wheels.{var}",
                    (a, b),
                    Status.PROBLEM,
                    why,
                    {"relations": rel_ev},
                    "high",
                    fixes,
                )
            )
            continue
        names = WHEELS if var == "v" else (var,)
        why = f"{'wheel speeds' if var == 'v' else var}: {what}: {said}"
        scaled = tuple(Correction(n, factor=1.0 / k, why=why) for n in names)
        out.append(
            Finding(
                f"{var}.scale", names, Status.PROBLEM, why, {"relations": rel_ev}, "high", scaled
            )
        )
    return out


def commission(log: str | Path, config: GatewayConfig) -> Report:
    """Check `config`'s mapping against the drive in `log` (see the module docstring)."""
    drive = read_drive(log, config)
    state = _State(make_grid(drive, config.inputs))
    vehicle = config.vehicle
    report = Report(str(log), config.source, vehicle.name, drive.duration)
    findings = report.findings

    found = wheels.each_wheel(state.grid)
    findings += found
    for f in found:
        state.apply(f.corrections)

    # Front and rear first: the wheels' yaw relations hold each axle to its own tolerance.
    # It needs only a_x,m's sign, which the wheels' speed change gives whatever its unit.
    long = relations(state.grid, vehicle, physical=False).get("long")
    ax_sign = math.copysign(1.0, long.slope) if long is not None and long.usable else None
    fr = wheels.front_rear(state.grid, vehicle, ax_sign)
    findings.append(fr)
    state.apply(fr.corrections)

    rels = relations(state.grid, vehicle, physical=False)
    present = set(state.grid.raw) | ({"v"} if all(w in state.grid.raw for w in WHEELS) else set())
    if {"wheel_rl", "wheel_rr"} <= present:
        present.add("swap_rear")
    if {"wheel_fl", "wheel_fr"} <= present:
        present.add("swap_front")
    sol = solve.solve(rels, present)
    found = _solution_findings(rels, sol)
    findings += found
    for f in found:
        state.apply(f.corrections)

    per_ratio = any(m.name == "delta_f" for m in config.inputs) and _per_ratio(config)
    found = steering.steering(state.grid, vehicle, per_ratio)
    findings += found
    for f in found:
        state.apply(f.corrections)

    after = relations(state.grid, vehicle, physical=True)
    findings += _relation_findings(after, solve.solve(after, present))
    found = health.biases(state.grid, after)
    findings += found
    for f in found:
        state.apply(f.corrections)
    found = health.supply(drive, make_grid(drive, config.inputs), config)
    findings += found
    for f in found:
        state.apply(f.corrections)

    report.corrections = state.corrections
    report.renames = {table: name for name, table in state.origin.items() if table != name}
    return report


def _per_ratio(config: GatewayConfig) -> bool:
    """Whether delta_f's scale divides by the vehicle's steering ratio: a handwheel angle
    (the mapping's scale is below 0.2 rad per unit)."""
    m = next(m for m in config.inputs if m.name == "delta_f")
    return abs(m.scale) * config.vehicle.steering_ratio < 3.0
