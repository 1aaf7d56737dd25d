"""Lateral velocity by integrating the kinematics, eq. (7) and (10).

    old (7):  dv_y/dt = a_y,m - r v_x,wh                      (no gravity term)
    new (10): dv_y/dt = a_y,m - r v_x,m,flt - g sin(phi_hat)  (roll-compensated, filtered v_x)

Both use a limited-bandwidth (leaky) integrator 1/(s + 1/tau) against sensor bias and drift
(Chen and Lin, US 2004/0199321): a constant input error e then gives at most e tau.

Every integrator here is also held inside `SideslipBound`: a v_y the tyres cannot carry at
that speed and lateral acceleration is pulled back to the bound and flagged (`HeldFlag`),
so a biased or stuck yaw gyro never shows as a valid v_y of tens of m/s.
"""

from __future__ import annotations

import math

from rollcan.estimation.config import EstimatorConfig
from rollcan.vehicle import G


class SideslipBound:
    """The largest |v_y| the tyres can carry: v_x tan(beta_allow) + a small floor, m/s.

    beta_allow opens from `beta_min` with the car near straight to `beta_max` once the
    recent lateral specific force reaches `ay_full` (the end of the linear range): a car
    can only slide sideways far while its tyres are, or were a moment ago, near their
    limit. The recent |a_y,m| is a peak envelope that decays with `hold` s, so the bound
    stays open through a spin-out's reversals.
    """

    FLOOR = 0.3
    """m/s always allowed (standstill, parking manoeuvres, noise)."""

    def __init__(self, beta_min: float, beta_max: float, ay_full: float, hold: float) -> None:
        self.beta_min, self.beta_max = beta_min, beta_max
        self.ay_full, self.hold = ay_full, hold
        self.envelope = 0.0

    def step(self, ay_m: float | None, vx: float, dt: float) -> float:
        """Update the envelope with |a_y,m| (m/s^2; None: unknown, assume the limit) and
        return the bound for forward speed `vx` m/s."""
        level = self.ay_full if ay_m is None else abs(ay_m)
        self.envelope = max(level, self.envelope * math.exp(-dt / self.hold))
        share = min(1.0, self.envelope / self.ay_full)
        beta = self.beta_min + (self.beta_max - self.beta_min) * share
        return abs(vx) * math.tan(beta) + self.FLOOR

    def reset(self) -> None:
        self.envelope = 0.0


class HeldFlag:
    """A flag that stays up for `hold` s after the last time it was raised."""

    def __init__(self, hold: float) -> None:
        self.hold = hold
        self._left = 0.0

    def raise_(self) -> None:
        self._left = self.hold

    def step(self, dt: float) -> None:
        """Let `dt` s pass."""
        self._left = max(0.0, self._left - dt)

    @property
    def up(self) -> bool:
        return self._left > 0.0

    def reset(self) -> None:
        self._left = 0.0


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

    def clip(self, bound: float) -> bool:
        """Hold |y| <= `bound`; True if it had to be pulled back."""
        if abs(self.y) <= bound:
            return False
        self.y = math.copysign(bound, self.y)
        return True

    def reset(self, y: float = 0.0) -> None:
        self.y = y


MAX_ROAD_WHEEL_ANGLE = math.radians(40.0)
"""rad: more lock than any car's front wheels have (a tight 35-38 deg at full lock)."""


def no_slip_vy(
    yaw_rate: float | None, delta: float | None, vx: float, a: float, b: float
) -> float | None:
    """v_y at the CG, m/s, of a car whose tyres do not slip: the rear axle moves along
    itself, so v_y = b r (`b` m CG to rear axle, `a` to the front). From the yaw rate
    (rad/s) where there is one, held within what full lock allows at `vx` m/s; else from
    the road-wheel angle (rad): v_x b tan(delta) / (a + b). None without either."""
    reach = b / (a + b)
    if yaw_rate is not None:
        bound = abs(vx) * reach * math.tan(MAX_ROAD_WHEEL_ANGLE)
        return max(-bound, min(bound, b * yaw_rate))
    if delta is not None:
        return vx * reach * math.tan(delta)
    return None


def vy_rate_old(ay_m: float, yaw_rate: float, vx_wheels: float) -> float:
    """dv_y/dt by eq. (7), m/s^2."""
    return ay_m - yaw_rate * vx_wheels


