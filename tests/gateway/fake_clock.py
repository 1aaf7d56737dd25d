"""A clock that moves only when the daemon's loop sleeps, for running the loop in tests."""

from __future__ import annotations

from collections.abc import Callable


class FakeClock:
    """`clock()` and `sleep(s)` for Daemon: time advances by exactly what the loop sleeps.

    `during(now, until)` runs inside each sleep, before the time moves on: what happens on
    the bus while the loop sleeps (frames sent, a stop). `overshoot(now, seconds)` gives
    how much longer than asked a sleep lasts (a late wake-up; default 0).
    """

    def __init__(
        self,
        start: float = 1000.0,
        during: Callable[[float, float], None] | None = None,
        overshoot: Callable[[float, float], float] | None = None,
    ) -> None:
        self.start = self.now = start
        self.during = during
        self.overshoot = overshoot
        self.sleeps = 0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        if self.overshoot is not None:
            seconds += self.overshoot(self.now, seconds)
        if self.during is not None:
            self.during(self.now, self.now + seconds)
        self.sleeps += 1
        self.now += seconds
