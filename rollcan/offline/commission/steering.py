"""The steering and the yaw-rate gyro against the single-track model.

r = beta * r_model(delta) + c * G(v_x) + b, fitted above 3 m/s: r_model is the linear
single-track model's yaw rate for the mapped road-wheel angle delta, G(v_x) its steady
yaw gain v_x / (L + K_us v_x^2). So the true angle is beta * delta + c: beta is the
steering's sign and scale (deg for rad, or the steering ratio, which the mapping divides
by), c its offset (rad, road wheel; a sensor relative to its start-up position), and b
the gyro's bias (rad/s; at standstill, where there is some, its mean instead). c and b
are told apart by the drive's change of speed, which `se` says.

The model's understeer gradient K_us is the vehicle file's, and a data sheet leaves it
open (the simulated cars' files give 0, the cars understeer by 0.0002-0.0008
rad/(m/s^2)): its share of the yaw gain grows with v_x^2, and at 22 m/s it read as a
12 % wrong steering ratio on the Ford Escort, on a mountain road at 13-19 m/s as
0.34 deg/s of yaw-rate bias. So where the drive's speeds spread (`SPEED_SPREAD`), the car's
own K_us is fitted first (`understeer`) and beta, c and b are those of the model with it;
where they do not, the sign and the units are judged, the scale is not (a drive at one
speed cannot tell a steering ratio from the car's understeer).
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
from rollcan.offline.commission.fits import EFFECTIVE, Fit, fit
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
UNDERSTEER_STEP = 0.001
"""rad/(m/s^2): the step of the understeer gradient over which the model's yaw rate's
change is taken (the gradients measured are within it: linear enough)."""
SPEED_SPREAD = 1.25
"""The drive tells the car's understeer from the steering's scale if the 95th percentile
of its speed (where the fit runs) is this many times the 5th: the understeer's share of
the yaw gain grows with v_x^2, the scale's does not."""
MAX_UNDERSTEER = 0.01
"""rad/(m/s^2) (5.6 deg/g): a measured understeer gradient beyond it is no car's and is
not used (the single-track fit cannot tell it on that drive)."""


