"""Running a manoeuvre on the plant: settle, then integrate and record at 1 kHz.

Fixed-step classical Runge-Kutta at 1 ms. Measured against scipy's `solve_ivp` (RK45,
rtol 1e-6) on the fishhook, it agrees to well under the sensor noise and is faster here:
the model is mildly stiff (wheel spin, tyre lateral compliance near 5 m/s), so adaptive
steps do not grow much beyond 1 ms, and each call of the pure-Python model costs ~50 us.
The k1 stage of every step is kept: it is dx/dt at the recorded state, for free.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rollcan.sim import traps
from rollcan.sim.manoeuvres import Manoeuvre
from rollcan.sim.plant import ROLL, VX, Plant

DT = 1e-3
"""Integration and recording step, s."""

SETTLE_TIME = 3.0
"""Straight driving before the recorded part, s (trap 4: init_mb is not an equilibrium)."""

LIFT_OFF_FORCE = 50.0
"""A tyre under this normal force, N, counts as lifted."""

SPEED_GAIN = 2.0
"""The speed-holding driver's proportional gain, 1/s."""

MAX_ROLL = math.radians(40.0)
"""Beyond this roll the model's small-motion suspension is meaningless: stop."""


@dataclass
class Trajectory:
    """A recorded run in the model's (SAE) axes.

    t: (n,) s from the start of recording; x, dx: (n, 29) states and their derivatives;
    steer: (n,) road-wheel angle, rad (model axes); fz: (n, 4) normal forces LF, RF, LR, RR,
    N; ended: why the run stopped ("duration", "lift-off", "standstill", "roll limit",
    "non-finite"); lift_off_t: first time a tyre was under LIFT_OFF_FORCE, or None.
    """

    t: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    steer: np.ndarray
    fz: np.ndarray
    ended: str
    lift_off_t: float | None


def _accel_demand(plant: Plant, man: Manoeuvre, t: float, vx: float) -> float:
    """The driver: hold the speed demand (feed-forward of its rate and of the resistance)."""
    demand = man.speed_at(t)
    if demand is None:
        return 0.0
    v, dv = demand
    return dv + SPEED_GAIN * (v - vx) + plant.config.resistance.deceleration(vx, plant.p.m)


def settle(plant: Plant, v: float, duration: float = SETTLE_TIME) -> np.ndarray:
    """The state after driving straight at `v` m/s for `duration` s from `init_mb`."""
    x = plant.initial_state(v)
    for n in range(round(duration / DT)):
        x = rk4_step(plant, x, n * DT, _straight, lambda _t, vx: _hold(plant, v, vx))
    return x


def _straight(_t: float) -> tuple[float, float]:
    return 0.0, 0.0


def _hold(plant: Plant, v: float, vx: float) -> float:
    return SPEED_GAIN * (v - vx) + plant.config.resistance.deceleration(vx, plant.p.m)


def rk4_step(
    plant: Plant,
    x: np.ndarray,
    t: float,
    steer_fn: Callable[[float], tuple[float, float]],
    accel_fn: Callable[[float, float], float],
    k1: np.ndarray | None = None,
) -> np.ndarray:
    """The state one DT after `x` at `t` s; steer_fn(t) -> (angle, rate) in model axes,
    accel_fn(t, vx) -> acceleration input; `k1` is dx/dt at (t, x) if already known."""

    def f(tt: float, xx: np.ndarray) -> np.ndarray:
        s, sr = steer_fn(tt)
        return plant.derivatives(xx, s, sr, accel_fn(tt, xx[VX]))

    if k1 is None:
        k1 = f(t, x)
    k2 = f(t + DT / 2, x + DT / 2 * k1)
    k3 = f(t + DT / 2, x + DT / 2 * k2)
    k4 = f(t + DT, x + DT * k3)
    return x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate(plant: Plant, man: Manoeuvre, settle_time: float = SETTLE_TIME) -> Trajectory:
    """Settle at the manoeuvre's initial speed, then drive it and record every DT."""
    x = settle(plant, man.v0, settle_time)

    def steer_fn(t: float) -> tuple[float, float]:
        s, sr = man.steer_at(t)
        return -s, -sr  # ISO (+ left) to the model's SAE axes (+ right)

    def accel_fn(t: float, vx: float) -> float:
        return _accel_demand(plant, man, t, vx)

    n_steps = round(man.duration / DT)
    ts, xs, dxs, steers, fzs = [], [], [], [], []
    ended, lift_off_t = "duration", None
    for n in range(n_steps + 1):
        t = n * DT
        s, sr = steer_fn(t)
        k1 = plant.derivatives(x, s, sr, accel_fn(t, x[VX]))
        fz = plant.normal_forces(x)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(k1))):
            ended = "non-finite"
            break
        rec = x.copy()
        rec[2] = s
        ts.append(t)
        xs.append(rec)
        dxs.append(k1)
        steers.append(s)
        fzs.append(fz)
        if lift_off_t is None and fz.min() < LIFT_OFF_FORCE:
            lift_off_t = t
        # the plant is not valid after lift-off (traps 2): every run ends shortly after it
        if lift_off_t is not None and t >= lift_off_t + man.lift_off_margin:
            ended = "lift-off"
            break
        if x[VX] < traps.V_MIN:
            ended = "standstill"
            break
        if abs(x[ROLL]) > MAX_ROLL:
            ended = "roll limit"
            break
        if n == n_steps:
            break
        x = rk4_step(plant, x, t, steer_fn, accel_fn, k1)
    return Trajectory(
        t=np.array(ts),
        x=np.array(xs),
        dx=np.array(dxs),
        steer=np.array(steers),
        fz=np.array(fzs),
        ended=ended,
        lift_off_t=lift_off_t,
    )
