"""One mapped message's frames received as numpy arrays: the decoder's rules, in bulk.

`MessageColumns` runs, over every frame of one message in a batch, what
`InputDecoder.decode` does frame by frame, with the same `MessageState` (so the alive
counter's state carries between batches and the per-frame path): the payload length, the
signals by shift and mask (`Unpacker`'s fields), the CRC by table lookup (a CRC-8
algorithm of `checksums.ALGORITHMS` with a `table`), the alive counter by differences
(its window widened by the frames rejected before it, by cumulative sums), then each
input's checks in the decoder's order. It counts into the same `Counts`.

`problem(state)` says why a message cannot be taken this way (multiplexed, J1939, CAN FD,
a checksum other than a table CRC-8 in one byte, a signal whose values are not exact in
float64): such a message stays on the per-frame path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rollcan.gateway.checksums import ALGORITHMS
from rollcan.gateway.counts import Counts, Reject
from rollcan.gateway.message_state import MessageState

_EXACT = 2**52
"""Bound under which integers and their sums are exact in float64 (with a margin)."""

OK, DLC, CRC, COUNTER_REPEATED, COUNTER = 0, 1, 2, 3, 4
FRAME_REASONS = {DLC: Reject.DLC, CRC: Reject.CRC, COUNTER: Reject.COUNTER}
FRAME_REASONS[COUNTER_REPEATED] = Reject.COUNTER_REPEATED
_SIGNAL_REASONS = (Reject.NOT_FINITE, Reject.RANGE, Reject.IMPLAUSIBLE, Reject.SENSOR_INVALID)


_TableCrc = tuple[np.ndarray, int, int, np.ndarray | None]
"""A table CRC-8 for arrays: the table, initial value, output XOR, data IDs by counter."""


def _exact(value: float | int | None) -> bool:
    return value is None or abs(value) < _EXACT


def problem(state: MessageState) -> str | None:
    """Why `state`'s frames cannot be received as arrays (None: they can)."""
    if state.unpack is None:
        return f"not unpacked by shift and mask: {state.unpack_problem}"
    if state.mux_signal is not None:
        return "multiplexed"
    if state.j1939:
        return "J1939 (matched by PGN)"
    if state.is_fd or state.length > 8:
        return "CAN FD"
    prot = state.protection
    if prot is not None:
        if ALGORITHMS[prot.algorithm].table is None:
            return f"checksum {prot.algorithm} is not a table CRC-8"
        if prot.byte is None:
            return "checksum field is not one byte"
    for name, _big, _shift, _mask, _sign, scale, offset in state.unpack.fields:
        length = state.message.get_signal_by_name(name).length
        if length > 52 or not _exact(2**length * abs(scale)) or not _exact(offset):
            return f"{name}: values not exact in float64"
    for rule in state.inputs:
        _name, _signal, lo, hi, _valid, scale, offset, _plausible, _sign_signal = rule
        if not all(_exact(v) for v in (lo, hi, scale, offset)):
            return f"{rule[0]}: limits or scale not exact in float64"
    return None


@dataclass
class Received:
    """What a batch of one message's frames gave, per frame (in the batch's order)."""

    reason: np.ndarray
    """int8: OK, DLC, CRC, COUNTER_REPEATED or COUNTER."""
    rejected: dict[str, np.ndarray]
    """Input name -> bool per frame: the frame made that input count as rejected."""
    updates: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    """Input name -> (mask of frames that store a value, SI values, sensor-valid flags)."""


