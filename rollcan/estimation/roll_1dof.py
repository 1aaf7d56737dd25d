"""E2 and E4: estimators on the 1-DOF roll model, eq. (5)-(6).

    d2phi/dt2 + c_r1 dphi/dt + c_r2 phi = d_r1 a_y,m,    x = [phi, p], input a_y,m

E2 is a Kalman filter on this model measuring the roll rate p_m; E4 is the model run open
loop (no feedback), i.e. the transfer function (6) discretised exactly with a
zero-order hold. The measured lateral acceleration already carries the tyres'
non-linearity, which is why this model stays usable beyond the linear range.
"""

from __future__ import annotations

import numpy as np

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.discretize import zoh
from rollcan.estimation.kalman import FloatKalmanFilter2, StepSizeCache, Sym2, flat, packed2
from rollcan.vehicle import RollCoefficients

_H_P = (0.0, 1.0)


def roll_matrices(c: RollCoefficients) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A (2, 2), B (2, 1)) of the 1-DOF roll model."""
    A = np.array([[0.0, 1.0], [-c.c_r2, -c.c_r1]])
    B = np.array([[0.0], [c.d_r1]])
    return A, B


_Floats = tuple[tuple[float, float, float, float], tuple[float, float]]
"""(Ad row-major, Bd) as Python floats."""


class RollDiscretisations:
    """ZOH matrices of the roll model per step size (see StepSizeCache).

    `floats_at` gives the same (Ad row-major, Bd) as Python floats for the plain-float step.
    """

    def __init__(self, coefficients: RollCoefficients) -> None:
        self.A, self.B = roll_matrices(coefficients)
        self.cache = StepSizeCache(self._make)
        """Per step-size bin: Ad, Bd and the same as floats."""

    def _make(self, dt: float) -> tuple[np.ndarray, np.ndarray, _Floats]:
        Ad, Bd = zoh(self.A, self.B, dt)
        Bd = Bd[:, 0].copy()
        a00, a01, a10, a11 = flat(Ad)
        b0, b1 = flat(Bd)
        return Ad, Bd, ((a00, a01, a10, a11), (b0, b1))

    def at(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(Ad, Bd) for a step of `dt` s."""
        Ad, Bd, _ = self.cache.get(dt)
        return Ad, Bd

    def floats_at(self, dt: float) -> _Floats:
        """at(dt) as (Ad row-major, Bd) Python floats."""
        return self.cache.get(dt)[2]


class OpenLoopRoll:
    """E4: eq. (6) run open loop. State [phi rad, p rad/s]."""

    def __init__(self, coefficients: RollCoefficients) -> None:
        self.coefficients = coefficients
        self.model = RollDiscretisations(coefficients)
        self.x: tuple[float, float] = (0.0, 0.0)

    def with_coefficients(self, coefficients: RollCoefficients) -> OpenLoopRoll:
        """The same state on another roll model."""
        other = OpenLoopRoll(coefficients)
        other.x = self.x
        return other

    def step(self, ay_m: float, dt: float) -> None:
        """Advance one step with a_y,m (m/s^2) held over it."""
        (a00, a01, a10, a11), (b0, b1) = self.model.floats_at(dt)
        x0, x1 = self.x
        self.x = (a00 * x0 + a01 * x1 + b0 * ay_m, a10 * x0 + a11 * x1 + b1 * ay_m)

    def reset(self) -> None:
        self.x = (0.0, 0.0)


class RollRateKF:
    """E2: Kalman filter on the 1-DOF model, input a_y,m, measurement p_m.

    Process noise is the accelerometer's white noise through the input matrix plus a white
    roll-acceleration disturbance (config); measurement noise is the roll gyro's.
    """

    def __init__(self, coefficients: RollCoefficients, config: EstimatorConfig) -> None:
        self.coefficients = coefficients
        self.model = RollDiscretisations(coefficients)
        self.config = config
        self._P0 = np.diag([config.initial_sigma_phi, config.initial_sigma_p]) ** 2
        self.kf = FloatKalmanFilter2((0.0, 0.0), packed2(self._P0))
        self._r = config.sigma_roll_rate**2
        self._Q = StepSizeCache(self._make_noise)

    def _make_noise(self, dt: float) -> tuple[np.ndarray, Sym2]:
        c = self.config
        Bd = self.model.at(dt)[1]
        disturbance = np.array([0.0, c.sigma_roll_accel * dt])
        Q = np.outer(Bd, Bd) * c.sigma_ay**2 + np.diag(disturbance**2)
        return Q, packed2(Q)

    def process_noise(self, dt: float) -> np.ndarray:
        """Qd for a step of `dt` s."""
        return self._Q.get(dt)[0]

    def with_coefficients(self, coefficients: RollCoefficients) -> RollRateKF:
        """The same state and covariance on another roll model."""
        other = RollRateKF(coefficients, self.config)
        other.kf.x, other.kf.P = self.kf.x, self.kf.P
        return other

    def step(self, ay_m: float, dt: float, roll_rate: float | None) -> None:
        """One predict with a_y,m (m/s^2) and, if given, an update with p_m (rad/s)."""
        Ad, (b0, b1) = self.model.floats_at(dt)
        self.kf.predict(Ad, self._Q.get(dt)[1], (b0 * ay_m, b1 * ay_m))
        if roll_rate is not None:
            self.kf.update(_H_P, roll_rate, self._r)

    def reset(self) -> None:
        self.kf.x, self.kf.P = (0.0, 0.0), packed2(self._P0)

    @property
    def state(self) -> np.ndarray:
        """[phi rad, p rad/s] (a copy; `kf.x` holds the floats)."""
        return np.array(self.kf.x)
