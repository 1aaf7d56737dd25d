"""One mapped message's receive state: how it is parsed and checked, and what its rules
remember from one frame to the next.

A `MessageState` holds, for one message, what the receive rules
(rollcan.gateway.receive_rules) need and keep: the payload length and CAN FD flag, the
checksum (a rollcan.gateway.checksums.Protection), the alive counter's signal, modulo,
`max_delta_counter` and state (the last judged value and time, and the frames rejected
unjudged since), the multiplexer value that selects which inputs a frame carries, the
decoder of its signals, the rules of its inputs (`InputRule`s), and the latest good value
of each input (an `InputSlot`). `receive` is the per-frame form of the rules, built for
this message (`receive_rules.frame_receiver`); the columnar replay runs their block form
(`receive_rules.receive_block`) on the same state, so the counter carries between the two.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from cantools.database.can import Message

from rollcan.estimation.signals import PLAUSIBLE_LIMIT
from rollcan.gateway.checksums import bind
from rollcan.gateway.config import checksum_field, decode_numbers
from rollcan.gateway.counts import Counts
from rollcan.gateway.receive_rules import (
    Decoded,
    InputRule,
    InputSlot,
    Receiver,
    frame_receiver,
)
from rollcan.gateway.schema import InputMapping
from rollcan.gateway.signal_range import decoded_range
from rollcan.gateway.unpacker import Unpacker

RuleFields = tuple[
    str, str, float | None, float | None, str | None, float, float, float, str | None
]
"""An InputRule's fields as a plain tuple (what a caller may set `inputs` from)."""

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


def is_fd_message(message: Message) -> bool:
    """A CAN FD message: marked so in the DBC, or longer than a classical frame."""
    return bool(message.is_fd) or message.length > 8


class MessageState:
    """Receive state and rules of one mapped message (built once at start).

    `rejected`: the set the per-frame rules add the inputs a rejection touches to (the
    decoder's, emptied each step). The per-frame receiver is built from the rules and the
    decoder: setting `inputs`, `by_mux` or `unpack` builds it again.
    """

    def __init__(
        self,
        message: Message,
        mappings: list[InputMapping],
        counts: Counts,
        rejected: set[str] | None = None,
    ) -> None:
        self.message = message
        self.name = message.name
        self.length = message.length
        self.is_fd = is_fd_message(message)
        self.mappings = mappings
        self.counts = counts
        self.rejected: set[str] = rejected if rejected is not None else set()
        first = mappings[0]  # config guarantees all inputs of a message share the checks
        self.j1939 = first.j1939
        self.source_address = first.source_address
        self.protection = None
        if first.crc_signal is not None and first.crc_algorithm is not None:
            field = checksum_field(message, first.crc_signal)
            self.protection = bind(first.crc_algorithm, message.frame_id, field, first.data_id)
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
        counter was judged (the counter rule widens its window by them)."""
        self.mux_signal = None
        if any(m.mux is not None for m in mappings):
            signal = message.get_signal_by_name(
                next(m.signal for m in mappings if m.mux is not None)
            )
            self.mux_signal = signal.multiplexer_signal
        # Per input, what the signal rules need, read once: attribute lookups cost per frame.
        rules: dict[int | None, list[InputRule]] = {}
        for m in mappings:
            sig = message.get_signal_by_name(m.signal)
            lo, hi = decoded_range(sig) if m.range_check else (None, None)
            rule = InputRule(
                m.name,
                m.signal,
                lo,
                hi,
                m.valid_signal,
                m.scale,
                m.offset,
                PLAUSIBLE_LIMIT[m.name],
                m.sign_signal,
            )
            rules.setdefault(m.mux, []).append(rule)
        always = tuple(rules.pop(None, ()))
        self._inputs = always
        self._by_mux = {
            value: always + tuple(group) for value, group in rules.items() if value is not None
        }
        maybe = [m.signal for m in mappings] + [m.valid_signal for m in mappings]
        maybe += [m.sign_signal for m in mappings]
        maybe += [self.counter, self.mux_signal]
        needed = [name for name in maybe if name is not None]
        problem = Unpacker.problem(message, needed)
        self._unpack = Unpacker(message, needed) if problem is None else None
        self.unpack_problem = problem
        """Why there is no Unpacker (None: there is one)."""
        self.receive: Receiver = frame_receiver(self, self.rejected)
        """receive(is_fd, payload, arrival s) -> the frame's usable inputs: every rule,
        per frame (receive_rules.frame_receiver)."""

    @property
    def inputs(self) -> tuple[InputRule, ...]:
        """The rules of the inputs every frame carries (all of them without a multiplexer)."""
        return self._inputs

    @inputs.setter
    def inputs(self, rules: Iterable[RuleFields]) -> None:
        self._inputs = tuple(InputRule(*rule) for rule in rules)
        self.receive = frame_receiver(self, self.rejected)

    @property
    def by_mux(self) -> dict[int, tuple[InputRule, ...]]:
        """Multiplexer value -> the rules of the inputs its frames carry."""
        return self._by_mux

    @by_mux.setter
    def by_mux(self, rules: Mapping[int, Iterable[RuleFields]]) -> None:
        self._by_mux = {k: tuple(InputRule(*rule) for rule in group) for k, group in rules.items()}
        self.receive = frame_receiver(self, self.rejected)

    @property
    def unpack(self) -> Unpacker | None:
        """The fast decoder, or None: cantools' Message.decode (`unpack_problem` says why)."""
        return self._unpack

    @unpack.setter
    def unpack(self, unpack: Unpacker | None) -> None:
        self._unpack = unpack
        self.receive = frame_receiver(self, self.rejected)

    def decode(self, data: bytes) -> Decoded:
        """The needed signals of a payload of the right length (cantools may raise)."""
        if self._unpack is not None:
            return self._unpack(data)
        return decode_numbers(self.message, data)
