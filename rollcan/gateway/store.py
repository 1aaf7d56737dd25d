"""The signal store: the inputs' latest good values, gathered from the messages' states.

Each value lives in its message's receive state (rollcan.gateway.message_state: an
`InputSlot`, judged stale by its timeout with the rule of rollcan.gateway.receive_rules);
the store is the per-step view of all of them. Not thread-safe on its own: `Gateway`
holds one lock around every call.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Protocol

from rollcan.estimation.signals import Input, Inputs
from rollcan.gateway.counts import Counts
from rollcan.gateway.message_state import MessageState
from rollcan.gateway.receive_rules import InputSlot
from rollcan.gateway.schema import InputMapping


class Store(Protocol):
    """What the gateway asks of a store (SignalStore; the columnar replay has its own)."""

    def update(self, name: str, value: float, sensor_valid: bool, now: float) -> None: ...

    def snapshot(self, now: float) -> tuple[Inputs, Input]: ...

    def stale_names(self) -> list[str]: ...

    def clear(self) -> None: ...


StoreFactory = Callable[[tuple[InputMapping, ...], Counts, list[MessageState]], Store]
"""What `Gateway` builds its store with: (the mapped inputs, the counts, the decoder's
message states) -> the store (SignalStore; the columnar replay's ColumnStore)."""


class SignalStore:
    """Latest value per input of `mappings` (in their order); an input is valid if fresh,
    sensor-valid and finite.

    Each input's slot is its message's (`states`: the decoder's receive states) where one
    carries it, else the store's own with the same rule.
    """

    def __init__(
        self,
        mappings: Iterable[InputMapping],
        counts: Counts,
        states: Iterable[MessageState] = (),
    ) -> None:
        owned = {name: slot for state in states for name, slot in state.slots.items()}
        self._slots: dict[str, InputSlot] = {
            m.name: owned.get(m.name) or InputSlot.of(m) for m in mappings
        }
        self._entries = tuple(self._slots.values())
        self._went_stale = counts.went_stale

    def update(self, name: str, value: float, sensor_valid: bool, now: float) -> None:
        """Store a decoded SI value of input `name` received at `now` (s)."""
        slot = self._slots[name]
        slot.value = value
        slot.stamp = now
        slot.sensor_valid = sensor_valid

    def snapshot(self, now: float) -> tuple[Inputs, Input]:
        """The inputs at time `now` (s), and the mapped inputs that are stale
        (`InputSlot.collect`); unmapped inputs are never valid and not reported stale."""
        inputs = Inputs()
        went_stale = self._went_stale
        # Plain ints while collecting: IntFlag `|` is slow, and there are up to 18 a step.
        stale = valid = 0
        for slot in self._entries:
            s, v = slot.collect(now, inputs, went_stale)
            stale |= s
            valid |= v
        inputs.valid = Input(valid)
        return inputs, Input(stale)

    def stale_names(self) -> list[str]:
        """Inputs found stale at the last snapshot."""
        return [name for name, slot in self._slots.items() if slot.stale]

    def clear(self) -> None:
        """Forget every value (after a reconnect nothing old must count as fresh)."""
        for slot in self._slots.values():
            slot.clear()
