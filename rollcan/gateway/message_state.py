"""One mapped message's receive state: how it is parsed, checked and followed in time.

A `MessageState` holds, for one message, every rule a frame of it must pass and the state
those rules need: the payload length and CAN FD flag, the checksum (a
rollcan.gateway.checksums.Protection), the alive counter (AUTOSAR semantics: a step of 1
to `max_delta_counter` is accepted, a repeated value or a larger jump is not; a frame
rejected before its counter was read, for its length or checksum, was still received, so
the next counter may step over it: `check_counter`; a message silent for longer than its
shortest input timeout may restart its counter anywhere), the
multiplexer value that selects which inputs a frame carries, the decoder of its signals,
and the timeout: the latest good value of each of its inputs (an `InputSlot`), which is
stale once older than that input's timeout. `accepts` applies the frame rules in order;
`InputSlot.collect` applies the timeout. The timeout stays per input (an input may set its own,
and the inputs of one multiplexed message come in different frames), and only a good
value refreshes it: a frame whose signal is rejected leaves that input to go stale.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from cantools.database.can import Message

from rollcan.estimation.signals import AGE_FIELD, INPUT_OF_FIELD, PLAUSIBLE_LIMIT, Inputs
from rollcan.gateway.checksums import bind
from rollcan.gateway.config import checksum_field, decode_numbers
from rollcan.gateway.counts import Counts, Reject
from rollcan.gateway.schema import InputMapping
from rollcan.gateway.signal_range import decoded_range
from rollcan.gateway.unpacker import Unpacker

InputRule = tuple[str, str, float | None, float | None, str | None, float, float, float, str | None]
"""(input name, signal, DBC min, DBC max, valid signal, scale, offset, plausible limit,
sign signal)."""

Decoded = dict[str, float]
"""A payload's signals by name: physical values (ints where the DBC's are)."""

J1939_PDU1_LIMIT = 240
"""PDU format values below it are PDU1: the PDU-specific byte is a destination address."""


def j1939_pgn(frame_id: int) -> int:
    """The PGN of a 29-bit J1939 ID (a PDU1 message's destination address masked out)."""
    pgn = (frame_id >> 8) & 0x3FFFF
    if (pgn >> 8) & 0xFF < J1939_PDU1_LIMIT:
        pgn &= 0x3FF00
    return pgn


def j1939_filter(pgn: int, source_address: int | None) -> dict[str, int | bool]:
    """A python-can filter for `pgn` from any priority (and any source unless given)."""
    mask = 0x3FFFF00 if (pgn >> 8) & 0xFF >= J1939_PDU1_LIMIT else 0x3FF0000
    can_id = pgn << 8
    if source_address is not None:
        mask |= 0xFF
        can_id |= source_address
    return {"can_id": can_id, "can_mask": mask, "extended": True}


@dataclass(slots=True)
class InputSlot:
    """One input's latest good value: SI value, arrival time (s, the caller's clock),
    the sensor's valid bit, and whether it was stale at the last `collect`."""

    name: str
    bit: int
    """The input's bit in `Inputs.valid`, as a plain int."""
    timeout: float  # s
    value: float = math.nan
    stamp: float = -math.inf
    sensor_valid: bool = False
    stale: bool = True
    age_field: str | None = None
    """The Inputs field that takes the value's age at `collect`, if the input has one."""

    @classmethod
    def of(cls, mapping: InputMapping) -> InputSlot:
        """An empty slot for `mapping`'s input."""
        bit = int(INPUT_OF_FIELD[mapping.name])
        return cls(mapping.name, bit, mapping.timeout, age_field=AGE_FIELD.get(mapping.name))

    def clear(self) -> None:
        """Forget the value (after a reconnect nothing old must count as fresh)."""
        self.value, self.stamp, self.sensor_valid = math.nan, -math.inf, False

    def collect(self, now: float, inputs: Inputs, went_stale: Counter[str]) -> tuple[int, int]:
        """Set the value on `inputs` if fresh at time `now` (s); (stale bit, valid bit).

        Stale when the last good value is older than the timeout (or never came; a NaN
        time is stale too), counted in `went_stale` when it turns so; valid when fresh,
        sensor-valid and finite.
        """
        is_stale = not now - self.stamp <= self.timeout
        if is_stale and not self.stale:
            went_stale[self.name] += 1
        self.stale = is_stale
        if is_stale:
            return self.bit, 0
        setattr(inputs, self.name, self.value)
        if self.age_field is not None:
            setattr(inputs, self.age_field, now - self.stamp)
        if self.sensor_valid and math.isfinite(self.value):
            return 0, self.bit
        return 0, 0


def _no_checksum(data: bytes | bytearray) -> int:
    raise ValueError("the message has no checksum")


def is_fd_message(message: Message) -> bool:
    """A CAN FD message: marked so in the DBC, or longer than a classical frame."""
    return bool(message.is_fd) or message.length > 8


class MessageState:
    """Receive state and rules of one mapped message (built once at start)."""

    def __init__(self, message: Message, mappings: list[InputMapping], counts: Counts) -> None:
        self.message = message
        self.name = message.name
        self.length = message.length
        self.is_fd = is_fd_message(message)
        self.mappings = mappings
        self.counts = counts
        first = mappings[0]  # config guarantees all inputs of a message share the checks
        self.j1939 = first.j1939
        self.source_address = first.source_address
        self.protection = None
        if first.crc_signal is not None and first.crc_algorithm is not None:
            field = checksum_field(message, first.crc_signal)
            self.protection = bind(first.crc_algorithm, message.frame_id, field, first.data_id)
        prot = self.protection
        self.crc_compute = prot.compute if prot is not None else None
        self.crc_byte = prot.byte if prot is not None else None
        self.crc_read = prot.read if prot is not None else _no_checksum
        self.counter = first.counter_signal
        self.counter_modulo = 1
        if self.counter is not None:
            self.counter_modulo = 1 << message.get_signal_by_name(self.counter).length
        self.max_delta = first.max_delta_counter
        self.slots = {m.name: InputSlot.of(m) for m in mappings}
        """Input name -> its latest good value."""
        # Resynchronise the counter after a gap: a message silent for longer than its
        # shortest timeout may restart anywhere (ECU reset), which is not a fault.
        self.resync_after = min(slot.timeout for slot in self.slots.values())
        self.last_counter: int | None = None
        self.last_stamp = -math.inf
        self.unjudged = 0
        """Frames rejected for their length, decode or checksum since the last frame whose
        counter was judged (`check_counter` widens its window by them)."""
        self.mux_signal = None
        if any(m.mux is not None for m in mappings):
            signal = message.get_signal_by_name(
                next(m.signal for m in mappings if m.mux is not None)
            )
            self.mux_signal = signal.multiplexer_signal
        # Per input, what decode needs, unpacked once: attribute lookups cost per frame.
        rules: dict[int | None, list[InputRule]] = {}
        for m in mappings:
            sig = message.get_signal_by_name(m.signal)
            lo, hi = decoded_range(sig) if m.range_check else (None, None)
            rule = (m.name, m.signal, lo, hi, m.valid_signal, m.scale, m.offset)
            rules.setdefault(m.mux, []).append((*rule, PLAUSIBLE_LIMIT[m.name], m.sign_signal))
        always = tuple(rules.pop(None, ()))
        self.inputs = always
        """The rules of the inputs every frame carries (all of them without a multiplexer)."""
        self.by_mux = {value: always + tuple(group) for value, group in rules.items()}
        """Multiplexer value -> the rules of the inputs its frames carry."""
        maybe = [m.signal for m in mappings] + [m.valid_signal for m in mappings]
        maybe += [m.sign_signal for m in mappings]
        maybe += [self.counter, self.mux_signal]
        needed = [name for name in maybe if name is not None]
        problem = Unpacker.problem(message, needed)
        self.unpack = Unpacker(message, needed) if problem is None else None
        """The fast decoder, or None: cantools' Message.decode (`problem` says why)."""
        self.unpack_problem = problem

    def decode(self, data: bytes) -> Decoded:
        """The needed signals of a payload of the right length (cantools may raise)."""
        if self.unpack is not None:
            return self.unpack(data)
        return decode_numbers(self.message, data)

    def check_counter(self, value: int, now: float) -> Reject | None:
        """Judge the alive counter `value` of a frame received at `now` (s).

        A step of 1 to `max_delta` is accepted, and so is one that is larger by at most
        the `unjudged` frames rejected since the last judged frame: those were received,
        and each may or may not have been the sender's next frame. Only a step beyond
        what they explain counts as frames lost (`counter_jumps`).
        """
        previous = self.last_counter if now - self.last_stamp <= self.resync_after else None
        # The rejected frames' own counters are not used: behind a bad checksum the
        # counter may be the corrupt bits, and a short frame may not hold one. Against the
        # last judged counter, a window widened by one per rejected frame accepts a
        # sequence that went on through any of them and one that did not (a corrupt
        # copy). opendbc's CANParser instead takes the counter even of a frame whose
        # checksum failed, and fails a message only after several misses (its
        # MAX_BAD_COUNTER): under a strict check that would cost the next good frame
        # whenever the corruption hit the counter bits. The window stays small: rejected
        # frames do not move last_stamp, so a run of them longer than resync_after
        # resynchronises the counter instead.
        skipped, self.unjudged = self.unjudged, 0
        # Remember even a bad value: the next frame is judged against the last one seen,
        # so a glitch costs two frames (itself and the next), not every frame until the
        # counter wraps.
        self.last_counter, self.last_stamp = value, now
        if previous is None:
            return None
        delta = (value - previous) % self.counter_modulo
        if delta == 1:
            return None
        if delta == 0:
            return Reject.COUNTER_REPEATED
        if delta > self.max_delta + skipped:
            return Reject.COUNTER
        if delta > 1 + skipped:
            self.counts.counter_jumps[self.name] += 1  # accepted: frames were lost between
        return None

    def accepts(self, msg_is_fd: bool, data: bytes, now: float) -> tuple[Reject | None, Decoded]:
        """(reason, decoded): the first rule `data` fails (None: it passed) and its signals."""
        if msg_is_fd and not self.is_fd:
            # No frame of this classical message: it leaves the counter's window alone.
            return Reject.FD_NOT_MAPPED, {}
        # A frame rejected from here on was one of the message's, received: the next
        # counter may step over it (`unjudged`).
        if len(data) != self.length:
            self.unjudged += 1
            return Reject.DLC, {}
        try:
            decoded = self.decode(data)
        except Exception:  # cantools raises DecodeError and struct/bitstruct errors
            self.unjudged += 1
            return Reject.DECODE, {}
        counter = self.counter
        value = int(decoded[counter]) if counter is not None else 0
        prot = self.protection
        if prot is not None:
            byte = prot.byte
            carried = data[byte] if byte is not None else prot.binding.field.read(data)
            if carried != prot.compute(data, value):
                self.unjudged += 1
                return Reject.CRC, decoded
        if counter is not None:
            reason = self.check_counter(value, now)
            if reason is not None:
                return reason, decoded
        return None, decoded

    def rules_for(self, decoded: Decoded) -> tuple[InputRule, ...] | None:
        """The inputs this frame carries; None if its multiplexer value carries none."""
        if self.mux_signal is None:
            return self.inputs
        rules = self.by_mux.get(int(decoded[self.mux_signal]))
        if rules is None:
            return self.inputs or None
        return rules
