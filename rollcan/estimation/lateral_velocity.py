"""Lateral velocity by integrating the kinematics, eq. (7) and (10).

    old (7):  dv_y/dt = a_y,m - r v_x,wh                      (no gravity term)
    new (10): dv_y/dt = a_y,m - r v_x,m,flt - g sin(phi_hat)  (roll-compensated, filtered v_x)

Both use a limited-bandwidth (leaky) integrator 1/(s + 1/tau) against sensor bias and drift
(Chen and Lin, US 2004/0199321): a constant input error e then gives at most e tau.
"""

from __future__ import annotations

import math

from rollcan.vehicle import G


class LeakyIntegrator:
    """y' = u - y / tau, discretised exactly for an input held over the step."""

    def __init__(self, tau: float) -> None:
        if not tau > 0:
            raise ValueError(f"tau must be > 0, got {tau}")
        self.tau = tau
        self.y = 0.0
        self._dt = -1.0
        self._decay = 1.0
        self._gain = 0.0

    def step(self, u: float, dt: float) -> float:
        """Integrate `u` (units/s) over `dt` s; returns the new output."""
        if dt != self._dt:
            self._decay = math.exp(-dt / self.tau)
            self._gain = self.tau * (1.0 - self._decay)
            self._dt = dt
        self.y = self._decay * self.y + self._gain * u
        return self.y

    def reset(self, y: float = 0.0) -> None:
        self.y = y


def vy_rate_old(ay_m: float, yaw_rate: float, vx_wheels: float) -> float:
    """dv_y/dt by eq. (7), m/s^2."""
    return ay_m - yaw_rate * vx_wheels


def vy_rate_new(ay_m: float, yaw_rate: float, vx_filtered: float, phi: float) -> float:
    """dv_y/dt by eq. (10), m/s^2 (phi in rad, the 1-DOF roll estimate)."""
    return ay_m - yaw_rate * vx_filtered - G * math.sin(phi)
