"""SI inputs -> the vehicle's input frames, by the same mapping the decoder reads them with.

The inverse of `InputDecoder`: physical = (SI - offset) / scale, with the sensor's valid
bit, the alive counter, the multiplexer value and the checksum filled in. The simulator
and the tests use it to write scenario logs for any mapped DBC.
"""

from __future__ import annotations

import can
from cantools.database.can import Database, Message

from rollcan.estimation.signals import Inputs
from rollcan.gateway.checksums import Protection, bind
from rollcan.gateway.config import checksum_field
from rollcan.gateway.message_state import is_fd_message
from rollcan.gateway.schema import InputMapping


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
        msg, mappings = self._groups[message]
        if mux is None and msg.is_multiplexed():
            mux = self.mux_values(message)[0]
        values: dict[str, float] = {}
        for sig in msg.signals:  # unmapped signals: 0, or the nearest in-range value
            if sig.multiplexer_ids and mux not in sig.multiplexer_ids:
                continue
            lo = sig.minimum if sig.minimum is not None else 0.0
            hi = sig.maximum if sig.maximum is not None else 0.0
            values[sig.name] = min(max(0.0, lo), hi) if lo <= hi else 0.0
            if sig.is_multiplexer:
                values[sig.name] = mux if mux is not None else 0
        for m in mappings:
            if m.mux is not None and m.mux != mux:
                continue
            sig = msg.get_signal_by_name(m.signal)
            value = (getattr(inputs, m.name) - m.offset) / m.scale
            if m.sign_signal is not None:
                values[m.sign_signal] = int(value < 0)
                value = abs(value)
            if sig.minimum is not None and m.range_check:
                value = max(value, sig.minimum)
            if sig.maximum is not None and m.range_check:
                value = min(value, sig.maximum)
            values[m.signal] = value
            if m.valid_signal is not None:
                values[m.valid_signal] = int(bool(inputs.valid & m.flag))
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
