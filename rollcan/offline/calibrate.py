"""`rollcan calibrate`: estimator parameters identified from a linear-range log.

    result = calibrate("drive.log")           # CalibrationRefused if the log cannot tell
    print(format_report(result)); write_vehicle(result, "vehicle.toml")

From a log with a roll-rate sensor and lateral excitation within the linear range
(|a_y,m| <= 0.5 g, v_x above a few m/s), it fits (calibration_fits):
  (a) the 1-DOF roll model of eq. (6) as roll gain K, natural frequency w_n and damping
      ratio zeta, and the roll-gyro bias, a_y,m -> p;
  (b) the axle cornering stiffnesses C_f, C_r of the 3-DOF model and the yaw-gyro and
      accelerometer biases, (delta_f, v_x) -> (r_m, a_y,m).
The base vehicle's values (its data sheet) are the prior for what the drive leaves open:
an ordinary drive pins the roll gain and the yaw-rate gain; the roll resonance and the
split between C_f and C_r it may not, and the report says which values the data set.
The calibration is refused only when the roll gain or the yaw-rate gain itself is not
determined, or a model does not explain the log, and the refusal says what to drive.
The result's vehicle is the base vehicle (the config's) with those values; k_phi, c_phi and
I_eq are reported as the 1-DOF coefficients imply them for the base M_s h_s, but are not
written, because the 3-DOF model's physical roll parameters are a different thing (paper.md:
the effective 1-DOF values include tyre compliance and the accelerometer's location).
Samples beyond the linear range or with a faulty input are left out of the fits (with a
guard interval); the calibration is refused when what remains cannot determine them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rollcan.files import write_atomic
from rollcan.gateway.config import GatewayConfig, load_config
from rollcan.offline.calibration_data import CalibrationData, collect
from rollcan.offline.calibration_fits import (
    CorneringFit,
    FitReport,
    RollFit,
    excitation_bandwidth,
    fit_cornering,
    fit_roll,
    lowpass,
)
from rollcan.progress import Stream
from rollcan.vehicle import G, RollCoefficients, VehicleParams, vehicle_to_toml

LINEAR_LIMIT = 0.5 * G
"""m/s^2: |a_y,m| above this is outside the linear range and left out of the fits."""
GUARD = 1.0
"""s: samples this close to a left-out one are left out too (the low-pass spreads them)."""
EDGE = 2.0
"""s: left out at each end (initial state of the simulations, filter start-up)."""
MIN_VX = 4.0
"""m/s: the 3-DOF fit uses samples at or above this speed."""
MIN_FITTED = 10.0
"""s: least amount of fitted log time."""
MAX_NONLINEAR_SHARE = 0.5
"""Largest share of the log with |a_y,m| > LINEAR_LIMIT (those samples are left out)."""
MIN_USABLE_FRACTION = 0.5
"""Share of the steps in which each required input must be usable."""
MIN_AY_STD = 0.5
"""m/s^2: least standard deviation of the band-limited a_y,m in the fitted samples."""
MAX_REL_STD_ERR = 0.10
"""Largest accepted relative standard error, from the data alone, of the roll gain and of
the yaw-rate gain (the quantities a drive must determine)."""
MIN_R2 = 0.8
"""Least accepted R^2 of each fitted output."""
CUTOFF_RANGE = (0.5, 3.0)
"""Hz: bounds of the fits' low-pass, 1.3 x the excitation bandwidth of a_y,m."""

_REQUIRED = {
    "roll_rate": "roll rate (roll-rate sensor)",
    "ay_m": "lateral acceleration",
    "delta_f": "steering angle",
    "yaw_rate": "yaw rate",
    "vx": "vehicle speed (wheel speeds)",
}


