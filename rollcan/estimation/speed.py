"""Longitudinal speed from the wheels: eq. (8) and the second-order filter (9).

    v_x,m = v_x,wh cos(delta_f)                 (8, un-driven steered front wheels)
    V_x,flt(s) = (d_v1 s + d_v2) / (s^2 + c_v1 s + c_v2) V_x,m(s),  d_v2 = c_v2   (9)

With d_v1 = 0 (the default) it is a plain second-order low-pass that rejects wheel-slip
spikes but lags a speed ramp by 2 zeta / w; with d_v1 = c_v1 it follows a ramp without
lag but passes short spikes almost unattenuated. The choice is vehicle dependent.
"""

from __future__ import annotations

import math

import numpy as np

from rollcan.estimation.discretize import zoh
from rollcan.estimation.kalman import StepSizeCache, flat
from rollcan.estimation.signals import Input, Inputs
from rollcan.vehicle import DrivenAxle

_FL, _FR = int(Input.WHEEL_FL), int(Input.WHEEL_FR)
_RL, _RR = int(Input.WHEEL_RL), int(Input.WHEEL_RR)
_STEER = int(Input.STEER)


def _mean(a_usable: int, a: float, b_usable: int, b: float) -> float | None:
    """The mean of the usable ones of two wheel speeds (None if neither), computed as
    sum([...]) / len([...]) computes it, to the last bit."""
    if a_usable:
        return (0.0 + a + b) / 2 if b_usable else (0.0 + a) / 1
    return (0.0 + b) / 1 if b_usable else None


def wheel_speed_vx(
    inputs: Inputs, usable: Input | int, driven: DrivenAxle
) -> tuple[float | None, float | None]:
    """(v_x by eq. (8), plain mean un-driven wheel speed), m/s; None where no wheel is usable.

    Front wheels are corrected by cos(delta_f) (eq. 8) when the steering angle is usable.
    Preference: the un-driven axle; if its wheels are all invalid, the other axle; for
    all-wheel drive, every usable wheel. The second value is the old method's v_x (7).
    """
    usable = int(usable)
    front = _mean(usable & _FL, inputs.wheel_fl, usable & _FR, inputs.wheel_fr)
    rear = _mean(usable & _RL, inputs.wheel_rl, usable & _RR, inputs.wheel_rr)
    steer = math.cos(inputs.delta_f) if usable & _STEER else 1.0
    if driven is DrivenAxle.REAR:
        order = ((front, steer), (rear, 1.0))
    elif driven is DrivenAxle.FRONT:
        order = ((rear, 1.0), (front, steer))
    else:
        both = [(s, k) for s, k in ((front, steer), (rear, 1.0)) if s is not None]
        if not both:
            return None, None
        plain = sum(s for s, _ in both) / len(both)
        return sum(s * k for s, k in both) / len(both), plain
    for speed, factor in order:
        if speed is not None:
            return speed * factor, speed
    return None, None


class SpeedFilter:
    """Filter (9) with unity DC gain, discretised exactly (ZOH) for the step size."""

    def __init__(self, natural_hz: float, zeta: float, dv1: float | None = 0.0) -> None:
        w = 2.0 * math.pi * natural_hz
        self.c_v1 = 2.0 * zeta * w
        self.c_v2 = w * w
        self.d_v1 = self.c_v1 if dv1 is None else dv1
        self.d_v2 = self.c_v2
        # Controllable canonical form: y = [d_v2, d_v1] z, z'' + c_v1 z' + c_v2 z = u.
        self._A = np.array([[0.0, 1.0], [-self.c_v2, -self.c_v1]])
        self._B = np.array([[0.0], [1.0]])
        self._C = np.array([self.d_v2, self.d_v1])
        self._cache = StepSizeCache(self._make)
        self.z: tuple[float, float] = (0.0, 0.0)
        self.started = False

    def step(self, vx_m: float, dt: float) -> float:
        """Feed one sample of v_x,m (m/s); returns the filtered speed, m/s."""
        if not self.started:
            # Start at equilibrium on the first sample rather than ramping up from zero.
            self.z = (vx_m / self.c_v2, 0.0)
            self.started = True
        # Plain floats: numpy's per-call cost exceeds this 2x2 step's arithmetic.
        (a00, a01, a10, a11), (b0, b1) = self._cache.get(dt)
        z0, z1 = self.z
        self.z = (a00 * z0 + a01 * z1 + b0 * vx_m, a10 * z0 + a11 * z1 + b1 * vx_m)
        return self.output

    def _make(self, dt: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        Ad, Bd = zoh(self._A, self._B, dt)
        return flat(Ad), flat(Bd)

    @property
    def output(self) -> float:
        """The last filtered speed, m/s."""
        return self.d_v2 * self.z[0] + self.d_v1 * self.z[1]

    def reset(self) -> None:
        self.z = (0.0, 0.0)
        self.started = False
