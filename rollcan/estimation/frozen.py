"""Frozen sensors: a value that stops changing while the car plainly moves.

A stuck sensor can keep its valid bit and its ECU its alive counter, so nothing on the bus
says it is stuck. Its value does: a real gyro or accelerometer never repeats itself to the
bit for half a second while the steering or the speed changes (its noise alone moves it).
Such an input is taken as unusable until its value moves again, and the bank reports it.
"""

from __future__ import annotations

import math

from rollcan.estimation.signals import Input, Inputs

WATCHED = (
    (int(Input.YAW_RATE), "yaw_rate"),
    (int(Input.LAT_ACCEL), "ay_m"),
    (int(Input.ROLL_RATE), "roll_rate"),
)
"""(bit, Inputs field) of the sensors watched: the ones whose noise never lets them sit still."""
FROZEN_AFTER = 0.5
"""s a value may repeat exactly while the car moves."""
STEER_MOVED = math.radians(2.0)
"""rad of road-wheel angle (some 30 deg at the handwheel), or ..."""
SPEED_MOVED = 3.0
"""... m/s of speed, that count as the car moving since the value last changed: enough
that a coarse, well-filtered production signal moves by several of its steps too."""


class FrozenInputs:
    """Tracks each watched input's last value, since when it has repeated, and how far the
    steering and the speed have moved meanwhile."""

    def __init__(self) -> None:
        self._last: dict[str, float] = {}
        self._since: dict[str, float] = {}
        self._steer: dict[str, tuple[float, float]] = {}
        self._speed: dict[str, tuple[float, float]] = {}
        self.frozen = 0
        """Bits of the watched inputs frozen at the last step."""

    def step(self, inputs: Inputs, usable: int, delta: float | None, vx: float, dt: float) -> int:
        """The bits of `usable` that are frozen now (clear them before using the inputs)."""
        frozen = 0
        for bit, name in WATCHED:
            if not usable & bit:
                self._last.pop(name, None)
                continue
            value = getattr(inputs, name)
            if self._last.get(name) != value:
                self._last[name], self._since[name] = value, 0.0
                self._steer[name] = self._speed[name] = (math.inf, -math.inf)
                continue
            self._since[name] += dt
            self._steer[name] = _widen(self._steer[name], delta)
            self._speed[name] = _widen(self._speed[name], vx)
            moved = _span(self._steer[name]) > STEER_MOVED or _span(self._speed[name]) > SPEED_MOVED
            if self._since[name] >= FROZEN_AFTER and moved:
                frozen |= bit
        self.frozen = frozen
        return frozen


def _widen(bounds: tuple[float, float], value: float | None) -> tuple[float, float]:
    if value is None:
        return bounds
    return min(bounds[0], value), max(bounds[1], value)


def _span(bounds: tuple[float, float]) -> float:
    return bounds[1] - bounds[0] if bounds[1] >= bounds[0] else 0.0
