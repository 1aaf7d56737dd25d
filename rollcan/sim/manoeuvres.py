"""Driving manoeuvres: a road-wheel angle and a speed demand against time, ISO 8855 axes.

The manoeuvre clock starts at t = 0 when the recorded part begins (after the plant has
settled). Steering is piecewise linear between breakpoints (rad, + left); the handwheel
rates of the test standards are turned into road-wheel rates with the steering ratio.
"A" is the handwheel angle for 0.3 g in a slowly increasing steer; the plant is close to
neutral steer (see tests/sim/test_steady_state.py), so A = ratio L 0.3 g / v^2.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rollcan.sim.road import Road, smooth_steps

G = 9.81
MPH = 0.44704  # m/s per mph
KMH = 1 / 3.6  # m/s per km/h


@dataclass(frozen=True)
class Manoeuvre:
    """A steering and speed programme.

    steer_t, steer: breakpoints, s and road-wheel rad (+ left). speed_t, speed: speed
    demand breakpoints, s and m/s; the driver holds it until `coast_from` s, then lifts
    off the throttle (no drive or brake torque). duration: s of recording.
    end_at_lift_off: the manoeuvre is meant to lift a wheel. Every run stops
    `lift_off_margin` s after a wheel lifts, meant or not: the plant is not valid after it
    (see `rollcan.sim.traps`). friction_scale: tyre friction this manoeuvre is driven on.
    steer_fn, speed_fn: smooth (value, rate) functions of t that replace the breakpoints
    (breakpoints every few ms would make the adaptive solver reject a step at every kink).
    road: the lane a driver holds (closed loop, `rollcan.sim.road.LaneKeeper`) on its
    bank and grade; the steering breakpoints then only describe it (None: a level plane,
    steered open loop).
    """

    name: str
    description: str
    duration: float
    steer_t: tuple[float, ...]
    steer: tuple[float, ...]
    speed_t: tuple[float, ...]
    speed: tuple[float, ...]
    coast_from: float = math.inf
    steer_fn: Callable[[float], tuple[float, float]] | None = None
    speed_fn: Callable[[float], tuple[float, float]] | None = None
    friction_scale: float = 1.0
    end_at_lift_off: bool = False
    lift_off_margin: float = 0.1
    road: Road | None = None

    @property
    def v0(self) -> float:
        """Initial speed, m/s."""
        return self.speed[0]

    def steer_at(self, t: float) -> tuple[float, float]:
        """Road-wheel angle, rad, and its rate, rad/s, at `t` s."""
        if self.steer_fn is not None:
            return self.steer_fn(t)
        return _interp_with_slope(t, self.steer_t, self.steer)

    def speed_at(self, t: float) -> tuple[float, float] | None:
        """Speed demand, m/s, and its rate, m/s^2, at `t` s; None while coasting."""
        if t >= self.coast_from:
            return None
        if self.speed_fn is not None:
            return self.speed_fn(t)
        return _interp_with_slope(t, self.speed_t, self.speed)

    def summary(self) -> dict[str, object]:
        """What the JSON sidecar records about the manoeuvre."""
        return {
            "name": self.name,
            "description": self.description,
            "duration_s": self.duration,
            "initial_speed_mps": self.v0,
            "coast_from_s": None if math.isinf(self.coast_from) else self.coast_from,
            "friction_scale": self.friction_scale,
            "end_at_lift_off": self.end_at_lift_off,
            "max_road_wheel_angle_deg": (
                math.degrees(max(abs(s) for s in self.steer)) if self.road is None else None
            ),
            "road": None if self.road is None else self.road.summary(),
        }


def _interp_with_slope(
    t: float, xs: tuple[float, ...], ys: tuple[float, ...]
) -> tuple[float, float]:
    if t <= xs[0]:
        return ys[0], 0.0
    if t >= xs[-1]:
        return ys[-1], 0.0
    i = bisect.bisect_right(xs, t) - 1  # on the tuple: no array conversion per call
    slope = (ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i])
    return ys[i] + slope * (t - xs[i]), slope


def angle_for_03g(v: float, wheelbase: float) -> float:
    """Road-wheel angle, rad, for 0.3 g at `v` m/s on a neutral-steer vehicle."""
    return wheelbase * 0.3 * G / v**2


def _ramp_sequence(
    t0: float, targets: list[tuple[float, float]], rate: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Breakpoints from 0 at `t0`: for each (angle, hold s), ramp at `rate` rad/s, then hold."""
    ts, ys = [0.0, t0], [0.0, 0.0]
    for angle, hold in targets:
        ts.append(ts[-1] + abs(angle - ys[-1]) / rate)
        ys.append(angle)
        if hold > 0:
            ts.append(ts[-1] + hold)
            ys.append(angle)
    return tuple(ts), tuple(ys)


