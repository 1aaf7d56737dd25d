"""E5 (rollcan's own, beyond the paper): the 1-DOF roll KF with sensor-bias states.

    x = [phi, p, b_g, b_a]
    dphi/dt = p,  dp/dt = -c_r2 phi - c_r1 p + d_r1 (a_y,m - b_a),  db_g/dt = w_g,  db_a/dt = w_a
    z = p_m = p + b_g + v                 (when the car has a roll-rate gyro)
    z = a_y,m = b_a + v'                  (pseudo-measurement while driving straight)

E2 takes the gyro's output as the roll rate, so a gyro bias (0.2 deg/s on the reference
car) is read as a slow roll; E4 takes the accelerometer's bias (0.05 m/s^2) as lateral
acceleration, which is a roll offset of d_r1 / c_r2 * b_a. With both biases as states the
filter removes them: the gyro bias shows against the model's low-frequency anchor, the
accelerometer bias while the car drives straight, when the true lateral specific force is
zero on a level road. A banked or crowned road reads as accelerometer bias there; its
allowance is `straight_ay_sigma`, and with `road_tilt` an unknown cross slope of
`straight_cross_slope` that stays for `straight_cross_slope_time` (so that a straight on a
cross slope teaches the bias slowly, and the bank estimate takes the slope). Without a
roll-rate gyro E5 is E4 with the accelerometer bias removed.

While a_y,m changes fast the model's own transient errors would be read as gyro bias: the
gyro's update then holds the bias (`bias_held`, `e5_bias_hold_ay_rate`, `e5_bias_hold`).
"""

from __future__ import annotations

import math

import numpy as np

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.discretize import zoh
from rollcan.estimation.kalman import FloatKalmanFilter4, StepSizeCache, Sym4, flat, packed4
from rollcan.estimation.lateral_rise import LowPassRate
from rollcan.vehicle import G, RollCoefficients

_H_P = (0.0, 1.0, 1.0, 0.0)
_H_STRAIGHT = (0.0, 0.0, 0.0, 1.0)
_GYRO_BIAS = 2  # the state index of the gyro's bias
AY_RATE_TAU = 0.05
"""s: the low-pass on a_y,m's rate that opens the bias hold (the reference accelerometer's
0.08 m/s^2 of white noise at 100 Hz is 1.4 m/s^3 RMS through it, against the default
threshold of 5)."""


class RollBiasKF:
    """E5: x = [phi rad, p rad/s, gyro bias rad/s, accelerometer bias m/s^2], input a_y,m."""

    def __init__(self, coefficients: RollCoefficients, config: EstimatorConfig) -> None:
        self.coefficients = coefficients
        c = coefficients
        self._A = np.array(
            [
                [0.0, 1.0, 0.0, 0.0],
                [-c.c_r2, -c.c_r1, 0.0, -c.d_r1],
                [0.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 0.0],
            ]
        )
        self._B = np.array([[0.0], [c.d_r1], [0.0], [0.0]])
        self.config = config
        k = config
        self._P0 = (
            np.diag(
                [
                    k.initial_sigma_phi,
                    k.initial_sigma_p,
                    k.initial_sigma_gyro_bias,
                    k.initial_sigma_accel_bias,
                ]
            )
            ** 2
        )
        self._P0_packed = packed4(self._P0)
        self.kf = FloatKalmanFilter4((0.0, 0.0, 0.0, 0.0), self._P0_packed)
        self._r_p = k.sigma_roll_rate**2
        self._ay_rate = LowPassRate(AY_RATE_TAU)
        self._since_transient = math.inf
        """s since a_y,m last changed faster than `e5_bias_hold_ay_rate`."""
        self._r_straight = k.sigma_ay**2 + k.straight_ay_sigma**2
        # a cross slope is one error for a second of steps, not a new one each step
        self._r_cross = (
            (G * math.sin(k.straight_cross_slope)) ** 2 * k.straight_cross_slope_time
            if k.road_tilt
            else 0.0
        )
        self.discretisations = StepSizeCache(self._make)
        """Per step-size bin: (Ad, Bd, Qd) and the same as floats."""

    def _make(
        self, dt: float
    ) -> tuple[
        tuple[np.ndarray, np.ndarray, np.ndarray], tuple[tuple[float, ...], tuple[float, ...], Sym4]
    ]:
        Ad, Bd = zoh(self._A, self._B, dt)
        k = self.config
        Bd = Bd[:, 0].copy()
        disturbance = np.array(
            [
                0.0,
                k.e5_sigma_roll_accel * dt,
                k.gyro_bias_walk * dt**0.5,
                k.accel_bias_walk * dt**0.5,
            ]
        )
        Q = np.outer(Bd, Bd) * k.sigma_ay**2 + np.diag(disturbance**2)
        return (Ad, Bd, Q), (flat(Ad), flat(Bd), packed4(Q))

    def discretised(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Ad, Bd, Qd) for a step of `dt` s (cached per step-size bin)."""
        return self.discretisations.get(dt)[0]

    def step(self, ay_m: float, dt: float, roll_rate: float | None, straight: bool) -> None:
        """Predict with a_y,m (m/s^2); update with p_m (rad/s) if given, and, while
        `straight`, with the pseudo-measurement that a_y,m is the accelerometer's bias."""
        Ad, Bd, Q = self.discretisations.get(dt)[1]
        self.kf.predict(Ad, Q, (Bd[0] * ay_m, Bd[1] * ay_m, Bd[2] * ay_m, Bd[3] * ay_m))
        if abs(self._ay_rate.step(ay_m, dt)) > self.config.e5_bias_hold_ay_rate:
            self._since_transient = 0.0
        else:
            self._since_transient += dt
        if roll_rate is not None:
            hold = _GYRO_BIAS if self.bias_held else -1
            self.kf.update(_H_P, roll_rate, self._r_p, hold)
        if straight:
            self.kf.update(_H_STRAIGHT, ay_m, self._r_straight + self._r_cross / dt)

    @property
    def bias_held(self) -> bool:
        """True while the gyro's bias is held: a_y,m changed faster than
        `e5_bias_hold_ay_rate` within the last `e5_bias_hold` s."""
        return self._since_transient < self.config.e5_bias_hold

    def reset(self) -> None:
        self.kf.x, self.kf.P = (0.0, 0.0, 0.0, 0.0), self._P0_packed
        self._ay_rate = LowPassRate(AY_RATE_TAU)
        self._since_transient = math.inf

    def with_coefficients(self, coefficients: RollCoefficients) -> RollBiasKF:
        """The same state and covariance on another roll model."""
        other = RollBiasKF(coefficients, self.config)
        other.kf.x, other.kf.P = self.kf.x, self.kf.P
        other._ay_rate, other._since_transient = self._ay_rate, self._since_transient
        return other

    def restore_biases(self, gyro: float, gyro_var: float, accel: float, accel_var: float) -> None:
        """Start from biases learnt before (rad/s, m/s^2, and their variances), no wider
        than the configured initial uncertainty; the roll and its rate are left alone."""
        phi, p, _, _ = self.kf.x
        self.kf.x = (phi, p, gyro, accel)
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self._P0_packed
        p22 = min(max(gyro_var, 0.0), p22)
        p33 = min(max(accel_var, 0.0), p33)
        self.kf.P = (p00, p01, p02, p03, p11, p12, p13, p22, p23, p33)

    @property
    def state(self) -> np.ndarray:
        """[phi rad, p rad/s, gyro bias rad/s, accelerometer bias m/s^2] (a copy of `kf.x`)."""
        return np.array(self.kf.x)
