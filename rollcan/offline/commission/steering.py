"""The steering and the yaw-rate gyro against the single-track model.

r = beta * r_model(delta) + c * G(v_x) + b, fitted above 3 m/s: r_model is the linear
single-track model's yaw rate for the mapped road-wheel angle delta, G(v_x) its steady
yaw gain v_x / (L + K_us v_x^2). So the true angle is beta * delta + c: beta is the
steering's sign and scale (deg for rad, or the steering ratio, which the mapping divides
by), c its offset (rad, road wheel; a sensor relative to its start-up position), and b
the gyro's bias (rad/s; at standstill, where there is some, its mean instead). c and b
are told apart by the drive's change of speed, which `se` says.
"""

from __future__ import annotations

import math

import numpy as np

from rollcan.offline.commission import kinematics
from rollcan.offline.commission.findings import (
    T_MIN,
    Correction,
    Finding,
    Status,
    bias_finding,
    confidence,
    margin,
)
from rollcan.offline.commission.fits import EFFECTIVE, fit
from rollcan.offline.commission.grid import STEP, WHEELS, Grid
from rollcan.offline.commission.relations import MIN_CORR, MIN_SECONDS, moving, speed
from rollcan.offline.commission.solve import UNIT_RATIOS, inverse_name
from rollcan.vehicle import VehicleParams

RATIO_TOLERANCE = 0.10
"""|beta - 1| beyond which the steering's scale (its ratio) is wrong: the single-track
model with a data sheet's tyres is within 5 % on the simulated cars."""
OFFSET_LIMIT = math.radians(0.1)
"""rad road wheel (1.6 deg at the handwheel of a 16:1 steering)."""
YAW_BIAS_LIMIT = math.radians(0.5)
"""rad/s: a gyro bias beyond it is a finding (the simulated gyros carry 0.3 deg/s)."""
STANDSTILL = 0.05
"""m/s: every wheel below it is standstill."""
MIN_STANDSTILL = 2.0


def _scale_words(beta: float) -> tuple[float, str] | None:
    """(exact factor, description) if beta is a sign or unit error, else None."""
    mag = abs(beta)
    sign = "sign flipped" if beta < 0 else ""
    name = "deg for rad"  # an angle's one unit error
    k = UNIT_RATIOS[name]
    for value, what in ((1.0 / k, name), (k, inverse_name(name))):
        if abs(math.log(mag / value)) < 0.3:
            return math.copysign(value, beta), f"{sign} and {what}" if sign else what
    if beta < 0 and abs(mag - 1) <= RATIO_TOLERANCE:
        return -1.0, sign
    return None


def standstill_bias(grid: Grid) -> tuple[float, float, float] | None:
    """(mean yaw rate rad/s, its standard error, seconds) over standstill, or None under
    MIN_STANDSTILL s."""
    if "yaw_rate" not in grid.raw or not all(w in grid.raw for w in WHEELS):
        return None
    still = grid.both("yaw_rate", *WHEELS)
    for w in WHEELS:
        still &= np.abs(grid.raw[w]) < STANDSTILL
    seconds = float(np.count_nonzero(still)) * STEP
    if seconds < MIN_STANDSTILL:
        return None
    r = grid.raw["yaw_rate"][still]
    se = float(np.std(r)) / math.sqrt(max(r.size / EFFECTIVE, 1.0))
    return float(np.mean(r)), se, seconds


