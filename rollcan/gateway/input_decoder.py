"""Input frames -> SI values: decode only the mapped messages, check them, count every frame.

Each mapped message has one `MessageState` (rollcan.gateway.message_state), whose
`receive` runs the receive rules on a frame (rollcan.gateway.receive_rules, which says
them in order: CAN FD only on a CAN FD message, length, decode, checksum, alive counter;
then per signal: not finite, outside the DBC [min, max], implausible, the sensor's valid
bit clear). Before them the arrival time must be finite, and error and remote frames are
counted apart.

Frames are found by (arbitration ID, extended) for ordinary messages and by (PGN, source
address) for J1939 ones (priority ignored; any source address unless the mapping names
one). A frame of a mapped multiplexed message whose multiplexer value no input reads is
counted as ignored (`ignored_mux`), after its checks.
"""

from __future__ import annotations

import math

import can
from cantools.database.can import Database

from rollcan.gateway.counts import Counts, Reject
from rollcan.gateway.message_state import MessageState, j1939_filter, j1939_pgn
from rollcan.gateway.receive_rules import Decoded, SignalValue
from rollcan.gateway.schema import InputMapping
from rollcan.gateway.unpacker import Unpacker

__all__ = ["InputDecoder", "MessageState", "SignalValue", "Unpacker"]


class InputDecoder:
    """Decodes frames of the mapped messages of `db`; counts into `counts`."""

    def __init__(self, db: Database, mappings: tuple[InputMapping, ...], counts: Counts) -> None:
        self.counts = counts
        by_message: dict[str, list[InputMapping]] = {}
        for m in mappings:
            by_message.setdefault(m.message, []).append(m)
        self._decoders: dict[tuple[int, bool], MessageState] = {}
        """Ordinary messages by (arbitration ID, extended)."""
        self._j1939: dict[tuple[int, int | None], MessageState] = {}
        """J1939 messages by (PGN, source address or None for any)."""
        self._rejected: set[str] = set()
        """Inputs with a frame or signal rejected since the last step (each state adds)."""
        for name, group in by_message.items():
            message = db.get_message_by_name(name)
            state = MessageState(message, group, counts, self._rejected)
            if state.j1939:
                self._j1939[(j1939_pgn(message.frame_id), state.source_address)] = state
            else:
                self._decoders[(message.frame_id, bool(message.is_extended_frame))] = state

    @property
    def states(self) -> list[MessageState]:
        """Every mapped message's receive state."""
        return [*self._decoders.values(), *self._j1939.values()]

    def message_ids(self) -> frozenset[tuple[int, bool]]:
        """(arbitration ID, extended) of every mapped message (J1939 ones: the DBC's ID)."""
        return frozenset(self._decoders) | frozenset(
            (s.message.frame_id, True) for s in self._j1939.values()
        )

    def has_j1939(self) -> bool:
        """True if any message is matched by PGN (its frames' IDs vary)."""
        return bool(self._j1939)

    def state_of(self, arbitration_id: int, extended: bool) -> MessageState | None:
        """The receive state a frame with this ID goes to, or None (unmapped)."""
        state = self._decoders.get((arbitration_id, extended))
        if state is None and extended and self._j1939:
            pgn = j1939_pgn(arbitration_id)
            state = self._j1939.get((pgn, arbitration_id & 0xFF)) or self._j1939.get((pgn, None))
        return state

    def signal_values(self, arbitration_id: int, extended: bool, data: bytes) -> Decoded:
        """The mapped signals of a payload of a mapped message, unchecked and uncounted:
        the codec alone (the Unpacker, or cantools where it does not apply)."""
        state = self.state_of(arbitration_id, extended)
        assert state is not None
        return state.decode(data)

    def count_skipped(self, n: int) -> None:
        """Count `n` frames of unmapped IDs that a reader counted instead of building."""
        self.counts.received += n
        self.counts.ignored += n

    def can_filters(self) -> list[dict[str, int | bool]]:
        """python-can filters that pass exactly the mapped IDs (kernel-side on SocketCAN);
        a J1939 message's filter passes any priority (and any source unless one is named)."""
        filters: list[dict[str, int | bool]] = [
            {
                "can_id": frame_id,
                "can_mask": 0x1FFFFFFF if extended else 0x7FF,
                "extended": extended,
            }
            for frame_id, extended in sorted(self._decoders)
        ]
        filters += [j1939_filter(pgn, sa) for pgn, sa in sorted(self._j1939, key=str)]
        return filters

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
        extended = bool(msg.is_extended_id)
        dec = self._decoders.get((msg.arbitration_id, extended))
        if dec is None and extended and self._j1939:
            dec = self.state_of(msg.arbitration_id, True)
        if dec is None or msg.is_remote_frame:
            counts.ignored += 1
            return []
        return dec.receive(msg.is_fd, bytes(msg.data), now)

    def mark_rejected(self, names: list[str]) -> None:
        """Count inputs as rejected for the next step (a columnar reader's frames)."""
        self._rejected.update(names)

    def take_rejected(self) -> set[str]:
        """Inputs with a frame or signal rejected since the last call."""
        rejected = self._rejected.copy()  # the states hold this set: emptied, not replaced
        self._rejected.clear()
        return rejected
