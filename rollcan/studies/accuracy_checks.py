"""What the accuracy study must show: the paper's six findings and rollcan's targets,
each checked on the figures the study computed (nothing typed in).

Figures are RMS errors of the primary outputs (estimates.csv `phi`, `p`, `vy`) of the
default configuration, against the simulator's truth on the log's clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from rollcan.offline.evaluate import WarningFigures
from rollcan.studies.accuracy import (
    LIMIT_SCENARIOS,
    SCENARIOS,
    SENSOR_SETS,
    VEHICLE_FILES,
    Row,
    Study,
)

ROLL_LINEAR_CALIBRATED = (0.05, 0.2, 0.03)
"""deg, deg/s, m/s: roll, roll rate, v_y on the linear drive, calibrated vehicle, gyro."""
ROLL_LIMIT_CALIBRATED = (0.10, 0.25, 0.5, 1.0)
"""The same for the limit manoeuvres; the last is v_y in a spin-out."""
ROLL_LINEAR_DATA_SHEET = (0.15, 0.3, 0.05)
"""The linear drive with the data-sheet vehicle, gyro."""
NO_GYRO_FACTOR = 1.5
"""Roll without the roll-rate gyro at most this times the roll with it."""
PRODUCTION_FACTOR = 1.5
"""Roll on a production bus at most this times the roll without the gyro."""
LTR_RMS = 0.05
"""Estimated against the tyres' true LTR, RMS, in every scenario."""
WARNING_LEAD = 0.25
"""s: WARNING at least this long before the first wheel lift where the lift comes
`SLOW_LIFT` s or more after the start of the steering that leads to it."""
SLOW_LIFT = 0.4
"""s from the start of the steering to the lift beyond which the lead above is asked."""
WARNING_AFTER_STEER = 0.1
"""s: WARNING at most this long after the start of the steering that leads to a lift."""
LIFTING_SCENARIOS = ("rollover", "fast-rollover")
_GRID = 1e-6
"""s: the times are on the loop's 10 ms grid; a float's last digit is no miss."""


@dataclass(frozen=True)
class Target:
    """One checked target: which vehicle it is for, what, the measured value against its
    limit (`at_least`: the value must reach the limit, else stay at or below it), and the
    figure as text."""

    vehicle: int
    name: str
    value: float
    limit: float
    figure: str
    at_least: bool = False

    @property
    def met(self) -> bool:
        return self.value >= self.limit if self.at_least else self.value <= self.limit


def targets(study: Study) -> list[Target]:
    """Every target of the accuracy study, per vehicle."""
    out: list[Target] = []
    vehicles = sorted({r.vehicle for r in study.rows})
    for v in vehicles:

        def add(
            name: str, value: float, limit: float, figure: str, at_least: bool = False, v=v
        ) -> None:
            out.append(Target(v, name, value, limit, figure, at_least))

        lin = study.row(v, "calibrated", "gyro", "linear")
        roll, rate, vy = ROLL_LINEAR_CALIBRATED
        add(f"linear, calibrated, gyro: roll <= {roll} deg", lin.rms("phi"), roll, _deg(lin))
        add(f"linear, calibrated, gyro: roll rate <= {rate} deg/s", lin.rms("p"), rate, _dps(lin))
        add(f"linear, calibrated, gyro: v_y <= {vy} m/s", lin.rms("vy"), vy, _mps(lin))
        roll, rate, vy, vy_spin = ROLL_LIMIT_CALIBRATED
        for scenario in LIMIT_SCENARIOS:
            r = study.row(v, "calibrated", "gyro", scenario)
            limit = vy_spin if r.spin_out else vy
            tag = f"{scenario}{' (spin-out)' if r.spin_out else ''}, calibrated, gyro"
            add(f"{tag}: roll <= {roll} deg", r.rms("phi"), roll, _deg(r))
            add(f"{tag}: roll rate <= {rate} deg/s", r.rms("p"), rate, _dps(r))
            add(f"{tag}: v_y <= {limit} m/s", r.rms("vy"), limit, _mps(r))
        ds = study.row(v, "data sheet", "gyro", "linear")
        roll, rate, vy = ROLL_LINEAR_DATA_SHEET
        add(f"linear, data sheet, gyro: roll <= {roll} deg", ds.rms("phi"), roll, _deg(ds))
        add(f"linear, data sheet, gyro: roll rate <= {rate} deg/s", ds.rms("p"), rate, _dps(ds))
        add(f"linear, data sheet, gyro: v_y <= {vy} m/s", ds.rms("vy"), vy, _mps(ds))
        for vehicle_file in VEHICLE_FILES:
            for scenario in ("linear", *LIMIT_SCENARIOS):
                gyro = study.row(v, vehicle_file, "gyro", scenario)
                none = study.row(v, vehicle_file, "no gyro", scenario)
                prod = study.row(v, vehicle_file, "production", scenario)
                ratio = none.rms("phi") / gyro.rms("phi")
                add(
                    f"{scenario}, {vehicle_file}: roll without gyro <= {NO_GYRO_FACTOR}x with",
                    ratio,
                    NO_GYRO_FACTOR,
                    f"{none.rms('phi'):.3f} vs {gyro.rms('phi'):.3f} deg ({ratio:.2f}x)",
                )
                ratio = prod.rms("phi") / none.rms("phi")
                add(
                    f"{scenario}, {vehicle_file}: roll, production bus <= {PRODUCTION_FACTOR}x "
                    "without gyro",
                    ratio,
                    PRODUCTION_FACTOR,
                    f"{prod.rms('phi'):.3f} vs {none.rms('phi'):.3f} deg ({ratio:.2f}x)",
                )
            for sensors in SENSOR_SETS:
                rows = [study.row(v, vehicle_file, sensors, s) for s in SCENARIOS]
                worst = max(rows, key=lambda r: r.ltr.rms)
                tag = f"{vehicle_file}, {sensors}"
                add(
                    f"{tag}: LTR RMS <= {LTR_RMS} in every scenario",
                    worst.ltr.rms,
                    LTR_RMS,
                    f"worst {worst.ltr.rms:.3f} ({worst.scenario})",
                )
                false = {r.scenario: r.evaluation.warning.false_warnings for r in rows}
                add(
                    f"{tag}: no level without cause (by the true LTR) in any scenario",
                    sum(false.values()),
                    0,
                    ", ".join(f"{s} {n}" for s, n in false.items() if n) or "none",
                )
                for scenario in LIFTING_SCENARIOS:
                    lifting = study.row(v, vehicle_file, sensors, scenario)
                    if lifting.lifted:
                        lift_targets(add, f"{scenario}, {tag}", lifting.evaluation.warning)
    return out


