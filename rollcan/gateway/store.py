"""The signal store: the latest good value of each estimator input, its time and validity.

Not thread-safe on its own: `Gateway` holds one lock around every call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rollcan.estimation.signals import Input, Inputs
from rollcan.gateway.config import INPUT_FLAGS, InputMapping
from rollcan.gateway.counts import Counts

_BITS = {name: int(flag) for name, flag in INPUT_FLAGS.items()}


@dataclass(slots=True)
class _Slot:
    timeout: float  # s
    value: float = math.nan
    stamp: float = -math.inf  # s, clock of the caller
    sensor_valid: bool = False
    stale: bool = True


class SignalStore:
    """Latest value per input; an input is valid if fresh, sensor-valid and finite."""

    def __init__(self, mappings: tuple[InputMapping, ...], counts: Counts) -> None:
        self._slots = {m.name: _Slot(timeout=m.timeout) for m in mappings}
        self._entries = tuple((name, _BITS[name], slot) for name, slot in self._slots.items())
        self._counts = counts

    def update(self, name: str, value: float, sensor_valid: bool, now: float) -> None:
        """Store a decoded SI value of input `name` received at `now` (s)."""
        slot = self._slots[name]
        slot.value = value
        slot.stamp = now
        slot.sensor_valid = sensor_valid

    def snapshot(self, now: float) -> tuple[Inputs, Input]:
        """The inputs at time `now` (s), and the mapped inputs that are stale.

        An input is stale when its last good frame is older than its timeout (or never
        came); unmapped inputs are never valid and not reported as stale.
        """
        inputs = Inputs()
        # Plain ints while collecting: IntFlag `|` is slow, and there are up to 18 a step.
        stale = valid = 0
        for name, bit, slot in self._entries:
            is_stale = not now - slot.stamp <= slot.timeout  # a NaN time is stale too
            if is_stale and not slot.stale:
                self._counts.went_stale[name] += 1
            slot.stale = is_stale
            if is_stale:
                stale |= bit
                continue
            setattr(inputs, name, slot.value)
            if slot.sensor_valid and math.isfinite(slot.value):
                valid |= bit
        inputs.valid = Input(valid)
        return inputs, Input(stale)

    def stale_names(self) -> list[str]:
        """Inputs found stale at the last snapshot."""
        return [name for name, slot in self._slots.items() if slot.stale]

    def clear(self) -> None:
        """Forget every value (after a reconnect nothing old must count as fresh)."""
        for slot in self._slots.values():
            slot.value, slot.stamp, slot.sensor_valid = math.nan, -math.inf, False