def steering(grid: Grid, vehicle: VehicleParams, per_ratio: bool) -> list[Finding]:
    """The steering's sign, scale and offset and the yaw-rate bias (module docstring)."""
    needs = ("delta_f", "yaw_rate", *WHEELS)
    if not all(n in grid.smooth for n in needs):
        return [
            Finding(
                "delta_f.model",
                ("delta_f", "yaw_rate"),
                Status.MISSING,
                "steering against yaw rate: needs delta_f, yaw_rate and the wheels",
            )
        ]
    s = grid.smooth
    v = speed(grid)
    mask = moving(grid, v, True) & grid.both(*needs)
    model = kinematics.yaw_from_steering(vehicle, s["delta_f"], v, STEP)
    gain = kinematics.steady_yaw_gain(vehicle, v)
    f = fit(s["yaw_rate"], [model, gain, np.ones(grid.n)], mask, grid.n)
    out: list[Finding] = []
    if f is None or abs(f.corr) < MIN_CORR or f.seconds < MIN_SECONDS:
        out.append(
            Finding(
                "delta_f.scale",
                ("delta_f",),
                Status.NO_EXCITATION,
                "steering against yaw rate: not enough turning above 3 m/s "
                f"({f.seconds if f else 0:.0f} s, correlation {f.corr if f else 0:.2f})",
                f.evidence(("beta", "offset", "bias")) if f else {},
            )
        )
        return out + _bias_findings(grid, None, None)
    beta, c, b = f.coef
    se_beta, se_c, se_b = f.se
    ev = f.evidence(("beta", "offset", "bias"))
    deviation = (beta - 1) / se_beta if se_beta > 0 else 0.0
    conf = confidence(deviation, f.seconds)
    what_scale = "steering ratio" if per_ratio else "steering scale"
    words = _scale_words(beta)
    fix: tuple[float, str, str] | None = None  # (factor, why, confidence)
    if words is not None:
        factor, what = words
        why = (
            f"{what}: yaw rate = {beta:.4g} x the single-track model's from delta_f "
            f"(corr {f.corr:.3f}, {f.seconds:.0f} s)"
        )
        fix = (factor, why, "high")
    elif abs(beta - 1) > RATIO_TOLERANCE:
        ratio = (
            f" (steering ratio {vehicle.steering_ratio / beta:.3g}, not {vehicle.steering_ratio:g})"
            if per_ratio
            else ""
        )
        why = (
            f"{what_scale} off: yaw rate = {beta:.4g} +- {se_beta:.2g} x the single-track "
            f"model's{ratio} (corr {f.corr:.3f}, {f.seconds:.0f} s)"
        )
        fix = (beta, why, conf)
    if fix is not None:
        factor, why, sure = fix
        fixes = (Correction("delta_f", factor=factor, why=why),)
        out.append(
            Finding(
                "delta_f.scale", ("delta_f",), Status.PROBLEM, f"delta_f: {why}", ev, sure, fixes
            )
        )
    else:
        out.append(
            Finding(
                "delta_f.scale",
                ("delta_f",),
                Status.OK,
                f"delta_f: yaw rate = {beta:.3f} +- {se_beta:.2g} x the single-track "
                f"model's (corr {f.corr:.3f}, {f.seconds:.0f} s)",
                ev,
                confidence(margin(beta - 1, se_beta, RATIO_TOLERANCE), f.seconds),
            )
        )
        beta = 1.0
    out.append(_offset_finding(c, se_c, f.seconds, ev, vehicle, per_ratio))
    return out + _bias_findings(grid, b, se_b, f.seconds, ev)


def _offset_finding(
    c: float,
    se: float,
    seconds: float,
    ev: dict[str, float],
    vehicle: VehicleParams,
    per_ratio: bool,
) -> Finding:
    deg = math.degrees(c)
    hw = f", {deg * vehicle.steering_ratio:.2f} deg at the handwheel" if per_ratio else ""
    text = f"{deg:.3f} +- {math.degrees(se):.2g} deg road wheel{hw}"
    if se > OFFSET_LIMIT / 2:
        return Finding(
            "delta_f.offset",
            ("delta_f",),
            Status.NO_EXCITATION,
            f"delta_f offset: {text}: too little change of speed to tell it from a yaw-rate bias",
            ev,
            "low",
        )
    if abs(c) > OFFSET_LIMIT and abs(c) / se > T_MIN:
        why = f"steering offset {text} (single-track fit over {seconds:.0f} s)"
        return Finding(
            "delta_f.offset",
            ("delta_f",),
            Status.PROBLEM,
            f"delta_f: {why}",
            ev,
            confidence(c / se, seconds),
            (Correction("delta_f", offset=c, why=why),),
        )
    return Finding(
        "delta_f.offset",
        ("delta_f",),
        Status.OK,
        f"delta_f offset: {text}",
        ev,
        confidence(margin(c, se, OFFSET_LIMIT), seconds),
    )


def _bias_findings(
    grid: Grid,
    b: float | None,
    se: float | None,
    seconds: float = 0.0,
    ev: dict[str, float] | None = None,
) -> list[Finding]:
    still = standstill_bias(grid)
    if still is not None:
        bias, se_bias, seconds = still
        where = f"mean at standstill over {seconds:.0f} s"
        ev = {"bias": bias, "bias_se": se_bias, "seconds": seconds}
    elif b is not None and se is not None:
        bias, se_bias = b, se
        where = f"single-track fit over {seconds:.0f} s, +- {math.degrees(se):.2g} deg/s"
    else:
        return [
            Finding(
                "yaw_rate.bias",
                ("yaw_rate",),
                Status.NO_EXCITATION,
                "yaw_rate bias: no standstill and no fit against the steering",
            )
        ]
    text = f"yaw_rate bias {math.degrees(bias):.3f} deg/s ({where})"
    return [bias_finding("yaw_rate", bias, se_bias, YAW_BIAS_LIMIT, seconds, text, ev or {})]