def _at_speed(
    name: str,
    description: str,
    duration: float,
    ts: list[float] | tuple[float, ...],
    ys: list[float] | tuple[float, ...],
    v: float,
    **options: Any,
) -> Manoeuvre:
    """A manoeuvre with steering breakpoints (ts, ys) and a constant speed demand v m/s."""
    steer_t, steer = tuple(float(x) for x in ts), tuple(float(y) for y in ys)
    return Manoeuvre(name, description, duration, steer_t, steer, (0.0,), (float(v),), **options)


def straight(v: float = 25.0, duration: float = 20.0) -> Manoeuvre:
    """Straight driving at constant speed: the no-warning case."""
    return _at_speed("straight", f"straight ahead at {v} m/s", duration, (0.0,), (0.0,), v)


def parking() -> Manoeuvre:
    """Parking-speed driving, 45 s: full-lock turns both ways at 2 m/s, a pull-away to
    6 m/s, then turns at 1.5 and 2.5 m/s. The tyres carry hardly any slip there: v_y is
    the kinematics' (the rear axle moving along itself)."""
    steer_t = (0, 2, 4, 8, 11.5, 15.5, 17, 31, 33, 37, 39, 43, 45)
    steer = (0, 0, 0.5, 0.5, -0.5, -0.5, 0, 0, 0.55, 0.55, -0.2, -0.2, 0)
    speed_t = (0.0, 17.0, 22.0, 26.0, 31.0, 38.0, 40.0)
    speed = (2.0, 2.0, 6.0, 6.0, 1.5, 1.5, 2.5)
    return Manoeuvre(
        "parking",
        "parking speed: full-lock turns both ways at 2 m/s, turns at 1.5 and 2.5 m/s, 45 s",
        45.0,
        tuple(float(t) for t in steer_t),
        tuple(float(d) for d in steer),
        speed_t,
        speed,
    )


class _SumOfSinesDrive:
    """Smooth steering and speed of a linear-range drive, (value, rate) at t s.

    Steering is a sum of sines of the given frequencies (Hz) and phases (rad), scaled with
    speed for a neutral-steer peak lateral acceleration `ay_target`, capped at
    `MAX_STEER`, faded in over `FADE` s; the speed sweeps `v_mean -/+ v_swing` with period
    `speed_period` s, starting at the low end.
    """

    MAX_STEER = 0.08  # rad, caps the amplitude at low speed
    FADE = 2.0  # s, steering fades in from straight

    def __init__(
        self,
        wheelbase: float,
        duration: float,
        freqs: tuple[float, ...],
        phases: tuple[float, ...],
        ay_target: float,
        v_mean: float,
        v_swing: float,
        speed_period: float,
    ) -> None:
        self.wheelbase = wheelbase
        self.w = tuple(2 * math.pi * f for f in freqs)
        self.phases = phases
        self.ay_target = ay_target
        self.v_mean, self.v_swing, self.speed_period = v_mean, v_swing, speed_period
        t = np.arange(0.0, duration, 0.01)
        self.norm = float(np.max(np.abs(self._shape(t)[0])))

    def _shape(self, t: np.ndarray | float) -> tuple[np.ndarray | float, np.ndarray | float]:
        """The sum of the sines and its rate at `t` (an array, or a float for a float)."""
        pairs = tuple(zip(self.w, self.phases, strict=True))
        val = sum(np.sin(wk * t + ph) for wk, ph in pairs)
        rate = sum(wk * np.cos(wk * t + ph) for wk, ph in pairs)
        return val, rate

    def speed(self, t: float) -> tuple[float, float]:
        w = 2 * math.pi / self.speed_period
        return (
            self.v_mean - self.v_swing * math.cos(w * t),
            self.v_swing * w * math.sin(w * t),
        )

    def steer(self, t: float) -> tuple[float, float]:
        v, dv = self.speed(t)
        amp = self.wheelbase * self.ay_target / v**2
        damp = -2 * amp / v * dv
        if amp > self.MAX_STEER:
            amp, damp = self.MAX_STEER, 0.0
        u = min(max(t / self.FADE, 0.0), 1.0)
        fade, dfade = 3 * u**2 - 2 * u**3, (6 * u - 6 * u**2) / self.FADE
        shape, dshape = (float(x) / self.norm for x in self._shape(t))
        value = amp * shape * fade
        rate = damp * shape * fade + amp * dshape * fade + amp * shape * dfade
        return value, rate


