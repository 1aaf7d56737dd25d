"""Roads that curve and tilt, and the driver that holds the lane on them.

A `Road` is a centreline laid out from its curvature along the distance s (m), with a
lane offset (lane changes), a cross slope (bank) and a grade, each a smooth function of s.
Axes are ISO 8855 in the road plane (x along the start heading, y left); bank has the sign
of roll (+ right side down), grade + uphill. `rollcan.sim.plant` turns them into gravity
in the plant's road frame; `LaneKeeper` steers the plant along the lane.

The road surface under the car is taken as a plane at its CG's station: the bank's change
along the path is felt as the road frame's roll rate and acceleration (the roll gyro reads
the rate, the bodies' roll inertia the acceleration), not as a twist between the axles.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

Profile = Callable[[np.ndarray], np.ndarray]
"""A function of the distance s (m, array) along the road."""

STATION = 0.25
"""m between the centreline's stations (the projection's resolution)."""


def smooth_steps(steps: Sequence[tuple[float, float, float]]) -> Profile:
    """A profile that starts at 0 and moves by `change` over `length` m from `start` m for
    each (start, length, change), along a cosine ramp (continuous value, rate and finite
    second derivative: the roll and pitch accelerations it causes stay bounded)."""

    def profile(s: np.ndarray) -> np.ndarray:
        out = np.zeros_like(s, dtype=float)
        for start, length, change in steps:
            u = np.clip((s - start) / length, 0.0, 1.0)
            out = out + change * 0.5 * (1.0 - np.cos(math.pi * u))
        return out

    return profile


def zero(s: np.ndarray) -> np.ndarray:
    return np.zeros_like(s, dtype=float)


@dataclass(frozen=True)
class RoadPoint:
    """The road at the car: station s (m), bank and grade (rad), their rates along the
    path times the speed (rad/s) and accelerations (rad/s^2), the road's heading (rad, ISO,
    world axes: the direction its cross slope is across) and the car's lateral offset from
    the lane (m, + left)."""

    s: float
    bank: float
    bank_rate: float
    bank_accel: float
    grade: float
    grade_rate: float
    grade_accel: float
    heading: float
    offset: float


class Road:
    """A lane over `length` m: centreline curvature, lane offset, bank and grade profiles.

    curvature: 1/m, + left; lane_offset: m, + left of the centreline (a lane change is a
    smooth step of 3.5 m); bank: rad, + right side down; grade: rad, + uphill.
    """

    def __init__(
        self,
        length: float,
        curvature: Profile = zero,
        lane_offset: Profile = zero,
        bank: Profile = zero,
        grade: Profile = zero,
        description: str = "",
    ) -> None:
        self.length = length
        self.description = description
        s = np.arange(0.0, length + STATION, STATION)
        kappa = curvature(s)
        heading = np.concatenate(([0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * STATION)))
        cx = np.concatenate(([0.0], np.cumsum(np.cos(0.5 * (heading[1:] + heading[:-1])))))
        cy = np.concatenate(([0.0], np.cumsum(np.sin(0.5 * (heading[1:] + heading[:-1])))))
        cx, cy = cx * STATION, cy * STATION
        d = lane_offset(s)
        # the lane: the centreline shifted by d along its normal (left)
        self.s = s
        self.x = cx - d * np.sin(heading)
        self.y = cy + d * np.cos(heading)
        self.heading = heading
        self.bank = bank(s)
        self.grade = grade(s)
        self._bank_d = np.gradient(self.bank, STATION)
        self._bank_dd = np.gradient(self._bank_d, STATION)
        self._grade_d = np.gradient(self.grade, STATION)
        self._grade_dd = np.gradient(self._grade_d, STATION)
        self.max_bank = float(np.max(np.abs(self.bank)))
        self.max_grade = float(np.max(np.abs(self.grade)))

    SEARCH = 150.0
    """m either side of the expected station searched for the nearest lane point (a road
    that winds back near itself must not be mistaken for its other part)."""

    def at(self, x: float, y: float, speed: float, near: float) -> RoadPoint:
        """The road at world position (x, y) m (ISO) for a car moving at `speed` m/s,
        expected near station `near` m."""
        lo = max(0, int((near - self.SEARCH) / STATION))
        hi = min(len(self.s), int((near + self.SEARCH) / STATION) + 1)
        if hi - lo < 2:
            lo, hi = max(0, len(self.s) - 2), len(self.s)
        k = lo + int(np.argmin((self.x[lo:hi] - x) ** 2 + (self.y[lo:hi] - y) ** 2))
        dx, dy = x - self.x[k], y - self.y[k]
        h = float(self.heading[k])
        along = dx * math.cos(h) + dy * math.sin(h)
        s = min(max(float(self.s[k]) + along, 0.0), self.length)
        j = min(int(s / STATION), len(self.s) - 2)
        u = s / STATION - j

        def lerp(a: np.ndarray) -> float:
            return float(a[j] + u * (a[j + 1] - a[j]))

        v2 = speed * speed
        return RoadPoint(
            s=s,
            bank=lerp(self.bank),
            bank_rate=lerp(self._bank_d) * speed,
            bank_accel=lerp(self._bank_dd) * v2,
            grade=lerp(self.grade),
            grade_rate=lerp(self._grade_d) * speed,
            grade_accel=lerp(self._grade_dd) * v2,
            heading=lerp(self.heading),
            offset=-dx * math.sin(h) + dy * math.cos(h),
        )

    def target(self, s: float) -> tuple[float, float]:
        """The lane's point at station `s` m (clamped to the road), world m (ISO)."""
        s = min(max(s, 0.0), self.length)
        return (
            float(np.interp(s, self.s, self.x)),
            float(np.interp(s, self.s, self.y)),
        )

    def summary(self) -> dict[str, object]:
        return {
            "description": self.description,
            "length_m": self.length,
            "max_abs_bank_deg": math.degrees(self.max_bank),
            "max_abs_grade_pct": 100 * math.tan(self.max_grade),
        }


@dataclass(frozen=True)
class LaneKeeper:
    """A pure-pursuit driver: steers for the lane's point `preview` s of travel ahead
    (at least `min_distance` m), in the frame of the car's course over the ground, so
    the crab angle a cross slope needs is not steered against.

    Road-wheel angle, rad (ISO): atan(L 2 y_t / d^2), y_t the target's lateral position
    in the course frame and d its distance; pure pursuit cuts a curve by a little and
    holds a cross slope a few tenths of a metre off the lane's centre, as drivers do.
    """

    wheelbase: float
    preview: float = 1.0
    min_distance: float = 8.0
    max_steer: float = 0.5

    def steer(
        self, road: Road, point: RoadPoint, x: float, y: float, course: float, v: float
    ) -> float:
        distance = max(self.min_distance, self.preview * v)
        tx, ty = road.target(point.s + distance)
        dx, dy = tx - x, ty - y
        lateral = -math.sin(course) * dx + math.cos(course) * dy
        d2 = max(dx * dx + dy * dy, 1.0)
        angle = math.atan(self.wheelbase * 2.0 * lateral / d2)
        return min(max(angle, -self.max_steer), self.max_steer)
