"""SI inputs -> the vehicle's input frames, by the same mapping the decoder reads them with.

The inverse of `InputDecoder`: physical = (SI - offset) / scale, with the sensor's valid
bit, the alive counter, the multiplexer value and the checksum filled in. The simulator
and the tests use it to write scenario logs for any mapped DBC; `encode_signals` takes
the DBC's own physical values, as the simulator's sensor model gives them.
"""

from __future__ import annotations

from collections.abc import Mapping

import can
from cantools.database.can import Database, Message

from rollcan.estimation.signals import Inputs
from rollcan.gateway.checksums import Protection, bind
from rollcan.gateway.config import checksum_field
from rollcan.gateway.message_state import is_fd_message
from rollcan.gateway.schema import InputMapping
from rollcan.gateway.signal_range import clip, clip_to_signal


class InputFrameEncoder:
    """Encodes `Inputs` into frames of the mapped messages; counters advance per frame.

    A multiplexed message gives one frame per multiplexer value its inputs use.
    """

    def __init__(self, db: Database, mappings: tuple[InputMapping, ...]) -> None:
        self._groups: dict[str, tuple[Message, list[InputMapping]]] = {}
        for m in mappings:
            message = db.get_message_by_name(m.message)
            self._groups.setdefault(m.message, (message, []))[1].append(m)
        self._counters = dict.fromkeys(self._groups, 0)
        self._layouts: dict[tuple[str, int | None], tuple[dict[str, float], list[InputMapping]]]
        self._layouts = {}
        self._limits = {
            name: {s.name: (s.minimum, s.maximum) for s in message.signals}
            for name, (message, _) in self._groups.items()
        }
        self._protection: dict[str, Protection] = {}
        for name, (message, group) in self._groups.items():
            first = group[0]
            if first.crc_signal is not None and first.crc_algorithm is not None:
                field = checksum_field(message, first.crc_signal)
                self._protection[name] = bind(
                    first.crc_algorithm, message.frame_id, field, first.data_id
                )

    @property
    def messages(self) -> list[str]:
        """Names of the mapped messages."""
        return list(self._groups)

    def protection(self, message: str) -> Protection | None:
        """The checksum of `message`'s frames (None if it has none)."""
        return self._protection.get(message)

    def mux_values(self, message: str) -> list[int | None]:
        """The multiplexer values the inputs of `message` use ([None]: not multiplexed)."""
        values = sorted({m.mux for m in self._groups[message][1] if m.mux is not None})
        return [*values] if values else [None]

    def encode(
        self, inputs: Inputs, now: float, message: str, mux: int | None = None
    ) -> can.Message:
        """The frame of `message` (multiplexer value `mux`) carrying `inputs`, at `now` (s).

        A valid signal is set from the input's bit in `inputs.valid`; values outside the
        DBC range are clipped (a real sensor saturates too).
        """
        msg, _ = self._groups[message]
        mux = self._mux(message, mux)
        defaults, carried = self._layout(message, mux)
        values = dict(defaults)
        for m in carried:
            value = (getattr(inputs, m.name) - m.offset) / m.scale
            if m.sign_signal is not None:
                values[m.sign_signal] = int(value < 0)
                value = abs(value)
            if m.range_check:
                value = clip_to_signal(msg.get_signal_by_name(m.signal), value)
            values[m.signal] = value
            if m.valid_signal is not None:
                values[m.valid_signal] = int(bool(inputs.valid & m.flag))
        return self._frame(message, values, now)

    def encode_signals(
        self, message: str, signals: Mapping[str, float], now: float, mux: int | None = None
    ) -> can.Message:
        """The frame of `message` with its signals' physical values (DBC units) by name,
        at `now` (s): the valid bits of the inputs it carries set, values outside the DBC
        range clipped, the counter and checksum filled in (the simulator's sensors)."""
        mux = self._mux(message, mux)
        defaults, carried = self._layout(message, mux)
        values = dict(defaults)
        for m in carried:
            if m.valid_signal is not None:
                values[m.valid_signal] = 1
        limits = self._limits[message]
        for name, value in signals.items():
            values[name] = clip(value, *limits[name])
        return self._frame(message, values, now)

    def _mux(self, message: str, mux: int | None) -> int | None:
        if mux is None and self._groups[message][0].is_multiplexed():
            return self.mux_values(message)[0]
        return mux

    def _layout(self, message: str, mux: int | None) -> tuple[dict[str, float], list[InputMapping]]:
        """A frame of `message` with multiplexer value `mux`: its signals' default values
        and the inputs it carries (made once)."""
        key = (message, mux)
        layout = self._layouts.get(key)
        if layout is None:
            msg, mappings = self._groups[message]
            carried = [m for m in mappings if m.mux is None or m.mux == mux]
            layout = self._layouts[key] = (self._defaults(msg, mux), carried)
        return layout

    @staticmethod
    def _defaults(msg: Message, mux: int | None) -> dict[str, float]:
        """Every signal a frame with multiplexer value `mux` has: 0, or the nearest value
        in the DBC range, and the multiplexer its value."""
        values: dict[str, float] = {}
        for sig in msg.signals:
            if sig.multiplexer_ids and mux not in sig.multiplexer_ids:
                continue
            lo, hi = sig.minimum, sig.maximum
            ordered = lo is None or hi is None or lo <= hi
            values[sig.name] = clip(0.0, lo, hi) if ordered else 0.0
            if sig.is_multiplexer:
                values[sig.name] = mux if mux is not None else 0
        return values

    def _frame(self, message: str, values: dict[str, float], now: float) -> can.Message:
        """`values` encoded, with the alive counter and the checksum, stamped `now`."""
        msg, mappings = self._groups[message]
        first = mappings[0]
        counter = 0
        if first.counter_signal is not None:
            modulo = 1 << msg.get_signal_by_name(first.counter_signal).length
            counter = self._counters[message] % modulo
            values[first.counter_signal] = counter
        self._counters[message] += 1
        data: bytes | bytearray = msg.encode(values, scaling=True, padding=False, strict=False)
        protection = self._protection.get(message)
        if protection is not None:
            data = protection.apply(data, counter)
        frame_id = msg.frame_id
        if first.source_address is not None:
            frame_id = (frame_id & ~0xFF) | first.source_address
        fd = is_fd_message(msg)
        return can.Message(
            timestamp=now,
            arbitration_id=frame_id,
            is_extended_id=bool(msg.is_extended_frame),
            is_fd=fd,
            bitrate_switch=fd,
            data=bytes(data),
        )

    def encode_all(self, inputs: Inputs, now: float) -> list[can.Message]:
        """One frame of every mapped message (of every multiplexer value its inputs use)."""
        return [
            self.encode(inputs, now, name, mux)
            for name in self._groups
            for mux in self.mux_values(name)
        ]
