"""Estimator settings: sensor noise figures, model uncertainty, filters and warning thresholds.

Every covariance in the Kalman filters is built from the figures here (standard
deviations in SI units), never from numbers inside the filter code. The sensor defaults
are the reference simulator's default sensor model (yaw gyro 0.2 deg/s, lateral
accelerometer 0.08 m/s^2, roll gyro 0.2 deg/s rms white noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from rollcan.estimation.signals import PLAUSIBLE_LIMIT
from rollcan.vehicle import ConfigError, check_keys

_DEG = math.pi / 180.0
PRIMARY_POLICIES = ("paper", "rollcan")
MIN_SPEED_FLOOR = 0.1
"""m/s: the least `min_speed`; the 3-DOF model's tyre terms grow as 1 / v_x (v_x = 0 has none)."""


@dataclass(frozen=True, slots=True)
class Bound:
    """The range a setting must lie in, [lo, hi] in `unit`, and why (the refusal says it)."""

    lo: float
    hi: float
    unit: str
    reason: str


_STEER, _RATE = PLAUSIBLE_LIMIT["delta_f"], PLAUSIBLE_LIMIT["yaw_rate"]  # 1 rad, 5 rad/s
_ACCEL, _SPEED = PLAUSIBLE_LIMIT["ay_m"], PLAUSIBLE_LIMIT["wheel_fl"]  # 50 m/s^2, 150 m/s
_FINEST = 1e-6
"""A sensor's noise is at least this fraction of the largest plausible value it reads:
30 times finer than a 16-bit CAN signal over that range resolves. Below it the variance
is a number the Kalman gain cannot use (1e-300 squared is 0: a singular innovation)."""


def _noise(hi: float, unit: str, what: str) -> Bound:
    return Bound(
        _FINEST * hi,
        hi,
        unit,
        f"no sensor of {what} is exact (a millionth of the largest plausible reading is 30 "
        "times finer than a 16-bit signal resolves), and a noise as large as that reading "
        "measures nothing",
    )


def _up_to(hi: float, unit: str, what: str) -> Bound:
    return Bound(0.0, hi, unit, f"0 is none; {what}")


_WHOLE = (
    "more is beyond the largest plausible value of the quantity (an input beyond it is a fault)"
)
_PER_TENTH = "more would reach the largest plausible rate (5 rad/s) within 0.1 s"
_WALK = "per sqrt(s): more wanders past the largest plausible reading within a second"
_TAU = (
    "shorter is over within one step of the fastest loop (1000 Hz); longer than an hour is "
    "no leak on a drive, and tau (1 - exp(-dt / tau)) loses its digits"
)
_HOLD = "a hold of more than an hour never ends on a drive"

