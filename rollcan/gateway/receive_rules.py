"""The receive rules, once: what a frame of a mapped message must pass to be used, when an
input is stale, and which step a frame belongs to; each rule per frame and per block.

Every rule is here in two forms side by side: per frame (plain Python on one frame: the
live daemon's and `rollcan replay --per-frame`'s path, through `InputDecoder.decode`)
and per block (numpy over the arrays of many frames of one message: the columnar
replay's, rollcan.offline.columnar). tests/gateway/test_receive_rules.py drives both with
the same random frames and compares every verdict and every value.

The rules of a frame, in order; the first it fails rejects it (`Reject`):

- CAN FD only on a CAN FD message (per frame only: the columnar replay hands CAN FD
  frames to the per-frame form);
- length: the payload is the DBC's length;
- decode: cantools may raise where the Unpacker does not apply (per frame only: such a
  message is not taken in blocks, `block_problem`);
- checksum: the value the frame carries is the one its algorithm computes
  (rollcan.gateway.checksums: `Protection.compute`, `Protection.compute_block`);
- alive counter (AUTOSAR): a step of 1 to `max_delta_counter` is accepted, a repeated
  value or a larger jump is not. A frame rejected for its length, decode or checksum was
  still received, so the next judged counter's window widens by one for each
  (`MessageState.unjudged`); a message silent for longer than its shortest input timeout
  may restart its counter anywhere (ECU reset), which is not a fault.

Then each input the frame carries (an `InputRule`; of a multiplexed message, those of its
multiplexer value): its raw value finite, inside the DBC range (`decoded_range`), its SI
value plausible (`PLAUSIBLE_LIMIT`), the sensor's valid bit set; the first that fails is
its reason. A clear valid bit still stores the value, marked invalid: the sensor says
"do not use", which is fresh news, not silence.

In time: an input is fresh at a step while its last good value is at most its timeout
old (`InputSlot.collect`, `collect_block`); only a good value refreshes it, so a frame
whose signal is rejected leaves that input to go stale. A frame arriving at t is fed
before the first step whose deadline t0 + k P is not earlier than t (`step_of`,
`step_of_block`).

The per-frame form is a closure built once per message (`frame_receiver`): the
message's constants are its cells, and it runs the frame rules, the counting and the
signal rules in one call, the per-frame hot path (its cost: docs/performance.md).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from rollcan.estimation.signals import AGE_FIELD, INPUT_OF_FIELD, Inputs
from rollcan.gateway.counts import Reject
from rollcan.gateway.schema import InputMapping

if TYPE_CHECKING:
    from rollcan.gateway.message_state import MessageState


class InputRule(NamedTuple):
    """What the signal rules need of one mapped input, read once at start."""

    name: str
    """The input (an `Inputs` field)."""
    signal: str
    lo: float | None
    """The DBC minimum the raw value is checked against (None: none, or no range check)."""
    hi: float | None
    valid_signal: str | None
    """The sensor's valid bit, if it has one."""
    scale: float
    """Physical DBC value -> SI: value * scale + offset (after the sign signal)."""
    offset: float
    plausible: float
    """The largest magnitude of the SI value a vehicle can show."""
    sign_signal: str | None
    """A signal whose set bit negates the value (a sign-and-magnitude encoding)."""


class SignalValue(NamedTuple):
    """One decoded input: SI value and whether the sensor marked it valid."""

    name: str
    value: float
    sensor_valid: bool


Decoded = dict[str, float]
"""A payload's signals by name: physical values (ints where the DBC's are)."""

Receiver = Callable[[bool, bytes, float], list[SignalValue]]
"""receive(is_fd, payload, arrival s) -> the frame's usable inputs ([] if rejected)."""

_new_value = tuple.__new__
"""SignalValue(*fields) without the NamedTuple's Python-level __new__ (a call a value on
the per-frame path)."""

# Frame verdicts of the block form (int8 per frame); the per-frame form gives the Reject.
OK, DLC, CRC, COUNTER_REPEATED, COUNTER = 0, 1, 2, 3, 4
FRAME_REASONS = {
    DLC: Reject.DLC,
    CRC: Reject.CRC,
    COUNTER_REPEATED: Reject.COUNTER_REPEATED,
    COUNTER: Reject.COUNTER,
}
"""Block verdict code -> the Reject the per-frame form gives."""
SIGNAL_REASONS = (Reject.NOT_FINITE, Reject.RANGE, Reject.IMPLAUSIBLE, Reject.SENSOR_INVALID)
"""The signal rules in order; the block form's code of each is 1 + its index."""

