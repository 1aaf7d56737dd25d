"""Sample ages: a step uses each sensor's latest sample, which is as old as the time
since its frame (0-10 ms at 100 Hz, half a frame period on average when the sensors and
the loop are not synchronised). Inputs carries the age of the yaw rate's, a_y,m's and the
roll rate's samples.

What the outputs lag by, measured on the reference vehicles against the truth at the
step's time (the best-fitting time shift): the roll angle 0-2 ms with the roll gyro and
-2 ms (a lead) without it; the roll rate by the gyro sample's age, some 6 ms, with the
gyro. So the roll rate that follows the gyro (E5, E2) is carried to the step's time by
its sample's age with the roll model's acceleration, eq. (5), at the output state:

    p(step) = p + age * soft(p'),   soft(x) = x^3 / (x^2 + ACCEL_FLOOR^2)

`soft` leaves out roll accelerations within the model's own error, where carrying adds
more noise than lag (on the straight and linear drives). The roll rate's RMS error in the
limit manoeuvres falls by a third or more (the Escort's fishhook 0.49 -> 0.28 deg/s); the
linear drive's by a few %. Tried and not used: carrying the samples themselves before the
filters (the roll rate then leads the roll model's a_y,m input, and E5's roll got 10-60 %
worse), carrying a_y,m and r_m by their low-passed rates (their noise differentiated: the
roll up to 4x worse on a production bus), and the roll angle by p * age (it does not lag).
"""

from __future__ import annotations

import math

MAX_AGE = 0.02
"""s: the furthest a sample is carried (two frame periods at 100 Hz); older samples of a
slow message are carried this far, negative ages (a frame stamped after the step: clocks
apart) not at all."""
ACCEL_FLOOR = 2.0
"""rad/s^2 (some 115 deg/s^2): roll accelerations well below it are not carried. Chosen
by the study from 0, 0.3, 1, 2 and 4: the limit manoeuvres' roll rate best at 1-2, the
straight drive's no worse from 2 on."""


def usable_age(age: float) -> float:
    """`age` s bounded to [0, MAX_AGE]; 0 if not a number."""
    if not age > 0.0:  # negative, 0 or NaN
        return 0.0
    return MAX_AGE if age > MAX_AGE else age


def carried_rate(rate: float, accel: float, age: float) -> float:
    """A rate (rad/s) carried `age` s on by `accel` (rad/s^2), softly less where `accel` is
    within ACCEL_FLOOR (module docs)."""
    if not math.isfinite(accel):
        return rate
    soft = accel * accel * accel / (accel * accel + ACCEL_FLOOR * ACCEL_FLOOR)
    return rate + usable_age(age) * soft
