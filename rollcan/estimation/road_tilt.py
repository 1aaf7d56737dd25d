"""The road's bank and grade, from the sensors every car has.

On a road banked by beta (+ right side down, the sign of roll) the lateral accelerometer
reads gravity as if it were lateral acceleration,

    a_y,m = dv_y/dt + r v_x + g sin(phi + beta) + b_a,

with phi the body's roll relative to the road. `RoadBank` takes the bank from that
kinematic residual, as Tseng ("Dynamic estimation of road bank angle", Vehicle System
Dynamics, 2001) does, with the two corrections that make it usable in a turn: dv_y/dt from
the 3-DOF model (E3, which is given the bank itself), and the roll from the 1-DOF model
driven by a_y,m (it follows the tyre forces, which the bank does not change). The yaw gyro's
bias, times v_x, would read as bank (0.3 deg/s at 22 m/s is 0.7 deg), so `YawGyroBias`
learns it against the yaw rate of the wheel speeds. The residual is low-passed and is
believed only where the models hold: above a speed, inside the linear range, with the
steering steady and the car settled; elsewhere the bank is held and flagged. A roll gyro
reads the road's roll rate as well as the body's: `RoadRollRate` finds it as what the gyro
shows beyond the 1-DOF model in quasi-steady driving, the estimators take it out of the
gyro, and `RoadBank` integrates it between the residual's corrections.

What the accelerometer alone cannot tell apart: a constant bank from a constant sensor
bias (both offset a_y,m by a constant), and, in a turn, a bank from an error of the roll
model's gain (both change the residual with a_y,m). rollcan takes the accelerometer's bias
as the slow, straight-driving one (E5) and flags the bank `confounded` where the roll the
1-DOF model gives is a large part of the residual (a curve at the end of the linear range).
Hahn, Rajamani, You and Lee (2004) and Ryu and Gerdes (2004) use GPS for the absolute
attitude; Kim, Lee and Choi (2012) use the same bicycle model as here in a PI H-infinity
observer: a disturbance observer of the same structure (docs/roads.md says why this one).

The grade follows from the longitudinal accelerometer the same way:
a_x,m = dv_x/dt + g sin(grade) (pitch relative to the road neglected).
"""

from __future__ import annotations

import math
from collections import deque

from rollcan.vehicle import G


class LowPass:
    """A first-order low-pass filter of time constant `tau` s, exact for a held input."""

    def __init__(self, tau: float, y: float = 0.0) -> None:
        if not tau > 0:
            raise ValueError(f"tau must be > 0, got {tau}")
        self.tau = tau
        self.y = y
        self._dt = -1.0
        self._a = 0.0

    def step(self, u: float, dt: float) -> float:
        if dt != self._dt:
            self._a = math.exp(-dt / self.tau)
            self._dt = dt
        self.y = self._a * self.y + (1.0 - self._a) * u
        return self.y


class YawGyroBias:
    """The yaw gyro's bias, rad/s, against the wheel speeds' yaw rate.

    r_wheels = ((v_FR - v_FL) + (v_RR - v_RL)) / (2 track): unbiased (a tyre radius error
    scales it, a yaw-gyro bias offsets the gyro), but noisy; the difference is averaged
    over `tau` s while both are trustworthy (moving, no hard braking or cornering). The
    estimate is held within +-`limit` rad/s: a larger disagreement is not a gyro's bias (a
    wheel-speed fault, or a tyre of another size) and must not be taken out of the gyro.
    It is used once it has `min_evidence` s behind it: a drive's first seconds are often
    the start of a manoeuvre, where one uncorrected bias of another sensor (the
    accelerometer's, learnt over minutes) is then met by a corrected one.

    Not modelled: a rolling-radius difference between left and right tyres (pressure,
    wear) reads as a yaw rate proportional to speed (0.1 % is 0.76 deg/s at 20 m/s on a
    1.5 m track) and is taken for bias up to `limit`. The simulator's tyres have none.
    """

    def __init__(
        self,
        track: float,
        tau: float = 20.0,
        min_speed: float = 5.0,
        limit: float = 0.05,
        min_evidence: float = 5.0,
    ) -> None:
        self.track = track
        self.limit = limit
        self.min_evidence = min_evidence
        self.filter = LowPass(tau)
        self.min_speed = min_speed
        self.seconds = 0.0
        """s of evidence so far."""

    def step(
        self,
        yaw_rate: float | None,
        wheels: tuple[float, float, float, float] | None,
        vx: float,
        ay_m: float | None,
        dt: float,
    ) -> float:
        """Update with r_m (rad/s), the four wheel speeds FL FR RL RR (m/s), v_x and a_y,m;
        returns the bias, rad/s (0 until there is evidence)."""
        if (
            yaw_rate is not None
            and wheels is not None
            and vx > self.min_speed
            and ay_m is not None
            and abs(ay_m) < 4.0
        ):
            fl, fr, rl, rr = wheels
            r_wheels = ((fr - fl) + (rr - rl)) / (2.0 * self.track)
            self.seconds += dt
            # a running mean until tau has passed, then exponential forgetting
            share = max(dt / self.seconds, 1.0 - math.exp(-dt / self.filter.tau))
            self.filter.y += share * (yaw_rate - r_wheels - self.filter.y)
        return self.bias

    @property
    def bias(self) -> float:
        if self.seconds < self.min_evidence:
            return 0.0
        return min(self.limit, max(-self.limit, self.filter.y))