def _sum_of_sines(name: str, description: str, drive: _SumOfSinesDrive, duration: float):
    t = np.arange(0.0, duration + 0.05, 0.1)  # coarse breakpoints: for summaries only
    return Manoeuvre(
        name,
        description,
        duration,
        tuple(t.tolist()),
        tuple(drive.steer(x)[0] for x in t),
        tuple(t.tolist()),
        tuple(drive.speed(x)[0] for x in t),
        steer_fn=drive.steer,
        speed_fn=drive.speed,
    )


LINEAR_FREQS = (0.11, 0.23, 0.37, 0.53, 0.71, 0.89)
"""Hz, the linear drive's steering components: incommensurate, so it looks random."""
LINEAR_PHASES = (0.3, 1.9, 4.1, 2.6, 5.3, 0.8)


def linear(
    wheelbase: float, duration: float = 100.0, peak_g: float = 0.5, name: str = "linear"
) -> Manoeuvre:
    """The paper's linear-range drive: v_x sweeping 5..25 m/s, sum-of-sines steering whose
    amplitude is scaled with speed for a neutral-steer `peak_g` peak (|a_y| stays below)."""
    drive = _SumOfSinesDrive(
        wheelbase, duration, LINEAR_FREQS, LINEAR_PHASES, peak_g * G, 15.0, 10.0, 50.0
    )
    description = f"paper's linear range: v_x 5-25 m/s, sum-of-sines steering, |a_y| < {peak_g:g} g"
    return _sum_of_sines(name, description, drive, duration)


MULTISINE_BAND = (0.04, 1.5)
"""Hz, the multisine drive's steering band (log-spaced components)."""
MULTISINE_COMPONENTS = 14


def linear_multisine(
    wheelbase: float,
    duration: float = 120.0,
    seed: int = 7,
    peak_g: float = 0.4,
    name: str = "linear-multisine",
) -> Manoeuvre:
    """A calibration drive unlike `linear`: 14 log-spaced sines over 0.04-1.5 Hz with
    random phases (numpy Generator `seed`), a neutral-steer `peak_g` peak, v_x sweeping
    8..30 m/s twice."""
    rng = np.random.default_rng(seed)
    freqs = tuple(np.geomspace(*MULTISINE_BAND, MULTISINE_COMPONENTS).tolist())
    phases = tuple(rng.uniform(0.0, 2 * math.pi, MULTISINE_COMPONENTS).tolist())
    drive = _SumOfSinesDrive(
        wheelbase, duration, freqs, phases, peak_g * G, 19.0, 11.0, duration / 2.0
    )
    description = (
        f"multisine linear drive: {MULTISINE_COMPONENTS} sines, "
        f"{MULTISINE_BAND[0]}-{MULTISINE_BAND[1]} Hz, random phases (seed {seed}), "
        f"v_x 8-30 m/s, |a_y| up to {peak_g:g} g"
    )
    return _sum_of_sines(name, description, drive, duration)


