"""SI inputs -> the vehicle's input frames, by the same mapping the decoder reads them with.

The inverse of `InputDecoder`: physical = (SI - offset) / scale, with the sensor's valid
bit, the alive counter and the CRC filled in. The simulator and the tests use it to write
scenario logs for any mapped DBC.
"""

from __future__ import annotations

import can
from cantools.database.can import Database, Message

from rollcan.estimation.signals import Inputs
from rollcan.gateway import e2e
from rollcan.gateway.config import InputMapping, crc_byte_index


class InputFrameEncoder:
    """Encodes `Inputs` into one frame per mapped message; counters advance per frame."""

    def __init__(self, db: Database, mappings: tuple[InputMapping, ...]) -> None:
        self._groups: dict[str, tuple[Message, list[InputMapping]]] = {}
        for m in mappings:
            message = db.get_message_by_name(m.message)
            self._groups.setdefault(m.message, (message, []))[1].append(m)
        self._counters = dict.fromkeys(self._groups, 0)

    @property
    def messages(self) -> list[str]:
        """Names of the mapped messages."""
        return list(self._groups)

    def encode(self, inputs: Inputs, now: float, message: str) -> can.Message:
        """The frame of `message` carrying `inputs`, stamped `now` (s).

        A valid signal is set from the input's bit in `inputs.valid`; values outside the
        DBC range are clipped (a real sensor saturates too).
        """
        msg, mappings = self._groups[message]
        values: dict[str, float] = {}
        for sig in msg.signals:  # unmapped signals: 0, or the nearest in-range value
            lo = sig.minimum if sig.minimum is not None else 0.0
            hi = sig.maximum if sig.maximum is not None else 0.0
            values[sig.name] = min(max(0.0, lo), hi)
        for m in mappings:
            sig = msg.get_signal_by_name(m.signal)
            value = (getattr(inputs, m.name) - m.offset) / m.scale
            if sig.minimum is not None:
                value = max(value, sig.minimum)
            if sig.maximum is not None:
                value = min(value, sig.maximum)
            values[m.signal] = value
            if m.valid_signal is not None:
                values[m.valid_signal] = int(bool(inputs.valid & m.flag))
        first = mappings[0]
        if first.counter_signal is not None:
            modulo = 1 << msg.get_signal_by_name(first.counter_signal).length
            values[first.counter_signal] = self._counters[message] % modulo
        self._counters[message] += 1
        data = msg.encode(values, scaling=True, padding=False, strict=True)
        if first.crc_signal is not None:
            assert first.crc_algorithm is not None
            algorithm = e2e.crc_function(first.crc_algorithm)
            crc_byte = crc_byte_index(msg, first.crc_signal)
            data = e2e.apply_crc(data, crc_byte, algorithm, first.data_id)
        return can.Message(
            timestamp=now,
            arbitration_id=msg.frame_id,
            is_extended_id=bool(msg.is_extended_frame),
            data=bytes(data),
        )

    def encode_all(self, inputs: Inputs, now: float) -> list[can.Message]:
        """One frame of every mapped message."""
        return [self.encode(inputs, now, name) for name in self._groups]