class RoadBank:
    """The road's bank angle, rad (+ right side down), from the kinematic residual.

    beta = LP(asin((a_y,m - b_a - (r_m - b_r) v_x - dv_y/dt) / g) - phi), LP a first-order
    low-pass of `tau` s. The residual holds where the models do: the car is `steady`
    (v_x >= `min_speed`, |a_y,m| <= `linear_limit`, the steering rate below
    `max_steer_rate` and the model's |dv_y/dt| below `max_vy_rate`: after a lane change
    the model's lateral velocity settles otherwise than the car's, and their difference
    would read as bank), and has been so for `settle` s (`settled`). Elsewhere the estimate
    is held. A manoeuvre shows in the residual before it trips the steady test (a double
    lane change's onset): when the steering rate or a_y,m ends a settled stretch, the
    estimate goes back to what it was `undo` s before. `valid`: settled for `hold_valid` s.

    `confounded`: the roll model's share of the residual is large, so a roll-gain error
    would read as bank.

    With a roll gyro the estimate is a complementary filter: the road's roll rate the gyro
    shows (`RoadRollRate`) is integrated every step, and the residual corrects it where it
    holds. The bank then follows a ramp without the low-pass's lag (the largest errors of
    the residual alone: 1.5-1.9 deg where the mountain road's bank ramps) and is carried
    through the transients where the residual is not believed.

    `tau` 0.35 s and `undo` 0.5 s: with 0.7 s and no undo, the bank without a gyro lagged
    the mountain road's ramps by up to 2 deg, and the onset of a double lane change was
    taken for 0.2 deg of bank, carried through it into v_y (0.073 m/s RMS against 0.054
    now, Ford Escort, calibrated, gyro).
    """

    def __init__(
        self,
        tau: float = 0.35,
        min_speed: float = 5.0,
        linear_limit: float = 4.0,
        max_steer_rate: float = 0.05,
        max_vy_rate: float = 0.3,
        settle: float = 1.0,
        hold_valid: float = 2.0,
        undo: float = 0.5,
    ) -> None:
        self.filter = LowPass(tau)
        self.undo = undo
        self._recent: deque[tuple[float, float]] = deque()  # (s, bank) while settled
        self._time = 0.0
        self.min_speed = min_speed
        self.linear_limit = linear_limit
        self.max_steer_rate = max_steer_rate
        self.max_vy_rate = max_vy_rate
        self.settle = settle
        self.hold_valid = hold_valid
        self.steady = self.settled = self.valid = self.confounded = False
        self._steady_for = 0.0
        self._last_delta: float | None = None

    @property
    def bank(self) -> float:
        return self.filter.y

    def step(
        self,
        ay_m: float | None,
        yaw_rate: float | None,
        vx: float,
        vy_rate: float,
        phi: float,
        delta: float | None,
        dt: float,
        road_rate: float | None = None,
    ) -> float:
        """Update with a_y,m less its bias (m/s^2), r_m less its bias (rad/s), v_x (m/s),
        the model's dv_y/dt (m/s^2), the roll relative to the road (rad), the road-wheel
        angle (rad) and, with a roll gyro, the road's roll rate (rad/s, `RoadRollRate`);
        returns the bank, rad."""
        steer_rate = 0.0
        if delta is not None and self._last_delta is not None:
            steer_rate = abs(delta - self._last_delta) / dt
        self._last_delta = delta
        # the driver's manoeuvre (not the model's dv_y/dt, which the bank itself moves)
        manoeuvre = ay_m is not None and (
            abs(ay_m) > self.linear_limit or steer_rate > self.max_steer_rate
        )
        self.steady = (
            ay_m is not None
            and yaw_rate is not None
            and vx >= self.min_speed
            and not manoeuvre
            and abs(vy_rate) <= self.max_vy_rate
        )
        self._steady_for = self._steady_for + dt if self.steady else 0.0
        was_settled = self.settled
        self.settled = self._steady_for >= self.settle
        self._time += dt
        if not self.settled:
            if was_settled and manoeuvre and self._recent:
                self.filter.y = self._recent[0][1]
            self._recent.clear()
        if road_rate is not None:
            self.filter.y += road_rate * dt
        if self.settled:
            residual = (ay_m - yaw_rate * vx - vy_rate) / G  # type: ignore[operator]
            absolute = math.asin(min(1.0, max(-1.0, residual)))
            self.filter.step(absolute - phi, dt)
            recent = self._recent
            recent.append((self._time, self.filter.y))
            while recent[0][0] < self._time - self.undo:
                recent.popleft()
            self.confounded = abs(phi) > 0.5 * max(abs(absolute), math.radians(0.5)) and (
                abs(ay_m) > 0.5 * self.linear_limit  # type: ignore[arg-type]
            )
        self.valid = self._steady_for >= self.settle + self.hold_valid
        return self.filter.y