class CalibrationRefused(ValueError):
    """The log cannot determine the parameters; `reason` is a short code, str() says why.

    Reasons: "too-short", "no-roll-rate", "missing-input", "non-linear", "low-excitation",
    "poor-fit".
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class CalibrationResult:
    """What `calibrate` identified, SI units; `vehicle` is ready for the gateway config."""

    log: str
    base: VehicleParams
    vehicle: VehicleParams
    roll: RollFit
    cornering: CorneringFit
    duration: float
    """s of log."""
    fitted_roll: float
    """s of log in the roll fit."""
    fitted_cornering: float
    """s of log in the cornering fit."""
    nonlinear: float
    """s of log with |a_y,m| > LINEAR_LIMIT."""
    cutoff: float
    """Hz, the fits' common low-pass."""

    @property
    def coefficients(self) -> RollCoefficients:
        """The calibrated 1-DOF coefficients, eq. (6)."""
        return self.roll.coefficients

    @property
    def I_eq(self) -> float:
        """kg m^2: the roll inertia d_r1 implies for the base vehicle's M_s h_s."""
        return self.base.M_s * self.base.h_s / self.coefficients.d_r1

    @property
    def k_phi(self) -> float:
        """N m/rad: effective roll stiffness, c_r2 I_eq."""
        return self.coefficients.c_r2 * self.I_eq

    @property
    def c_phi(self) -> float:
        """N m s/rad: effective roll damping, c_r1 I_eq."""
        return self.coefficients.c_r1 * self.I_eq

    def report(self) -> str:
        """The short human-readable report (`format_report`)."""
        return format_report(self)


def calibrate(
    log: str | Path,
    config: GatewayConfig | None = None,
    base_vehicle: VehicleParams | None = None,
    progress: Stream = None,
) -> CalibrationResult:
    """Identify d_r1, c_r1, c_r2, C_f and C_r from `log` (any format python-can reads).

    `config` maps the log's frames (default: the project DBC and mapping); `base_vehicle`
    supplies everything not fitted (default: the config's vehicle); `progress`: where to
    report the reading of the log (rollcan.progress). Raises
    CalibrationRefused when the log lacks a required signal, excitation or linear range.
    """
    config = config or load_config(None)
    base = base_vehicle or config.vehicle
    data = collect(log, config, progress)
    _check_signals(data)
    roll_mask, corner_mask, nonlinear = fit_masks(data)
    cutoff = _cutoff(data, roll_mask)
    roll = fit_roll(data.ay_m, data.roll_rate, roll_mask, data.dt, base.roll_coefficients(), cutoff)
    _check_roll(roll)
    cornering = fit_cornering(
        data.delta_f, data.vx, data.yaw_rate, data.ay_m, corner_mask, data.dt, base, cutoff
    )
    _check_cornering(cornering)
    vehicle = replace(
        base,
        name=f"calibrated from {Path(log).name} (base: {base.name})",
        C_f=cornering.C_f,
        C_r=cornering.C_r,
        roll=roll.coefficients,
    )
    return CalibrationResult(
        log=str(log),
        base=base,
        vehicle=vehicle,
        roll=roll,
        cornering=cornering,
        duration=data.duration,
        fitted_roll=float(roll_mask.sum() * data.dt),
        fitted_cornering=float(corner_mask.sum() * data.dt),
        nonlinear=nonlinear,
        cutoff=cutoff,
    )


def _check_signals(data: CalibrationData) -> None:
    if data.duration < MIN_FITTED + 2 * EDGE:
        raise CalibrationRefused(
            "too-short",
            f"the log covers {data.duration:.1f} s; calibration needs at least "
            f"{MIN_FITTED + 2 * EDGE:.0f} s of driving in the linear range",
        )
    for name, label in _REQUIRED.items():
        share = data.usable_fraction(name)
        if share < MIN_USABLE_FRACTION:
            reason = "no-roll-rate" if name == "roll_rate" else "missing-input"
            hint = (
                ": the 1-DOF coefficients are fitted to the roll rate, so a car without a "
                "roll-rate sensor needs a log from one with it (or a test rig)"
                if name == "roll_rate"
                else ""
            )
            raise CalibrationRefused(
                reason,
                f"{label} is usable in {100 * share:.0f} % of the steps "
                f"(needs {100 * MIN_USABLE_FRACTION:.0f} %){hint}",
            )


def _dilate(bad: np.ndarray, samples: int) -> np.ndarray:
    """`bad` widened by `samples` on each side."""
    if samples <= 0 or not bad.any():
        return bad
    kernel = np.ones(2 * samples + 1)
    return np.convolve(bad.astype(float), kernel, mode="same") > 0.5