def vy_rate_new(ay_m: float, yaw_rate: float, vx_filtered: float, phi: float) -> float:
    """dv_y/dt by eq. (10), m/s^2; phi in rad is the roll relative to gravity (the 1-DOF
    roll estimate plus the road's bank: the accelerometer reads gravity along the body's
    y axis, however the road tilts it)."""
    return ay_m - yaw_rate * vx_filtered - G * math.sin(phi)


class AnchoredIntegrator:
    """E6 (rollcan's own, beyond the paper): eq. (10) integrated, anchored when it can be.

    A two-state Kalman filter, x = [v_y, b] with b the bias of the kinematic rate (yaw-gyro
    bias times v_x plus accelerometer bias, slowly varying):

        dv_y/dt = rate_new - b,   db/dt = w_b
        z = v_y,E3 + v       in the linear range (|a_y,m| below `e6_linear_limit`)
        z = v_y,s + v'       driving straight (steering and a_y,m near zero for a while;
                             v_y,s the crab the road's cross slope asks, from the model)
        dv_y/dt = rate_new - b - v_y / tau_free       with neither (free integration)

    In the linear range the 3-DOF model's v_y is accurate and drift-free, so it measures
    v_y and reveals b. It is E3's, with yaw-rate feedback only: E1 takes the roll gyro's
    bias into its states, v_y included. Driving straight, the tyres carry no side force,
    so v_y is zero whatever the yaw gyro says: that pseudo-measurement replaces E3 there
    (E3 trusts the yaw gyro, and a biased gyro biases E3 too). Beyond the linear range the
    linear tyre model fails (paper finding 3): the filter integrates the bias-corrected
    kinematics alone, with the long leak `tau_free`, and after a non-linear episode the
    anchor stays released for `e6_release_hold` s while E3 recovers.

    An anchor outside the innovation gate is not believed (after a spin-out E3 can be far
    off for a while); one rejected for `e6_reanchor_after` s on end is, and the filter
    restarts on it. `flag` is up while v_y is not to be trusted: while the anchor or the
    straight-driving pseudo-measurement disagrees beyond its gate, after a restart, and
    while the `SideslipBound` holds v_y back (each for `vy_flag_hold` s after).
    """

    y: float
    """v_y, m/s."""
    bias: float
    """b, the kinematic rate's bias, m/s^2."""
    anchored: bool
    straight: bool
    _p: tuple[float, float, float]
    _since_nonlinear: float
    _straight_for: float
    _rejected_for: float

    def __init__(self, config: EstimatorConfig, gate: float = 3.0) -> None:
        c = config
        if not c.e6_tau_free > 0:
            raise ValueError("e6_tau_free must be > 0")
        self.tau_free = c.e6_tau_free
        self.linear_limit = c.e6_linear_limit
        self.release_hold = c.e6_release_hold
        self.straight_hold = c.e6_straight_hold
        self.reanchor_after = c.e6_reanchor_after
        self._r = c.e6_sigma_anchor**2
        self._r_straight = c.e6_sigma_straight**2
        self._q_rate = c.e6_sigma_rate**2
        self._q_bias = c.e6_bias_walk**2
        self._p0_bias = c.e6_initial_sigma_bias**2
        self.gate = gate
        self.flag = HeldFlag(c.vy_flag_hold)
        self.reset()

    def step(
        self,
        rate: float,
        ay_m: float | None,
        vy_linear: float | None,
        dt: float,
        straight: bool = False,
        bound: float = math.inf,
        vy_straight: float = 0.0,
    ) -> float:
        """Advance by `dt` s with the kinematic rate (m/s^2) and return v_y, m/s.

        `vy_linear` is E3's v_y or None; `straight` says the car drives straight by its
        steering and a_y,m (not its yaw gyro); `bound` is the largest plausible |v_y|;
        `vy_straight` the v_y of driving straight there (m/s: the crab of a cross slope).
        """
        self.flag.step(dt)
        if ay_m is None or abs(ay_m) > self.linear_limit:
            self._since_nonlinear = 0.0
        else:
            self._since_nonlinear += dt
        self._straight_for = self._straight_for + dt if straight else 0.0
        self.straight = self._straight_for >= self.straight_hold
        anchor: tuple[float, float] | None = None  # (z, its variance)
        if self.straight:
            anchor = (vy_straight, self._r_straight)
        elif vy_linear is not None and self._since_nonlinear >= self.release_hold:
            anchor = (vy_linear, self._r)

        # Predict without the leak: if a measurement is accepted below, the leak would bias
        # b by v_y / tau_free. F = [[1, -dt], [0, 1]] (plain floats: 2x2 numpy costs more).
        v, b = self.y, self.bias
        p11, p12, p22 = self._p
        v1 = v + dt * (rate - b)
        n11 = p11 - 2 * dt * p12 + dt * dt * p22 + self._q_rate * dt * dt
        n12 = p12 - dt * p22
        n22 = p22 + self._q_bias * dt
        self.anchored = False
        if anchor is not None:
            z, r = anchor
            innovation = z - v1
            s = n11 + r
            inside = innovation * innovation <= self.gate**2 * s
            if self.straight and not inside:
                self.flag.raise_()  # the kinematics drifted: pulled back, and said so
            if self.straight or inside:
                self._rejected_for = 0.0
                k1, k2 = n11 / s, n12 / s
                self.y, self.bias = v1 + k1 * innovation, b + k2 * innovation
                self._p = ((1 - k1) * n11, (1 - k1) * n12, n22 - k2 * n12)
                self.anchored = not self.straight
                return self._bounded(bound)
            self._rejected_for += dt
            self.flag.raise_()  # E3 and the kinematics disagree: one of them is wrong
            if self._rejected_for >= self.reanchor_after:
                # The anchor has disagreed for too long: the integral, not E3, is wrong.
                self._rejected_for = 0.0
                self.y, self._p = z, (r, 0.0, max(n22, self._p0_bias))
                self.flag.raise_()
                return self._bounded(bound)
        # Free integration, with the leak, exact over the step.
        a = math.exp(-dt / self.tau_free)
        g = self.tau_free * (1.0 - a)
        self.y = a * v + g * (rate - b)
        self._p = (
            a * a * p11 - 2 * a * g * p12 + g * g * p22 + self._q_rate * dt * dt,
            a * p12 - g * p22,
            n22,
        )
        return self._bounded(bound)

    def follow(self, y: float, dt: float) -> float:
        """Take v_y = `y` m/s from the no-slip kinematics (below the speed where the tyres'
        slip model holds) for `dt` s; b is kept for when the integration takes over."""
        self.flag.step(dt)
        self.y = y
        self._p = (self._r, 0.0, self._p[2])
        self.anchored, self.straight = True, False
        self._straight_for = self._rejected_for = 0.0
        return y

    def _bounded(self, bound: float) -> float:
        if abs(self.y) > bound:
            self.y = math.copysign(bound, self.y)
            self.flag.raise_()
        return self.y

    @property
    def covariance(self) -> tuple[float, float, float]:
        """The covariance of (v_y, b), packed: (var v_y, cov(v_y, b), var b)."""
        return self._p

    def reset(self, y: float = 0.0) -> None:
        self.y = y
        self.bias = 0.0
        self._p = (self._r, 0.0, self._p0_bias)
        self.anchored = True
        self.straight = False
        self._since_nonlinear = self.release_hold
        self._straight_for = 0.0
        self._rejected_for = 0.0
        self.flag.reset()