def _scale_words(beta: float) -> tuple[float, str] | None:
    """(exact factor, description) if beta is a sign or unit error, else None. A negative
    beta that is no unit error is a sign flipped: the scale is judged on the drive as
    corrected (commissioned again), where the drive's speeds tell it from understeer."""
    mag = abs(beta)
    sign = "sign flipped" if beta < 0 else ""
    name = "deg for rad"  # an angle's one unit error
    k = UNIT_RATIOS[name]
    for value, what in ((1.0 / k, name), (k, inverse_name(name))):
        if abs(math.log(mag / value)) < 0.3:
            return math.copysign(value, beta), f"{sign} and {what}" if sign else what
    if beta < 0:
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
    v = speed(grid)
    mask = moving(grid, v, True) & grid.both(*needs)
    model, gain, f = _single_track(grid, vehicle, v, mask)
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
    words = _scale_words(f.coef[0])
    k_file = vehicle.understeer_gradient()
    k_us = None if words is not None else understeer(grid, vehicle, v, mask, model, gain)
    if k_us is not None:  # the scale, offset and bias with the car's own understeer
        car = kinematics.with_understeer(vehicle, k_us)
        refit = _single_track(grid, car, v, mask)[2] if car is not None else None
        if refit is not None:
            f = refit
    beta, c, b = f.coef
    se_beta, se_c, se_b = f.se
    ev = f.evidence(("beta", "offset", "bias"))
    ev["understeer_file"] = k_file
    if k_us is not None:
        ev["understeer"] = k_us
    deviation = (beta - 1) / se_beta if se_beta > 0 else 0.0
    conf = confidence(deviation, f.seconds)
    what_scale = "steering ratio" if per_ratio else "steering scale"
    model_words = (
        "the single-track model's"
        if k_us is None
        else f"the single-track model's with the drive's understeer gradient "
        f"{round(k_us, 5) + 0.0:.5f} rad/(m/s^2) (the vehicle file's {round(k_file, 5) + 0.0:.5f})"
    )
    fix: tuple[float, str, str] | None = None  # (factor, why, confidence)
    if words is not None:
        factor, what = words
        why = (
            f"{what}: yaw rate = {beta:.4g} x the single-track model's from delta_f "
            f"(corr {f.corr:.3f}, {f.seconds:.0f} s)"
        )
        fix = (factor, why, "high")
    elif k_us is None:
        lo, hi = np.percentile(np.abs(v[mask & np.isfinite(v)]), (5, 95))
        out.append(
            Finding(
                "delta_f.scale",
                ("delta_f",),
                Status.NO_EXCITATION,
                f"delta_f: yaw rate = {beta:.3f} +- {se_beta:.2g} x the single-track model's "
                f"(corr {f.corr:.3f}, {f.seconds:.0f} s), sign and unit right; its "
                f"{what_scale} not judged: the drive's speeds ({lo:.1f}-{hi:.1f} m/s) do not "
                "tell it from the car's understeer",
                ev,
                "low",
            )
        )
    elif abs(beta - 1) > RATIO_TOLERANCE:
        ratio = (
            f" (steering ratio {vehicle.steering_ratio / beta:.3g}, not {vehicle.steering_ratio:g})"
            if per_ratio
            else ""
        )
        why = (
            f"{what_scale} off: yaw rate = {beta:.4g} +- {se_beta:.2g} x {model_words}{ratio} "
            f"(corr {f.corr:.3f}, {f.seconds:.0f} s)"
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
    elif not out:  # (the scale not judged, above)
        out.append(
            Finding(
                "delta_f.scale",
                ("delta_f",),
                Status.OK,
                f"delta_f: yaw rate = {beta:.3f} +- {se_beta:.2g} x {model_words} "
                f"(corr {f.corr:.3f}, {f.seconds:.0f} s)",
                ev,
                confidence(margin(beta - 1, se_beta, RATIO_TOLERANCE), f.seconds),
            )
        )
    out.append(_offset_finding(c, se_c, f.seconds, ev, vehicle, per_ratio))
    return out + _bias_findings(grid, b, se_b, f.seconds, ev)


def _single_track(
    grid: Grid, vehicle: VehicleParams, v: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, Fit | None]:
    """(r_model, G(v_x), the fit r = beta r_model + c G + b) for `vehicle`."""
    s = grid.smooth
    model = kinematics.yaw_from_steering(vehicle, s["delta_f"], v, STEP)
    gain = kinematics.steady_yaw_gain(vehicle, v)
    return model, gain, fit(s["yaw_rate"], [model, gain, np.ones(grid.n)], mask, grid.n)


def understeer(
    grid: Grid,
    vehicle: VehicleParams,
    v: np.ndarray,
    mask: np.ndarray,
    model: np.ndarray,
    gain: np.ndarray,
) -> float | None:
    """The car's understeer gradient, rad/(m/s^2), from r = beta (r_model + dK dr/dK) +
    c G + b (dr/dK: the model's change per UNDERSTEER_STEP); None where the drive's speeds
    do not spread by SPEED_SPREAD, or the gradient is no car's (beyond MAX_UNDERSTEER)."""
    speeds = np.abs(v[mask & np.isfinite(v)])
    if speeds.size == 0:
        return None
    lo, hi = np.percentile(speeds, (5, 95))
    k_file = vehicle.understeer_gradient()
    stepped = kinematics.with_understeer(vehicle, k_file + UNDERSTEER_STEP)
    if hi < SPEED_SPREAD * lo or stepped is None:
        return None
    s = grid.smooth
    slope = (kinematics.yaw_from_steering(stepped, s["delta_f"], v, STEP) - model) / (
        UNDERSTEER_STEP
    )
    f = fit(s["yaw_rate"], [model, slope, gain, np.ones(grid.n)], mask, grid.n)
    if f is None or f.coef[0] <= 0:
        return None
    k = k_file + f.coef[1] / f.coef[0]
    if abs(k) > MAX_UNDERSTEER or kinematics.with_understeer(vehicle, k) is None:
        return None
    return k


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
        if se > YAW_BIAS_LIMIT / 2:  # as the offset's: the two are one at one speed
            return [
                Finding(
                    "yaw_rate.bias",
                    ("yaw_rate",),
                    Status.NO_EXCITATION,
                    f"yaw_rate bias {math.degrees(bias):.3f} deg/s ({where}): too little "
                    "change of speed to tell it from a steering offset, and no standstill",
                    ev or {},
                    "low",
                )
            ]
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
