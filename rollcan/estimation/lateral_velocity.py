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
    """E6 (rollcan's own, beyond the paper): eq. (10) integrated, anchored to E3 when linear.

    A two-state Kalman filter, x = [v_y, b] with b the bias of the kinematic rate (yaw-gyro
    bias times v_x plus accelerometer bias, slowly varying):

        dv_y/dt = rate_new - b,   db/dt = w_b,   z = v_y,E3 + v     (linear range)
        dv_y/dt = rate_new - b - v_y / tau_free                     (beyond)

    In the linear range (|a_y,m| below `linear_limit`) the 3-DOF model's v_y is accurate
    and drift-free, so it is a measurement of v_y that also reveals b. It is E3's, with
    yaw-rate feedback only: E1 takes the roll gyro's bias into its states, v_y included.
    Beyond the range the linear tyre model fails (paper finding 3): the filter integrates
    the bias-corrected kinematics alone, with the long leak `tau_free`. After a non-linear
    episode the anchor stays released for `release_hold` seconds while E3 recovers.
    """

    def __init__(
        self,
        tau_free: float,
        linear_limit: float,
        release_hold: float,
        sigma_anchor: float,
        sigma_rate: float,
        bias_walk: float,
        initial_sigma_bias: float,
        gate: float = 3.0,
    ) -> None:
        if not tau_free > 0:
            raise ValueError("tau_free must be > 0")
        self.tau_free = tau_free
        self.linear_limit = linear_limit
        self.release_hold = release_hold
        self._r = sigma_anchor**2
        self._q_rate = sigma_rate**2
        self._q_bias = bias_walk**2
        self._p0_bias = initial_sigma_bias**2
        self.gate = gate
        self.reset()

    def step(self, rate: float, ay_m: float | None, vy_linear: float | None, dt: float) -> float:
        """Advance by `dt` s with the kinematic rate (m/s^2); `vy_linear` is E3's v_y or None."""
        if ay_m is None or abs(ay_m) > self.linear_limit:
            self._since_nonlinear = 0.0
        else:
            self._since_nonlinear += dt
        self.anchored = vy_linear is not None and self._since_nonlinear >= self.release_hold
        # Predict: v <- a v + g (rate - b), b <- b, exact over the step. The leak guards the
        # free integration only: anchored, it would bias b by v_y / tau_free.
        if self.anchored:
            a, g = 1.0, dt
        else:
            a = math.exp(-dt / self.tau_free)
            g = self.tau_free * (1.0 - a)
        v, b = self.y, self.bias
        p11, p12, p22 = self._p
        self.y = a * v + g * (rate - b)
        # F = [[a, -g], [0, 1]]; P <- F P F' + Q (plain floats: 2x2 numpy costs more).
        n11 = a * a * p11 - 2 * a * g * p12 + g * g * p22 + self._q_rate * dt * dt
        n12 = a * p12 - g * p22
        n22 = p22 + self._q_bias * dt
        innovation = vy_linear - self.y if self.anchored else 0.0
        s = n11 + self._r
        if self.anchored and innovation * innovation > self.gate**2 * s:
            # After a spin-out the 3-DOF model can be far off for a while: an anchor
            # outside the gate is not believed (the gate widens as the free integral's
            # variance grows, so a true divergence is accepted in the end).
            self.anchored = False
        if self.anchored:
            k1, k2 = n11 / s, n12 / s
            self.y += k1 * innovation
            b += k2 * innovation
            n11, n12, n22 = (1 - k1) * n11, (1 - k1) * n12, n22 - k2 * n12
        self.bias = b
        self._p = (n11, n12, n22)
        return self.y

    def reset(self, y: float = 0.0) -> None:
        self.y = y
        self.bias = 0.0
        self._p = (self._r, 0.0, self._p0_bias)
        self.anchored = True
        self._since_nonlinear = self.release_hold
