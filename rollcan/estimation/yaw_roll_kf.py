"""E1 and E3: Kalman filters on the 3-DOF yaw-roll model, scheduled on v_x.

E1 measures yaw rate and roll rate, E3 yaw rate only (docs/paper.md). The model is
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
from rollcan.estimation.kalman import (
    FloatKalmanFilter4,
    StepSizeCache,
    Sym4,
    Vec4,
    flat,
    packed4,
)
from rollcan.estimation.yaw_roll_model import bank_input, yaw_roll_matrices
from rollcan.vehicle import VehicleParams

_H_R = (0.0, 1.0, 0.0, 0.0)
_H_P = (0.0, 0.0, 0.0, 1.0)


_Floats = tuple[tuple[float, ...], Vec4, Sym4, Vec4]
_Entry = tuple[np.ndarray, np.ndarray, np.ndarray, _Floats]
"""(Ad, Bd, Qd) and the same as Python floats (Ad row-major, Bd, Qd packed, and Bd's
column for sin(bank))."""


class YawRollDiscretisations:
    """The 3-DOF model discretised per (v_x quantum, step size), made on first use.

    One StepSizeCache per speed quantum. E1 and E3 run the same model with the same
    noises, so the bank gives both one instance: each new speed quantum costs one
    discretisation (a scipy expm, the dearest thing a step can do; docs/performance.md),
    not two.
    """

    LIMIT = 4096
    """Discretisations held at most (all are dropped past it: a jittery replay's dt)."""

    def __init__(self, vehicle: VehicleParams, config: EstimatorConfig) -> None:
        self.vehicle = vehicle
        self.config = config
        self._by_speed: dict[float, StepSizeCache[_Entry]] = {}
        self._held = 0
        self._last: tuple[float, float, _Entry] | None = None  # E3 asks for E1's right after
        self._steady: dict[float, tuple[float, float]] = {}

    def __len__(self) -> int:
        """The discretisations held (speed quanta times step-size bins)."""
        return self._held

    def _speed_key(self, vx: float) -> tuple[float, float]:
        """(cache key, the speed the model is made for): v_x rounded to its quantum."""
        q = self.config.vx_quantum
        if q > 0:
            key = round(vx / q)
            return key, key * q
        return vx, vx

    def _entries(self, vx: float) -> StepSizeCache[_Entry]:
        key, vx_model = self._speed_key(vx)
        cache = self._by_speed.get(key)
        if cache is None:
            cache = self._by_speed[key] = StepSizeCache(
                lambda dt: self._make(vx_model, dt), limit=self.LIMIT
            )
        return cache

    def _make(self, vx: float, dt: float) -> _Entry:
        if self._held >= self.LIMIT:
            self._by_speed.clear()  # the cache being filled lives on until its next miss
            self._held = 0
        self._held += 1
        A, B = yaw_roll_matrices(self.vehicle, vx)
        Ad, Bd2 = zoh(A, np.column_stack((B[:, 0], bank_input(self.vehicle, vx))), dt)
        Bd = Bd2[:, :1]
        c = self.config
        disturbance = np.diag(
            [c.sigma_lateral_accel * dt, c.sigma_yaw_accel * dt, 0.0, c.sigma_roll_accel * dt]
        )
        Qd = Bd @ Bd.T * c.sigma_delta**2 + disturbance @ disturbance
        bd = Bd[:, 0].copy()
        b0, b1, b2, b3 = flat(bd)
        g0, g1, g2, g3 = flat(Bd2[:, 1].copy())
        return Ad, bd, Qd, (flat(Ad), (b0, b1, b2, b3), packed4(Qd), (g0, g1, g2, g3))

    def arrays(self, vx: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Ad, Bd, Qd) for forward speed `vx` m/s and step `dt` s, cached per v_x quantum
        and step-size bin (kalman.dt_bin: a jittery dt shares its bin's first one).

        Qd combines the steering-angle noise through Bd and white model disturbances on
        the three accelerations (config sigmas), each held over one step.
        """
        Ad, Bd, Qd, _ = self._entries(vx).get(dt)
        return Ad, Bd, Qd

    def steady_vy(self, vx: float, delta_f: float, sin_bank: float) -> float:
        """The model's steady v_y, m/s, for a held road-wheel angle (rad) and bank at
        `vx` m/s: the crab a cross slope needs (the tyres' slip carries gravity's pull)."""
        key, vx_model = self._speed_key(vx)
        gains = self._steady.get(key)
        if gains is None:
            A, B = yaw_roll_matrices(self.vehicle, vx_model)
            inputs = np.column_stack((B[:, 0], bank_input(self.vehicle, vx_model)))
            k = -np.linalg.solve(A, inputs)[0]
            if len(self._steady) >= self.LIMIT:
                self._steady.clear()
            gains = self._steady[key] = (float(k[0]), float(k[1]))
        return gains[0] * delta_f + gains[1] * sin_bank

    def floats(self, vx: float, dt: float) -> _Floats:
        """arrays(vx, dt) as (Ad row-major, Bd, Qd packed) Python floats, and the bank's
        input column."""
        last = self._last
        if last is not None and last[0] == vx and last[1] == dt:
            return last[2][3]
        entry = self._entries(vx).get(dt)
        self._last = (vx, dt, entry)
        return entry[3]


class YawRollKF:
    """A Kalman filter on x = [v_y, r, phi, p] with input delta_f.

    `uses_roll_rate` True is E1 (z = [r_m, p_m]), False is E3 (z = [r_m]). `model` is
    the discretisation cache to use (shared by E1 and E3 in the bank); a new one if None.
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        config: EstimatorConfig,
        uses_roll_rate: bool,
        model: YawRollDiscretisations | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.config = config
        self.uses_roll_rate = uses_roll_rate
        self.model = model if model is not None else YawRollDiscretisations(vehicle, config)
        c = config
        self._P0 = (
            np.diag([c.initial_sigma_vy, c.initial_sigma_r, c.initial_sigma_phi, c.initial_sigma_p])
            ** 2
        )
        self._P0_packed = packed4(self._P0)
        self.kf = FloatKalmanFilter4((0.0, 0.0, 0.0, 0.0), self._P0_packed)
        self._r_r = c.sigma_yaw_rate**2
        self._r_p = c.sigma_roll_rate**2

    def discretised(self, vx: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Ad, Bd, Qd) for forward speed `vx` m/s and step `dt` s (see the model's arrays)."""
        return self.model.arrays(vx, dt)

    def step(
        self,
        vx: float,
        delta_f: float,
        dt: float,
        yaw_rate: float | None,
        roll_rate: float | None,
        sin_bank: float = 0.0,
    ) -> None:
        """One predict/update with the road's sin(bank) as a known input. Measurements
        that are None are not used this step; `roll_rate` is the body's, relative to the
        road (the gyro's reading less the road's roll rate).

        The two measurements' noises are independent, so r_m then p_m as scalar updates
        is the joint update.
        """
        Ad, Bd, Qd, Gd = self.model.floats(vx, dt)
        d, b = delta_f, sin_bank
        self.kf.predict(
            Ad,
            Qd,
            (
                Bd[0] * d + Gd[0] * b,
                Bd[1] * d + Gd[1] * b,
                Bd[2] * d + Gd[2] * b,
                Bd[3] * d + Gd[3] * b,
            ),
        )
        if yaw_rate is not None:
            self.kf.update(_H_R, yaw_rate, self._r_r)
        if self.uses_roll_rate and roll_rate is not None:
            self.kf.update(_H_P, roll_rate, self._r_p)

    def hold(self, r: float, phi: float, p: float, vy: float = 0.0) -> None:
        """Re-initialise for a later restart (low speed) with the given v_y, r, phi, p."""
        self.kf.x = (float(vy), float(r), float(phi), float(p))
        self.kf.P = self._P0_packed

    @property
    def state(self) -> np.ndarray:
        """[v_y m/s, r rad/s, phi rad, p rad/s] (a copy; `kf.x` holds the floats)."""
        return np.array(self.kf.x)
