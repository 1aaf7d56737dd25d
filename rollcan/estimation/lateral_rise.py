"""How much the lateral acceleration will still rise: the steering the driver has applied.

In a quick steer the lateral acceleration lags the steering by the tyres' and the yaw's
build-up; the roll and the load transfer lag the lateral acceleration. While the driver is
still turning the wheel fast into the turn, a_y,m goes on rising for a while after it is
measured, and an index that holds a_y,m over its lookahead warns only once the load
transfer is there (in a fishhook that lifts 0.2-0.25 s into the first steer, 0.05-0.10 s
before the lift). So, while the road-wheel angle moves faster than `STEER_RATE` towards
the side a_y,m points to, and a_y,m itself grows away from zero, the rise still to come
over the lookahead h is taken as that of a first-order lag whose time constant is h, at
a_y,m's present rate:

    delta a_y,m = (1 - e^-1) * da_y,m/dt * h

Both rates are low-passed (`RATE_TAU`). The true a_y the rise leads to is bounded by what
the tyres can give on a dry road (`AY_LIMIT`): the prediction assumes the road grips. The
3-DOF model, run ahead with the steering held, was tried first and rejected: its linear
tyres answer the steering at once, so from the filter's state it predicted a_y falling
while it rose, then twice the rise where the road's friction capped it (docs/paper.md).

Slow steering (a lane change, a ramp into a curve) and a held wheel add nothing: the index
is then what it was, a_y,m held. The rate gate is what keeps the rise out of the
manoeuvres that peak just below a threshold (on the reference vehicles, 0.1 rad/s let the
rise add entries into levels without cause; 0.2 rad/s fewer than without the rise).
"""

from __future__ import annotations

import math

from rollcan.vehicle import G

STEER_RATE = 0.2
"""rad/s of road-wheel angle (some 180 deg/s at the handwheel): steering at least this
fast is an emergency steer; below it no rise is predicted."""
RISE_GAIN = 1.0 - math.exp(-1.0)
"""The share of rate x horizon a first-order lag whose time constant is the horizon still
rises by over it."""
RATE_TAU = 0.02
"""s: the low-pass on both rates (a_y,m's noise differentiated at 100 Hz is metres per
second cubed; 20 ms makes it a fraction of that while keeping the lead)."""
AY_LIMIT = G
"""m/s^2: the largest true lateral acceleration the rise leads to (friction 1)."""


class LateralAccelRise:
    """The rise of a_y,m still to come over `horizon` s, from a_y,m's and the steering's
    rates (low-passed, `RATE_TAU`); `step` once a loop step."""

    def __init__(self, horizon: float) -> None:
        self.horizon = horizon
        self.ay_rate = LowPassRate()
        """a_y,m's rate, m/s^3."""
        self._delta_rate = LowPassRate()

    def step(self, ay_m: float | None, delta_f: float | None, dt: float) -> float:
        """m/s^2 a_y,m will still rise by (0 unless the driver steers fast into the turn)
        from a_y,m (m/s^2, None: not usable) and the road-wheel angle (rad) this step."""
        ay_rate = self.ay_rate.step(ay_m, dt)
        delta_rate = self._delta_rate.step(delta_f, dt)
        if ay_m is None or delta_f is None or self.horizon <= 0:
            return 0.0
        steering_in = delta_rate * ay_m > 0 and abs(delta_rate) >= STEER_RATE
        if not steering_in or ay_rate * ay_m <= 0:
            return 0.0
        return RISE_GAIN * ay_rate * self.horizon


class LowPassRate:
    """The rate of change of a sampled value, low-passed (time constant `tau` s, by
    default `RATE_TAU`); restarted at 0 where a sample is missing."""

    __slots__ = ("_last", "_tau", "rate")

    def __init__(self, tau: float = RATE_TAU) -> None:
        self._last: float | None = None
        self._tau = tau
        self.rate = 0.0
        """The low-passed rate, per second."""

    def step(self, value: float | None, dt: float) -> float:
        """The rate after this step's sample (None: not usable)."""
        last, self._last = self._last, value
        if last is None or value is None:
            self.rate = 0.0
        else:
            self.rate += dt / (self._tau + dt) * ((value - last) / dt - self.rate)
        return self.rate