def fit_masks(data: CalibrationData) -> tuple[np.ndarray, np.ndarray, float]:
    """(roll-fit mask, cornering-fit mask, s of non-linear driving); refuses if too little."""
    guard = round(GUARD / data.dt)
    edge = np.zeros(data.n, dtype=bool)
    k = round(EDGE / data.dt)
    edge[:k] = edge[-k:] = True
    u = data.usable
    nonlinear = u["ay_m"] & (np.abs(data.ay_m) > LINEAR_LIMIT)
    roll_bad = ~(u["ay_m"] & u["roll_rate"]) | nonlinear
    roll_mask = ~_dilate(roll_bad, guard) & ~edge
    slow = ~u["vx"] | (data.vx < MIN_VX) | ~u["delta_f"] | ~u["yaw_rate"]
    corner_mask = roll_mask & ~_dilate(slow, guard)
    nonlinear_s = float(nonlinear.sum() * data.dt)
    if nonlinear_s > MAX_NONLINEAR_SHARE * data.duration:
        # not a linear-range drive at all (a wrong file, or a handling test): say so
        raise CalibrationRefused(
            "non-linear",
            f"|a_y,m| exceeds {LINEAR_LIMIT:.1f} m/s^2 (0.5 g) for {nonlinear_s:.1f} s of "
            f"{data.duration:.1f} s: this is not a linear-range drive; calibrate on one",
        )
    for mask, what in ((roll_mask, "roll"), (corner_mask, "cornering-stiffness")):
        fitted = float(mask.sum() * data.dt)
        if fitted >= MIN_FITTED:
            continue
        if nonlinear_s > 0.25 * data.duration:  # the main cause of the shortfall
            raise CalibrationRefused(
                "non-linear",
                f"|a_y,m| exceeds {LINEAR_LIMIT:.1f} m/s^2 (0.5 g) for {nonlinear_s:.1f} s of "
                f"{data.duration:.1f} s: only {fitted:.1f} s are left for the {what} fit "
                f"(needs {MIN_FITTED:.0f} s); calibrate on a linear-range drive",
            )
        raise CalibrationRefused(
            "too-short",
            f"only {fitted:.1f} s of the log are usable for the {what} fit (needs "
            f"{MIN_FITTED:.0f} s with all inputs valid, |a_y,m| <= 0.5 g"
            + (f", v_x >= {MIN_VX:g} m/s)" if what != "roll" else ")"),
        )
    return roll_mask, corner_mask, nonlinear_s


def _cutoff(data: CalibrationData, mask: np.ndarray) -> float:
    """The fits' low-pass cutoff, Hz; refuses if a_y,m hardly varies (straight driving)."""
    bandwidth = excitation_bandwidth(data.ay_m[mask], data.dt)
    cutoff = float(np.clip(1.3 * bandwidth, *CUTOFF_RANGE))
    ay_std = float(np.std(lowpass(data.ay_m, cutoff, data.dt)[mask]))
    if ay_std < MIN_AY_STD:
        raise CalibrationRefused(
            "low-excitation",
            f"too little lateral excitation: a_y,m varies by {ay_std:.2f} m/s^2 rms (below "
            f"{cutoff:.1f} Hz) where {MIN_AY_STD:g} m/s^2 is needed; drive a slalom or "
            "steering sweeps within the linear range (|a_y| < 0.5 g)",
        )
    return cutoff


def _check_roll(fit: RollFit) -> None:
    gain = fit.report.coefficients["K"]
    if not gain.data_rel_std_err <= MAX_REL_STD_ERR:
        raise CalibrationRefused(
            "low-excitation",
            f"the drive does not determine the roll gain (+/- {_percent(gain.data_rel_std_err)} "
            f"from the data, needs <= {100 * MAX_REL_STD_ERR:.0f} %): drive steering sweeps or "
            "a slalom that reach 0.2-0.4 g (2-4 m/s^2) for a minute or more, with the "
            "roll-rate sensor connected",
        )
    _check_r2(fit.report, "roll")


def _check_cornering(fit: CorneringFit) -> None:
    if not fit.yaw_gain_rel_std_err <= MAX_REL_STD_ERR:
        raise CalibrationRefused(
            "low-excitation",
            f"the drive does not determine the yaw-rate gain at {fit.reference_speed:.0f} m/s "
            f"(+/- {_percent(fit.yaw_gain_rel_std_err)} from the data, needs <= "
            f"{100 * MAX_REL_STD_ERR:.0f} %): drive the steering sweeps at two or more "
            "speeds (for example 40 and 80 km/h) within 0.4 g",
        )
    _check_r2(fit.report, "cornering")