def fishhook(
    wheelbase: float,
    steering_ratio: float,
    v: float = 50 * MPH,
    scale: float = 6.5,
    friction_scale: float = 0.65,
    name: str = "fishhook",
    end_at_lift_off: bool = False,
    start: float = 0.5,
) -> Manoeuvre:
    """NHTSA fishhook 1a: throttle off, handwheel to +scale A at 720 deg/s from `start` s,
    250 ms dwell, to -scale A at 720 deg/s, hold 3 s, back to zero."""
    a = scale * angle_for_03g(v, wheelbase)
    rate = math.radians(720.0) / steering_ratio
    ts, ys = _ramp_sequence(start, [(a, 0.25), (-a, 3.0), (0.0, 0.0)], rate)
    return _at_speed(
        name,
        f"NHTSA fishhook 1a at {v / MPH:.0f} mph, {scale} A, friction x{friction_scale}",
        ts[-1] + 0.5,
        ts,
        ys,
        v,
        coast_from=start,
        friction_scale=friction_scale,
        end_at_lift_off=end_at_lift_off,
    )


def sine_with_dwell(
    wheelbase: float,
    v: float = 80 * KMH,
    scale: float = 6.5,
    freq: float = 0.7,
    friction_scale: float = 0.65,
) -> Manoeuvre:
    """FMVSS 126 sine with dwell: 0.7 Hz sine of amplitude scale A, 500 ms dwell at the
    second peak, throttle off. On stock friction the plant lifts wheels in it, hence the
    friction scale."""
    a = scale * angle_for_03g(v, wheelbase)
    t0, period, dwell = 0.5, 1.0 / freq, 0.5
    t1 = np.linspace(0.0, 0.75 * period, 60)
    t2 = np.linspace(0.75 * period, period, 20)
    ts = [0.0, *(t0 + t1), *(t0 + dwell + t2)]
    ys = [0.0, *(a * np.sin(2 * math.pi * freq * t1)), *(a * np.sin(2 * math.pi * freq * t2))]
    return _at_speed(
        "sine-dwell",
        f"FMVSS 126 sine with dwell at {v / KMH:.0f} km/h, {scale} A, {freq} Hz",
        ts[-1] + 2.5,
        ts,
        ys,
        v,
        coast_from=t0,
        friction_scale=friction_scale,
    )


def j_turn(
    wheelbase: float,
    steering_ratio: float,
    v: float = 50 * MPH,
    scale: float = 8.0,
    friction_scale: float = 0.65,
) -> Manoeuvre:
    """NHTSA J-turn: throttle off, handwheel to scale A at 1000 deg/s, hold 4 s."""
    a = scale * angle_for_03g(v, wheelbase)
    rate = math.radians(1000.0) / steering_ratio
    ts, ys = _ramp_sequence(0.5, [(a, 4.0), (0.0, 0.0)], rate)
    return _at_speed(
        "j-turn",
        f"NHTSA J-turn at {v / MPH:.0f} mph, {scale} A, friction x{friction_scale}",
        ts[-1] + 0.5,
        ts,
        ys,
        v,
        coast_from=0.5,
        friction_scale=friction_scale,
    )


def double_lane_change(wheelbase: float, v: float = 60 * KMH, offset: float = 3.5) -> Manoeuvre:
    """ISO 3888-1 double lane change, open loop: the curvature of a smooth path through
    the standard's lanes (change over 30 m, 25 m in the offset lane, back over 25 m; each
    change y = offset (x/l - sin(2 pi x/l) / (2 pi)), whose curvature is zero at both
    ends) turned into a neutral-steer feed-forward road-wheel angle L kappa. No driver
    feedback, so the exit lateral position drifts somewhat. 60 km/h: at 80 km/h the stock
    plant lifts wheels in it."""
    s = np.linspace(0.0, 30.0 + 25.0 + 25.0, 801)

    def curvature(x: np.ndarray, length: float, sign: float) -> np.ndarray:
        k = sign * offset * 2 * math.pi / length**2 * np.sin(2 * math.pi * x / length)
        return np.where((x >= 0) & (x <= length), k, 0.0)

    kappa = curvature(s, 30.0, 1.0) + curvature(s - 55.0, 25.0, -1.0)
    t0 = 1.0 + 15.0 / v  # 15 m entry lane
    ts = [0.0, *(t0 + s / v)]
    ys = [0.0, *(wheelbase * kappa)]
    return _at_speed(
        "dlc",
        f"ISO 3888-1 double lane change at {v / KMH:.0f} km/h, open-loop feed-forward",
        ts[-1] + 3.0,
        ts,
        ys,
        v,
    )