def lift_targets(add: Callable[..., None], tag: str, w: WarningFigures) -> None:
    """WARNING soon after the steering that leads to the lift, well before a lift that
    comes late, and CRITICAL before the lift."""
    after = w.warning_after_steer
    add(
        f"{tag}: WARNING <= {WARNING_AFTER_STEER} s after the steering that lifts starts",
        math.inf if after is None else after - _GRID,
        WARNING_AFTER_STEER,
        "no WARNING" if after is None else f"{after:.2f} s",
    )
    lift, start = w.first_lift_t, w.steer_start_t
    if lift is not None and start is not None and lift - start >= SLOW_LIFT - _GRID:
        lead = w.lead_warning
        add(
            f"{tag}: WARNING >= {WARNING_LEAD} s before the first wheel lift",
            -math.inf if lead is None else lead + _GRID,
            WARNING_LEAD,
            "none before the lift" if lead is None else f"{lead:.2f} s",
            at_least=True,
        )
    lead = w.lead_critical
    add(
        f"{tag}: CRITICAL before the first wheel lift",
        -math.inf if lead is None else lead,
        _GRID,
        "none before the lift" if lead is None else f"{lead:.2f} s before",
        at_least=True,
    )


def _deg(r: Row) -> str:
    return f"{r.rms('phi'):.3f} deg"


def _dps(r: Row) -> str:
    return f"{r.rms('p'):.3f} deg/s"


def _mps(r: Row) -> str:
    return f"{r.rms('vy'):.3f} m/s"


PAPER_VEHICLE = 3
"""The paper's findings are checked on the SUV-like van (CommonRoad vehicle 3)."""