BOUNDS: dict[str, Bound] = {
    "sigma_delta": _noise(_STEER, "rad", "road-wheel angle"),
    "sigma_yaw_rate": _noise(_RATE, "rad/s", "yaw rate"),
    "sigma_roll_rate": _noise(_RATE, "rad/s", "roll rate"),
    "sigma_ay": _noise(_ACCEL, "m/s^2", "lateral acceleration"),
    "sigma_lateral_accel": _up_to(_ACCEL, "m/s^2", _WHOLE),
    "sigma_yaw_accel": _up_to(10 * _RATE, "rad/s^2", _PER_TENTH),
    "sigma_roll_accel": _up_to(10 * _RATE, "rad/s^2", _PER_TENTH),
    "initial_sigma_vy": _up_to(_SPEED, "m/s", _WHOLE),
    "initial_sigma_r": _up_to(_RATE, "rad/s", _WHOLE),
    "initial_sigma_phi": _up_to(math.pi / 2, "rad", "more than 90 deg is a car past its side"),
    "initial_sigma_p": _up_to(_RATE, "rad/s", _WHOLE),
    "min_speed": Bound(
        MIN_SPEED_FLOOR,
        _SPEED,
        "m/s",
        "the 3-DOF model's tyre terms grow as 1 / v_x, and above the largest plausible "
        "speed the model would never run",
    ),
    "vx_quantum": Bound(
        0.0,
        1.0,
        "m/s",
        "0 is exact; a coarser quantum moves the model's 1 / v_x terms by a quarter near the "
        "3 m/s minimum speed",
    ),
    "max_dt": Bound(
        0.001,
        10.0,
        "s",
        "a step is at least one period of the fastest loop (1000 Hz); the model "
        "disturbances grow with dt^2, and after a 10 s stall no estimate is worth keeping",
    ),
    "speed_filter_hz": Bound(
        0.1,
        500.0,
        "Hz",
        "below 0.1 Hz the speed lags a 1 g stop by more than 20 m/s (at zeta 0.7); above half "
        "the fastest loop's rate (1000 Hz) the filter filters nothing",
    ),
    "speed_filter_zeta": Bound(
        0.1,
        10.0,
        "",
        "a damping ratio below 0.1 rings (73 % overshoot) on every change of speed; above "
        "10 one pole is 20 times below the natural frequency (set speed_filter_hz instead)",
    ),
    "speed_filter_dv1": Bound(
        0.0,
        1000.0,
        "1/s",
        "0: no derivative feed; at 1000 1/s the filter's gain above its natural frequency "
        "still is 1 at 160 Hz, beyond any wheel-speed frame rate: it would filter nothing",
    ),
    "tau_vy_old": Bound(0.001, 3600.0, "s", _TAU),
    "tau_vy_new": Bound(0.001, 3600.0, "s", _TAU),
    "e5_sigma_roll_accel": _up_to(10 * _RATE, "rad/s^2", _PER_TENTH),
    "initial_sigma_gyro_bias": _up_to(_RATE, "rad/s", _WHOLE),
    "gyro_bias_walk": _up_to(_RATE, "rad/s", _WALK),
    "e5_bias_hold_ay_rate": Bound(
        0.1,
        10 * _ACCEL,
        "m/s^3",
        "below 0.1 m/s^3 the accelerometer's noise alone holds the bias for ever; above "
        "500 m/s^3 (the largest plausible reading within 0.1 s) it never holds",
    ),
    "e5_bias_hold": _up_to(3600.0, "s", "0: the bias is never held; " + _HOLD),
    "initial_sigma_accel_bias": _up_to(_ACCEL, "m/s^2", _WHOLE),
    "accel_bias_walk": _up_to(_ACCEL, "m/s^2", _WALK),
    "straight_ay_sigma": _up_to(_ACCEL, "m/s^2", _WHOLE),
    "straight_cross_slope": _up_to(
        10 * _DEG, "rad", "a road's cross slope: no road is built steeper than 10 deg"
    ),
    "straight_cross_slope_time": Bound(0.001, 3600.0, "s", _TAU),
    "straight_max_steer": _up_to(_STEER, "rad", _WHOLE),
    "straight_max_yaw_rate": _up_to(_RATE, "rad/s", _WHOLE),
    "straight_max_ay": _up_to(_ACCEL, "m/s^2", _WHOLE),
    "straight_min_speed": _up_to(_SPEED, "m/s", _WHOLE),
    "e6_sigma_anchor": _noise(_SPEED, "m/s", "lateral velocity (E3's)"),
    "e6_sigma_rate": _up_to(_ACCEL, "m/s^2", _WHOLE),
    "e6_bias_walk": _up_to(_ACCEL, "m/s^2", _WALK),
    "e6_initial_sigma_bias": _up_to(_ACCEL, "m/s^2", _WHOLE),
    "e6_tau_free": Bound(0.001, 3600.0, "s", _TAU),
    "e6_linear_limit": Bound(
        0.1,
        _ACCEL,
        "m/s^2",
        "below 0.1 m/s^2 the accelerometer's own noise leaves the linear range; above the "
        "largest plausible a_y,m the anchor would hold in any slide",
    ),
    "e6_release_hold": _up_to(3600.0, "s", _HOLD),
    "e6_straight_hold": _up_to(3600.0, "s", _HOLD),
    "e6_sigma_straight": _noise(_SPEED, "m/s", "lateral velocity (v_y = 0 when straight)"),
    "e6_reanchor_after": _up_to(3600.0, "s", _HOLD),
    "vy_beta_min": _up_to(85 * _DEG, "rad", "tan(beta) grows without bound toward 90 deg"),
    "vy_beta_max": _up_to(85 * _DEG, "rad", "tan(beta) grows without bound toward 90 deg"),
    "vy_beta_hold": Bound(0.001, 3600.0, "s", _TAU),
    "vy_flag_hold": _up_to(3600.0, "s", _HOLD),
    "adapt_bandwidth": Bound(
        0.5,
        20.0,
        "Hz",
        "the regression's low-pass must pass a car's roll mode (1 to 3 Hz) and stay above "
        "its 0.05 Hz high-pass; above 20 Hz it passes the sensors' noise into the "
        "derivatives it fits and nears the 50 Hz Nyquist frequency of a 100 Hz loop",
    ),
    "adapt_memory": Bound(
        1.0,
        86400.0,
        "s",
        "shorter than a roll period (about 1 s) the fit follows noise; longer than a day "
        "of driving it never forgets a load that has changed",
    ),
    "adapt_carry_over": Bound(
        0.001,
        1.0,
        "",
        "the share of an earlier run's learning a new one starts with: 1 is all of it; "
        "below 0.1 % it is none (a load may have been put on between the runs)",
    ),
    "adapt_apply_interval": _up_to(3600.0, "s", "0: every step; " + _HOLD),
    "adapt_configured_rel_std": Bound(
        0.001,
        10.0,
        "",
        "relative: no roll model is known to better than 0.1 %, and one known to 1000 % "
        "is beaten by any fit",
    ),
    "ltr_caution": _up_to(1.0, "", "a load transfer ratio of 1 is wheel lift: more warns late"),
    "ltr_warning": _up_to(1.0, "", "a load transfer ratio of 1 is wheel lift: more warns late"),
    "ltr_critical": _up_to(
        1.0,
        "",
        "the rollover index is bounded by the load transfer of a wheel lifting, 1: a higher "
        "threshold is never reached",
    ),
    "warning_hysteresis": _up_to(1.0, "", "more is the whole way from 0 to wheel lift (1)"),
    "warning_hold": _up_to(3600.0, "s", _HOLD),
    "lookahead": _up_to(
        2.0, "s", "the roll mode settles within about a second: beyond 2 s it predicts nothing"
    ),
    "ttr_critical": _up_to(
        5.1, "s", "the time to rollover is predicted up to 5.1 s (ROLLCAN_WARNING's range)"
    ),
}
"""Every number of EstimatorConfig: [lo, hi] and why (check-config and replay refuse a value
outside with the reason; tests/estimation/test_config_bounds.py replays each end)."""


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """Settings of the estimator bank. Angles in rad, rates in rad/s, times in s."""

    # Sensor white noise (1 sigma).
    sigma_delta: float = 0.1 * _DEG / 16.0  # road-wheel angle, rad (0.1 deg at the handwheel)
    sigma_yaw_rate: float = 0.2 * _DEG  # rad/s
    sigma_roll_rate: float = 0.2 * _DEG  # rad/s
    sigma_ay: float = 0.08  # m/s^2
    # Model uncertainty: white disturbances on the model's accelerations (1 sigma per step).
    sigma_lateral_accel: float = 0.5  # m/s^2, on dv_y/dt (tyre-force model error)
    sigma_yaw_accel: float = 0.2  # rad/s^2, on dr/dt
    sigma_roll_accel: float = 0.5  # rad/s^2, on dp/dt (roll-moment model error)
    # Initial uncertainty (1 sigma) of the Kalman filters.
    initial_sigma_vy: float = 0.5  # m/s
    initial_sigma_r: float = 0.05  # rad/s
    initial_sigma_phi: float = 2.0 * _DEG  # rad
    initial_sigma_p: float = 5.0 * _DEG  # rad/s
    # 3-DOF model scheduling.
    min_speed: float = 3.0  # m/s; below it (or reversing) E1/E3 held and flagged, v_y no-slip
    vx_quantum: float = 0.05  # m/s; discretisations are cached per quantum of v_x (0: exact)
    # A step longer than this (a stalled loop) restarts every estimator: the model
    # disturbances grow with dt^2 over one step, and a 30 s step of the 3-DOF filter
    # diverges (roll rate near 2 rad/s after a steady turn); 1 s changes it by < 0.1 deg/s.
    max_dt: float = 1.0  # s
    # Longitudinal speed filter, eq. (9): c_v2 = w^2, c_v1 = 2 zeta w, d_v2 = c_v2.
    speed_filter_hz: float = 2.0  # natural frequency w / 2 pi, Hz
    speed_filter_zeta: float = 0.7
    speed_filter_dv1: float | None = 0.0  # 1/s; None: d_v1 = c_v1 (no ramp lag, passes spikes)
    # Lateral velocity integrators (leaky: 1 / (s + 1/tau)).
    tau_vy_old: float = 3.0  # s
    tau_vy_new: float = 3.0  # s
    # E5, the roll KF with sensor-bias states (rollcan's own).
    e5_sigma_roll_accel: float = 0.3  # rad/s^2
    initial_sigma_gyro_bias: float = 0.5 * _DEG  # rad/s
    gyro_bias_walk: float = 0.01 * _DEG  # rad/s per sqrt(s), random walk of the bias
    # The 1-DOF model's errors while a_y changes fast are not the gyro's bias: the bias is
    # held, and only the roll and its rate learn from the gyro, while |da_y,m/dt|
    # (low-passed) exceeds this and for e5_bias_hold s after.
    e5_bias_hold_ay_rate: float = 5.0  # m/s^3
    e5_bias_hold: float = 0.5  # s
    initial_sigma_accel_bias: float = 0.2  # m/s^2
    accel_bias_walk: float = 0.002  # m/s^2 per sqrt(s)
    straight_ay_sigma: float = 0.05  # m/s^2, lateral specific force allowed when straight
    # With road_tilt: a straight's a_y,m also holds the road's unknown cross slope, the same
    # from one step to the next; allowed as this much, independent only over this long.
    straight_cross_slope: float = 0.5 * _DEG  # rad
    straight_cross_slope_time: float = 1.0  # s
    straight_max_steer: float = 0.3 * _DEG  # rad road-wheel angle: "driving straight" below
    straight_max_yaw_rate: float = 1.0 * _DEG  # rad/s
    straight_max_ay: float = 0.3  # m/s^2
    straight_min_speed: float = 5.0  # m/s
    # E6, lateral velocity anchored to E3 in the linear range (rollcan's own).
    e6_sigma_anchor: float = 0.05  # m/s, E3's v_y error in the linear range
    e6_sigma_rate: float = 0.3  # m/s^2, white error of the kinematic rate (10)
    e6_bias_walk: float = 0.005  # m/s^2 per sqrt(s), drift of the kinematic-rate bias
    e6_initial_sigma_bias: float = 0.2  # m/s^2
    e6_tau_free: float = 10.0  # s, leak of the integrator
    e6_linear_limit: float = 4.0  # m/s^2 of |a_y,m| (the 3-DOF model holds to ~0.4 g)
    e6_release_hold: float = 1.0  # s the anchor stays off after a non-linear episode
    e6_straight_hold: float = 1.0  # s of straight driving (steer, a_y,m) before v_y = 0 is used
    e6_sigma_straight: float = 0.1  # m/s, v_y allowed while driving straight
    e6_reanchor_after: float = 3.0  # s an anchor may be gated out before E6 restarts on it
    # Plausible sideslip: |v_y| <= v_x tan(beta), beta from vy_beta_min near straight to
    # vy_beta_max once |a_y,m| (peak envelope, decaying with vy_beta_hold) reaches
    # e6_linear_limit; beyond it v_y is pulled back and flagged for vy_flag_hold.
    vy_beta_min: float = 5.0 * _DEG  # rad
    vy_beta_max: float = 60.0 * _DEG  # rad (spin-outs in the study reach 53 deg)
    vy_beta_hold: float = 2.0  # s
    vy_flag_hold: float = 1.0  # s
    # Online adaptation of the 1-DOF roll model (rollcan.estimation.adaptation).
    adapt: bool = True  # learn the roll model while driving (needs a roll-rate sensor)
    # estimate the road's bank and grade and take them out (docs/roads.md)
    road_tilt: bool = True
    adapt_bandwidth: float = 3.0  # Hz, the regression's low-pass
    adapt_memory: float = 120.0  # s of learning (excited driving) the estimate remembers
    # share of an earlier run's learning a new one starts with (a state file): a load may
    # have been put on at the standstill between them
    adapt_carry_over: float = 0.05
    adapt_apply_interval: float = 5.0  # s between switches of the coefficients in use
    adapt_configured_rel_std: float | None = None
    """Relative uncertainty of the vehicle file's roll model, which the adapted one must
    beat to be used; None: 0.3 (K, w_n) and 0.5 (zeta) for a data-sheet vehicle, 0.05 for
    a calibrated one (a [roll] table)."""
    # Rollover warning.
    ltr_caution: float = 0.6
    ltr_warning: float = 0.8
    ltr_critical: float = 0.95
    warning_hysteresis: float = 0.1  # the index must fall this far below a level to leave it
    warning_hold: float = 0.5  # s a level is held at least
    lookahead: float = 0.1  # s, roll extrapolation horizon of the predicted index
    ttr_critical: float = 0.25  # s, time to rollover that raises the level to critical
    # (only while |LTR| >= ltr_caution)

    # Which estimators give the primary values: "rollcan" (E5 for roll, E6 for v_y: the
    # most accurate in the three-vehicle study, docs/results.md) or "paper" (E2 or E4 for
    # roll, the new method (10) for v_y, as the paper concludes).
    primary: str = "rollcan"

    def __post_init__(self) -> None:
        if not isinstance(self.primary, str) or self.primary not in PRIMARY_POLICIES:
            raise ConfigError(f"primary = {self.primary!r}: must be one of {PRIMARY_POLICIES}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "primary" or (value is None and f.default is None):
                continue
            if f.type == "bool":
                if not isinstance(value, bool):
                    raise ConfigError(f"{f.name} = {value!r}: must be true or false")
                continue
            number = isinstance(value, int | float) and not isinstance(value, bool)
            bound = BOUNDS[f.name]
            if not (number and math.isfinite(value)):
                raise ConfigError(
                    f"{f.name} = {value!r}: must be a finite number in "
                    f"[{bound.lo:g}, {bound.hi:g}]{_unit(bound)}"
                )
            if not bound.lo <= value <= bound.hi:
                raise ConfigError(
                    f"{f.name} = {value!r}: must be in [{bound.lo:g}, {bound.hi:g}]"
                    f"{_unit(bound)}: {bound.reason}"
                )
        if not self.ltr_caution < self.ltr_warning < self.ltr_critical:
            raise ConfigError(
                "ltr_caution < ltr_warning < ltr_critical must hold, got "
                f"{self.ltr_caution}, {self.ltr_warning}, {self.ltr_critical}"
            )
        if self.min_speed < max(MIN_SPEED_FLOOR, self.vx_quantum):
            raise ConfigError(
                f"min_speed = {self.min_speed!r}: must be at least {MIN_SPEED_FLOOR} m/s and "
                f"at least vx_quantum ({self.vx_quantum} m/s): the 3-DOF model needs v_x > 0"
            )
        if not self.vy_beta_min <= self.vy_beta_max:
            raise ConfigError(
                f"vy_beta_min <= vy_beta_max must hold, got {self.vy_beta_min}, {self.vy_beta_max}"
            )


def _unit(bound: Bound) -> str:
    return f" {bound.unit}" if bound.unit else ""


def estimator_config_from_dict(data: dict[str, Any], source: str = "estimator") -> EstimatorConfig:
    """Build settings from a TOML table; unknown keys are an error, missing keys default."""
    check_keys(data, EstimatorConfig, source)
    try:
        return EstimatorConfig(**data)
    except (ConfigError, TypeError) as exc:
        raise ConfigError(f"{source}: {exc}") from None
