"""Input frames -> SI values: decode only the mapped IDs, check them, count every frame.

Checks in order, first failure rejects the frame: arrival time finite, CAN FD only on a
CAN FD message, DLC, CRC, decode, alive counter. Then per signal: not finite, outside the
DBC [min, max], implausible (beyond the largest magnitude a vehicle can show, in SI
units: rollcan.estimation.signals.PLAUSIBLE_LIMIT), the sensor's valid bit clear.

Decoding reads the signals the mapping uses straight from the payload bits (`Unpacker`:
int.from_bytes, shift, mask, raw * scale + offset, cantools' own formula), not through
cantools' Message.decode, whose per-signal Python work dominates a frame's cost;
tests/perf/test_input_unpacker.py checks the values equal cantools' on random payloads.
A message it does not cover (multiplexed, container, IEEE float signals) is decoded by
cantools.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import can
from cantools.database.can import Database, Message

from rollcan.estimation.signals import PLAUSIBLE_LIMIT
from rollcan.gateway import e2e
from rollcan.gateway.config import InputMapping, crc_byte_index
from rollcan.gateway.counts import Counts, Reject
from rollcan.gateway.layout import lsb_shift


class SignalValue(NamedTuple):
    """One decoded input: SI value and whether the sensor marked it valid."""

    name: str
    value: float
    sensor_valid: bool


class Unpacker:
    """Decodes the named signals of one message from its payload, as cantools would.

    Values are raw * scale + offset with the raw read by shift and mask (two's complement
    for signed signals): cantools' conversions compute the same (decode_choices=False).
    Call only with a payload of the message's length.
    """

    def __init__(self, message: Message, names: list[str]) -> None:
        n = message.length
        self.big_endian = False
        fields = []
        for name in dict.fromkeys(names):
            signal = message.get_signal_by_name(name)
            big = signal.byte_order == "big_endian"
            self.big_endian |= big
            sign = 1 << (signal.length - 1) if signal.is_signed else 0
            mask = (1 << signal.length) - 1
            scale, offset = signal.conversion.scale, signal.conversion.offset
            fields.append((name, big, lsb_shift(signal, n), mask, sign, scale, offset))
        self.fields = tuple(fields)

    @staticmethod
    def problem(message: Message, names: list[str]) -> str | None:
        """Why an Unpacker cannot decode `names` of `message` (None: it can)."""
        if message.is_container:
            return "container message"
        if message.is_multiplexed():
            return "multiplexed"
        for name in names:
            signal = message.get_signal_by_name(name)
            if signal.conversion.is_float:
                return f"{name}: IEEE float signal"
            shift = lsb_shift(signal, message.length)
            if signal.length < 1 or shift < 0 or shift + signal.length > 8 * message.length:
                return f"{name}: not inside the payload"
        return None

    def __call__(self, data: bytes) -> dict[str, int | float]:
        little = int.from_bytes(data, "little")
        big = int.from_bytes(data, "big") if self.big_endian else 0
        values = {}
        for name, is_big, shift, mask, sign, scale, offset in self.fields:
            raw = ((big if is_big else little) >> shift) & mask
            if raw & sign:
                raw -= sign << 1
            values[name] = raw * scale + offset
        return values


class _MessageDecoder:
    """Decoder for one mapped message, built once at start."""

    def __init__(self, message: Message, mappings: list[InputMapping]) -> None:
        self.message = message
        self.name = message.name
        self.length = message.length
        self.is_fd = bool(message.is_fd)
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
            (
                m.name,
                m.signal,
                *self.limits[m.signal],
                m.valid_signal,
                m.scale,
                m.offset,
                PLAUSIBLE_LIMIT[m.name],
            )
            for m in mappings
        )
        needed = [m.signal for m in mappings] + [m.valid_signal for m in mappings]
        needed = [name for name in needed if name is not None]
        if self.counter is not None:
            needed.append(self.counter)
        problem = Unpacker.problem(message, needed)
        self.unpack = Unpacker(message, needed) if problem is None else None
        """The fast decoder, or None: cantools' Message.decode (`problem` says why)."""
        self.unpack_problem = problem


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

    def signal_values(self, arbitration_id: int, extended: bool, data: bytes) -> dict:
        """The mapped signals of a payload of a mapped message, unchecked and uncounted:
        the codec alone (the Unpacker, or cantools where it does not apply)."""
        dec = self._decoders[(arbitration_id, extended)]
        if dec.unpack is not None:
            return dec.unpack(data)
        return dec.message.decode(data, decode_choices=False, scaling=True)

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
        if not math.isfinite(now):
            counts.rejected[Reject.TIME] += 1  # a NaN stamp would never go stale
            return []
        if msg.is_error_frame:
            counts.error_frames += 1
            return []
        dec = self._decoders.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if dec is None or msg.is_remote_frame:
            counts.ignored += 1
            return []
        data = bytes(msg.data)
        if msg.is_fd and not dec.is_fd:
            reason = Reject.FD_NOT_MAPPED
        elif len(data) != dec.length:
            reason = Reject.DLC
        elif dec.crc is not None and data[dec.crc_byte] != e2e.compute_crc(
            data, dec.crc_byte, dec.crc, dec.data_id
        ):
            reason = Reject.CRC
        else:
            reason = None
        decoded = None
        if reason is None and dec.unpack is not None:
            decoded = dec.unpack(data)  # the length is checked: nothing here can fail
        elif reason is None:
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
        counts.decoded_by_message[dec.name] += 1
        values = []
        for name, signal, lo, hi, valid_signal, scale, offset, plausible in dec.inputs:
            raw = float(decoded[signal])
            si = raw * scale + offset
            if not math.isfinite(raw):
                reason = Reject.NOT_FINITE
            elif (lo is not None and raw < lo) or (hi is not None and raw > hi):
                reason = Reject.RANGE
            elif not abs(si) <= plausible:
                reason = Reject.IMPLAUSIBLE
            elif valid_signal is not None and not decoded[valid_signal]:
                reason = Reject.SENSOR_INVALID
            else:
                values.append(SignalValue(name, si, True))
                continue
            counts.signal_rejected[(name, reason)] += 1
            self._rejected.add(name)
            if reason is Reject.SENSOR_INVALID:
                # The sensor says "do not use": that is fresh news, not silence.
                values.append(SignalValue(name, si, False))
        return values

    def take_rejected(self) -> set[str]:
        """Inputs with a frame or signal rejected since the last call."""
        rejected, self._rejected = self._rejected, set()
        return rejected

    @staticmethod
    def _check_counter(dec: _MessageDecoder, value: int, now: float) -> Reject | None:
        previous = dec.last_counter if now - dec.last_stamp <= dec.resync_after else None
        # Remember even a bad value: the next frame is judged against the last one seen,
        # so a glitch costs two frames (itself and the next), not every frame until the
        # counter wraps.
        dec.last_counter, dec.last_stamp = value, now
        if not e2e.counter_ok(previous, value, dec.counter_modulo):
            return Reject.COUNTER
        return None