def findings(study: Study) -> list[tuple[str, bool, str]]:
    """The paper's six findings on the paper's own estimators (E1-E4, the two v_y
    integrations), VW Vanagon, calibrated vehicle: (claim, holds, why)."""

    def row(sensors: str, scenario: str) -> Row:
        return study.row(PAPER_VEHICLE, "calibrated", sensors, scenario)

    lin, lin_ng = row("gyro", "linear"), row("no gyro", "linear")
    fh, fh_ng = row("gyro", "fishhook"), row("no gyro", "fishhook")
    out = []
    r_err, vy_err = lin.evaluation.figure("E1_r"), lin.evaluation.figure("E1_vy")
    out.append(
        (
            "1. Linear range: E1 estimates v_y and r well (under 5 %); r better than v_y.",
            r_err.rms < 0.05 * r_err.truth_peak
            and r_err.rms / r_err.truth_peak < vy_err.rms / vy_err.truth_peak,
            f"E1 r RMS {r_err.rms:.3f} deg/s = {100 * r_err.rms / r_err.truth_peak:.1f} % of "
            f"peak; v_y RMS {vy_err.rms:.3f} m/s = {100 * vy_err.rms / vy_err.truth_peak:.1f} %",
        )
    )
    out.append(
        (
            "2. Linear range: E1 and E2 roll both accurate; without roll rate (E3, E4) almost "
            "as accurate.",
            max(lin.rms("E1_phi"), lin.rms("E2_phi")) < 0.5
            and min(lin_ng.rms("E3_phi"), lin_ng.rms("E4_phi"))
            < 2 * min(lin.rms("E1_phi"), lin.rms("E2_phi")),
            f"roll RMS E1 {lin.rms('E1_phi'):.3f}, E2 {lin.rms('E2_phi'):.3f}, "
            f"E3 {lin_ng.rms('E3_phi'):.3f}, E4 {lin_ng.rms('E4_phi'):.3f} deg",
        )
    )
    out.append(
        (
            "3. Fishhook: E1's v_y deviates badly; E1's roll is worse than E2's.",
            fh.rms("E1_vy") > 0.3 * fh.evaluation.figure("E1_vy").truth_peak
            and fh.rms("E1_phi") > fh.rms("E2_phi"),
            f"E1 v_y RMS {fh.rms('E1_vy'):.2f} m/s (peak "
            f"{fh.evaluation.figure('E1_vy').truth_peak:.1f}); roll RMS E1 "
            f"{fh.rms('E1_phi'):.3f} vs E2 {fh.rms('E2_phi'):.3f} deg",
        )
    )
    out.append(
        (
            "4. Fishhook without roll-rate sensor: E3 has large roll and roll-rate errors; E4 "
            "is better but its roll-rate error is still significant.",
            fh_ng.rms("E3_phi") > fh_ng.rms("E4_phi")
            and fh_ng.rms("E3_p") > fh_ng.rms("E4_p")
            and fh_ng.rms("E4_p") > fh.rms("E2_p"),
            f"roll RMS E3 {fh_ng.rms('E3_phi'):.3f} vs E4 {fh_ng.rms('E4_phi'):.3f} deg; roll "
            f"rate RMS E3 {fh_ng.rms('E3_p'):.3f} vs E4 {fh_ng.rms('E4_p'):.3f} deg/s (E2 with "
            f"the gyro: {fh.rms('E2_p'):.3f})",
        )
    )
    out.append(
        (
            "5. Fishhook v_y: integration beats E1; the new method reduces the integration "
            "error significantly (by at least a quarter).",
            fh.rms("vy_old") < fh.rms("E1_vy") and fh.rms("vy_new") <= 0.75 * fh.rms("vy_old"),
            f"v_y RMS E1 {fh.rms('E1_vy'):.2f}, old {fh.rms('vy_old'):.2f}, new "
            f"{fh.rms('vy_new'):.2f} m/s ({100 * (1 - fh.rms('vy_new') / fh.rms('vy_old')):.0f}"
            " % lower than old)",
        )
    )
    out.append(
        (
            "6. The 1-DOF model is the more robust choice; a roll-rate sensor matters in the "
            "non-linear range.",
            fh.rms("E2_phi") < fh.rms("E1_phi") and fh.rms("E2_p") < fh_ng.rms("E4_p"),
            f"fishhook roll RMS: 1-DOF E2 {fh.rms('E2_phi'):.3f} vs 3-DOF E1 "
            f"{fh.rms('E1_phi'):.3f} deg; roll rate with gyro (E2) {fh.rms('E2_p'):.3f} vs "
            f"without (E4) {fh_ng.rms('E4_p'):.3f} deg/s",
        )
    )
    return out


def regressions(
    checked: list[Target], pinned: dict[tuple[int, str], float], margin: float = 0.1
) -> list[str]:
    """What a study's test refuses: a missed target not in `pinned` ((vehicle, name) ->
    the figure it was missed by when pinned), or a pinned one now more than `margin`
    (relative to the pin's size: a lead may be negative) worse than its pin."""
    problems = []
    for t in checked:
        if t.met:
            continue
        pin = pinned.get((t.vehicle, t.name))
        if pin is None:
            problems.append(f"{t.vehicle}: {t.name}: missed, {t.figure}")
        elif t.value < pin - margin * abs(pin) if t.at_least else t.value > pin + margin * abs(pin):
            problems.append(f"{t.vehicle}: {t.name}: {t.figure}, worse than its pin {pin}")
    return problems
