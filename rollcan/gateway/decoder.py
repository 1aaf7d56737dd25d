"""Input frames -> SI values: decode only the mapped IDs, check them, count every frame.

Checks in order, first failure rejects the frame: DLC, CRC, cantools decode, alive counter.
Then per signal: not finite, outside the DBC [min, max], the sensor's valid bit clear.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import can
from cantools.database.can import Database, Message

from rollcan.gateway import e2e
from rollcan.gateway.config import InputMapping, crc_byte_index
from rollcan.gateway.counts import Counts, Reject


class SignalValue(NamedTuple):
    """One decoded input: SI value and whether the sensor marked it valid."""

    name: str
    value: float
    sensor_valid: bool


class _MessageDecoder:
    """Decoder for one mapped message, built once at start."""

    def __init__(self, message: Message, mappings: list[InputMapping]) -> None:
        self.message = message
        self.mappings = mappings
        first = mappings[0]  # config guarantees all inputs of a message share the checks
        self.crc_byte = crc_byte_index(message, first.crc_signal) if first.crc_signal else None
        self.crc = e2e.crc_function(first.crc_algorithm) if first.crc_algorithm else None
        self.data_id = first.data_id
        self.counter = first.counter_signal
        if self.counter is not None:
            self.counter_modulo = 1 << message.get_signal_by_name(self.counter).length
        # Resynchronise the counter after a gap: a message silent for longer than its
        # shortest timeout may restart anywhere (ECU reset), which is not a fault.
        self.resync_after = min(m.timeout for m in mappings)
        self.last_counter: int | None = None
        self.last_stamp = -math.inf
        self.limits = {
            m.signal: (
                message.get_signal_by_name(m.signal).minimum,
                message.get_signal_by_name(m.signal).maximum,
            )
            for m in mappings
        }
        # Per input, what decode() needs, unpacked once: attribute lookups cost per frame.
        self.inputs = tuple(
            (m.name, m.signal, *self.limits[m.signal], m.valid_signal, m.scale, m.offset)
            for m in mappings
        )


class InputDecoder:
    """Decodes frames of the mapped messages of `db`; counts into `counts`."""

    def __init__(self, db: Database, mappings: tuple[InputMapping, ...], counts: Counts) -> None:
        self.counts = counts
        by_message: dict[str, list[InputMapping]] = {}
        for m in mappings:
            by_message.setdefault(m.message, []).append(m)
        self._decoders: dict[tuple[int, bool], _MessageDecoder] = {}
        self._rejected: set[str] = set()
        for name, group in by_message.items():
            message = db.get_message_by_name(name)
            key = (message.frame_id, bool(message.is_extended_frame))
            self._decoders[key] = _MessageDecoder(message, group)

    def message_ids(self) -> frozenset[tuple[int, bool]]:
        """(arbitration ID, extended) of every mapped message."""
        return frozenset(self._decoders)

    def count_skipped(self, n: int) -> None:
        """Count `n` frames of unmapped IDs that a reader counted instead of building."""
        self.counts.received += n
        self.counts.ignored += n

    def can_filters(self) -> list[dict[str, int | bool]]:
        """python-can filters that pass exactly the mapped IDs (kernel-side on SocketCAN)."""
        return [
            {
                "can_id": frame_id,
                "can_mask": 0x1FFFFFFF if extended else 0x7FF,
                "extended": extended,
            }
            for frame_id, extended in sorted(self._decoders)
        ]

    def decode(self, msg: can.Message, now: float) -> list[SignalValue]:
        """The usable inputs in `msg` received at `now` (s); [] if ignored or rejected."""
        counts = self.counts
        counts.received += 1
        if msg.is_error_frame:
            counts.error_frames += 1
            return []
        dec = self._decoders.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if dec is None or msg.is_remote_frame:
            counts.ignored += 1
            return []
        data = bytes(msg.data)
        reason = self._check_payload(dec, data)
        decoded = None
        if reason is None:
            try:
                decoded = dec.message.decode(data, decode_choices=False, scaling=True)
            except Exception:  # cantools raises DecodeError and struct/bitstruct errors
                reason = Reject.DECODE
        if decoded is not None and dec.counter is not None:
            reason = self._check_counter(dec, int(decoded[dec.counter]), now)
        if reason is not None:
            counts.rejected[reason] += 1
            self._rejected.update(m.name for m in dec.mappings)
            return []
        counts.decoded += 1
        counts.decoded_by_message[dec.message.name] += 1
        values = []
        for name, signal, lo, hi, valid_signal, scale, offset in dec.inputs:
            raw = float(decoded[signal])
            if not math.isfinite(raw):
                reason = Reject.NOT_FINITE
            elif (lo is not None and raw < lo) or (hi is not None and raw > hi):
                reason = Reject.RANGE
            elif valid_signal is not None and not decoded[valid_signal]:
                reason = Reject.SENSOR_INVALID
            else:
                values.append(SignalValue(name, raw * scale + offset, True))
                continue
            counts.signal_rejected[(name, reason)] += 1
            self._rejected.add(name)
            if reason is Reject.SENSOR_INVALID:
                # The sensor says "do not use": that is fresh news, not silence.
                values.append(SignalValue(name, raw * scale + offset, False))
        return values

    def take_rejected(self) -> set[str]:
        """Inputs with a frame or signal rejected since the last call."""
        rejected, self._rejected = self._rejected, set()
        return rejected

    @staticmethod
    def _check_payload(dec: _MessageDecoder, data: bytes) -> Reject | None:
        if len(data) != dec.message.length:
            return Reject.DLC
        if dec.crc is not None:
            assert dec.crc_byte is not None
            if data[dec.crc_byte] != e2e.compute_crc(data, dec.crc_byte, dec.crc, dec.data_id):
                return Reject.CRC
        return None

    @staticmethod
    def _check_counter(dec: _MessageDecoder, value: int, now: float) -> Reject | None:
        previous = dec.last_counter if now - dec.last_stamp <= dec.resync_after else None
        # Remember even a bad value: the next frame is judged against the last one seen,
        # so one glitch costs one frame, not every frame until the counter wraps.
        dec.last_counter, dec.last_stamp = value, now
        if not e2e.counter_ok(previous, value, dec.counter_modulo):
            return Reject.COUNTER
        return None
