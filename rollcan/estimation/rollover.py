"""Rollover index and warning levels from the estimated roll states.

Load-transfer ratio, LTR = (F_z,right - F_z,left) / (F_z,right + F_z,left), from a
quasi-static moment balance about the centre of the track on the ground:

    LTR = 2 / (T g) * (h_cg a_y + (M_s / M) h_s g sin(phi))

The first term is the rigid-vehicle index of Odenthal, Buente and Ackermann ("Nonlinear
steering and braking control for vehicle rollover avoidance", European Control
Conference 1999); the second is the lateral shift of the sprung mass's CG when it rolls
by phi. a_y is the true lateral acceleration, recovered from the accelerometer as
a_y = a_y,m - g sin(phi) (cos(phi) ~ 1). |LTR| = 1 means an inner wheel lifts.

Time to rollover (after Chen and Peng, "Differential-braking-based rollover prevention for
sport utility vehicles with human-in-the-loop evaluations", Vehicle System Dynamics 36,
2001, who predict the time until a rollover threshold is crossed): here the roll angle is
extrapolated at its current rate to the roll angle phi_lift at which the LTR reaches 1 in
a steady turn, TTR = (phi_lift - |phi|) / |p| when the roll is growing, else infinite.

The rollover index is the larger of |LTR| now and the LTR predicted `lookahead` seconds
ahead, LTR + p * lookahead / phi_lift (in a steady turn the LTR is phi / phi_lift); it
carries the sign of the roll (+ = left turn).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rollcan.estimation.config import EstimatorConfig
from rollcan.estimation.signals import WarningLevel
from rollcan.vehicle import G, VehicleParams

TTR_NOT_PREDICTED = math.inf


@dataclass(frozen=True, slots=True)
class RolloverAssessment:
    """One step's rollover figures: LTR (-), time to rollover (s), index (-), level."""

    ltr: float
    time_to_rollover: float
    index: float
    level: WarningLevel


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
        # Steady turn: phi = K a_y with K the roll gain per true lateral acceleration.
        coeffs = vehicle.roll_coefficients()
        gain_m = coeffs.d_r1 / coeffs.c_r2  # per measured a_y,m = a_y + g phi
        gain = gain_m / (1.0 - gain_m * G)
        self.phi_lift = 1.0 / (self._k_ay / gain + self._k_phi)
        self._thresholds = (config.ltr_caution, config.ltr_warning, config.ltr_critical)
        self.level = WarningLevel.NONE
        self._below_since: float | None = None
        self._time = 0.0

    def ltr(self, ay: float, phi: float) -> float:
        """Load-transfer ratio for true lateral acceleration `ay` m/s^2 and roll `phi` rad."""
        return self._k_ay * ay + self._k_phi * math.sin(phi)

    def time_to_rollover(self, phi: float, p: float) -> float:
        """Seconds until |phi| reaches phi_lift at the current rate; inf if not growing."""
        remaining = self.phi_lift - abs(phi)
        if remaining <= 0.0:
            return 0.0
        if phi * p <= 0.0:
            return TTR_NOT_PREDICTED
        return remaining / abs(p)

    def assess(self, ay_m: float, phi: float, p: float, dt: float) -> RolloverAssessment:
        """Index and level for this step from a_y,m (m/s^2), phi (rad), p (rad/s)."""
        self._time += dt
        ay = ay_m - G * math.sin(phi)
        ltr_now = self.ltr(ay, phi)
        # Ahead, the LTR grows with the roll as in a steady turn: d(LTR)/d(phi) = 1/phi_lift.
        ltr_ahead = ltr_now + p * self.config.lookahead / self.phi_lift
        magnitude = max(abs(ltr_now), abs(ltr_ahead))
        sign = 1.0 if (phi if abs(phi) > 1e-6 else ltr_now) >= 0 else -1.0
        # A short time to rollover counts only once the load transfer is substantial: at
        # turn-in the roll rate is high while the roll itself is still far from lift.
        ttr = self.time_to_rollover(phi, p)
        urgent = ttr <= self.config.ttr_critical and abs(ltr_now) >= self.config.ltr_caution
        self.level = self._update_level(magnitude, urgent)
        return RolloverAssessment(ltr_now, ttr, sign * magnitude, self.level)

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

    def reset(self) -> None:
        self.level = WarningLevel.NONE
        self._below_since = None
        self._time = 0.0