def steady_turn(v: float, steer: float, ramp: float = 1.0, hold: float = 5.0) -> Manoeuvre:
    """Constant speed `v` m/s, road-wheel angle ramped to `steer` rad over `ramp` s and held
    `hold` s: a steady turn (for the steady-state checks)."""
    return _at_speed(
        "steady-turn",
        f"steady turn at {v} m/s, {math.degrees(steer):.2f} deg road-wheel angle",
        0.5 + ramp + hold,
        (0.0, 0.5, 0.5 + ramp),
        (0.0, 0.0, steer),
        v,
    )


# --- roads that tilt: driven closed loop along a lane (rollcan.sim.road) ------------------

LANE = 3.5
"""m, a lane's width: the offset of a lane change."""


def _on_road(
    name: str,
    description: str,
    road: Road,
    speed_t: tuple[float, ...],
    speed: tuple[float, ...],
) -> Manoeuvre:
    """A manoeuvre that drives `road` with the speed demand (speed_t s, speed m/s), until
    the road ends."""
    length, v_mean = road.length, float(np.mean(speed))
    duration = float(speed_t[-1]) if len(speed_t) > 1 else length / v_mean
    return Manoeuvre(
        name,
        description,
        duration,
        (0.0,),
        (0.0,),
        tuple(float(x) for x in speed_t),
        tuple(float(x) for x in speed),
        road=road,
    )


def cross_slope(v: float = 22.0) -> Manoeuvre:
    """Straight at `v` m/s on a level road, then a 2 deg cross slope (right side down, a
    crown's side), then 3 deg the other way, with a lane change and back on each, and level
    again: 70 s."""

    d2, d3 = math.radians(2.0), math.radians(3.0)
    x = v  # metres per second of the programme
    bank = smooth_steps([(8 * x, 3 * x, d2), (34 * x, 4 * x, -d2 - d3), (60 * x, 3 * x, d3)])
    lanes = smooth_steps(
        [(16 * x, 60.0, LANE), (24 * x, 60.0, -LANE), (44 * x, 60.0, LANE), (52 * x, 60.0, -LANE)]
    )
    road = Road(70 * x + 50.0, lane_offset=lanes, bank=bank, description="cross slope 0/+2/-3 deg")
    return _on_road(
        "cross-slope",
        f"straight at {v:g} m/s on 0, +2 and -3 deg cross slopes, a lane change and back on each",
        road,
        (0.0, 70.0),
        (v, v),
    )


def banked_curve(v: float = 22.0, ay: float = 3.5, bank_deg: float = 7.0) -> Manoeuvre:
    """Level, a 2.5 deg cross slope, then a left curve at `ay` m/s^2 banked `bank_deg` deg
    to its inside (left side down), out of it and level again: 75 s at `v` m/s."""

    x = v
    kappa = ay / v**2
    curve = smooth_steps([(30 * x, 3 * x, kappa), (50 * x, 3 * x, -kappa)])
    b = math.radians(bank_deg)
    slope = math.radians(2.5)
    bank = smooth_steps(
        [(8 * x, 3 * x, slope), (20 * x, 3 * x, -slope), (29 * x, 5 * x, -b), (49 * x, 5 * x, b)]
    )
    road = Road(
        75 * x + 50.0, curvature=lambda s: curve(s), bank=bank,
        description=f"2.5 deg cross slope, {bank_deg:g} deg banked left curve at {ay:g} m/s^2",
    )  # fmt: skip
    return _on_road(
        "banked-curve",
        f"at {v:g} m/s: level, 2.5 deg cross slope, a left curve at {ay:g} m/s^2 banked "
        f"{bank_deg:g} deg to its inside, level again",
        road,
        (0.0, 75.0),
        (v, v),
    )


