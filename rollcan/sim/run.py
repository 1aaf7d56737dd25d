"""Running a manoeuvre on the plant: settle, then integrate and record at 500 Hz.

scipy's `solve_ivp` (RK45, rtol 1e-6, atol 1e-8, steps up to 10 ms), sampled every 2 ms
from its dense output, with events ending a run: far fewer model calls than fixed-step
RK4 at 1 kHz (`rk4_step`, kept as the reference), which it matches through the fishhook's
steer (tests/sim/test_integrator.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from rollcan.progress import Progress
from rollcan.sim import traps
from rollcan.sim.manoeuvres import Manoeuvre
from rollcan.sim.plant import ROLL, VX, VY, YAW, G, Plant, Tilt, road_gravity
from rollcan.sim.road import LaneKeeper, RoadPoint

DT = 2e-3
"""Recording step, s (500 Hz: sensor phases fall on even milliseconds)."""

RK4_DT = 1e-3
"""Step of the reference fixed-step integrator `rk4_step`, s."""

RTOL, ATOL, MAX_STEP = 1e-6, 1e-8, 0.01
"""solve_ivp tolerances and largest step, s."""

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
    gravity: (n, 3) gravity in the road's yaw frame, model axes (gx, gy, gz), m/s^2;
    road: (n, 5) station s m, bank rad, bank rate rad/s, grade rad, grade rate rad/s
    (zero on a level road).
    """

    t: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    steer: np.ndarray
    fz: np.ndarray
    ended: str
    lift_off_t: float | None
    gravity: np.ndarray | None = None
    road: np.ndarray | None = None


class Drive:
    """What the manoeuvre asks of the plant at (t, x): the road-wheel angle and its rate
    (model axes) and the road's gravity (None on a level road without a `Road`).

    A manoeuvre with a road is driven by `LaneKeeper` along its lane; one without follows
    its steering programme open loop.
    """

    def __init__(self, plant: Plant, man: Manoeuvre) -> None:
        self.man = man
        self.road = man.road
        self.driver = LaneKeeper(plant.p.a + plant.p.b)
        # where the speed programme puts the car: the road is searched near there
        self._t = np.arange(0.0, man.duration + 1.0, 0.01)
        v = np.array([(man.speed_at(t) or (man.v0, 0.0))[0] for t in self._t])
        self._s = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.01)))

    def _point(self, t: float, x: np.ndarray) -> RoadPoint:
        assert self.road is not None
        vx, vy = float(x[VX]), -float(x[VY])
        near = float(np.interp(t, self._t, self._s))
        return self.road.at(float(x[0]), -float(x[1]), math.hypot(vx, vy), near)

    def controls(self, t: float, x: np.ndarray) -> tuple[float, float, Tilt | None]:
        if self.road is None:
            s, sr = self.man.steer_at(t)
            return -s, -sr, None  # ISO (+ left) to the model's SAE axes (+ right)
        vx, vy = float(x[VX]), -float(x[VY])
        heading = -float(x[YAW])
        px, py = float(x[0]), -float(x[1])
        point = self._point(t, x)
        course = heading + math.atan2(vy, max(vx, 0.1))
        steer = self.driver.steer(self.road, point, px, py, course, vx)
        tilt = road_gravity(
            point.bank, point.grade, heading - point.heading, point.bank_accel, point.grade_accel
        )
        # the steering rate only feeds the library's steering state, which is prescribed
        return -steer, 0.0, tilt

    def road_row(self, t: float, x: np.ndarray) -> tuple[float, float, float, float, float]:
        """(s, bank, bank rate, grade, grade rate) at (t, x) (zeros without a road)."""
        if self.road is None:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        p = self._point(t, x)
        return p.s, p.bank, p.bank_rate, p.grade, p.grade_rate


def accel_demand(
    plant: Plant, man: Manoeuvre, t: float, vx: float, tilt: Tilt | None = None
) -> float:
    """The driver: hold the speed demand (feed-forward of its rate, of the resistance and
    of the grade)."""
    demand = man.speed_at(t)
    if demand is None:
        return 0.0
    v, dv = demand
    grade = -tilt.gx if tilt is not None else 0.0
    return dv + SPEED_GAIN * (v - vx) + plant.config.resistance.deceleration(vx, plant.p.m) + grade


