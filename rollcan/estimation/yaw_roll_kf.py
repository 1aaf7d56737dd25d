"""E1 and E3: Kalman filters on the 3-DOF yaw-roll model, scheduled on v_x.

E1 measures yaw rate and roll rate, E3 yaw rate only (PAPER.md). The model is
discretised exactly (zero-order hold) for the loop step whenever v_x moves to another
`vx_quantum`; discretisations are cached, so a drive revisits them for free. Below
`min_speed` (or reversing) the model degenerates: the filter is not stepped, its state is
re-initialised from outside (v_y = 0, r = r_m, roll from the 1-DOF estimate) and the
caller flags the output as held.
"""

from __future__ import annotations

import numpy as np

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.discretize import zoh
from rollcan.estimation.kalman import LinearKalmanFilter
from rollcan.estimation.yaw_roll_model import yaw_roll_matrices
from rollcan.vehicle import VehicleParams

_H_R = np.array([[0.0, 1.0, 0.0, 0.0]])
_H_RP = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


class YawRollKF:
    """A Kalman filter on x = [v_y, r, phi, p] with input delta_f.

    `uses_roll_rate` True is E1 (z = [r_m, p_m]), False is E3 (z = [r_m]).
    """

    def __init__(
        self, vehicle: VehicleParams, config: EstimatorConfig, uses_roll_rate: bool
    ) -> None:
        self.vehicle = vehicle
        self.config = config
        self.uses_roll_rate = uses_roll_rate
        c = config
        self._P0 = (
            np.diag([c.initial_sigma_vy, c.initial_sigma_r, c.initial_sigma_phi, c.initial_sigma_p])
            ** 2
        )
        self.kf = LinearKalmanFilter(np.zeros(4), self._P0)
        self._R_r = np.array([[c.sigma_yaw_rate**2]])
        self._R_rp = np.diag([c.sigma_yaw_rate**2, c.sigma_roll_rate**2])
        self._cache: dict[tuple[int, float], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def discretised(self, vx: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Ad, Bd, Qd) for forward speed `vx` m/s and step `dt` s, cached per v_x quantum.

        Qd combines the steering-angle noise through Bd and white model disturbances on
        the three accelerations (config sigmas), each held over one step.
        """
        q = self.config.vx_quantum
        key = (round(vx / q), dt) if q > 0 else (vx, dt)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        vx_model = key[0] * q if q > 0 else vx
        A, B = yaw_roll_matrices(self.vehicle, vx_model)
        Ad, Bd = zoh(A, B, dt)
        c = self.config
        disturbance = np.diag(
            [c.sigma_lateral_accel * dt, c.sigma_yaw_accel * dt, 0.0, c.sigma_roll_accel * dt]
        )
        Qd = Bd @ Bd.T * c.sigma_delta**2 + disturbance @ disturbance
        entry = (Ad, Bd[:, 0].copy(), Qd)
        if len(self._cache) > 4096:  # bound memory if dt keeps changing (jittery replay)
            self._cache.clear()
        self._cache[key] = entry
        return entry

    def step(
        self, vx: float, delta_f: float, dt: float, yaw_rate: float | None, roll_rate: float | None
    ) -> None:
        """One predict/update. Measurements that are None are not used this step."""
        Ad, Bd, Qd = self.discretised(vx, dt)
        self.kf.predict(Ad, Qd, Bd * delta_f)
        use_p = self.uses_roll_rate and roll_rate is not None
        if yaw_rate is not None and use_p:
            self.kf.update(np.array([yaw_rate, roll_rate]), _H_RP, self._R_rp)
        elif yaw_rate is not None:
            self.kf.update(np.array([yaw_rate]), _H_R, self._R_r)
        elif use_p:
            self.kf.update(np.array([roll_rate]), _H_RP[1:], self._R_rp[1:, 1:])

    def hold(self, r: float, phi: float, p: float) -> None:
        """Re-initialise for a later restart (low speed): v_y = 0 and the given r, phi, p."""
        self.kf.reset(np.array([0.0, r, phi, p]), self._P0)

    @property
    def state(self) -> np.ndarray:
        """[v_y m/s, r rad/s, phi rad, p rad/s]."""
        return self.kf.x