_EXACT = 2**52
"""Bound under which integers and their sums are exact in float64 (with a margin)."""


# --- one frame ------------------------------------------------------------------------


def _no_checksum(data: bytes | bytearray) -> int:
    raise ValueError("the message has no checksum")


def frame_receiver(st: MessageState, rejected: set[str]) -> Receiver:
    """The per-frame form of every rule, for the frames of `st`'s message.

    It counts into `st.counts` as `receive_block` does (rejected by reason, decoded,
    ignored multiplexer values, counter jumps, signals rejected by reason), adds the
    inputs a rejection touches to `rejected`, and keeps the counter's state on `st`.
    """
    counts = st.counts
    rejected_by, signal_rejected = counts.rejected, counts.signal_rejected
    decoded_by, ignored_mux, jumps = (
        counts.decoded_by_message,
        counts.ignored_mux,
        counts.counter_jumps,
    )
    name, names = st.name, [m.name for m in st.mappings]
    length, is_fd, unpack, decode = st.length, st.is_fd, st.unpack, st.decode
    counter, modulo, max_delta, resync_after = (
        st.counter,
        st.counter_modulo,
        st.max_delta,
        st.resync_after,
    )
    prot = st.protection
    compute = prot.compute if prot is not None else None
    byte = prot.byte if prot is not None else None
    read = prot.read if prot is not None else _no_checksum
    # The rules as plain tuples: a for loop unpacks an exact tuple by a fast path, a
    # NamedTuple's fields one by one (docs/performance.md, "Notes").
    inputs = tuple(rule[:] for rule in st.inputs)
    by_mux = {value: tuple(rule[:] for rule in group) for value, group in st.by_mux.items()}
    mux_signal = st.mux_signal
    not_carried = inputs or None  # a multiplexer value no input reads carries these
    isfinite = math.isfinite

    def reject(reason: Reject) -> list[SignalValue]:
        rejected_by[reason] += 1
        rejected.update(names)
        return []

    def receive(msg_is_fd: bool, data: bytes, now: float) -> list[SignalValue]:
        if msg_is_fd and not is_fd:
            return reject(Reject.FD_NOT_MAPPED)  # not this message's frame: no counter step
        # From here on a rejected frame was the message's, received: the next counter
        # may step over it (`unjudged`).
        if len(data) != length:
            st.unjudged += 1
            return reject(Reject.DLC)
        if unpack is not None:
            decoded = unpack(data)  # by shift and mask: nothing fails at the right length
        else:
            try:
                decoded = decode(data)
            except Exception:  # cantools raises DecodeError and struct/bitstruct errors
                st.unjudged += 1
                return reject(Reject.DECODE)
        value = int(decoded[counter]) if counter is not None else 0
        if compute is not None:
            carried = data[byte] if byte is not None else read(data)
            if carried != compute(data, value):
                st.unjudged += 1
                return reject(Reject.CRC)
        if counter is not None:
            # Judged against the last judged counter (even a bad one: a glitch costs two
            # frames, not every frame until the counter wraps), in a window widened by
            # one per frame rejected since (module docstring). The rejected frames' own
            # counters are not used: behind a bad checksum the counter may be the corrupt
            # bits, and a short frame may not hold one. opendbc's CANParser instead takes
            # the counter even of a frame whose checksum failed, and fails a message only
            # after several misses (MAX_BAD_COUNTER): under a strict check that would cost
            # the next good frame whenever the corruption hit the counter bits. Rejected
            # frames do not move last_stamp, so a run of them longer than resync_after
            # resynchronises the counter instead of widening the window further.
            previous = st.last_counter if now - st.last_stamp <= resync_after else None
            skipped, st.unjudged = st.unjudged, 0
            st.last_counter, st.last_stamp = value, now
            if previous is not None:
                delta = (value - previous) % modulo
                if delta != 1:
                    if delta == 0:
                        return reject(Reject.COUNTER_REPEATED)
                    if delta > max_delta + skipped:
                        return reject(Reject.COUNTER)
                    if delta > 1 + skipped:
                        jumps[name] += 1  # accepted: frames were lost in between
        rules = inputs if mux_signal is None else by_mux.get(int(decoded[mux_signal]), not_carried)
        if rules is None:
            counts.ignored += 1
            ignored_mux[name] += 1
            return []
        counts.decoded += 1
        decoded_by[name] += 1
        values = []
        for input_name, signal, lo, hi, valid_signal, scale, offset, plausible, sign in rules:
            raw = float(decoded[signal])
            si = (-raw if sign is not None and decoded[sign] else raw) * scale + offset
            if not isfinite(raw):
                reason = Reject.NOT_FINITE
            elif (lo is not None and raw < lo) or (hi is not None and raw > hi):
                reason = Reject.RANGE
            elif not abs(si) <= plausible:
                reason = Reject.IMPLAUSIBLE
            elif valid_signal is not None and not decoded[valid_signal]:
                reason = Reject.SENSOR_INVALID
            else:
                values.append(_new_value(SignalValue, (input_name, si, True)))
                continue
            signal_rejected[(input_name, reason)] += 1
            rejected.add(input_name)
            if reason is Reject.SENSOR_INVALID:
                values.append(_new_value(SignalValue, (input_name, si, False)))
        return values

    return receive