def settle(plant: Plant, v: float, duration: float = SETTLE_TIME) -> np.ndarray:
    """The state after driving straight at `v` m/s for `duration` s from `init_mb`."""
    x0 = plant.initial_state(v)

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        return plant.derivatives(x, 0.0, 0.0, _hold(plant, v, x[VX]))

    sol = solve_ivp(f, (0.0, duration), x0, rtol=RTOL, atol=ATOL, max_step=MAX_STEP)
    if sol.status != 0:
        raise RuntimeError(f"settling failed: {sol.message}")
    return sol.y[:, -1]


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
    """The state one RK4_DT after `x` at `t` s; steer_fn(t) -> (angle, rate) in model axes,
    accel_fn(t, vx) -> acceleration input; `k1` is dx/dt at (t, x) if already known."""

    def f(tt: float, xx: np.ndarray) -> np.ndarray:
        s, sr = steer_fn(tt)
        return plant.derivatives(xx, s, sr, accel_fn(tt, xx[VX]))

    if k1 is None:
        k1 = f(t, x)
    k2 = f(t + RK4_DT / 2, x + RK4_DT / 2 * k1)
    k3 = f(t + RK4_DT / 2, x + RK4_DT / 2 * k2)
    k4 = f(t + RK4_DT, x + RK4_DT * k3)
    return x + RK4_DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _event(fn: Callable[[float, np.ndarray], float]) -> Callable[[float, np.ndarray], float]:
    fn.terminal = True  # type: ignore[attr-defined]
    return fn


def simulate(
    plant: Plant,
    man: Manoeuvre,
    settle_time: float = SETTLE_TIME,
    progress: Progress | None = None,
) -> Trajectory:
    """Settle at the manoeuvre's initial speed, then drive it and record every DT;
    `progress` is told the share of the manoeuvre's duration simulated.

    A run ends at the manoeuvre's duration, or `man.lift_off_margin` s after a tyre first
    drops under LIFT_OFF_FORCE (the plant is not valid after lift-off, trap 2), or when
    v_x < V_MIN (trap 5), |roll| > MAX_ROLL, or the solver fails.
    """
    x0 = settle(plant, man.v0, settle_time)
    drive = Drive(plant, man)
    if drive.road is not None:
        x0[[0, 1, YAW]] = 0.0  # the recorded part starts at the road's start, along it

    bar = progress if progress is not None and progress.enabled else None

    def f(t: float, x: np.ndarray) -> np.ndarray:
        if bar is not None:
            bar.update(t / man.duration, f"{t:.1f} of {man.duration:g} s")
        s, sr, tilt = drive.controls(t, x)
        return plant.derivatives(x, s, sr, accel_demand(plant, man, t, x[VX], tilt), tilt)

    stops = {
        "standstill": _event(lambda _t, x: x[VX] - traps.V_MIN),
        "roll limit": _event(lambda _t, x: MAX_ROLL - abs(x[ROLL])),
    }
    lift = _event(lambda _t, x: plant.normal_forces(x).min() - LIFT_OFF_FORCE)
    names = [*stops, "lift-off"]
    pieces, ended, t0, x, end = [], "duration", 0.0, x0, man.duration
    while True:
        events = [*stops.values()] + ([lift] if end == man.duration else [])
        sol = solve_ivp(
            f, (t0, end), x, rtol=RTOL, atol=ATOL, max_step=MAX_STEP,
            dense_output=True, events=events,
        )  # fmt: skip
        pieces.append(sol)
        if sol.status == -1:
            ended = "non-finite"
            break
        hit = [k for k, te in enumerate(sol.t_events) if len(te)]
        if not hit:
            ended = "duration" if end == man.duration else "lift-off"
            break
        ended = names[hit[0]]
        if ended != "lift-off":
            break
        # keep going for the margin after lift-off, then stop
        t0, x = float(sol.t[-1]), sol.y[:, -1]
        end = min(t0 + man.lift_off_margin, man.duration)
        if end <= t0:
            break
    t_end = float(pieces[-1].t[-1])
    ts = np.arange(0, math.floor(t_end / DT + 1e-9) + 1) * DT
    xs = np.empty((len(ts), len(x0)))
    for sol in pieces:
        sel = (ts >= sol.t[0] - 1e-9) & (ts <= sol.t[-1] + 1e-9)  # float grid vs ends
        xs[sel] = sol.sol(ts[sel]).T
    controls = [drive.controls(t, xx) for t, xx in zip(ts, xs, strict=True)]
    steer = np.array([c[0] for c in controls])
    xs[:, 2] = steer
    dxs = np.array([f(t, xx) for t, xx in zip(ts, xs, strict=True)])
    fz = np.array([plant.normal_forces(xx) for xx in xs])
    gravity = np.array(
        [(0.0, 0.0, G) if c[2] is None else (c[2].gx, c[2].gy, c[2].gz) for c in controls]
    )
    road = np.array([drive.road_row(t, xx) for t, xx in zip(ts, xs, strict=True)])
    lifted = np.flatnonzero(fz.min(axis=1) < LIFT_OFF_FORCE)
    return Trajectory(
        t=ts,
        x=xs,
        dx=dxs,
        steer=steer,
        fz=fz,
        ended=ended,
        lift_off_t=float(ts[lifted[0]]) if len(lifted) else None,
        gravity=gravity,
        road=road,
    )