class RoadRollRate:
    """The road's roll rate as the roll gyro reads it, rad/s: what the gyro shows beyond
    the body's roll rate of the 1-DOF model (driven by a_y,m, which the road's tilt does not
    move), low-passed over `tau` s while the bank estimator is settled (quasi-steady
    driving in the linear range, where that model is right to a few hundredths of a
    degree); in transients, where the gyro is what the estimators need, it decays to zero
    over `decay` s.

    A road's tilt changes over seconds and along the road, not with the steering; taken
    from the bank estimate's own derivative instead, the rate is too late and too noisy
    (0.13-0.17 deg of roll RMS on the cross slope and the banked curve, against 0.03 so).
    The gyro's bias is taken out with it in quasi-steady driving. `tau` trades the two
    roads: 0.1 s follows a bank's ramp best (the Ford Escort's mountain road roll
    0.046 deg RMS) but passes the model's noise into the roll rate on its level straight
    (0.20 deg/s, against 0.14 with the gyro alone); 1 s keeps the straight's 0.15 deg/s but
    lets the mountain road's roll reach 0.12 deg (measured on the BMW 320i); 0.2 s gives
    0.056 and 0.17 (Ford Escort).
    """

    def __init__(
        self, tau: float = 0.2, decay: float = 0.5, max_rate: float = math.radians(5.0)
    ) -> None:
        self._follow = LowPass(tau)
        self._decay = LowPass(decay)
        self.max_rate = max_rate
        self.rate = 0.0

    def step(self, gyro: float, model_rate: float, settled: bool, dt: float) -> float:
        """Update with the gyro's p_m and the model's roll rate (rad/s); returns the rate.

        A difference beyond `max_rate` is the body's, not the road's (a bank of 7 deg
        ramped in over 50 m at 25 m/s is 3.5 deg/s): a manoeuvre that starts while the
        steady flag still stands (it falls a step after the steering moves; at 10 Hz that
        step is 0.1 s of a fishhook) must not be taken for the road."""
        if settled and abs(gyro - model_rate) <= self.max_rate:
            self._follow.y = self.rate
            self.rate = self._follow.step(gyro - model_rate, dt)
        else:
            self._decay.y = self.rate
            self.rate = self._decay.step(0.0, dt)
        return self.rate


class RoadGrade:
    """The road's grade, rad (+ uphill): asin(LP(a_x,m - dv_x/dt) / g), dv_x/dt from the
    un-driven wheels' speed (unfiltered: the low-pass `tau` s acts on both terms alike, so
    neither lags the other); held and not valid below `min_speed`, without a_x,m, and
    outside quasi-steady driving (`RoadBank.steady`): in a limit manoeuvre the body's
    a_x,m and the wheels' speed part by metres per second squared (the sine with dwell
    read as 12.6 deg of grade RMS, 22 at worst, on a level road)."""

    def __init__(self, tau: float = 0.5, min_speed: float = 3.0) -> None:
        self.filter = LowPass(tau)
        self.min_speed = min_speed
        self.valid = False
        self._last_vx: float | None = None

    @property
    def grade(self) -> float:
        return math.asin(min(1.0, max(-1.0, self.filter.y / G)))

    def step(self, ax_m: float | None, vx: float | None, dt: float, steady: bool = True) -> float:
        """Update with a_x,m (m/s^2), the wheel speeds' v_x (m/s, None: none) and whether
        the car drives quasi-steady."""
        last, self._last_vx = self._last_vx, vx
        self.valid = steady and ax_m is not None and vx is not None and last is not None
        self.valid = self.valid and vx >= self.min_speed  # type: ignore[operator]
        if self.valid:
            self.filter.step(ax_m - (vx - last) / dt, dt)  # type: ignore[operator]
        return self.grade