def _percent(rel: float) -> str:
    if not math.isfinite(rel):
        return "unbounded"
    return f"{100 * rel:.1f} %" if rel < 0.1 else f"{100 * rel:.0f} %"


def _check_r2(report: FitReport, what: str) -> None:
    poor = {k: v for k, v in report.r2.items() if not v >= MIN_R2}
    if poor:
        values = ", ".join(f"{k} R^2 = {v:.2f}" for k, v in poor.items())
        raise CalibrationRefused(
            "poor-fit",
            f"the {what} model does not explain the log ({values}, needs >= {MIN_R2:g}); "
            "check the signal mapping (signs, units) and that the drive stays linear",
        )


def format_report(result: CalibrationResult) -> str:
    """A short human-readable report: each value, its standard errors, what set it."""
    roll, corner = result.roll.report, result.cornering.report
    c, nominal = result.coefficients, result.base.roll_coefficients()
    deg_per_g = math.degrees(G)
    rows = (
        ("roll gain K  deg/g", roll.coefficients["K"], deg_per_g, nominal.roll_gain),
        ("w_n  Hz", roll.coefficients["w_n"], 1 / (2 * math.pi), math.sqrt(nominal.c_r2)),
        (
            "zeta  -",
            roll.coefficients["zeta"],
            1.0,
            nominal.c_r1 / (2 * math.sqrt(nominal.c_r2)),
        ),
        ("C_f  N/rad", corner.coefficients["C_f"], 1.0, result.base.C_f),
        ("C_r  N/rad", corner.coefficients["C_r"], 1.0, result.base.C_r),
    )
    lines = [
        f"calibration from {result.log}: {result.duration:.1f} s of log, "
        f"{result.fitted_roll:.1f} s in the roll fit, {result.fitted_cornering:.1f} s in the "
        f"cornering fit, {result.nonlinear:.1f} s beyond 0.5 g left out, "
        f"low-pass {result.cutoff:.2f} Hz",
        f"{'':22s}{'fitted':>11s}{'+/-':>8s}{'data':>8s}{'prior':>8s}  set by{'base':>11s}",
    ]
    for label, coef, scale, base in rows:
        lines.append(
            f"  {label:20s}{coef.value * scale:11.4g}{_percent(coef.rel_std_err):>8s}"
            f"{_percent(coef.data_rel_std_err):>8s}{_percent(coef.prior_rel_std):>8s}"
            f"  {coef.source:6s}{base * scale:11.4g}"
        )
    lines += [
        f"  1-DOF coefficients, eq. (6): d_r1 {c.d_r1:.4g}, c_r1 {c.c_r1:.4g}, "
        f"c_r2 {c.c_r2:.4g} (base {nominal.d_r1:.4g}, {nominal.c_r1:.4g}, {nominal.c_r2:.4g})",
        f"  implied for M_s h_s = {result.base.M_s * result.base.h_s:.0f} kg m: "
        f"I_eq {result.I_eq:.0f} kg m^2, k_phi {result.k_phi:.0f} N m/rad, "
        f"c_phi {result.c_phi:.0f} N m s/rad (not written)",
        f"  roll-gyro bias {math.degrees(result.roll.roll_rate_bias):+.3f} deg/s; "
        f"R^2 {roll.r2['roll_rate']:.4f}, NRMS {roll.nrms['roll_rate']:.3f}",
        f"  yaw-rate gain at {result.cornering.reference_speed:.0f} m/s +/- "
        f"{_percent(result.cornering.yaw_gain_rel_std_err)} from the data; yaw-gyro bias "
        f"{math.degrees(result.cornering.yaw_rate_bias):+.3f} deg/s, accelerometer bias "
        f"{result.cornering.lat_accel_bias:+.3f} m/s^2; "
        f"R^2 yaw rate {corner.r2['yaw_rate']:.4f}, a_y,m {corner.r2['ay_m']:.4f}",
        "  (+/-: data and prior together; data, prior: each alone; set by: the tighter)",
    ]
    return "\n".join(lines)


def write_vehicle(result: CalibrationResult, path: str | Path) -> Path:
    """Write the calibrated vehicle TOML (load_vehicle reads it back), the report as comments."""
    path = Path(path)
    header = "".join(f"# {line}\n" for line in format_report(result).splitlines())
    write_atomic(
        path, f"# written by rollcan calibrate\n{header}\n{vehicle_to_toml(result.vehicle)}"
    )
    return path