class MessageColumns:
    """The decoder's rules over arrays of one message's frames (see the module docstring)."""

    def __init__(self, state: MessageState, counts: Counts) -> None:
        assert problem(state) is None and state.unpack is not None
        self.state = state
        self.counts = counts
        self.fields = state.unpack.fields
        self.big_endian = state.unpack.big_endian
        prot = state.protection
        self.crc: _TableCrc | None = None
        if prot is not None:
            table = ALGORITHMS[prot.algorithm].table
            assert table is not None and prot.byte is not None
            data_id = prot.binding.data_id
            ids = None
            if isinstance(data_id, tuple):
                ids = np.array([d & 0xFF for d in data_id], dtype=np.int64)
            elif data_id is not None:
                ids = np.full(16, data_id & 0xFF, dtype=np.int64)
            self.crc = (np.array(table.table, dtype=np.int64), table.init, table.xorout, ids)

    def _words(self, data: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The payloads as little- and big-endian integers (uint64), as Unpacker reads."""
        n = self.state.length
        padded = np.zeros((data.shape[0], 8), dtype=np.uint8)
        padded[:, :n] = data[:, :n]
        little = padded.view("<u8")[:, 0]
        big = None
        if self.big_endian:
            flipped = np.zeros_like(padded)
            flipped[:, :n] = data[:, n - 1 :: -1] if n else data[:, :0]
            big = flipped.view("<u8")[:, 0]
        return little, big

    def _decode(self, data: np.ndarray) -> dict[str, np.ndarray]:
        """Each needed signal's physical value (float64), as Unpacker's raw * scale + offset."""
        little, big = self._words(data)
        values = {}
        for name, is_big, shift, mask, sign, scale, offset in self.fields:
            word = big if is_big else little
            assert word is not None  # the big-endian words exist where a field is big-endian
            raw = ((word >> np.uint64(shift)) & np.uint64(mask)).astype(np.int64)
            if sign:
                raw = np.where(raw & sign, raw - (sign << 1), raw)
            values[name] = raw.astype(np.float64) * scale + offset
        return values

    def _crc_ok(self, crc: _TableCrc, data: np.ndarray, counter: np.ndarray) -> np.ndarray:
        table, init, xorout, ids = crc
        state = self.state
        skip = state.crc_byte
        reg = np.full(data.shape[0], init, dtype=np.int64)
        for i in range(state.length):
            if i != skip:
                reg = table[reg ^ data[:, i]]
        if ids is not None:
            reg = table[reg ^ ids[counter & 0xF]]
        ok: np.ndarray = data[:, skip].astype(np.int64) == (reg ^ xorout)
        return ok

    def _counter(self, value: np.ndarray, t: np.ndarray, skipped: np.ndarray) -> np.ndarray:
        """Counter verdicts of the frames reaching the check, in order; updates the state.

        `skipped`: per frame, the frames rejected unjudged since the previous judged one
        (the first's counting the state's `unjudged`): MessageState.check_counter's window.
        """
        st = self.state
        prev_value = np.empty_like(value)
        prev_t = np.empty_like(t)
        prev_value[1:], prev_t[1:] = value[:-1], t[:-1]
        prev_value[0] = st.last_counter if st.last_counter is not None else 0
        prev_t[0] = st.last_stamp
        known = t - prev_t <= st.resync_after
        if st.last_counter is None:
            known[0] = False
        delta = (value - prev_value) % st.counter_modulo
        reason = np.zeros(value.size, dtype=np.int8)
        reason[known & (delta == 0)] = COUNTER_REPEATED
        reason[known & (delta > st.max_delta + skipped)] = COUNTER
        jumps = int(
            np.count_nonzero(known & (delta > 1 + skipped) & (delta <= st.max_delta + skipped))
        )
        if jumps:
            self.counts.counter_jumps[st.name] += jumps
        st.last_counter, st.last_stamp = int(value[-1]), float(t[-1])
        return reason

    def receive(self, t: np.ndarray, length: np.ndarray, data: np.ndarray) -> Received:
        """Frames of this message arriving at `t` (s), payload lengths and (n, 8) bytes."""
        st, counts = self.state, self.counts
        n = t.size
        counts.received += n
        reason = np.where(length != st.length, DLC, OK).astype(np.int8)
        good = np.flatnonzero(reason == OK)
        decoded = self._decode(data[good])
        counter = None
        if st.counter is not None:
            counter = decoded[st.counter].astype(np.int64)  # int() truncates, as astype
        if self.crc is not None:
            crc_ok = self._crc_ok(
                self.crc, data[good], counter if counter is not None else 0 * good
            )
            reason[good[~crc_ok]] = CRC
            keep = crc_ok
        else:
            keep = np.ones(good.size, dtype=bool)
        # The frames rejected so far (length, CRC) were received: each widens the next
        # judged counter's window by one, as MessageState.unjudged does frame by frame.
        unjudged = np.cumsum(reason != OK)
        judged = good[keep]
        if counter is not None and judged.size:
            upto = unjudged[judged]  # a judged frame is not itself rejected yet
            skipped = np.diff(upto, prepend=0)
            skipped[0] += st.unjudged
            st.unjudged = int(unjudged[-1] - upto[-1])
            reason[judged] = self._counter(counter[keep], t[judged], skipped)
        elif n:
            st.unjudged += int(unjudged[-1])
        frame_rejected = reason != OK
        rejected = {m.name: frame_rejected.copy() for m in st.mappings}
        for code, frame_reason in FRAME_REASONS.items():
            k = int(np.count_nonzero(reason == code))
            if k:
                counts.rejected[frame_reason] += k
        ok = reason[good] == OK
        n_ok = int(np.count_nonzero(ok))
        if n_ok:
            counts.decoded += n_ok
            counts.decoded_by_message[st.name] += n_ok
        rows = good[ok]
        updates = {}
        for name, signal, lo, hi, valid_signal, scale, offset, plausible, sign in st.inputs:
            raw = decoded[signal][ok]
            negative = decoded[sign][ok] != 0 if sign is not None else None
            si = (np.where(negative, -raw, raw) if negative is not None else raw) * scale + offset
            why = np.zeros(raw.size, dtype=np.int8)  # 1 + index in _SIGNAL_REASONS
            invalid = decoded[valid_signal][ok] == 0 if valid_signal is not None else None
            none = np.zeros(raw.size, dtype=bool)
            checks = [
                ~np.isfinite(raw),
                (raw < lo if lo is not None else none) | (raw > hi if hi is not None else none),
                ~(np.abs(si) <= plausible),
                invalid if invalid is not None else none,
            ]
            for code in range(len(checks) - 1, -1, -1):  # the first failing check wins
                why[checks[code]] = code + 1
            for code, reject in enumerate(_SIGNAL_REASONS, 1):
                k = int(np.count_nonzero(why == code))
                if k:
                    counts.signal_rejected[(name, reject)] += k
            rejected.setdefault(name, np.zeros(n, dtype=bool))[rows[why != 0]] = True
            store = (why == 0) | (why == 4)
            mask = np.zeros(n, dtype=bool)
            mask[rows[store]] = True
            full_si = np.zeros(n)
            full_si[rows] = si
            valid = np.zeros(n, dtype=bool)
            valid[rows[why == 0]] = True
            updates[name] = (mask, full_si, valid)
        return Received(reason, rejected, updates)
