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


class AnchoredIntegrator:
    """E6 (rollcan's own, beyond the paper): eq. (10) integrated, anchored to E1 when linear.

    In the linear range (|a_y,m| below `linear_limit`) the 3-DOF model's v_y (E1) is
    accurate and drift-free, so the integral is pulled towards it with time constant
    `tau_anchor`; beyond the range the linear tyre model fails (paper finding 3) and the
    integral runs free with the long leak `tau_free`. After a non-linear episode the
    anchor stays released for `release_hold` seconds while E1 recovers.

        dv_y/dt = rate_new - (v_y - v_y,E1) / tau_anchor   (linear range)
        dv_y/dt = rate_new - v_y / tau_free                (beyond)
    """

    def __init__(
        self, tau_anchor: float, tau_free: float, linear_limit: float, release_hold: float
    ) -> None:
        if not (tau_anchor > 0 and tau_free > 0):
            raise ValueError("tau_anchor and tau_free must be > 0")
        self.tau_anchor = tau_anchor
        self.tau_free = tau_free
        self.linear_limit = linear_limit
        self.release_hold = release_hold
        self.y = 0.0
        self.anchored = True
        self._since_nonlinear = release_hold

    def step(self, rate: float, ay_m: float | None, vy_linear: float | None, dt: float) -> float:
        """Integrate `rate` (m/s^2) over `dt` s; `vy_linear` is E1's v_y or None if unusable."""
        if ay_m is None or abs(ay_m) > self.linear_limit:
            self._since_nonlinear = 0.0
        else:
            self._since_nonlinear += dt
        self.anchored = vy_linear is not None and self._since_nonlinear >= self.release_hold
        if self.anchored:
            decay = math.exp(-dt / self.tau_anchor)
            target = vy_linear + self.tau_anchor * rate  # equilibrium of the anchored ODE
        else:
            decay = math.exp(-dt / self.tau_free)
            target = self.tau_free * rate
        self.y = decay * self.y + (1.0 - decay) * target
        return self.y

    def reset(self, y: float = 0.0) -> None:
        self.y = y
        self._since_nonlinear = self.release_hold