def grade_drive() -> Manoeuvre:
    """A 10 % grade up and down on a straight road, with acceleration on the climb and
    braking on the descent: 80 s."""

    g10 = math.atan(0.10)
    # stations in m: level 150, up 10 % from 150 to 750, level, down from 950 to 1500
    grade = smooth_steps([(150.0, 60.0, g10), (690.0, 60.0, -g10), (950.0, 60.0, -g10),
                          (1490.0, 60.0, g10)])  # fmt: skip
    road = Road(1900.0, grade=grade, description="10 % up, level, 10 % down, level")
    # accelerate on the climb, brake hard and gently on the descent
    speed_t = (0.0, 8.0, 14.0, 30.0, 40.0, 46.0, 52.0, 62.0, 68.0, 80.0)
    speed = (18.0, 18.0, 26.0, 26.0, 22.0, 22.0, 12.0, 12.0, 22.0, 22.0)
    return _on_road(
        "grade",
        "10 % up and down, accelerating on the climb and braking on the descent",
        road,
        speed_t,
        speed,
    )


def mountain_road(seed: int = 3) -> Manoeuvre:
    """Four minutes of a mountain road: curves both ways (0.5-3 m/s^2 at 16 m/s), each
    banked to its inside (2-6 deg) or against it, cross slopes between, grades of up to
    8 %, 13-19 m/s; the layout drawn once with numpy Generator `seed`."""

    rng = np.random.default_rng(seed)
    v = 16.0
    curves, banks, grades = [], [], []
    s, bank_now, kappa_now, grade_now = 100.0, 0.0, 0.0, 0.0
    while s < 240 * v - 300.0:
        straight = rng.uniform(60.0, 200.0)
        arc = rng.uniform(80.0, 250.0)
        ay = rng.uniform(0.5, 3.0) * rng.choice((-1.0, 1.0))
        kappa = ay / v**2
        # banked to the inside (bank of the sign of -ay) mostly, against it sometimes
        bank = -math.copysign(math.radians(rng.uniform(2.0, 6.0)), ay)
        if rng.uniform() < 0.2:
            bank = -bank * 0.5
        ramp = rng.uniform(40.0, 80.0)
        s += straight
        curves += [(s, ramp, kappa - kappa_now)]
        banks += [(s - 0.3 * ramp, ramp, bank - bank_now)]
        kappa_now, bank_now = kappa, bank
        grade = math.atan(rng.uniform(-0.08, 0.08))
        grades += [(s, 100.0, grade - grade_now)]
        grade_now = grade
        s += arc
        cross = math.radians(rng.uniform(-2.5, 2.5))
        curves += [(s, ramp, -kappa_now)]
        banks += [(s, ramp, cross - bank_now)]
        kappa_now, bank_now = 0.0, cross
    banks += [(s + 20.0, 60.0, -bank_now)]
    grades += [(s + 20.0, 100.0, -grade_now)]
    length = s + 300.0
    road = Road(
        length,
        curvature=smooth_steps(curves),
        bank=smooth_steps(banks),
        grade=smooth_steps(grades),
        description=f"mountain road (layout seed {seed})",
    )
    speed_t = tuple(float(t) for t in np.arange(0.0, 241.0, 20.0))
    speed = tuple(float(x) for x in v + 3.0 * np.sin(np.arange(len(speed_t)) * 1.7))
    return _on_road(
        "mountain-road",
        "4 minutes of curves (0.5-3 m/s^2 at 16 m/s), banks of 2-6 deg, cross slopes and "
        "grades of up to 8 %, 13-19 m/s",
        road,
        speed_t,
        speed,
    )