class KinematicCheck:
    """Whether the yaw gyro agrees with the accelerometer and the wheels.

    In the linear range a_y = dv_y/dt + r v_x, and dv_y/dt averages out within seconds (v_y
    stays small there), so the mean of a_y,m - g sin(phi) - r_m v_x over `memory` s is near
    zero; a yaw-gyro bias b_r moves it by b_r v_x (5 deg/s at 20 m/s: 1.7 m/s^2). `ok` is
    False while the mean is beyond `limit`, and for `hold` s after.
    """

    def __init__(
        self, linear_limit: float, memory: float = 3.0, limit: float = 0.6, hold: float = 3.0
    ) -> None:
        self.linear_limit, self.memory, self.limit = linear_limit, memory, limit
        self.mean = 0.0
        self._flag = HeldFlag(hold)

    def step(self, ay_m: float | None, r_m: float | None, vx: float, phi: float, dt: float) -> bool:
        """Update with a step's a_y,m (m/s^2), r_m (rad/s), v_x (m/s), roll (rad); True
        while the kinematics agree. Holds its verdict while it cannot judge (an input
        missing, below 5 m/s, beyond the linear range)."""
        self._flag.step(dt)
        if ay_m is not None and r_m is not None and vx > 5.0 and abs(ay_m) <= self.linear_limit:
            lam = math.exp(-dt / self.memory)
            self.mean = lam * self.mean + (1 - lam) * (ay_m - G * math.sin(phi) - r_m * vx)
            if abs(self.mean) > self.limit:
                self._flag.raise_()
        return not self._flag.up

    @property
    def ok(self) -> bool:
        return not self._flag.up