# --- a block of one message's frames ------------------------------------------------------


def _exact(value: float | int | None) -> bool:
    return value is None or abs(value) < _EXACT


def block_problem(st: MessageState) -> str | None:
    """Why `st`'s frames cannot be received as blocks (None: they can). Such a message
    stays on the per-frame form, in the same run."""
    if st.unpack is None:
        return f"not unpacked by shift and mask: {st.unpack_problem}"
    if st.mux_signal is not None:
        return "multiplexed"
    if st.j1939:
        return "J1939 (matched by PGN)"
    if st.is_fd or st.length > 8:
        return "CAN FD"
    prot = st.protection
    if prot is not None:
        if prot.compute_block is None:
            return f"checksum {prot.algorithm} has no block form (not a table CRC-8)"
        if prot.byte is None:
            return "checksum field is not one byte"
    for name, _big, _shift, _mask, _sign, scale, offset in st.unpack.fields:
        length = st.message.get_signal_by_name(name).length
        if length > 52 or not _exact(2**length * abs(scale)) or not _exact(offset):
            return f"{name}: values not exact in float64"
    for rule in st.inputs:
        if not all(_exact(v) for v in (rule.lo, rule.hi, rule.scale, rule.offset)):
            return f"{rule.name}: limits or scale not exact in float64"
    return None


@dataclass
class Received:
    """What a block of one message's frames gave, per frame (in the block's order)."""

    reason: np.ndarray
    """int8: OK, DLC, CRC, COUNTER_REPEATED or COUNTER (`FRAME_REASONS`)."""
    rejected: dict[str, np.ndarray]
    """Input name -> bool per frame: the frame made that input count as rejected."""
    updates: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    """Input name -> (mask of frames that store a value, SI values, sensor-valid flags)."""


def _counter_block(
    st: MessageState, value: np.ndarray, t: np.ndarray, skipped: np.ndarray
) -> np.ndarray:
    """The counter rule over the frames that reach it, in order (arrivals `t`, s): their
    verdicts; the block form of the counter in `frame_receiver`. `skipped`: per frame, the
    frames rejected unjudged since the previous judged one (the first's counting
    `st.unjudged`). Leaves `st`'s counter state at the last frame's."""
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
    jumps = int(np.count_nonzero(known & (delta > 1 + skipped) & (delta <= st.max_delta + skipped)))
    if jumps:
        st.counts.counter_jumps[st.name] += jumps
    st.last_counter, st.last_stamp = int(value[-1]), float(t[-1])
    return reason


def _signals_block(
    rule: InputRule, decoded: dict[str, np.ndarray], signal_rejected: Counter[tuple[str, Reject]]
) -> tuple[np.ndarray, np.ndarray]:
    """The signal rules for one input over the decoded frames: (code per frame: 0 good,
    1 + the index in SIGNAL_REASONS of the first rule it fails; SI values)."""
    raw = decoded[rule.signal]
    sign = rule.sign_signal
    negative = decoded[sign] != 0 if sign is not None else None
    si = (np.where(negative, -raw, raw) if negative is not None else raw) * rule.scale + rule.offset
    none = np.zeros(raw.size, dtype=bool)
    lo, hi, valid = rule.lo, rule.hi, rule.valid_signal
    checks = [
        ~np.isfinite(raw),
        (raw < lo if lo is not None else none) | (raw > hi if hi is not None else none),
        ~(np.abs(si) <= rule.plausible),
        decoded[valid] == 0 if valid is not None else none,
    ]
    why = np.zeros(raw.size, dtype=np.int8)
    for code in range(len(checks) - 1, -1, -1):  # the first failing rule wins
        why[checks[code]] = code + 1
    for code, reason in enumerate(SIGNAL_REASONS, 1):
        k = int(np.count_nonzero(why == code))
        if k:
            signal_rejected[(rule.name, reason)] += k
    return why, si


