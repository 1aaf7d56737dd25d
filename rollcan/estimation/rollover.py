"""Rollover index and warning levels from the estimated roll states.

Load-transfer ratio, LTR = (F_z,right - F_z,left) / (F_z,right + F_z,left), from the
moment balance about the centre of the track on the ground (x forward, the tyres' normal
forces at -/+ T/2, gravity at the sprung CG, which sits h_s sin(phi) towards the right
when the body rolls by phi, and d'Alembert's inertial forces and moment):

    LTR = 2 / (M g T) * (M h_cg a_y + M_s g h_s sin(phi) - I_x phi'')

The first term is the rigid-vehicle index of Odenthal, Buente and Ackermann ("Nonlinear
steering and braking control for vehicle rollover avoidance", European Control
Conference 1999); the second is the lateral shift of the sprung mass's CG when it rolls
by phi; the third is the dynamic part: while the body's roll accelerates outwards, the
moment that accelerates it is taken from the load transfer (in a fishhook's reversal the
quasi-static index alone is 0.1-0.3 off the tyres' true LTR on the reference vehicles).
a_y is the true lateral acceleration, recovered from the accelerometer as
a_y = a_y,m - g sin(phi) (cos(phi) ~ 1); phi'' comes from the 1-DOF roll model (the
bank). |LTR| = 1 means an inner wheel lifts.

After lift: the balance assumes both sides carry load. Once the inner tyres carry none,
the load transfer stays at 1 whatever the balance says (a surplus moment rolls the whole
vehicle about its outer tyres instead of moving more load), and the balance, which goes
on growing past 1 with a_y and phi, says only that the wheels are off the ground. So the
reported LTR and index are bounded to +-1, `wheel_lift` is set while the balance reaches
|LTR| >= 1, and the time to rollover is 0 then.

Prediction: the 1-DOF roll model, eq. (6), run ahead from the current (phi, p) with the
measured a_y,m held, gives the roll, roll acceleration and so the LTR a moment ahead. A
body rolling fast towards lift is braked by its suspension; extrapolating the roll rate
alone ignores that and over-warns in every quick reversal. Time to rollover (after Chen
and Peng, "Differential-braking-based rollover prevention for sport utility vehicles with
human-in-the-loop evaluations", Vehicle System Dynamics 36, 2001, who predict the time
until a rollover threshold is crossed): the first time within `TTR_HORIZON` at which the
predicted |LTR| reaches 1, else infinite; predicted only once the load transfer is past
`ltr_caution` (before that no rollover is near, and the prediction costs the step time).

While the driver steers fast into a turn, a_y,m is not held but rises over the lookahead
by what rollcan.estimation.lateral_rise says is still to come (a first-order hold through
the same roll model): the steering leads a_y, a_y leads the roll and the load transfer.

The rollover index is the larger of |LTR| now and the |LTR| predicted `lookahead` seconds
ahead, at most 1; it carries the sign of the roll (+ = left turn).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import expm

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.discretize import zoh
from rollcan.estimation.kalman import flat
from rollcan.estimation.lateral_rise import AY_LIMIT
from rollcan.estimation.roll_1dof import roll_matrices
from rollcan.estimation.signals import WarningLevel
from rollcan.vehicle import G, RollCoefficients, VehicleParams

TTR_NOT_PREDICTED = math.inf
TTR_HORIZON = 1.0
"""s: how far ahead the time to rollover is looked for."""
TTR_STEP = 0.05
"""s between the predicted points (the reported time to rollover's resolution)."""


@dataclass(frozen=True, slots=True)
class RolloverAssessment:
    """One step's rollover figures: LTR (-, |LTR| <= 1), time to rollover (s), index (-,
    |index| <= 1), level, and whether the inner wheels are estimated off the ground."""

    ltr: float
    time_to_rollover: float
    index: float
    level: WarningLevel
    wheel_lift: bool = False


def ramp_response(A: np.ndarray, B: np.ndarray, horizon: float) -> tuple[float, ...]:
    """The state `horizon` s on per unit of an input that ramps from 0 to 1 over it (the
    first-order-hold part; the held part is zoh's Bd), from the augmented exponential."""
    n = A.shape[0]
    augmented = np.zeros((n + 2, n + 2))
    augmented[:n, :n] = A
    augmented[:n, n : n + 1] = B
    augmented[n, n + 1] = 1.0 / horizon
    return flat(expm(augmented * horizon)[:n, n + 1])


def loaded_vehicle(
    vehicle: VehicleParams, roll: RollCoefficients, gain_ratio: float
) -> VehicleParams:
    """The vehicle as an adapted roll model says it is loaded: `roll` in use, and a roll gain
    `gain_ratio` times the vehicle file's.

    The roll gain is K = M_s h_s / k_phi. Assumed: the roll stiffness and the total mass are
    the vehicle file's, so the extra roll moment per a_y is load at the sprung CG's height:
    h_s grows by `gain_ratio`, and the whole-vehicle CG rises by M_s (h_s' - h_s) / M. For a
    load that also adds mass (a roof box, a trailer on the hitch) the true CG rises less
    than that: the index then warns early, not late.
    """
    h_s = vehicle.h_s * gain_ratio
    cg_height = vehicle.cg_height + vehicle.M_s * (h_s - vehicle.h_s) / vehicle.mass
    # the 3-DOF model's stability check (k_phi > M_s g h_s) bounds what can be assumed
    h_s = min(h_s, 0.95 * vehicle.k_phi / (vehicle.M_s * G))
    return replace(vehicle, roll=roll, h_s=h_s, cg_height=max(cg_height, vehicle.cg_height))


class RolloverMonitor:
    """Computes the index each step and maps it to a warning level with hysteresis.

    A level is entered as soon as the index reaches its threshold, and left only when the
    index has stayed below the threshold minus `warning_hysteresis` for `warning_hold`
    seconds, so the level does not chatter around a threshold.
    """

    def __init__(self, vehicle: VehicleParams, config: EstimatorConfig) -> None:
        self.config = config
        self._k_ay = 2.0 * vehicle.cg_height / (vehicle.track * G)
        self._k_phi = 2.0 * (vehicle.M_s / vehicle.mass) * vehicle.h_s / vehicle.track
        self._k_roll_accel = 2.0 * vehicle.I_x / (vehicle.mass * G * vehicle.track)
        # Steady turn: phi = K a_y with K the roll gain per true lateral acceleration.
        coeffs = self.coefficients = vehicle.roll_coefficients()
        gain_m = coeffs.d_r1 / coeffs.c_r2  # per measured a_y,m = a_y + g phi
        gain = gain_m / (1.0 - gain_m * G)
        self.phi_lift = 1.0 / (self._k_ay / gain + self._k_phi)
        # The roll model's transition over each prediction horizon, as plain floats.
        A, B = roll_matrices(coeffs)

        def transition(h: float) -> tuple[float, ...]:
            Ad, Bd = zoh(A, B, h)
            return flat(Ad) + flat(Bd)

        self._ahead = transition(config.lookahead) if config.lookahead > 0 else None
        self._ramp = ramp_response(A, B, config.lookahead) if config.lookahead > 0 else None
        steps = round(TTR_HORIZON / TTR_STEP)
        self._horizon = tuple((k * TTR_STEP, transition(k * TTR_STEP)) for k in range(1, steps + 1))
        self._thresholds = (config.ltr_caution, config.ltr_warning, config.ltr_critical)
        self.level = WarningLevel.NONE
        self._below_since: float | None = None
        self._time = 0.0

    def ltr(self, ay: float, phi: float, roll_accel: float = 0.0) -> float:
        """Load-transfer ratio by the moment balance for true lateral acceleration `ay`
        m/s^2, roll `phi` rad and roll acceleration `roll_accel` rad/s^2; not bounded:
        beyond +-1 it says the inner wheels have lifted (`assess` reports +-1 then)."""
        return self._k_ay * ay + self._k_phi * math.sin(phi) - self._k_roll_accel * roll_accel

    def roll_accel(self, ay_m: float, phi: float, p: float) -> float:
        """phi'' rad/s^2 by the roll model, eq. (5), at a_y,m m/s^2, phi rad, p rad/s."""
        return self.coefficients.roll_accel(ay_m, phi, p)

    def predicted_ltr(
        self, ay_m: float, phi: float, p: float, transition: tuple[float, ...]
    ) -> float:
        """The LTR after one of the model's transitions, a_y,m held (m/s^2, rad, rad/s)."""
        a00, a01, a10, a11, b0, b1 = transition
        phi_h = a00 * phi + a01 * p + b0 * ay_m
        p_h = a10 * phi + a11 * p + b1 * ay_m
        return self.ltr(ay_m - G * math.sin(phi_h), phi_h, self.roll_accel(ay_m, phi_h, p_h))

    def rising_ltr(self, ay_m: float, phi: float, p: float, rise: float) -> float:
        """The LTR `lookahead` s ahead while a_y,m rises linearly by `rise` m/s^2 on the
        way (rollcan.estimation.lateral_rise), the true a_y it reaches bounded by AY_LIMIT
        (m/s^2, rad, rad/s)."""
        a00, a01, a10, a11, b0, b1 = self._ahead  # type: ignore[misc]
        r0, r1 = self._ramp  # type: ignore[misc]
        ay_now = ay_m - G * math.sin(phi)
        ay_end = ay_now + rise
        ay_end = AY_LIMIT if ay_end > AY_LIMIT else -AY_LIMIT if ay_end < -AY_LIMIT else ay_end
        rise = ay_end - ay_now
        phi_h = a00 * phi + a01 * p + b0 * ay_m + r0 * rise
        p_h = a10 * phi + a11 * p + b1 * ay_m + r1 * rise
        return self.ltr(ay_end, phi_h, self.roll_accel(ay_m + rise, phi_h, p_h))

    def time_to_rollover(self, ay_m: float, phi: float, p: float, ltr_now: float) -> float:
        """Seconds until the predicted |LTR| reaches 1 (a_y,m held); inf if not within
        TTR_HORIZON; 0 if it is there now."""
        if abs(ltr_now) >= 1.0:
            return 0.0
        for h, transition in self._horizon:
            if abs(self.predicted_ltr(ay_m, phi, p, transition)) >= 1.0:
                return h
        return TTR_NOT_PREDICTED

    def assess(
        self, ay_m: float, phi: float, p: float, dt: float, rise: float = 0.0
    ) -> RolloverAssessment:
        """Index and level for this step from a_y,m (m/s^2, accelerometer bias removed),
        phi (rad), p (rad/s) and the rise of a_y,m still to come over the lookahead (m/s^2,
        rollcan.estimation.lateral_rise). The LTR and the index are bounded to +-1: where
        the moment balance goes beyond, the inner wheels are off the ground (`wheel_lift`)
        and the time to rollover is 0."""
        self._time += dt
        balance = self.ltr(ay_m - G * math.sin(phi), phi, self.roll_accel(ay_m, phi, p))
        lifted = abs(balance) >= 1.0
        # bounded by comparisons that let a NaN through (min/max would hide it)
        ltr_now = 1.0 if balance > 1.0 else -1.0 if balance < -1.0 else balance
        magnitude = abs(ltr_now)
        if self._ahead is not None and not lifted:
            if rise:
                ahead = self.rising_ltr(ay_m, phi, p, rise)
            else:
                ahead = self.predicted_ltr(ay_m, phi, p, self._ahead)
            magnitude = max(magnitude, abs(ahead))
        if magnitude > 1.0:
            magnitude = 1.0
        sign = 1.0 if (phi if abs(phi) > 1e-6 else ltr_now) >= 0 else -1.0
        ttr = TTR_NOT_PREDICTED
        if lifted:
            ttr = 0.0
        elif magnitude >= self.config.ltr_caution:
            ttr = self.time_to_rollover(ay_m, phi, p, ltr_now)
        # A short time to rollover counts only once the load transfer is substantial.
        urgent = ttr <= self.config.ttr_critical and abs(ltr_now) >= self.config.ltr_caution
        self.level = self._update_level(magnitude, urgent)
        return RolloverAssessment(ltr_now, ttr, sign * magnitude, self.level, lifted)

    def _raw_level(self, magnitude: float, urgent: bool, margin: float) -> WarningLevel:
        """The highest level whose threshold (less `margin`) `magnitude` reaches."""
        if urgent:
            return WarningLevel.CRITICAL
        caution, warning, critical = self._thresholds
        if magnitude >= critical - margin:
            return WarningLevel.CRITICAL
        if magnitude >= warning - margin:
            return WarningLevel.WARNING
        if magnitude >= caution - margin:
            return WarningLevel.CAUTION
        return WarningLevel.NONE

    def _update_level(self, magnitude: float, urgent: bool) -> WarningLevel:
        entered = self._raw_level(magnitude, urgent, 0.0)
        if entered >= self.level:
            self._below_since = None
            return entered
        # Below the current level: leave it only after the hold time, and only as far
        # down as the hysteresis band allows.
        kept = self._raw_level(magnitude, urgent, self.config.warning_hysteresis)
        if kept >= self.level:
            self._below_since = None
            return self.level
        if self._below_since is None:
            self._below_since = self._time
        if self._time - self._below_since >= self.config.warning_hold:
            self._below_since = None
            return kept
        return self.level

    def with_vehicle(self, vehicle: VehicleParams) -> RolloverMonitor:
        """A monitor for another vehicle (an adapted roll model) that keeps this one's level
        and its hold timer."""
        other = RolloverMonitor(vehicle, self.config)
        other.level, other._below_since, other._time = self.level, self._below_since, self._time
        return other

    def reset(self) -> None:
        self.level = WarningLevel.NONE
        self._below_since = None
        self._time = 0.0