def receive_block(
    st: MessageState, t: np.ndarray, length: np.ndarray, data: np.ndarray
) -> Received:
    """Frames of `st`'s message arriving at `t` (s), their payload lengths and (n, 8)
    bytes: the block form of `frame_receiver`'s receive (its counts alike)."""
    assert st.unpack is not None, block_problem(st)
    counts = st.counts
    n = t.size
    counts.received += n
    reason = np.where(length != st.length, DLC, OK).astype(np.int8)
    good = np.flatnonzero(reason == OK)
    payload = data[good, : st.length]
    decoded = st.unpack.block(payload)
    counter = decoded[st.counter].astype(np.int64) if st.counter is not None else None
    prot = st.protection
    if prot is not None:
        assert prot.compute_block is not None and prot.byte is not None
        computed = prot.compute_block(payload, counter if counter is not None else 0 * good)
        keep = payload[:, prot.byte].astype(np.int64) == computed
        reason[good[~keep]] = CRC
    else:
        keep = np.ones(good.size, dtype=bool)
    # The frames rejected so far (length, CRC) were received: each widens the next judged
    # counter's window by one, as `unjudged` does frame by frame.
    unjudged = np.cumsum(reason != OK)
    judged = good[keep]
    if counter is not None and judged.size:
        upto = unjudged[judged]  # a judged frame is not itself rejected yet
        skipped = np.diff(upto, prepend=0)
        skipped[0] += st.unjudged
        st.unjudged = int(unjudged[-1] - upto[-1])
        reason[judged] = _counter_block(st, counter[keep], t[judged], skipped)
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
    good_decoded = {name: values[ok] for name, values in decoded.items()}
    updates = {}
    for rule in st.inputs:
        why, si = _signals_block(rule, good_decoded, counts.signal_rejected)
        rejected.setdefault(rule.name, np.zeros(n, dtype=bool))[rows[why != 0]] = True
        store = (why == 0) | (why == 1 + SIGNAL_REASONS.index(Reject.SENSOR_INVALID))
        mask = np.zeros(n, dtype=bool)
        mask[rows[store]] = True
        full_si = np.zeros(n)
        full_si[rows] = si
        valid = np.zeros(n, dtype=bool)
        valid[rows[why == 0]] = True
        updates[rule.name] = (mask, full_si, valid)
    return Received(reason, rejected, updates)


# --- staleness ----------------------------------------------------------------------------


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
        sensor-valid and finite. The per-frame form of `collect_block`.
        """
        age = now - self.stamp
        is_stale = not age <= self.timeout
        if is_stale and not self.stale:
            went_stale[self.name] += 1
        self.stale = is_stale
        if is_stale:
            return self.bit, 0
        setattr(inputs, self.name, self.value)
        if self.age_field is not None:
            setattr(inputs, self.age_field, age)
        if self.sensor_valid and math.isfinite(self.value):
            return 0, self.bit
        return 0, 0


def collect_block(
    slot: InputSlot,
    now: np.ndarray,
    value: np.ndarray,
    stamp: np.ndarray,
    sensor_valid: np.ndarray,
    went_stale: Counter[str],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`slot.collect` at each step time of `now` (s), the slot holding `value`, `stamp`
    and `sensor_valid` at each step: (stale, valid, age) per step. Counts the turns to
    stale in `went_stale` and leaves `slot.stale` as at the last step."""
    age = now - stamp
    stale = ~(age <= slot.timeout)
    valid = ~stale & sensor_valid & np.isfinite(value)
    if stale.size:
        before = np.concatenate(([slot.stale], stale))
        went = int(np.count_nonzero(~before[:-1] & before[1:]))
        if went:
            went_stale[slot.name] += went
        slot.stale = bool(stale[-1])
    return stale, valid, age


# --- the step a frame belongs to ----------------------------------------------------------


def step_of(t: float, t0: float, period: float, k: int) -> int:
    """The step a frame arriving at `t` (s) is fed before: the first k' >= k whose
    deadline t0 + k' period is not earlier than t."""
    while t0 + k * period < t:
        k += 1
    return k


def step_of_block(t: np.ndarray, t0: float, period: float, k: int) -> np.ndarray:
    """`step_of` for each arrival of `t` (s): the quotient, moved by one until each
    step's deadline is the first not earlier than its arrival (the division rounds)."""
    step = np.maximum(np.ceil((t - t0) / period).astype(np.int64), 0)
    while True:
        down = (step > 0) & (t0 + (step - 1) * period >= t)
        up = t0 + step * period < t
        if not (down.any() or up.any()):
            result: np.ndarray = np.maximum(step, k)
            return result
        step = step - down + up
